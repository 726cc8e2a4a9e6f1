"""A block's responses are computed when a sink reads them: full-rate sinks that read a
few fields (the limit checks) do not pay for the wheel forces, and the output rows
get every field, the same numbers as computed at once."""

from __future__ import annotations

import numpy as np
import pytest

from vbi_core import record
from vbi_core.model import prepare
from vbi_core.record import SAMPLE_FIELDS, WHEEL_FIELDS
from vbi_core.runner import simulate
from vbi_core.scenario import load_scenario
from vbi_core.sinks import Sink


def test_wheel_forces_are_computed_only_for_the_rows_the_outputs_keep(monkeypatch):
    sc = load_scenario("train-simple-span").with_overrides(duration_s=0.2)
    rows_with_wheels = []
    original = record.Recorder._wheels

    def counting(self, d, sys_):
        rows_with_wheels.append(len(d["t"]))
        return original(self, d, sys_)

    monkeypatch.setattr(record.Recorder, "_wheels", counting)
    res = simulate(sc, progress=False)
    n_out = len(res.history["time_s"])
    steps = res.summary["steps"]
    assert n_out < steps / 2  # the output rate is below the step rate
    assert sum(rows_with_wheels) == n_out  # not every step
    assert np.isfinite(res.history["wheel_vertical_N"][:, 0, 0, 0]).all()


def test_a_lazy_block_holds_the_same_numbers_as_one_computed_at_once():
    prep = prepare(load_scenario("train-simple-span").with_overrides(duration_s=0.05))
    st, rec = prep.stepper, prep.stepper.recorder
    rec.capture()
    for _ in range(30):  # at the scenario's speed: one condensed system, so one block
        st.step(1e-3, prep.scenario.speed_m_s)
        assert rec.capture() is None
    block = rec.flush()
    every_other = block.take(slice(1, None, 2))
    assert len(block) == 31 and len(every_other) == 15
    assert list(block.data) == list(SAMPLE_FIELDS)
    for name in SAMPLE_FIELDS:
        np.testing.assert_array_equal(every_other.data[name], block.data[name][1::2], err_msg=name)
    assert set(WHEEL_FIELDS) <= set(SAMPLE_FIELDS)


_BASE = ("time_s", "station_vertical_m", "station_lateral_accel_m_s2", "carbody_vertical_accel_m_s2",
         "carbody_lateral_accel_m_s2", "carbody_displacement", "modal_displacement", "wheelset_position_m")


class _Reads(Sink):
    """A full-rate sink that keeps copies of the fields it declares, and what the recorder captured."""

    def __init__(self, fields, recorder):
        self.FIELDS, self.recorder, self.kept, self.wheels_seen, self.errors = fields, recorder, [], set(), []
        self.keep = fields or _BASE

    def write_block(self, block):
        self.wheels_seen.add(self.recorder.wheels)
        self.kept.append({k: np.array(block.data[k]) for k in self.keep})
        try:
            block.data["wheel_vertical_N"]
        except KeyError as exc:
            self.errors.append(str(exc))


def _run_with(fields):
    prep = prepare(load_scenario("train-simple-span").with_overrides(duration_s=1.5))
    if prep.stepper.kernel != "c":
        pytest.skip("no compiled kernel on this machine")
    sink = _Reads(fields, prep.stepper.recorder)
    res = simulate(prep.scenario, progress=False, keep_history=False, every_step_sinks=[sink], prepared=prep)
    return sink, res, prep


def test_a_run_whose_sinks_read_no_wheel_force_captures_none_and_the_same_numbers():
    base = _BASE
    lean, res_lean, prep = _run_with(base)
    full, res_full, _ = _run_with(None)  # a sink that may read anything: the wheel inputs are captured
    assert lean.wheels_seen == {False} and full.wheels_seen == {True}
    assert lean.errors and "did not capture the wheel" in lean.errors[0] and not full.errors
    assert len(lean.kept) == len(full.kept) > 1
    for a, b in zip(lean.kept, full.kept):
        for k in base:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    # the numbers compared are a crossing's, not a train at rest before the bridge
    kept = {k: np.concatenate([a[k] for a in lean.kept]) for k in base}
    assert np.abs(kept["station_vertical_m"]).max() > 1e-4 and np.abs(kept["carbody_vertical_accel_m_s2"]).max() > 1e-3
    assert res_lean.summary["bridge"] == res_full.summary["bridge"] and res_lean.summary["vehicles"] == res_full.summary["vehicles"]
    # the recorder is back to its default for whoever steps the stepper next
    assert prep.stepper.recorder.wheels and prep.stepper.recorder._rows.u is not None


def test_a_block_holds_the_car_bodies_and_modes_of_the_stepper_state():
    # the recorder keeps only the car bodies' and the modes' columns of the state (record.recorded_columns):
    # a block's last row read back against the stepper's own state, found by coordinate name
    from vbi_core.record import CARBODY_COORDS

    prep = prepare(load_scenario("train-simple-span").with_overrides(duration_s=2.0))
    st, rec = prep.stepper, prep.stepper.recorder
    st.restart_peaks()
    rec.capture()
    rec.advance(prep.scenario.dt_s, np.full(1500, prep.scenario.speed_m_s), every=1)
    block = rec.flush()
    lay, state = st.layout, st.state
    n_vf = lay.n_cars * lay.n_free
    # the stepper holds its modes in its own order (Stepper.mode_order); the block's are the bridge's
    assert not np.array_equal(st.mode_order, np.arange(st.dims.n_modes))
    np.testing.assert_array_equal(block.data["modal_displacement"][-1][st.mode_order], state[0, n_vf:])
    checked = 0
    for c, av in enumerate(lay.assembled):
        for k, coord in enumerate(CARBODY_COORDS):
            col = c * lay.n_free + lay.slot(c, f"{av.vehicle.carbody}.{coord}")
            assert block.data["carbody_displacement"][-1, c, k] == state[0, col]
            checked += 1
        assert block.data["carbody_lateral_accel_m_s2"][-1, c] == state[2, c * lay.n_free + lay.slot(c, f"{av.vehicle.carbody}.y")]
        assert block.data["carbody_vertical_accel_m_s2"][-1, c] == state[2, c * lay.n_free + lay.slot(c, f"{av.vehicle.carbody}.z")]
    assert checked >= 5 and np.abs(state[2, :n_vf]).max() > 0  # a moving train, not a state at rest
