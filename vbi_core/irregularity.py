"""Rail irregularities: spectra, random samples, measured profiles and streamed input.

Conventions (docs/CONVENTIONS.md): SI units; three components,

- ``vertical``    vertical profile of the track centre line, m, positive up;
- ``lateral``     alignment of the track centre line, m, positive to the left;
- ``cross_level`` height of the left rail above the right rail, m
                  (left rail at ``y = +a``, contact spacing ``2a = 1.5 m``).

Every irregularity object answers ``at(x_m) -> (n, 9)`` with the columns of
``TABLE_COLUMNS``::

    [vert, lat, cross,                       m
     d_vert/dx, d_lat/dx, d_cross/dx,        dimensionless
     d2_vert/dx2, d2_lat/dx2, d2_cross/dx2]  1/m

Time rates follow from the speed: ``dR/dt = V dR/dx`` (model.md, Eq. 12).

Spectra
-------
All spectra are one-sided PSDs ``S(Omega)`` in m^2/(rad/m) with ``Omega`` in
rad/m, so that the variance over a band is ``integral S dOmega``.

``FRA1`` ... ``FRA6`` (US Federal Railroad Administration track classes)::

    Sv = k Av Oc^2 / (O^2 (O^2 + Oc^2))
    Sa = k Aa Oc^2 / (O^2 (O^2 + Oc^2))
    Sc = 4 k Av Oc^2 / ((O^2 + Oc^2)(O^2 + Os^2))        [cm^2/(rad/m)]

with ``k = 0.25`` and ``Oc = 0.8245 rad/m``; the results are converted from
cm^2/(rad/m) to m^2/(rad/m) (factor 1e-4).  Source of the numbers: the
analytical fits of Hamid, Rasmussen, Baluja and Yang, *Analytical Descriptions
of Track Geometry Variations* (FRA report, 1983), in the metric form (cm, rad/m,
factor k = 0.25) that is reproduced in W. Zhai, *Vehicle-Track Coupled Dynamics*
and in the many vehicle-bridge papers that build on it (e.g. the paper this
project follows, Jin et al., EURODYN 2014, which uses class 6).  The table is
the one in docs/model.md.  The Av row is confirmed by several public sources
(it was found verbatim, with the same ``Oc = 0.8245``, in independent public
code).  The Aa and Os rows agree with the widely reproduced metric table as far
as we know it; the original FRA report was *not* at hand to check them against,
so treat them as "as widely published" rather than verified against Hamid et
al.  Note that class 6 has ``Aa == Av == 0.0339`` in that table; this is not a
transcription error here.  The FRA cross-level is a height difference between
the two rails (in the metric table, cm), so it is used as the height of the left
rail above the right rail without conversion (the sign of a PSD is immaterial).

``german-low`` / ``german-high`` (German high-speed track, low and high
disturbance; ORE/ERRI B176 and the DB spectra as widely published, e.g. in
Zhai, *Vehicle-Track Coupled Dynamics*, and in countless Chinese vehicle-track
papers)::

    Sv = Av Oc^2 / ((O^2 + Or^2)(O^2 + Oc^2))
    Sa = Aa Oc^2 / ((O^2 + Or^2)(O^2 + Oc^2))
    Sc(angle) = (Av / b^2) Oc^2 O^2 / ((O^2 + Or^2)(O^2 + Oc^2)(O^2 + Os^2))

with ``Oc = 0.8246``, ``Or = 0.0206``, ``Os = 0.438 rad/m``, ``b = 0.75 m`` and

    ===========  ============  ============
                 Av (m rad)    Aa (m rad)
    low          4.032e-7      2.119e-7
    high         10.80e-7      6.125e-7
    ===========  ============  ============

(the numbers were also found identically in independent public code).  The
published cross-level formula carries ``Av / b^2``: dimensionally it is the PSD
of the cross-level *angle* (rad^2/(rad/m)), i.e. of the height difference
divided by the contact spacing ``2b``.  We convert it to the height difference
of the left rail above the right one by multiplying by ``(2b)^2 = 1.5^2``, which
gives ``Sc = 4 Av Oc^2 O^2 / ((O^2+Or^2)(O^2+Oc^2)(O^2+Os^2))`` in m^2/(rad/m)
(``b`` cancels).  Check of the interpretation: at short wavelengths this tends
to ``4 Sv``, which is what two statistically independent rails give (the mean
of two rails has half, the difference twice the single-rail PSD) and is the
same ratio the FRA formulas have.

``TB3352`` (Chinese TB/T 3352-2014, high-speed ballastless track spectrum,
250-350 km/h): piecewise power laws ``S(f) = A / f^n`` with the spatial
frequency ``f = Omega / 2 pi`` in 1/m and ``S`` in mm^2/(1/m), defined for
``0.005 <= f <= 0.5`` 1/m (wavelengths 2-200 m).  Converted to
``S(Omega) = S(f) / (2 pi) * 1e-6`` m^2/(rad/m) (same variance per band).  The
coefficients (vertical profile "gaodi", alignment "guixiang", cross-level
"shuiping", a height difference in mm) were taken from the standard as
reproduced in two independent public implementations that agree digit for digit;
the segments join continuously at the breakpoints (checked in the tests), which
guards against transcription errors, but the standard itself was not at hand.
Outside 2-200 m the first / last power law is extrapolated; ``Spectrum.
valid_band_rad_m`` gives the band of validity.

Random samples
--------------
``sample_irregularity`` sums the spectral representation
``r(s) = sum_k sqrt(2 S(O_k) dO) cos(O_k s + phi_k)`` on the midpoint frequency
grid ``O_k = O_min + (k + 1/2) dO`` of the band ``[2 pi/lambda_max,
2 pi/lambda_min]``, with the derivatives summed analytically.  The sum is
evaluated exactly (up to round-off; it is not an approximation by an FFT
frequency grid) but fast, with Bluestein's chirp-z transform: on the uniform
frequency grid and the uniform position grid ``sum_k b_k exp(i dO dx k j)`` is a
convolution in ``k``, computed by FFT.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, field
from typing import Callable, Iterable, Sequence

import numpy as np

from .errors import VbiError

__all__ = [
    "IrregularityError",
    "COMPONENTS",
    "TABLE_COLUMNS",
    "CONTACT_SPACING_M",
    "SPECTRUM_NAMES",
    "Spectrum",
    "spectrum",
    "TrackIrregularity",
    "sample_irregularity",
    "read_measured_irregularity",
    "StreamingIrregularity",
]


class IrregularityError(VbiError):
    """A spectrum, sample request, measured irregularity file or stream is unusable."""


COMPONENTS: tuple[str, ...] = ("vertical", "lateral", "cross_level")

TABLE_COLUMNS: tuple[str, ...] = (
    "vertical_m",
    "lateral_m",
    "cross_level_m",
    "d_vertical_dx",
    "d_lateral_dx",
    "d_cross_level_dx",
    "d2_vertical_dx2_1_m",
    "d2_lateral_dx2_1_m",
    "d2_cross_level_dx2_1_m",
)

#: contact (tape circle) spacing 2a used to convert cross-level angles to heights
CONTACT_SPACING_M = 1.5

_COMPONENT_ALIASES = {
    "vertical": 0,
    "vert": 0,
    "profile": 0,
    "vertical_profile": 0,
    "longitudinal_level": 0,
    "lateral": 1,
    "lat": 1,
    "alignment": 1,
    "cross_level": 2,
    "crosslevel": 2,
    "cross": 2,
}


def _component_index(component: object) -> int:
    if not isinstance(component, str):
        raise IrregularityError(
            f"irregularity component must be a string, one of {', '.join(COMPONENTS)}; "
            f"got {component!r}"
        )
    key = component.strip().lower().replace("-", "_").replace(" ", "_")
    try:
        return _COMPONENT_ALIASES[key]
    except KeyError:
        raise IrregularityError(
            f"unknown irregularity component {component!r}; valid: {', '.join(COMPONENTS)} "
            "(aliases: profile, alignment, cross-level)"
        ) from None


# ---------------------------------------------------------------------------
# Spectra
# ---------------------------------------------------------------------------

PsdFunc = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True, eq=False)
class Spectrum:
    """A named set of one-sided PSDs ``S(Omega)`` [m^2/(rad/m)], ``Omega`` in rad/m."""

    name: str
    description: str
    source: str
    functions: tuple[PsdFunc, PsdFunc, PsdFunc] = field(repr=False)
    #: (Omega_min, Omega_max) where the fit is defined; None = no stated limit
    valid_band_rad_m: tuple[float, float] | None = None

    def psd(self, component: str, omega_rad_m: np.ndarray | float) -> np.ndarray:
        """One-sided PSD of ``component`` at ``omega_rad_m`` (> 0), m^2/(rad/m)."""
        idx = _component_index(component)
        w = np.asarray(omega_rad_m, dtype=float)
        if w.size and not np.all(np.isfinite(w) & (w > 0.0)):
            bad = w[~(np.isfinite(w) & (w > 0.0))].reshape(-1)[0]
            raise IrregularityError(
                f"spectrum {self.name}: angular wavenumbers must be finite and > 0 rad/m "
                f"(got {bad!r})"
            )
        return np.asarray(self.functions[idx](w), dtype=float)

    def band_variance_m2(self, component: str, omega_min_rad_m: float, omega_max_rad_m: float) -> float:
        """``integral S dOmega`` over ``[omega_min, omega_max]`` (adaptive quadrature), m^2."""
        from scipy.integrate import quad

        if not (0.0 < omega_min_rad_m < omega_max_rad_m < math.inf):
            raise IrregularityError(
                f"spectrum {self.name}: band must satisfy 0 < omega_min < omega_max "
                f"(got {omega_min_rad_m}, {omega_max_rad_m})"
            )
        idx = _component_index(component)
        f = self.functions[idx]
        # split logarithmically: the spectra span decades
        edges = np.geomspace(omega_min_rad_m, omega_max_rad_m, 9)
        total = 0.0
        for lo, hi in zip(edges[:-1], edges[1:]):
            val, _ = quad(lambda w: float(f(np.asarray(w, dtype=float))), lo, hi, limit=200,
                          epsrel=1e-10, epsabs=0.0)
            total += val
        return total


# --- US FRA ---------------------------------------------------------------
_FRA_K = 0.25
_FRA_OMEGA_C = 0.8245  # rad/m
_CM2_TO_M2 = 1e-4
#: class: (Av, Aa) in cm^2 rad/m, Os in rad/m  (docs/model.md; see module docstring)
_FRA_TABLE: dict[int, tuple[float, float, float]] = {
    1: (1.2107, 3.3634, 0.6046),
    2: (1.0181, 1.2107, 0.9308),
    3: (0.6816, 0.4128, 0.8520),
    4: (0.5376, 0.3027, 1.1312),
    5: (0.2095, 0.0762, 0.8209),
    6: (0.0339, 0.0339, 0.4380),
}


def _fra_spectrum(cls: int) -> Spectrum:
    av, aa, os_ = _FRA_TABLE[cls]
    k, oc2 = _FRA_K, _FRA_OMEGA_C**2
    os2 = os_**2

    def sv(w: np.ndarray) -> np.ndarray:
        w2 = w * w
        return _CM2_TO_M2 * k * av * oc2 / (w2 * (w2 + oc2))

    def sa(w: np.ndarray) -> np.ndarray:
        w2 = w * w
        return _CM2_TO_M2 * k * aa * oc2 / (w2 * (w2 + oc2))

    def sc(w: np.ndarray) -> np.ndarray:
        w2 = w * w
        return _CM2_TO_M2 * 4.0 * k * av * oc2 / ((w2 + oc2) * (w2 + os2))

    return Spectrum(
        name=f"FRA{cls}",
        description=f"US FRA track class {cls} (Av={av}, Aa={aa} cm^2 rad/m, Os={os_} rad/m, "
        f"Oc={_FRA_OMEGA_C} rad/m, k={_FRA_K})",
        source="Hamid et al., Analytical Descriptions of Track Geometry Variations (FRA, 1983); "
        "metric table as in docs/model.md / Zhai, Vehicle-Track Coupled Dynamics",
        functions=(sv, sa, sc),
    )


# --- German high-speed ----------------------------------------------------
_GER_OMEGA_C = 0.8246
_GER_OMEGA_R = 0.0206
_GER_OMEGA_S = 0.4380
_GER_B = 0.75  # half contact spacing used in the published cross-level formula
_GER_TABLE = {"low": (4.032e-7, 2.119e-7), "high": (10.80e-7, 6.125e-7)}  # Av, Aa in m rad


def _german_spectrum(level: str) -> Spectrum:
    av, aa = _GER_TABLE[level]
    oc2, or2, os2 = _GER_OMEGA_C**2, _GER_OMEGA_R**2, _GER_OMEGA_S**2
    angle_to_height = CONTACT_SPACING_M**2  # (2b)^2, b = 0.75 m

    def sv(w: np.ndarray) -> np.ndarray:
        w2 = w * w
        return av * oc2 / ((w2 + or2) * (w2 + oc2))

    def sa(w: np.ndarray) -> np.ndarray:
        w2 = w * w
        return aa * oc2 / ((w2 + or2) * (w2 + oc2))

    def sc(w: np.ndarray) -> np.ndarray:
        w2 = w * w
        angle = (av / _GER_B**2) * oc2 * w2 / ((w2 + or2) * (w2 + oc2) * (w2 + os2))
        return angle_to_height * angle

    return Spectrum(
        name=f"german-{level}",
        description=f"German high-speed track, {level} disturbance (Av={av:g}, Aa={aa:g} m rad, "
        f"Oc={_GER_OMEGA_C}, Or={_GER_OMEGA_R}, Os={_GER_OMEGA_S} rad/m); cross-level angle PSD "
        f"converted to left-minus-right height with 2b = {CONTACT_SPACING_M} m",
        source="German high-speed spectra (ORE/ERRI B176, DB) as widely published, e.g. Zhai, "
        "Vehicle-Track Coupled Dynamics",
        functions=(sv, sa, sc),
    )


# --- Chinese TB/T 3352-2014 (ballastless, 250-350 km/h) -------------------
#: component: (breakpoints in 1/m, A coefficients, exponents n); S(f) = A/f^n mm^2/(1/m)
_TB3352 = {
    0: ((0.0187, 0.0474, 0.1533), (1.0544e-5, 3.5588e-3, 1.9784e-2, 3.9488e-4),
        (3.3891, 1.9271, 1.3643, 3.4516)),
    1: ((0.0450, 0.1234), (3.9513e-3, 1.1047e-2, 7.5633e-4), (1.8670, 1.5354, 2.8171)),
    2: ((0.0258, 0.1163), (3.6148e-3, 4.3685e-2, 4.5867e-3), (1.7278, 1.0461, 2.0939)),
}
_TB3352_F_RANGE = (0.005, 0.5)  # 1/m


def _tb3352_func(idx: int) -> PsdFunc:
    breaks, a, n = _TB3352[idx]
    breaks_arr = np.asarray(breaks)
    a_arr = np.asarray(a)
    n_arr = np.asarray(n)

    def s(w: np.ndarray) -> np.ndarray:
        f = w / (2.0 * math.pi)
        seg = np.searchsorted(breaks_arr, f, side="right")
        s_f_mm2 = a_arr[seg] / f ** n_arr[seg]
        return s_f_mm2 * (1e-6 / (2.0 * math.pi))

    return s


def _tb3352_spectrum() -> Spectrum:
    lo, hi = _TB3352_F_RANGE
    return Spectrum(
        name="TB3352",
        description="Chinese TB/T 3352-2014 high-speed ballastless track spectrum (250-350 km/h), "
        "piecewise power laws in f = Omega/2pi, converted from mm^2/(1/m); defined for "
        "wavelengths 2-200 m, power laws extrapolated outside",
        source="TB/T 3352-2014 coefficients as reproduced in public implementations",
        functions=(_tb3352_func(0), _tb3352_func(1), _tb3352_func(2)),
        valid_band_rad_m=(2.0 * math.pi * lo, 2.0 * math.pi * hi),
    )


def _build_spectra() -> dict[str, Spectrum]:
    out: dict[str, Spectrum] = {}
    for cls in range(1, 7):
        s = _fra_spectrum(cls)
        out[s.name] = s
    for level in ("low", "high"):
        s = _german_spectrum(level)
        out[s.name] = s
    s = _tb3352_spectrum()
    out[s.name] = s
    return out


_SPECTRA = _build_spectra()
SPECTRUM_NAMES: tuple[str, ...] = tuple(_SPECTRA)
_SPECTRA_LOWER = {k.lower(): v for k, v in _SPECTRA.items()}


def spectrum(name: str) -> Spectrum:
    """The named spectrum (case-insensitive; '_' and ' ' are accepted for '-')."""
    if isinstance(name, str):
        key = name.strip().lower().replace("_", "-").replace(" ", "-")
        key = {"tb/t3352": "tb3352", "tb/t-3352": "tb3352", "tbt3352": "tb3352"}.get(key, key)
        if key in _SPECTRA_LOWER:
            return _SPECTRA_LOWER[key]
    raise IrregularityError(
        f"unknown irregularity spectrum {name!r}; valid names: {', '.join(SPECTRUM_NAMES)}"
    )


# ---------------------------------------------------------------------------
# Gridded irregularity
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TrackIrregularity:
    """Irregularity tabulated on a uniform grid; ``at`` interpolates linearly.

    ``x_m`` (n_x,) uniform, increasing; ``table`` (n_x, 9) with the columns of
    ``TABLE_COLUMNS``.  Outside ``[x_m[0], x_m[-1]]`` the track is perfect
    (all nine columns zero).  Both arrays are stored read-only copies.
    """

    x_m: np.ndarray
    table: np.ndarray
    source: str = ""
    dx_m: float = field(init=False)
    _x0: float = field(init=False, repr=False)
    _inv_dx: float = field(init=False, repr=False)
    _u_last: float = field(init=False, repr=False)
    _zero_col: int = field(init=False, repr=False)
    _vals_t: np.ndarray | None = field(init=False, repr=False)
    _dels_t: np.ndarray | None = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if np.ndim(self.x_m) != 1:
            raise IrregularityError("TrackIrregularity: x_m must be a 1-D array")
        x = np.array(self.x_m, dtype=float)
        n = x.shape[0]
        if n < 2:
            raise IrregularityError(f"TrackIrregularity: x_m needs at least 2 points (got {n})")
        if not np.all(np.isfinite(x)):
            raise IrregularityError("TrackIrregularity: x_m contains NaN or inf")
        dx = (x[-1] - x[0]) / (n - 1)
        if not dx > 0.0:
            raise IrregularityError("TrackIrregularity: x_m must be increasing")
        steps = np.diff(x)
        if np.max(np.abs(steps - dx)) > 1e-6 * dx + 1e-12 * max(abs(x[0]), abs(x[-1])):
            raise IrregularityError(
                f"TrackIrregularity: x_m must be a uniform grid (spacing {dx:g} m expected, "
                f"steps range {steps.min():g}..{steps.max():g} m)"
            )
        table = np.array(self.table, dtype=float)
        if table.shape != (n, 9):
            raise IrregularityError(
                f"TrackIrregularity: table must have shape ({n}, 9), got {table.shape}"
            )
        if not np.all(np.isfinite(table)):
            raise IrregularityError("TrackIrregularity: table contains NaN or inf")
        x.setflags(write=False)
        table.setflags(write=False)
        set_ = object.__setattr__
        set_(self, "x_m", x)
        set_(self, "table", table)
        set_(self, "dx_m", float(dx))
        set_(self, "_inv_dx", 1.0 / float(dx))
        set_(self, "_x0", float(x[0]))
        # the last node is at u = n; allow for round-off in (x - x0)/dx there
        set_(self, "_u_last", float(n) + 1e-9)
        set_(self, "_zero_col", n + 1)
        # the tables of ``at``, made on its first call: the compiled step reads the irregularity from its own
        # table (vbi_core.system.track_line), so a campaign's samples never call it
        set_(self, "_vals_t", None)
        set_(self, "_dels_t", None)

    def _at_tables(self) -> tuple[np.ndarray, np.ndarray]:
        """Padded, transposed tables for ``at``: column 0 and column n+1 are zero (perfect track), column j+1
        holds node j (value) and node j+1 minus node j (delta, zero for the last node).  ``take(...,
        mode="clip")`` sends every index below 0 or above n+1 to a zero column."""
        if self._vals_t is None:
            table, n = self.table, self.table.shape[0]
            vals_t = np.zeros((9, n + 2))
            vals_t[:, 1 : n + 1] = table.T
            dels_t = np.zeros((9, n + 2))
            dels_t[:, 1:n] = (table[1:] - table[:-1]).T
            object.__setattr__(self, "_dels_t", dels_t)
            object.__setattr__(self, "_vals_t", vals_t)  # last: a thread that sees it sees both
        return self._vals_t, self._dels_t

    @property
    def n_x(self) -> int:
        return int(self.x_m.shape[0])

    def at(self, x_m: np.ndarray) -> np.ndarray:
        """(len(x), 9) irregularity at positions ``x_m`` (linear interpolation, zero outside).

        Exactly the tabulated row at a grid point, zero for ``x < x_m[0]`` and
        ``x > x_m[-1]``.  The result is a fresh array (a transposed view of a
        (9, len(x)) buffer, so it is Fortran-ordered).  Non-finite positions give
        NaN rows (they are not checked, to keep this call cheap).
        """
        x = np.asarray(x_m, dtype=float)
        if x.ndim != 1:
            x = x.reshape(-1)
        u = x - self._x0
        u *= self._inv_dx
        u += 1.0  # node j sits at u = j + 1; u = 1 exactly at x = x_m[0]
        beyond = u > self._u_last
        i = u.astype(np.intp)  # floor for u >= 0; u < 1 ends on the zero column 0
        u -= i  # fraction within the interval
        i[beyond] = self._zero_col
        vals_t, dels_t = self._at_tables()
        out = dels_t.take(i, axis=1, mode="clip")
        out *= u
        out += vals_t.take(i, axis=1, mode="clip")
        return out.T

    @classmethod
    def zero(cls) -> "TrackIrregularity":
        """Perfect track everywhere."""
        return cls(np.array([0.0, 1.0]), np.zeros((2, 9)), "perfect track")

    def scaled(self, factor: float) -> "TrackIrregularity":
        """The same irregularity with all columns multiplied by ``factor``."""
        f = float(factor)
        if not math.isfinite(f):
            raise IrregularityError(f"irregularity scale factor must be finite (got {factor!r})")
        return TrackIrregularity(self.x_m, self.table * f, f"{self.source} scaled by {f:g}")


# ---------------------------------------------------------------------------
# Random samples
# ---------------------------------------------------------------------------

_DEFAULT_REPEAT_LENGTH_M = 5000.0
_MAX_GRID_POINTS = 50_000_000
_CHUNK_MIN = 16384
_CHUNK_MAX = 131072


def _default_n_frequencies(omega_min: float, omega_max: float) -> int:
    return max(1000, int(math.ceil((omega_max - omega_min) * _DEFAULT_REPEAT_LENGTH_M / (2 * math.pi))))


def _quintic_ramp(xi: np.ndarray, length: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """w, dw/dx, d2w/dx2 of the C2 ramp 10 xi^3 - 15 xi^4 + 6 xi^5 (xi = (x-x0)/length)."""
    xi = np.clip(xi, 0.0, 1.0)
    w = xi**3 * (10.0 + xi * (-15.0 + 6.0 * xi))
    dw = 30.0 * xi**2 * (1.0 - xi) ** 2 / length
    d2w = 60.0 * xi * (1.0 - xi) * (1.0 - 2.0 * xi) / length**2
    return w, dw, d2w


def _finite(name: str, value: object) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise IrregularityError(f"sample_irregularity: {name} must be a number (got {value!r})") from None
    if not math.isfinite(v):
        raise IrregularityError(f"sample_irregularity: {name} must be finite (got {value!r})")
    return v


def sample_irregularity(
    spectrum_name: str,
    x_start_m: float,
    x_end_m: float,
    seed: int | None,
    *,
    wavelength_min_m: float = 1.0,
    wavelength_max_m: float = 100.0,
    dx_m: float = 0.05,
    n_frequencies: int | None = None,
    components: Iterable[str] = ("vertical", "lateral", "cross_level"),
    taper_m: float = 20.0,
) -> TrackIrregularity:
    """A random irregularity sample from a named spectrum, on ``[x_start_m, x_end_m]``.

    ``r(s) = sum_k sqrt(2 S(O_k) dO) cos(O_k s + phi_k)`` with the ``N`` midpoint
    frequencies ``O_k = O_min + (k + 1/2) dO``, ``dO = (O_max - O_min)/N``,
    ``O_min = 2 pi/wavelength_max_m``, ``O_max = 2 pi/wavelength_min_m``; the
    first and second derivatives are the analytic derivatives of the same sum.
    ``s`` is the absolute track coordinate.

    Reproducibility: the phases are ``numpy.random.default_rng(seed).uniform(0,
    2 pi, size=(3, N))``, row 0 vertical, row 1 lateral, row 2 cross-level, column
    k the k-th frequency in ascending order.  All three rows are always drawn, so
    the sample of one component does not depend on which others are requested,
    and nothing depends on ``x_start_m``, ``x_end_m`` or ``dx_m``: the same seed,
    spectrum, band and ``n_frequencies`` give the same function r(s) on any range
    (before the taper, which is anchored at ``x_start_m``).  The three components
    are independent (no coherence is specified by the spectra).

    ``n_frequencies`` default: enough that the frequency step ``dO`` is at most
    2 pi / 5000 m, at least 1000 (4950 for the default 1-100 m band).  The sum
    repeats its statistics after ``2 pi / dO`` metres; choose more frequencies
    for longer independent stretches.

    Grid: ``x = x_start_m + j dx_m``, ``j = 0 .. n-1``, the smallest grid that
    reaches ``x_end_m``.  ``taper_m``: the sample is multiplied by the C2 ramp
    ``w = 10 xi^3 - 15 xi^4 + 6 xi^5``, ``xi = (x - x_start_m)/taper_m`` (clipped
    to [0, 1]), the derivatives by the product rule, so value, slope and
    curvature are zero at ``x_start_m``; ``taper_m = 0`` switches it off.
    Components not listed in ``components`` are zero.
    """
    spec = spectrum(spectrum_name)
    x0 = _finite("x_start_m", x_start_m)
    x1 = _finite("x_end_m", x_end_m)
    lam_min = _finite("wavelength_min_m", wavelength_min_m)
    lam_max = _finite("wavelength_max_m", wavelength_max_m)
    dx = _finite("dx_m", dx_m)
    taper = _finite("taper_m", taper_m)
    if not x1 > x0:
        raise IrregularityError(
            f"sample_irregularity: x_end_m ({x1:g}) must be greater than x_start_m ({x0:g})"
        )
    if not lam_min > 0.0:
        raise IrregularityError(f"sample_irregularity: wavelength_min_m must be > 0 (got {lam_min:g})")
    if not lam_max > lam_min:
        raise IrregularityError(
            f"sample_irregularity: wavelength_min_m ({lam_min:g} m) must be smaller than "
            f"wavelength_max_m ({lam_max:g} m)"
        )
    if not dx > 0.0:
        raise IrregularityError(f"sample_irregularity: dx_m must be > 0 (got {dx:g})")
    if dx > lam_min / 10.0 * (1.0 + 1e-12):
        raise IrregularityError(
            f"sample_irregularity: dx_m = {dx:g} m is too coarse for wavelength_min_m = {lam_min:g} m "
            f"(need dx_m <= wavelength_min_m/10 = {lam_min / 10:g} m)"
        )
    if taper < 0.0:
        raise IrregularityError(f"sample_irregularity: taper_m must be >= 0 (got {taper:g})")
    if isinstance(components, str):
        components = (components,)
    comp_idx: list[int] = []
    for c in components:
        i = _component_index(c)
        if i in comp_idx:
            raise IrregularityError(f"sample_irregularity: component {c!r} listed twice")
        comp_idx.append(i)
    comp_idx.sort()

    omega_min = 2.0 * math.pi / lam_max
    omega_max = 2.0 * math.pi / lam_min
    if n_frequencies is None:
        n_freq = _default_n_frequencies(omega_min, omega_max)
    else:
        if isinstance(n_frequencies, bool) or not isinstance(n_frequencies, (int, np.integer)) or n_frequencies < 1:
            raise IrregularityError(
                f"sample_irregularity: n_frequencies must be a positive integer (got {n_frequencies!r})"
            )
        n_freq = int(n_frequencies)

    n_x = int(math.ceil((x1 - x0) / dx - 1e-9)) + 1
    if n_x > _MAX_GRID_POINTS:
        raise IrregularityError(
            f"sample_irregularity: {n_x} grid points requested (range {x1 - x0:g} m at dx {dx:g} m); "
            f"the limit is {_MAX_GRID_POINTS}"
        )
    x = x0 + dx * np.arange(n_x)

    d_omega = (omega_max - omega_min) / n_freq
    omega = omega_min + (np.arange(n_freq) + 0.5) * d_omega
    try:
        rng = np.random.default_rng(seed)
    except (TypeError, ValueError) as exc:
        raise IrregularityError(f"sample_irregularity: unusable seed {seed!r} ({exc})") from None
    phases = rng.uniform(0.0, 2.0 * math.pi, size=(3, n_freq))

    table = np.zeros((n_x, 9))
    if comp_idx:
        coef_cols = []  # complex coefficients c_k (value), i O c_k, -O^2 c_k per component
        for ci in comp_idx:
            amp = np.sqrt(2.0 * spec.psd(COMPONENTS[ci], omega) * d_omega)
            c = amp * np.exp(1j * phases[ci])
            coef_cols.extend((c, 1j * omega * c, -(omega**2) * c))
        coefs = np.stack(coef_cols, axis=1)  # (N, ncol)
        sums = _spectral_sums(omega_min, d_omega, coefs, x0, dx, n_x)  # (n_x, ncol)
        for j, ci in enumerate(comp_idx):
            table[:, ci] = sums[:, 3 * j]
            table[:, 3 + ci] = sums[:, 3 * j + 1]
            table[:, 6 + ci] = sums[:, 3 * j + 2]

    if taper > 0.0:
        # past the ramp w = 1, w' = w'' = 0 exactly, which leave the rows as they are: only the ramp's are formed
        ramp = int(np.searchsorted((x - x0) / taper, 1.0, side="left"))
        w, dw, d2w = _quintic_ramp((x[:ramp] - x0) / taper, taper)
        head = table[:ramp]
        r, r1, r2 = head[:, 0:3].copy(), head[:, 3:6].copy(), head[:, 6:9].copy()
        head[:, 0:3] = w[:, None] * r
        head[:, 3:6] = dw[:, None] * r + w[:, None] * r1
        head[:, 6:9] = d2w[:, None] * r + 2.0 * dw[:, None] * r1 + w[:, None] * r2

    comp_txt = ", ".join(COMPONENTS[i] for i in comp_idx) or "none"
    source = (
        f"{spec.name} spectral sample, seed={seed}, wavelengths {lam_min:g}-{lam_max:g} m, "
        f"{n_freq} frequencies, components: {comp_txt}, taper {taper:g} m from x={x0:g} m"
    )
    return TrackIrregularity(x, table, source)


@functools.lru_cache(maxsize=8)
def _chirps(n_freq: int, m_c: int, length: int, theta: float, omega0_dx: float):
    """The seed-independent factors of :func:`_spectral_sums` (the same for every sample of a
    spectrum on one grid, e.g. a campaign's): the pre-chirp, the transformed lag chirp and the
    post-factor (chirp and the offset exp(i O_0 j dx))."""
    from scipy import fft as sfft

    k = np.arange(n_freq, dtype=np.float64)
    j = np.arange(m_c, dtype=np.float64)
    pre = np.exp(0.5j * theta * (k * k))  # (N,)
    lag = np.zeros(length, dtype=complex)
    lag[:m_c] = np.exp(-0.5j * theta * (j * j))
    kk = np.arange(1, n_freq, dtype=np.float64)
    lag[length - n_freq + 1 :] = np.exp(-0.5j * theta * (kk * kk))[::-1]
    out = pre, sfft.fft(lag), np.exp(0.5j * theta * (j * j) + 1j * omega0_dx * j)
    for a in out:
        a.setflags(write=False)
    return out


def _spectral_sums(
    omega_min: float, d_omega: float, coefs: np.ndarray, x0: float, dx: float, n_x: int
) -> np.ndarray:
    """``Re sum_k coefs[k, c] exp(i O_k x_j)``, ``O_k = omega_min + (k + 1/2) d_omega``,
    ``x_j = x0 + j dx``; shape (n_x, ncol).

    Exact evaluation of the sum (up to round-off, ~1e-12 relative) with Bluestein's
    chirp-z algorithm: ``k j = (k^2 + j^2 - (j - k)^2) / 2`` turns
    ``sum_k b_k exp(i theta k j)``, ``theta = d_omega dx``, into a convolution
    done by FFT, in chunks of at most ``_CHUNK`` grid points (each chunk restarts
    the chirp at its own first point, which keeps the chirp phases small and
    accurate).
    """
    from scipy import fft as sfft

    n_freq, ncol = coefs.shape
    omega = omega_min + (np.arange(n_freq) + 0.5) * d_omega
    theta = d_omega * dx
    m_c = int(min(n_x, max(_CHUNK_MIN, 4 * n_freq), _CHUNK_MAX))
    length = sfft.next_fast_len(n_freq + m_c - 1)
    pre, lag_hat, post = _chirps(n_freq, m_c, length, float(theta), float(omega[0] * dx))
    out = np.empty((n_x, ncol))
    coefs_t = np.ascontiguousarray(coefs.T)  # a column's transforms along contiguous memory: 0.68x the time, the same numbers
    for c0 in range(0, n_x, m_c):
        mc = min(m_c, n_x - c0)
        s_c = x0 + dx * c0
        b = coefs_t * (np.exp(1j * omega * s_c) * pre)[None]  # (ncol, N)
        u_hat = sfft.fft(b, n=length, axis=-1)
        u_hat *= lag_hat[None]
        conv = sfft.ifft(u_hat, axis=-1)[:, :mc]
        conv *= post[None, :mc]
        out[c0 : c0 + mc] = conv.real.T
    return out


# ---------------------------------------------------------------------------
# Measured irregularity files
# ---------------------------------------------------------------------------

_MEASURED_COLUMNS = ("x_m", "vertical_m", "lateral_m", "cross_level_m")


def _why(exc: Exception) -> str:
    """Why a file cannot be read, without quoting its bytes."""
    if isinstance(exc, UnicodeDecodeError):
        return f"not UTF-8 text at byte {exc.start}"
    return getattr(exc, "strerror", None) or type(exc).__name__


def read_measured_irregularity(path: str | os.PathLike, *, dx_m: float = 0.05) -> TrackIrregularity:
    """Read a measured irregularity and resample it to a uniform grid of spacing ``dx_m``.

    Format: text, one header row then one row per position.  Columns are
    separated by commas (if the header has a comma) or else by white space.
    The header names ``x_m`` and any of ``vertical_m``, ``lateral_m``,
    ``cross_level_m`` (case-insensitive, any order; missing components are
    zero).  ``#`` starts a comment; blank lines are ignored.  ``x_m`` must be
    strictly increasing; it need not be uniform.  The values are resampled by
    linear interpolation onto ``x_m[0] + j dx_m`` up to ``x_m[-1]``; the
    derivatives are finite differences (``np.gradient``, second order) of the
    resampled signal.
    """
    dx = float(dx_m)
    if not (math.isfinite(dx) and dx > 0.0):
        raise IrregularityError(f"read_measured_irregularity: dx_m must be > 0 (got {dx_m!r})")
    p = os.fspath(path)
    try:
        with open(p, encoding="utf-8") as fh:
            lines = fh.read().splitlines()
    except FileNotFoundError:
        raise IrregularityError(f"{p}: irregularity file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise IrregularityError(f"{p}: cannot read irregularity file ({_why(exc)})") from None

    header: list[str] | None = None
    comma = False
    rows: list[list[float]] = []
    row_lines: list[int] = []
    for lineno, raw in enumerate(lines, start=1):
        text = raw.split("#", 1)[0].strip()
        if not text:
            continue
        if header is None:
            comma = "," in text
            names = [t.strip().lower() for t in (text.split(",") if comma else text.split())]
            for col, nm in enumerate(names, start=1):
                if nm not in _MEASURED_COLUMNS:
                    raise IrregularityError(
                        f"{p}, line {lineno}: unknown column {col} in the header; "
                        f"valid columns: {', '.join(_MEASURED_COLUMNS)}"
                    )
            dup = {nm for nm in names if names.count(nm) > 1}
            if dup:
                raise IrregularityError(f"{p}, line {lineno}: column {sorted(dup)[0]!r} appears twice")
            if "x_m" not in names:
                raise IrregularityError(f"{p}, line {lineno}: header has no 'x_m' column")
            header = names
            continue
        fields = [t.strip() for t in text.split(",")] if comma else text.split()
        if len(fields) != len(header):
            raise IrregularityError(
                f"{p}, line {lineno}: expected {len(header)} values ({', '.join(header)}), "
                f"found {len(fields)}"
            )
        vals = []
        for nm, fv in zip(header, fields):
            try:
                v = float(fv)
            except ValueError:
                raise IrregularityError(
                    f"{p}, line {lineno}: column {nm!r}: the value is not a number"
                ) from None
            if not math.isfinite(v):
                raise IrregularityError(f"{p}, line {lineno}: column {nm!r}: the value is not finite")
            vals.append(v)
        rows.append(vals)
        row_lines.append(lineno)

    if header is None:
        raise IrregularityError(f"{p}: no header row (expected columns among {', '.join(_MEASURED_COLUMNS)})")
    if len(rows) < 2:
        raise IrregularityError(f"{p}: need at least 2 data rows, found {len(rows)}")
    data = np.asarray(rows)
    xcol = header.index("x_m")
    xs = data[:, xcol]
    steps = np.diff(xs)
    bad = np.nonzero(steps <= 0.0)[0]
    if bad.size:
        k = int(bad[0]) + 1
        raise IrregularityError(
            f"{p}, line {row_lines[k]}: x_m = {xs[k]:g} is not greater than the previous "
            f"x_m = {xs[k - 1]:g} (x_m must be strictly increasing)"
        )
    span = xs[-1] - xs[0]
    n = int(math.floor(span / dx + 1e-9)) + 1
    if n < 2:
        raise IrregularityError(
            f"{p}: the file spans {span:g} m, less than one grid step dx_m = {dx:g} m"
        )
    if n > _MAX_GRID_POINTS:
        raise IrregularityError(f"{p}: {n} grid points at dx_m = {dx:g} m exceed the limit {_MAX_GRID_POINTS}")
    grid = xs[0] + dx * np.arange(n)
    table = np.zeros((n, 9))
    edge = 2 if n >= 3 else 1
    for ci, nm in enumerate(("vertical_m", "lateral_m", "cross_level_m")):
        if nm not in header:
            continue
        v = np.interp(grid, xs, data[:, header.index(nm)])
        d1 = np.gradient(v, dx, edge_order=edge)
        d2 = np.gradient(d1, dx, edge_order=edge)
        table[:, ci], table[:, 3 + ci], table[:, 6 + ci] = v, d1, d2
    present = [nm for nm in header if nm != "x_m"]
    return TrackIrregularity(
        grid, table, f"measured irregularity {p} ({', '.join(present) or 'no components'}), "
        f"resampled at {dx:g} m"
    )


# ---------------------------------------------------------------------------
# Streamed irregularity (co-simulation)
# ---------------------------------------------------------------------------


class StreamingIrregularity:
    """Irregularity supplied step by step at the leading wheelset's position.

    ``push(x_m, values3)`` appends ``(vertical, lateral, cross_level)`` in m at
    ``x_m``.  Positions must increase: a push with ``x_m`` equal to or smaller
    than the newest stored position is *ignored* and ``push`` returns False
    (a repeated step, a predictor-corrector iteration or a rejected time step
    re-evaluating a position already passed does not change what is stored).
    NaN or inf positions or values raise ``IrregularityError``.  Storage grows
    by doubling (amortised O(1) per push).

    ``at(x_m)`` -> (n, 9), like ``TrackIrregularity.at``: values are linearly
    interpolated between the pushed samples; the derivative columns are finite
    differences of the stored samples at the nodes (second-order three-point
    formulas for non-uniform spacing, one-sided at the two ends; the second
    derivative at an end node copies its neighbour), linearly interpolated
    between nodes.  Positions behind the first sample give zero (perfect track
    behind the start); positions ahead of the newest sample give the newest
    value with zero derivatives.  With nothing pushed, everything is zero.
    The derivatives at the newest node are one-sided until the next sample
    arrives and are then replaced by the central ones, so ``at`` near the head
    can change slightly after a push (one sample: zero derivatives; two
    samples: the chord slope).
    """

    def __init__(self, initial_capacity: int = 1024, *, source: str = "streamed irregularity") -> None:
        cap = int(initial_capacity)
        if cap < 1:
            raise IrregularityError(
                f"StreamingIrregularity: initial_capacity must be >= 1 (got {initial_capacity!r})"
            )
        self.source = source
        self._n = 0
        self._alloc(cap)

    # Storage (padded, transposed, like TrackIrregularity): node i lives in column
    # i + 1; column 0 is a zero column (behind the first sample).  ``_v`` holds the
    # nine node values, ``_d`` the difference to the next node (zero for the newest
    # node), ``_xl`` the node positions and ``_invh`` 1/(x[i+1] - x[i]) (zero for
    # column 0 and the newest node), so that between nodes
    # ``out = _v[:, c] + (x - _xl[c]) * _invh[c] * _d[:, c]``.
    def _alloc(self, cap: int) -> None:
        n = self._n
        x = np.zeros(cap + 1)
        v = np.zeros((9, cap + 1))
        d = np.zeros((9, cap + 1))
        invh = np.zeros(cap + 1)
        if n:
            x[: n + 1] = self._xl[: n + 1]
            v[:, : n + 1] = self._v[:, : n + 1]
            d[:, : n + 1] = self._d[:, : n + 1]
            invh[: n + 1] = self._invh[: n + 1]
        self._xl, self._v, self._d, self._invh = x, v, d, invh
        self._cap = cap

    def __len__(self) -> int:
        return self._n

    @property
    def x_m(self) -> np.ndarray:
        """Copy of the stored positions."""
        return self._xl[1 : self._n + 1].copy()

    @property
    def table(self) -> np.ndarray:
        """Copy of the stored node table (n, 9): values and finite-difference derivatives."""
        return self._v[:, 1 : self._n + 1].T.copy()

    def push(self, x_m: float, values3: Sequence[float]) -> bool:
        """Append a sample; returns False (and stores nothing) if ``x_m`` does not advance."""
        try:
            x = float(x_m)
            v = np.asarray(values3, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise IrregularityError(
                f"{self.source}: push needs a number and three numbers (got {x_m!r}, {values3!r})"
            ) from None
        if v.shape != (3,):
            raise IrregularityError(
                f"{self.source}: push needs three values (vertical, lateral, cross_level), got {v.size}"
            )
        if not math.isfinite(x):
            raise IrregularityError(f"{self.source}: pushed position x_m = {x_m!r} is not finite")
        if not np.all(np.isfinite(v)):
            raise IrregularityError(
                f"{self.source}: pushed values at x_m = {x:g} are not finite: {v.tolist()}"
            )
        n = self._n
        if n and x <= self._xl[n]:
            return False
        if n == self._cap:
            self._alloc(2 * self._cap)
        X, V = self._xl, self._v
        c = n + 1  # column of the new node
        X[c] = x
        V[:3, c] = v
        V[3:, c] = 0.0
        n += 1
        self._n = n
        if n >= 2:
            self._invh[c - 1] = 1.0 / (x - X[c - 1])
        if n == 2:
            d = (V[:3, 2] - V[:3, 1]) / (X[2] - X[1])
            V[3:6, 1] = d
            V[3:6, 2] = d
        elif n >= 3:
            i = c - 1  # previous newest node, now interior
            h0 = float(X[i] - X[i - 1])
            h1 = float(X[i + 1] - X[i])
            s01 = h0 + h1
            # rows: weights of (node i-1, node i, node i+1) for
            #   d1 at node i (central), d2 at node i, d1 at the newest node (backward),
            #   d1 at the first node (forward; used once, when n == 3)
            w = np.array((
                (-h1 / (h0 * s01), (h1 - h0) / (h0 * h1), h0 / (h1 * s01)),
                (2.0 / (h0 * s01), -2.0 / (h0 * h1), 2.0 / (h1 * s01)),
                (h1 / (h0 * s01), -s01 / (h0 * h1), (2.0 * h1 + h0) / (h1 * s01)),
                (-(2.0 * h0 + h1) / (h0 * s01), s01 / (h0 * h1), -h0 / (h1 * s01)),
            ))
            r = V[:3, i - 1 : i + 2] @ w.T  # (3 components, 4)
            V[3:6, i] = r[:, 0]
            V[6:9, i] = r[:, 1]
            V[3:6, c] = r[:, 2]
            V[6:9, c] = r[:, 1]  # curvature at the newest node: its neighbour's
            if n == 3:
                V[3:6, 1] = r[:, 3]
                V[6:9, 1] = r[:, 1]
        # differences to the next node for the nodes whose values may have changed
        lo = max(1, c - 2)
        self._d[:, lo:c] = V[:, lo + 1 : c + 1] - V[:, lo:c]
        self._d[:, c] = 0.0
        return True

    def at(self, x_m: np.ndarray) -> np.ndarray:
        """(len(x), 9) irregularity at positions ``x_m`` (see the class docstring).

        The result is a fresh, Fortran-ordered array (a transposed (9, len(x)) buffer).
        """
        x = np.asarray(x_m, dtype=float)
        if x.ndim != 1:
            x = x.reshape(-1)
        n = self._n
        if n == 0:
            return np.zeros((x.shape[0], 9))
        if not np.isfinite(x).all():
            raise IrregularityError(f"{self.source}: positions must be finite numbers")
        c = np.searchsorted(self._xl[1 : n + 1], x, side="right")  # column: 0 behind, n at/after newest
        t = x - self._xl.take(c)
        t *= self._invh.take(c)
        out = self._d.take(c, axis=1)
        out *= t
        out += self._v.take(c, axis=1)
        ahead = x > self._xl[n]
        if ahead.any():
            out[3:, ahead] = 0.0
        return out.T
