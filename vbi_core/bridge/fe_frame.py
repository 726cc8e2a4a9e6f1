"""A small 3D frame finite-element model for building bridge modes.

The model is a set of nodes in global axes (``x`` along the track, ``y`` lateral
to the left, ``z`` up; see docs/CONVENTIONS.md) joined by 2-node Euler–Bernoulli
beam elements with 6 DOFs per node, ordered ``(ux, uy, uz, rx, ry, rz)``.

Element local axes
------------------
Local ``x`` runs from node ``i`` to node ``j``.  Local ``y`` is given by a
reference vector (``ref_vector``, any vector in the local x–y plane) or, by
default:

* for a non-vertical member: local ``y = Z × x_local`` (normalised), so it is
  horizontal and local ``z = x_local × y_local`` points upwards.  For a deck
  element along +x, local axes equal the global ones: ``I_y`` (bending about
  the horizontal axis) governs *vertical* bending, ``I_z`` (about the vertical
  axis) governs *lateral* bending.
* for a vertical member (pier, local x within 1e-6 of ±Z): local ``y`` = global
  ``Y``, local ``z = x_local × Y`` (= −X for a member going up).  So for a pier,
  ``I_y`` is the inertia about the global Y axis (it governs sway *along x*,
  the longitudinal direction) and ``I_z`` is the inertia about the horizontal
  axis along x (it governs the *lateral* sway along y).  Give ``ref_vector`` to
  turn the section otherwise.

Element matrices
----------------
Stiffness: the exact Euler–Bernoulli 12×12 matrix (axial EA/L, torsion GJ/L,
two cubic bending planes).  Mass: the consistent matrix from the same shape
functions (linear axial and torsion, cubic Hermite bending; no rotary inertia of
bending), integrated by 4-point Gauss quadrature (exact).  The torsional mass
per length is ``rho (I_y + I_z)`` unless the section gives
``rot_inertia_kg_m`` (kg·m²/m).  An element may carry non-structural mass
(``extra_mass_kg_m``: track, ballast, parapets) that moves with the axis in all
three translations, with rotational inertia ``extra_mass_kg_m * extra_radius_m**2``
per length about the element axis.

Constraints
-----------
Supports fix any subset of a node's 6 DOFs (names in ``SUPPORT_MASKS`` or a
6-sequence of bools).  ``pinned`` is a fork bearing: ux, uy, uz and the torsion
rx are fixed, the bending rotations are free.  Rigid links tie a slave node to
a master node (``u_s = u_m + θ_m × (x_s − x_m)``, ``θ_s = θ_m``); a shared node
is the simplest rigid joint.  Constraints are applied by a transformation
``u = T q`` onto the independent free DOFs ``q``.

Units: SI (N, m, kg, s).  Errors for bad input raise
:class:`vbi_core.errors.ScenarioError` naming the parameter.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np
import scipy
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .. import mode_cache
from ..errors import ScenarioError
from .modal import MODE_KINDS, ModalBridge, Station, rayleigh_damping_ratios

DOF_NAMES = ("ux", "uy", "uz", "rx", "ry", "rz")
DOFS_PER_NODE = 6

#: Named support masks: True = restrained.  Order (ux, uy, uz, rx, ry, rz).
SUPPORT_MASKS: dict[str, tuple[bool, ...]] = {
    "free": (False,) * 6,
    "fixed": (True,) * 6,
    # fork bearing: translations and torsion fixed, bending rotations free
    "pinned": (True, True, True, True, False, False),
    # longitudinally sliding bearing: as pinned but ux free
    "roller_x": (False, True, True, True, False, False),
    # point supports without torsional restraint
    "pinned_point": (True, True, True, False, False, False),
    "roller_x_point": (False, True, True, False, False, False),
}

#: Energy components used to classify modes, in the order of FrameModes.energy_shares.
ENERGY_COMPONENTS = ("longitudinal", "lateral", "vertical", "torsional")

_GAUSS_XI, _GAUSS_W = np.polynomial.legendre.leggauss(4)
_GAUSS_XI = 0.5 * (_GAUSS_XI + 1.0)  # on [0, 1]
_GAUSS_W = 0.5 * _GAUSS_W


def _positive(name: str, value, *, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ScenarioError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
        cond = ">= 0" if allow_zero else "> 0"
        raise ScenarioError(f"{name} must be finite and {cond}, got {value!r}")
    return v


@dataclass(frozen=True)
class BeamSection:
    """Section and material of a beam element.

    ``Iy_m4`` is the second moment about the local y axis, ``Iz_m4`` about the
    local z axis (see the module docstring for the local axes; for a deck along
    x, Iy governs vertical and Iz lateral bending).  Give ``G_Pa`` or ``nu``
    (default ν = 0.2, concrete).  ``rot_inertia_kg_m`` is the mass moment of
    inertia per unit length about the element axis (kg·m²/m); by default
    ``rho (Iy + Iz)``.
    """

    E_Pa: float
    A_m2: float
    J_m4: float
    Iy_m4: float
    Iz_m4: float
    rho_kg_m3: float
    G_Pa: float | None = None
    nu: float | None = None
    rot_inertia_kg_m: float | None = None
    name: str = ""

    def __post_init__(self):
        p = f"section {self.name!r} " if self.name else "section "
        for attr in ("E_Pa", "A_m2", "J_m4", "Iy_m4", "Iz_m4"):
            object.__setattr__(self, attr, _positive(p + attr, getattr(self, attr)))
        object.__setattr__(self, "rho_kg_m3", _positive(p + "rho_kg_m3", self.rho_kg_m3, allow_zero=True))
        if self.G_Pa is not None:
            object.__setattr__(self, "G_Pa", _positive(p + "G_Pa", self.G_Pa))
        if self.nu is not None:
            nu = float(self.nu)
            if not (-1.0 < nu < 0.5):
                raise ScenarioError(f"{p}nu must be in (-1, 0.5), got {self.nu!r}")
        if self.rot_inertia_kg_m is not None:
            object.__setattr__(
                self, "rot_inertia_kg_m", _positive(p + "rot_inertia_kg_m", self.rot_inertia_kg_m, allow_zero=True)
            )

    @property
    def shear_modulus_Pa(self) -> float:
        if self.G_Pa is not None:
            return float(self.G_Pa)
        nu = 0.2 if self.nu is None else float(self.nu)
        return self.E_Pa / (2.0 * (1.0 + nu))

    @property
    def mass_kg_m(self) -> float:
        return self.rho_kg_m3 * self.A_m2

    @property
    def polar_mass_kg_m(self) -> float:
        """Mass moment of inertia per length about the axis (kg·m²/m)."""
        if self.rot_inertia_kg_m is not None:
            return float(self.rot_inertia_kg_m)
        return self.rho_kg_m3 * (self.Iy_m4 + self.Iz_m4)


@dataclass(frozen=True)
class BeamElement:
    """A 2-node beam between nodes ``i`` and ``j`` (indices into the model)."""

    i: int
    j: int
    section: BeamSection
    R: np.ndarray  # (3, 3) rows: local x, y, z unit vectors in global axes
    length_m: float
    extra_mass_kg_m: float = 0.0
    extra_radius_m: float = 0.0
    deck: bool = False

    @property
    def mass_kg_m(self) -> float:
        return self.section.mass_kg_m + self.extra_mass_kg_m

    @property
    def polar_mass_kg_m(self) -> float:
        return self.section.polar_mass_kg_m + self.extra_mass_kg_m * self.extra_radius_m**2

    @property
    def transform(self) -> np.ndarray:
        """12×12 global-to-local DOF transformation Λ (d_local = Λ d_global)."""
        lam = np.zeros((12, 12))
        for b in range(4):
            lam[3 * b : 3 * b + 3, 3 * b : 3 * b + 3] = self.R
        return lam


def local_axes(xi: np.ndarray, xj: np.ndarray, ref_vector=None) -> tuple[np.ndarray, float]:
    """Rotation matrix (rows = local x, y, z in global axes) and length of a member."""
    d = np.asarray(xj, float) - np.asarray(xi, float)
    L = float(np.linalg.norm(d))
    if L <= 0.0:
        raise ScenarioError("element has zero length (its two nodes coincide)")
    ex = d / L
    if ref_vector is None:
        if abs(ex[2]) > 1.0 - 1e-6:  # vertical member
            ref = np.array([0.0, 1.0, 0.0])
            ey = ref - ex * (ex @ ref)
        else:
            ey = np.cross([0.0, 0.0, 1.0], ex)
    else:
        ref = np.asarray(ref_vector, float)
        if ref.shape != (3,):
            raise ScenarioError("ref_vector must have 3 components")
        ey = ref - ex * (ex @ ref)
        if np.linalg.norm(ey) < 1e-9 * max(np.linalg.norm(ref), 1e-300):
            raise ScenarioError("ref_vector must not be parallel to the element axis")
    ey = ey / np.linalg.norm(ey)
    ez = np.cross(ex, ey)
    return np.vstack([ex, ey, ez]), L


def hermite(xi, L: float):
    """Cubic Hermite functions (H1..H4) and their s-derivatives at ξ = s/L in [0, 1]."""
    xi = np.asarray(xi, float)
    H = np.stack(
        [1 - 3 * xi**2 + 2 * xi**3, L * (xi - 2 * xi**2 + xi**3), 3 * xi**2 - 2 * xi**3, L * (-(xi**2) + xi**3)]
    )
    dH = np.stack([(-6 * xi + 6 * xi**2) / L, 1 - 4 * xi + 3 * xi**2, (6 * xi - 6 * xi**2) / L, -2 * xi + 3 * xi**2])
    return H, dH


def shape_matrix(xi: float, L: float) -> np.ndarray:
    """4×12 matrix giving local (u, v, w, θx) on the axis at ξ from the local DOFs.

    Local DOFs per node: (u, v, w, θx, θy, θz); v uses (v, θz) with dv/ds = θz,
    w uses (w, θy) with dw/ds = −θy (right-handed rotations).
    """
    H, _ = hermite(xi, L)
    N = np.zeros((4, 12))
    N[0, 0], N[0, 6] = 1 - xi, xi
    N[1, [1, 5, 7, 11]] = H
    N[2, [2, 4, 8, 10]] = H * np.array([1.0, -1.0, 1.0, -1.0])
    N[3, 3], N[3, 9] = 1 - xi, xi
    return N


def element_stiffness_local(L: float, sec: BeamSection) -> np.ndarray:
    """12×12 Euler–Bernoulli stiffness in local axes."""
    E, G = sec.E_Pa, sec.shear_modulus_Pa
    k = np.zeros((12, 12))
    ea, gj = E * sec.A_m2 / L, G * sec.J_m4 / L
    for a, c in ((0, 6), (3, 9)):
        val = ea if a == 0 else gj
        k[a, a] += val
        k[c, c] += val
        k[a, c] -= val
        k[c, a] -= val

    def bend(EI, s):
        kb = EI / L**3 * np.array(
            [
                [12, 6 * L, -12, 6 * L],
                [6 * L, 4 * L**2, -6 * L, 2 * L**2],
                [-12, -6 * L, 12, -6 * L],
                [6 * L, 2 * L**2, -6 * L, 4 * L**2],
            ]
        )
        D = np.diag([1.0, s, 1.0, s])
        return D @ kb @ D

    iv = [1, 5, 7, 11]
    iw = [2, 4, 8, 10]
    k[np.ix_(iv, iv)] += bend(E * sec.Iz_m4, 1.0)
    k[np.ix_(iw, iw)] += bend(E * sec.Iy_m4, -1.0)
    return k


def _element_rot_mass_local(el: BeamElement) -> np.ndarray:
    """Local consistent torsional (rotary) mass: ∫ I_p N_θᵀ N_θ ds (linear N_θ)."""
    L, ip = el.length_m, el.polar_mass_kg_m
    me = np.zeros((12, 12))
    me[np.ix_([3, 9], [3, 9])] = ip * L / 6.0 * np.array([[2.0, 1.0], [1.0, 2.0]])
    return me


@dataclass(frozen=True)
class FrameModes:
    """Result of :func:`solve_modes`.

    ``shapes`` are full nodal DOF vectors (n_nodes*6, N), mass-normalised
    (φᵀMφ = 1) and sign-normalised (see :func:`solve_modes`).
    ``energy_shares`` (N, 4) are the shares of modal kinetic energy in
    longitudinal, lateral, vertical translation and rotation about member axes
    (``ENERGY_COMPONENTS``).
    """

    omega_rad_s: np.ndarray
    shapes: np.ndarray
    energy_shares: np.ndarray
    kinds: tuple[str, ...]

    @property
    def n_modes(self) -> int:
        return int(self.omega_rad_s.shape[0])

    @property
    def frequency_hz(self) -> np.ndarray:
        return self.omega_rad_s / (2.0 * np.pi)

    def node_shape(self, mode: int) -> np.ndarray:
        """(n_nodes, 6) nodal DOFs of one mode."""
        return self.shapes[:, mode].reshape(-1, DOFS_PER_NODE)


class FrameModel:
    """Nodes, beam elements, supports and rigid links of a 3D frame."""

    def __init__(self, name: str = "frame"):
        self.name = name
        self._nodes: list[np.ndarray] = []
        self.elements: list[BeamElement] = []
        self.supports: dict[int, np.ndarray] = {}
        self.rigid_links: dict[int, int] = {}  # slave -> master
        self.node_masses: dict[int, np.ndarray] = {}
        self.metadata: dict = {}
        self._cache: dict = {}

    # ----------------------------------------------------------------- building
    @property
    def nodes(self) -> np.ndarray:
        return np.array(self._nodes).reshape(-1, 3)

    @property
    def n_nodes(self) -> int:
        return len(self._nodes)

    @property
    def n_dof(self) -> int:
        return DOFS_PER_NODE * self.n_nodes

    @property
    def deck_elements(self) -> list[int]:
        return [k for k, e in enumerate(self.elements) if e.deck]

    def _check_node(self, n: int, what: str = "node") -> int:
        if not isinstance(n, (int, np.integer)) or not (0 <= int(n) < self.n_nodes):
            raise ScenarioError(f"{what} {n!r} is not a node of model {self.name!r}")
        return int(n)

    def add_node(self, x_m: float, y_m: float = 0.0, z_m: float = 0.0) -> int:
        p = np.array([x_m, y_m, z_m], dtype=float)
        if not np.all(np.isfinite(p)):
            raise ScenarioError(f"node coordinates must be finite, got {(x_m, y_m, z_m)!r}")
        self._nodes.append(p)
        self._cache.clear()
        return len(self._nodes) - 1

    def add_element(
        self,
        i: int,
        j: int,
        section: BeamSection,
        *,
        ref_vector=None,
        extra_mass_kg_m: float = 0.0,
        extra_radius_m: float = 0.0,
        deck: bool = False,
    ) -> int:
        """Add a beam from node ``i`` to node ``j``; ``deck=True`` marks it as part
        of the track (girder) line used by :func:`modes_along_track`."""
        i, j = self._check_node(i, "element node i"), self._check_node(j, "element node j")
        if not isinstance(section, BeamSection):
            raise ScenarioError("section must be a BeamSection")
        em = _positive("extra_mass_kg_m", extra_mass_kg_m, allow_zero=True)
        er = _positive("extra_radius_m", extra_radius_m, allow_zero=True)
        R, L = local_axes(self._nodes[i], self._nodes[j], ref_vector)
        self.elements.append(BeamElement(i, j, section, R, L, em, er, bool(deck)))
        self._cache.clear()
        return len(self.elements) - 1

    def add_support(self, node: int, kind: str | Sequence[bool] = "fixed") -> None:
        """Restrain DOFs of ``node``: a name from ``SUPPORT_MASKS`` or 6 bools
        (ux, uy, uz, rx, ry, rz; True = fixed).  Repeated calls combine."""
        node = self._check_node(node, "support node")
        if isinstance(kind, str):
            if kind not in SUPPORT_MASKS:
                raise ScenarioError(f"support kind {kind!r} unknown; use one of {sorted(SUPPORT_MASKS)} or 6 bools")
            mask = np.array(SUPPORT_MASKS[kind], bool)
        else:
            mask = np.asarray(kind, bool).ravel()
            if mask.shape != (6,):
                raise ScenarioError(f"support mask must have 6 entries (ux, uy, uz, rx, ry, rz), got {kind!r}")
        if node in self.rigid_links:
            raise ScenarioError(f"support node {node} is the slave of a rigid link; support its master instead")
        self.supports[node] = self.supports.get(node, np.zeros(6, bool)) | mask
        self._cache.clear()

    def add_rigid_link(self, master: int, slave: int) -> None:
        """Tie ``slave`` rigidly to ``master`` (e.g. a pier top below the girder centroid)."""
        master = self._check_node(master, "rigid link master")
        slave = self._check_node(slave, "rigid link slave")
        if master == slave:
            raise ScenarioError("rigid link master and slave must differ")
        if master in self.rigid_links:
            raise ScenarioError(f"rigid link master {master} is itself a slave; link to its master")
        if slave in self.rigid_links or slave in self.rigid_links.values():
            raise ScenarioError(f"rigid link slave {slave} is already linked")
        if slave in self.supports:
            raise ScenarioError(f"rigid link slave {slave} has a support; support the master instead")
        self.rigid_links[slave] = master
        self._cache.clear()

    def add_node_mass(self, node: int, mass_kg: float, inertia_kg_m2=(0.0, 0.0, 0.0)) -> None:
        """Lumped mass (all three translations) and rotational inertias (about x, y, z)."""
        node = self._check_node(node, "node mass node")
        m = _positive("mass_kg", mass_kg, allow_zero=True)
        inertia = np.asarray(inertia_kg_m2, float)
        if inertia.shape != (3,) or np.any(inertia < 0) or not np.all(np.isfinite(inertia)):
            raise ScenarioError(f"inertia_kg_m2 must be 3 finite values >= 0, got {inertia_kg_m2!r}")
        self.node_masses[node] = self.node_masses.get(node, np.zeros(6)) + np.r_[m, m, m, inertia]
        self._cache.clear()

    def dof(self, node: int, comp: int | str) -> int:
        c = DOF_NAMES.index(comp) if isinstance(comp, str) else int(comp)
        return DOFS_PER_NODE * int(node) + c

    # --------------------------------------------------------------- assembly
    def _element_dofs(self, el: BeamElement) -> np.ndarray:
        return np.r_[np.arange(6 * el.i, 6 * el.i + 6), np.arange(6 * el.j, 6 * el.j + 6)]

    def assemble(self) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """Global (unconstrained) stiffness and mass, sparse (n_dof × n_dof)."""
        if "KM" not in self._cache:
            K = self._assemble(lambda el: el.transform.T @ element_stiffness_local(el.length_m, el.section) @ el.transform)
            parts = self.mass_components()
            M = parts[0] + parts[1] + parts[2] + parts[3]
            self._cache["KM"] = (K, M.tocsr())
        return self._cache["KM"]

    def _assemble(self, fn) -> sp.csr_matrix:
        rows, cols, vals = [], [], []
        for el in self.elements:
            ke = fn(el)
            d = self._element_dofs(el)
            rows.append(np.repeat(d, 12))
            cols.append(np.tile(d, 12))
            vals.append(ke.ravel())
        n = self.n_dof
        if not rows:
            return sp.csr_matrix((n, n))
        return sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()

    def mass_components(self) -> tuple[sp.csr_matrix, ...]:
        """Mass split by kinetic-energy component: translation along global x,
        y, z, and rotation (torsional mass about member axes + lumped rotary).
        Their sum is the global mass matrix."""
        if "Mparts" in self._cache:
            return self._cache["Mparts"]
        out = []
        for g in (0, 1, 2, "rot"):
            rows, cols, vals = [], [], []
            for el in self.elements:
                me = _element_rot_mass_local(el) if g == "rot" else _global_direction_mass(el, g)
                lam = el.transform
                me = lam.T @ me @ lam
                d = self._element_dofs(el)
                rows.append(np.repeat(d, 12))
                cols.append(np.tile(d, 12))
                vals.append(me.ravel())
            out.append(self._coo(rows, cols, vals, lumped=g))
        self._cache["Mparts"] = tuple(out)
        return self._cache["Mparts"]

    def _coo(self, rows, cols, vals, lumped) -> sp.csr_matrix:
        n = self.n_dof
        for node, mv in self.node_masses.items():
            idx = [lumped] if lumped != "rot" else [3, 4, 5]
            for c in idx:
                rows.append(np.array([6 * node + c]))
                cols.append(np.array([6 * node + c]))
                vals.append(np.array([mv[c]]))
        if not rows:
            return sp.csr_matrix((n, n))
        return sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()

    def constraint_matrix(self) -> sp.csr_matrix:
        """T (n_dof × n_free) with u = T q over the independent free DOFs q."""
        if "T" in self._cache:
            return self._cache["T"]
        n = self.n_nodes
        # independent DOFs: nodes that are not slaves, minus restrained ones
        col = -np.ones(self.n_dof, dtype=int)
        nf = 0
        for node in range(n):
            if node in self.rigid_links:
                continue
            mask = self.supports.get(node, np.zeros(6, bool))
            for c in range(6):
                if not mask[c]:
                    col[6 * node + c] = nf
                    nf += 1
        rows, cols, vals = [], [], []
        for node in range(n):
            if node in self.rigid_links:
                continue
            for c in range(6):
                if col[6 * node + c] >= 0:
                    rows.append(6 * node + c)
                    cols.append(col[6 * node + c])
                    vals.append(1.0)
        for slave, master in self.rigid_links.items():
            r = self._nodes[slave] - self._nodes[master]
            # u_s = u_m + θ_m × r = u_m - [r]× θ_m ; θ_s = θ_m
            rx = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
            A = np.zeros((6, 6))
            A[:3, :3] = np.eye(3)
            A[:3, 3:] = -rx
            A[3:, 3:] = np.eye(3)
            for a in range(6):
                for b in range(6):
                    cm = col[6 * master + b]
                    if A[a, b] != 0.0 and cm >= 0:
                        rows.append(6 * slave + a)
                        cols.append(cm)
                        vals.append(A[a, b])
        T = sp.coo_matrix((vals, (rows, cols)), shape=(self.n_dof, nf)).tocsr()
        self._cache["T"] = T
        return T

    def reduced(self) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix]:
        """(K_r, M_r, T): constrained stiffness and mass, and the transformation."""
        if "red" not in self._cache:
            if not self.elements:
                raise ScenarioError(f"model {self.name!r} has no elements")
            K, M = self.assemble()
            T = self.constraint_matrix()
            Kr = (T.T @ K @ T).tocsr()
            Mr = (T.T @ M @ T).tocsr()
            d = Kr.diagonal()
            scale = np.max(np.abs(d)) if d.size else 0.0
            if d.size == 0:
                raise ScenarioError(f"model {self.name!r} has no free DOFs")
            bad = np.flatnonzero(np.abs(d) <= 1e-14 * scale)
            if bad.size:
                Td = T.tocsc()
                full = [int(Td[:, b].nonzero()[0][0]) for b in bad[:3]]
                where = ", ".join(f"node {f // 6} {DOF_NAMES[f % 6]}" for f in full)
                raise ScenarioError(f"model {self.name!r}: DOFs with no stiffness ({where}); a node is not connected")
            self._cache["red"] = (Kr, Mr, T)
        return self._cache["red"]

    # --------------------------------------------------------------- deck line
    def deck_line(self, deck_elements: Sequence[int] | None = None):
        """Deck elements sorted along x, with their x ranges: (ids, x0, x1)."""
        ids = self.deck_elements if deck_elements is None else [int(e) for e in deck_elements]
        if not ids:
            raise ScenarioError(f"model {self.name!r} has no deck elements (add_element(..., deck=True))")
        x0, x1 = [], []
        for e in ids:
            if not (0 <= e < len(self.elements)):
                raise ScenarioError(f"deck element {e} is not an element of model {self.name!r}")
            el = self.elements[e]
            if abs(abs(el.R[0, 0]) - 1.0) > 1e-9:
                raise ScenarioError(f"deck element {e} is not along the x axis (the track line)")
            a, b = self._nodes[el.i][0], self._nodes[el.j][0]
            x0.append(min(a, b))
            x1.append(max(a, b))
        order = np.argsort(x0, kind="stable")
        ids = [ids[k] for k in order]
        x0 = np.array(x0)[order]
        x1 = np.array(x1)[order]
        tol = 1e-9 * max(1.0, x1[-1] - x0[0])
        if np.any(np.abs(x0[1:] - x1[:-1]) > tol):
            k = int(np.flatnonzero(np.abs(x0[1:] - x1[:-1]) > tol)[0])
            raise ScenarioError(f"deck line has a gap or overlap near x = {x1[k]:.3f} m")
        return ids, x0, x1

    def deck_support_x(self, deck_elements=None) -> list[float]:
        """x of deck nodes that are supported vertically, rigidly linked or joined
        to non-deck members (support lines), plus the deck ends."""
        ids, x0, x1 = self.deck_line(deck_elements)
        deck_nodes = {n for e in ids for n in (self.elements[e].i, self.elements[e].j)}
        other_nodes = {n for k, el in enumerate(self.elements) if not el.deck for n in (el.i, el.j)}
        linked = set(self.rigid_links.values()) | set(self.rigid_links)
        xs = {float(x0[0]), float(x1[-1])}
        for n in deck_nodes:
            if (n in self.supports and self.supports[n][2]) or n in other_nodes or n in linked:
                xs.add(float(self._nodes[n][0]))
        xs = sorted(xs)
        out = [xs[0]]
        for x in xs[1:]:
            if x - out[-1] > 1e-6:
                out.append(x)
        return out


def _global_direction_mass(el: BeamElement, g: int) -> np.ndarray:
    """Local-DOF mass of the translation along global axis g (∫ m n_gᵀ n_g)."""
    L = el.length_m
    m = el.mass_kg_m
    me = np.zeros((12, 12))
    for xi, w in zip(_GAUSS_XI, _GAUSS_W):
        N = shape_matrix(xi, L)[:3]  # local translations
        ng = el.R[:, g] @ N  # global component g = sum_d R[d, g] u_d
        me += w * L * m * np.outer(ng, ng)
    return me


# ------------------------------------------------------------------ eigen solve
def classify_mode(shares: np.ndarray, dominance: float = 0.5) -> str:
    """Kind of a mode from its kinetic-energy shares (longitudinal, lateral,
    vertical, torsional): the component holding at least ``dominance`` of the
    kinetic energy, otherwise 'mixed'."""
    k = int(np.argmax(shares))
    return ENERGY_COMPONENTS[k] if shares[k] >= dominance else "mixed"


def solve_modes(
    model: FrameModel,
    n_modes: int | None = None,
    cutoff_rad_s: float | None = None,
    *,
    dominance: float = 0.5,
    sparse_above: int = 3000,
) -> FrameModes:
    """Lowest modes of K φ = ω² M φ, up to ``cutoff_rad_s`` and/or ``n_modes``.

    With both given: the modes below the cut-off, at most ``n_modes``.  With
    neither: 20 modes.  Up to ``sparse_above`` free DOFs the dense
    ``scipy.linalg.eigh`` solves the (diagonally scaled) inverse problem
    M φ = (1/ω²) K φ for its largest eigenvalues; larger models use
    ``scipy.sparse.linalg.eigsh`` in shift-invert mode about 0.  A mechanism
    (K singular) raises ScenarioError.  Shapes are mass-normalised (φᵀMφ = 1) and
    sign-normalised: the DOF of largest magnitude in the mode's dominant
    component (translations along the dominant axis; rotations for torsional;
    all translations for mixed) is made positive.

    Kind rule: the modal kinetic energy ½ φᵀ M φ is split exactly into
    translation along global x ('longitudinal'), y ('lateral'), z ('vertical')
    and rotation about member axes incl. non-structural rotary mass
    ('torsional') by :meth:`FrameModel.mass_components`; the kind is the
    component with at least ``dominance`` (default 0.5) of the energy, else
    'mixed'.
    """
    if n_modes is None and cutoff_rad_s is None:
        n_modes = 20
    if n_modes is not None:
        if not isinstance(n_modes, (int, np.integer)) or n_modes < 1:
            raise ScenarioError(f"n_modes must be an integer >= 1, got {n_modes!r}")
    if cutoff_rad_s is not None:
        cutoff_rad_s = _positive("cutoff_rad_s", cutoff_rad_s)
    if not (0.0 < dominance <= 1.0):
        raise ScenarioError(f"dominance must be in (0, 1], got {dominance!r}")
    Kr, Mr, T = model.reduced()
    parts = model.mass_components()
    # the same model solved before (another run, another process): the stored solution
    key = mode_cache.model_key(Kr, Mr, T, *parts, n_modes, cutoff_rad_s, dominance, sparse_above,
                               _SOLVER_IDENTITY, scipy.__version__)
    hit = mode_cache.load(key)
    if hit is not None:
        return FrameModes(hit["omega_rad_s"], hit["shapes"], hit["energy_shares"],
                          tuple(str(k) for k in hit["kinds"]))
    n = Kr.shape[0]
    # symmetric diagonal scaling (unit mass diagonal): same eigenvalues, better conditioning
    md = Mr.diagonal().copy()
    if not np.any(md > 0.0):
        raise ScenarioError(f"model {model.name!r} has no mass")
    md[md <= 0.0] = np.mean(md[md > 0.0])  # massless DOFs: any scale will do
    Dg = sp.diags(1.0 / np.sqrt(md))
    Kr_s, Mr_s = (Dg @ Kr @ Dg).tocsr(), (Dg @ Mr @ Dg).tocsr()
    if n_modes is not None and n_modes > n:
        n_modes = n
    if n <= sparse_above:
        Kd, Md = Kr_s.toarray(), Mr_s.toarray()
        Kd = 0.5 * (Kd + Kd.T)
        Md = 0.5 * (Md + Md.T)
        # inverse problem M φ = μ K φ, μ = 1/ω²: the lowest modes are the
        # largest μ, which keeps them accurate when M spans many decades
        try:
            if cutoff_rad_s is not None:
                mu, q = scipy.linalg.eigh(Md, Kd, subset_by_value=(1.0 / cutoff_rad_s**2, np.inf))
            else:
                mu, q = scipy.linalg.eigh(Md, Kd, subset_by_index=(n - n_modes, n - 1))
        except np.linalg.LinAlgError:
            raise ScenarioError(
                f"model {model.name!r} has a mechanism (stiffness not positive definite); check the supports"
            ) from None
        mu, q = mu[::-1], q[:, ::-1]
        if n_modes is not None:
            mu, q = mu[:n_modes], q[:, :n_modes]
        if mu.size and mu[0] <= 0.0:
            raise ScenarioError(f"model {model.name!r} has a mechanism; check the supports")
        w2 = 1.0 / mu
        q = q / np.sqrt(np.einsum("ij,ij->j", q, Md @ q))
    else:
        k = n_modes if n_modes is not None else 20
        while True:
            k = min(k, n - 2)
            try:
                w2, q = spla.eigsh(Kr_s.tocsc(), k=k, M=Mr_s.tocsc(), sigma=0.0, which="LM")
            except (RuntimeError, ValueError) as exc:
                raise ScenarioError(
                    f"model {model.name!r}: sparse eigen-solution failed ({exc}); check the supports for a mechanism"
                ) from None
            o = np.argsort(w2)
            w2, q = w2[o], q[:, o]
            if cutoff_rad_s is None or w2[-1] > cutoff_rad_s**2 or k >= n - 2 or (n_modes is not None and k >= n_modes):
                break
            k *= 2
        if cutoff_rad_s is not None:
            keep = w2 <= cutoff_rad_s**2
            w2, q = w2[keep], q[:, keep]
        if n_modes is not None:
            w2, q = w2[:n_modes], q[:, :n_modes]
        q = q / np.sqrt(np.einsum("ij,ij->j", q, Mr_s @ q))
    if w2.size == 0:
        raise ScenarioError(f"model {model.name!r}: no modes below cutoff_rad_s = {cutoff_rad_s}")
    q = Dg @ q
    ref = np.mean(Kr.diagonal()) / np.mean(md)  # a typical ω² scale of the model
    if w2[0] <= 1e-10 * ref:
        raise ScenarioError(
            f"model {model.name!r} has a mechanism (zero-frequency mode, ω² = {w2[0]:.3g}); check the supports"
        )
    phi = np.asarray(T @ q)
    shares = np.stack([np.einsum("ij,ij->j", phi, P @ phi) for P in parts], axis=1)
    shares = shares / shares.sum(axis=1, keepdims=True)
    kinds = tuple(classify_mode(s, dominance) for s in shares)
    # sign normalisation
    for k, kind in enumerate(kinds):
        v = phi[:, k].reshape(-1, 6)
        if kind == "torsional":
            sel = v[:, 3:]
        elif kind == "mixed":
            sel = v[:, :3]
        else:
            sel = v[:, [ENERGY_COMPONENTS.index(kind)]]
        flat = sel.ravel()
        if flat[np.argmax(np.abs(flat))] < 0:
            phi[:, k] *= -1.0
    omega = np.sqrt(w2)
    mode_cache.save(key, {"omega_rad_s": omega, "shapes": phi, "energy_shares": shares, "kinds": np.array(kinds)})
    return FrameModes(omega, phi, shares, kinds)


#: the eigen-solver's own source: a change to it makes every cached solution a miss
_SOLVER_IDENTITY = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()


# ----------------------------------------------------------- deck interpolation
def _deck_locate(model: FrameModel, x: np.ndarray, deck_elements=None):
    ids, x0, x1 = model.deck_line(deck_elements)
    x = np.atleast_1d(np.asarray(x, float))
    tol = 1e-9 * max(1.0, x1[-1] - x0[0])
    if np.any(x < x0[0] - tol) or np.any(x > x1[-1] + tol):
        raise ScenarioError(
            f"track_x_m must lie on the deck, [{x0[0]:.3f}, {x1[-1]:.3f}] m; got [{x.min():.3f}, {x.max():.3f}]"
        )
    k = np.clip(np.searchsorted(x0, x, side="right") - 1, 0, len(ids) - 1)
    return ids, k, x0, x1, x


def _deck_interp_matrix(model: FrameModel, el: BeamElement, x: float) -> np.ndarray:
    """3×12 matrix: global (uz, uy, rx) on the deck axis at x from the element's
    global DOFs (Hermite cubic bending, linear torsion)."""
    xi_node = model._nodes[el.i][0]
    s = (x - xi_node) * el.R[0, 0]  # distance from node i along the element
    xi = float(np.clip(s / el.length_m, 0.0, 1.0))
    N = shape_matrix(xi, el.length_m)  # local (u, v, w, θx)
    Rt = el.R.T
    glob = Rt @ N[:3]  # global translations
    rx = Rt[0, 0] * N[3]  # global roll: local x is ±X, so rx = R[0,0] θx_local
    A = np.vstack([glob[2], glob[1], rx]) @ el.transform
    return A


def deck_displacement(model: FrameModel, u, x_m, deck_elements=None) -> np.ndarray:
    """Deck (uz, uy, rx) at track coordinates ``x_m`` from nodal displacements
    ``u`` ((n_nodes, 6) or flat).  Returns (n_x, 3) [or (n_x, 3, N) for a
    matrix of N displacement vectors]."""
    U = np.asarray(u, float)
    single = U.size == model.n_dof
    if single:
        U = U.reshape(model.n_dof, 1)
    elif not (U.ndim == 2 and U.shape[0] == model.n_dof):
        raise ScenarioError(f"displacements must be (n_nodes, 6), ({model.n_dof},) or ({model.n_dof}, N)")
    ids, k, _, _, x = _deck_locate(model, x_m, deck_elements)
    out = np.zeros((x.size, 3, U.shape[1]))
    for p, (xp, kp) in enumerate(zip(x, k)):
        el = model.elements[ids[kp]]
        d = model._element_dofs(el)
        out[p] = _deck_interp_matrix(model, el, xp) @ U[d]
    return out[:, :, 0] if single else out


#: a component (uz, uy, rx) of a mode whose largest magnitude along the deck is at most this fraction of that
#: component's largest over all modes is taken as zero: the eigen-solver's round-off of a motion the structure
#: does not couple to the mode (the out-of-plane part of an in-plane mode of a frame symmetric about its
#: vertical plane: 4e-12 on the paper-2014 frame, whose smallest coupled component is 4e-4)
DECOUPLED_TOL = 1e-9


def drop_decoupled(shapes: np.ndarray, tol: float = DECOUPLED_TOL) -> np.ndarray:
    """``shapes`` (n_x, 3, N) with every (component, mode) at or below ``tol`` of its component's largest set to
    exactly zero, where the mode keeps a component above it (a mode that barely moves the deck line at all, a
    girder's longitudinal sway, is left as it is: a mode file holds no mode without deck motion).  A decoupled
    component then reads as zero in every table made from it, and the solver's products over the modes a
    wheel's vertical or lateral row meets skip the modes it does not meet (:func:`vbi_core.system.mode_support`);
    the responses move by far less than the solver's own tolerances."""
    peak = np.abs(shapes).max(axis=0)  # (3, N)
    noise = peak <= tol * peak.max(axis=1, keepdims=True)
    noise &= ~noise.all(axis=0)
    if not noise.any():
        return shapes
    out = np.array(shapes, dtype=float, copy=True)
    out[:, noise] = 0.0
    return out


def modes_along_track(
    model: FrameModel,
    eig: FrameModes,
    track_x_m=None,
    deck_elements: Sequence[int] | None = None,
    *,
    spacing_m: float = 0.5,
    name: str | None = None,
    zeta: float = 0.05,
    damping_ratios=None,
    rail_height_m: float = 0.0,
    track_eccentricity_m: float = 0.0,
    span_ends_m: Sequence[float] | None = None,
    extra_stations: Iterable[Station] = (),
    metadata: Mapping | None = None,
) -> ModalBridge:
    """Sample the FE modes along the track (deck girder) line as a ModalBridge.

    ``track_x_m``: sample positions (default: uniform over the deck with spacing
    ≤ ``spacing_m`` = 0.5 m).  ``deck_elements``: the girder line (default: the
    elements added with ``deck=True``); they must be along x and contiguous.
    Inside each element vertical (uz) and lateral (uy) displacements use the
    cubic Hermite functions of the nodal displacements and bending rotations,
    the torsion (rx) is linear.  Samples are in 1/√kg (rad/(m√kg) for torsion)
    because the FE modes are mass-normalised in kg.

    Damping: ``damping_ratios`` (scalar or per mode) if given, else Rayleigh
    damping with ratio ``zeta`` at the first two frequencies
    (:func:`vbi_core.bridge.modal.rayleigh_damping_ratios`).
    Kinds come from ``eig.kinds`` (rule in :func:`solve_modes`): the modal
    kinetic energy φᵀMφ is split exactly into translation along global x
    ('longitudinal'), y ('lateral'), z ('vertical') and rotation about the
    member axes ('torsional'); a mode takes the kind of the component that
    holds at least half of it (``dominance`` = 0.5), else 'mixed'.
    Stations: every mid-span, ``span{k}-mid`` (k from 1), between consecutive
    ``span_ends_m`` (default :meth:`FrameModel.deck_support_x`).
    ``metadata`` of the result holds ``fe_model`` and ``fe_modes`` (plus the
    given entries) and ``energy_shares``.
    """
    ids, x0, x1 = model.deck_line(deck_elements)
    if track_x_m is None:
        spacing_m = _positive("spacing_m", spacing_m)
        n = int(np.ceil((x1[-1] - x0[0]) / spacing_m - 1e-9)) + 1
        x = np.linspace(x0[0], x1[-1], max(n, 2))
    else:
        x = np.asarray(track_x_m, float).ravel()
        if x.size < 2 or np.any(np.diff(x) <= 0):
            raise ScenarioError("track_x_m must be strictly increasing with at least 2 points")
    S = deck_displacement(model, eig.shapes, x, ids)  # (n_x, 3, N)
    if S.ndim == 2:
        S = S[:, :, None]
    S = drop_decoupled(S)
    w = eig.omega_rad_s
    if damping_ratios is not None:
        z = np.broadcast_to(np.asarray(damping_ratios, float), w.shape).copy()
        if np.any(z < 0) or not np.all(np.isfinite(z)):
            raise ScenarioError("damping_ratios must be finite and >= 0")
    else:
        zeta = _positive("zeta", zeta, allow_zero=True)
        w2 = w[1] if w.size > 1 else w[0]
        z = rayleigh_damping_ratios(w, zeta, w[0], w2)
    ends = list(model.deck_support_x(ids) if span_ends_m is None else [float(v) for v in span_ends_m])
    stations = tuple(Station(f"span{k + 1}-mid", 0.5 * (a + b)) for k, (a, b) in enumerate(zip(ends[:-1], ends[1:])))
    stations = stations + tuple(extra_stations)
    md = {"source": "fe_frame", "fe_model": model, "fe_modes": eig, "energy_shares": eig.energy_shares}
    if metadata:
        md.update(metadata)
    return ModalBridge(
        name=name or model.name,
        omega_rad_s=np.array(w, float),
        damping_ratio=np.asarray(z, float),
        x_m=x,
        vertical=np.ascontiguousarray(S[:, 0, :]),
        lateral=np.ascontiguousarray(S[:, 1, :]),
        torsion=np.ascontiguousarray(S[:, 2, :]),
        kinds=tuple(eig.kinds),
        stations=stations,
        rail_height_m=float(rail_height_m),
        track_eccentricity_m=float(track_eccentricity_m),
        span_ends_m=tuple(ends),
        metadata=md,
    )


# ------------------------------------------------------------------- statics
def _load_vector(model: FrameModel, loads) -> np.ndarray:
    n = model.n_dof
    if isinstance(loads, Mapping):
        f = np.zeros(n)
        for node, vec in loads.items():
            node = model._check_node(node, "load node")
            v = np.asarray(vec, float).ravel()
            if v.shape != (6,):
                raise ScenarioError(f"load on node {node} must have 6 components (Fx, Fy, Fz, Mx, My, Mz)")
            f[6 * node : 6 * node + 6] += v
        return f
    f = np.asarray(loads, float)
    if f.size != n:
        raise ScenarioError(f"loads must have {n} entries (6 per node) or be a dict node -> 6-vector")
    return f.ravel().copy()


def static_deflection(model: FrameModel, loads) -> np.ndarray:
    """Solve K u = f with the supports and rigid links; returns u as (n_nodes, 6).

    ``loads``: a flat or (n_nodes, 6) array of nodal forces/moments in global
    axes, or a dict ``{node: (Fx, Fy, Fz, Mx, My, Mz)}``.
    """
    f = _load_vector(model, loads)
    Kr, _, T = model.reduced()
    q = spla.spsolve(Kr.tocsc(), T.T @ f)
    return np.asarray(T @ q).reshape(-1, 6)


def point_load_on_deck(
    model: FrameModel, x_m: float, Fz_N: float, Fy_N: float = 0.0, Mx_Nm: float = 0.0, deck_elements=None
) -> np.ndarray:
    """Consistent nodal load (n_nodes, 6) of a point load on the deck axis at
    track coordinate ``x_m``: vertical ``Fz_N`` (up +), lateral ``Fy_N`` (left +)
    and torque ``Mx_Nm`` (about +x), distributed to the two nodes of the girder
    element holding x with the Hermite (bending) and linear (torsion) functions."""
    ids, k, _, _, x = _deck_locate(model, [x_m], deck_elements)
    el = model.elements[ids[k[0]]]
    A = _deck_interp_matrix(model, el, float(x[0]))  # rows: uz, uy, rx
    fe = A.T @ np.array([Fz_N, Fy_N, Mx_Nm], float)
    f = np.zeros(model.n_dof)
    f[model._element_dofs(el)] += fe
    return f.reshape(-1, 6)


__all__ = [
    "DECOUPLED_TOL",
    "drop_decoupled",
    "BeamSection",
    "BeamElement",
    "FrameModel",
    "FrameModes",
    "SUPPORT_MASKS",
    "ENERGY_COMPONENTS",
    "MODE_KINDS",
    "solve_modes",
    "classify_mode",
    "modes_along_track",
    "deck_displacement",
    "static_deflection",
    "point_load_on_deck",
    "local_axes",
    "element_stiffness_local",
]
