"""The stepper's input checks and the wheel–rail force law's algebra.

(The stepper against closed forms and published numbers: tests/verification/test_solver.py.)
"""

import numpy as np
import pytest

from vbi_core.bridge.simple_span import simple_spans
from vbi_core.contact import cone_table, s1002_uic60
from vbi_core.errors import SimulationError
from vbi_core.stepper import Stepper
from vbi_core.vehicle_library import PAPER_CAR_23DOF, car_23dof, make_train, moving_force
from vbi_core.wheel_rail import LinearisedContact, WheelRailParameters, contact_forces

BEAM = dict(E_Pa=3.5e10, I_vertical_m4=1.3901, I_lateral_m4=1.3901, J_torsion_m4=1.0, mass_per_m_kg=18358.0)


def _far_bridge(start_m: float = 5000.0):
    return simple_spans([30.0], **BEAM, n_vertical=1, n_lateral=0, n_torsion=0, damping_ratio=0.0, start_m=start_m)


def test_negative_speed_is_refused_with_a_clear_message():
    st = Stepper(make_train([moving_force(1e5)]), _far_bridge(0.0), speed_m_s=10.0, dt_s=1e-3)
    with pytest.raises(SimulationError, match="speed must be finite and >= 0"):
        st.step(1e-3, -1.0)


def test_contact_split_into_linear_part_and_remainder_is_exact():
    table = s1002_uic60()
    lin = LinearisedContact.from_table(table)
    n = 64
    rng = np.random.default_rng(7)
    w = np.full(n, 117e3)
    p = PAPER_CAR_23DOF
    par = WheelRailParameters(np.full(n, p["f11"]), np.full(n, p["f12"]), np.full(n, p["f22"]), np.full(n, p["f33"]),
                              w, table.r0_m, table.a_m, table.delta0_rad)
    y, yaw, yd, yawd, roll = (rng.uniform(-s, s, n) for s in (8e-3, 2e-3, 0.05, 0.02, 1e-4))
    speed, speed_ref = 24.0, 27.0
    full = contact_forces(table, par, y, yaw, yd, yawd, speed, roll)
    k0, c0 = lin.matrices(par, speed_ref)
    rem = lin.remainder_functions(y)
    coef = lin.remainder_coefficients(par)
    from vbi_core.wheel_rail import speed_remainder_coefficients

    nl = np.einsum("mjk,mk->mj", coef, rem[:, :3])
    nl[:, 0] -= w * roll
    nl += (1 / speed - 1 / speed_ref) * np.einsum("mjk,mk->mj", speed_remainder_coefficients(par), np.c_[yd, yawd])
    lin_f = -(np.einsum("mjk,mk->mj", k0, np.c_[y, yaw]) + np.einsum("mjk,mk->mj", c0, np.c_[yd, yawd]))
    total = lin_f + nl
    assert np.allclose(total[:, 0], full.lateral_N, rtol=1e-9, atol=1e-6)
    assert np.allclose(total[:, 1], full.yaw_moment_N_m, rtol=1e-9, atol=1e-6)
    assert np.allclose(rem[:, 3], table.lookup(y)[4], atol=1e-12)


def test_wheelset_shifted_left_is_steered_back_to_the_right():
    table = cone_table()
    p = PAPER_CAR_23DOF
    par = WheelRailParameters(*(np.array([p[k]]) for k in ("f11", "f12", "f22", "f33")), np.array([117e3]),
                              table.r0_m, table.a_m, table.delta0_rad)
    res = contact_forces(table, par, np.array([3e-3]), np.zeros(1), np.zeros(1), np.zeros(1), 20.0, np.zeros(1))
    assert res.lateral_N[0] < 0  # gravitational stiffness pushes it right
    assert res.yaw_moment_N_m[0] < 0  # rolling-radius difference yaws it to head right


def test_steppers_of_one_train_bridge_and_speed_share_their_condensed_system():
    # the samples of a campaign: the same train, bridge, contact table, dt and speed build one system, and
    # each stepper steps exactly as one built alone (the shared system is the one condense makes for its
    # inputs); a speed that rounds to the same key but differs, or another dt, gets a system of its own
    from vbi_core import stepper as stepper_module

    train = make_train([car_23dof()])
    bridge = simple_spans([30.0], **BEAM, n_vertical=3, n_lateral=2, n_torsion=1, damping_ratio=0.02, start_m=0.0,
                          polar_radius_of_gyration_m=2.5)
    table = cone_table()

    def build(speed=20.0, dt=1e-3):
        return Stepper(train, bridge, contact_table=table, speed_m_s=speed, dt_s=dt, start_position_m=-5.0)

    stepper_module._CONDENSED.clear()
    alone = build()
    for _ in range(300):
        alone.step(1e-3, 20.0)
    a, b = build(), build()
    assert a.current_system is b.current_system is alone.current_system
    assert build(speed=20.0 + 1e-9).current_system is not a.current_system
    assert build(dt=5e-4).current_system is not a.current_system
    for _ in range(300):
        a.step(1e-3, 20.0)
    stepper_module._CONDENSED.clear()
    fresh = build()  # its own system, built anew
    assert fresh.current_system is not a.current_system
    for _ in range(300):
        fresh.step(1e-3, 20.0)
    assert np.array_equal(a.state, alone.state) and np.array_equal(fresh.state, alone.state)
    assert np.abs(alone.state[0]).max() > 0  # the car moved
