"""From solver state to responses: the one mapping every output uses.

The stepper's hot loop only copies a few state arrays per step into a block
(:meth:`Recorder.capture`); responses are then computed for the whole block at
once.  A :class:`Sample` is one row of a :class:`SampleBlock`; the in-memory
arrays, NetCDF, MCAP, Rerun and ROS 2 outputs are all made from these.
"""

from __future__ import annotations

from collections.abc import Mapping
from contextlib import contextmanager
from dataclasses import dataclass, fields

import numpy as np

from .constants import CREEP_SPEED_FLOOR_M_S
from .derived import per_object
from .step_state import RECORDED, StepState
from .system import INTERFACE_ROLL, INTERFACE_Y, INTERFACE_Z
from .wheel_rail import WheelRailParameters, contact_forces

CARBODY_COORDS = ("y", "z", "roll", "pitch", "yaw")


@dataclass(frozen=True)
class Sample:
    """Responses at one instant (SI units; axes as in docs/CONVENTIONS.md).

    Wheel forces are those of the rail on the wheel in the track frame: ``P``
    vertical (the wheel load, positive up), ``Q`` lateral (positive to the
    left); index ``[car, wheelset, side]`` with side 0 = left, 1 = right.
    Entries that do not exist (a padded wheelset, a car without a car body) are NaN."""

    time_s: float
    position_m: float  # leading wheelset
    speed_m_s: float
    station_vertical_m: np.ndarray  # [stations] deck centroid, positive up
    station_lateral_m: np.ndarray
    station_vertical_accel_m_s2: np.ndarray
    station_lateral_accel_m_s2: np.ndarray
    carbody_lateral_accel_m_s2: np.ndarray  # [cars] at the car-body CG
    carbody_vertical_accel_m_s2: np.ndarray
    carbody_displacement: np.ndarray  # [cars, 5] y, z, roll, pitch, yaw
    wheel_vertical_N: np.ndarray  # [cars, wheelsets, 2]
    wheel_lateral_N: np.ndarray  # [cars, wheelsets, 2]
    wheelset_relative_lateral_m: np.ndarray  # [cars, wheelsets] y_r
    wheelset_position_m: np.ndarray  # [cars, wheelsets] track coordinate
    modal_displacement: np.ndarray  # [modes]


SAMPLE_FIELDS = tuple(f.name for f in fields(Sample))
_SAMPLE_FIELD_SET = frozenset(SAMPLE_FIELDS)


@dataclass
class SampleBlock:
    """Several consecutive samples: every field of :class:`Sample` with a
    leading time axis."""

    data: dict

    def __len__(self) -> int:
        d = self.data
        return d.n_rows() if isinstance(d, _LazyFields) else len(d["time_s"])

    def take(self, index) -> "SampleBlock":
        """The rows ``index`` (a slice or index array) of this block, as a block."""
        d = self.data
        if isinstance(d, _LazyFields):
            return SampleBlock(d.take(index))
        return SampleBlock({k: v[index] for k, v in d.items()})

    def row(self, k: int) -> Sample:
        d = self.data
        return Sample(**{name: (float(d[name][k]) if d[name].ndim == 1 else d[name][k].copy()) for name in SAMPLE_FIELDS})


class _Rows:
    """Captured steps awaiting their responses: time, position, speed and one array per
    recorded step buffer (:data:`vbi_core.step_state.RECORDED`; its ``record_rows`` only),
    leading axis the row.  ``wheels``: whether the wheel–rail forces' inputs (the fields of
    record group "wheels") are captured too; without them the rows hold None there."""

    def __init__(self, n: int, dims, columns: np.ndarray, wheels: bool = True):
        self.n = 0
        self.system = None  # the condensed matrices the rows were stepped with
        self._dims = dims
        self.columns = columns  # the state columns kept (recorded_columns)
        self.wheels = wheels
        self._allocate(n)

    def _allocate(self, n: int) -> None:
        self.t, self.pos, self.v = np.empty(n), np.empty(n), np.empty(n)
        for f in RECORDED:
            kept = self.wheels or f.record_group != "wheels"
            setattr(self, f.name, np.empty((n, *StepState.recorded_shape(f, self._dims))) if kept else None)

    def hand_over(self) -> dict:
        """The captured rows' arrays (views of the first n rows), for a block to own: the rows
        take new arrays (rebind the kernel's capture to them), so the block needs no copy."""
        n = self.n
        out = {name: getattr(self, name)[:n] for name in ("t", "pos", "v", *self.captured())}
        self._allocate(len(self.t))
        return out

    def captured(self) -> tuple[str, ...]:
        """The recorded fields these rows capture."""
        return tuple(f.name for f in RECORDED if getattr(self, f.name) is not None)

    def copy_from(self, k: int, st) -> None:
        self.t[k], self.pos[k], self.v[k] = st.time_s, st.position_m, st.speed_m_s
        for f in RECORDED:
            dst = getattr(self, f.name)
            if dst is not None:
                src = getattr(st.buffers, f.name)
                if f.record_rows is not None:
                    src = src[list(f.record_rows)]
                dst[k] = src if f.record_cols is None else src[..., self.columns]


def station_shapes(bridge) -> tuple[np.ndarray, np.ndarray]:
    """(stations, modes) vertical and lateral mode shapes at the output stations (read-only:
    made once per bridge, which every crossing of a campaign shares)."""
    return per_object("station_shapes", bridge, _station_shapes)


def _station_shapes(bridge) -> tuple[np.ndarray, np.ndarray]:
    br = bridge
    xs = np.array([s.x_m for s in br.stations], dtype=float)
    vertical = np.array(
        [np.interp(xs, br.x_m, br.vertical[:, n]) for n in range(br.n_modes)]).T.reshape(len(xs), br.n_modes)
    lateral = np.array(
        [np.interp(xs, br.x_m, br.lateral[:, n]) for n in range(br.n_modes)]).T.reshape(len(xs), br.n_modes)
    return vertical, lateral


def recorded_columns(lay, slots: np.ndarray, mode_columns: np.ndarray) -> np.ndarray:
    """(5 c + N,) the state columns a recorder keeps (StepDims.n_recorded): each car body's coordinates
    (CARBODY_COORDS; a car without one repeats its first column, which no response reads), then the modes in
    the bridge's order (``mode_columns``: the state's modal column of each, Stepper.mode_columns)."""
    n_c, n_f = lay.n_cars, lay.n_free
    cars = np.arange(n_c)[:, None] * n_f
    body = (cars + np.where(slots >= 0, slots, 0)).ravel()
    return np.concatenate([body, n_c * n_f + np.asarray(mode_columns)]).astype(np.int64)


def carbody_slots(lay) -> np.ndarray:
    """(cars, 5) index of each car body coordinate (CARBODY_COORDS) among its car's free coordinates, -1 none."""
    slots = np.full((lay.n_cars, 5), -1, dtype=int)
    for c, av in enumerate(lay.assembled):
        if av.vehicle.carbody:
            for k, coord in enumerate(CARBODY_COORDS):
                slots[c, k] = lay.slot(c, f"{av.vehicle.carbody}.{coord}")
    return slots


#: captured steps per block: a block's responses are a few numpy calls whatever its length, so longer
#: blocks spend less per step (paper-2014, crossings per core-minute against 512: 1.058 / 1.044 for 1024 /
#: 2048 in lockstep batches of 16, 1.033 / 1.051 one by one; medians of 6 pairs), up to where a block's
#: rows (~220 doubles each) leave the caches; every consumer that needs rows sooner flushes (the FMU, the live node)
BLOCK_ROWS = 1024


class Recorder:
    """Collects the state of consecutive steps and turns them into samples.

    It reads the stepper's shared buffers (``stepper.buffers``) and public
    attributes only; with the C kernel the kernel itself copies each step's
    buffers into the block (``stepper.kernel_capture``)."""

    def __init__(self, stepper, block_steps: int = BLOCK_ROWS):
        self.st = stepper
        lay = stepper.layout
        br = stepper.bridge
        self.block_steps = block_steps
        self.station_vertical, self.station_lateral = station_shapes(br)
        self.carbody_slots = carbody_slots(lay)
        self.columns = recorded_columns(lay, self.carbody_slots, stepper.mode_columns)
        self._rows = _Rows(block_steps, stepper.dims, self.columns)
        self._capture_c = stepper.kernel_capture(self._rows) if block_steps > 1 else None

    @property
    def wheels(self) -> bool:
        """Whether the blocks carry the wheel–rail forces (:data:`WHEEL_FIELDS`)."""
        return self._rows.wheels

    @contextmanager
    def capturing_for(self, sinks):
        """Within: capture the wheel–rail forces' inputs only if one of ``sinks`` may read a wheel
        force (:func:`reads_wheel_forces`); after, the default again (unless rows wait: a failed run)."""
        self.capture_wheels(reads_wheel_forces(sinks))
        try:
            yield self
        finally:
            if not self._rows.n:
                self.capture_wheels(True)

    def capture_wheels(self, on: bool) -> None:
        """Capture the wheel–rail forces' inputs (the default) or not: a run whose sinks read
        none of :data:`WHEEL_FIELDS` (a campaign's assessment) saves their copy every step.
        Set between blocks (no rows waiting)."""
        rows = self._rows
        if rows.wheels == bool(on):
            return
        if rows.n:
            raise RuntimeError("the recorder has rows waiting: flush it first")
        rows.wheels = bool(on)
        rows._allocate(len(rows.t))
        if self._capture_c is not None:
            self._capture_c = self.st.kernel_capture(rows)

    def capture(self) -> SampleBlock | None:
        """Store the stepper's current step; returns a block when one is full."""
        st, rows = self.st, self._rows
        out = None
        if rows.system is not None and st.current_system is not rows.system:
            out = self.flush()  # the interface matrices changed: finish the block with the old ones
        rows.system = st.current_system
        k = rows.n
        if self._capture_c is not None:
            rows.t[k], rows.pos[k], rows.v[k] = st.time_s, st.position_m, st.speed_m_s
            self._capture_c(k)
        else:
            rows.copy_from(k, st)
        rows.n = k + 1
        if rows.n == self.block_steps:
            full = self.flush()
            return full if out is None else _concat(out, full)
        return out

    def advance(self, dt_s: float, speeds_m_s, *, every: int = 1, phase: int = 0, on_block=None) -> None:
        """Advance the stepper ``len(speeds_m_s)`` steps of ``dt_s`` (step k reaching
        ``speeds_m_s[k]``) in blocks, capturing step k (0-based) when ``(phase + k + 1)
        % every == 0``; ``on_block(block)`` gets every block filled on the way (the
        caller flushes the last).  With the compiled kernel one call advances a block;
        otherwise the steps run one by one, as :meth:`capture` after each."""
        speeds = np.ascontiguousarray(speeds_m_s, dtype=float)
        st, rows = self.st, self._rows
        emit = on_block if on_block is not None else (lambda block: None)
        if self._capture_c is None:
            for k in range(len(speeds)):
                st.step(dt_s, float(speeds[k]))
                if (phase + k + 1) % every == 0:
                    block = self.capture()
                    if block is not None:
                        emit(block)
            return
        done, n = 0, len(speeds)
        while done < n:
            same = st.chunk_length(dt_s, speeds[done:])  # steps that share one condensed system
            if rows.n and rows.system is not st.current_system:
                emit(self.flush())  # the interface matrices change: finish the block with the old ones
            rows.system = st.current_system
            end = done + same
            while done < end:
                steps, written = st.advance_rows(dt_s, speeds[done:end], rows, every=every, phase=phase + done)
                rows.n += written
                done += steps
                if rows.n == self.block_steps:
                    emit(self.flush())
                    rows.system = st.current_system

    def flush(self) -> SampleBlock | None:
        rows = self._rows
        if rows.n == 0:
            return None
        block = SampleBlock(_LazyFields(self, rows.hand_over(), rows.system))
        rows.n = 0
        rows.system = None
        if self._capture_c is not None:
            self._capture_c = self.st.kernel_capture(rows)
        return block

    def single(self) -> Sample:
        """The current instant as a sample, without disturbing a block in progress."""
        one = _Rows(1, self.st.dims, self.columns)
        one.system = self.st.current_system
        one.copy_from(0, self.st)
        one.n = 1
        return SampleBlock(_LazyFields(self, one.hand_over(), one.system)).row(0)

    def _base(self, d: dict, sys_, key: str) -> dict:
        """The field ``key`` of everything but the wheel forces (with those made from the same
        products): time, position, the deck, the car bodies, the modes.  Each on its own, so
        that a sink that reads a few fields at full rate pays for those only."""
        lay = self.st.layout
        state = d["state"]  # [q; a] of the car bodies (5 per car) and the modes: recorded_columns
        n_c = lay.n_cars
        n_cb = 5 * n_c
        if key in ("time_s", "position_m", "speed_m_s"):
            return {"time_s": d["t"], "position_m": d["pos"], "speed_m_s": d["v"]}
        if key == "wheelset_position_m":
            x = d["pos"][:, None, None] + lay.wheelset_offsets_m[None]
            return {key: np.where(lay.wheelset_valid[None], x, np.nan)}
        if key == "modal_displacement":
            return {key: state[:, 0, n_cb:].copy()}
        if key.startswith("station_"):
            row = 1 if key.endswith("accel_m_s2") else 0
            shapes = self.station_lateral if "_lateral_" in key else self.station_vertical
            return {key: state[:, row, n_cb:] @ shapes.T}
        # the car bodies: displacements (row 0) or both accelerations (row 1)
        row = 0 if key == "carbody_displacement" else 1
        out = state[:, row, :n_cb].reshape(-1, n_c, 5)
        out = np.where(self.carbody_slots[None] >= 0, out, np.nan)
        if row == 0:
            return {key: out}
        return {"carbody_lateral_accel_m_s2": out[..., 0], "carbody_vertical_accel_m_s2": out[..., 1]}

    def _wheels(self, d: dict, sys_) -> dict:
        """The wheel–rail forces and the wheelsets' lateral shift: the costly part."""
        st, lay = self.st, self.st.layout
        n_c, n_w = lay.n_cars, lay.n_wheelsets
        n_t = len(d["t"])
        # interface forces of the track on each car: λ = D u − r
        lam = np.einsum("cij,tcj->tci", sys_.d_ii, d["u"]) - d["r"]
        lam = lam.reshape(n_t, n_c, n_w, 3)
        vertical = lam[..., INTERFACE_Z]
        lateral = lam[..., INTERFACE_Y]
        q = np.zeros((n_t, n_c, n_w, 2))
        r0 = 0.0
        ct = st.contact
        if ct is not None:
            ci = d["ci"]
            par = ct.params
            flat = WheelRailParameters(par.f11_N, par.f12_N_m, par.f22_N_m2, par.f33_N, par.static_load_N,
                                       par.r0_m, par.a_m, par.delta0_rad)
            speed = np.maximum(d["v"], CREEP_SPEED_FLOOR_M_S)[:, None, None]
            res = contact_forces(ct.table, flat, ci[..., 0].reshape(n_t, -1), ci[..., 1].reshape(n_t, -1),
                                 ci[..., 2].reshape(n_t, -1), ci[..., 3].reshape(n_t, -1),
                                 speed.reshape(n_t, 1), ci[..., 4].reshape(n_t, -1))
            # share the applied force (linear part at the final state + remainder) between the wheels
            corr = 0.5 * (lateral.reshape(n_t, -1) - res.lateral_N)
            q[..., 0] = (res.q_left_N + corr).reshape(n_t, n_c, n_w)
            q[..., 1] = (res.q_right_N + corr).reshape(n_t, n_c, n_w)
            q[:, ~ct.mask] = 0.0
            r0 = st.r0_m
            y_r = np.where(ct.mask, ci[..., 0], np.nan)
        else:
            y_r = np.full((n_t, n_c, n_w), np.nan)
        total_lateral = np.where(ct.mask, lateral, 0.0) if ct is not None else np.zeros_like(lateral)
        roll_from_vertical = lam[..., INTERFACE_ROLL] - r0 * total_lateral
        a = st.half_gauge_m
        p = np.empty((n_t, n_c, n_w, 2))
        p[..., 0] = 0.5 * (vertical + roll_from_vertical / a)
        p[..., 1] = 0.5 * (vertical - roll_from_vertical / a)
        invalid = ~lay.wheelset_valid
        p[:, invalid] = np.nan
        q[:, invalid] = np.nan
        if ct is None:
            q[:, lay.wheelset_valid] = np.nan
        return {"wheel_vertical_N": p, "wheel_lateral_N": q, "wheelset_relative_lateral_m": y_r}


#: the fields that need the contact evaluation (the costly part of a block's responses)
WHEEL_FIELDS = ("wheel_vertical_N", "wheel_lateral_N", "wheelset_relative_lateral_m")
_BASE_FIELDS = tuple(f for f in SAMPLE_FIELDS if f not in WHEEL_FIELDS)


def reads_wheel_forces(sinks) -> bool:
    """Whether any of ``sinks`` may read a field of :data:`WHEEL_FIELDS` (a sink's ``FIELDS``: the Sample
    fields it reads, None for any: vbi_core.sinks.Sink)."""
    return any(getattr(s, "FIELDS", None) is None or set(s.FIELDS) & set(WHEEL_FIELDS) for s in sinks)


class _LazyFields(Mapping):
    """A block's fields, computed per group on first read from the captured rows (the
    arrays :meth:`_Rows.hand_over` gave it): a full-rate sink that reads a few fields (the
    limit checks) does not pay for the wheel forces, and output-rate sinks get them only
    on the rows they keep."""

    def __init__(self, recorder: Recorder, inputs: dict, system):
        self._rec, self._in, self._sys, self._out = recorder, inputs, system, {}

    def __getitem__(self, key: str) -> np.ndarray:
        out = self._out
        if key not in out:
            if key in WHEEL_FIELDS:
                if self._in.get("u") is None:
                    raise KeyError(f"{key}: this recorder did not capture the wheel–rail forces "
                                   "(Recorder.capture_wheels(False))")
                out.update(self._rec._wheels(self._in, self._sys))
            elif key in _SAMPLE_FIELD_SET:
                out.update(self._rec._base(self._in, self._sys, key))
            else:
                raise KeyError(key)
        return out[key]

    def _names(self) -> tuple[str, ...]:
        return SAMPLE_FIELDS if self._in.get("u") is not None else _BASE_FIELDS

    def __iter__(self):
        return iter(self._names())

    def __len__(self) -> int:
        return len(self._names())

    def n_rows(self) -> int:
        return len(self._in["t"])

    def take(self, index) -> "_LazyFields":
        return _LazyFields(self._rec, {k: v[index] for k, v in self._in.items()}, self._sys)


def _concat(a: SampleBlock, b: SampleBlock | None) -> SampleBlock:
    if b is None:
        return a
    return SampleBlock({k: np.concatenate([a.data[k], b.data[k]]) for k in a.data})
