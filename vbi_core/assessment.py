"""The indices engineers check after a run, and their limits (named and cited).

One module (numpy; scipy.fft for the transforms) for a single run (``summary.json``'s
``assessment`` block, :class:`AssessmentSink` and :func:`assess`) and for campaigns
(``campaigns.indices`` re-exports it; every crossing row and ``exceeds.*``
column comes from :func:`crossing_indices` here).

Running safety (per car, the maximum over the crossing; the peaks come from
``summary.json``, i.e. every time step):

* derailment coefficient Q/P (lateral over vertical wheel force, Nadal):
  limit 0.8 -- EN 14363:2016 (Y/Q)_lim = 0.8 for curve radii R >= 250 m
  (Nadal's formula with a 70 deg flange and friction 0.36, as in UIC 518);
  the same 0.8 is the limit of TB 10621-2014 (China, high-speed railway design);
* wheel unloading ratio dP/P0 (loss of wheel load over the static wheel load):
  0.6 -- the design (safe) value of GB 5599-85 / TB 10621-2014 (China);
  0.8 -- the transient (dynamic) wheel-unloading limit of GB/T 5599-2019
  (values as quoted in the train-bridge literature; check the edition you use);
* lateral axle force H (sum of the two wheels' lateral forces): Prud'homme
  (SNCF, 1970) H_lim = 10 + P0/3 kN with P0 the static axle load in kN;
  EN 14363:2016 writes it (sum Y)_lim = alpha (10 + 2 Q0/3) kN, alpha = 1 for
  locomotives and passenger coaches (2 Q0 = P0).  The limit is taken per car
  with its smallest static axle load (the strictest).

Passenger comfort:

* car-body vertical acceleration b_v, EN 1990:2002+A1:2005 Annex A2,
  A2.4.4.3.1, Table A2.9 "indicative levels of comfort": very good 1.0,
  good 1.3, acceptable 2.0 m/s^2;
* Sperling ride index W (vertical and lateral) of the car-body acceleration at
  the car-body centre (below), graded as in GB 5599-85 for passenger cars:
  W < 2.5 excellent, < 2.75 good, < 3.0 acceptable.

Bridge deck:

* peak vertical deck acceleration, EN 1990:2002+A1:2005 A2.4.4.2.1(4)P:
  3.5 m/s^2 for ballasted track, 5 m/s^2 for direct-fastened track, "considering
  frequencies up to the greater of 30 Hz, 1.5 times the frequency of the
  fundamental mode of the member and the frequency of its third mode"; EN 1991-2
  §6.4.6 (dynamic analysis) refers to that limit and frequency range.  The
  deck acceleration history (every time step) is therefore low-pass filtered at
  ``f_cut = max(30 Hz, 1.5 f1, f3)`` before taking its peak, ``f1``, ``f3`` the
  first and third distinct vertical bending frequencies of the bridge model (for
  identical simple spans, those of one span; otherwise of the whole model).

* deck twist, EN 1990:2002+A1:2005 A2.4.4.2.2(2)P, Table A2.7: the twist t of
  the track over a length of 3 m, gauge s = 1.435 m, t = s (theta(x+3) - theta(x))
  with theta the deck roll, at most t1 = 4.5 mm/3 m for V <= 120 km/h,
  t2 = 3.0 for 120 < V <= 200 km/h, t3 = 1.5 for V > 200 km/h (the
  recommended values), V the run's highest speed.  Taken at every time step
  over the deck and 3 m beyond each end (the approach track is rigid); the
  index is t / t_lim (limit 1);
* deck deflection, EN 1990:2002+A1:2005 A2.4.4.2.3(1): the total vertical
  deflection along a track at most L/600, L the span.  The clause means the
  deflection under LM71 (times alpha and Phi); here it is applied to the
  simulated train, an indicative check.  Taken at every time step at 1 m
  spacing along each span; the index is max over spans of |w| / (L/600) (limit 1).

Sperling ride index
-------------------
For one harmonic of acceleration amplitude ``a`` (cm/s^2) at frequency ``f`` (Hz)::

    W = 0.896 (a^3 F(f) / f)^(1/10)        (equivalently 2.7 (z^3 f^5 F(f))^(1/10), z in cm)

with the frequency weighting (Sperling; GB 5599-85, also UIC 513 background)::

    vertical  F(f) = 0.325 f^2 (0.5-5.9 Hz), 400/f^2 (5.9-20 Hz), 1 (> 20 Hz)
    lateral   F(f) = 0.8 f^2   (0.5-5.4 Hz), 650/f^2 (5.4-26 Hz), 1 (> 26 Hz)

and for a spectrum ``W = (sum_i W_i^10)^(1/10)`` over its spectral lines.  Here
the spectral lines are those of the discrete Fourier transform of the whole
record (mean removed, no window), amplitude ``a_i = 2 |X_i| / n``, for the
lines in ``band_hz`` (default 0.5-40 Hz).  A pure sinusoid on a DFT line gives
exactly the single-harmonic formula.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .derived import per_object
from .peak_bounds import GroupPeaks, chunk_ranges
from .record import SampleBlock
from .sinks import RunMeta, Sink

__all__ = [
    "Limit", "LIMITS", "sperling_weighting", "sperling_index", "sperling_from_history", "sperling_from_histories",
    "deck_cutoff_hz", "lowpass_fft", "comfort_level", "sperling_grade", "crossing_indices", "exceedance_flags",
    "twist_limit_mm", "AssessmentSink", "assess", "INDEX_FIELDS",
]

G = 9.81
INDEX_FIELDS = ("station_vertical_accel_m_s2", "carbody_vertical_accel_m_s2", "carbody_lateral_accel_m_s2")


@dataclass(frozen=True)
class Limit:
    name: str
    column: str  # the crossing-table column it applies to
    value: float
    unit: str
    description: str
    source: str

    def as_dict(self) -> dict:
        return {"name": self.name, "column": self.column, "value": self.value, "unit": self.unit,
                "description": self.description, "source": self.source}


LIMITS: tuple[Limit, ...] = (
    Limit("derailment_coefficient", "indices.max_derailment_coefficient", 0.8, "-",
          "derailment coefficient Q/P of any wheel (Nadal)",
          "EN 14363:2016 (Y/Q)lim = 0.8 for R >= 250 m (Nadal, UIC 518); TB 10621-2014: 0.8"),
    Limit("wheel_unloading_0.6", "indices.max_wheel_unloading_ratio", 0.6, "-",
          "wheel unloading ratio dP/P0, design (safe) value",
          "GB 5599-85 / TB 10621-2014 (China): 0.6"),
    Limit("wheel_unloading_0.8", "indices.max_wheel_unloading_ratio", 0.8, "-",
          "wheel unloading ratio dP/P0, transient (dynamic) unloading",
          "GB/T 5599-2019 (China): 0.8 for transient unloading"),
    Limit("prudhomme", "indices.max_axle_lateral_force_ratio", 1.0, "-",
          "lateral axle force over Prud'homme's limit 10 + P0/3 kN (P0 static axle load, kN)",
          "Prud'homme (SNCF 1970); EN 14363:2016 (sum Y)lim = alpha(10 + 2Q0/3) kN, alpha = 1"),
    Limit("comfort_very_good", "indices.max_carbody_vertical_accel_m_s2", 1.0, "m/s^2",
          "car-body vertical acceleration, comfort 'very good'",
          "EN 1990:2002+A1:2005 A2.4.4.3.1, Table A2.9"),
    Limit("comfort_good", "indices.max_carbody_vertical_accel_m_s2", 1.3, "m/s^2",
          "car-body vertical acceleration, comfort 'good'",
          "EN 1990:2002+A1:2005 A2.4.4.3.1, Table A2.9"),
    Limit("comfort_acceptable", "indices.max_carbody_vertical_accel_m_s2", 2.0, "m/s^2",
          "car-body vertical acceleration, comfort 'acceptable'",
          "EN 1990:2002+A1:2005 A2.4.4.3.1, Table A2.9"),
    Limit("sperling_vertical", "indices.max_sperling_vertical", 3.0, "-",
          "Sperling ride index, vertical, passenger cars 'acceptable'", "GB 5599-85: W < 3.0 acceptable"),
    Limit("sperling_lateral", "indices.max_sperling_lateral", 3.0, "-",
          "Sperling ride index, lateral, passenger cars 'acceptable'", "GB 5599-85: W < 3.0 acceptable"),
    Limit("deck_accel_ballasted", "indices.max_deck_vertical_accel_m_s2", 3.5, "m/s^2",
          "peak vertical deck acceleration (filtered at max(30 Hz, 1.5 f1, f3)), ballasted track",
          "EN 1990:2002+A1:2005 A2.4.4.2.1(4)P; EN 1991-2 §6.4.6"),
    Limit("deck_accel_direct_fastening", "indices.max_deck_vertical_accel_m_s2", 5.0, "m/s^2",
          "peak vertical deck acceleration (filtered at max(30 Hz, 1.5 f1, f3)), direct-fastened track",
          "EN 1990:2002+A1:2005 A2.4.4.2.1(4)P; EN 1991-2 §6.4.6"),
    Limit("deck_twist", "indices.deck_twist_ratio", 1.0, "-",
          "deck twist over 3 m (gauge 1.435 m) over its limit t1 4.5 / t2 3.0 / t3 1.5 mm (V <= 120 / <= 200 / > 200 km/h)",
          "EN 1990:2002+A1:2005 A2.4.4.2.2(2)P, Table A2.7"),
    Limit("deck_deflection", "indices.deck_deflection_ratio", 1.0, "-",
          "peak vertical deck deflection over L/600 (L the span; the clause's load is LM71, here the simulated train)",
          "EN 1990:2002+A1:2005 A2.4.4.2.3(1)"),
)

COMFORT_LEVELS = ((1.0, "very good"), (1.3, "good"), (2.0, "acceptable"))
SPERLING_GRADES = ((2.5, "excellent"), (2.75, "good"), (3.0, "acceptable"))


# ----------------------------------------------------------------------------- comfort
def comfort_level(b_v_m_s2: float | None) -> str | None:
    """EN 1990 A2 Table A2.9 level of a peak car-body vertical acceleration."""
    if b_v_m_s2 is None or not np.isfinite(b_v_m_s2):
        return None
    for lim, name in COMFORT_LEVELS:
        if b_v_m_s2 <= lim:
            return name
    return "beyond acceptable"


def sperling_grade(w: float | None) -> str | None:
    if w is None or not np.isfinite(w):
        return None
    for lim, name in SPERLING_GRADES:
        if w < lim:
            return name
    return "beyond acceptable"


def sperling_weighting(f_hz, direction: str) -> np.ndarray:
    """Sperling's frequency weighting F(f) (zero below 0.5 Hz)."""
    f = np.asarray(f_hz, float)
    if direction == "vertical":
        f1, c1, f2, c2 = 5.9, 0.325, 20.0, 400.0
    elif direction == "lateral":
        f1, c1, f2, c2 = 5.4, 0.8, 26.0, 650.0
    else:
        raise ValueError(f"direction must be 'vertical' or 'lateral', got {direction!r}")
    with np.errstate(divide="ignore"):
        out = np.where(f < 0.5, 0.0, np.where(f <= f1, c1 * f**2, np.where(f <= f2, c2 / np.maximum(f, 1e-300) ** 2, 1.0)))
    return out


def sperling_index(amplitudes_m_s2, f_hz, direction: str) -> float:
    """W of harmonics of acceleration amplitudes (m/s^2) at frequencies f (Hz)."""
    a_cm = 100.0 * np.abs(np.asarray(amplitudes_m_s2, float))
    f = np.asarray(f_hz, float)
    ok = (f > 0) & (a_cm > 0)
    if not ok.any():
        return 0.0
    w10 = 0.896**10 * a_cm[ok] ** 3 * sperling_weighting(f[ok], direction) / f[ok]
    return float(np.sum(w10) ** 0.1)


def _fft():
    """scipy.fft: the same pocketfft transforms as numpy.fft (the same numbers to the bit with
    numpy 2), but it keeps the plans; a crossing's records are of a length with a large prime
    factor (20 674 steps = 2 · 10 337), whose Bluestein plan numpy makes again at every call."""
    from scipy import fft

    return fft


def sperling_from_history(accel_m_s2, dt_s: float, direction: str, band_hz=(0.5, 40.0)) -> float:
    """Sperling index of an acceleration record (uniform step ``dt_s``)."""
    return sperling_from_histories([accel_m_s2], dt_s, [direction], band_hz)[0]


def sperling_from_histories(records: list, dt_s: float, directions: list, band_hz=(0.5, 40.0)) -> list[float]:
    """:func:`sperling_from_history` of each record (``directions[i]`` that of ``records[i]``).

    The records of one length (after dropping their non-finite values) are transformed in one
    2-D call, and only the DFT lines in the band are formed (:func:`rfft_lines`, which takes
    records of a like size two to a complex transform: each record's lines are its own to
    round-off, not to the bit, of what it would get alone)."""
    finite = [_centred(a) for a in records]
    out = [float("nan")] * len(records)
    for n, rows in _by_length(finite).items():
        f = np.fft.rfftfreq(n, dt_s)
        lines = np.flatnonzero((f >= band_hz[0]) & (f <= band_hz[1]))
        spectra = rfft_lines(np.stack([finite[i] for i in rows]), lines)
        for i, x in zip(rows, spectra):
            out[i] = _sperling_of_lines(x, n, lines, f[lines], directions[i])
    return out


#: the largest ratio of two records' peaks that share one complex transform (rfft_lines): the smaller's lines
#: then carry round-off of the larger's size, at most ~1e-13 of its own largest line
PAIR_SCALE_RATIO = 100.0


def rfft_lines(x: np.ndarray, lines: np.ndarray) -> np.ndarray:
    """``rfft(x, axis=-1)[..., lines]`` (lines ascending, within 0..n/2), to round-off.

    A crossing's record length often has a large prime factor (20 675 = 5² · 827, 20 674 =
    2 · 10 337), for which pocketfft's real transform runs a generic radix or Bluestein at the
    full length.  Sperling needs only the lines of its band (~8 % of them at 1 kHz): for such a
    length they are formed as chirp-z transforms (Bluestein restricted to the lines wanted: a
    convolution of length n + M − 1 by FFT), their chirps from phases reduced exactly in
    integers so the lines stay the plain transform's to round-off (a test holds them to 1e-12
    of the largest).  Two real records of a like size (peaks within PAIR_SCALE_RATIO) go into
    one complex record a + i b, whose lines ±k give both (A_k = (Z_k + conj Z_−k) / 2, B_k =
    (Z_k − conj Z_−k) / 2i): one transform over −k_max .. k_max for two records, 0.55× the time
    of one over the band each for 16 records of 20 675 values."""
    x = np.asarray(x, float)
    n = x.shape[-1]
    lines = np.asarray(lines, dtype=np.int64)
    fft = _fft()
    if lines.size == 0 or fft.next_fast_len(n, real=True) == n or 4 * lines.size > n:
        return fft.rfft(x, axis=-1)[..., lines]
    rows = x.reshape(-1, n)
    out = np.empty((rows.shape[0], lines.size), complex)
    pairs, alone = _pair_rows(rows)
    if pairs.size:
        k1 = int(lines[-1])
        z = _chirp_z(rows[pairs[:, 0]], -k1, 2 * k1 + 1, imag=rows[pairs[:, 1]])
        plus, minus = z[:, lines + k1], np.conj(z[:, k1 - lines])
        out[pairs[:, 0]] = 0.5 * (plus + minus)
        out[pairs[:, 1]] = -0.5j * (plus - minus)
    if alone.size:
        k0 = int(lines[0])
        out[alone] = _chirp_z(rows[alone], k0, int(lines[-1]) - k0 + 1)[:, lines - k0]
    return out.reshape(*x.shape[:-1], lines.size)


def _pair_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(pairs (p, 2), alone): the rows two by two in the order of their peaks where a pair's peaks are within
    PAIR_SCALE_RATIO (an all-zero row pairs with none but another, so its lines stay exactly zero), the rest alone."""
    peak = np.maximum(rows.max(axis=1), -rows.min(axis=1)) if rows.shape[1] else np.zeros(rows.shape[0])
    order = np.argsort(peak, kind="stable")
    pairs, alone, i = [], [], 0
    while i < order.size:
        a = order[i]
        if i + 1 < order.size and peak[order[i + 1]] <= PAIR_SCALE_RATIO * peak[a]:
            pairs.append((a, order[i + 1]))
            i += 2
        else:
            alone.append(a)
            i += 1
    return np.array(pairs, dtype=np.int64).reshape(-1, 2), np.array(alone, dtype=np.int64)


def _chirp_z(x: np.ndarray, k0: int, m: int, imag: np.ndarray | None = None) -> np.ndarray:
    """Lines k0 .. k0 + m − 1 (k0 may be negative: the lines n + k) of the DFT of each row of x (real or complex;
    ``imag``: rows of the imaginary parts, x then the real ones)."""
    n = x.shape[-1]
    fft = _fft()
    pre, kernel_hat, post = _band_chirps(n, k0, m)
    # the premultiplied rows straight into the zero-padded buffer the transform takes in place (fft's n= would
    # copy them into one of its own)
    y = np.zeros((*x.shape[:-1], kernel_hat.size), complex)
    if imag is None:
        np.multiply(x, pre, out=y[..., :n])
    else:
        y.real[..., :n], y.imag[..., :n] = x, imag
        y[..., :n] *= pre
    y = fft.fft(y, axis=-1, overwrite_x=True)
    y *= kernel_hat
    y = fft.ifft(y, axis=-1, overwrite_x=True)
    return y[..., n - 1:n - 1 + m] * post


@functools.lru_cache(maxsize=8)
def _band_chirps(n: int, k0: int, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The chirp-z factors of lines k0 .. k0 + m − 1 (k0 may be negative) of an n-point DFT: ``X_k = W^{k²/2} Σ_j
    (x_j W^{j²/2}) W^{-(k-j)²/2}``, W = e^{-2πi/n} (jk = (j² + k² − (k − j)²) / 2); the same
    for every record of this length and band (a campaign's crossings), so kept."""
    fft = _fft()

    def chirp(s):  # W^{s²/2} = exp(-iπ s²/n), s² reduced mod 2n in integers (exact)
        s = np.asarray(s, dtype=np.int64)
        return np.exp(-1j * np.pi * ((s * s) % (2 * n)) / n)

    length = fft.next_fast_len(n + m - 1)
    lags = np.arange(k0 - n + 1, k0 + m)  # k − j over the band and the record
    kernel = np.zeros(length, complex)
    kernel[:lags.size] = np.conj(chirp(lags))
    out = chirp(np.arange(n)), fft.fft(kernel), chirp(k0 + np.arange(m))
    for a in out:
        a.setflags(write=False)
    return out


def _centred(accel_m_s2) -> np.ndarray:
    """A record's finite values, its mean removed (the DFT of Sperling's index has no mean line)."""
    a = np.asarray(accel_m_s2, float)
    a = a[np.isfinite(a)]
    return a - a.mean() if a.size else a


def _by_length(records: list) -> dict[int, list[int]]:
    """The indices of the records of each length, for those long enough for an index (4 values)."""
    groups: dict[int, list[int]] = {}
    for i, a in enumerate(records):
        if a.size >= 4:
            groups.setdefault(a.size, []).append(i)
    return groups


def _sperling_of_lines(x: np.ndarray, n: int, lines: np.ndarray, f: np.ndarray, direction: str) -> float:
    """W of a record of n values from its DFT lines ``x`` (at indices ``lines``, frequencies ``f``)."""
    amp = 2.0 * np.abs(x) / n
    if n % 2 == 0:
        amp[lines == n // 2] *= 0.5  # the Nyquist line is not doubled
    return sperling_index(amp, f, direction)


# ----------------------------------------------------------------------------- deck acceleration
def distinct_vertical_frequencies(modes: list[dict], rel_tol: float = 1e-6) -> list[float]:
    fs = sorted(m["frequency_hz"] for m in modes if m.get("kind") == "vertical")
    out: list[float] = []
    for f in fs:
        if not out or abs(f - out[-1]) > rel_tol * max(abs(f), 1e-12):
            out.append(f)
    return out


def deck_cutoff_hz(modes: list[dict]) -> tuple[float, float, float]:
    """(f_cut, f1, f3): EN 1990 A2.4.4.2.1(4)P cut-off ``max(30 Hz, 1.5 f1, f3)``.

    With fewer than three distinct vertical frequencies in the model, f3 is the
    highest one there is (the model holds nothing above it)."""
    fs = distinct_vertical_frequencies(modes)
    if not fs:
        return 30.0, float("nan"), float("nan")
    f1 = fs[0]
    f3 = fs[2] if len(fs) >= 3 else fs[-1]
    return max(30.0, 1.5 * f1, f3), f1, f3


def lowpass_fft(x, dt_s: float, f_cut_hz: float, axis: int = 0) -> np.ndarray:
    """Ideal (brick-wall) zero-phase low-pass: keeps the Fourier components up to
    ``f_cut_hz``; the record is zero-padded to at least twice its length so the
    ends do not wrap onto each other, to a length of small prime factors: a
    crossing's record length often has a large one (20 674 = 2 · 10 337), whose
    Bluestein transform of exactly 2n costs ten times the padded one."""
    x = np.asarray(x, float)
    n = x.shape[axis]
    if n == 0:
        return x.copy()
    fft = _fft()
    m = fft.next_fast_len(2 * n, real=True)
    X = fft.rfft(x, n=m, axis=axis)
    f = np.fft.rfftfreq(m, dt_s)
    shape = [1] * x.ndim
    shape[axis] = f.size
    X *= (f <= f_cut_hz).reshape(shape)  # in place: the same product as X * mask, without a second spectrum
    y = fft.irfft(X, n=m, axis=axis)
    return y[(slice(None),) * (axis % x.ndim) + (slice(0, n),)]  # the record's own span (a view, no copy)


# ----------------------------------------------------------------------------- per crossing
def _nanmax(values) -> float:
    v = np.asarray([np.nan if x is None else x for x in values], float)
    return float(np.nanmax(v)) if np.isfinite(v).any() else float("nan")


def _car_sperling(veh: list, full: dict, dt_s: float, band_hz) -> list[tuple[float, float]]:
    """(vertical, lateral) Sperling index of each car (NaN where it has no car body), all records at once."""
    records, directions, where = [], [], []
    for c, v in enumerate(veh):
        for k, direction in enumerate(("vertical", "lateral")):
            if v[f"max_abs_carbody_{direction}_accel_m_s2"] is not None:
                records.append(full[f"carbody_{direction}_accel_m_s2"][:, c])
                directions.append(direction)
                where.append((c, k))
    out = [[float("nan"), float("nan")] for _ in veh]
    for (c, k), w in zip(where, sperling_from_histories(records, dt_s, directions, band_hz)):
        out[c][k] = w
    return [tuple(w) for w in out]


def crossing_indices(summary: dict, meta, full: dict, dt_s: float, band_hz=(0.5, 40.0)) -> dict:
    """Index columns of one crossing.

    ``full``: time histories at every step, ``station_vertical_accel_m_s2``
    [t, station], ``carbody_vertical_accel_m_s2`` and ``carbody_lateral_accel_m_s2``
    [t, car]; ``meta``: the run's :class:`vbi_core.sinks.RunMeta`."""
    row: dict = {}
    modes = summary["bridge"]["modes"]
    f_cut, f1, f3 = deck_cutoff_hz(modes)
    row["bridge.f1_vertical_hz"] = f1
    row["bridge.f3_vertical_hz"] = f3
    row["indices.deck_accel_cutoff_hz"] = f_cut
    nyq = 0.5 / dt_s
    acc = full["station_vertical_accel_m_s2"]
    if acc.size and f_cut < nyq:
        filt = np.abs(lowpass_fft(acc, dt_s, f_cut, axis=0)).max(axis=0)
    else:
        filt = np.abs(acc).max(axis=0) if acc.size else np.zeros(0)  # the model has nothing above Nyquist
    for i, st in enumerate(summary["bridge"]["stations"]):
        row[f"bridge.{st['name']}.max_abs_vertical_accel_filtered_m_s2"] = float(filt[i])
    row["indices.max_deck_vertical_accel_m_s2"] = float(filt.max()) if filt.size else float("nan")
    row["indices.max_deck_vertical_accel_unfiltered_m_s2"] = _nanmax(
        [st["max_abs_vertical_accel_m_s2"] for st in summary["bridge"]["stations"]])

    veh = summary["vehicles"]
    p0_axle = np.nansum(meta.static_wheel_load_N, axis=2)  # (cars, wheelsets)
    p0_axle = np.where(meta.wheelset_valid, p0_axle, np.nan)
    ratios, limits_n, sv, sl = [], [], [], []
    sperling = _car_sperling(veh, full, dt_s, band_hz)
    for c, v in enumerate(veh):
        name = v["name"]
        h = v["max_abs_axle_lateral_force_N"]
        p0 = float(np.nanmin(p0_axle[c])) if np.isfinite(p0_axle[c]).any() else float("nan")
        lim = 10e3 + p0 / 3.0
        row[f"vehicles.{name}.prudhomme_limit_N"] = lim if h is not None else float("nan")
        r = h / lim if h is not None and np.isfinite(lim) and lim > 0 else float("nan")
        row[f"vehicles.{name}.axle_lateral_force_ratio"] = r
        ratios.append(r)
        limits_n.append(lim if h is not None else float("nan"))
        wv, wl = sperling[c]
        row[f"vehicles.{name}.sperling_vertical"] = wv
        row[f"vehicles.{name}.sperling_lateral"] = wl
        sv.append(wv)
        sl.append(wl)
    row["indices.max_derailment_coefficient"] = _nanmax([v["max_derailment_coefficient"] for v in veh])
    row["indices.max_wheel_unloading_ratio"] = _nanmax([v["max_wheel_unloading_ratio"] for v in veh])
    row["indices.max_axle_lateral_force_N"] = _nanmax([v["max_abs_axle_lateral_force_N"] for v in veh])
    row["indices.min_prudhomme_limit_N"] = float(np.nanmin(limits_n)) if np.isfinite(limits_n).any() else float("nan")
    row["indices.max_axle_lateral_force_ratio"] = _nanmax(ratios)
    bv = _nanmax([v["max_abs_carbody_vertical_accel_m_s2"] for v in veh])
    row["indices.max_carbody_vertical_accel_m_s2"] = bv
    row["indices.max_carbody_lateral_accel_m_s2"] = _nanmax([v["max_abs_carbody_lateral_accel_m_s2"] for v in veh])
    row["indices.comfort_level"] = comfort_level(bv) or ""
    row["indices.max_sperling_vertical"] = _nanmax(sv)
    row["indices.max_sperling_lateral"] = _nanmax(sl)
    row["indices.sperling_vertical_grade"] = sperling_grade(row["indices.max_sperling_vertical"]) or ""
    row["indices.sperling_lateral_grade"] = sperling_grade(row["indices.max_sperling_lateral"]) or ""
    deck = full.get("deck")  # from AssessmentSink: twist and deflection peaks at every step
    nan = float("nan")
    row["indices.max_deck_twist_mm_3m"] = deck["twist_mm"] if deck else nan
    row["indices.deck_twist_limit_mm_3m"] = deck["twist_limit_mm"] if deck else nan
    row["indices.deck_twist_ratio"] = deck["twist_mm"] / deck["twist_limit_mm"] if deck else nan
    row["indices.max_deck_deflection_m"] = deck["deflection_m"] if deck else nan
    row["indices.deck_deflection_ratio"] = deck["deflection_ratio"] if deck else nan
    return row


def exceedance_flags(row: dict, limits) -> dict:
    """``exceeds.<limit>``: True / False, or None where the index is missing."""
    out = {}
    for lim in limits:
        v = row.get(lim.column)
        if v is None or isinstance(v, str) or not math.isfinite(float(v)):
            out[f"exceeds.{lim.name}"] = None
        else:
            out[f"exceeds.{lim.name}"] = bool(float(v) > lim.value)
    return out


# ----------------------------------------------------------------------------- deck twist and deflection
TWIST_BASE_M = 3.0  # EN 1990 A2.4.4.2.2: twist measured over a length of 3 m
TWIST_GAUGE_M = 1.435  # s, the track gauge of Figure A2.1 (standard gauge)
GRID_STEP_M = 1.0  # spacing of the deck points where twist and deflection are taken
DEFLECTION_SPAN_RATIO = 600.0  # EN 1990 A2.4.4.2.3(1): L/600
#: EN 1990 A2.4.4.2.2(2)P Table A2.7 recommended values: (speed up to, km/h; t, mm/3 m)
TWIST_LIMITS_MM = ((120.0, 4.5), (200.0, 3.0), (math.inf, 1.5))


def twist_limit_mm(speed_km_h: float) -> float:
    """EN 1990 A2.4.4.2.2(2)P Table A2.7: t1 4.5 mm/3 m (V <= 120 km/h), t2 3.0
    (120 < V <= 200), t3 1.5 (V > 200)."""
    for v_max, t in TWIST_LIMITS_MM:
        if speed_km_h <= v_max:
            return t
    return TWIST_LIMITS_MM[-1][1]


def span_table(bridge) -> list[tuple[float, float]]:
    """The spans (start, end) of a bridge, from its supports (one span if none are given)."""
    ends = sorted(float(e) for e in bridge.span_ends_m) if len(bridge.span_ends_m) >= 2 else [bridge.start_m, bridge.end_m]
    return [(a, b) for a, b in zip(ends[:-1], ends[1:]) if b > a]


#: values per chunk of the deck peaks (:class:`~vbi_core.peak_bounds.GroupPeaks` bounds and, where it
#: must, evaluates each chunk): the chunks of the former every-step loop, sized so that its result stayed
#: in the L2 cache.  Kept, since the peaks depend on the chunking in the last bit (8 to 32 rows of the
#: paper-2014 deck grid give the same peaks; 64 do not) and do not depend on the machine's thread settings
_RESULT_IN_CACHE = 11_000


def _peak_rows(shapes: np.ndarray) -> int:
    """Rows per product of the deck peaks (the chunks GroupPeaks bounds and evaluates)."""
    return max(1, _RESULT_IN_CACHE // max(1, shapes.shape[1]))


def _cols_or_all(cols: np.ndarray, n_modes: int) -> np.ndarray | None:
    """The modes a deck grid reads (its shapes' rows), or None where it reads all, in order."""
    return None if np.array_equal(cols, np.arange(n_modes)) else cols


def _deck_grid(br) -> dict:
    """The deflection grid (1 m, on the spans) and the twist grid of a bridge, with the
    vertical mode shapes and the 3 m twist of the torsion shapes there (modes, points)."""
    spans = span_table(br)
    x0, x1 = br.start_m, br.end_m
    xs = np.arange(x0, x1 + 1e-9, GRID_STEP_M)
    xs = xs[[any(a - 1e-9 <= x <= b + 1e-9 for a, b in spans) for x in xs]]
    span_of = np.array([next(i for i, (a, b) in enumerate(spans) if a - 1e-9 <= x <= b + 1e-9) for x in xs],
                       dtype=int)
    v_cols = np.flatnonzero(np.abs(br.vertical).max(axis=0) > 0) if br.n_modes else np.zeros(0, int)
    V = np.array([np.interp(xs, br.x_m, br.vertical[:, n]) for n in v_cols]).reshape(len(v_cols), xs.size)
    t_cols = np.flatnonzero(np.abs(br.torsion).max(axis=0) > 0) if br.n_modes else np.zeros(0, int)
    xt = np.arange(x0 - TWIST_BASE_M, x1 + 1e-9, GRID_STEP_M)
    th = [np.interp(xt + TWIST_BASE_M, br.x_m, br.torsion[:, n], left=0.0, right=0.0)
          - np.interp(xt, br.x_m, br.torsion[:, n], left=0.0, right=0.0) for n in t_cols]
    T = TWIST_GAUGE_M * np.array(th).reshape(len(t_cols), xt.size)
    return {"spans": spans, "x_defl": xs, "span_of": span_of, "v_cols": v_cols, "V": V, "x_twist": xt,
            "t_cols": t_cols, "T": T}


def _extreme_positions(wp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(leading, last): per row of (steps × wheelsets) positions the largest and smallest finite one, NaN where
    none is finite."""
    finite = np.isfinite(wp)
    if finite.all():  # the usual block (padded wheelsets are NaN): plain reductions, a third of the time
        return wp.max(axis=1), wp.min(axis=1)
    with np.errstate(all="ignore"):
        ok = finite.any(axis=1)
        lead = np.where(ok, np.nanmax(np.where(finite, wp, -np.inf), axis=1), np.nan)
        last = np.where(ok, np.nanmin(np.where(finite, wp, np.inf), axis=1), np.nan)
    return lead, last


class AssessmentSink(Sink):
    """Sees every time step: keeps the deck and car-body accelerations the
    filtered deck acceleration and Sperling need, and the running peaks of deck
    twist, deck deflection (1 m grid, every step), speed and the times the
    leading and last axles enter and leave the bridge."""

    #: the only Sample fields it reads (none of the wheel forces): a recorder may compute just these at full rate
    FIELDS = ("time_s", "speed_m_s", "modal_displacement", "wheelset_position_m", *INDEX_FIELDS)

    def __init__(self, band_hz=(0.5, 40.0)):
        self.band_hz = tuple(band_hz)

    def open(self, meta: RunMeta) -> None:
        super().open(meta)
        self.rows = {k: [] for k in INDEX_FIELDS}
        grid = per_object("deck_grid", meta.bridge, _deck_grid)
        self.spans = grid["spans"]
        self.x_defl, self.span_of, self.v_cols, self.V = grid["x_defl"], grid["span_of"], grid["v_cols"], grid["V"]
        self.x_twist, self.t_cols, self.T = grid["x_twist"], grid["t_cols"], grid["T"]
        # deflection peaks per span, twist over the whole grid: the groups whose maxima deck() reports
        n_modes = meta.bridge.n_modes
        self._w_peaks = GroupPeaks(self.V, self.span_of, _peak_rows(self.V), _cols_or_all(self.v_cols, n_modes))
        self._twist_peaks = GroupPeaks(self.T, np.zeros(self.x_twist.size, int), _peak_rows(self.T),
                                       _cols_or_all(self.t_cols, n_modes))
        self.v_max = 0.0
        self._indices = None  # crossing_indices of the finished run (see indices())
        self._arrays = None  # arrays() of the finished run
        self.times = {"leading_axle_enters_s": None, "leading_axle_leaves_s": None,
                      "last_axle_enters_s": None, "last_axle_leaves_s": None}
        self._peers = None  # LockstepPeers, where this sink is one sample of a lockstep batch

    def write_block(self, b: SampleBlock) -> None:
        self._indices = self._arrays = None
        d = b.data
        for k in INDEX_FIELDS:
            self.rows[k].append(np.array(d[k], copy=True))
        self.v_max = max(self.v_max, float(np.max(d["speed_m_s"])))
        if self._peers is not None:
            self._peers.take(self, d, len(b))
            return
        self._deck_peaks(d["modal_displacement"])
        if any(v is None for v in self.times.values()):  # once the train has left, the positions are not read
            self._axle_times(d, len(b))

    def _axle_times(self, d, n: int) -> None:
        """The first times the leading and last axles reach the bridge's ends, where not yet known."""
        lead, last = _extreme_positions(d["wheelset_position_m"].reshape(n, -1))
        br = self.meta.bridge
        t = d["time_s"]
        for key, pos, edge in (("leading_axle_enters_s", lead, br.start_m), ("leading_axle_leaves_s", lead, br.end_m),
                               ("last_axle_enters_s", last, br.start_m), ("last_axle_leaves_s", last, br.end_m)):
            if self.times[key] is None:
                hit = np.flatnonzero(pos >= edge) if key.endswith("enters_s") else np.flatnonzero(pos > edge)
                if hit.size:
                    self.times[key] = float(t[hit[0]])

    def write(self, sample) -> None:
        self.write_block(SampleBlock({k: np.asarray(getattr(sample, k))[None] for k in self.FIELDS}))

    def _deck_peaks(self, q: np.ndarray) -> None:
        _fold_deck_peaks([(self, q)])

    @property
    def w_abs(self) -> np.ndarray:
        """|deflection| peak per deflection grid point; exact at each span's maximum (see GroupPeaks)."""
        if self._peers is not None:
            self._peers.flush()
        return self._w_peaks.finish()

    @property
    def twist_abs(self) -> np.ndarray:
        """|twist| peak per twist grid point; exact at the maximum (see GroupPeaks)."""
        if self._peers is not None:
            self._peers.flush()
        return self._twist_peaks.finish()

    def deck(self) -> dict:
        """Twist and deflection peaks: where, how much and the limits."""
        out = {"speed_max_km_h": 3.6 * self.v_max, "twist_limit_mm": twist_limit_mm(3.6 * self.v_max)}
        if self.twist_abs.size:
            i = int(np.argmax(self.twist_abs))
            out.update(twist_mm=float(self.twist_abs[i] * 1e3), twist_x_m=float(self.x_twist[i]))
        else:
            out.update(twist_mm=0.0, twist_x_m=None)
        ratios = []
        for s, (a, b) in enumerate(self.spans):
            w = self.w_abs[self.span_of == s]
            ratios.append((float(w.max()) if w.size else 0.0) / ((b - a) / DEFLECTION_SPAN_RATIO))
        if ratios:
            s = int(np.argmax(ratios))
            a, b = self.spans[s]
            w = self.w_abs[self.span_of == s]
            out.update(deflection_ratio=float(ratios[s]), deflection_m=float(w.max()) if w.size else 0.0,
                       deflection_limit_m=(b - a) / DEFLECTION_SPAN_RATIO, deflection_span=s + 1,
                       deflection_span_m=b - a)
        else:
            out.update(deflection_ratio=float("nan"), deflection_m=float("nan"), deflection_limit_m=float("nan"),
                       deflection_span=None, deflection_span_m=None)
        return out

    def arrays(self) -> dict:
        """The full-rate records (``INDEX_FIELDS``, time along axis 0) and ``"deck"``: :meth:`deck`.
        Concatenated once after the last block (the indices and the assessment both read them): a
        new dict each call, the same arrays, which the caller must not write to."""
        if self._arrays is None:
            out = {k: np.concatenate(v) if v else np.zeros((0, 0)) for k, v in self.rows.items()}
            out["deck"] = self.deck()
            self._arrays = out
        return dict(self._arrays)

    def indices(self, summary: dict) -> dict:
        """:func:`crossing_indices` of the finished run (its dt, this sink's Sperling band),
        computed once: the summary's assessment and a campaign row both take them, and
        they cost an FFT of every full-rate record."""
        if self._indices is None:
            self._indices = crossing_indices(summary, self.meta, self.arrays(), self.meta.dt_s, self.band_hz)
        return self._indices

    def assessment(self, summary: dict) -> dict:
        """The ``assessment`` block of ``summary.json`` (see :func:`assess`)."""
        return assess(summary, self.meta, self.arrays(), self.meta.dt_s, self.band_hz, self.times,
                      indices=self.indices(summary))


class LockstepPeers:
    """The assessment sinks of the samples of one lockstep batch (vbi_core.lockstep), which share
    every wheel position, hence the axle times, and the bridge, hence the deck grids.  The axle
    times are found once for all, from the first block of each span of time that any sink takes,
    and the deck peaks' bounds of a round of blocks (one per sample, the same rows) are formed for
    all samples at once, as one product per grid where each sink's would be a product of a few
    rows of its own.  Each sink's peaks stay its own and exact: GroupPeaks' group peaks do not
    depend on the order in which chunks are bounded or evaluated, nor on the bounds' last bits."""

    def __init__(self, sinks: list):
        self.sinks = list(sinks)
        self.times = self.sinks[0].times
        for s in self.sinks:
            s.times = self.times  # one dict: the same positions give the same times
            s._peers = self
        self._times_until = -math.inf
        self._round: list = []  # (sink, modal displacement) of the round of blocks being gathered

    @staticmethod
    def link(sinks: list) -> "LockstepPeers | None":
        """Peers for ``sinks`` (opened, one per sample), or None where they do not share one bridge."""
        sinks = [s for s in sinks if s is not None]
        if len(sinks) < 2 or any(s.meta.bridge is not sinks[0].meta.bridge or s.V is not sinks[0].V
                                 or s.T is not sinks[0].T for s in sinks):
            return None
        return LockstepPeers(sinks)

    def take(self, sink: "AssessmentSink", d, n: int) -> None:
        """A sink's block: its deck peaks into the round (a sink's second block starts the next one),
        the axle times from the first block of its span of time."""
        if any(s is sink for s, _ in self._round):
            self.flush()
        self._round.append((sink, d["modal_displacement"]))
        if len(self._round) == len(self.sinks):
            self.flush()
        t = d["time_s"]
        if n and t[-1] > self._times_until and any(v is None for v in self.times.values()):
            self._times_until = float(t[-1])
            sink._axle_times(d, n)

    def flush(self) -> None:
        """Bound and fold the round gathered so far."""
        rnd, self._round = self._round, []
        by_rows: dict[int, list] = {}
        for sink, q in rnd:
            by_rows.setdefault(q.shape[0], []).append((sink, q))
        for group in by_rows.values():
            _fold_deck_peaks(group)


def _fold_deck_peaks(group: list) -> None:
    """The deck peaks of blocks of the same rows, one per sink of one deck grid ((sink, modal displacement)
    pairs: a sink alone, or a lockstep batch's round): both grids' GroupPeaks, the chunks' per-mode ranges of
    every mode formed once for both where they cut the same chunks (each grid reads its own modes' columns of
    them: the vertical modes for the deflection, the torsional ones for the twist)."""
    lead = group[0][0]
    grids = []
    if lead.v_cols.size and lead.x_defl.size:
        grids.append([s._w_peaks for s, _ in group])
    if lead.t_cols.size:
        grids.append([s._twist_peaks for s, _ in group])
    ranges: dict[int, tuple] = {}
    for peaks in grids:
        rows = peaks[0].rows
        if rows not in ranges:  # each block's own (stacking the blocks would copy them)
            each = [chunk_ranges(q, rows) for _, q in group]
            ranges[rows] = (each[0][0], np.stack([r[1] for r in each]), np.stack([r[2] for r in each]))
        _fold_grid(peaks[0], [(p, q) for p, (_, q) in zip(peaks, group)], ranges[rows])


def _fold_grid(first: GroupPeaks, members: list, ranges) -> None:
    """GroupPeaks.add of each member's block (the same rows), the chunks' bounds formed for all members at
    once from ``ranges``: the members' blocks' chunk_ranges of every mode, stacked."""
    starts, hi, lo = ranges
    if first.cols is not None:
        hi, lo = hi[..., first.cols], lo[..., first.cols]
    # a block with non-finite values is evaluated whole by GroupPeaks.add: no bounds for it
    ok = np.flatnonzero(np.isfinite(hi).all(axis=(1, 2)) & np.isfinite(lo).all(axis=(1, 2)))
    n_c, k = hi.shape[1:]
    if ok.size:
        upper, lower = first._bounds(hi[ok].reshape(-1, k), lo[ok].reshape(-1, k))
        upper, lower = upper.reshape(ok.size, n_c, -1), lower.reshape(ok.size, n_c, -1)
    row_of = {int(i): r for r, i in enumerate(ok)}
    for i, (peaks, m_q) in enumerate(members):
        r = row_of.get(i)
        peaks.add(m_q, (starts, hi[i], lo[i]), bounds=None if r is None else (upper[r], lower[r]))


def assessment_sink(full_rate: list) -> AssessmentSink:
    """The :class:`AssessmentSink` among ``full_rate`` (a caller's, with its own
    Sperling band), or a new one appended to it."""
    for s in full_rate:
        if isinstance(s, AssessmentSink):
            return s
    s = AssessmentSink()
    full_rate.append(s)
    return s


def _val(x):
    return None if x is None or isinstance(x, str) or not math.isfinite(float(x)) else float(x)


def assess(summary: dict, meta, full: dict, dt_s: float, band_hz=(0.5, 40.0), times: dict | None = None,
           indices: dict | None = None) -> dict:
    """Every limit of :data:`LIMITS` checked against one run.

    ``checks[name]``: ``quantity``, ``value`` and ``limit`` (in ``unit``),
    ``clause`` (the code and clause), ``utilisation`` = value / limit, ``pass``
    (value <= limit) and ``where`` (station, car, span or position); value,
    utilisation and pass are null where the index does not apply (e.g. no
    car body).  Deck twist and deflection are given in mm/3 m and m against
    their limit for this run (the campaign column is their ratio).  ``indices``: what
    :func:`crossing_indices` gives for these arguments, where the caller has it already."""
    row = indices if indices is not None else crossing_indices(summary, meta, full, dt_s, band_hz)
    deck = full.get("deck") or {}
    stations = summary["bridge"]["stations"]
    cars = summary["vehicles"]

    def arg(values, names):
        v = np.array([np.nan if x is None else x for x in values], float)
        return names[int(np.nanargmax(v))] if np.isfinite(v).any() else None

    filt = [row.get(f"bridge.{st['name']}.max_abs_vertical_accel_filtered_m_s2") for st in stations]
    where = {
        "indices.max_deck_vertical_accel_m_s2": arg(filt, [st["name"] for st in stations]),
        "indices.max_derailment_coefficient": arg([v["max_derailment_coefficient"] for v in cars], [v["name"] for v in cars]),
        "indices.max_wheel_unloading_ratio": arg([v["max_wheel_unloading_ratio"] for v in cars], [v["name"] for v in cars]),
        "indices.max_axle_lateral_force_ratio": arg([row.get(f"vehicles.{v['name']}.axle_lateral_force_ratio") for v in cars],
                                                    [v["name"] for v in cars]),
        "indices.max_carbody_vertical_accel_m_s2": arg([v["max_abs_carbody_vertical_accel_m_s2"] for v in cars],
                                                       [v["name"] for v in cars]),
        "indices.max_sperling_vertical": arg([row.get(f"vehicles.{v['name']}.sperling_vertical") for v in cars],
                                             [v["name"] for v in cars]),
        "indices.max_sperling_lateral": arg([row.get(f"vehicles.{v['name']}.sperling_lateral") for v in cars],
                                            [v["name"] for v in cars]),
    }
    checks = {}
    for lim in LIMITS:
        value, limit, unit = _val(row.get(lim.column)), lim.value, lim.unit
        w = where.get(lim.column)
        if lim.name == "deck_twist" and deck:
            value, limit, unit = _val(deck.get("twist_mm")), deck["twist_limit_mm"], "mm/3m"
            w = None if deck.get("twist_x_m") is None else f"x = {deck['twist_x_m']:.1f} m"
        elif lim.name == "deck_deflection" and deck:
            value, limit, unit = _val(deck.get("deflection_m")), _val(deck.get("deflection_limit_m")), "m"
            w = None if deck.get("deflection_span") is None else f"span {deck['deflection_span']} ({deck['deflection_span_m']:g} m)"
        util = None if value is None or not limit else value / limit
        checks[lim.name] = {"quantity": lim.description, "value": value, "limit": limit, "unit": unit,
                            "clause": lim.source, "utilisation": util, "pass": None if value is None else bool(value <= limit),
                            "where": w, "column": lim.column}
    applied = {k: c for k, c in checks.items() if c["utilisation"] is not None}
    governing = max(applied, key=lambda k: applied[k]["utilisation"]) if applied else None
    out = {
        "checks": checks,
        "governing": governing,
        "max_utilisation": applied[governing]["utilisation"] if governing else None,
        "all_pass": all(c["pass"] for c in applied.values()) if applied else None,
        "comfort_level": row.get("indices.comfort_level") or None,
        "sperling_vertical_grade": row.get("indices.sperling_vertical_grade") or None,
        "sperling_lateral_grade": row.get("indices.sperling_lateral_grade") or None,
        "deck_accel_cutoff_hz": _val(row.get("indices.deck_accel_cutoff_hz")),
        "f1_vertical_hz": _val(row.get("bridge.f1_vertical_hz")),
        "f3_vertical_hz": _val(row.get("bridge.f3_vertical_hz")),
        "max_deck_vertical_accel_unfiltered_m_s2": _val(row.get("indices.max_deck_vertical_accel_unfiltered_m_s2")),
        "speed_max_km_h": _val(deck.get("speed_max_km_h")),
        "sperling_band_hz": list(band_hz),
        "bridge_crossing": dict(times or {}),
        "notes": "peaks over every time step; deck acceleration low-passed at max(30 Hz, 1.5 f1, f3); "
                 "deflection L/600 applied to the simulated train (the clause's load is LM71)",
    }
    return out
