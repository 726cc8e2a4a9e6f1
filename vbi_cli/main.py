"""``vbi``: run scenarios, list them, build FMUs, run campaigns.

Errors a user can fix (a bad scenario, a missing file, a diverging run) end
with one line on stderr and exit status 2; nothing half-written is left behind.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from vbi_core.errors import VbiError
from vbi_core.out_paths import check_output_file


class _Parser(argparse.ArgumentParser):
    """Bad arguments end like every other user error: one line, exit status 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="vbi", description="Train–bridge dynamic interaction (Jin et al., EURODYN 2014).")
    sub = p.add_subparsers(dest="command", required=True)

    sub.add_parser("scenarios", help="list the built-in scenarios")

    r = sub.add_parser("run", help="run a scenario (built-in name or TOML file)")
    r.add_argument("scenario", help="built-in scenario name or path to a scenario TOML file")
    r.add_argument("--out", required=True, help="output folder (created; summary.json, histories.nc, plots)")
    r.add_argument("--duration", type=float, help="simulated time, s (default: until the train has left the bridge)")
    r.add_argument("--dt", type=float, help="time step, s (default: the scenario's)")
    r.add_argument("--seed", type=int, help="irregularity seed (default: the scenario's)")
    r.add_argument("--plots", action="store_true", help="also write PNG plots of the main responses")
    r.add_argument("--mcap", help="also write a ROS 2 MCAP recording to this file")
    r.add_argument("--rerun", help="also write a Rerun .rrd recording to this file")
    r.add_argument("--rosbag", metavar="DIR", help="also write a rosbag2 bag folder (metadata.yaml + MCAP) to DIR")
    r.add_argument("--rerun-connect", metavar="URL",
                   help="also stream to a running Rerun viewer, e.g. rerun+http://127.0.0.1:9876/proxy")
    r.add_argument("--output-rate", type=float, help="rate of the written time histories, Hz (default: the scenario's)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--allow-implausible", action="store_true",
                   help="accept values beyond the plausible ranges (speed, E modulus, spans, modes, run length)")

    m = sub.add_parser("modes", help="print (and plot) the bridge modes of a scenario")
    m.add_argument("scenario")
    m.add_argument("--plots", action="store_true", help="draw the first mode shapes")
    m.add_argument("--out", default=".", help="folder for the plot (default: current folder)")
    m.add_argument("--export", help="write the modes to this file in the neutral mode format")
    m.add_argument("-n", type=int, default=12, help="number of modes to draw (default 12)")

    f = sub.add_parser("fmu", help="FMI co-simulation unit")
    fsub = f.add_subparsers(dest="fmu_command", required=True)
    fb = fsub.add_parser("build", help="build an FMI 2.0 co-simulation FMU from a scenario")
    fb.add_argument("scenario")
    fb.add_argument("--out", required=True, help="path of the .fmu to write")
    fb.add_argument("--fmi-version", choices=("2", "3"), default="2")
    fb.add_argument("--allow-outside-files", action="store_true",
                    help="pack referenced files that lie outside the scenario's folder (refused otherwise)")
    fb.add_argument("--standalone", action="store_true",
                    help="native code only: runs in any FMI host without Python (irregularity from the inputs)")

    c = sub.add_parser("campaign", help="run a campaign of crossings (Monte Carlo, speed sweep) on Dask")
    c.add_argument("campaign", help="built-in campaign name or campaign TOML file")
    c.add_argument("--out", required=True)
    c.add_argument("--samples", type=int)
    c.add_argument("--workers", type=int)
    c.add_argument("--batch", type=int, help="crossings per lockstep batch (default: chosen from the "
                   "crossings and workers; 1: one by one)")
    c.add_argument("--scheduler", help="an existing Dask scheduler: tls://HOST:PORT (certificates from Dask's "
                                       "configuration, docs/campaigns.md) or tcp://HOST:PORT (unauthenticated); "
                                       "default: a local cluster on TLS with temporary credentials")

    rep = sub.add_parser("report", help="a self-contained HTML page of a run or campaign folder")
    rep.add_argument("dir", help="output folder of 'vbi run' or 'vbi campaign'")
    rep.add_argument("--out", help="path of the page (default: DIR/report.html)")

    cmp_ = sub.add_parser("compare", help="run the fast and the detailed wheel–rail models side by side")
    cmp_.add_argument("scenario")
    cmp_.add_argument("--out", required=True)
    cmp_.add_argument("--duration", type=float)
    return p


#: the thread-count variables of the BLAS libraries numpy and scipy may load
_BLAS_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS",
                          "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")


def _single_threaded_blas() -> None:
    """One BLAS thread unless the user chose a count: the solver's matrices are small
    (tens of modes), where a second thread only waits, and the FE eigen-solve runs
    slower with two threads on a loaded two-core machine.  BLAS reads these once,
    when numpy is first imported, so this runs before anything imports numpy."""
    import os

    if not any(os.environ.get(k) for k in _BLAS_THREAD_VARIABLES):
        for k in _BLAS_THREAD_VARIABLES:
            os.environ[k] = "1"


def main(argv: list[str] | None = None) -> int:
    _single_threaded_blas()
    from vbi_core.interrupts import install_signal_handlers

    # every command: SIGTERM like SIGINT, so that a command's clean-ups (its temporaries) run before it ends
    restore = install_signal_handlers()
    try:
        return _dispatch(argv)
    finally:
        restore()


def _dispatch(argv: list[str] | None) -> int:
    args = None
    try:
        args = _parser().parse_args(argv)
        if args.command == "scenarios":
            return _cmd_scenarios()
        if args.command == "run":
            return _cmd_run(args)  # SIGTERM abandons the run, --out left as it was (main's handlers)
        if args.command == "modes":
            from .modes import run_modes

            return run_modes(args)
        if args.command == "fmu":
            _check_fmu_args(args)
            return _optional("fmu.cli", "the FMU builder", args)
        if args.command == "campaign":
            return _optional("campaigns.cli", "campaigns", args)
        if args.command == "report":
            from .report import run_cli as report_cli

            return report_cli(args)
        if args.command == "compare":
            return _optional("vbi_cli.compare", "the model comparison", args)
    except VbiError as exc:
        interrupt = _interrupt_behind(exc)
        if interrupt is not None:
            return _interrupted(interrupt)
        print(f"vbi: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError:
        print("vbi: error: out of memory; make the run smaller (fewer modes, "
              "a shorter --duration, a lower --output-rate)", file=sys.stderr)
        return 2
    except RecursionError:
        print("vbi: error: an input is nested too deeply", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        return _interrupted(exc)
    return 1


def _interrupted(exc: KeyboardInterrupt) -> int:
    from vbi_core.interrupts import Terminated

    what = "terminated" if isinstance(exc, Terminated) else "interrupted"
    print(f"vbi: {what}; no partial output was left", file=sys.stderr)
    return 143 if isinstance(exc, Terminated) else 130


def _interrupt_behind(exc: BaseException) -> KeyboardInterrupt | None:
    """The KeyboardInterrupt (SIGINT, or SIGTERM as vbi raises it) that an error was raised while handling: a
    clean-up the interrupt broke (a file closed under a ``with``'s exit: EBADF, reported as "cannot write")
    must end as the interrupt, not as a problem the user could fix."""
    seen: set[int] = set()
    cause = exc.__context__
    while cause is not None and id(cause) not in seen:
        if isinstance(cause, KeyboardInterrupt):
            return cause
        seen.add(id(cause))
        cause = cause.__context__
    return None


def _optional(module: str, what: str, args) -> int:
    import importlib

    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        raise VbiError(f"{what} is not available here ({exc}); install the project with 'make test' or 'pip install -e .[all]'") from None
    return int(mod.run_cli(args) or 0)


def _check_fmu_args(args) -> None:
    """``vbi fmu build``: an unusable --out or scenario is refused before the build."""
    import os

    from vbi_core.scenario import load_scenario

    out = Path(args.out)
    if out.suffix.lower() != ".fmu":
        raise VbiError(f"--out {out}: an FMU file name ends in .fmu")
    check_output_file("--out", out, "bridge.fmu")
    sc = load_scenario(args.scenario)
    for q in [p for _, p in sc.referenced_files()] + [Path(sc.source)]:
        if out.exists() and q.exists() and os.path.samefile(out, q):
            raise VbiError(f"--out {out} names an input of the scenario ({q}); give another file name")


def _cmd_scenarios() -> int:
    from vbi_core.scenario import describe_builtins

    rows = describe_builtins()
    width = max(len(n) for n, _ in rows)
    for name, desc in rows:
        print(f"{name:<{width}}  {desc}")
    return 0


def _cmd_run(args) -> int:
    from vbi_core.model import prepare
    from vbi_core.netcdf_out import write_netcdf
    from vbi_core.runner import simulate, write_json_atomic
    from vbi_core.scenario import load_scenario

    from .outputs import OutputUnit

    sc = load_scenario(args.scenario, allow_implausible=args.allow_implausible).with_overrides(
        duration_s=args.duration, dt_s=args.dt, seed=args.seed)
    if args.output_rate is not None:
        if not (math.isfinite(args.output_rate) and args.output_rate > 0):
            raise VbiError(f"--output-rate must be a positive number, got {args.output_rate}")
        sc = sc.replace(run=sc.run.replace(output_rate_hz=float(args.output_rate)))
    inputs = [p for _, p in sc.referenced_files()]
    if Path(sc.source).is_file():
        inputs.append(Path(sc.source))
    unit = OutputUnit(args.out, {"--mcap": args.mcap, "--rerun": args.rerun, "--rosbag": args.rosbag}, inputs)
    unit.check()  # an unusable --out, --mcap or --rerun is found before anything is built
    if args.rosbag:  # a bag folder of its own, committed with the run's other outputs (vbi_cli/outputs.py)
        _import_recording("ros2_node.mcap_sink", "rosbag2").check_bag_path(args.rosbag, args.out, args.mcap, args.rerun)
    if args.rerun_connect:
        _import_recording("ros2_node.rerun_sink", "Rerun").check_viewer_url(args.rerun_connect)
    for flag, module in (("--mcap", "ros2_node.mcap_sink"), ("--rerun", "ros2_node.rerun_sink")):
        if getattr(args, flag[2:]):
            _import_recording(module, "MCAP" if flag == "--mcap" else "Rerun")
    _check_size_before_build(sc, unit, args)
    prep = prepare(sc)
    _check_resources(prep, unit, args)
    with unit:
        sinks = []
        if args.mcap:
            sinks.append(_recording_sink("ros2_node.mcap_sink", "McapSink", unit.staged["--mcap"], "MCAP"))
        if args.rerun:
            sinks.append(_recording_sink("ros2_node.rerun_sink", "RerunSink", unit.staged["--rerun"], "Rerun"))
        if args.rosbag:
            sinks.append(_import_recording("ros2_node.mcap_sink", "rosbag2").McapSink(unit.staged["--rosbag"],
                                                                                      rosbag=True))
        if args.rerun_connect:
            sinks.append(_import_recording("ros2_node.rerun_sink", "Rerun").RerunSink(None, connect=args.rerun_connect))
        result = simulate(sc, sinks, progress=not args.quiet, prepared=prep)
        write_json_atomic(unit.stage / "summary.json", result.summary)
        write_netcdf(unit.stage / "histories.nc", result.meta, result.history)
        if args.plots:
            from .plots import plot_run

            plot_run(result, unit.stage)
        unit.commit()
    out = args.out
    s = result.summary
    print(f"{sc.name}: {s['steps']} steps of {s['dt_s']:g} s ({s['duration_s']:.2f} s simulated) in "
          f"{s['wall_time_s']:.2f} s wall, {s['real_time_factor']:.1f}x real time")
    for st in s["bridge"]["stations"]:
        print(f"  {st['name']:>14}: min vertical {st['min_vertical_m'] * 1e3:8.3f} mm, "
              f"max |lateral| {st['max_abs_lateral_m'] * 1e3:7.4f} mm, max |a_z| {st['max_abs_vertical_accel_m_s2']:6.3f} m/s2")
    a = s.get("assessment") or {}
    if a.get("governing"):  # the limit checks of summary.json, in one line
        exceeded = [k for k, c in a["checks"].items() if c["pass"] is False]
        print(f"  limits: {a['governing']} governs at {100 * a['max_utilisation']:.1f} % of its limit; "
              + (f"exceeded: {', '.join(exceeded)}" if exceeded else "every applicable check passes"))
    print(f"  wrote {out}/summary.json, histories.nc" + (", plots" if args.plots else ""))
    return 0


def _available_memory() -> int | None:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError):
        pass
    try:
        import os

        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, AttributeError):
        return None


def _check_size_before_build(sc, unit, args) -> None:
    """A lower bound of what the run holds (histories, the sampled track), from the
    scenario alone: a run that cannot fit is refused before the bridge, the track or
    the contact table is built."""
    from vbi_core.specs import OVERRIDE_HINT

    if sc.run.duration_s is None or sc.run.allow_implausible:
        return  # the run's length follows from the bridge: checked after the build
    n_steps = sc.run.duration_s / sc.dt_s
    every = max(1, int(round(1.0 / (sc.output_rate_hz * sc.dt_s))))
    n_out = n_steps / every + 2
    spans = sc.bridge.params.get("spans_m")
    n_st = len(sc.output.stations) + (len(spans) if isinstance(spans, tuple) else 1)
    per_sample = 8 * (3 + 4 * n_st + 12 * sc.train.cars + 1)
    need = 3 * n_out * per_sample
    irr = sc.irregularity
    if irr.is_random:
        dx = min(0.05, irr.wavelength_min_m / 10.0)
        need += 3 * 9 * 8 * (sc.train.max_speed_m_s * sc.run.duration_s + 30.0) / dx
    avail = _available_memory()
    if avail is not None and need > avail:
        raise VbiError(f"the run would need at least {need / 2**30:.1f} GiB of memory ({n_out:.3g} output samples"
                       f"{' and the sampled track' if irr.is_random else ''}) against {avail / 2**30:.1f} GiB free; "
                       f"shorten --duration or lower --output-rate ({OVERRIDE_HINT})")
    if n_out * per_sample > unit.free_bytes():
        raise VbiError(f"--out {args.out}: the histories need more than {n_out * per_sample / 2**20:.0f} MiB but the "
                       f"disk has {unit.free_bytes() / 2**20:.0f} MiB free; shorten --duration or lower --output-rate")


def _check_resources(prep, unit, args) -> None:
    """Refuse, before the run, a run whose histories would not fit in memory or on disk."""

    from vbi_core.specs import OVERRIDE_HINT, PLAUSIBLE

    meta = prep.meta
    max_steps = PLAUSIBLE["steps"][2]
    if prep.n_steps > max_steps and not prep.scenario.run.allow_implausible:
        raise VbiError(f"the run would take {prep.n_steps} time steps, above the plausible limit of {max_steps}; "
                       f"give a shorter --duration or a larger --dt ({OVERRIDE_HINT})")
    n_st, n_c, n_w, n_m = len(meta.station_names), len(meta.car_names), meta.n_wheelsets, meta.bridge.n_modes
    per_sample = 8 * (3 + 4 * n_st + 7 * n_c + 5 * n_c * n_w + n_m)
    n_out = prep.n_steps // prep.output_every + 2
    held = n_out * per_sample
    avail = _available_memory()
    need = 3 * held  # the samples, stacked once, written once
    if avail is not None and need > avail and not prep.scenario.run.allow_implausible:
        raise VbiError(f"the run would hold {n_out} output samples ({need / 2**30:.1f} GiB) against "
                       f"{avail / 2**30:.1f} GiB of free memory; shorten --duration or lower --output-rate "
                       f"({OVERRIDE_HINT})")
    free = unit.free_bytes()
    if held > free:
        raise VbiError(f"--out {args.out}: the histories need about {held / 2**20:.0f} MiB but the disk has "
                       f"{free / 2**20:.0f} MiB free; shorten --duration or lower --output-rate")


def _import_recording(module: str, what: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise VbiError(f"{what} output needs the ros2_node package and its dependencies ({exc})") from None


def _recording_sink(module: str, cls: str, path: str, what: str):
    import importlib

    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        raise VbiError(f"{what} output needs the ros2_node package and its dependencies ({exc})") from None
    return getattr(mod, cls)(path)


if __name__ == "__main__":
    sys.exit(main())
