"""One crossing of a campaign: build its scenario, run it, flatten its results.

:func:`run_crossing` is what a Dask worker executes.  It never raises: a
crossing that cannot be built or run returns a row with ``status = "failed"``
and the error text, so the campaign goes on.

The run is :func:`vbi_core.runner.simulate` with an index sink that sees every
time step (the deck-acceleration filter and the Sperling index need the
full-rate records) and, for HSLM, a moving-load train in place of the
scenario's.
"""

from __future__ import annotations

import os
import time
import traceback
from dataclasses import dataclass

from vbi_core.model import Prepared, prepare
from vbi_core.runner import simulate
from vbi_core.scenario import Scenario, build_counts

from . import indices as ind

SUMMARY_SCALARS = ("duration_s", "dt_s", "steps")


@dataclass
class CrossingTask:
    """Everything a worker needs for one crossing (small, picklable)."""

    key: str
    case: int
    sample: int
    seed: int
    speed_m_s: float
    params: tuple
    scenario: Scenario  # the campaign's scenario, [set] applied
    fixed_train: str | None
    sperling_band_hz: tuple
    histories: tuple
    limits: tuple


def build_scenario(task: CrossingTask) -> tuple[Scenario, str | None]:
    """The crossing's scenario and the name of its replacement train (or None)."""
    from .spec import crossing_scenario

    return crossing_scenario(task.scenario, task.params, task.seed, task.fixed_train,
                             source=f"{task.scenario.source} [{task.key}]")


def _train(train_name: str | None):
    if not train_name:
        return None
    from .hslm import hslm_train

    return hslm_train(train_name)


def prepare_crossing(sc: Scenario, train_name: str | None = None) -> Prepared:
    """The factory's stepper (vbi_core.model.prepare), with the optional replacement train."""
    return prepare(sc, train=_train(train_name), purpose="a campaign crossing")


def simulate_crossing(sc: Scenario, train_name: str | None = None, keep_history: bool = False,
                      band_hz=(0.5, 40.0)):
    """Run to the end. Returns (summary, meta, full-rate index records, history or None)."""
    res, full = _simulate(sc, train_name, keep_history, band_hz)
    return res.summary, res.meta, full.arrays(), (res.history if keep_history else None)


def _simulate(sc: Scenario, train_name: str | None, keep_history: bool, band_hz):
    """The run of :func:`simulate_crossing`: its RunResult and its full-rate index sink."""
    full = ind.AssessmentSink(band_hz)  # the index records at every step; simulate's assessment uses it too
    prep = prepare_crossing(sc, train_name)
    res = simulate(sc, progress=False, keep_history=keep_history, every_step_sinks=[full], prepared=prep,
                   log=lambda line: None)
    return res, full


def flatten_summary(summary: dict) -> dict:
    """Every peak of summary.json as a column: ``bridge.<station>.<peak>``,
    ``vehicles.<car>.<peak>``, plus duration_s, dt_s, steps, wall_time_s."""
    row: dict = {}
    for k in SUMMARY_SCALARS:
        row[k] = summary[k]
    for st in summary["bridge"]["stations"]:
        for k, v in st.items():
            if k not in ("name", "x_m"):
                row[f"bridge.{st['name']}.{k}"] = _num(v)
    for veh in summary["vehicles"]:
        for k, v in veh.items():
            if k != "name":
                row[f"vehicles.{veh['name']}.{k}"] = _num(v)
    return row


def _num(v):
    return float("nan") if v is None else v


def base_row(task: CrossingTask) -> dict:
    row = {"case": task.case, "sample": task.sample, "seed": int(task.seed), "speed_m_s": float(task.speed_m_s),
           "status": "ok", "error": ""}
    for key, value in task.params:
        row[f"param.{key}"] = value
    return row


def run_crossing(task: CrossingTask) -> dict:
    """Run one crossing; returns {"key", "row", "histories"}; never raises."""
    row = base_row(task)
    hist = None
    t0, c0 = time.perf_counter(), time.process_time()
    builds0 = build_counts().get("bridge", 0)
    try:
        sc, train_name = build_scenario(task)
        row["speed_m_s"] = float(sc.speed_m_s)
        res, full = _simulate(sc, train_name, bool(task.histories), task.sperling_band_hz)
        hist = fill_row(row, task, res.summary, full, res.history)
    except Exception as exc:  # the crossing failed; the campaign goes on
        row, hist = failed_row(task, exc), None
    # the worker builds each distinct bridge once (vbi_core.scenario caches it): say whether this one did
    row["bridge_built"] = build_counts().get("bridge", 0) > builds0
    row["worker_pid"] = os.getpid()
    row["wall_time_s"] = time.perf_counter() - t0
    row["cpu_time_s"] = time.process_time() - c0
    return {"key": task.key, "row": row, "histories": hist}


def fill_row(row: dict, task: CrossingTask, summary: dict, full: ind.AssessmentSink, history) -> dict | None:
    """Add a finished crossing's peaks, indices and exceedance flags to ``row``; returns
    the histories the campaign keeps (None when it keeps none).  ``full``: the run's
    full-rate index sink, of band ``task.sperling_band_hz`` (its indices are the ones the
    summary's assessment computed).  Raises KeyError for an unknown history name."""
    row.update(flatten_summary(summary))
    row.update(full.indices(summary))
    row.update(ind.exceedance_flags(row, task.limits))
    want = task.histories
    if not want:
        return None
    names = list(history) if "all" in want else ["time_s", *[w for w in want if w != "time_s"]]
    missing = [w for w in names if w not in history]
    if missing:
        raise KeyError(f"unknown history names {missing}; known: {', '.join(history)}")
    return {w: history[w] for w in names}


def failed_row(task: CrossingTask, exc: Exception) -> dict:
    """The row of a crossing that failed: the error's type and message (its last traceback
    line too where it is not a user error)."""
    row = base_row(task)
    row["status"] = "failed"
    msg = str(exc).strip() or type(exc).__name__
    row["error"] = f"{type(exc).__name__}: {msg}"
    if not _is_user_error(exc):
        row["error"] += " | " + traceback.format_exc(limit=3).strip().splitlines()[-1]
    return row


def _is_user_error(exc: Exception) -> bool:
    from vbi_core.errors import VbiError

    return isinstance(exc, VbiError)


__all__ = ["CrossingTask", "run_crossing", "simulate_crossing", "prepare_crossing", "flatten_summary", "build_scenario"]
