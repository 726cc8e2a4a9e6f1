"""The fast model's step buffers, described once.

The numpy step, the C kernel (``_kernel.c`` through :mod:`vbi_core.ckernel`)
and the recorder (:mod:`vbi_core.record`) share these arrays.  :data:`FIELDS`
is their one description: shape, type, whether the field evolves (it is part
of a saved state) and whether the recorder copies it every step.  The kernel's
context is bound from it by name (``ckernel.KernelBinding``) and a test holds
the ctypes layout and the C struct to it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Field", "FIELDS", "SCALARS", "StepDims", "StepState", "RECORDED", "PEAKS"]


@dataclass(frozen=True)
class StepDims:
    """Sizes of the condensed system."""

    n_cars: int
    n_wheelsets: int  # per car, padded
    n_free: int  # free coordinates per car, padded
    n_modes: int
    n_stations: int = 0  # bridge stations of the outputs (the peaks' size)

    @property
    def n_peaks(self) -> int:  # the packed full-rate peaks (PEAKS)
        return sum(self.n_stations if per == "station" else self.n_cars for _, per, _ in PEAKS)

    @property
    def n_interface(self) -> int:  # per car: (z, roll, y) of each wheelset
        return 3 * self.n_wheelsets

    @property
    def n_state(self) -> int:  # every car's free coordinates, then the modes
        return self.n_cars * self.n_free + self.n_modes

    @property
    def n_recorded(self) -> int:  # the state columns a recorder keeps: each car body's 5 coordinates, then the modes
        return 5 * self.n_cars + self.n_modes

    @property
    def n_in(self) -> int:  # per car: the input vector w of the condensed step (vbi_core.system)
        return 3 * self.n_free + 6 * self.n_interface + 4 * self.n_wheelsets

    def resolve(self, shape: tuple) -> tuple[int, ...]:
        return tuple(d if isinstance(d, int) else int(getattr(self, d)) for d in shape)


@dataclass(frozen=True)
class Field:
    name: str  # attribute of StepState and pointer of the kernel context
    shape: tuple  # ints and StepDims attribute names
    doc: str
    dtype: str = "float64"  # or "long" (C long, the kernel's pivots)
    evolves: bool = True  # saved and restored with the state
    recorded: bool = False  # copied into the recorder's block every captured step
    # the recorder's group: "base" (the deck, the car bodies, the modes) or "wheels" (the wheel–rail
    # forces' inputs, captured only where a sink reads those forces: see record.WHEEL_FIELDS)
    record_group: str = "base"
    # the rows of the leading axis the recorder keeps (None: the whole field) and, where not all, how many
    # columns of the last axis (a StepDims attribute; which ones: vbi_core.record.recorded_columns)
    record_rows: tuple | None = None
    record_cols: str | None = None

    def numpy_dtype(self):
        if self.dtype == "long":
            import ctypes

            return np.int64 if ctypes.sizeof(ctypes.c_long) == 8 else np.int32
        return np.dtype(self.dtype)


FIELDS: tuple[Field, ...] = (
    # no response reads the velocities nor a car's coordinates but its body's: the recorder keeps [q; a] of
    # the car bodies and the modes
    Field("state", (3, "n_state"), "[q; v; a]: every car's free coordinates (car after car), then the modal "
          "coordinates", recorded=True, record_rows=(0, 2), record_cols="n_recorded"),
    Field("z", ("n_cars", "n_wheelsets", 4), "contact remainder of the last evaluation per wheelset: force, yaw "
          "moment, wheelset roll, roll rate (vbi_core.system Z_*)"),
    Field("phi", ("n_cars * n_interface", "n_modes"), "interface mode shapes (z, roll, y per wheelset) at the wheel "
          "positions of the last step"),
    Field("track", ("n_cars * n_interface", 3), "track offset at each interface: value, rate, acceleration (the "
          "irregularity and the convective terms)"),
    Field("u", ("n_cars", "n_interface"), "bridge displacement at each interface after the step", recorded=True,
          record_group="wheels"),
    Field("r", ("n_cars", "n_interface"), "condensed interface load of each car after the step", recorded=True,
          record_group="wheels"),
    Field("ci", ("n_cars", "n_wheelsets", 5), "contact inputs per wheelset: y_r, yaw, y_r rate, yaw rate, track "
          "roll", recorded=True, record_group="wheels"),
    Field("s_inv", ("n_modes", "n_modes"), "S⁻¹, the inverse of S = Λ + Σ ΦᵀDΦ at the last refresh (row-major; a step "
          "solves with it as products)"),
    Field("piv", ("n_modes",), "row pivots of the elimination that formed it (piv[k] >= k; not read by a step)",
          dtype="long"),
    Field("w", ("n_cars", "n_in"), "per-car input vector of the condensed step (scratch)", evolves=False),
    Field("peaks", ("n_peaks",), "full-rate extremes of the summary's responses since the run began, packed as "
          "PEAKS (the kernel's time loop keeps them)"),
)

#: the packed peaks, in order: (name of the sinks.PeakTracker array, one per station or per car, start value)
PEAKS: tuple[tuple[str, str, float], ...] = (
    ("st_min", "station", float("inf")), ("st_max", "station", float("-inf")), ("st_lat", "station", 0.0),
    ("st_acc_v", "station", 0.0), ("st_acc_l", "station", 0.0),
    ("cb_v", "car", 0.0), ("cb_l", "car", 0.0), ("q_max", "car", 0.0), ("h_max", "car", 0.0),
    ("qp_max", "car", 0.0), ("unload_max", "car", float("-inf")),
)


def unpack_peaks(packed: np.ndarray, dims: "StepDims") -> dict[str, np.ndarray]:
    """Views of the packed peaks by name."""
    out, k = {}, 0
    for name, per, _ in PEAKS:
        n = dims.n_stations if per == "station" else dims.n_cars
        out[name] = packed[k:k + n]
        k += n
    return out


def reset_peaks(packed: np.ndarray, dims: "StepDims") -> None:
    views = unpack_peaks(packed, dims)
    for name, _, start in PEAKS:
        views[name][...] = start

#: fields the recorder copies every step, in the kernel's capture order
RECORDED = tuple(f for f in FIELDS if f.recorded)

#: scalars that evolve with the buffers (attributes of the stepper)
SCALARS = ("time_s", "position_m", "speed_m_s", "steps", "dt_s", "since_refresh", "s_inv_valid")


def _shape(dims: StepDims, shape: tuple) -> tuple[int, ...]:
    out = []
    for d in shape:
        if isinstance(d, int):
            out.append(d)
        elif "*" in d:
            a, b = (s.strip() for s in d.split("*"))
            out.append(int(getattr(dims, a)) * int(getattr(dims, b)))
        else:
            out.append(int(getattr(dims, d)))
    return tuple(out)


class StepState:
    """The arrays of :data:`FIELDS`, allocated once; every path writes into them in place."""

    def __init__(self, dims: StepDims):
        self.dims = dims
        for f in FIELDS:
            setattr(self, f.name, np.zeros(_shape(dims, f.shape), dtype=f.numpy_dtype()))

    @staticmethod
    def shape_of(field: Field, dims: StepDims) -> tuple[int, ...]:
        return _shape(dims, field.shape)

    @staticmethod
    def recorded_shape(field: Field, dims: StepDims) -> tuple[int, ...]:
        """The shape of one captured row of ``field`` (its ``record_rows`` of the leading axis, ``record_cols`` of the last)."""
        shape = list(_shape(dims, field.shape))
        if field.record_rows is not None:
            shape[0] = len(field.record_rows)
        if field.record_cols is not None:
            shape[-1] = int(getattr(dims, field.record_cols))
        return tuple(shape)

    def get(self) -> dict[str, np.ndarray]:
        """Copies of the evolving fields."""
        return {f.name: getattr(self, f.name).copy() for f in FIELDS if f.evolves}

    def set(self, saved: dict[str, np.ndarray]) -> None:
        """Restore the evolving fields in place (the kernel keeps pointing at them)."""
        for f in FIELDS:
            if f.evolves:
                getattr(self, f.name)[...] = saved[f.name]
