"""Campaign building blocks: seeds, campaign files, confidence intervals, Sperling and
the deck filter against their textbook formulas, comfort levels and limits, the HSLM
trains of EN 1991-2 Table E.1."""

from __future__ import annotations

import math

import numpy as np
import pytest

from campaigns import hslm, indices, load_campaign, parse_campaign, seed_for_sample, stats
from campaigns.spec import CampaignError


def test_seed_of_sample_is_a_pure_function_of_base_and_index():
    for base in (0, 7, 2014):
        kids = np.random.SeedSequence(base).spawn(6)
        for k in range(6):
            assert seed_for_sample(base, k) == int(kids[k].generate_state(1, dtype=np.uint32)[0])
    assert len({seed_for_sample(3, k) for k in range(200)}) == 200


def test_builtin_campaigns_load():
    mc = load_campaign("montecarlo-simple-span")
    assert mc.scenario_ref == "train-simple-span" and len(mc.crossings()) == mc.samples == 100
    hs = load_campaign("hslm-sweep")
    assert hs.swept_keys == ["train", "speed_km_h"]
    assert len(hs.crossings()) == 10 * 55
    assert {dict(c.params)["train"] for c in hs.crossings()} == set(hslm.hslm_names())
    # more samples extend a campaign without changing its definition
    assert len(mc.crossings(7)) == 7 and mc.crossings(7)[3] == mc.crossings(100)[3]


def test_campaign_file_errors_name_the_key(tmp_path):
    with pytest.raises(CampaignError, match="train 'HSLM-A11'"):
        parse_campaign({"scenario": "fryba-moving-force", "sweep": {"train": ["HSLM-A11"]}})
    with pytest.raises(Exception, match="sweep.speed_m_s"):
        parse_campaign({"scenario": "fryba-moving-force", "sweep": {"speed_m_s": []}})
    with pytest.raises(Exception, match="unknown key 'samplez'"):
        parse_campaign({"scenario": "fryba-moving-force", "samplez": 3})
    spec = parse_campaign({"scenario": "fryba-moving-force", "sweep": {"speed_km_h": {"start": 100, "stop": 200, "step": 25}}})
    assert [dict(c.params)["speed_km_h"] for c in spec.crossings()] == [100, 125, 150, 175, 200]


def test_confidence_intervals_against_closed_forms():
    # Clopper-Pearson with no exceedance: upper = 1 - (a/2)^(1/n)
    lo, hi = stats.clopper_pearson_interval(0, 10, 0.95)
    assert lo == 0.0 and hi == pytest.approx(1 - 0.025 ** 0.1, rel=1e-9)
    lo, hi = stats.clopper_pearson_interval(10, 10, 0.95)
    assert hi == 1.0 and lo == pytest.approx(0.025 ** 0.1, rel=1e-9)
    # Wilson, k = n/2: symmetric about 1/2 with half-width z sqrt(n/4 + z^2/4) / (n + z^2)
    z = 1.959963984540054
    lo, hi = stats.wilson_interval(20, 40, 0.95)
    half = z * math.sqrt(40 / 4 + z * z / 4) / (40 + z * z)
    assert lo == pytest.approx(0.5 - half, rel=1e-9) and hi == pytest.approx(0.5 + half, rel=1e-9)


def _F_vertical(f):
    return 0.325 * f**2 if f <= 5.9 else (400.0 / f**2 if f <= 20.0 else 1.0)


def _F_lateral(f):
    return 0.8 * f**2 if f <= 5.4 else (650.0 / f**2 if f <= 26.0 else 1.0)


@pytest.mark.parametrize("direction,F", [("vertical", _F_vertical), ("lateral", _F_lateral)])
@pytest.mark.parametrize("f_hz,amp", [(1.0, 0.3), (4.0, 0.5), (8.0, 0.2), (30.0, 1.0)])
def test_sperling_of_a_sinusoid_matches_the_textbook_formula(direction, F, f_hz, amp):
    dt, n = 0.005, 4000  # 20 s: every test frequency is on a DFT line
    t = np.arange(n) * dt
    a = amp * np.sin(2 * np.pi * f_hz * t + 0.3)
    w = indices.sperling_from_history(a, dt, direction)
    # W = 0.896 (a^3 F / f)^0.1, a in cm/s^2 ...
    w_ref = 0.896 * ((100 * amp) ** 3 * F(f_hz) / f_hz) ** 0.1
    assert w == pytest.approx(w_ref, rel=1e-9)
    # ... = 2.7 (z^3 f^5 F)^0.1 with the displacement amplitude z in cm ...
    z_cm = 100 * amp / (2 * np.pi * f_hz) ** 2
    assert w == pytest.approx(2.7 * (z_cm**3 * f_hz**5 * F(f_hz)) ** 0.1, rel=2e-3)
    # ... = 7.08 (A^3 F / f)^0.1 with A in g (GB 5599-85's form)
    assert w == pytest.approx(7.08 * ((amp / 9.81) ** 3 * F(f_hz) / f_hz) ** 0.1, rel=2e-3)


def test_sperling_of_two_harmonics_adds_in_the_tenth_power():
    dt, n = 0.005, 4000
    t = np.arange(n) * dt
    a = 0.4 * np.sin(2 * np.pi * 2.0 * t) + 0.25 * np.cos(2 * np.pi * 10.0 * t)
    w1 = 0.896 * (40.0**3 * _F_vertical(2.0) / 2.0) ** 0.1
    w2 = 0.896 * (25.0**3 * _F_vertical(10.0) / 10.0) ** 0.1
    assert indices.sperling_from_history(a, dt, "vertical") == pytest.approx((w1**10 + w2**10) ** 0.1, rel=1e-9)


def test_band_lines_of_the_chirp_z_transform_are_the_real_transforms():
    # lengths with a large prime factor (those of paper-2014 crossings: 5^2 * 827, 2 * 10337; 7 * 11 * 13)
    # go through the chirp-z transform of the band, fast lengths through rfft; lines at 0, inside, at Nyquist
    from scipy import fft

    from vbi_core.assessment import rfft_lines

    # records of like size share one complex transform (pairs), others go alone: rows scaled over 10 decades
    # and an all-zero row, each held to its own largest line; an odd count leaves one record without a partner
    rng = np.random.default_rng(5)
    scales = np.array([1.0, 3.0, 1e5, 2e5, 1e10, 0.0, 0.5])
    for n in (4, 6, 1000, 20675, 2 * 10337, 1001):
        x = rng.standard_normal((scales.size, n)) * scales[:, None]
        lines = np.unique(np.r_[0, 1, np.arange(2, n // 2 + 1, max(1, n // 50)), n // 2])
        want = fft.rfft(x, axis=-1)[:, lines]
        got = rfft_lines(x, lines)
        assert got.shape == want.shape
        for r in range(scales.size):
            assert np.abs(got[r] - want[r]).max() <= 1e-12 * np.abs(want[r]).max(), (n, r)
        assert not got[5].any(), n  # the zero record: exactly zero lines
        alone = rfft_lines(x[1], lines)
        assert np.abs(alone - want[1]).max() <= 1e-12 * np.abs(want[1]).max(), n


def test_records_of_like_size_share_a_transform_and_others_do_not():
    from vbi_core.assessment import PAIR_SCALE_RATIO, _pair_rows

    rows = np.array([[1.0, -2.0], [0.0, 0.0], [150.0, 0.0], [-3.0, 1.0], [1e4, 1.0], [2.5, 0.0]])
    pairs, alone = _pair_rows(rows)
    # peaks 2, 0, 150, 3, 1e4, 2.5: in order 0 (zero: alone), 2 & 2.5, 3 & 150, 1e4 alone
    assert PAIR_SCALE_RATIO == 100.0
    assert sorted(map(tuple, pairs.tolist())) == [(0, 5), (3, 2)] and sorted(alone.tolist()) == [1, 4]


def test_sperling_of_several_records_at_once_is_each_records_own():
    # records of two lengths (one with NaN gaps: its finite values count), mixed directions and a record too
    # short for an index, transformed in groups of equal length: each against the textbook formula and
    # against the record alone
    from vbi_core.assessment import sperling_from_histories

    dt = 0.005
    t = np.arange(4000) * dt
    sines = [(1.0, 0.3), (4.0, 0.5), (8.0, 0.2)]
    records = [amp * np.sin(2 * np.pi * f * t + 0.3) for f, amp in sines]
    gapped = np.concatenate([records[0], np.full(7, np.nan)])  # 4000 finite values: grouped with the others
    short_t = np.arange(2000) * dt
    records += [gapped, 0.5 * np.sin(2 * np.pi * 5.0 * short_t), np.array([1.0, np.nan, 2.0])]
    directions = ["vertical", "lateral", "vertical", "vertical", "lateral", "vertical"]
    out = sperling_from_histories(records, dt, directions)
    F = {"vertical": _F_vertical, "lateral": _F_lateral}
    for k, ((f, amp), d) in enumerate(zip(sines + [sines[0], (5.0, 0.5)], directions)):
        assert out[k] == pytest.approx(0.896 * ((100 * amp) ** 3 * F[d](f) / f) ** 0.1, rel=1e-9), k
        # alone, the record has no partner in its transform: the same index to round-off
        assert out[k] == pytest.approx(indices.sperling_from_history(records[k], dt, d), rel=1e-12), k
    assert out[3] == pytest.approx(out[0], rel=1e-12) and math.isnan(out[5])


def test_deck_filter_keeps_frequencies_up_to_the_cutoff():
    dt = 1e-3
    t = np.arange(4000) * dt
    low = 1.0 * np.sin(2 * np.pi * 10.0 * t) * np.sin(np.pi * t / t[-1]) ** 2
    high = 2.0 * np.sin(2 * np.pi * 80.0 * t)
    y = indices.lowpass_fft(low + high, dt, 30.0)
    assert np.max(np.abs(y[400:-400] - low[400:-400])) < 0.02
    assert np.max(np.abs(y)) == pytest.approx(np.max(np.abs(low)), rel=0.02)
    # cut-off max(30 Hz, 1.5 f1, f3) (EN 1990 A2.4.4.2.1(4)P)
    def modes(fs):
        return [{"frequency_hz": f, "kind": "vertical"} for f in fs] + [{"frequency_hz": 3.0, "kind": "lateral"}]

    assert indices.deck_cutoff_hz(modes([4.0, 4.0, 16.0, 16.0, 36.0]))[0] == pytest.approx(36.0)
    assert indices.deck_cutoff_hz(modes([2.0, 8.0, 18.0]))[0] == pytest.approx(30.0)
    assert indices.deck_cutoff_hz(modes([25.0, 100.0]))[0] == pytest.approx(100.0)
    assert indices.deck_cutoff_hz(modes([30.0]))[0] == pytest.approx(45.0)


def test_comfort_levels_and_limits_are_cited():
    assert [indices.comfort_level(x) for x in (0.5, 1.0, 1.2, 1.9, 2.5)] == [
        "very good", "very good", "good", "acceptable", "beyond acceptable"]
    by = {lim.name: lim for lim in indices.LIMITS}
    assert by["deck_accel_ballasted"].value == 3.5 and by["deck_accel_direct_fastening"].value == 5.0
    assert [by[k].value for k in ("comfort_very_good", "comfort_good", "comfort_acceptable")] == [1.0, 1.3, 2.0]
    assert by["derailment_coefficient"].value == 0.8
    assert all(lim.source for lim in indices.LIMITS)


def test_hslm_trains_follow_table_e1():
    for name, row in hslm.HSLM_A_TABLE.items():
        x, p = hslm.hslm_axles(name)
        assert len(x) == 8 + 4 + 2 * (row.n_coaches + 1)
        assert np.all(np.diff(x) > 0) and x[0] == pytest.approx(0.0)
        assert np.count_nonzero(p == 195e3) == 8 and np.all(p[4:-4] == row.axle_load_N)
        # the articulated bogies: centres D apart, axles d apart
        art = x[6:-6].reshape(-1, 2)
        assert np.allclose(np.diff(art, axis=1), row.bogie_axle_spacing_m)
        assert np.allclose(np.diff(art.mean(axis=1)), row.coach_length_m)
    assert hslm.hslm_a("A4").coach_length_m == 21.0 and hslm.hslm_a("HSLM-A2").bogie_axle_spacing_m == 3.5
