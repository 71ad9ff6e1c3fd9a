"""Compiled HEALPix RING disc queries for the coverage metric: the same pixels as
``healpy.query_disc(nside, vec, radius, inclusive=False)``, without a Python call per disc.

The coverage of a run queries one disc every quarter footprint along every path (~10^5 discs on
the default run); through healpy each costs a Python call and an array, which made coverage the
slowest metric. :func:`path_pixels` runs the ring-by-ring pixel-range computation of the HEALPix
C++ library (Gorski et al. 2005; ``query_disc`` of ``T_Healpix_Base``, RING scheme, exact
centre test) in the same floating-point operations with the same libm functions, and folds the
union of a path's discs, keeping each pixel's earliest time, into an open-addressing table.
Discs the fast path does not reproduce with certainty (touching a pole, a ring without an
intersection, radius >= pi) are flagged and answered by healpy itself, so the set is always
healpy's (tests/test_metrics_speed.py compares them disc by disc).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = ["path_pixels"]

_INV_TWOPI = 1.0 / (2.0 * math.pi)
_TWOPI = 2.0 * math.pi


@nb.njit(cache=True, inline="always")
def _ifloor(x):
    # HEALPix's ifloor: truncation, minus one for negative arguments (also for negative integers)
    return np.int64(x) if x >= 0 else np.int64(x) - 1


@nb.njit(cache=True, inline="always")
def _ring_above(nside, z):
    az = abs(z)
    if az <= 2.0 / 3.0:
        return np.int64(nside * (2 - 1.5 * z))
    iring = np.int64(nside * math.sqrt(3 * (1 - az)))
    return iring if z > 0 else 4 * nside - iring - 1


@nb.njit(cache=True, inline="always")
def _ring2z(nside, fact1, fact2, ring):
    if ring < nside:
        return 1 - (ring * ring) * fact2
    if ring <= 3 * nside:
        return (2 * nside - ring) * fact1
    ring = 4 * nside - ring
    return (ring * ring) * fact2 - 1


@nb.njit(cache=True, inline="always")
def _ring_info(nside, ncap, npix, ring):
    if ring < nside:
        return 2 * ring * (ring - 1), 4 * ring, True
    if ring < 3 * nside:
        return ncap + (ring - nside) * 4 * nside, 4 * nside, ((ring - nside) & 1) == 0
    nr = 4 * nside - ring
    return npix - 2 * nr * (nr + 1), 4 * nr, True


@nb.njit(cache=True, inline="always")
def _slot(p, mask, shift):
    # Fibonacci hashing: the top bits of p * 2^64/phi (signed wrap-around; & keeps them)
    return ((p * np.int64(-7046029254386353131)) >> shift) & mask


@nb.njit(cache=True, inline="always")
def _insert(keys, vals, p, t, shift):
    """Pixel p covered at time t: 1 if new, else 0 (the earlier time is kept). The caller keeps
    the table (2^(64 - shift) slots) at most half full."""
    mask = keys.size - 1
    i = _slot(p, mask, shift)
    while True:
        k = keys[i]
        if k == p:
            if t < vals[i]:
                vals[i] = t
            return 0
        if k < 0:
            keys[i] = p
            vals[i] = t
            return 1
        i = (i + 1) & mask


@nb.njit(cache=True)
def _grow(keys, vals, shift):
    nk = np.full(2 * keys.size, -1, np.int64)
    nv = np.empty(2 * keys.size)
    for i in range(keys.size):
        if keys[i] >= 0:
            _insert(nk, nv, keys[i], vals[i], shift - 1)
    return nk, nv, np.int64(shift - 1)


@nb.njit(cache=True, nogil=True)  # nogil: metric families run in threads (mission.metrics_partial)
def _path_pixels(points, times, nside, radius):
    npix = 12 * nside * nside
    ncap = 2 * nside * (nside - 1)
    fact2 = 4.0 / npix
    fact1 = (nside << 1) * fact2
    keys = np.full(4096, -1, np.int64)
    vals = np.empty(4096)
    hshift = np.int64(52)  # hash shift: 4096 slots
    n_used = 0
    fallback = np.zeros(points.shape[0], np.bool_)
    cosr = math.cos(radius)
    for q in range(points.shape[0]):
        x0, y0, z0v = points[q, 0], points[q, 1], points[q, 2]
        t = times[q]
        # pointing(vec3) and normalize() of HEALPix
        theta = math.atan2(math.sqrt(x0 * x0 + y0 * y0), z0v)
        phi = math.atan2(y0, x0) if (x0 != 0.0 or y0 != 0.0) else 0.0
        if phi < 0.0:
            phi += _TWOPI
        if not (phi >= 0.0 and phi < _TWOPI):
            fallback[q] = True
            continue
        rlat1 = theta - radius
        rlat2 = theta + radius
        if radius >= math.pi or rlat1 <= 0 or rlat2 >= math.pi:
            fallback[q] = True  # a pole inside the disc: left to healpy
            continue
        z0 = math.cos(theta)
        xa = 1.0 / math.sqrt((1 - z0) * (1 + z0))
        irmin = _ring_above(nside, math.cos(rlat1)) + 1
        irmax = _ring_above(nside, math.cos(rlat2))
        # first pass: any ring the fast path might treat differently sends the disc to healpy
        bad = False
        for iz in range(irmin, irmax + 1):
            z = _ring2z(nside, fact1, fact2, iz)
            x = (cosr - z * z0) * xa
            ysq = 1 - z * z - x * x
            if ysq <= 0:
                bad = True
                break
        if bad:
            fallback[q] = True
            continue
        for iz in range(irmin, irmax + 1):
            z = _ring2z(nside, fact1, fact2, iz)
            x = (cosr - z * z0) * xa
            ysq = 1 - z * z - x * x
            dphi = math.atan2(math.sqrt(ysq), x)
            ipix1, nr, shifted = _ring_info(nside, ncap, npix, iz)
            shift = 0.5 if shifted else 0.0
            ipix2 = ipix1 + nr - 1
            ip_lo = _ifloor(nr * _INV_TWOPI * (phi - dphi) - shift) + 1
            ip_hi = _ifloor(nr * _INV_TWOPI * (phi + dphi) - shift)
            if ip_lo > ip_hi:
                continue
            if ip_hi >= nr:
                ip_lo -= nr
                ip_hi -= nr
            if ip_lo < 0:
                a0, a1, b0, b1 = ipix1, ipix1 + ip_hi + 1, ipix1 + ip_lo + nr, ipix2 + 1
            else:
                a0, a1, b0, b1 = ipix1 + ip_lo, ipix1 + ip_hi + 1, 0, 0
            for lo, hi in ((a0, a1), (b0, b1)):
                while 2 * (n_used + hi - lo) > keys.size:
                    keys, vals, hshift = _grow(keys, vals, hshift)
                for p in range(lo, hi):
                    n_used += _insert(keys, vals, p, t, hshift)
    pix = np.empty(n_used, np.int64)
    k = 0
    for i in range(keys.size):
        if keys[i] >= 0:
            pix[k] = keys[i]
            k += 1
    order = np.argsort(pix)
    pix = pix[order]
    tf = np.empty(n_used)
    j = 0
    for i in range(keys.size):
        if keys[i] >= 0:
            tf[j] = vals[i]
            j += 1
    return pix, tf[order], fallback


def path_pixels(points: np.ndarray, times: np.ndarray, nside: int, radius_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """Sorted unique RING pixels whose centres lie within ``radius_rad`` of any of ``points``
    (k, 3) and the earliest of ``times`` (k,) at which each is covered, exactly as
    ``healpy.query_disc(..., inclusive=False)`` per point followed by a union would give."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    times = np.ascontiguousarray(times, dtype=np.float64)
    if points.shape[0] == 0:
        return np.zeros(0, np.int64), np.zeros(0)
    pix, tf, fb = _path_pixels(points, times, int(nside), float(radius_rad))
    if fb.any():
        import healpy as hp

        idx = np.flatnonzero(fb)
        lists = [hp.query_disc(nside, points[i], radius_rad, inclusive=False).astype(np.int64) for i in idx]
        counts = np.array([x.size for x in lists], dtype=np.int64)
        p2 = np.concatenate([pix] + lists)
        t2 = np.concatenate([tf, np.repeat(times[idx], counts)])
        order = np.lexsort((t2, p2))
        p2, t2 = p2[order], t2[order]
        first = np.concatenate([[True], p2[1:] != p2[:-1]]) if p2.size else np.zeros(0, bool)
        pix, tf = p2[first], t2[first]
    return pix, tf


_INV_HALFPI = 2.0 / math.pi


@nb.njit(cache=True, inline="always")
def _fmodulo(v1, v2):
    if v1 >= 0:
        return v1 if v1 < v2 else np.fmod(v1, v2)  # exact, as C fmod
    tmp = np.fmod(v1, v2) + v2
    return 0.0 if tmp == v2 else tmp


@nb.njit(cache=True)
def _ang2pix_ring(nside, theta, phi, out):
    # T_Healpix_Base::ang2pix -> loc2pix, RING scheme, with HEALPix's arithmetic
    npix = 12 * nside * nside
    ncap = 2 * nside * (nside - 1)
    nl4 = 4 * nside
    for q in range(theta.size):
        th, ph = theta[q], phi[q]
        if not (th >= 0.0 and th <= math.pi) or ph != ph:
            out[q] = -1
            continue
        z = math.cos(th)
        have_sth = th < 0.01 or th > 3.14159 - 0.01
        sth = math.sin(th) if have_sth else 0.0
        za = abs(z)
        tt = _fmodulo(ph * _INV_HALFPI, 4.0)
        if za <= 2.0 / 3.0:
            temp1 = nside * (0.5 + tt)
            temp2 = nside * z * 0.75
            jp = np.int64(temp1 - temp2)
            jm = np.int64(temp1 + temp2)
            ir = nside + 1 + jp - jm
            kshift = 1 - (ir & 1)
            t1 = jp + jm - nside + kshift + 1 + nl4 + nl4
            ip = (t1 >> 1) & (nl4 - 1) if nside > 1 else (t1 >> 1) % nl4
            out[q] = ncap + (ir - 1) * nl4 + ip
        else:
            tp = tt - np.int64(tt)
            tmp = nside * math.sqrt(3 * (1 - za)) if (za < 0.99 or not have_sth) else nside * sth / math.sqrt((1.0 + za) / 3.0)
            jp = np.int64(tp * tmp)
            jm = np.int64((1.0 - tp) * tmp)
            ir = jp + jm + 1
            ip = np.int64(tt * ir)
            out[q] = 2 * ir * (ir - 1) + ip if z > 0 else npix - 2 * ir * (ir + 1) + ip
    return out


def ang2pix_lonlat(nside: int, lon_deg, lat_deg) -> np.ndarray:
    """``healpy.ang2pix(nside, lon_deg, lat_deg, lonlat=True)`` (RING) without importing healpy
    (1.5 s): the same conversion to (theta, phi) in numpy, then HEALPix's loc2pix compiled."""
    lon, lat = np.broadcast_arrays(np.asarray(lon_deg, dtype=np.float64), np.asarray(lat_deg, dtype=np.float64))
    theta, phi = np.pi / 2.0 - np.radians(lat), np.radians(lon)  # healpy.lonlat2thetaphi
    out = np.empty(theta.size, np.int64)
    _ang2pix_ring(int(nside), np.ascontiguousarray(theta).ravel(), np.ascontiguousarray(phi).ravel(), out)
    return out.reshape(theta.shape)


def nside2resol(nside: int) -> float:
    """``healpy.nside2resol(nside)`` [rad]: the square root of the pixel area."""
    return float(np.sqrt(np.pi / (3 * nside * nside)))
