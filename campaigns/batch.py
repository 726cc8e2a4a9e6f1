"""Crossings of a campaign in lockstep batches.

Crossings that share train, bridge and speed history and differ only in their
irregularity (a Monte Carlo campaign's samples of one case) run together in one
:class:`vbi_core.lockstep.LockstepBatch`: one position update, one Φ gather and
one factorisation of the bridge matrix for all of them.  Every crossing still
gets its own row, as :func:`campaigns.crossing.run_crossing` makes it (each
sample's numbers are its single run's to round-off, 1e-9 relative: the batch does
its products for all samples at once), so the resumable parquet
parts are unchanged: a batch writes its crossings' parts when it finishes, and a
batch killed before that runs again on resume, to the same rows.

:func:`run_batch` is what a Dask worker executes for a batch; it never raises.
Anything a batch cannot take (the numpy path, the detailed model, a
replacement train, crossings that turn out to differ) runs crossing by crossing.
"""

from __future__ import annotations

import math
import os
import time

from vbi_core.scenario import build_counts

from . import indices as ind
from .crossing import (
    CrossingTask,
    base_row,
    build_scenario,
    failed_row,
    fill_row,
    prepare_crossing,
    run_crossing,
)

__all__ = ["batch_key", "group_tasks", "default_batch_size", "run_batch"]

#: the largest batch formed by default: the lockstep kernel holds a product's columns in 8-wide
#: vectors, two or three to a pass over the shared matrices; on paper-2014 (Xeon, 2 MB L2) the
#: µs per sample-step were 9.4 / 9.8 / 7.7 / 8.6 / 8.2 / 9.5 for 8 / 12 / 16 / 20 / 24 / 32
#: samples (past the caches from 20 on)
MAX_BATCH = 16


def batch_key(task: CrossingTask) -> tuple:
    """Tasks with the same key may share a batch (they differ in the seed only)."""
    return (task.case, task.speed_m_s, task.params, task.fixed_train, task.sperling_band_hz, task.histories,
            task.limits, task.scenario)


def default_batch_size(n_tasks: int, workers: int) -> int:
    """Enough batches to keep every worker busy, at most MAX_BATCH crossings each."""
    return max(1, min(MAX_BATCH, math.ceil(n_tasks / max(1, workers))))


def group_tasks(tasks: list[CrossingTask], size: int) -> list[list[CrossingTask]]:
    """Consecutive groups of at most ``size`` compatible tasks, in the order given."""
    groups: dict[tuple, list[list[CrossingTask]]] = {}
    order: list[list[CrossingTask]] = []
    for t in tasks:
        open_groups = groups.setdefault(batch_key(t), [])
        if not open_groups or len(open_groups[-1]) >= size or size <= 1:
            g: list[CrossingTask] = []
            open_groups.append(g)
            order.append(g)
        open_groups[-1].append(t)
    return order


def run_batch(tasks: list[CrossingTask]) -> list[dict]:
    """Run the crossings of ``tasks`` together; one result of ``run_crossing``'s form each."""
    if len(tasks) == 1:
        return [run_crossing(tasks[0])]
    try:
        return _lockstep(tasks)
    except _NotBatchable:
        return [run_crossing(t) for t in tasks]


class _NotBatchable(Exception):
    pass


def _lockstep(tasks: list[CrossingTask]) -> list[dict]:
    from vbi_core.lockstep import BatchUnavailable, simulate_lockstep

    t0, c0 = time.perf_counter(), time.process_time()
    builds0 = build_counts().get("bridge", 0)
    try:
        made = [build_scenario(t) for t in tasks]
        if any(train for _, train in made):
            raise _NotBatchable
        preps = [prepare_crossing(sc, None) for sc, _ in made]
    except _NotBatchable:
        raise
    except Exception:  # a crossing that cannot be built: each one reports its own error
        raise _NotBatchable from None
    sinks = [[ind.AssessmentSink(t.sperling_band_hz)] for t in tasks]
    try:
        results = simulate_lockstep(preps, every_step_sinks=sinks, keep_history=any(bool(t.histories) for t in tasks),
                                    log=lambda line: None)
    except BatchUnavailable:
        raise _NotBatchable from None
    built = build_counts().get("bridge", 0) > builds0
    wall = (time.perf_counter() - t0) / len(tasks)
    cpu = (time.process_time() - c0) / len(tasks)
    out = []
    for k, (task, (sc, _), sink, res) in enumerate(zip(tasks, made, sinks, results)):
        if isinstance(res, Exception):
            # a failed sample runs again alone: its row then names the step, car and wheelset as a single run does
            out.append(run_crossing(task))
        else:
            # the batch built its bridge (if at all) once: the first crossing says so
            out.append(_row(task, sc, sink[0], res, built and k == 0, wall, cpu))
    return out


def _row(task, sc, full_sink, res, built: bool, wall: float, cpu: float) -> dict:
    """The row run_crossing makes, from a lockstep result."""
    row = base_row(task)
    hist = None
    try:
        row["speed_m_s"] = float(sc.speed_m_s)
        hist = fill_row(row, task, res.summary, full_sink, res.history)
    except Exception as exc:  # the crossing failed; the campaign goes on
        row, hist = failed_row(task, exc), None
    row["bridge_built"] = built
    row["worker_pid"] = os.getpid()
    row["wall_time_s"] = wall
    row["cpu_time_s"] = cpu
    return {"key": task.key, "row": row, "histories": hist}
