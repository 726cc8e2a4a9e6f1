"""A batch run: a loop over the stepper, feeding sinks."""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .assessment import assessment_sink
from .model import Prepared, prepare
from .scenario import Scenario
from .sinks import MemorySink, PeakTracker, Sink, summary_dict

__all__ = ["Prepared", "prepare", "simulate", "run_loop", "advance", "speeds_at", "RunResult", "Progress",
           "write_json_atomic"]


class Progress:
    """A console progress bar that appears only on runs longer than a moment."""

    def __init__(self, total: int, label: str, enabled: bool = True, delay_s: float = 1.5):
        self.total, self.label, self.enabled = total, label, enabled
        self.t0 = time.perf_counter()
        self.delay_s = delay_s
        self.shown = False
        self.next_t = self.t0 + delay_s
        self.tty = sys.stderr.isatty()

    def update(self, done: int) -> None:
        now = time.perf_counter()
        if not self.enabled or now < self.next_t:
            return
        self.next_t = now + (0.25 if self.tty else 5.0)
        self.shown = True
        frac = done / self.total
        elapsed = now - self.t0
        eta = elapsed * (1 - frac) / frac if frac > 0 else float("nan")
        bar = "#" * int(30 * frac)
        line = f"{self.label} [{bar:<30}] {100 * frac:5.1f}%  {elapsed:6.1f} s elapsed, ~{eta:5.1f} s left"
        if self.tty:
            print("\r" + line, end="", file=sys.stderr, flush=True)
        else:
            print(line, file=sys.stderr, flush=True)

    def finish(self) -> None:
        if self.shown and self.tty:
            print(file=sys.stderr)


@dataclass
class RunResult:
    summary: dict
    history: dict[str, np.ndarray]
    meta: object  # RunMeta
    stepper: object  # the model's stepper (vbi_core.contract.ModelStepper)


def simulate(sc: Scenario, sinks: list[Sink] | None = None, *, progress: bool = True, keep_history: bool = True,
             train=None, every_step_sinks: list[Sink] | None = None, prepared: Prepared | None = None,
             log=None) -> RunResult:
    """Run a scenario to the end with the model its ``[model]`` names; every
    output sink gets the samples at the output rate; the peak tracker
    (``summary.json``) and ``every_step_sinks`` get every step.  ``train``
    replaces the scenario's train; ``prepared``: a stepper already built by
    :func:`vbi_core.model.prepare` (then ``train`` is not used).  ``log``
    receives the model's remarks after the run (default: stderr)."""
    prep = prepared if prepared is not None else prepare(sc, train=train)
    sc = prep.scenario
    stepper, meta = prep.stepper, prep.meta
    memory = MemorySink() if keep_history else None
    outputs: list[Sink] = ([memory] if memory else []) + list(sinks or [])
    peaks = PeakTracker()
    full_rate = [peaks, *(every_step_sinks or [])]
    checks = assessment_sink(full_rate)  # limit checks (summary.json "assessment"); a caller's own is reused
    for s in (*full_rate, *outputs):
        s.open(meta)
    label = sc.name if stepper.model_name == "fast" else f"{sc.name} ({stepper.model_name})"
    wall = run_loop(stepper, stepper.recorder, sc, prep.n_steps, full_rate, outputs, prep.output_every,
                    label=label, progress=progress)
    summary = summary_dict(meta, peaks, steps=prep.n_steps, wall_time_s=wall, duration_s=prep.n_steps * sc.dt_s)
    summary.update(stepper.summary_extras(log))
    summary["assessment"] = checks.assessment(summary)
    return RunResult(summary, memory.history() if memory else {}, meta, stepper)


def run_loop(stepper, recorder, sc: Scenario, n_steps: int, full_rate: list[Sink], outputs: list[Sink],
             every: int, *, label: str, progress: bool) -> float:
    """The batch loop over a stepper (fast or detailed): step at the scenario's
    speed, capture, hand blocks to the sinks; closes every sink (``ok`` only if
    the run finished) and returns the loop's wall time, s.

    Where the stepper keeps the full-rate peaks itself (the compiled time loop),
    the loop advances in blocks and the peak tracker takes the stepper's peaks
    at the end; the recorder then captures only the output rows unless another
    sink needs every step."""
    bar = Progress(n_steps, label, enabled=progress)
    ok = False
    t0 = time.perf_counter()
    native = bool(getattr(stepper, "tracks_peaks", False))
    peak_sinks = [s for s in full_rate if isinstance(s, PeakTracker)] if native else []
    full_rate = [s for s in full_rate if s not in peak_sinks]
    try:
        dt = sc.dt_s
        if native:
            stepper.restart_peaks()
            capture_every = 1 if full_rate else every
            phase = 0

            def on_block(block):
                nonlocal phase
                if capture_every == 1:
                    phase = _emit(block, full_rate, outputs, every, phase)
                else:
                    for s in outputs:
                        s.write_block(block)

            # the wheel–rail inputs are copied every captured step only where a sink reads them
            with recorder.capturing_for([*full_rate, *outputs]):
                first = recorder.capture()  # the run's first instant
                if first is not None:
                    on_block(first)
                for k0 in range(0, n_steps, BLOCK_STEPS):
                    m = min(BLOCK_STEPS, n_steps - k0)
                    recorder.advance(dt, speeds_at(sc, k0 + 1, m), every=capture_every, phase=k0, on_block=on_block)
                    bar.update(k0 + m)
                block = recorder.flush()
                if block is not None:
                    on_block(block)
            for s in peak_sinks:
                s.merge(stepper.peaks())
        else:
            recorder.capture()
            phase = 0  # index of the next output sample within the run
            for k in range(1, n_steps + 1):
                stepper.step(dt, sc.speed_at(k * dt))
                block = recorder.capture()
                if block is not None:
                    phase = _emit(block, full_rate, outputs, every, phase)
                    bar.update(k)
            block = recorder.flush()
            if block is not None:
                _emit(block, full_rate, outputs, every, phase)
        ok = True
    finally:
        wall = time.perf_counter() - t0
        bar.finish()
        for s in (*outputs, *full_rate, *peak_sinks):
            s.close(ok)
    return wall


#: steps per call of the time loop in a batch run (a progress update each)
BLOCK_STEPS = 2048


def speeds_at(sc: Scenario, first_step: int, n: int) -> np.ndarray:
    """The scenario's speed at the ends of steps ``first_step … first_step + n − 1``
    (the values ``sc.speed_at(k * dt)`` gives one by one)."""
    p = sc.train.speed_profile
    if p is None:
        return np.full(n, float(sc.train.speed_m_s))
    t = np.arange(first_step, first_step + n) * sc.dt_s
    return np.interp(t, p[0], p[1])


def advance(stepper, dt_s: float, speeds_m_s, *, every: int = 1, phase: int = 0, on_block=None) -> None:
    """Advance any stepper by ``len(speeds_m_s)`` steps, capturing step k (0-based)
    when ``(phase + k + 1) % every == 0`` and handing each filled recorder block
    to ``on_block`` (the caller flushes the last): in blocks through the compiled
    time loop where the stepper has one, step by step otherwise."""
    rec = stepper.recorder
    if getattr(stepper, "tracks_peaks", False):
        rec.advance(dt_s, speeds_m_s, every=every, phase=phase, on_block=on_block)
        return
    for k, v in enumerate(speeds_m_s):
        stepper.step(dt_s, float(v))
        if (phase + k + 1) % every == 0:
            block = rec.capture()
            if block is not None and on_block is not None:
                on_block(block)


def _emit(block, full_rate: list[Sink], outputs: list[Sink], every: int, phase: int) -> int:
    """Full-rate sinks (the peaks) see every step; output sinks every ``every``-th step (from step 0)."""
    for s in full_rate:
        s.write_block(block)
    n = len(block)
    first = (-phase) % every
    if outputs and first < n:
        sub = block.take(slice(first, None, every))
        for s in outputs:
            s.write_block(sub)
    return phase + n


def write_json_atomic(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".partial")
    with open(tmp, "w") as fh:
        json.dump(data, fh, indent=2)
        fh.write("\n")
    os.replace(tmp, path)
