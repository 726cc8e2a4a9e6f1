"""The solver as a stepper: advance by ``dt`` with the current speed (and,
optionally, the irregularity at the leading wheelset), read the responses.

Newmark average acceleration (γ = ½, β = ¼) on the condensed system of
:mod:`vbi_core.system`.  Each step solves twice, as the paper does: first with
the contact remainder of the last evaluation, then, after evaluating the
contact geometry at that solution, once more (one nonlinear iteration).  The
bridge matrix ``S = Λ + Σ Φᵀ D Φ`` is factorised every ``refresh_steps``
steps; the second solve is a refinement against the current ``S``, so the
drift of the wheel positions in between is corrected in the same iteration.

A batch run, the FMU and the live ROS 2 node all drive this object.
"""

from __future__ import annotations

import copy
import math

import numpy as np
from scipy.linalg.lapack import dgetrf, dgetri

from . import ckernel
from .bridge.modal import ModalBridge
from .constants import CREEP_SPEED_FLOOR_M_S, DIVERGENCE_LIMIT, SPEED_REBUILD_TOLERANCE
from .contract import FAST_CAPABILITIES, WheelLayout
from .derived import ObjectCache, per_object
from .errors import ScenarioError, SimulationError
from .irregularity import StreamingIrregularity, TrackIrregularity
from .newmark import Newmark
from .record import Recorder, Sample, carbody_slots, station_shapes
from .step_state import SCALARS, StepDims, StepState, reset_peaks, unpack_peaks
from .system import (
    INTERFACE_ROLL,
    INTERFACE_Y,
    Z_FORCE,
    Z_ROLL,
    Z_ROLL_RATE,
    CarLayout,
    CondensedSystem,
    UniformTable,
    build_contact_model,
    build_layout,
    condense,
    mode_line,
    mode_slopes,
    mode_support,
    static_state,
    track_line,
)
from .vehicle_library import Train

DEFAULT_REFRESH_STEPS = 32

# Interface mode tables (Φ, Φ', Φ'' along the track) of recent bridges: tens of MB each
# for a long bridge, read-only, and the same for every crossing of that bridge (the
# crossings of a campaign, the samples of a lockstep batch), so they are made once.
_MODE_TABLES = ObjectCache(4)


def _mode_tables(bridge: ModalBridge, lateral_lever_m: float):
    return _MODE_TABLES.get((bridge,), (float(lateral_lever_m),), lambda: _made_mode_tables(bridge, lateral_lever_m))


def _made_mode_tables(bridge: ModalBridge, lateral_lever_m: float):
    modes = mode_line(bridge, lateral_lever_m=lateral_lever_m)
    support = mode_support(modes)  # the slopes of a column that is zero are zero: the shapes' support is the tables'
    order = mode_order(support)
    if np.any(order != np.arange(order.size)):
        modes = _reordered(modes, order)  # before the slopes, so that one set of tables is made (a long deck's are MB)
        support = support[order]
    for a in (support, order):
        a.setflags(write=False)
    return (modes, *mode_slopes(modes), support, order)


#: the rank of each support pattern (bits z, roll, y: vbi_core.system.mode_support) in the stepper's mode
#: order: the modes of a pattern side by side, and those of z (1, 3, 7, 5) and of y (7, 5, 4, 6) each one
#: run, so are those of roll where no mode reaches y without roll (a symmetric frame: 1, then 6)
_PATTERN_RANK = np.array([7, 0, 6, 1, 4, 3, 5, 2])


def mode_order(support: np.ndarray) -> np.ndarray:
    """The stepper's order of the bridge's modes: position i holds mode ``order[i]``, by support pattern
    (:data:`_PATTERN_RANK`), in the bridge's order within a pattern.  Where every mode reaches every
    component (a mode file with round-off in its decoupled components) it is the bridge's own."""
    return np.argsort(_PATTERN_RANK[np.asarray(support) & 7], kind="stable")


def _reordered(table: UniformTable, order: np.ndarray) -> UniformTable:
    """A mode table (rows (3, N)) with its modes in ``order``."""
    rows = table.base[1:-1].reshape(table.n, 3, -1)[:, :, order]
    return UniformTable(table.x0_m, table.dx_m, rows.reshape(table.n, -1))


# Condensed systems of recent (train, bridge and its mode order, contact table, dt, speed): the samples
# of a campaign share all of them, so each builds the same matrices (~2.6 ms on paper-2014); a stepper
# takes the one built at exactly its inputs (the same numbers as its own) where there is one.
_CONDENSED = ObjectCache(16)


def _shared_condensed(st: "Stepper", dt_s: float, speed_ref_m_s: float) -> CondensedSystem:
    return _CONDENSED.get((st.layout, st.bridge, st._contact_table), (st.mode_order.tobytes(), dt_s, speed_ref_m_s),
                          lambda: condense(st.layout, st.contact, st._omega, st._zeta, dt_s, speed_ref_m_s))


__all__ = ["Stepper", "Sample"]


class Stepper:
    """A train crossing a bridge, advanced one time step at a time (the fast
    model of the paper; the contract is :class:`vbi_core.contract.ModelStepper`)."""

    model_name = "fast"
    capabilities = FAST_CAPABILITIES

    def __init__(
        self, train: Train, bridge: ModalBridge, *, contact_table=None,
        irregularity: TrackIrregularity | None = None, start_position_m: float = 0.0,
        speed_m_s: float, dt_s: float, external_irregularity: bool = False,
        refresh_steps: int = DEFAULT_REFRESH_STEPS,
    ):
        if not (speed_m_s >= 0.0 and math.isfinite(speed_m_s)):
            raise ScenarioError(f"speed must be finite and >= 0 m/s, got {speed_m_s}")
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise ScenarioError(f"time step must be positive, got {dt_s}")
        if refresh_steps < 1:
            raise ScenarioError(f"refresh_steps must be >= 1, got {refresh_steps}")
        self.train = train
        self.bridge = bridge
        # the same for every crossing of the train (a campaign's): built once per train object
        self.layout: CarLayout = per_object("layout", train, build_layout)
        lay = self.layout
        q_static, self.static_wheelset_load_N = per_object("static_state", lay, static_state)
        self.contact = build_contact_model(lay, self.static_wheelset_load_N, contact_table)
        self._contact_table = contact_table
        self.half_gauge_m = float(contact_table.a_m) if contact_table is not None else 0.75
        self.r0_m = float(contact_table.r0_m) if contact_table is not None else 0.0
        # the modes in the stepper's own order (mode_order: each support pattern's modes side by side, so that
        # a product over the modes a wheel's row meets is one run of them): the tables, Λ and the state's modal
        # coordinates; what leaves the stepper (the recorder's columns, bridge_state) is in the bridge's order
        (self.modes, self.mode_d1, self.mode_d2, self.mode_support,
         self.mode_order) = _mode_tables(bridge, bridge.rail_height_m + self.r0_m)
        #: the stepper's column of each of the bridge's modes
        self.mode_columns = np.argsort(self.mode_order)
        self._n_modes = bridge.n_modes
        self._omega = np.asarray(bridge.omega_rad_s, float)[self.mode_order]
        self._zeta = np.asarray(bridge.damping_ratio, float)[self.mode_order]
        self._external = bool(external_irregularity)
        if self._external:
            self.irregularity = StreamingIrregularity()
            self.track_table = None
        else:
            self.irregularity = irregularity if irregularity is not None else TrackIrregularity.zero()
            self.track_table = track_line(self.irregularity, self.half_gauge_m)
        self.refresh_steps = int(refresh_steps)
        self._scale_speed = None

        n_c, n_f, n_w, n_b = lay.n_cars, lay.n_free, lay.n_wheelsets, bridge.n_modes
        n_i = 3 * n_w
        self.dims = StepDims(n_cars=n_c, n_wheelsets=n_w, n_free=n_f, n_modes=n_b,
                             n_stations=len(bridge.stations))
        # every array the numpy step, the kernel and the recorder share (vbi_core.step_state.FIELDS)
        self.buffers = buf = StepState(self.dims)
        self._n_in = self.dims.n_in
        self._q_new = np.zeros(n_c * n_f + n_b)
        self._col_phi = slice(3 * n_f, 3 * n_f + 3 * n_i)
        self._col_track = slice(3 * n_f + 3 * n_i, 3 * n_f + 6 * n_i)
        self._col_z = slice(3 * n_f + 6 * n_i, self._n_in)
        self.time_s = 0.0
        self.position_m = float(start_position_m)
        self.speed_m_s = float(speed_m_s)
        self.steps = 0
        self._n_vf = n_c * n_f
        buf.state[...] = Newmark.static_start(np.concatenate([q_static.ravel(), np.zeros(n_b)]))
        self.s_inv_valid = False  # buffers.lu holds the factors of the current S
        self.since_refresh = 0
        self._cur: CondensedSystem | None = None
        self._cache: dict[tuple[float, float], CondensedSystem] = {}
        self._condensed(float(dt_s), self.speed_m_s)
        self.dt_s = float(dt_s)
        # what the outputs of the last step are made from
        x = self.position_m + lay.wheelset_offsets_m
        buf.phi[...] = self.modes.gather(x.ravel()).reshape(n_c * n_i, n_b)
        buf.track[...] = self._track_state(x, self.speed_m_s, 0.0).reshape(-1, 3)
        buf.r[...] = self._initial_interface_load()
        reset_peaks(buf.peaks, self.dims)
        self.carbody_slots = carbody_slots(lay)
        self._kernel = None
        lib = ckernel.load()
        if lib is not None:
            self._kernel = ckernel.KernelBinding(lib, self)
            self._kernel_ref = ckernel.ctypes.byref(self._kernel.ctx)
            self._scal = np.zeros(5)
            self._counts = np.zeros(2, dtype=self.buffers.piv.dtype)
            self._scal_ptr = self._scal.ctypes.data_as(ckernel._DP)
            self._counts_ptr = self._counts.ctypes.data_as(ckernel._LP)
        self.recorder = Recorder(self)

    # ------------------------------------------------------------------ the shared buffers
    @property
    def state(self) -> np.ndarray:
        """(3, c f + N): [q; v; a] of every car's free coordinates, then the modes (the buffer itself)."""
        return self.buffers.state

    @property
    def z(self) -> np.ndarray:
        return self.buffers.z

    @property
    def current_system(self) -> CondensedSystem:
        """The condensed matrices the last step used (the recorder's interface matrices)."""
        return self._cur

    def kernel_capture(self, rows):
        """Point the kernel's capture at a recorder block (an object with one array per
        :data:`~vbi_core.step_state.RECORDED` field, leading axis the block's rows);
        returns ``capture(k)`` that copies the current step into row ``k``, or None on the numpy path."""
        if self._kernel is None:
            return None
        self._kernel.bind_recorder(rows)
        fn, ref = self._kernel.lib.vbi_capture, self._kernel_ref
        return lambda k: fn(ref, k)

    def station_shapes(self) -> tuple[np.ndarray, np.ndarray]:
        """(stations, modes) vertical and lateral mode shapes at the bridge's output stations, the modes in the
        stepper's order (the kernel's peaks read them against the state)."""
        vertical, lateral = station_shapes(self.bridge)
        return vertical[:, self.mode_order], lateral[:, self.mode_order]

    # ------------------------------------------------------------------ the time loop
    @property
    def tracks_peaks(self) -> bool:
        """Whether the time loop (:meth:`advance_rows`) keeps the full-rate peaks (the compiled kernel does)."""
        return self._kernel is not None

    def restart_peaks(self) -> None:
        """Start the full-rate peaks afresh at the current instant (a run's first sample)."""
        reset_peaks(self.buffers.peaks, self.dims)
        if self._kernel is not None:
            self._kernel.lib.vbi_peaks(self._kernel_ref, self.speed_m_s, int(self.contact is not None),
                                       CREEP_SPEED_FLOOR_M_S)

    def peaks(self) -> dict[str, np.ndarray]:
        """The full-rate peaks by :class:`~vbi_core.sinks.PeakTracker` name (copies)."""
        return {k: v.copy() for k, v in unpack_peaks(self.buffers.peaks, self.dims).items()}

    def chunk_length(self, dt_s: float, speeds_m_s: np.ndarray) -> int:
        """Make the condensed system of the first of ``speeds_m_s`` current (as
        :meth:`step` would) and return how many leading steps keep it."""
        bad = ~((speeds_m_s >= 0.0) & np.isfinite(speeds_m_s))
        if bad.any():
            k = int(np.argmax(bad))
            if k == 0:
                raise SimulationError(f"speed must be finite and >= 0 m/s, got {speeds_m_s[0]} at t = {self.time_s:.4f} s")
            speeds_m_s = speeds_m_s[:k]
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise SimulationError(f"time step must be positive, got {dt_s}")
        sys_ = self._condensed(dt_s, float(speeds_m_s[0]))
        if self.contact is None:
            return len(speeds_m_s)
        ref = sys_.speed_ref_m_s
        off = np.abs(speeds_m_s - ref) > SPEED_REBUILD_TOLERANCE * max(ref, 1.0)
        off[0] = False  # the first step runs with the system just made current, whatever it is
        return int(np.argmax(off)) if off.any() else len(speeds_m_s)

    def advance_rows(self, dt_s: float, speeds_m_s: np.ndarray, rows, *, every: int = 1, phase: int = 0,
                     track: np.ndarray | None = None) -> tuple[int, int]:
        """The compiled time loop: up to ``len(speeds_m_s)`` steps with the current
        condensed system (see :meth:`chunk_length`), capturing step k into the next
        free row of ``rows`` (a recorder block bound with :meth:`kernel_capture`)
        when ``(phase + k + 1) % every == 0``, until the block is full; every step is
        folded into the peaks.  ``track``: (steps, c i, 3) track state of an external
        irregularity (default: from the stepper's own, pushed before the call).
        Returns (steps done, rows written)."""
        b = self._kernel
        sys_ = self._cur
        if b.bound is not sys_:
            b.bind_condensed(sys_)
        speeds = np.ascontiguousarray(speeds_m_s, dtype=float)
        n = len(speeds)
        if self._external and track is None:
            track = self._track_states(dt_s, speeds)
        ext = None
        if track is not None:
            track = np.ascontiguousarray(track, dtype=float)
            ext = track.ctypes.data
        scal = self._scal
        scal[:] = (self.time_s, self.position_m, self.speed_m_s, self.since_refresh, float(self.s_inv_valid))
        counts = self._counts
        code = b.lib.vbi_advance(self._kernel_ref, n, dt_s, speeds.ctypes.data, ext, self.refresh_steps,
                                 sys_.speed_ref_m_s, int(self.contact is not None), DIVERGENCE_LIMIT,
                                 CREEP_SPEED_FLOOR_M_S, int(every), int(phase), int(rows.n), int(len(rows.t)),
                                 self._scal_ptr, self._counts_ptr)
        steps, written = int(counts[0]), int(counts[1])
        self.time_s, self.position_m, self.speed_m_s = float(scal[0]), float(scal[1]), float(scal[2])
        self.since_refresh, self.s_inv_valid = int(scal[3]), bool(scal[4])
        self.steps += steps
        if steps:
            self.dt_s = dt_s
        if code:
            rows.n += written  # what was captured before the failure stays
            self._raise_kernel_code(code, dt_s, float(speeds[steps]))
        return steps, written

    def _track_states(self, dt_s: float, speeds: np.ndarray) -> np.ndarray:
        """(steps, c i, 3) external-irregularity track state at the positions the
        steps will reach (what :meth:`step` computes one step at a time)."""
        prev = np.r_[self.speed_m_s, speeds[:-1]]
        inc = 0.5 * dt_s * (prev + speeds)
        pos = np.cumsum(np.r_[self.position_m, inc])[1:]  # sequential sums, as step by step
        accel = (speeds - prev) / dt_s
        lay = self.layout
        x = pos[:, None, None] + lay.wheelset_offsets_m[None]
        n = len(speeds)
        irr = self.irregularity.at(x.ravel()).reshape(n, lay.n_cars, lay.n_wheelsets, 9)
        g = np.empty((n, lay.n_cars, lay.n_wheelsets, 3, 3))
        g[..., 0, :] = irr[..., 0::3]
        g[..., 1, :] = irr[..., 2::3] / (2.0 * self.half_gauge_m)
        g[..., 2, :] = irr[..., 1::3]
        g = g.reshape(n, lay.n_cars * lay.n_interface, 3)
        v = speeds[:, None]
        a = accel[:, None]
        g[..., 2] = g[..., 2] * (v * v) + a * g[..., 1]
        g[..., 1] *= v
        return g

    def _raise_kernel_code(self, code: int, dt_s: float, speed_m_s: float) -> None:
        if code == 2:
            raise SimulationError(f"singular bridge system at t = {self.time_s:.4f} s")
        if code == 1:
            position = self.position_m + 0.5 * dt_s * (self.speed_m_s + speed_m_s)
            raise SimulationError(
                f"the integration diverged at t = {self.time_s + dt_s:.4f} s (leading wheelset at {position:.2f} m); "
                f"try a smaller time step (now {dt_s:g} s)"
            )
        if code == 3:
            c, j = divmod(int(self._kernel.ctx.err_index), self.layout.n_wheelsets)
            raise self._flange_error(c, j, float(self._kernel.ctx.err_value))
        raise SimulationError(f"the step kernel failed with code {code} at t = {self.time_s:.4f} s")

    def wheel_layout(self) -> WheelLayout:
        lay = self.layout
        p0 = np.repeat(0.5 * self.static_wheelset_load_N[:, :, None], 2, axis=2)
        p0[~lay.wheelset_valid] = np.nan
        return WheelLayout(
            n_wheelsets=lay.n_wheelsets, wheelset_valid=lay.wheelset_valid,
            car_has_carbody=tuple(av.vehicle.carbody is not None for av in lay.assembled),
            car_has_contact=tuple(bool(v) for v in lay.lateral_contact.any(axis=1)),
            car_has_dofs=tuple(av.n_free > 0 for av in lay.assembled), static_wheel_load_N=p0)

    def summary_extras(self, log=None) -> dict:
        """What this model adds to summary.json after a run (nothing: the layout is the paper's)."""
        return {}

    @property
    def kernel(self) -> str:
        """Which implementation of the step runs: 'c' or 'numpy'."""
        return "c" if self._kernel is not None else "numpy"

    @property
    def vehicle_state(self) -> np.ndarray:
        """(c, 3, f) displacement, velocity, acceleration of the free coordinates (a copy)."""
        lay = self.layout
        return self.state[:, : self._n_vf].reshape(3, lay.n_cars, lay.n_free).transpose(1, 0, 2).copy()

    @property
    def bridge_state(self) -> np.ndarray:
        """(3, N) modal displacement, velocity, acceleration, the modes in the bridge's order (a copy)."""
        return self.state[:, self._n_vf :][:, self.mode_columns]

    # ------------------------------------------------------------------ setup
    def _condensed(self, dt_s: float, speed_m_s: float) -> CondensedSystem:
        cur = self._cur
        if cur is not None and cur.dt_s == dt_s and (
            self.contact is None or abs(speed_m_s - cur.speed_ref_m_s) <= SPEED_REBUILD_TOLERANCE * max(cur.speed_ref_m_s, 1.0)
        ):
            return cur
        key = (dt_s, round(speed_m_s, 6) if self.contact is not None else 0.0)
        sys_ = self._cache.get(key)
        if sys_ is None:
            if len(self._cache) > 16:
                self._cache.clear()
            sys_ = _shared_condensed(self, dt_s, max(speed_m_s, CREEP_SPEED_FLOOR_M_S))
            self._cache[key] = sys_
        self._cur = sys_
        self.s_inv_valid = False  # the bridge matrix belongs to the old matrices
        return sys_

    def _track_state(self, x: np.ndarray, speed_m_s: float, accel_m_s2: float) -> np.ndarray:
        """Track offsets at the interfaces, (c, i, 3): displacement, rate, acceleration."""
        lay = self.layout
        if self.track_table is not None:
            g = self.track_table.gather(x.ravel()).reshape(lay.n_cars, lay.n_wheelsets, 3, 3)  # comps × orders
        else:
            irr = self.irregularity.at(x.ravel()).reshape(lay.n_cars, lay.n_wheelsets, 9)
            g = np.empty((lay.n_cars, lay.n_wheelsets, 3, 3))
            g[:, :, 0, :] = irr[:, :, 0::3]
            g[:, :, 1, :] = irr[:, :, 2::3] / (2.0 * self.half_gauge_m)
            g[:, :, 2, :] = irr[:, :, 1::3]
        g = g.reshape(lay.n_cars, lay.n_interface, 3)
        if accel_m_s2 != 0.0:
            g[..., 2] *= speed_m_s * speed_m_s
            g[..., 2] += accel_m_s2 * g[..., 1]
            g[..., 1] *= speed_m_s
        else:
            g *= self._order_scale(speed_m_s)
        return g

    def _order_scale(self, speed_m_s: float) -> np.ndarray:
        if self._scale_speed != speed_m_s:
            self._scale_speed = speed_m_s
            self._scale = np.array([1.0, speed_m_s, speed_m_s * speed_m_s])
        return self._scale

    def _initial_interface_load(self) -> np.ndarray:
        """``r`` of the static state (train at rest on the rigid track)."""
        sys_ = self._cur
        w = self.buffers.w
        w[:, : 3 * self.layout.n_free] = self.vehicle_state.reshape(self.layout.n_cars, -1)
        w[:, self._col_track] = self.buffers.track.reshape(self.layout.n_cars, -1)
        out = (sys_.w_matrix @ w[..., None])[..., 0] + sys_.w_const
        return out[:, self.layout.n_free:].copy()

    # ------------------------------------------------------------------ step
    def step(self, dt_s: float, speed_m_s: float, irregularity_m=None) -> None:
        """Advance by ``dt_s`` to speed ``speed_m_s`` (reached at the end of the
        step).  ``irregularity_m`` = (vertical, lateral, cross-level) in m at the
        leading wheelset, for a stepper built with ``external_irregularity``."""
        if not (speed_m_s >= 0.0 and math.isfinite(speed_m_s)):
            raise SimulationError(f"speed must be finite and >= 0 m/s, got {speed_m_s} at t = {self.time_s:.4f} s")
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise SimulationError(f"time step must be positive, got {dt_s}")
        sys_ = self._condensed(dt_s, speed_m_s)
        accel = (speed_m_s - self.speed_m_s) / dt_s
        position = self.position_m + 0.5 * dt_s * (self.speed_m_s + speed_m_s)
        if irregularity_m is not None:
            if not self._external:
                raise SimulationError("this stepper samples its own irregularity; build it with external_irregularity=True to feed one")
            self.irregularity.push(position, irregularity_m)
        if self._kernel is not None:
            self._step_kernel(sys_, dt_s, speed_m_s, accel, position)
        else:
            self._step_numpy(sys_, dt_s, speed_m_s, accel, position)
        self.time_s += dt_s
        self.position_m = position
        self.speed_m_s = speed_m_s
        self.steps += 1
        self.dt_s = dt_s

    def _step_kernel(self, sys_, dt_s, speed_m_s, accel, position) -> None:
        b = self._kernel
        lib = b.lib
        if b.bound is not sys_:
            b.bind_condensed(sys_)
        external = self.track_table is None
        if external:
            x = position + self.layout.wheelset_offsets_m
            self.buffers.track[...] = self._track_state(x, speed_m_s, accel).reshape(-1, 3)
        refresh = not self.s_inv_valid or self.since_refresh >= self.refresh_steps
        code = lib.vbi_step(self._kernel_ref, position, speed_m_s, accel, int(external), int(refresh),
                            sys_.speed_ref_m_s, int(self.contact is not None), DIVERGENCE_LIMIT, CREEP_SPEED_FLOOR_M_S)
        if refresh:
            self.s_inv_valid = code != 2
            self.since_refresh = 0
        self.since_refresh += 1
        if code == 2:
            raise SimulationError(f"singular bridge system at t = {self.time_s:.4f} s")
        if code == 1:
            raise SimulationError(
                f"the integration diverged at t = {self.time_s + dt_s:.4f} s (leading wheelset at {position:.2f} m); "
                f"try a smaller time step (now {dt_s:g} s)"
            )
        if code == 3:
            c, j = divmod(int(b.ctx.err_index), self.layout.n_wheelsets)
            raise self._flange_error(c, j, float(b.ctx.err_value))

    def _flange_error(self, car: int, wheelset: int, y_r: float) -> SimulationError:
        return SimulationError(
            f"flange climb past the contact table at t = {self.time_s:.4f} s: car {car + 1}, wheelset {wheelset + 1}, "
            f"lateral shift {y_r * 1e3:+.2f} mm beyond ±{self.contact.linearised.y_limit_m * 1e3:.1f} mm"
        )

    def _step_numpy(self, sys_, dt_s, speed_m_s, accel, position) -> None:
        lay = self.layout
        n_c, n_f = lay.n_cars, lay.n_free
        x = position + lay.wheelset_offsets_m
        phi_flat = self.modes.gather(x.ravel()).reshape(n_c * lay.n_interface, -1)  # (c i, N)
        track = self._track_state(x, speed_m_s, accel)  # (c, i, 3)
        track += self._convective(x, speed_m_s, accel)

        buf = self.buffers
        if not self.s_inv_valid or self.since_refresh >= self.refresh_steps:
            self._refresh(phi_flat, sys_)
        s_inv = buf.s_inv
        self.since_refresh += 1

        z_all = self.state
        n_vf = self._n_vf
        zb = z_all[:, n_vf:]
        phi_state = phi_flat @ zb.T  # (c i, 3): interface displacement, velocity, acceleration of the bridge
        w = buf.w
        w[:, : 3 * n_f] = z_all[:, :n_vf].reshape(3, n_c, n_f).transpose(1, 0, 2).reshape(n_c, 3 * n_f)
        w[:, self._col_phi] = phi_state.reshape(n_c, -1)
        w[:, self._col_track] = track.reshape(n_c, -1)
        w[:, self._col_z] = self.z.reshape(n_c, -1)
        h_b = np.einsum("kn,kn->n", sys_.bridge_history, zb)

        # solve 1: contact remainder of the last evaluation
        out = (sys_.w_matrix @ w[..., None])[..., 0]
        out += sys_.w_const
        r = out[:, n_f:]
        q_b = s_inv @ (h_b + phi_flat.T @ r.ravel())
        q_b = self._refine(q_b, phi_flat, r, h_b, sys_, s_inv)  # S⁻¹ may be a few steps old
        u = (phi_flat @ q_b).reshape(n_c, -1)
        q_f = out[:, :n_f] - (sys_.g_fi @ u[..., None])[..., 0]

        # one nonlinear iteration: contact at the solution, solve again
        if self.contact is not None:
            self._evaluate_contact(q_f, z_all, u, phi_state, track, speed_m_s, sys_)
            w[:, self._col_z] = self.z.reshape(n_c, -1)
            out = (sys_.w_matrix @ w[..., None])[..., 0]
            out += sys_.w_const
            r = out[:, n_f:]
        q_b = self._refine(q_b, phi_flat, r, h_b, sys_, s_inv)
        u = (phi_flat @ q_b).reshape(n_c, -1)
        q_f = out[:, :n_f] - (sys_.g_fi @ u[..., None])[..., 0]

        if not (np.abs(q_f).max() < DIVERGENCE_LIMIT and math.isfinite(q_b.sum())):
            raise SimulationError(
                f"the integration diverged at t = {self.time_s + dt_s:.4f} s (leading wheelset at {position:.2f} m); "
                f"try a smaller time step (now {dt_s:g} s)"
            )
        q_new = self._q_new
        q_new[:n_vf] = q_f.ravel()
        q_new[n_vf:] = q_b
        new = sys_.newmark_update @ z_all
        new += np.outer(sys_.newmark_gain, q_new)
        buf.state[...] = new
        buf.phi[...] = phi_flat
        buf.track[...] = track.reshape(-1, 3)
        buf.u[...] = u
        buf.r[...] = r

    def _convective(self, x, speed_m_s, accel) -> np.ndarray:
        """Interface velocity and acceleration from the wheels moving over the
        deflected deck (V Φ' q; 2 V Φ' q̇ + V² Φ'' q + V̇ Φ' q), taken at the state
        of the previous step, (c, i, 3) with zero displacement column."""
        lay = self.layout
        zb = self.state[:, self._n_vf:]
        d1 = self.mode_d1.gather(x.ravel()).reshape(lay.n_cars * lay.n_interface, -1)
        d2 = self.mode_d2.gather(x.ravel()).reshape(lay.n_cars * lay.n_interface, -1)
        d1q, d1v = d1 @ zb[0], d1 @ zb[1]
        out = np.zeros((lay.n_cars * lay.n_interface, 3))
        out[:, 1] = speed_m_s * d1q
        out[:, 2] = 2.0 * speed_m_s * d1v + speed_m_s * speed_m_s * (d2 @ zb[0]) + accel * d1q
        return out.reshape(lay.n_cars, lay.n_interface, 3)

    def _refine(self, q_b, phi_flat, r, h_b, sys_, s_inv):
        """q_b + S0⁻¹ (h_b − Λ q_b + Φᵀ (r − D Φ q_b)): one refinement against the current S."""
        u = (phi_flat @ q_b).reshape(r.shape)
        residual = phi_flat.T @ (r - (sys_.d_ii @ u[..., None])[..., 0]).ravel()
        residual += h_b
        residual -= sys_.bridge_diag * q_b
        dq_b = s_inv @ residual
        return q_b + dq_b

    def _refresh(self, phi_flat: np.ndarray, sys_: CondensedSystem) -> None:
        """Invert the bridge matrix S = Λ + Σ Φᵀ D Φ at the current wheel positions (into buffers.s_inv)."""
        lay = self.layout
        phi = phi_flat.reshape(lay.n_cars, lay.n_interface, -1)
        s_mat = phi_flat.T @ (sys_.d_ii @ phi).reshape(phi_flat.shape)
        s_mat.flat[:: s_mat.shape[0] + 1] += sys_.bridge_diag
        lu, piv, info = dgetrf(s_mat)
        if info == 0:
            s_inv, info = dgetri(lu, piv)  # S⁻¹, the buffer's content on both paths (the kernel's vbi_refresh)
        if info != 0:
            raise SimulationError(f"singular bridge system at t = {self.time_s:.4f} s")
        self.buffers.s_inv[...] = s_inv
        self.buffers.piv[...] = piv
        self.s_inv_valid = True
        self.since_refresh = 0

    def _evaluate_contact(self, q_f, z_all, u, phi_state, track, speed, sys_) -> None:
        """Contact remainder and wheelset roll at the trial solution ``(q_f, u)``
        (``z_all``, ``phi_state``: the previous step's states, for the rates)."""
        lay = self.layout
        ct = self.contact
        n_c, n_w, n_f = lay.n_cars, lay.n_wheelsets, lay.n_free
        n2 = 2 * n_w
        q_w = q_f[:, :n2].reshape(n_c, n_w, 2)  # y, yaw of each wheelset
        prev = z_all[:2, : self._n_vf].reshape(2, n_c, n_f)[:, :, :n2].reshape(2, n_c, n_w, 2)
        nm = sys_.newmark
        rate_w = nm.velocity(q_w, prev[0], prev[1])
        u3 = u.reshape(n_c, n_w, 3)
        ps = phi_state.reshape(n_c, n_w, 3, 3)
        tr = track.reshape(n_c, n_w, 3, 3)
        y_track = u3[..., INTERFACE_Y] + tr[..., INTERFACE_Y, 0]
        y_track_rate = (nm.velocity(u3[..., INTERFACE_Y], ps[..., INTERFACE_Y, 0], ps[..., INTERFACE_Y, 1])
                        + tr[..., INTERFACE_Y, 1])
        roll_track = u3[..., INTERFACE_ROLL] + tr[..., INTERFACE_ROLL, 0]
        y_r = q_w[..., 0] - y_track
        y_r_rate = rate_w[..., 0] - y_track_rate
        y_abs = np.abs(y_r)
        y_abs[~ct.mask] = 0.0
        if y_abs.max() > ct.linearised.y_limit_m:
            c, j = np.unravel_index(int(np.argmax(y_abs)), y_abs.shape)
            raise self._flange_error(int(c), int(j), float(y_r[c, j]))
        rem = ct.linearised.remainder_functions(y_r)  # (c, w, 4)
        z = self.z
        z[..., :2] = (ct.remainder_coef @ rem[..., :3, None])[..., 0]
        z[..., Z_FORCE] -= ct.params.static_load_N.reshape(n_c, n_w) * roll_track
        if speed != sys_.speed_ref_m_s:
            inv = 1.0 / max(speed, CREEP_SPEED_FLOOR_M_S) - 1.0 / sys_.speed_ref_m_s
            rates = np.stack([y_r_rate, rate_w[..., 1]], axis=-1)
            z[..., :2] += inv * (ct.speed_coef @ rates[..., None])[..., 0]
        z[..., Z_ROLL] = rem[..., 3]
        z[..., Z_ROLL_RATE] = ct.linearised.roll1 * y_r_rate
        z[~ct.mask] = 0.0
        self.buffers.ci[...] = np.stack([y_r, q_w[..., 1], y_r_rate, rate_w[..., 1], roll_track], axis=-1)

    # ------------------------------------------------------------------ outputs
    def sample(self) -> Sample:
        """All responses at the current instant."""
        return self.recorder.single()

    # ------------------------------------------------------------------ state
    def get_state(self) -> dict:
        """A copy of everything that evolves, for save/restore (FMI): the scalars of
        :data:`~vbi_core.step_state.SCALARS`, the evolving buffers of
        :data:`~vbi_core.step_state.FIELDS`, the condensed matrices in use (shared:
        they are never modified in place) and a streamed irregularity."""
        state = {k: getattr(self, k) for k in SCALARS}
        state["buffers"] = self.buffers.get()
        state["system"] = self._cur
        state["irregularity"] = copy.deepcopy(self.irregularity) if self._external else None
        return state

    def set_state(self, state: dict) -> None:
        for k in SCALARS:
            setattr(self, k, state[k])
        self.buffers.set(state["buffers"])
        self._cur = state["system"]
        if state["irregularity"] is not None:
            self.irregularity = copy.deepcopy(state["irregularity"])
