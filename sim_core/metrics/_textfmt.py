"""Compiled JSON text of GeoJSON coordinates for :func:`sim_core.output.write_tracks_geojson`.

Positions rounded to 1e-5 deg are written from their integer count of 1e-5 deg, the way repr()
writes those doubles (see ``sim_core.output._coords_text``): a large run's tracks are tens of
millions of numbers, and json.dumps formats each through repr.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["format_coords"]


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

