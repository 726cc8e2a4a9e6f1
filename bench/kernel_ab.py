"""A/B of two builds of the step kernel in one process (a developer's tool, not part of `make bench`).

    python bench/kernel_ab.py A.so B.so [single|batch]

Builds two steppers of paper-2014 (or ``$SCEN``), each bound to one library, runs both onto
the bridge, then advances them in turn over the same stretches of the crossing (A first in
even rounds, B first in odd ones) and prints the medians and the median of the per-round
ratios B/A.  The pairs see the same minute of a shared machine, whose speed drifts by up to
1.4x between minutes: only ratios taken this way are tight enough to judge a 5 % change.
Build a library with the flags of ckernel._arch_flags, e.g.
``cc -O3 -fPIC -shared -std=c99 -fopenmp-simd -funroll-loops -march=x86-64-v4
-mtune=skylake-avx512 -ffp-contract=fast -o B.so vbi_core/_kernel.c -lm``.
Environment: CPU (core to pin, 0), REP (rounds, 12), NS (batch samples, 8), EVERY (a batch's capture
interval in steps; default the output rate — 1 captures every step, as a campaign's assessment does)."""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vbi_core import ckernel  # noqa: E402
from vbi_core.lockstep import LockstepBatch  # noqa: E402
from vbi_core.model import prepare  # noqa: E402
from vbi_core.scenario import load_scenario  # noqa: E402


def _bound_to(library: str):
    """Make the next steppers load ``library`` (ckernel loads one library per process and caches it)."""
    ckernel._LIB, ckernel._LIB_TRIED = None, False
    ckernel._library_path = lambda: Path(library)
    ckernel._trusted = lambda path: True  # the developer's own build


def _runner(library: str, sc, mode: str, samples: int):
    _bound_to(library)
    dt, v = sc.dt_s, sc.speed_at(0.0)
    if mode == "single":
        prep = prepare(sc)
        rec = prep.stepper.recorder
        assert prep.stepper.kernel == "c", f"{library} did not load"
        rec.advance(dt, np.full(3000, v), every=prep.output_every)  # onto the bridge
        return lambda n: rec.advance(dt, np.full(n, v), every=prep.output_every), 1
    preps = [prepare(sc.with_value("irregularity.seed", 100 + s)) for s in range(samples)]
    batch = LockstepBatch([p.stepper for p in preps])
    batch.restart_peaks()
    batch.capture()
    every = int(os.environ.get("EVERY", preps[0].output_every))
    batch.advance(dt, np.full(3000, v), every=every)
    return lambda n: batch.advance(dt, np.full(n, v), every=every), samples


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        print(__doc__)
        return 2
    lib_a, lib_b = argv[0], argv[1]
    mode = argv[2] if len(argv) > 2 else "single"
    os.sched_setaffinity(0, {int(os.environ.get("CPU", "0"))})
    sc = load_scenario(os.environ.get("SCEN", "paper-2014")).with_overrides(duration_s=60.0)
    samples = int(os.environ.get("NS", "8"))
    run_a, per_a = _runner(lib_a, sc, mode, samples)
    run_b, per_b = _runner(lib_b, sc, mode, samples)
    n = 1000 if mode == "single" else 250
    t_a, t_b = [], []
    for r in range(int(os.environ.get("REP", "12"))):
        order = ((run_a, t_a, per_a), (run_b, t_b, per_b))
        for run, times, per in (order if r % 2 == 0 else order[::-1]):
            t0 = time.perf_counter()
            run(n)
            times.append((time.perf_counter() - t0) / n / per * 1e6)
    ratios = [b / a for a, b in zip(t_a, t_b)]
    unit = "us per step" if mode == "single" else "us per sample-step"
    print(f"{mode}: A median {statistics.median(t_a):.1f}, B median {statistics.median(t_b):.1f} {unit}; "
          f"B/A median {statistics.median(ratios):.3f} (range {min(ratios):.3f}-{max(ratios):.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
