"""Compiled JSON text of GeoJSON coordinates for :func:`sim_core.output.write_tracks_geojson`.

Positions rounded to 1e-5 deg are written from their integer count of 1e-5 deg, the way repr()
writes those doubles (see ``sim_core.output._coords_text``): a large run's tracks are tens of
millions of numbers, and json.dumps formats each through repr.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["format_coords", "track_coords"]


@nb.njit(cache=True)
def _digits(out, pos, v):
    # decimal digits of v >= 0
    if v == 0:
        out[pos] = 48
        return pos + 1
    n = 0
    w = v
    while w > 0:
        w //= 10
        n += 1
    for i in range(n - 1, -1, -1):
        out[pos + i] = 48 + v % 10
        v //= 10
    return pos + n

@nb.njit(cache=True)
def _number(out, pos, k, neg):
    if neg:
        out[pos] = 45  # '-'
        pos += 1
    a = -k if k < 0 else k
    if a == 0:
        out[pos] = 48
        out[pos + 1] = 46
        out[pos + 2] = 48
        return pos + 3
    if a < 10:  # repr switches to exponent notation below 1e-4: "5e-05"
        out[pos] = 48 + a
        for c in (101, 45, 48, 53):  # e-05
            pos += 1
            out[pos] = c
        return pos + 1
    pos = _digits(out, pos, a // 100000)
    out[pos] = 46  # '.'
    pos += 1
    frac = a % 100000
    if frac == 0:
        out[pos] = 48
        return pos + 1
    nd = 5
    while frac % 10 == 0:
        frac //= 10
        nd -= 1
    for i in range(nd - 1, -1, -1):
        out[pos + i] = 48 + frac % 10
        frac //= 10
    return pos + nd

@nb.njit(cache=True)
def format_coords(k, neg, lens, multi):
    """JSON text (uint8) of positions (k[2j], k[2j+1]) in pieces of ``lens`` positions: one
    ``[[x,y],...]`` list, or ``[[[x,y],...],...]`` when ``multi``."""
    out = np.empty(16 + 40 * k.size + 4 * lens.size, np.uint8)
    pos = 0
    if multi:
        out[pos] = 91
        pos += 1
    j = 0
    for p in range(lens.size):
        if p:
            out[pos] = 44
            pos += 1
        out[pos] = 91
        pos += 1
        for i in range(lens[p]):
            if i:
                out[pos] = 44
                pos += 1
            out[pos] = 91
            pos = _number(out, pos + 1, k[2 * j], neg[2 * j])
            out[pos] = 44
            pos = _number(out, pos + 1, k[2 * j + 1], neg[2 * j + 1])
            out[pos] = 93
            pos += 1
            j += 1
        out[pos] = 93
        pos += 1
    if multi:
        out[pos] = 93
        pos += 1
    return out[:pos]



@nb.njit(cache=True)
def track_coords(lat, lon, step):
    """One NaN-padded track row as the integer positions :func:`format_coords` writes: the
    finite fixes thinned to every ``step``-th (the last always), longitudes wrapped to
    [-180, 180), cut at the antimeridian and broken at pole crossings, rounded to 1e-5 deg,
    consecutive repeats dropped and one-point pieces doubled, in the same floating-point
    operations as ``sim_core.output._antimeridian_pieces`` and ``_coords_text`` (so the same
    text). Returns (k (2m,) int64, neg (2m,) bool, lens (pieces,) int64, exact): ``exact`` False
    where a rounded value is not its integer count of 1e-5 deg (the caller formats that track
    the slow way); no finite fix gives no pieces."""
    n = lat.shape[0]
    ok = np.empty(n, np.int64)
    nok = 0
    for i in range(n):
        if np.isfinite(lat[i]) and np.isfinite(lon[i]):
            ok[nok] = i
            nok += 1
    nk = 0
    keep = np.empty(nok + 1, np.int64)
    for j in range(0, nok, step):
        keep[nk] = ok[j]
        nk += 1
    if nok and keep[nk - 1] != ok[nok - 1]:
        keep[nk] = ok[nok - 1]
        nk += 1
    la = np.empty(nk)
    lo = np.empty(nk)
    for j in range(nk):
        la[j] = lat[keep[j]]
        lo[j] = (lon[keep[j]] + 180.0) % 360.0 - 180.0
    # raw pieces (lon, lat) with the crossing points, as _antimeridian_pieces builds them
    px = np.empty(nk + 2 * nk)
    py = np.empty(nk + 2 * nk)
    plen = np.empty(nk + 1, np.int64)
    npc = 0
    m = 0
    cur = 0  # positions in the current piece
    short = edge = y = 0.0
    for i in range(nk):
        if i < nk - 1:
            d = lo[i + 1] - lo[i]
            short = (d + 180.0) % 360.0 - 180.0
            pole = abs(short) >= 90.0
            cross = abs(d) > 180.0 and not pole
        else:
            pole = False
            cross = False
        px[m] = lo[i]
        py[m] = la[i]
        m += 1
        cur += 1
        if pole or cross:
            if cross:
                edge = 180.0 if short > 0 else -180.0
                y = la[i] + (edge - lo[i]) / short * (la[i + 1] - la[i])
                px[m] = edge
                py[m] = y
                m += 1
                cur += 1
            plen[npc] = cur
            npc += 1
            cur = 0
            if cross:
                px[m] = -edge
                py[m] = y
                m += 1
                cur += 1
    if nk:
        plen[npc] = cur
        npc += 1
    # rounding (np.round(x, 5): rint(x * 1e5) / 1e5), repeats dropped, one-point pieces doubled
    k = np.empty(2 * (m + npc), np.int64)
    neg = np.empty(2 * (m + npc), np.bool_)
    lens = np.empty(npc, np.int64)
    exact = True
    q = 0
    src = 0
    for p in range(npc):
        cnt = 0
        prx = 0.0
        pry = 0.0
        for _ in range(plen[p]):
            rx = np.rint(px[src] * 100000.0) / 100000.0
            ry = np.rint(py[src] * 100000.0) / 100000.0
            src += 1
            if cnt and rx == prx and ry == pry:
                continue
            kx = np.rint(rx * 100000.0)
            ky = np.rint(ry * 100000.0)
            if not (abs(kx) < 1e12 and abs(ky) < 1e12 and kx / 100000.0 == rx and ky / 100000.0 == ry):
                exact = False
            k[2 * q] = np.int64(kx)
            k[2 * q + 1] = np.int64(ky)
            neg[2 * q] = np.signbit(rx)
            neg[2 * q + 1] = np.signbit(ry)
            prx = rx
            pry = ry
            q += 1
            cnt += 1
        if cnt == 1:  # a LineString needs two positions
            k[2 * q] = k[2 * q - 2]
            k[2 * q + 1] = k[2 * q - 1]
            neg[2 * q] = neg[2 * q - 2]
            neg[2 * q + 1] = neg[2 * q - 1]
            q += 1
            cnt = 2
        lens[p] = cnt
    return k[:2 * q], neg[:2 * q], lens, exact
