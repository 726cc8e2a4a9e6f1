"""The deck peaks by bounds (vbi_core.peak_bounds.GroupPeaks) against the plain
evaluation of every step and deck point: the same group peaks to the bit and the
same first point reaching them, on a real run and on cases built to trap a bound
that is wrong (a peak in a chunk whose centre lies far below it, a chunk whose
bound only rounding separates from the peak)."""

from __future__ import annotations

import numpy as np
import pytest

from vbi_core import peak_bounds
from vbi_core.assessment import AssessmentSink, _peak_rows
from vbi_core.peak_bounds import GroupPeaks, chunk_ranges
from vbi_core.runner import simulate
from vbi_core.scenario import load_scenario
from vbi_core.sinks import Sink


def _plain(blocks, shapes, rows):
    """The every-step loop the bounds replace (its chunks: ``rows`` rows from each block's
    start, column-major as q[:, cols] gave them)."""
    peak = np.zeros(shapes.shape[1])
    for q in blocks:
        for i in range(0, q.shape[0], rows):
            np.maximum(peak, np.abs(np.asfortranarray(q[i:i + rows]) @ shapes).max(axis=0), out=peak)
    return peak


def _group_max(values, groups):
    return np.array([values[groups == g].max() for g in range(groups.max() + 1)])


def _bounded(blocks, shapes, groups, rows):
    gp = GroupPeaks(shapes, groups, rows)
    for q in blocks:
        gp.add(q)
    return gp, gp.finish()


class _ModalBlocks(Sink):
    FIELDS = ("modal_displacement",)

    def open(self, meta):
        super().open(meta)
        self.blocks = []

    def write_block(self, b):
        self.blocks.append(np.array(b.data["modal_displacement"]))


def test_deck_peaks_of_a_real_run_equal_the_plain_evaluation_to_the_bit():
    sc = load_scenario("paper-2014").with_overrides(duration_s=2.5)
    sink, modal = AssessmentSink(), _ModalBlocks()
    simulate(sc, progress=False, keep_history=False, every_step_sinks=[sink, modal])
    deck = sink.deck()
    # each grid reads its own modes (the vertical ones, the torsional ones: the others' shapes there are zero)
    assert 0 < sink.v_cols.size < sink.meta.bridge.n_modes and 0 < sink.t_cols.size < sink.meta.bridge.n_modes
    w = _plain([q[:, sink.v_cols] for q in modal.blocks], sink.V, _peak_rows(sink.V))
    t = _plain([q[:, sink.t_cols] for q in modal.blocks], sink.T, _peak_rows(sink.T))
    spans = _group_max(w, sink.span_of)
    assert len(spans) == 3 and spans.min() > 0
    np.testing.assert_array_equal(_group_max(sink.w_abs, sink.span_of), spans)
    s = int(np.argmax([m / ((b - a) / 600.0) for m, (a, b) in zip(spans, sink.spans)]))
    assert deck["deflection_m"] == spans[s] and deck["deflection_span"] == s + 1
    assert deck["twist_mm"] == t.max() * 1e3 and deck["twist_x_m"] == sink.x_twist[np.argmax(t)]
    # the bounds did their work: most chunks were never evaluated
    n_chunks = sum(-(-q.shape[0] // _peak_rows(sink.V)) for q in modal.blocks)
    assert sink._w_peaks.evaluated < n_chunks / 2 and sink._twist_peaks.evaluated < n_chunks / 2


def _spike_case():
    """Two modes, three deck points in two groups; a smooth plateau, then one step far above
    it in a block whose other steps are near zero (its centre lies far below the spike)."""
    shapes = np.array([[1.0, 0.5, 0.2], [0.3, -1.0, 1.0]])
    groups = np.array([0, 0, 1])
    n = 512
    plateau = np.tile([0.8, 0.6], (n, 1))  # points 0.98, 0.2, 0.76
    quiet = np.full((n, 2), 1e-3)
    quiet[300] = [1.0, -0.9]  # points 0.73, 1.4 (group 0's peak), 0.7 (below group 1's 0.76)
    return [plateau, quiet, plateau * 0.5], shapes, groups


def test_a_spike_in_a_quiet_chunk_is_found():
    blocks, shapes, groups = _spike_case()
    rows = 31
    gp, peak = _bounded(blocks, shapes, groups, rows)
    ref = _plain(blocks, shapes, rows)
    np.testing.assert_array_equal(_group_max(peak, groups), _group_max(ref, groups))
    assert np.argmax(peak) == np.argmax(ref) == 1
    assert gp.evaluated < sum(-(-len(q) // rows) for q in blocks) / 2


def test_a_bound_without_the_spread_drops_the_spike(monkeypatch):
    """The test above fails if the bound leaves out the spread |Φ|·ρ (the mutation it guards against)."""
    blocks, shapes, groups = _spike_case()

    def centre_only(self, hi, lo):
        c = np.abs((0.5 * (hi + lo)) @ self.shapes)
        return self._per_group(c), self._per_group(c)

    monkeypatch.setattr(GroupPeaks, "_bounds", centre_only)
    _, peak = _bounded(blocks, shapes, groups, 31)
    assert _group_max(peak, groups)[0] < _group_max(_plain(blocks, shapes, 31), groups)[0]


def _cancelling_chunks(seed=3, n_chunks=400, rows=7, modes=40, points=50):
    """Chunks of constant rows (no spread: the bound is the centre's value alone) whose
    products cancel heavily, so that rounding is a large part of every value."""
    rng = np.random.default_rng(seed)
    shapes = rng.standard_normal((modes, points))
    q = rng.standard_normal((n_chunks, modes)) * 1e3
    # point 0's values cancel to what the products' rounding leaves
    phi = shapes[:, 0]
    q -= np.outer(q @ phi / (phi @ phi), phi)
    return shapes, np.repeat(q, rows, axis=0), rows


def _random_walk_chunks(seed=5, steps=2000, modes=12, points=30):
    rng = np.random.default_rng(seed)
    return rng.standard_normal((modes, points)), np.cumsum(rng.standard_normal((steps, modes)), axis=0), 31


@pytest.mark.parametrize("case", [_cancelling_chunks, _random_walk_chunks])
@pytest.mark.parametrize("slack, must_hold", [(None, True), (0.0, False)])
def test_the_bounds_hold_at_every_step(monkeypatch, case, slack, must_hold):
    """Per point, upper >= every step's |value| >= lower, in each chunk.  Without the rounding
    slack they fail where rounding is most of the value (which checks that this test can fail)."""
    if slack is not None:
        monkeypatch.setattr(peak_bounds, "BOUND_SLACK", slack)
    shapes, q, rows = case()
    gp = GroupPeaks(shapes, np.arange(shapes.shape[1]), rows)  # each point its own group
    starts, hi, lo = chunk_ranges(q, rows)
    upper, lower = gp._bounds(hi, lo)
    values = [np.abs(gp._chunk(q, a) @ shapes) for a in starts]
    holds = all(np.all(v.max(axis=0) <= u) and np.all(v.min(axis=0) >= w) for v, u, w in zip(values, upper, lower))
    if must_hold or case is _cancelling_chunks:
        assert holds == must_hold


def test_peaks_equal_the_plain_loop_where_rounding_dominates():
    """The evaluations are the plain loop's products to the bit (its column-major rows: row-major
    ones round otherwise, which this case shows on the BLAS at hand)."""
    shapes, q, rows = _cancelling_chunks()
    blocks = [q[i:i + 512] for i in range(0, len(q), 512)]
    groups = np.arange(shapes.shape[1])  # each point its own group: every point's peak is exact
    _, peak = _bounded(blocks, shapes, groups, rows)
    np.testing.assert_array_equal(peak, _plain(blocks, shapes, rows))


def test_non_finite_steps_give_the_plain_evaluation():
    blocks, shapes, groups = _spike_case()
    blocks[1] = blocks[1].copy()
    blocks[1][40, 0] = np.nan
    _, peak = _bounded(blocks, shapes, groups, 31)
    assert np.isnan(_group_max(peak, groups)).all()
    assert np.isnan(_group_max(_plain(blocks, shapes, 31), groups)).all()


def test_waiting_chunks_stay_bounded(monkeypatch):
    """A plateau (every chunk's bound reaches the floor) keeps at most MAX_PENDING chunks."""
    shapes = np.eye(2)
    q = np.tile([1.0, 1.0], (20 * 512, 1)) + 1e-9 * np.sin(np.arange(20 * 512))[:, None]
    gp = GroupPeaks(shapes, np.zeros(2, int), 31)
    most = 0
    for k in range(20):
        gp.add(q[k * 512:(k + 1) * 512])
        most = max(most, len(gp._chunks))
    assert most <= peak_bounds.MAX_PENDING
    ref = _plain([q[k * 512:(k + 1) * 512] for k in range(20)], shapes, 31)
    assert gp.finish().max() == ref.max() and np.argmax(gp.point_peak) == np.argmax(ref)
