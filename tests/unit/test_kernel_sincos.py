"""The kernel's branch-free sin/cos (``sincos_simd`` in _kernel.c, which the wheel forces use because a
libm call does not vectorise) against numpy's (libm's) over the contact angles and well beyond them."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

from vbi_core import ckernel


def _kernel_sincos(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lib = ckernel.load()
    if lib is None:
        pytest.skip("no compiled kernel on this machine")
    x = np.ascontiguousarray(x, dtype=float)
    s, c = np.empty_like(x), np.empty_like(x)
    lib.vbi_sincos.argtypes = [ctypes.c_long, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    lib.vbi_sincos.restype = None
    lib.vbi_sincos(len(x), x.ctypes.data, s.ctypes.data, c.ctypes.data)
    return s, c


def _ulps(a: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """|a − ref| in units of the last place of ref (of the smallest normal number near 0)."""
    return np.abs(a - ref) / np.spacing(np.maximum(np.abs(ref), np.finfo(float).tiny))


@pytest.mark.parametrize("half_width", [np.pi / 2, 100.0, 8e5])
def test_sincos_is_within_two_ulp_of_libm(half_width):
    rng = np.random.default_rng(7)
    x = np.concatenate([rng.uniform(-half_width, half_width, 20000),
                        # where the reduction by π/2 cancels most: near its multiples
                        np.arange(-2000, 2001) * (np.pi / 2) * min(1.0, half_width / 3200),
                        [0.0, 1e-300, -1e-12, 0.7853981633974483]])
    s, c = _kernel_sincos(x)
    ref_s, ref_c = np.sin(x), np.cos(x)
    # away from the zeros of sin and cos, in ulp; at them the reduction's own error (~1e-16 absolute) shows
    big_s, big_c = np.abs(ref_s) > 1e-3, np.abs(ref_c) > 1e-3
    assert _ulps(s, ref_s)[big_s].max() <= 2.0
    assert _ulps(c, ref_c)[big_c].max() <= 2.0
    assert np.abs(s - ref_s).max() <= 4e-16 * max(1.0, half_width / 100)
    assert np.abs(c - ref_c).max() <= 4e-16 * max(1.0, half_width / 100)
