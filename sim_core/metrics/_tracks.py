"""Compiled per-track helpers shared by the budgets (power, telemetry): a dead rover's held place
and the unwrapped local solar time along a track.

Each is the same floating-point operations in the same order as the numpy forms the budgets used
before (forward fill + ``nan_to_num``; ``np.unwrap`` with its cumulative correction summed in
order; numpy's float remainder), so the numbers are identical bit for bit
(tests/test_metrics_power.py compares them with numpy), in one pass and without temporaries.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = ["hold_position", "local_time_unwrapped_h", "np_mod", "np_maximum"]


@nb.njit(cache=True, inline="always")
def _nan_to_num(v):
    if v != v:
        return 0.0
    if v == np.inf:
        return 1.7976931348623157e308
    if v == -np.inf:
        return -1.7976931348623157e308
    return v


@nb.njit(cache=True, inline="always")
def np_mod(a, b):
    """``np.mod`` of two floats (the sign of the divisor), bit for bit."""
    r = np.fmod(a, b)
    if r != 0.0:
        if (b < 0.0) != (r < 0.0):
            r += b
    else:
        r = math.copysign(0.0, b)
    return r


@nb.njit(cache=True, inline="always")
def np_maximum(a, b):
    """``np.maximum`` of two floats (NaN wins)."""
    return a if (a >= b or a != a) else b


@nb.njit(cache=True, nogil=True)
def hold_position(lat, lon, alive):
    """(lat, lon) (n, m) [deg] with every sample that is not alive (or not finite) replaced by the
    last alive one before it; samples before the first take the first sample's value (0 when it
    is NaN): numpy's forward fill then ``nan_to_num``, as the budgets hold a dead rover's place."""
    n, m = lat.shape
    latf = np.empty((n, m))
    lonf = np.empty((n, m))
    for i in range(n):
        for a, out in ((lat, latf), (lon, lonf)):
            last = _nan_to_num(a[i, 0] if alive[i, 0] else np.nan)
            for j in range(m):
                v = a[i, j]
                if alive[i, j] and np.isfinite(v):
                    last = v
                out[i, j] = last
    return latf, lonf


@nb.njit(cache=True, nogil=True)
def local_time_unwrapped_h(lonf, ut_unw):
    """Local true solar time along each track as a continuous count of Mars hours (n, m):
    ``ut_unw + degrees(unwrap(radians(lonf))) / 15``, ``ut_unw`` (m,) the unwrapped time at 0 E
    [h] and ``lonf`` (n, m) held east longitudes [deg]."""
    n, m = lonf.shape
    deg = np.pi / 180.0
    rad = 180.0 / np.pi
    two_pi = 2.0 * np.pi
    out = np.empty((n, m))
    for i in range(n):
        p_prev = 0.0
        acc = 0.0
        for j in range(m):
            p = lonf[i, j] * deg
            up = p
            if j > 0:  # np.unwrap, period 2 pi: its corrections summed in order
                dd = p - p_prev
                ddmod = np_mod(dd + np.pi, two_pi) + (-np.pi)
                if ddmod == -np.pi and dd > 0:
                    ddmod = np.pi
                corr = ddmod - dd
                if abs(dd) < np.pi:
                    corr = 0.0
                acc += corr
                up = p + acc
            p_prev = p
            out[i, j] = ut_unw[j] + (up * rad) / 15.0
    return out
