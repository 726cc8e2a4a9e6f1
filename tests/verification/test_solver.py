"""The stepper against independent references: closed forms, published numbers,
hand formulas, and its own second implementation."""

import math

import numpy as np
import pytest

from vbi_core import ckernel
from vbi_core.bridge.simple_span import fryba_midspan_deflection, simple_spans
from vbi_core.contact import cone_table, s1002_uic60
from vbi_core.irregularity import sample_irregularity
from vbi_core.runner import simulate
from vbi_core.scenario import load_scenario
from vbi_core.stepper import Stepper
from vbi_core.vehicle import GRAVITY_M_S2, Body, CreepCoefficients, Vehicle
from vbi_core.vehicle_library import PAPER_CAR_23DOF, car_23dof, make_train

BEAM = dict(E_Pa=3.5e10, I_vertical_m4=1.3901, I_lateral_m4=1.3901, J_torsion_m4=1.0, mass_per_m_kg=18358.0)


def _with(name: str, **changes) -> "object":
    sc = load_scenario(name)
    for path, value in changes.items():
        sc = sc.with_value(path, value)
    return sc


@pytest.mark.parametrize("alpha", [0.1, 0.3, 0.6])
def test_moving_force_peak_matches_frybas_series_within_1_percent(alpha):
    length, force = 25.0, 1.0e5
    omega1 = (math.pi / length) ** 2 * math.sqrt(BEAM["E_Pa"] * BEAM["I_vertical_m4"] / BEAM["mass_per_m_kg"])
    speed = alpha * 2.0 * (omega1 / (2 * math.pi)) * length
    sc = _with("fryba-moving-force", **{"train.speed_m_s": speed})
    res = simulate(sc, progress=False)
    t = res.history["time_s"]
    reference = -fryba_midspan_deflection(t, L_m=length, EI=BEAM["E_Pa"] * BEAM["I_vertical_m4"],
                                          mass_per_m_kg=BEAM["mass_per_m_kg"], force_N=force, speed_m_s=speed)
    peak = res.summary["bridge"]["stations"][0]["min_vertical_m"]
    assert peak == pytest.approx(reference.min(), rel=0.01)


def test_sprung_mass_matches_the_vbi2d_analytical_minimum():
    res = simulate(load_scenario("vbi2d-sprung-mass"), progress=False)
    w = res.history["station_vertical_m"][:, 0]
    assert w.min() == pytest.approx(-0.41855e-3, rel=0.01)
    assert res.history["time_s"][np.argmin(w)] == pytest.approx(0.436, abs=0.01)


def _free_wheelset(conicity: float) -> Vehicle:
    p = PAPER_CAR_23DOF
    ws = Body("wheelset", p["Mw"], (p["Iwz"], 0.0, p["Iwz"]), free=("y", "yaw"), wheelset=True)
    return Vehicle("free-wheelset", (ws,), (), length_m=2.0,
                   creep=CreepCoefficients(p["f11"], p["f12"], p["f22"], p["f33"]))


def _far_bridge(start_m: float = 5000.0):
    return simple_spans([30.0], **BEAM, n_vertical=1, n_lateral=0, n_torsion=0, damping_ratio=0.0, start_m=start_m)


def test_free_conical_wheelset_hunts_at_klingels_wavelength():
    r0, a, lam = 0.43, 0.75, 0.05
    table = cone_table(delta0_rad=lam, conicity=lam, r0_m=r0, a_m=a)
    speed, dt = 5.0, 1e-3
    st = Stepper(make_train([_free_wheelset(lam)]), _far_bridge(), contact_table=table, speed_m_s=speed, dt_s=dt)
    st.state[0, 0] = 1.0e-3  # 1 mm lateral offset, released
    xs, ys = [], []
    for _ in range(int(3.5 * 16.0 / speed / dt)):
        st.step(dt, speed)
        xs.append(st.position_m)
        ys.append(st.state[0, 0])
    x, y = np.array(xs), np.array(ys)
    up = np.nonzero((y[:-1] < 0) & (y[1:] >= 0))[0]
    crossings = x[up] - y[up] * (x[up + 1] - x[up]) / (y[up + 1] - y[up])
    wavelength = np.diff(crossings).mean()
    klingel = 2 * math.pi * math.sqrt(r0 * a / lam)
    assert len(crossings) >= 3
    assert wavelength == pytest.approx(klingel, rel=0.02)


def test_train_at_rest_on_rigid_perfect_track_stays_at_rest_and_carries_its_weight():
    train = make_train([car_23dof()] * 3)
    st = Stepper(train, _far_bridge(), contact_table=s1002_uic60(), speed_m_s=20.0, dt_s=1e-3)
    q0 = st.state.copy()
    for _ in range(500):
        st.step(1e-3, 20.0)
    assert np.abs(st.state[0] - q0[0]).max() < 1e-10
    assert np.abs(st.state[2]).max() < 1e-7
    p = st.sample().wheel_vertical_N
    assert np.nansum(p) == pytest.approx(3 * car_23dof().total_mass_kg * GRAVITY_M_S2, rel=1e-9)


def _train_stepper(**kw):
    bridge = simple_spans([32.0] * 3, E_Pa=3.45e10, I_vertical_m4=9.0, I_lateral_m4=100.0, J_torsion_m4=20.0,
                          mass_per_m_kg=3.2e4, polar_mass_per_m_kg_m=2.9e5, n_vertical=3, n_lateral=2, n_torsion=1,
                          damping_ratio=0.02, rail_height_m=2.0)
    irr = sample_irregularity("FRA6", -1.0, 300.0, 3)
    return Stepper(make_train([car_23dof()] * 2), bridge, contact_table=s1002_uic60(), irregularity=irr,
                   speed_m_s=27.0, dt_s=1e-3, start_position_m=-0.5, **kw)


def _run(st, n, speeds=None):
    out = []
    for k in range(n):
        st.step(1e-3, 27.0 if speeds is None else speeds[k])
        if k % 50 == 49:
            out.append(st.sample())
    return out


@pytest.mark.skipif(ckernel.load() is None, reason="the C step kernel is not built")
def test_c_kernel_and_numpy_path_agree_to_round_off(monkeypatch):
    speeds = np.r_[np.full(600, 27.0), np.linspace(27.0, 22.0, 600)]  # includes a braking phase
    fast = _run(_train_stepper(), 1200, speeds)
    monkeypatch.setenv("VBI_KERNEL", "numpy")
    monkeypatch.setattr(ckernel, "_LIB_TRIED", False)
    st = _train_stepper()
    assert st.kernel == "numpy"
    slow = _run(st, 1200, speeds)
    monkeypatch.setattr(ckernel, "_LIB_TRIED", False)
    for field in ("station_vertical_m", "station_lateral_m", "carbody_lateral_accel_m_s2", "wheel_lateral_N",
                  "wheel_vertical_N"):
        a = np.array([getattr(s, field) for s in fast])
        b = np.array([getattr(s, field) for s in slow])
        scale = np.nanmax(np.abs(b))
        assert scale > 0
        assert np.nanmax(np.abs(a - b)) < 1e-8 * scale, field


def test_refactorising_the_bridge_matrix_less_often_stays_close():
    # refresh_steps > 1 reuses the factorisation; each solve is refined once
    # against the current matrix, so what is left is the square of a small drift
    every = _run(_train_stepper(refresh_steps=1), 600)
    lazy = _run(_train_stepper(refresh_steps=32), 600)
    for field in ("station_vertical_m", "wheel_lateral_N", "carbody_vertical_accel_m_s2"):
        a = np.array([getattr(s, field) for s in every])
        b = np.array([getattr(s, field) for s in lazy])
        assert 0 < np.nanmax(np.abs(a - b)) < 1e-5 * np.nanmax(np.abs(a)), field


def test_saved_state_repeats_a_step_exactly():
    st = _train_stepper()
    _run(st, 300)
    saved = st.get_state()
    first = _run(st, 100)
    st.set_state(saved)
    again = _run(st, 100)
    for a, b in zip(first, again):
        assert np.array_equal(a.wheel_lateral_N, b.wheel_lateral_N)
        assert np.array_equal(a.station_vertical_m, b.station_vertical_m)


@pytest.mark.slow
def test_halving_dt_changes_train_simple_span_peaks_by_under_1_percent():
    coarse = simulate(load_scenario("train-simple-span"), progress=False).summary
    fine = simulate(load_scenario("train-simple-span").with_overrides(dt_s=5e-4), progress=False).summary
    def peaks(s):
        out = {}
        for st in s["bridge"]["stations"]:
            out[st["name"] + ".min_vertical"] = st["min_vertical_m"]
        for v in s["vehicles"]:
            for k in ("max_abs_carbody_vertical_accel_m_s2", "max_abs_carbody_lateral_accel_m_s2",
                      "max_abs_wheel_lateral_force_N", "max_derailment_coefficient"):
                out[v["name"] + "." + k] = v[k]
        return out
    a, b = peaks(coarse), peaks(fine)
    worst = max(abs(a[k] - b[k]) / abs(b[k]) for k in a)
    assert worst < 0.01, {k: (a[k], b[k]) for k in a if abs(a[k] - b[k]) / abs(b[k]) >= 0.01}


def test_the_condensed_systems_factors_give_w_itself():
    # the kernel's car products use W's factors, W w = [q_f; 0] + T (B' w) (B' with −K on the free coordinates'
    # displacement columns): the identity holds for every car (a mixed train's padded coordinates included, whose
    # row of W is zero whatever their q) and speed of the contact's linearisation, to round-off, on input vectors
    # at the scale of a real step (q ~ 0.4 m, forces ~1e5 N)
    from vbi_core.model import prepare
    from vbi_core.vehicle_library import two_axle_sprung_mass

    mixed = make_train([car_23dof(), two_axle_sprung_mass(3.0e4, 1.0e6, 2.0e6, 5.0e4, 8.0, name="wagon"),
                        car_23dof({"k2z": 2.0e5}, name="stiff-car")])
    for scenario, train in (("train-simple-span", None), ("train-simple-span", mixed)):
        st = prepare(load_scenario(scenario).with_overrides(duration_s=0.1), train=train).stepper
        for speed in (st.speed_m_s, 0.6 * st.speed_m_s):
            sys_ = st._condensed(st.dt_s, speed)  # a second speed: the contact's linearisation differs
            w_mat, b, t = sys_.w_matrix, sys_.rhs_matrix, sys_.rhs_solve
            n_f = t.shape[2]
            rng = np.random.default_rng(3)
            scale = np.abs(w_mat).max(axis=1)  # per input column, the largest coefficient on it
            w = rng.standard_normal((w_mat.shape[0], w_mat.shape[2])) / np.where(scale > 0, scale, 1.0)
            w[:, :n_f] = 0.4 * rng.standard_normal((w_mat.shape[0], n_f))
            direct = np.einsum("cij,cj->ci", w_mat, w)
            y = np.einsum("cij,cj->ci", b, w)
            factored = np.einsum("cif,cf->ci", t, y[:, :n_f])
            factored[:, :n_f] += w[:, :n_f]
            factored[:, n_f:] += y[:, n_f:]
            for c in range(w_mat.shape[0]):
                ref = np.abs(direct[c]).max()
                assert np.abs(factored[c] - direct[c]).max() <= 1e-11 * ref, (scenario, speed, c)
