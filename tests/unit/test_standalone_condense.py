"""fmu/standalone/condense.c (the standalone FMU's condense, no Python) against
vbi_core.system.condense: every array of the condensed system, for a train with lateral
contact, one without, and a mixed one, at several (dt, reference speed) pairs."""

import ctypes
from pathlib import Path

import numpy as np
import pytest

from vbi_core.constants import CREEP_SPEED_FLOOR_M_S
from vbi_core.model import prepare
from vbi_core.scenario import load_scenario
from vbi_core.system import condense
from vbi_core.vehicle_library import car_23dof, make_train, two_axle_sprung_mass

SOURCE = Path(__file__).resolve().parents[2] / "fmu" / "standalone" / "condense.c"

# max |C - numpy| <= RTOL * max |numpy|, per array.  The C code inverts A_ff by its own LU
# (numpy: LAPACK) and sums the products in index order (numpy: BLAS, blocked): the same in
# exact arithmetic, different in rounding; everything else is the same operations in the
# same order.  A few hundred ulps of each array's largest entry leave room for that.
RTOL = 1e-12

_P = ctypes.POINTER(ctypes.c_double)


class CondenseIn(ctypes.Structure):
    _fields_ = [
        ("n_cars", ctypes.c_long), ("n_wheelsets", ctypes.c_long), ("n_free", ctypes.c_long),
        ("n_modes", ctypes.c_long),
        ("mass_e", _P), ("damping_e", _P), ("stiffness_e", _P), ("load_e", _P), ("free_valid", _P),
        ("omega", _P), ("zeta", _P),
        ("has_contact", ctypes.c_int),
        ("contact_mask", _P),
        ("f11", _P), ("f12", _P), ("f22", _P), ("f33", _P), ("static_load", _P),
        ("a_m", ctypes.c_double), ("r0_m", ctypes.c_double), ("delta0_rad", ctypes.c_double),
        ("g1", ctypes.c_double), ("h1", ctypes.c_double), ("dr1", ctypes.c_double),
        ("speed_floor_m_s", ctypes.c_double),
    ]


class Condensed(ctypes.Structure):
    _fields_ = [
        ("w_matrix", _P), ("w_const", _P), ("g_fi", _P), ("d_ii", _P), ("bridge_diag", _P),
        ("bridge_history", _P), ("nm_update", ctypes.c_double * 9), ("nm_gain", ctypes.c_double * 3),
    ]


@pytest.fixture(scope="module")
def lib(c_library):
    dll = c_library(SOURCE)
    dll.vbi_condense.argtypes = [ctypes.POINTER(CondenseIn), ctypes.c_double, ctypes.c_double,
                                 ctypes.POINTER(Condensed)]
    dll.vbi_condense.restype = ctypes.c_int
    return dll


def _arrays(layout, contact, omega, zeta):
    """The inputs as the C function reads them (float64, C order), kept alive by the dict; copies,
    which a test may edit (the layout's own arrays are read-only: every stepper of the train shares them)."""
    a = {
        "mass_e": layout.mass_e, "damping_e": layout.damping_e, "stiffness_e": layout.stiffness_e,
        "load_e": layout.load_e, "free_valid": layout.free_valid, "omega": omega, "zeta": zeta,
    }
    if contact is not None:
        p = contact.params
        a.update(contact_mask=contact.mask, f11=p.f11_N, f12=p.f12_N_m, f22=p.f22_N_m2, f33=p.f33_N,
                 static_load=p.static_load_N)
    return {k: np.array(v, dtype=np.float64, order="C") for k, v in a.items()}


def _run_c(lib, layout, contact, omega, zeta, dt_s, speed_m_s, arrays=None):
    arrays = arrays if arrays is not None else _arrays(layout, contact, omega, zeta)
    n_c, n_w, n_f, n_b = layout.n_cars, layout.n_wheelsets, layout.n_free, len(omega)
    n_i = 3 * n_w
    n_e = n_f + n_i
    n_in = 3 * n_f + 6 * n_i + 4 * n_w
    ptr = {k: v.ctypes.data_as(_P) for k, v in arrays.items()}
    cin = CondenseIn(n_c, n_w, n_f, n_b, ptr["mass_e"], ptr["damping_e"], ptr["stiffness_e"], ptr["load_e"],
                     ptr["free_valid"], ptr["omega"], ptr["zeta"], int(contact is not None))
    cin.speed_floor_m_s = CREEP_SPEED_FLOOR_M_S
    if contact is not None:
        for k in ("contact_mask", "f11", "f12", "f22", "f33", "static_load"):
            setattr(cin, k, ptr[k])
        p, lin = contact.params, contact.linearised
        cin.a_m, cin.r0_m, cin.delta0_rad = p.a_m, p.r0_m, p.delta0_rad
        cin.g1, cin.h1, cin.dr1 = lin.g1, lin.h1, lin.dr1
    # filled with NaN so that an entry the C code never writes fails the comparison
    res = {
        "w_matrix": np.full((n_c, n_e, n_in), np.nan), "w_const": np.full((n_c, n_e), np.nan),
        "g_fi": np.full((n_c, n_f, n_i), np.nan), "d_ii": np.full((n_c, n_i, n_i), np.nan),
        "bridge_diag": np.full(n_b, np.nan), "bridge_history": np.full((3, n_b), np.nan),
    }
    out = Condensed(*(res[k].ctypes.data_as(_P) for k in ("w_matrix", "w_const", "g_fi", "d_ii", "bridge_diag",
                                                             "bridge_history")))
    for k in range(9):
        out.nm_update[k] = np.nan
    for k in range(3):
        out.nm_gain[k] = np.nan
    rc = lib.vbi_condense(ctypes.byref(cin), dt_s, speed_m_s, ctypes.byref(out))
    res["newmark_update"] = np.array(out.nm_update[:]).reshape(3, 3)
    res["newmark_gain"] = np.array(out.nm_gain[:])
    return rc, res


def _max_rel(c_val, ref):
    scale = np.max(np.abs(ref))
    err = np.max(np.abs(c_val - ref)) if ref.size else 0.0
    if not np.isfinite(err):
        return np.inf
    return err / scale if scale > 0 else err


def _compare(lib, stepper, cases):
    lay, ct, om, ze = stepper.layout, stepper.contact, stepper._omega, stepper._zeta
    arrays = _arrays(lay, ct, om, ze)
    worst = {}
    for dt_s, speed in cases:
        ref = condense(lay, ct, om, ze, dt_s, speed)
        rc, got = _run_c(lib, lay, ct, om, ze, dt_s, speed, arrays)
        assert rc == 0
        pairs = {name: (c_val, np.asarray(getattr(ref, name), float)) for name, c_val in got.items()}
        for name, c_val in got.items():
            assert c_val.shape == pairs[name][1].shape, name
        # the free rows (W_q, c_q) are 1e-9 of the interface rows (W_r, c_r): each part on its own scale too
        n_f = lay.n_free
        for name in ("w_matrix", "w_const"):
            c_val, r = pairs[name]
            pairs[name + "[q]"] = c_val[:, :n_f], r[:, :n_f]
            pairs[name + "[r]"] = c_val[:, n_f:], r[:, n_f:]
        for name, (c_val, r) in pairs.items():
            rel = _max_rel(c_val, r)
            assert rel <= RTOL, f"{name} at dt {dt_s}, speed {speed}: max rel diff {rel:.3g}"
            worst[name] = max(worst.get(name, 0.0), rel)
    return worst


@pytest.fixture(scope="module")
def paper_stepper():
    return prepare(load_scenario("paper-2014"), external_irregularity=True).stepper


def test_train_with_lateral_contact(lib, paper_stepper):
    st = paper_stepper
    assert st.contact is not None and st.contact.mask.all() and st.layout.n_free == 23
    # the scenario's step, another step, and a speed below the creep floor
    worst = _compare(lib, st, [(st.dt_s, st.speed_m_s), (2.5e-4, 41.7), (3e-3, 0.2)])
    assert set(worst) >= {"w_matrix", "w_const", "g_fi", "d_ii", "bridge_diag", "bridge_history",
                          "newmark_update", "newmark_gain"}


def test_speed_floor_applies_inside_the_contact_matrices(lib, paper_stepper):
    st = paper_stepper
    lay, ct, om, ze = st.layout, st.contact, st._omega, st._zeta
    _, low = _run_c(lib, lay, ct, om, ze, 1e-3, 0.2)
    _, floor = _run_c(lib, lay, ct, om, ze, 1e-3, CREEP_SPEED_FLOOR_M_S)
    _, fast = _run_c(lib, lay, ct, om, ze, 1e-3, 50.0)
    assert 0.2 < CREEP_SPEED_FLOOR_M_S
    assert np.array_equal(low["d_ii"], floor["d_ii"])
    assert not np.array_equal(low["d_ii"], fast["d_ii"])


def test_train_without_lateral_contact(lib):
    st = prepare(load_scenario("vbi2d-sprung-mass"), external_irregularity=True).stepper
    assert st.contact is None and not st.layout.free_valid.all()  # y/yaw dummies are padding
    _compare(lib, st, [(st.dt_s, st.speed_m_s), (3.7e-4, 0.2)])


def test_mixed_train(lib):
    car = car_23dof()
    other = two_axle_sprung_mass(30e3, 1.5e6, 1.2e6, 3e4, 12.0)
    sc = load_scenario("train-simple-span")
    st = prepare(sc, external_irregularity=True, train=make_train([car, other, car])).stepper
    assert st.contact is not None and st.contact.mask.any() and not st.contact.mask.all()
    assert not st.layout.free_valid.all()
    _compare(lib, st, [(st.dt_s, st.speed_m_s), (2e-3, 0.2)])


def test_singular_free_block_gives_1(lib, paper_stepper):
    st = paper_stepper
    lay = st.layout
    arrays = _arrays(lay, st.contact, st._omega, st._zeta)
    # a valid free coordinate outside the lateral block (no contact terms) loses its mass,
    # damping and stiffness: its row and column of A_ff are zero
    car, k = 3, 2 * lay.n_wheelsets
    assert lay.free_valid[car, k]
    arrays["mass_e"][car, k] = 0.0
    for name in ("damping_e", "stiffness_e"):
        arrays[name][car, k, :] = 0.0
        arrays[name][car, :, k] = 0.0
    rc, _ = _run_c(lib, lay, st.contact, st._omega, st._zeta, 1e-3, 30.0, arrays)
    assert rc == 1
