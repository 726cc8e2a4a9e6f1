"""vbi_core.irregularity as a module: spectrum lookup, seeds, tapers, bad input,
TrackIrregularity, StreamingIrregularity and measured files.

References are independent of the module: derivatives are checked against
np.gradient and interpolation against np.interp.  (The spectra and the sample
statistics: tests/verification/test_irregularity_spectra.py.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from vbi_core.errors import VbiError
from vbi_core.irregularity import (
    SPECTRUM_NAMES,
    IrregularityError,
    StreamingIrregularity,
    TrackIrregularity,
    read_measured_irregularity,
    sample_irregularity,
    spectrum,
)

# --- spectra ---------------------------------------------------------------


def test_spectrum_lookup_and_errors():
    assert set(SPECTRUM_NAMES) >= {f"FRA{i}" for i in range(1, 7)} | {"german-low", "german-high"}
    assert spectrum("fra6") is spectrum("FRA6")
    assert spectrum("GERMAN_HIGH").name == "german-high"
    with pytest.raises(IrregularityError) as e:
        spectrum("FRA7")
    for name in SPECTRUM_NAMES:
        assert name in str(e.value)
    assert isinstance(e.value, VbiError)
    with pytest.raises(IrregularityError, match="component"):
        spectrum("FRA6").psd("twist", 1.0)
    with pytest.raises(IrregularityError, match="> 0"):
        spectrum("FRA6").psd("vertical", np.array([1.0, 0.0]))
    assert spectrum("FRA6").psd("alignment", 1.0) == spectrum("FRA6").psd("lateral", 1.0)


# --- random samples --------------------------------------------------------


def test_same_seed_same_sample_different_seed_different():
    a = sample_irregularity("FRA6", 0.0, 300.0, 3)
    b = sample_irregularity("FRA6", 0.0, 300.0, 3)
    c = sample_irregularity("FRA6", 0.0, 300.0, 4)
    assert np.array_equal(a.table, b.table) and np.array_equal(a.x_m, b.x_m)
    for col in range(9):
        assert not np.allclose(a.table[:, col], c.table[:, col])


def test_sample_does_not_depend_on_range_or_other_components():
    kw = dict(n_frequencies=800, taper_m=0.0)
    a = sample_irregularity("german-high", 0.0, 400.0, 5, **kw)
    b = sample_irregularity("german-high", 150.0, 900.0, 5, components=("lateral",), **kw)
    ja = np.searchsorted(a.x_m, 150.0)
    n = a.n_x - ja
    scale = np.abs(a.table[:, 1]).max()
    np.testing.assert_allclose(b.table[:n, 1], a.table[ja:, 1], atol=1e-9 * scale)
    assert not np.any(b.table[:, [0, 2, 3, 5, 6, 8]])  # unlisted components are zero


def test_derivatives_agree_with_gradient_of_values():
    dx = 0.02
    tr = sample_irregularity("FRA6", 0.0, 400.0, 9, dx_m=dx, n_frequencies=1500)
    for ci in range(3):
        v, d1, d2 = tr.table[:, ci], tr.table[:, 3 + ci], tr.table[:, 6 + ci]
        g1 = np.gradient(v, dx)
        g2 = np.gradient(d1, dx)
        assert np.abs(g1 - d1)[5:-5].max() < 0.01 * np.abs(d1).max()
        assert np.abs(g2 - d2)[5:-5].max() < 0.01 * np.abs(d2).max()
        assert np.abs(d1).max() > 0 and np.abs(d2).max() > 0


def test_taper_starts_on_perfect_track():
    x0, taper = 100.0, 20.0
    tapered = sample_irregularity("FRA4", x0, 400.0, 2, n_frequencies=1000, taper_m=taper)
    plain = sample_irregularity("FRA4", x0, 400.0, 2, n_frequencies=1000, taper_m=0.0)
    row0 = tapered.at(np.array([x0]))[0]
    assert np.all(np.abs(row0) < 1e-15)  # value, slope and curvature are zero at x_start
    assert np.abs(plain.table[0, :3]).max() > 1e-5  # ... although the untapered sample is not
    after = tapered.x_m >= x0 + taper
    np.testing.assert_array_equal(tapered.table[after], plain.table[after])  # past the ramp: the rows themselves
    # every row against the ramp's product rule on the untapered sample (the ramp is formed over its rows only)
    xi = np.clip((tapered.x_m - x0) / taper, 0.0, 1.0)[:, None]
    w = xi**3 * (10.0 - 15.0 * xi + 6.0 * xi**2)
    dw = 30.0 * xi**2 * (1.0 - xi) ** 2 / taper
    d2w = 60.0 * xi * (1.0 - xi) * (1.0 - 2.0 * xi) / taper**2
    r, r1, r2 = plain.table[:, 0:3], plain.table[:, 3:6], plain.table[:, 6:9]
    expect = np.hstack([w * r, dw * r + w * r1, d2w * r + 2.0 * dw * r1 + w * r2])
    np.testing.assert_allclose(tapered.table, expect, rtol=1e-12, atol=1e-15)
    # within the ramp the derivative columns are still the derivatives of the values
    ramp = slice(1, int(taper / tapered.dx_m) + 5)
    for ci in range(3):
        g = np.gradient(tapered.table[:, ci], tapered.dx_m)
        d = tapered.table[:, 3 + ci]
        assert np.abs(g[ramp] - d[ramp]).max() < 0.01 * np.abs(d).max()
    # the train standing behind x_start sees perfect track
    assert not np.any(tapered.at(np.array([0.0, 50.0, 99.99])))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(spectrum_name="FRA9"), "unknown irregularity spectrum"),
        (dict(wavelength_min_m=0.0), "wavelength_min_m"),
        (dict(wavelength_min_m=100.0, wavelength_max_m=10.0), "smaller than"),
        (dict(dx_m=0.2), "too coarse"),
        (dict(dx_m=-0.01), "dx_m"),
        (dict(x_end_m=0.0), "x_end_m"),
        (dict(taper_m=-1.0), "taper_m"),
        (dict(components=("vertical", "twist")), "twist"),
        (dict(components=("vertical", "profile")), "twice"),
        (dict(n_frequencies=0), "n_frequencies"),
        (dict(x_start_m=float("nan")), "x_start_m"),
    ],
)
def test_sample_bad_inputs(kwargs, match):
    args = dict(spectrum_name="FRA6", x_start_m=0.0, x_end_m=100.0, seed=1)
    args.update(kwargs)
    with pytest.raises(IrregularityError, match=match):
        sample_irregularity(**args)


def test_sample_reference_size_shape():
    # speed is measured in `make bench`, never asserted here
    tr = sample_irregularity("FRA6", 0.0, 11_999 * 0.05, 1, n_frequencies=2000)
    assert tr.table.shape == (12_000, 9)


# --- TrackIrregularity -----------------------------------------------------


def test_track_irregularity_interpolation_and_outside():
    tr = sample_irregularity("FRA6", 10.0, 110.0, 1, dx_m=0.1, taper_m=5.0)
    rng = np.random.default_rng(0)
    x = rng.uniform(10.0, tr.x_m[-1], 500)
    ref = np.stack([np.interp(x, tr.x_m, tr.table[:, c]) for c in range(9)], axis=1)
    got = tr.at(x)
    assert got.shape == (500, 9)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-14)
    np.testing.assert_allclose(tr.at(tr.x_m), tr.table, rtol=0, atol=1e-14)
    assert np.array_equal(tr.at(tr.x_m[-1:]), tr.table[-1:])
    outside = np.array([-1e6, 9.999, tr.x_m[-1] + 1e-6, tr.x_m[-1] + 0.05, 1e7])
    assert np.array_equal(tr.at(outside), np.zeros((5, 9)))


def test_track_irregularity_zero_scaled_and_validation():
    z = TrackIrregularity.zero()
    assert not np.any(z.at(np.array([-5.0, 0.0, 0.5, 1.0, 1e3])))
    tr = sample_irregularity("FRA3", 0.0, 50.0, 2)
    x = np.array([21.3, 33.3, 47.0])
    np.testing.assert_allclose(tr.scaled(2.5).at(x), 2.5 * tr.at(x), rtol=1e-13)
    assert tr.dx_m == pytest.approx(0.05)
    with pytest.raises(IrregularityError, match="uniform"):
        TrackIrregularity(np.array([0.0, 1.0, 3.0]), np.zeros((3, 9)))
    with pytest.raises(IrregularityError, match="shape"):
        TrackIrregularity(np.array([0.0, 1.0, 2.0]), np.zeros((3, 3)))
    with pytest.raises(AttributeError):
        tr.source = "x"  # frozen


# --- StreamingIrregularity -------------------------------------------------


def test_streaming_reproduces_track_irregularity():
    tr = sample_irregularity("FRA6", 0.0, 200.0, 4, dx_m=0.05, n_frequencies=1000)
    st = StreamingIrregularity(initial_capacity=8)  # forces several buffer growths
    for x, row in zip(tr.x_m, tr.table):
        assert st.push(x, row[:3])
    assert len(st) == tr.n_x
    x = np.random.default_rng(1).uniform(0.0, tr.x_m[-1], 2000)
    a, b = st.at(x), tr.at(x)
    np.testing.assert_allclose(a[:, :3], b[:, :3], rtol=0, atol=1e-15)
    for ci in range(3):  # finite-difference vs analytic derivatives
        assert np.abs(a[:, 3 + ci] - b[:, 3 + ci]).max() < 0.02 * np.abs(b[:, 3 + ci]).max()
        assert np.abs(a[:, 6 + ci] - b[:, 6 + ci]).max() < 0.03 * np.abs(b[:, 6 + ci]).max()


def test_streaming_nonuniform_second_order():
    # samples of a smooth signal at irregular spacing: node derivatives are 2nd order accurate
    rng = np.random.default_rng(3)
    xs = np.cumsum(rng.uniform(0.03, 0.07, 3000))
    st = StreamingIrregularity()
    for x in xs:
        st.push(x, (np.sin(0.7 * x), np.cos(0.3 * x), 0.0))
    q = np.linspace(xs[2], xs[-3], 777)
    got = st.at(q)
    assert np.abs(got[:, 3] - 0.7 * np.cos(0.7 * q)).max() < 2e-3
    assert np.abs(got[:, 4] + 0.3 * np.sin(0.3 * q)).max() < 1e-3
    assert np.abs(got[:, 6] + 0.49 * np.sin(0.7 * q)).max() < 0.03
    # one-sided second-order slopes at the first and at the newest node
    # (a first-order difference would be off by ~h/2 * 0.49 ~ 0.012 here)
    ends = st.at(np.array([xs[0], xs[-1]]))
    np.testing.assert_allclose(ends[:, 3], 0.7 * np.cos(0.7 * xs[[0, -1]]), atol=2e-3)
    st2 = StreamingIrregularity()
    for x in xs[:50]:
        st2.push(x, (np.sin(0.7 * x), 0.0, 0.0))
        head = st2.at(np.array([x]))[0, 3]
        if len(st2) >= 3:
            assert head == pytest.approx(0.7 * math.cos(0.7 * x), abs=2e-3)


def test_streaming_edges_and_errors():
    st = StreamingIrregularity()
    assert not np.any(st.at(np.array([0.0, 1.0])))  # nothing pushed yet
    assert st.push(10.0, (0.001, 0.002, 0.003))
    assert st.push(10.5, (0.002, 0.001, 0.0))
    assert st.push(11.0, (0.004, 0.000, -0.001))
    assert not st.push(11.0, (9.0, 9.0, 9.0))  # same x: ignored
    assert not st.push(10.7, (9.0, 9.0, 9.0))  # going back: ignored
    assert len(st) == 3
    behind = st.at(np.array([-3.0, 9.999]))
    assert not np.any(behind)
    ahead = st.at(np.array([11.5, 100.0]))
    np.testing.assert_array_equal(ahead[:, :3], [[0.004, 0.0, -0.001]] * 2)
    assert not np.any(ahead[:, 3:])
    mid = st.at(np.array([10.25]))[0]
    np.testing.assert_allclose(mid[:3], [0.0015, 0.0015, 0.0015])
    with pytest.raises(IrregularityError, match="not finite"):
        st.push(12.0, (0.0, float("nan"), 0.0))
    with pytest.raises(IrregularityError, match="not finite"):
        st.push(float("inf"), (0.0, 0.0, 0.0))
    with pytest.raises(IrregularityError, match="three"):
        st.push(13.0, (0.0, 0.0))
    with pytest.raises(IrregularityError, match="finite"):
        st.at(np.array([np.nan]))
    assert len(st) == 3


# --- measured files ----------------------------------------------------------


def test_read_measured_csv_subset_nonuniform(tmp_path):
    xs = np.array([0.0, 0.13, 0.31, 0.5, 0.77, 1.0, 1.4, 2.0])
    vert = 1e-3 * np.sin(xs)
    cross = 2e-3 * np.cos(2 * xs)
    lines = ["# measured on the test line", "", "x_m, vertical_m, cross_level_m  # header"]
    lines += [f"{x:.6f}, {v:.9e}, {c:.9e}" for x, v, c in zip(xs, vert, cross)]
    p = tmp_path / "irr.csv"
    p.write_text("\n".join(lines) + "\n")
    tr = read_measured_irregularity(p, dx_m=0.1)
    grid = np.arange(21) * 0.1
    np.testing.assert_allclose(tr.x_m, grid, atol=1e-12)
    np.testing.assert_allclose(tr.table[:, 0], np.interp(grid, xs, vert), atol=1e-15)
    np.testing.assert_allclose(tr.table[:, 2], np.interp(grid, xs, cross), atol=1e-15)
    assert not np.any(tr.table[:, [1, 4, 7]])  # missing lateral column -> zero
    np.testing.assert_allclose(tr.table[:, 3], np.gradient(tr.table[:, 0], 0.1, edge_order=2), atol=1e-15)
    np.testing.assert_allclose(tr.table[:, 8], np.gradient(tr.table[:, 5], 0.1, edge_order=2), atol=1e-12)
    assert "irr.csv" in tr.source


def test_read_measured_whitespace(tmp_path):
    p = tmp_path / "irr.txt"
    p.write_text("LATERAL_M x_m\n0.001 5.0\n0.003 5.5\n-0.001 6.0\n")
    tr = read_measured_irregularity(p, dx_m=0.25)
    np.testing.assert_allclose(tr.x_m, [5.0, 5.25, 5.5, 5.75, 6.0])
    np.testing.assert_allclose(tr.table[:, 1], [0.001, 0.002, 0.003, 0.001, -0.001])


@pytest.mark.parametrize(
    "text, match",
    [
        ("x_m, vertical_m, twist_m\n0, 0, 0\n1, 0, 0\n", r"line 1: unknown column 3 in the header"),
        ("x_m, vertical_m\n0, 0\n# c\n1, abc\n", r"line 4: column 'vertical_m': the value is not a number"),
        ("x_m, vertical_m\n0, 0\n1, 0\n1, 0\n", r"line 4: x_m = 1 is not greater"),
        ("x_m, vertical_m\n0, 0\n2, 0\n1, 0\n", r"line 4: .*strictly increasing"),
        ("vertical_m, lateral_m\n0, 0\n1, 0\n", "no 'x_m' column"),
        ("x_m, vertical_m\n0, 0\n1\n", r"line 3: expected 2 values"),
        ("x_m, vertical_m\n0, 0\n1, nan\n", "not finite"),
        ("# only a comment\n", "no header"),
    ],
)
def test_read_measured_errors(tmp_path, text, match):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(IrregularityError, match=match) as e:
        read_measured_irregularity(p)
    assert "bad.csv" in str(e.value)


def test_read_measured_missing_file(tmp_path):
    with pytest.raises(IrregularityError, match="not found"):
        read_measured_irregularity(tmp_path / "nope.csv")
