"""The coupled train–bridge system, arranged for a fast Newmark step.

Each car is written in *extended* coordinates ``[free; interface]``: its free
coordinates, then per wheelset the three track quantities it follows,
``(z, roll, y)``: the wheelset's vertical position and roll (dependent
coordinates, equal to the track's plus the contact-geometry roll) and the
lateral track position at the wheelset-centre height, which the linear part of
the contact force spans to the wheelset's own ``y``.  The interface is tied to
the bridge by the mode shapes at the wheelset positions, ``ι = Φ(t) q_b + s``.

With the contact linearised at the centred position (the remainder goes to the
right-hand side, the paper's one nonlinear iteration), every car's Newmark
effective matrix is constant.  Eliminating the free coordinates leaves, per
car, a constant interface matrix ``D = A_ιι − A_ιf A_ff⁻¹ A_fι`` and the bridge
system ``(diag + Σ Φᵀ D Φ) q_b = …`` of the size of the mode count: the only
matrix factorised per step.  Cars are padded to a common size and batched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .bridge.modal import ModalBridge
from .errors import ScenarioError
from .newmark import Newmark
from .vehicle import AssembledVehicle, assemble
from .vehicle_library import Train
from .wheel_rail import LinearisedContact, WheelRailParameters, speed_remainder_coefficients

INTERFACE_Z, INTERFACE_ROLL, INTERFACE_Y = 0, 1, 2
#: spacing asked of the interface mode tables along the track (mode_line spaces the bridge evenly near it)
MODE_TABLE_DX_M = 0.05


class UniformTable:
    """Rows of values tabulated on a uniform grid along the track, read by
    linear interpolation; zero outside the grid.

    ``base[k + 1]`` holds the row at ``x0 + k dx``; rows 0 and ``n + 1`` are zero
    and ``diff`` holds forward differences, so one gather and one multiply–add
    interpolate any number of positions at once (the step's hot path)."""

    def __init__(self, x0_m: float, dx_m: float, rows: np.ndarray):
        n = rows.shape[0]
        shape = rows.shape[1:]
        self.x0_m, self.dx_m, self.n = float(x0_m), float(dx_m), n
        self.base = np.zeros((n + 2, *shape))
        self.base[1:-1] = rows
        self.diff = np.zeros_like(self.base)
        self.diff[:-1] = self.base[1:] - self.base[:-1]
        self._scale = 1.0 / self.dx_m
        self._offset = 1.0 - self.x0_m / self.dx_m

    def gather(self, x_m: np.ndarray) -> np.ndarray:
        """Rows at the 1-D positions ``x_m``: shape (len(x), columns)."""
        u = x_m * self._scale
        u += self._offset
        np.maximum(u, 0.0, out=u)
        np.minimum(u, self.n + 1, out=u)
        i = u.astype(np.intp)
        u -= i
        out = self.diff.take(i, axis=0)
        out *= u[:, None]
        out += self.base.take(i, axis=0)
        return out


def mode_line(bridge: ModalBridge, lateral_lever_m: float, dx_m: float = MODE_TABLE_DX_M) -> UniformTable:
    """Interface shapes of every mode along the bridge: rows (3, N) of
    (z at the track centre, deck roll, y at the wheelset-centre height)."""
    n_x = int(np.ceil(bridge.length_m / dx_m)) + 1
    dx = bridge.length_m / (n_x - 1)
    xs = bridge.start_m + dx * np.arange(n_x)
    rows = np.zeros((n_x, 3, bridge.n_modes))
    for n in range(bridge.n_modes):
        v = np.interp(xs, bridge.x_m, bridge.vertical[:, n])
        u = np.interp(xs, bridge.x_m, bridge.lateral[:, n])
        t = np.interp(xs, bridge.x_m, bridge.torsion[:, n])
        rows[:, INTERFACE_Z, n] = v + bridge.track_eccentricity_m * t
        rows[:, INTERFACE_ROLL, n] = t
        rows[:, INTERFACE_Y, n] = u - lateral_lever_m * t
    return UniformTable(bridge.start_m, dx, rows.reshape(n_x, -1))


def mode_slopes(modes: UniformTable) -> tuple[UniformTable, UniformTable]:
    """First and second derivatives along x of the interface shapes, on the same
    grid: the convective terms of a wheel moving over a deflected deck,
    ``d/dt Φ(x(t)) = V Φ'`` and ``d²/dt² Φ(x(t)) = V² Φ'' + V̇ Φ'``."""
    rows = modes.base[1:-1]
    if rows.shape[0] < 3:
        zero = np.zeros_like(rows)
        return UniformTable(modes.x0_m, modes.dx_m, zero), UniformTable(modes.x0_m, modes.dx_m, zero)
    d1 = np.gradient(rows, modes.dx_m, axis=0, edge_order=2)
    d2 = np.gradient(d1, modes.dx_m, axis=0, edge_order=2)
    return UniformTable(modes.x0_m, modes.dx_m, d1), UniformTable(modes.x0_m, modes.dx_m, d2)


def mode_support(*tables: UniformTable) -> np.ndarray:
    """Per mode, the interface components its shapes reach: bit c (INTERFACE_Z, INTERFACE_ROLL, INTERFACE_Y)
    set where some table (rows (3, N): :func:`mode_line`, :func:`mode_slopes`) is nonzero in that component.
    A product over the modes of a wheel's row of component c may skip the modes without bit c: their
    entries there are exactly zero (a frame's in-plane modes in the lateral rows, see
    vbi_core.bridge.fe_frame.drop_decoupled), so each sum is the full one to the bit.  (N,) int64."""
    n_modes = tables[0].base.shape[1] // 3
    reach = np.zeros((3, n_modes), dtype=bool)
    for t in tables:
        reach |= np.any(t.base.reshape(t.base.shape[0], 3, n_modes) != 0.0, axis=0)
    return (reach * (1 << np.arange(3))[:, None]).sum(axis=0).astype(np.int64)


def track_line(irregularity, half_gauge_m: float) -> UniformTable | None:
    """Irregularity rows (3, 3): interface component (z, roll, y) × derivative
    order (value, d/dx, d²/dx²), from a tabulated irregularity; flattened to 9."""
    x = np.asarray(irregularity.x_m, float)
    tab = np.asarray(irregularity.table, float)
    rows = np.zeros((len(x), 3, 3))
    rows[:, INTERFACE_Z, :] = tab[:, 0::3]
    rows[:, INTERFACE_ROLL, :] = tab[:, 2::3] / (2.0 * half_gauge_m)
    rows[:, INTERFACE_Y, :] = tab[:, 1::3]
    dx = (x[-1] - x[0]) / (len(x) - 1)
    return UniformTable(x[0], dx, rows.reshape(len(x), 9))


@dataclass(frozen=True)
class CarLayout:
    """Padded, batched description of the train's cars.

    Per car the free coordinates are permuted so that the first ``2 n_w``
    slots are ``(y, yaw)`` of each wheelset (zero-filled dummies for a wheelset
    without lateral dynamics): the contact then reads them as a plain view."""

    n_cars: int
    n_free: int  # padded free coordinates per car
    n_wheelsets: int  # padded wheelsets per car
    assembled: tuple[AssembledVehicle, ...]
    free_slots: tuple[np.ndarray, ...]  # per car: padded slot of each of the vehicle's free coordinates
    wheelset_offsets_m: np.ndarray  # (c, w) offsets from the leading wheelset, padded with the car's last
    wheelset_valid: np.ndarray  # (c, w) bool
    lateral_contact: np.ndarray  # (c, w) bool: the wheelset has free y and yaw with wheel–rail contact
    mass_e: np.ndarray  # (c, e) diagonal of the extended mass matrix
    damping_e: np.ndarray  # (c, e, e) suspension only
    stiffness_e: np.ndarray  # (c, e, e) suspension only
    load_e: np.ndarray  # (c, e)
    free_valid: np.ndarray  # (c, f) bool

    @property
    def n_interface(self) -> int:
        return 3 * self.n_wheelsets

    @property
    def n_extended(self) -> int:
        return self.n_free + self.n_interface

    def slot(self, car: int, name: str) -> int:
        """Padded free slot of coordinate ``body.coord`` of ``car``, or −1."""
        av = self.assembled[car]
        i = av.free_index(*name.split("."))
        return -1 if i < 0 else int(self.free_slots[car][i])


def build_layout(train: Train) -> CarLayout:
    assembled = tuple(assemble(car) for car in train.cars)
    n_c = len(assembled)
    n_w = max(av.n_wheelsets for av in assembled)
    slots_per_car = []
    others_max = 0
    lateral = np.zeros((n_c, n_w), dtype=bool)
    for c, av in enumerate(assembled):
        slots = np.full(av.n_free, -1, dtype=int)
        for j in range(av.n_wheelsets):
            iy, iyaw = int(av.wheelset_free_y[j]), int(av.wheelset_free_yaw[j])
            if iy >= 0 and iyaw >= 0 and av.vehicle.creep is not None:
                slots[iy], slots[iyaw] = 2 * j, 2 * j + 1
                lateral[c, j] = True
        rest = [i for i in range(av.n_free) if slots[i] < 0]
        for k, i in enumerate(rest):
            slots[i] = 2 * n_w + k
        others_max = max(others_max, len(rest))
        slots_per_car.append(slots)
    n_f = 2 * n_w + others_max
    n_e = n_f + 3 * n_w
    mass = np.zeros((n_c, n_e))
    damp = np.zeros((n_c, n_e, n_e))
    stiff = np.zeros((n_c, n_e, n_e))
    load = np.zeros((n_c, n_e))
    offsets = np.zeros((n_c, n_w))
    valid = np.zeros((n_c, n_w), dtype=bool)
    free_valid = np.zeros((n_c, n_f), dtype=bool)
    for c, (av, car_offset) in enumerate(zip(assembled, train.car_offsets_m)):
        idx = list(slots_per_car[c])
        for j in range(av.n_wheelsets):
            idx += [n_f + 3 * j + INTERFACE_Z, n_f + 3 * j + INTERFACE_ROLL]
        ix = np.ix_(idx, idx)
        mass[c, idx] = np.diag(av.mass)
        damp[c][ix] = av.damping
        stiff[c][ix] = av.stiffness
        load[c, idx] = av.load_N
        offsets[c, : av.n_wheelsets] = car_offset + av.wheelset_x_m
        offsets[c, av.n_wheelsets :] = offsets[c, av.n_wheelsets - 1]
        valid[c, : av.n_wheelsets] = True
        free_valid[c, slots_per_car[c]] = True
    return CarLayout(n_c, n_f, n_w, assembled, tuple(slots_per_car), offsets, valid, lateral, mass, damp, stiff,
                     load, free_valid)


def static_state(layout: CarLayout) -> tuple[np.ndarray, np.ndarray]:
    """Free coordinates in static equilibrium on a rigid, perfect track, and the
    static vertical load of every wheelset on the rails (N), shape (c, w)."""
    n_f = layout.n_free
    q = np.zeros((layout.n_cars, n_f))
    loads = np.zeros((layout.n_cars, layout.n_wheelsets))
    for c in range(layout.n_cars):
        k = layout.stiffness_e[c]
        # lateral coordinates float without the contact; least squares picks the
        # solution with them at zero, which is the symmetric equilibrium
        q[c] = np.linalg.lstsq(k[:n_f, :n_f], layout.load_e[c, :n_f], rcond=None)[0]
        reaction = k[n_f:, :n_f] @ q[c] - layout.load_e[c, n_f:]
        loads[c] = reaction[INTERFACE_Z::3]
    loads[~layout.wheelset_valid] = 0.0
    return q, loads


@dataclass(frozen=True)
class ContactModel:
    """Wheel–rail contact of every wheelset slot (c, w); slots without lateral
    contact have zero coefficients, so they feel no force."""

    table: object  # ContactTable
    linearised: LinearisedContact
    params: WheelRailParameters  # flattened over the (c, w) slots
    remainder_coef: np.ndarray  # (c, w, 2, 3)
    speed_coef: np.ndarray  # (c, w, 2, 2)
    mask: np.ndarray  # (c, w) bool


def build_contact_model(layout: CarLayout, static_loads: np.ndarray, table) -> ContactModel | None:
    if not layout.lateral_contact.any():
        return None
    if table is None:
        raise ScenarioError("the train has wheelsets with lateral dynamics but the scenario gives no [contact] profiles")
    n_c, n_w = layout.n_cars, layout.n_wheelsets
    coefs = {k: np.zeros((n_c, n_w)) for k in ("f11", "f12", "f22", "f33")}
    for c, av in enumerate(layout.assembled):
        creep = av.vehicle.creep
        for j in range(av.n_wheelsets):
            if layout.lateral_contact[c, j]:
                coefs["f11"][c, j], coefs["f12"][c, j] = creep.f11_N, creep.f12_N_m
                coefs["f22"][c, j], coefs["f33"][c, j] = creep.f22_N_m2, creep.f33_N
    w = np.where(layout.lateral_contact, static_loads, 0.0)
    params = WheelRailParameters(
        coefs["f11"].ravel(), coefs["f12"].ravel(), coefs["f22"].ravel(), coefs["f33"].ravel(), w.ravel(),
        r0_m=float(table.r0_m), a_m=float(table.a_m), delta0_rad=float(table.delta0_rad),
    )
    lin = LinearisedContact.from_table(table)
    rem = lin.remainder_coefficients(params).reshape(n_c, n_w, 2, 3)
    spd = speed_remainder_coefficients(params).reshape(n_c, n_w, 2, 2)
    return ContactModel(table, lin, params, rem, spd, layout.lateral_contact.copy())


# Columns of the per-car input vector w of the condensed step (see condense):
#   [q_f | v_f | a_f] (3 n_f), then per interface j: (Φq, Φv, Φa) (3 n_i),
#   then per interface j: (s, ṡ, s̈) (3 n_i), then per wheelset k:
#   (F_rem, M_rem, φg, φ̇g) (4 n_w).
Z_FORCE, Z_MOMENT, Z_ROLL, Z_ROLL_RATE = 0, 1, 2, 3


@dataclass(frozen=True)
class CondensedSystem:
    """Newmark effective matrices for one (dt, reference speed) pair.

    With ``w`` the per-car input vector, ``q_f = W_q w + c_q − G Φ q_b`` and the
    car's condensed interface load is ``r = W_r w + c_r``; the bridge solves
    ``(Λ + Σ Φᵀ D Φ) q_b = h_b + Σ Φᵀ r`` and the track's force on the
    car's interface is ``λ = D Φ q_b − r``."""

    dt_s: float
    speed_ref_m_s: float
    newmark: Newmark  # the scheme for dt_s all the matrices below are built with
    w_matrix: np.ndarray  # (c, f + i, n_w): rows W_q then W_r
    w_const: np.ndarray  # (c, f + i)
    g_fi: np.ndarray  # (c, f, i)
    d_ii: np.ndarray  # (c, i, i)
    bridge_diag: np.ndarray  # (N,) Λ
    bridge_history: np.ndarray  # (3, N): h_b = Σ_k bridge_history[k] * (q, v, a)[k]
    newmark_update: np.ndarray  # (3, 3): [q, v, a]_{n+1} = newmark_update @ [q, v, a]_n + newmark_gain * q_{n+1}
    newmark_gain: np.ndarray  # (3,)  (Newmark.update_matrix, Newmark.update_gain)
    k0: np.ndarray | None
    c0: np.ndarray | None
    # W's two factors: W w = [q_f; 0] + T (B' w), T = [A_ff⁻¹; −J_if] (c, f + i, f) condensing the free
    # rows of B' w (c, f + i, n_w): the extended right-hand side (Newmark histories, track offsets,
    # remainder forces; ~7 % of B's entries are not zero) with −K on the free coordinates' q columns
    # (the increment form, see condense).  The compiled kernel forms W w this way, a fifth of the
    # multiply–adds; the numpy step keeps W itself (the reference it is tested against).
    rhs_matrix: np.ndarray | None = None
    rhs_solve: np.ndarray | None = None


def condense(
    layout: CarLayout, contact: ContactModel | None, omega: np.ndarray, zeta: np.ndarray,
    dt_s: float, speed_ref_m_s: float,
) -> CondensedSystem:
    nm = Newmark(dt_s)
    n_c, n_f, n_w = layout.n_cars, layout.n_free, layout.n_wheelsets
    n_i = 3 * n_w
    n_e = n_f + n_i
    damp = layout.damping_e.copy()
    stiff = layout.stiffness_e.copy()
    k0 = c0 = None
    if contact is not None:
        k0, c0 = contact.linearised.matrices(contact.params, speed_ref_m_s)
        k0 = k0.reshape(n_c, n_w, 2, 2)
        c0 = c0.reshape(n_c, n_w, 2, 2)
        b = np.array([[1.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
        for c in range(n_c):
            for j in range(n_w):
                if not contact.mask[c, j]:
                    continue
                cols = [2 * j, 2 * j + 1, n_f + 3 * j + INTERFACE_Y]
                ix = np.ix_(cols, cols)
                stiff[c][ix] += b.T @ k0[c, j] @ b
                damp[c][ix] += b.T @ c0[c, j] @ b
    mass = layout.mass_e
    a_e = nm.effective_matrix(stiff, damp, mass)
    a_ff = a_e[:, :n_f, :n_f].copy()
    pad = ~layout.free_valid
    for c, f in zip(*np.nonzero(pad)):
        a_ff[c, f, f] = 1.0
    a_ff_inv = np.linalg.inv(a_ff)
    a_ff_inv[pad] = 0.0
    a_fi = a_e[:, :n_f, n_f:]
    a_if = a_e[:, n_f:, :n_f]
    g_fi = a_ff_inv @ a_fi
    j_if = a_if @ a_ff_inv
    d_ii = a_e[:, n_f:, n_f:] - a_if @ g_fi

    # B: the extended right-hand side b = load + B w: the Newmark history of the
    # free coordinates and of the interfaces' bridge part, and the track offsets
    m_cols = np.zeros((n_c, n_e, n_e))
    diag = np.arange(n_e)
    m_cols[:, diag, diag] = mass
    hist = nm.history_matrices(m_cols, damp)  # on (q, v, a)
    n_in = 3 * n_f + 6 * n_i + 4 * n_w
    bmat = np.zeros((n_c, n_e, n_in))
    base_i = 3 * n_f
    base_s = 3 * n_f + 3 * n_i
    base_z = 3 * n_f + 6 * n_i
    for k in range(3):
        bmat[:, :, k * n_f:(k + 1) * n_f] = hist[k][:, :, :n_f]
        bmat[:, :, base_i + k:base_s:3] = hist[k][:, :, n_f:]
    for k, mat in enumerate((stiff, damp, m_cols)):
        bmat[:, :, base_s + k:base_z:3] = -mat[:, :, n_f:]
    for k in range(n_w):
        z = base_z + 4 * k
        bmat[:, 2 * k, z + Z_FORCE] = 1.0
        bmat[:, n_f + 3 * k + INTERFACE_Y, z + Z_FORCE] = -1.0
        bmat[:, 2 * k + 1, z + Z_MOMENT] = 1.0
        roll_col = n_f + 3 * k + INTERFACE_ROLL
        bmat[:, :, z + Z_ROLL] = -stiff[:, :, roll_col]
        bmat[:, :, z + Z_ROLL_RATE] = -damp[:, :, roll_col]
    b_f, b_i = bmat[:, :n_f], bmat[:, n_f:]
    l_f, l_i = layout.load_e[:, :n_f], layout.load_e[:, n_f:]
    w_matrix = np.concatenate([a_ff_inv @ b_f, b_i - j_if @ b_f], axis=1)
    w_const = np.concatenate([(a_ff_inv @ l_f[..., None])[..., 0], l_i - (j_if @ l_f[..., None])[..., 0]], axis=1)
    # W's factors in increment form: the free coordinates' q history is A − K on their columns
    # (H_q = a1 M + a0 C), and A_ff⁻¹ (A_ff − K_ff) = I − A_ff⁻¹ K_ff, so W w = [q_f; 0] + T (B' w) with B'
    # taking −K on those columns.  Then B' w holds forces, not a1 M q (~1e11 where q ~ 0.4 m), whose rounding
    # would reach q's last bit and the accelerations (4/dt² of a change of q).
    rhs_matrix = bmat.copy()
    rhs_matrix[:, :, :n_f] = -stiff[:, :, :n_f]
    rhs_solve = np.concatenate([a_ff_inv, -j_if], axis=1)
    # a padded coordinate's row of W is zero: its q_f is taken back out (T 1, B' −1), exactly (x − x = 0)
    for c, f in zip(*np.nonzero(pad)):
        rhs_matrix[c, f, :] = 0.0
        rhs_matrix[c, f, f] = -1.0
        rhs_solve[c, f, f] = 1.0
    return CondensedSystem(dt_s, speed_ref_m_s, nm, w_matrix, w_const, g_fi, d_ii,
                           nm.bridge_diag(omega, zeta), nm.bridge_history(omega, zeta),
                           nm.update_matrix, nm.update_gain, k0, c0, rhs_matrix, rhs_solve)
