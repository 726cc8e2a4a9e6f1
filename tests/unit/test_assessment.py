"""Limit checks of one run (vbi_core.assessment): deck twist and deflection on a
bridge whose mode shapes are known in closed form, the bridge entry and exit of
the axles, the EN 1990 twist limits, and the assessment's arithmetic
(utilisation = value / limit, the verdict) against numbers worked by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vbi_core.assessment import LIMITS, AssessmentSink, assess, twist_limit_mm
from vbi_core.bridge.modal import ModalBridge, Station
from vbi_core.record import SampleBlock
from vbi_core.sinks import RunMeta

L = 20.0  # one simply supported span


def _bridge() -> ModalBridge:
    x = np.linspace(0.0, L, 401)
    s = np.sin(np.pi * x / L)
    z = np.zeros_like(x)
    # mode 1: vertical half-sine; mode 2: torsion half-sine (rad per unit modal coordinate)
    return ModalBridge(name="b", omega_rad_s=np.array([20.0, 60.0]), damping_ratio=np.array([0.02, 0.02]), x_m=x,
                       vertical=np.stack([s, z], axis=1), lateral=np.zeros((x.size, 2)), torsion=np.stack([z, s], axis=1),
                       kinds=("vertical", "torsional"), stations=(Station("span1-mid", L / 2),), span_ends_m=(0.0, L))


def _meta(br) -> RunMeta:
    return RunMeta(scenario="t", dt_s=0.01, output_dt_s=0.01, duration_s=1.0, bridge=br, car_names=("car1",),
                   car_has_carbody=(True,), car_has_contact=(True,), car_has_dofs=(True,), n_wheelsets=2,
                   wheelset_valid=np.ones((1, 2), bool), static_wheel_load_N=np.full((1, 2, 2), 60e3))


def _block(t, q, lead, speed):
    n = t.size
    wp = np.stack([lead, lead - 2.5], axis=1)[:, None, :]  # (t, car, wheelset)
    return SampleBlock({"time_s": t, "speed_m_s": np.full(n, speed), "modal_displacement": q,
                        "wheelset_position_m": wp, "station_vertical_accel_m_s2": np.zeros((n, 1)),
                        "carbody_vertical_accel_m_s2": np.zeros((n, 1)), "carbody_lateral_accel_m_s2": np.zeros((n, 1))})


def test_twist_limits_follow_en1990_table_a27():
    assert twist_limit_mm(80) == 4.5 and twist_limit_mm(120) == 4.5
    assert twist_limit_mm(120.1) == 3.0 and twist_limit_mm(200) == 3.0
    assert twist_limit_mm(200.1) == 1.5 and twist_limit_mm(350) == 1.5


def test_deck_twist_deflection_and_axle_events_against_closed_forms():
    br = _bridge()
    sink = AssessmentSink()
    sink.open(_meta(br))
    t = np.arange(0.0, 1.0, 0.01)
    qv, qt = 2.0e-3, 1.0e-3  # peak modal coordinates
    q = np.stack([qv * np.sin(np.pi * t), qt * np.sin(np.pi * t)], axis=1)
    lead = -1.0 + 30.0 * t  # 30 m/s; the second wheelset 2.5 m behind
    sink.write_block(_block(t[:50], q[:50], lead[:50], 30.0))
    sink.write_block(_block(t[50:], q[50:], lead[50:], 30.0))
    deck = sink.deck()
    # deflection: the half-sine peaks at mid-span (a grid point) with the peak modal coordinate
    assert deck["deflection_m"] == pytest.approx(qv, rel=1e-9)
    assert deck["deflection_limit_m"] == pytest.approx(L / 600)
    assert deck["deflection_ratio"] == pytest.approx(qv / (L / 600), rel=1e-9)
    # twist: s * max_x |theta(x+3) - theta(x)|, theta = 0 off the bridge; a fine brute-force reference
    x = np.linspace(-3.0, L, 230001)

    def theta(u):
        return np.where((u >= 0) & (u <= L), np.sin(np.pi * u / L), 0.0)

    ref_mm = 1.435 * qt * np.abs(theta(x + 3.0) - theta(x)).max() * 1e3
    assert deck["twist_mm"] == pytest.approx(ref_mm, rel=0.02)  # taken on a 1 m grid
    assert deck["twist_limit_mm"] == 4.5  # 108 km/h
    # events: the leading wheelset at x = 0 and x = L; the last one 2.5 m behind
    ev = sink.times
    assert ev["leading_axle_enters_s"] == pytest.approx(1.0 / 30.0, abs=0.011)
    assert ev["leading_axle_leaves_s"] == pytest.approx((L + 1.0) / 30.0, abs=0.011)
    assert ev["last_axle_enters_s"] == pytest.approx(3.5 / 30.0, abs=0.011)
    assert ev["last_axle_leaves_s"] == pytest.approx((L + 3.5) / 30.0, abs=0.011)


def _summary(qp, unload, body_v):
    modes = [{"omega_rad_s": 20.0, "frequency_hz": 20.0 / (2 * math.pi), "kind": "vertical", "damping_ratio": 0.02}]
    return {"bridge": {"modes": modes, "stations": [{"name": "span1-mid", "x_m": 10.0, "max_abs_vertical_accel_m_s2": 0.0}]},
            "vehicles": [{"name": "car1", "max_abs_axle_lateral_force_N": 10e3, "max_derailment_coefficient": qp,
                          "max_wheel_unloading_ratio": unload, "max_abs_carbody_vertical_accel_m_s2": body_v,
                          "max_abs_carbody_lateral_accel_m_s2": None}]}


def test_assessment_utilisation_and_verdict_by_hand():
    br = _bridge()
    meta = _meta(br)
    n = 256
    dt = 0.01
    tt = np.arange(n) * dt
    full = {"station_vertical_accel_m_s2": (4.2 * np.sin(2 * np.pi * 2.0 * tt))[:, None],  # 2 Hz, kept by the filter
            "carbody_vertical_accel_m_s2": np.zeros((n, 1)), "carbody_lateral_accel_m_s2": np.full((n, 1), np.nan),
            "deck": {"twist_mm": 0.9, "twist_limit_mm": 3.0, "twist_x_m": 4.0, "deflection_m": 0.01,
                     "deflection_limit_m": L / 600, "deflection_ratio": 0.01 / (L / 600), "deflection_span": 1,
                     "deflection_span_m": L, "speed_max_km_h": 150.0}}
    a = assess(_summary(0.6, 0.7, 1.1), meta, full, dt)
    c = a["checks"]
    assert set(c) == {lim.name for lim in LIMITS}
    assert c["derailment_coefficient"]["utilisation"] == pytest.approx(0.6 / 0.8)
    assert c["derailment_coefficient"]["pass"] is True
    assert c["wheel_unloading_0.6"]["utilisation"] == pytest.approx(0.7 / 0.6) and c["wheel_unloading_0.6"]["pass"] is False
    assert c["wheel_unloading_0.8"]["pass"] is True
    # Prud'homme: H / (10 kN + P0/3), P0 the static axle load 120 kN
    assert c["prudhomme"]["value"] == pytest.approx(10e3 / (10e3 + 120e3 / 3))
    assert c["comfort_very_good"]["pass"] is False and c["comfort_good"]["pass"] is True
    assert a["comfort_level"] == "good"
    deck_peak = np.abs(full["station_vertical_accel_m_s2"]).max()
    assert c["deck_accel_ballasted"]["value"] == pytest.approx(deck_peak, rel=0.02)
    assert c["deck_accel_ballasted"]["utilisation"] == pytest.approx(deck_peak / 3.5, rel=0.02)
    assert c["deck_accel_ballasted"]["pass"] is False and c["deck_accel_direct_fastening"]["pass"] is True
    assert c["deck_accel_ballasted"]["clause"].startswith("EN 1990:2002+A1:2005 A2.4.4.2.1(4)P")
    assert c["deck_twist"]["value"] == 0.9 and c["deck_twist"]["limit"] == 3.0 and c["deck_twist"]["unit"] == "mm/3m"
    assert c["deck_twist"]["utilisation"] == pytest.approx(0.3)
    assert c["deck_deflection"]["utilisation"] == pytest.approx(0.01 * 600 / L)
    assert c["sperling_lateral"]["value"] is None and c["sperling_lateral"]["pass"] is None  # no lateral record
    assert a["governing"] == "deck_accel_ballasted" and a["all_pass"] is False


@pytest.mark.parametrize("duration_s", [None, 2.3])
def test_the_samples_of_a_lockstep_batch_assess_as_each_one_alone(duration_s):
    # the assessment sinks of a lockstep batch are peers (LockstepPeers: the axle times found once, the deck
    # peaks' bounds of a round of blocks formed for all samples at once); each sample's deck peaks and axle
    # times must equal those of a sink of its own fed the same blocks, to the bit
    from vbi_core.lockstep import simulate_lockstep
    from vbi_core.model import prepare
    from vbi_core.scenario import load_scenario
    from vbi_core.sinks import Sink

    class Blocks(Sink):
        FIELDS = AssessmentSink.FIELDS

        def open(self, meta):
            super().open(meta)
            self.blocks = []

        def write_block(self, b):
            self.blocks.append({k: np.array(b.data[k]) for k in self.FIELDS})

    # the whole crossing; and one that ends as the train runs onto the span (the peaks in the last blocks,
    # which the batch's samples deliver one after another at the end)
    base = load_scenario("train-simple-span")
    if duration_s is not None:
        base = base.with_overrides(duration_s=duration_s)
    preps = [prepare(base.with_value("irregularity.seed", 60 + s)) for s in range(3)]
    sinks = [[AssessmentSink(), Blocks()] for _ in preps]
    results = simulate_lockstep(preps, every_step_sinks=sinks)
    assert all(not isinstance(r, Exception) for r in results)
    decks = []
    for (linked, blocks), p in zip(sinks, preps):
        assert linked._peers is not None
        alone = AssessmentSink()
        alone.open(p.meta)
        for b in blocks.blocks:
            alone.write_block(SampleBlock(b))
        # arrays() keeps the deck peaks as the run's assessment read them, at the end of its own run
        assert linked.arrays()["deck"] == alone.deck() and linked.times == alone.times
        assert np.array_equal(linked.w_abs.max(), alone.w_abs.max())
        decks.append(alone.deck())
    if duration_s is None:
        assert all(v is not None for v in sinks[0][0].times.values())  # the train ran on and off the bridge
    assert decks[0]["twist_mm"] != decks[1]["twist_mm"]  # the samples differ: the comparison is not trivial
