"""Sinks: where the stepper's samples go.  Every sink receives the same
:class:`~vbi_core.stepper.Sample` objects, so every output agrees.

A sink has ``open(meta)``, ``write(sample)`` and ``close(ok)``.  This module has
the in-memory sink and the peak tracker behind ``summary.json``; file formats
live in their own modules (``netcdf_out``; MCAP and Rerun outside the core).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .bridge.modal import ModalBridge
from .record import SAMPLE_FIELDS, Sample, SampleBlock

SAMPLE_ARRAYS = tuple(f for f in SAMPLE_FIELDS if f not in ("time_s", "position_m", "speed_m_s"))


@dataclass
class RunMeta:
    """What a sink needs to know about a run before the first sample."""

    scenario: str
    dt_s: float
    output_dt_s: float
    duration_s: float
    bridge: ModalBridge
    car_names: tuple[str, ...]
    car_has_carbody: tuple[bool, ...]
    car_has_contact: tuple[bool, ...]
    car_has_dofs: tuple[bool, ...]
    n_wheelsets: int
    wheelset_valid: np.ndarray  # (cars, wheelsets)
    static_wheel_load_N: np.ndarray  # (cars, wheelsets, 2)
    car_lengths_m: tuple[float, ...] = ()
    car_offsets_m: tuple[float, ...] = ()
    attrs: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)  # vbi_core.provenance.provenance(scenario)

    @property
    def station_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.bridge.stations)


class Sink:
    """Receives samples.  Override ``write`` (one sample) and, for speed,
    ``write_block`` (a decimated block of samples, time along axis 0)."""

    #: the Sample fields it reads (None: any); a run whose sinks read no wheel force does not
    #: capture the wheel–rail inputs (vbi_core.record.reads_wheel_forces)
    FIELDS: tuple | None = None

    def open(self, meta: RunMeta) -> None:
        self.meta = meta

    def write(self, sample: Sample) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def write_block(self, block: SampleBlock) -> None:
        for k in range(len(block)):
            self.write(block.row(k))

    def close(self, ok: bool) -> None:
        pass


class MemorySink(Sink):
    """Keeps every sample; ``history()`` stacks them into arrays over time."""

    def open(self, meta: RunMeta) -> None:
        super().open(meta)
        self._rows: dict[str, list] = {k: [] for k in ("time_s", "position_m", "speed_m_s", *SAMPLE_ARRAYS)}

    def write(self, sample: Sample) -> None:
        rows = self._rows
        for key in rows:
            rows[key].append(np.asarray(getattr(sample, key))[None])

    def write_block(self, block: SampleBlock) -> None:
        for key in self._rows:
            a = block.data[key]
            # a view (a decimated or sliced block) would keep the whole full-rate block alive
            self._rows[key].append(a if a.base is None else a.copy())

    def history(self) -> dict[str, np.ndarray]:
        return {k: np.concatenate(v) if v else np.empty(0) for k, v in self._rows.items()}


class PeakTracker(Sink):
    """Running extremes of the responses in ``summary.json`` (sees every step)."""

    def open(self, meta: RunMeta) -> None:
        super().open(meta)
        n_st = len(meta.bridge.stations)
        n_c = len(meta.car_names)
        self.st_min = np.full(n_st, np.inf)
        self.st_max = np.full(n_st, -np.inf)
        self.st_lat = np.zeros(n_st)
        self.st_acc_v = np.zeros(n_st)
        self.st_acc_l = np.zeros(n_st)
        self.cb_v = np.zeros(n_c)
        self.cb_l = np.zeros(n_c)
        self.q_max = np.zeros(n_c)
        self.h_max = np.zeros(n_c)
        self.qp_max = np.zeros(n_c)
        self.unload_max = np.full(n_c, -np.inf)
        self._p0 = meta.static_wheel_load_N

    def merge(self, peaks: dict[str, np.ndarray]) -> None:
        """Fold in peaks kept elsewhere (a stepper's compiled time loop), by attribute
        name as :data:`vbi_core.step_state.PEAKS` lists them."""
        for name, arr in peaks.items():
            mine = getattr(self, name)
            if name == "st_min":
                np.minimum(mine, arr, out=mine)
            elif name in ("st_max", "st_lat", "st_acc_v", "st_acc_l"):
                np.maximum(mine, arr, out=mine)
            else:
                np.fmax(mine, arr, out=mine)

    def write(self, s: Sample) -> None:
        self.write_block(SampleBlock({k: np.asarray(getattr(s, k))[None] for k in ("station_vertical_m", "station_lateral_m",
            "station_vertical_accel_m_s2", "station_lateral_accel_m_s2", "carbody_vertical_accel_m_s2",
            "carbody_lateral_accel_m_s2", "wheel_lateral_N", "wheel_vertical_N")} | {"time_s": np.array([s.time_s])}))

    def write_block(self, b: SampleBlock) -> None:
        d = b.data
        np.minimum(self.st_min, d["station_vertical_m"].min(axis=0), out=self.st_min)
        np.maximum(self.st_max, d["station_vertical_m"].max(axis=0), out=self.st_max)
        np.maximum(self.st_lat, np.abs(d["station_lateral_m"]).max(axis=0), out=self.st_lat)
        np.maximum(self.st_acc_v, np.abs(d["station_vertical_accel_m_s2"]).max(axis=0), out=self.st_acc_v)
        np.maximum(self.st_acc_l, np.abs(d["station_lateral_accel_m_s2"]).max(axis=0), out=self.st_acc_l)
        with np.errstate(all="ignore"), _quiet():
            np.fmax(self.cb_v, np.nanmax(np.abs(d["carbody_vertical_accel_m_s2"]), axis=0), out=self.cb_v)
            np.fmax(self.cb_l, np.nanmax(np.abs(d["carbody_lateral_accel_m_s2"]), axis=0), out=self.cb_l)
            q = np.abs(d["wheel_lateral_N"])
            p = d["wheel_vertical_N"]
            np.fmax(self.q_max, np.nanmax(q, axis=(0, 2, 3)), out=self.q_max)
            np.fmax(self.h_max, np.nanmax(np.abs(d["wheel_lateral_N"].sum(axis=3)), axis=(0, 2)), out=self.h_max)
            qp = np.where(p > 0, q / p, np.where(np.isnan(p), np.nan, np.inf))
            unload = (self._p0[None] - p) / self._p0[None]
            np.fmax(self.qp_max, np.nanmax(qp, axis=(0, 2, 3)), out=self.qp_max)
            np.fmax(self.unload_max, np.nanmax(unload, axis=(0, 2, 3)), out=self.unload_max)


class _quiet:
    """Silences numpy's 'All-NaN slice' warnings (cars without a car body)."""

    def __enter__(self):
        import warnings

        self._ctx = warnings.catch_warnings()
        self._ctx.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        self._ctx.__exit__(*exc)


def _f(x) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


def summary_dict(meta: RunMeta, peaks: PeakTracker, *, steps: int, wall_time_s: float, duration_s: float) -> dict:
    br = meta.bridge
    stations = [
        {
            "name": st.name, "x_m": float(st.x_m),
            "min_vertical_m": _f(peaks.st_min[i]), "max_vertical_m": _f(peaks.st_max[i]),
            "max_abs_lateral_m": _f(peaks.st_lat[i]),
            "max_abs_vertical_accel_m_s2": _f(peaks.st_acc_v[i]), "max_abs_lateral_accel_m_s2": _f(peaks.st_acc_l[i]),
        }
        for i, st in enumerate(br.stations)
    ]
    vehicles = []
    for c, name in enumerate(meta.car_names):
        body = meta.car_has_carbody[c]
        contact = meta.car_has_contact[c]
        vehicles.append({
            "name": name,
            "max_abs_carbody_vertical_accel_m_s2": _f(peaks.cb_v[c]) if body else None,
            "max_abs_carbody_lateral_accel_m_s2": _f(peaks.cb_l[c]) if body and contact else None,
            "max_abs_wheel_lateral_force_N": _f(peaks.q_max[c]) if contact else None,
            "max_abs_axle_lateral_force_N": _f(peaks.h_max[c]) if contact else None,
            "max_derailment_coefficient": _f(peaks.qp_max[c]) if contact else None,
            "max_wheel_unloading_ratio": _f(peaks.unload_max[c]) if meta.car_has_dofs[c] else None,
        })
    return {
        "scenario": meta.scenario,
        "duration_s": float(duration_s),
        "dt_s": float(meta.dt_s),
        "steps": int(steps),
        "wall_time_s": float(wall_time_s),
        "real_time_factor": float(duration_s / wall_time_s) if wall_time_s > 0 else None,
        "bridge": {
            "name": br.name,
            "length_m": float(br.length_m),
            "modes": [{"omega_rad_s": float(w), "frequency_hz": float(w / (2 * np.pi)), "kind": k,
                       "damping_ratio": float(z)} for w, k, z in zip(br.omega_rad_s, br.kinds, br.damping_ratio)],
            "stations": stations,
        },
        "vehicles": vehicles,
        "provenance": dict(meta.provenance),
    }
