"""Peaks of linear functionals of the modal coordinates, every step, without evaluating every step.

The deck deflection and twist checks need, per group of deck points (a span, or
the whole twist grid), ``max over steps t and points g of |Φ_g · q(t)|`` and the
point where it is reached.  Evaluating every (step, point) is a (steps × modes)
by (modes × points) product per block, a gigaflop per crossing.  Most of it
cannot matter: for a chunk of steps with per-mode range ``[lo, hi]``, centre
``c = (hi + lo) / 2`` and half-width ``ρ = (hi - lo) / 2``, every step satisfies

    | |Φ_g · q(t)| - |Φ_g · c| |  <=  |Φ_g| · ρ

so a chunk gives an upper and a lower bound of its peak at each point for the
price of two vector products.  A chunk is evaluated only if some group's upper
bound reaches that group's best known lower bound; the evaluation is the same
product on the same rows as the plain loop (the same chunk boundaries), so the
group peaks are the plain loop's to the bit.  Chunks whose bound is not yet beaten
wait (a few, ``MAX_PENDING``) until later chunks raise the lower bounds; when too
many wait, the most promising are evaluated, so the memory stays bounded.

Per point, the peak kept is exact only where it is its group's peak (a point whose
every chunk was pruned keeps a lower value); the group peaks and the first point
reaching each are the plain loop's.
"""

from __future__ import annotations

import numpy as np

__all__ = ["GroupPeaks", "MAX_PENDING", "BOUND_SLACK"]

#: slack on both bounds for rounding, relative to max_g Σ_k |Φ_gk| · max_k |q_k| (which bounds every
#: Σ_k |Φ_gk q_k|): the products' errors are below ~2·K·u of it (K modes, u = 1.1e-16), ~1e-13 for a
#: few hundred modes; 1e-11 leaves room and loosens nothing that matters
BOUND_SLACK = 1e-11

#: chunks kept unevaluated at most (each rows × modes floats, ~17 kB on the paper-2014 deck)
MAX_PENDING = 32


def chunk_ranges(q: np.ndarray, rows: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(starts, hi, lo): the first row and the per-mode max and min of each ``rows``-row chunk of q
    (steps × modes, or blocks × steps × modes: then hi and lo are blocks × chunks × modes)."""
    *lead, n, k = q.shape
    starts = np.arange(0, n, rows)
    full = n // rows
    hi, lo = np.empty((*lead, starts.size, k), q.dtype), np.empty((*lead, starts.size, k), q.dtype)
    # a reshape reduces twice as fast as reduceat along the rows; the last, short chunk written in place
    # (no stacking of copies)
    head = q[..., :full * rows, :].reshape(*lead, full, rows, k)
    head.max(axis=-2, out=hi[..., :full, :])
    head.min(axis=-2, out=lo[..., :full, :])
    if full < starts.size:
        q[..., full * rows:, :].max(axis=-2, out=hi[..., full, :])
        q[..., full * rows:, :].min(axis=-2, out=lo[..., full, :])
    return starts, hi, lo


class GroupPeaks:
    """Running ``max |q[:, cols] @ shapes|`` per point of ``shapes`` (modes × points), exact at each
    group's maximum; ``groups[g]``: the group of point g (0, 1, ...); ``cols``: the columns of the blocks q
    that ``shapes``' modes are (None: all, in order)."""

    def __init__(self, shapes: np.ndarray, groups: np.ndarray, rows: int, cols: np.ndarray | None = None):
        self.shapes = shapes
        self.cols = None if cols is None else np.asarray(cols, dtype=np.intp)
        self.abs_shapes = np.abs(shapes)
        self.abs_col_sum_max = float(self.abs_shapes.sum(axis=0).max()) if shapes.size else 0.0
        groups = np.asarray(groups, dtype=int)
        self.order = np.argsort(groups, kind="stable")
        self.contiguous = bool(np.all(self.order == np.arange(groups.size)))
        self.group_starts = np.flatnonzero(np.r_[True, np.diff(groups[self.order]) != 0]) if groups.size else np.zeros(0, int)
        self.rows = rows
        self.point_peak = np.zeros(shapes.shape[1])
        self.floor = np.zeros(self.group_starts.size)  # a lower bound of each group's final peak
        self._upper = np.zeros((0, self.group_starts.size))  # per waiting chunk: its upper bound per group
        self._chunks: list[np.ndarray] = []
        self.evaluated = 0  # chunks evaluated (for tests and profiling)

    def add(self, q: np.ndarray, ranges=None, bounds=None) -> None:
        """Take a block of steps (steps × modes); chunks start at 0, ``rows`` apart, as in the plain loop.
        ``ranges``: :func:`chunk_ranges` of q[:, cols] for this ``rows``, where the caller has them; ``bounds``:
        ``_bounds`` of those ranges for these shapes (formed with other blocks' by the caller)."""
        if q.shape[0] == 0 or self.shapes.shape[1] == 0:
            return
        starts, hi, lo = ranges if ranges is not None else chunk_ranges(
            q if self.cols is None else q[:, self.cols], self.rows)
        if not (np.isfinite(hi).all() and np.isfinite(lo).all()):
            for a in starts:  # bounds of non-finite values prune nothing: evaluate, as the plain loop
                self._evaluate(self._chunk(q, a))
            return
        upper, lower = bounds if bounds is not None else self._bounds(hi, lo)
        np.maximum(self.floor, lower.max(axis=0), out=self.floor)
        self._prune()
        waits = np.flatnonzero(~np.all(upper < self.floor, axis=1))
        if waits.size:
            self._chunks += [self._chunk(q, a) for a in starts[waits]]
            self._upper = np.vstack([self._upper, upper[waits]])
        if len(self._chunks) > MAX_PENDING:
            self._drain(MAX_PENDING - MAX_PENDING // 4)

    def finish(self) -> np.ndarray:
        """Evaluate what still waits; the per-point peaks (exact at each group's maximum)."""
        self._drain(0)
        return self.point_peak

    def group_peaks(self) -> np.ndarray:
        """The peak of each group (after :meth:`finish`)."""
        return self._per_group(self.point_peak[None])[0]

    def _bounds(self, hi: np.ndarray, lo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(chunks × groups): ``upper`` is above every step's |value| at the group's points, ``lower``
        below every step's largest |value| there (so below the group's final peak)."""
        centre_value = np.abs((0.5 * (hi + lo)) @ self.shapes)
        spread = (0.5 * (hi - lo)) @ self.abs_shapes
        # rounding in the products and in the centre: a bound of max_g sum_k |Φ_gk q_k|, scaled
        slack = BOUND_SLACK * self.abs_col_sum_max * np.maximum(hi, -lo).max(axis=1)[:, None]
        return (self._per_group(centre_value + spread) + slack,
                self._per_group(centre_value - spread) - slack)

    def _per_group(self, values: np.ndarray) -> np.ndarray:
        """Max over each group's points of (rows × points) values."""
        if not self.contiguous:
            values = values[:, self.order]
        return np.maximum.reduceat(values, self.group_starts, axis=1)

    def _chunk(self, q: np.ndarray, start: int) -> np.ndarray:
        # column-major, as the plain loop's rows of q[:, cols] were: BLAS rounds a row-major
        # operand differently (in the last bit), which would move the peaks off the plain loop's
        rows = q[start:start + self.rows]
        return np.asfortranarray(rows if self.cols is None else rows[:, self.cols])

    def _evaluate(self, chunk: np.ndarray) -> None:
        # the plain loop's product on the plain loop's rows and layout: the same numbers to the bit
        np.maximum(self.point_peak, np.abs(chunk @ self.shapes).max(axis=0), out=self.point_peak)
        np.maximum(self.floor, self._per_group(self.point_peak[None])[0], out=self.floor)
        self.evaluated += 1

    def _prune(self) -> None:
        """Drop the chunks whose every group bound is below what is known to be reached."""
        if not self._chunks:
            return
        keep = ~np.all(self._upper < self.floor, axis=1)
        if not keep.all():
            self._upper = self._upper[keep]
            self._chunks = [c for c, k in zip(self._chunks, keep) if k]

    def _drain(self, keep: int) -> None:
        """Evaluate the most promising waiting chunks until at most ``keep`` wait."""
        while len(self._chunks) > keep:
            with np.errstate(divide="ignore", invalid="ignore"):
                promise = (self._upper / self.floor).max(axis=1)
            k = int(np.argmax(np.where(np.isnan(promise), np.inf, promise)))
            self._upper = np.delete(self._upper, k, axis=0)
            self._evaluate(self._chunks.pop(k))
            self._prune()
