"""`make bench`: speed of the solver, measured, never asserted.

Runs each scenario several times on one core (BLAS threads pinned to 1 and the
process pinned to CPU 0 where the OS allows) and prints median wall time,
steps per second and the real-time factor (simulated seconds per wall second),
then a profile of where a step's time goes.  Results also go to
bench-output/bench.json.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import pstats
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


_ALL_CPUS = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None


def _pin_one_core() -> str:
    try:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
        return f"pinned to CPU {min(os.sched_getaffinity(0))}"
    except (AttributeError, OSError):
        return "not pinned"


def _unpin() -> None:
    """Give the process (and the workers it starts) every CPU back."""
    if _ALL_CPUS is not None:
        os.sched_setaffinity(0, _ALL_CPUS)


def time_scenario(name: str, repeats: int, *, kernel: str | None = None, duration_s: float | None = None) -> dict:
    from vbi_core import ckernel
    from vbi_core.runner import simulate
    from vbi_core.scenario import load_scenario

    if kernel is not None:
        os.environ["VBI_KERNEL"] = kernel
        ckernel._LIB_TRIED = False
    sc = load_scenario(name).with_overrides(duration_s=duration_s)
    walls, setups, summary = [], [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = simulate(sc, progress=False)
        total = time.perf_counter() - t0
        walls.append(res.summary["wall_time_s"])  # the stepping loop, outputs included
        setups.append(total - res.summary["wall_time_s"])  # bridge modes, contact table, irregularity
        summary = res.summary
    os.environ.pop("VBI_KERNEL", None)
    ckernel._LIB_TRIED = False
    wall = statistics.median(walls)
    return {
        "scenario": name, "kernel": res.stepper.kernel, "repeats": repeats, "dt_s": summary["dt_s"],
        "steps": summary["steps"], "simulated_s": summary["duration_s"], "median_wall_s": wall,
        "min_wall_s": min(walls), "max_wall_s": max(walls), "steps_per_s": summary["steps"] / wall,
        "real_time_factor": summary["duration_s"] / wall, "modes": len(summary["bridge"]["modes"]),
        "median_setup_s": statistics.median(setups),
        "cars": len(summary["vehicles"]),
    }


def profile_scenario(name: str, duration_s: float | None = None) -> str:
    from vbi_core.runner import simulate
    from vbi_core.scenario import load_scenario

    sc = load_scenario(name).with_overrides(duration_s=duration_s)
    prof = cProfile.Profile()
    prof.enable()
    simulate(sc, progress=False)
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(12)
    return buf.getvalue()


def _extras(quick: bool) -> list[dict]:
    """The other issues' benchmarks, each where its package is installed."""
    out = []

    def section(title, fn):
        print(f"\n{title}")
        try:
            r = fn()
        except ImportError as exc:
            print(f"  skipped: {exc}")
            return
        except Exception as exc:  # a benchmark that breaks should not hide the others
            print(f"  failed: {type(exc).__name__}: {exc}")
            return
        if not isinstance(r, dict):
            r = {"value": r}
        out.append({"benchmark": title, **{k: v for k, v in r.items() if isinstance(v, (int, float, str))}})
        for k, v in r.items():
            if isinstance(v, (int, float, str)):
                print(f"  {k}: {v:.4g}" if isinstance(v, float) else f"  {k}: {v}")

    reps = 2 if quick else 5

    def fmu():
        from fmu.bench import overhead_ratio

        return overhead_ratio("train-simple-span", 3.0, repeats=reps)

    def standalone():
        from fmu.bench import standalone_ratio

        return standalone_ratio("train-simple-span", 3.0, repeats=reps)

    def sinks():
        from ros2_node.bench import sink_overhead

        return sink_overhead("train-simple-span", None, repeats=max(2, reps // 2))

    def playback():
        from ros2_node.bench import playback_figures

        return playback_figures()

    def live():
        from ros2_node.bench import live_headroom

        _pin_one_core()
        return live_headroom("train-simple-span", 6.0)

    def campaigns():
        from campaigns.bench import throughput

        _unpin()  # two workers need two cores
        return throughput("montecarlo-simple-span", 4 if quick else 8, repeats=1 if quick else 3, verbose=False)

    def detailed():
        from vbi_core.detailed.bench import speed_ratio

        _pin_one_core()
        return speed_ratio("paper-2014", 2.0 if quick else 5.0, details=True)

    section("FMU overhead against the direct stepper (train-simple-span, 3 s, 10 ms communication step; bar < 1.5x)", fmu)
    section("standalone FMU (native, no Python) against the Python FMU and the direct native block loop "
            "(train-simple-span, 3 s, 10 ms communication step; goal: faster than the Python FMU, within 1.2x of "
            "the block loop)", standalone)
    section("MCAP + RRD sinks at 100 Hz against the bare run (train-simple-span; bar < 1.3x)", sinks)
    section("vbi-ros2-play of recordings/paper-2014.mcap: /clock to a subscriber in another process at 1x, 5x, 10x "
            "(bar: every message, rate within 10 %, no gap over 100 ms)", playback)
    section("vbi-ros2-live train-simple-span at its default output rate, every topic published, as fast as it goes, "
            "on one core (bar: real-time factor > 1)", live)
    section("campaign throughput, crossings per minute with 1 and 2 workers (bar >= 1.7x)", campaigns)
    section("detailed / fast wall-time ratio (paper-2014, first seconds; the paper reports ~60x)", detailed)
    return out


def _time_loop_figures(quick: bool) -> list[dict]:
    """The time loop against the naive yardstick, lockstep batches, crossings per
    core-minute and the memory of long runs (bench/core_speed.py)."""
    import core_speed as cs

    _pin_one_core()
    reps = 3 if quick else 5
    out = []
    from campaigns.batch import MAX_BATCH

    print(f"\nthe time loop on one core of: {cs.machine()}")
    # the lockstep batch of the size vbi campaign forms by default
    r = cs.interleaved_us_per_step("paper-2014", samples=MAX_BATCH, steps=1500 if quick else 3000, repeats=reps + 2)
    print(f"  paper-2014 ({r['unknowns']} unknowns): naive yardstick {r['yardstick_us_per_step']:.0f} us/step, "
          f"time loop {r['time_loop_us_per_step']:.1f} us/step (output rows and peaks from the kernel): "
          f"{r['ratio_yardstick_over_time_loop']:.0f}x (goal >= 50x)")
    print(f"  lockstep Monte Carlo, {r['samples']} samples: {r['lockstep_us_per_sample_step']:.1f} us per "
          f"sample-step: {r['ratio_yardstick_over_lockstep']:.0f}x the yardstick (goal >= 150x)")
    print(f"  fastest repeats (a quiet core): yardstick {r['best_yardstick_us_per_step']:.0f}, time loop "
          f"{r['best_time_loop_us_per_step']:.1f}, lockstep {r['best_lockstep_us_per_sample_step']:.1f} us/step")
    out.append({"benchmark": "time loop, yardstick, lockstep", "machine": cs.machine(), **r})
    # batches of the size vbi campaign forms for a campaign of many crossings, in turn with the code before
    # issue 11 running the same crossings (its yardstick, measured in this run: bench/pre_issue.py)
    import pre_issue

    cpu = min(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 0
    rounds = 1 if quick else 7  # pairs: a noisy minute moves one pair by up to 1.5x (the median of 7 holds)
    runs, old = [], []
    with pre_issue.OldTree() as tree:
        for _ in range(rounds):
            runs.append(cs.crossings_per_core_minute("montecarlo-paper-2014", samples=2 if quick else MAX_BATCH))
            if tree.error is None:
                try:
                    old.append(tree.crossings_per_core_minute(n=2 if quick else 6, cpu=cpu))
                except (RuntimeError, OSError, ValueError, subprocess.TimeoutExpired) as exc:  # the bench goes on
                    tree.error, old = str(exc), []
    c = dict(runs[-1])
    for key in ("unbatched_crossings_per_core_minute", "batched_crossings_per_core_minute"):
        c[key] = statistics.median(r[key] for r in runs)
        c[key.replace("crossings", "runs_of_crossings")] = [r[key] for r in runs]
    print(f"  montecarlo-paper-2014 crossings ({c['crossing_steps']} steps, rows as the campaign writes them) "
          f"per core-minute, median of {rounds}: {c['unbatched_crossings_per_core_minute']:.2f} one by one, "
          f"{c['batched_crossings_per_core_minute']:.2f} in lockstep batches of {c['batch']}")
    if old and tree.error is None:
        ratios = [r["batched_crossings_per_core_minute"] / o for r, o in zip(runs, old)]
        c.update(pre_issue_commit=pre_issue.PRE_ISSUE, pre_issue_crossings_per_core_minute=old,
                 batched_over_pre_issue=ratios, batched_over_pre_issue_median=statistics.median(ratios))
        print(f"  the code before issue 11 ({pre_issue.PRE_ISSUE}) in turn, the same crossings one by one: "
              + ", ".join(f"{o:.1f}" for o in old) + " per core-minute; batched / pre-issue, pair by pair: "
              + ", ".join(f"{x:.1f}x" for x in ratios) + f" (median {statistics.median(ratios):.1f}x; goal >= 10x)")
    else:
        print(f"  (no pre-issue yardstick: {tree.error}; session 4 measured 27.4-30.5 at {pre_issue.PRE_ISSUE}; "
              "goal >= 10x)")
    out.append({"benchmark": "crossings per core-minute", **c})
    if not quick:
        m = cs.run_memory("paper-2014", 20.0, 80.0)
        print(f"  peak RSS of vbi run paper-2014: {m['peak_rss_20s_MiB']:.0f} MiB for 20 s, "
              f"{m['peak_rss_80s_MiB']:.0f} MiB for 80 s; bound 1.5 x 20 s + extra history "
              f"({m['extra_history_MiB']:.1f} MiB) = {m['bound_MiB']:.0f} MiB: "
              f"{'within' if m['within_bound'] else 'OVER'}")
        out.append({"benchmark": "memory of long runs", **m})
    return out


def _line(r: dict) -> str:
    return (f"{r['scenario']:<20} kernel={r['kernel']:<5} {r['cars']} cars, {r['modes']} modes, dt={r['dt_s']:g} s: "
            f"median {r['median_wall_s']:.3f} s wall for {r['simulated_s']:.2f} s simulated "
            f"({r['steps']} steps; {r['steps_per_s']:,.0f} steps/s; {r['real_time_factor']:.1f}x real time; "
            f"range {r['min_wall_s']:.3f}-{r['max_wall_s']:.3f} s over {r['repeats']} runs; "
            f"set-up before the first step {r['median_setup_s']:.2f} s)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="fewer repeats, skip the numpy-path comparison")
    args = ap.parse_args()
    repeats = 2 if args.quick else args.repeats
    print(f"vbi benchmark, {_pin_one_core()}, python {sys.version.split()[0]}, "
          f"load average {os.getloadavg()[0]:.2f} (timings on a busy machine are inflated)")
    from vbi_core.scenario import builtin_names

    results = []
    for name in ("train-simple-span", "paper-2014"):
        if name not in builtin_names():
            print(f"{name}: not a built-in scenario here, skipped")
            continue
        r = time_scenario(name, repeats)
        results.append(r)
        print(_line(r))
        bar = "meets" if r["real_time_factor"] >= 10 else "MISSES"
        print(f"  bar (>= 10x real time on one core): {bar}")
    results.extend(_time_loop_figures(args.quick))
    if not args.quick:
        r = time_scenario("train-simple-span", 1, kernel="numpy", duration_s=3.0)
        results.append(r)
        print(_line(r) + "   <- numpy reference path, 3 s of the run")
    results.extend(_extras(args.quick))
    _pin_one_core()
    print("\nwhere the time goes (train-simple-span, cProfile, by own time):")
    print(profile_scenario("train-simple-span"))
    out = ROOT / "bench-output"
    out.mkdir(exist_ok=True)
    (out / "bench.json").write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out / 'bench.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
