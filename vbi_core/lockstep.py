"""Crossings in lockstep: N runs that share train, bridge and speed history and
differ only in their irregularity (seed, spectrum, scale) advance together.

Every wheel position is the same in all of them, hence the mode shapes at the
wheels Φ and the bridge matrix ``S = Λ + Σ Φᵀ D Φ`` and its factorisation, and
(same train, dt and speed) the condensed car matrices: the compiled batch loop
(``vbi_advance_batch`` in ``_kernel.c``) updates positions, gathers Φ and
refreshes S once for all samples, and does the products of the solves (the car
products, the Φ products, the solves with the factors of S) for all live
samples at once as matrix–matrix products; the contact, the divergence check,
the Newmark update and the peaks stay per sample.  The sums run in another
order than in a single run, so each sample equals its single run to round-off
(a test holds every output field to 1e-9 of its peak), not to the bit.  A
sample that fails (flange climb, divergence) stops; the others go on.
"""

from __future__ import annotations

import ctypes
import time
from contextlib import ExitStack

import numpy as np

from . import ckernel
from .constants import CREEP_SPEED_FLOOR_M_S, DIVERGENCE_LIMIT
from .errors import SimulationError

__all__ = ["LockstepBatch", "compatible", "BatchUnavailable", "simulate_lockstep"]


class BatchUnavailable(RuntimeError):
    """The steppers cannot run in lockstep (numpy path, different trains, ...)."""


def compatible(a, b) -> bool:
    """Whether two fast steppers share everything but the irregularity."""
    return (a.bridge is b.bridge and a.train is b.train and a.dt_s == b.dt_s and a.speed_m_s == b.speed_m_s
            and a.position_m == b.position_m and a.refresh_steps == b.refresh_steps
            and (a.contact is None) == (b.contact is None) and not a._external and not b._external
            and (a.contact is None or a.contact.table is b.contact.table))


class LockstepBatch:
    """Fast steppers (:class:`vbi_core.stepper.Stepper`) advanced together.

    After construction the steppers share the first one's Φ, its on-bridge flags
    and its factorisation of S (their own copies are no longer written); their
    states, recorders and peaks stay their own."""

    def __init__(self, steppers: list):
        if not steppers:
            raise BatchUnavailable("an empty batch")
        first = steppers[0]
        for st in steppers:
            if st.model_name != "fast" or st.kernel != "c":
                raise BatchUnavailable("lockstep batches need the fast model on the compiled kernel")
            if not compatible(first, st):
                raise BatchUnavailable("the crossings differ in more than their irregularity")
        self.steppers = list(steppers)
        self.failures: dict[int, SimulationError] = {}
        lead = first._kernel
        for st in self.steppers[1:]:
            b = st._kernel
            for name in ("phi", "s_inv", "piv", "on_bridge"):
                b._set(name, lead.keep[name])
            # one set of condensed matrices for all samples (the same train, dt and speeds make
            # the same ones), so that every sample's products read the same few kB; their car-product
            # factors are the system's own for its life (ckernel), so every context points at the lead's
            st._cache = first._cache
            st._cur = first._cur
            b.bind_condensed(first._cur)
        n = len(self.steppers)
        # the samples' irregularity tables side by side, where they share a grid: a wheel's rows of every
        # sample are then one stretch of memory (16 tables apart, the rows were 16 misses)
        tables = [st.track_table for st in self.steppers]
        self._track_lanes = None
        if all(t is not None for t in tables) and len({(t._scale, t._offset, t.n, t.base.shape) for t in tables}) == 1:
            self._track_lanes = np.ascontiguousarray(np.stack([t.base for t in tables], axis=1))
        self._ctx = (ctypes.POINTER(ckernel._Ctx) * n)(*[ctypes.pointer(st._kernel.ctx) for st in self.steppers])
        self._codes = np.zeros(n, dtype=first.buffers.piv.dtype)
        self._scal = np.zeros(5)
        self._counts = np.zeros(3, dtype=first.buffers.piv.dtype)
        #: whether the last advance shared the products among the samples (the kernel steps them one
        #: by one where their contexts differ: correct, but at the cost of as many single runs)
        self.shared_products: bool | None = None
        lib = lead.lib
        lib.vbi_advance_batch.argtypes = [
            ctypes.POINTER(ctypes.POINTER(ckernel._Ctx)), ctypes.c_long, ctypes.c_long, ctypes.c_double,
            ctypes.c_void_p, ctypes.c_long, ctypes.c_double, ctypes.c_int, ctypes.c_double, ctypes.c_double,
            ctypes.c_long, ctypes.c_long, ctypes.c_long, ctypes.c_long, ckernel._DP, ckernel._LP, ckernel._LP,
            ckernel._DP]
        lib.vbi_advance_batch.restype = ctypes.c_long
        self._lib = lib

    def __len__(self) -> int:
        return len(self.steppers)

    def restart_peaks(self) -> None:
        for st in self.steppers:
            st.restart_peaks()

    def capture(self) -> list:
        """Capture the current instant in every recorder; the blocks that filled (or None)."""
        return [st.recorder.capture() for st in self.steppers]

    def advance(self, dt_s: float, speeds_m_s, *, every: int = 1, phase: int = 0, on_block=None) -> None:
        """As :meth:`vbi_core.record.Recorder.advance`, for every sample at once;
        ``on_block(sample, block)`` gets each filled block."""
        speeds = np.ascontiguousarray(speeds_m_s, dtype=float)
        emit = on_block if on_block is not None else (lambda s, b: None)
        sts = self.steppers
        lead = sts[0]
        done, n = 0, len(speeds)
        while done < n:
            same = min(st.chunk_length(dt_s, speeds[done:]) for st in sts)
            for s, st in enumerate(sts):
                rows = st.recorder._rows
                if rows.n and rows.system is not st.current_system:
                    emit(s, st.recorder.flush())
                rows.system = st.current_system
                if st._kernel.bound is not st.current_system:
                    st._kernel.bind_condensed(st.current_system)
            end = done + same
            while done < end:
                rows0 = lead.recorder._rows
                scal = self._scal
                scal[:] = (lead.time_s, lead.position_m, lead.speed_m_s, lead.since_refresh, float(lead.s_inv_valid))
                chunk = speeds[done:end]
                before = self._codes.copy()
                self._lib.vbi_advance_batch(
                    self._ctx, len(sts), len(chunk), dt_s, chunk.ctypes.data, lead.refresh_steps,
                    lead.current_system.speed_ref_m_s, int(lead.contact is not None), DIVERGENCE_LIMIT,
                    CREEP_SPEED_FLOOR_M_S, int(every), int(phase + done), int(rows0.n), int(len(rows0.t)),
                    scal.ctypes.data_as(ckernel._DP), self._counts.ctypes.data_as(ckernel._LP),
                    self._codes.ctypes.data_as(ckernel._LP),
                    None if self._track_lanes is None else self._track_lanes.ctypes.data_as(ckernel._DP))
                steps, written = int(self._counts[0]), int(self._counts[1])
                self.shared_products = bool(self._counts[2])
                for s, st in enumerate(sts):
                    if before[s]:
                        continue
                    failed = self._codes[s] != 0
                    st.since_refresh, st.s_inv_valid = int(scal[3]), bool(scal[4])
                    if failed:
                        self._fail(s, st, int(self._codes[s]), dt_s, speeds, done, steps, every, phase)
                        continue
                    st.time_s, st.position_m, st.speed_m_s = float(scal[0]), float(scal[1]), float(scal[2])
                    st.steps += steps
                    st.dt_s = dt_s
                    st.recorder._rows.n += written
                    if st.recorder._rows.n == st.recorder.block_steps:
                        emit(s, st.recorder.flush())
                        st.recorder._rows.system = st.current_system
                done += steps
                if all(self._codes):
                    return

    def _fail(self, s, st, code, dt_s, speeds, done, steps, every, phase) -> None:
        """Keep a failed sample's error; its state, time and rows stay as at the start of the call."""
        what = {1: "the integration diverged", 2: "the bridge system is singular",
                3: "a wheel climbed the flange past the contact table"}.get(code, f"kernel code {code}")
        self.failures[s] = SimulationError(
            f"{what} between t = {st.time_s:.4f} s and t = {st.time_s + steps * dt_s:.4f} s")

    @property
    def alive(self) -> list[bool]:
        return [not c for c in self._codes]


def simulate_lockstep(preps: list, *, every_step_sinks: list | None = None, keep_history: bool = False,
                      log=None) -> list:
    """:func:`vbi_core.runner.simulate` for crossings in lockstep (``preps``: from
    :func:`vbi_core.model.prepare`, compatible as :class:`LockstepBatch` needs);
    ``every_step_sinks[s]``: the full-rate sinks of sample s.  Returns, per sample,
    its :class:`~vbi_core.runner.RunResult` or the :class:`SimulationError` it failed with."""
    from .assessment import LockstepPeers, assessment_sink
    from .runner import BLOCK_STEPS, RunResult, _emit, speeds_at
    from .sinks import MemorySink, PeakTracker, summary_dict

    batch = LockstepBatch([p.stepper for p in preps])
    n = len(preps)
    sc, lead = preps[0].scenario, preps[0]
    every, n_steps = lead.output_every, lead.n_steps
    memories = [MemorySink() if keep_history else None for _ in range(n)]
    outputs = [[m] if m else [] for m in memories]
    peaks = [PeakTracker() for _ in range(n)]
    full = [list((every_step_sinks or [[]] * n)[s]) for s in range(n)]
    checks = [assessment_sink(full[s]) for s in range(n)]
    for s, p in enumerate(preps):
        for sink in (peaks[s], *full[s], *outputs[s]):
            sink.open(p.meta)
    LockstepPeers.link(checks)  # the samples share positions and the deck grids
    capture_every = 1 if any(full) else every
    phases = [0] * n

    def on_block(s: int, block) -> None:
        if capture_every == 1:
            phases[s] = _emit(block, full[s], outputs[s], every, phases[s])
        else:
            for sink in outputs[s]:
                sink.write_block(block)

    t0 = time.perf_counter()
    with ExitStack() as lean:  # the wheel–rail inputs copied every captured step only where a sink reads them
        for s, p in enumerate(preps):
            lean.enter_context(p.stepper.recorder.capturing_for([*full[s], *outputs[s]]))
        batch.restart_peaks()
        for s, block in enumerate(batch.capture()):
            if block is not None:
                on_block(s, block)
        for k0 in range(0, n_steps, BLOCK_STEPS):
            m = min(BLOCK_STEPS, n_steps - k0)
            batch.advance(sc.dt_s, speeds_at(sc, k0 + 1, m), every=capture_every, phase=k0, on_block=on_block)
            if len(batch.failures) == n:
                break
        wall = (time.perf_counter() - t0) / n
        last = {s: p.stepper.recorder.flush() for s, p in enumerate(preps) if s not in batch.failures}
    results = []
    for s, p in enumerate(preps):
        ok = s not in batch.failures
        if ok:
            if last[s] is not None:
                on_block(s, last[s])
            peaks[s].merge(p.stepper.peaks())
        for sink in (*outputs[s], *full[s], peaks[s]):
            sink.close(ok)
        if not ok:
            results.append(batch.failures[s])
            continue
        summary = summary_dict(p.meta, peaks[s], steps=n_steps, wall_time_s=wall, duration_s=n_steps * sc.dt_s)
        summary.update(p.stepper.summary_extras(log))
        summary["assessment"] = checks[s].assessment(summary)
        results.append(RunResult(summary, memories[s].history() if memories[s] else {}, p.meta, p.stepper))
    return results
