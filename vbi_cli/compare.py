"""``vbi compare NAME_OR_FILE --out DIR [--duration S]``: the paper's comparison.

Runs the scenario with the fast model and with the detailed wheel–rail model
(:mod:`vbi_core.detailed`) on the same bridge, contact table and irregularity
sample, then writes into ``DIR``:

* ``fig09_lateral_displacement.png`` … ``fig13_carbody_vertical_accel.png``:
  the paper's five responses, both models overlaid, and ``comparison.png``
  with all five;
* ``comparison.md``: the table of peaks, differences and correlations, and
  the wall times with their ratio (also printed);
* ``comparison.json``: ``wall_time_fast_s``, ``wall_time_detailed_s``,
  ``speed_ratio``, ``responses[] {name, figure, peak_fast, peak_detailed,
  difference, relative_difference, correlation, ...}``, ``lift_offs[]`` and
  both runs' summaries.

Wheel lift-offs of the detailed model are printed one line each.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

FIGURE_FILES = (
    "fig09_lateral_displacement.png",
    "fig10_vertical_displacement.png",
    "fig11_wheel_rail_lateral_force.png",
    "fig12_carbody_lateral_accel.png",
    "fig13_carbody_vertical_accel.png",
)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _json_safe(obj):
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if np.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def table_lines(cmp_) -> list[str]:
    """The comparison table (markdown) and the timing lines."""
    from vbi_core.detailed.compare import RESPONSES

    units = {key: (unit, factor) for key, _, _, unit, factor in RESPONSES}
    lines = [
        f"# {cmp_.scenario.name}: fast model vs detailed wheel–rail model",
        "",
        f"Station: {cmp_.station_name}; car 1; leading wheelset (left wheel). {cmp_.fast.summary['steps']} steps of "
        f"{cmp_.fast.summary['dt_s']:g} s ({cmp_.fast.summary['duration_s']:.2f} s simulated).",
        "",
        "| response | figure | peak fast | peak detailed | difference | rel. difference | correlation |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in cmp_.responses:
        unit, f = units[r["name"]]
        lines.append(
            f"| {r['title']} [{unit}] | {r['figure']} | {r['signed_peak_fast'] * f:+.4g} | "
            f"{r['signed_peak_detailed'] * f:+.4g} | {r['difference'] * f:+.3g} | "
            f"{100 * r['relative_difference']:+.1f} % | {r['correlation']:.4f} |")
    lines += ["", "Peaks are the values of largest magnitude; the differences are those of the magnitudes "
                  "(detailed − fast), relative to the fast model's."]
    model = cmp_.detailed.summary.get("model", {})
    lines += [
        "",
        f"Wall time (time stepping): fast {cmp_.wall_time_fast_s:.2f} s ({cmp_.fast.stepper.kernel} kernel), "
        f"detailed {cmp_.wall_time_detailed_s:.2f} s: the fast model is {cmp_.speed_ratio:.1f}x faster "
        f"(the paper: about 60x).",
        f"Detailed model: tolerance {model.get('tolerance', float('nan')):g} on the relative change of the interface "
        f"forces, {model.get('mean_iterations', float('nan')):.2f} iterations per step on average "
        f"(at most {model.get('max_iterations')}), creep '{model.get('creep')}', saturation '{model.get('saturation')}', "
        f"mu = {model.get('friction_coefficient')}.",
        f"Wheel lift-offs (detailed model): {len(cmp_.detailed.stepper.lift_offs)}.",
    ]
    return lines


def plot_comparison(cmp_, out_dir: Path) -> list[Path]:
    """One PNG per response (both models overlaid) and one with all five."""
    from vbi_core.detailed.compare import RESPONSES, response_series

    plt = _plt()
    hf, hd = cmp_.fast.history, cmp_.detailed.history
    tf, td = hf["time_s"], hd["time_s"]
    sf, sd = response_series(hf, cmp_.station_index), response_series(hd, cmp_.station_index)
    written = []
    fig_all, axes = plt.subplots(5, 1, figsize=(9, 14), sharex=True)
    for (key, fig_no, title, unit, factor), fname, ax_all in zip(RESPONSES, FIGURE_FILES, axes):
        fig, ax = plt.subplots(figsize=(8, 3.6))
        for a in (ax, ax_all):
            a.plot(td, sd[key] * factor, lw=0.8, color="tab:red", label="Detailed model")
            a.plot(tf, sf[key] * factor, lw=0.8, color="tab:blue", ls="--", label="Present (fast) model")
            a.set_ylabel(f"[{unit}]")
            a.grid(alpha=0.3)
        ax.set_title(f"{fig_no}: {title}\n{cmp_.scenario.name}" + (f", {cmp_.station_name}" if "span" in key else ""),
                     fontsize=10)
        ax.set_xlabel("Time / s")
        ax.legend(loc="upper right", fontsize=8)
        fig.tight_layout()
        path = out_dir / fname
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
        ax_all.set_title(f"{fig_no}: {title}", fontsize=9)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("Time / s")
    fig_all.suptitle(f"{cmp_.scenario.name}: fast vs detailed wheel–rail model "
                     f"(speed ratio {cmp_.speed_ratio:.1f}x)", fontsize=11)
    fig_all.tight_layout()
    path = out_dir / "comparison.png"
    fig_all.savefig(path, dpi=100)
    plt.close(fig_all)
    written.append(path)
    return written


def run_cli(args) -> int:
    from vbi_core.detailed.compare import compare_models
    from vbi_core.scenario import load_scenario

    from .outputs import OutputUnit

    sc = load_scenario(args.scenario).with_overrides(duration_s=getattr(args, "duration", None))
    inputs = [p for _, p in sc.referenced_files()] + ([Path(sc.source)] if Path(sc.source).is_file() else [])
    # the outputs are one unit, committed when complete (vbi_cli/outputs.py); --out is checked before the run
    unit = OutputUnit(args.out, inputs=inputs, own=("comparison.json", "comparison.md"), own_suffixes=(".png",))
    unit.check()  # SIGTERM abandons the unit like SIGINT (vbi_cli.main installs the handlers)
    with unit:
        cmp_ = compare_models(sc, progress=not getattr(args, "quiet", False), log=print)
        lines = table_lines(cmp_)
        with open(unit.stage / "comparison.json", "w") as fh:
            json.dump(_json_safe(cmp_.as_dict()), fh, indent=2)
            fh.write("\n")
        (unit.stage / "comparison.md").write_text("\n".join(lines) + "\n")
        plot_comparison(cmp_, unit.stage)
        unit.commit()
    out = args.out
    for line in lines[2:]:
        print(line)
    print(f"  wrote {out}/comparison.json, comparison.md, comparison.png and {len(FIGURE_FILES)} figures")
    return 0
