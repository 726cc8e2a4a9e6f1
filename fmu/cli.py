"""``vbi fmu build SCENARIO --out PATH.fmu [--fmi-version 2|3] [--standalone]`` (called by vbi_cli)."""

from __future__ import annotations

from pathlib import Path

from vbi_core.errors import VbiError

from .build import FmuBuildError, build_bridge_fmu


def run_cli(args) -> int:
    """Build the bridge FMU of ``args.scenario`` into ``args.out``; returns 0.

    User errors (an unusable scenario, a missing builder package, a bad --out)
    are raised as ``VbiError``; the vbi CLI prints them as one line."""
    command = getattr(args, "fmu_command", "build")
    if command != "build":
        raise VbiError(f"unknown 'vbi fmu' command {command!r}")
    version = str(getattr(args, "fmi_version", None) or "2")
    standalone = bool(getattr(args, "standalone", False))
    build = build_bridge_fmu
    if standalone:
        from .standalone.build import build_standalone_fmu as build
    try:
        path = build(args.scenario, args.out, fmi_version=version,
                     allow_outside_files=bool(getattr(args, "allow_outside_files", False)))
    except FmuBuildError:
        raise
    except OSError as exc:
        raise FmuBuildError(f"cannot write {args.out}: {exc}") from None
    size_kib = Path(path).stat().st_size / 1024
    kind = "standalone (native code, no Python needed) " if standalone else ""
    print(f"wrote {path} (FMI {version}.0 {kind}co-simulation, {size_kib:.0f} KiB); inputs speed_m_s and "
          f"irregularity_*_m, see docs/fmu.md")
    return 0
