"""On-disk cache of built climate grids, so a run starts in well under a second.

Building the reference climate costs ~2 s (the analytic circulation on 12 x 24 x 90 x 180
points, the slope winds from MOLA, the packing for the kernel and its SHA-256); reading it back
costs ~0.3 s. One file per (inputs, code version): the key hashes the terrain checksum, the
builder's arguments, the source of the modules that compute the grid and the numpy version, so
a change to any of them builds a new file instead of reusing a stale one.

Every array in the file carries its SHA-256, checked on every load; a file that fails (truncated,
altered, another format) is rebuilt, never trusted. The kernel's packed fields are stored with
their hash, which *is* :meth:`ClimateGrid.checksum`'s input, so the checksum a run records in its
provenance is the one computed without the cache (the validation computes it again). The
kernel's channels are stored once, in the packed fields; the grid read back holds them as views
of those, as a packed built grid does (:class:`ClimateGrid`): 131 MB for the reference climate,
not 224 MB (format ``TWCLIM01`` stored both).

Location: ``$TUMBLEWEED_CACHE_DIR``, else ``$TUMBLEWEED_CACHE`` (the terrain and MCD caches), else
``$XDG_CACHE_HOME/tumbleweed``, else ``~/.cache/tumbleweed``; under ``climate/``.
``TUMBLEWEED_ENV_CACHE=0`` turns the cache off.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import warnings
from pathlib import Path
from typing import Callable

import numpy as np

from .grid import KERNEL_CHANNELS, ClimateGrid, channel_views

__all__ = ["env_cache_dir", "cache_enabled", "cached_climate", "climate_key", "code_version", "FORMAT"]

#: File format tag (bump when the layout changes).
FORMAT = b"TWCLIM02"
_ALIGN = 64
_ARRAYS = ("ls_deg", "ut_h", "lat_deg", "lon_deg", "wind_east_ms", "wind_north_ms", "ln_density0", "temperature_k",
           "dust_opacity", "wind_sd_east_ms", "wind_sd_north_ms", "surface_sw_flux_wm2")
#: Modules whose source determines the cached grid (any edit changes the key).
_SOURCES = ("climate.py", "grid.py", "terrain.py", "cache.py", "../constants.py")


def env_cache_dir() -> Path:
    """Directory of the climate cache files (see the module docstring)."""
    for var in ("TUMBLEWEED_CACHE_DIR", "TUMBLEWEED_CACHE"):
        if os.environ.get(var):
            return Path(os.environ[var]).expanduser() / "climate"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "tumbleweed" / "climate"


def cache_enabled() -> bool:
    return os.environ.get("TUMBLEWEED_ENV_CACHE", "1").strip().lower() not in ("0", "false", "no", "off")


_CODE_VERSION: str | None = None


def code_version() -> str:
    """SHA-256 of the sources that compute the grid, plus the numpy version."""
    global _CODE_VERSION
    if _CODE_VERSION is None:
        h = hashlib.sha256(np.__version__.encode())
        here = Path(__file__).resolve().parent
        for name in _SOURCES:
            h.update(name.encode() + b"\0" + (here / name).read_bytes())
        _CODE_VERSION = h.hexdigest()
    return _CODE_VERSION


def climate_key(**inputs) -> str:
    """Cache key of a climate built from ``inputs`` (JSON-able) by the current code."""
    doc = json.dumps({"inputs": inputs, "code": code_version(), "format": FORMAT.decode()}, sort_keys=True)
    return hashlib.sha256(doc.encode()).hexdigest()


def _path(key: str) -> Path:
    return env_cache_dir() / f"climate-{key[:32]}.bin"


def _write(path: Path, key: str, grid: ClimateGrid) -> None:
    from ..output import atomic_path

    fields, geo, fields_sha = grid._packed()
    arrays, shared = [], {}
    views = dict(zip(KERNEL_CHANNELS, channel_views(fields)))
    for n in _ARRAYS:
        a = getattr(grid, n)
        if a is None:
            continue
        v = views.get(n)
        if v is not None and a.ctypes.data == v.ctypes.data and a.strides == v.strides and a.shape == v.shape:
            shared[n] = KERNEL_CHANNELS.index(n)  # a view of the packed fields: stored once, there
        else:
            arrays.append((n, a))
    arrays += [("_packed_fields", fields), ("_packed_geo", geo)]
    entries, off = [], 0
    for name, a in arrays:
        a = np.ascontiguousarray(a)
        sha = fields_sha if name == "_packed_fields" else hashlib.sha256(memoryview(a).cast("B")).hexdigest()
        entries.append({"name": name, "dtype": a.dtype.str, "shape": list(a.shape), "offset": off,
                        "nbytes": int(a.nbytes), "sha256": sha})
        off += -(-a.nbytes // _ALIGN) * _ALIGN
    # floats as hex: exact, and inf (uniform grids) survives JSON
    meta = {"key": key, "name": grid.name, "source": grid.source, "scale_height_m": float(grid.scale_height_m).hex(),
            "wind_factor": float(grid.wind_factor).hex(), "arrays": entries, "packed_channels": shared,
            "data_bytes": off}
    head = json.dumps(meta, sort_keys=True).encode()
    pre = FORMAT + struct.pack("<Q", len(head)) + head
    pad = -len(pre) % _ALIGN
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(pre + b"\0" * pad)
        for (name, a), e in zip(arrays, entries):
            f.write(memoryview(np.ascontiguousarray(a)).cast("B"))
            f.write(b"\0" * (-e["nbytes"] % _ALIGN))


def _read(path: Path, key: str) -> ClimateGrid | None:
    """The grid in ``path`` if it is complete, for ``key`` and every checksum matches; else None."""
    with open(path, "rb") as f:
        if f.read(len(FORMAT)) != FORMAT:
            return None
        (n,) = struct.unpack("<Q", f.read(8))
        if n > 1 << 24:
            return None
        meta = json.loads(f.read(n))
        if meta.get("key") != key:
            return None
        f.seek(-(len(FORMAT) + 8 + n) % _ALIGN, os.SEEK_CUR)
        buf = np.empty(int(meta["data_bytes"]), dtype=np.uint8)  # writable, like a freshly built grid
        if f.readinto(memoryview(buf)) != buf.size or f.read(1):
            return None
    arrays = {}
    for e in meta["arrays"]:
        raw = buf[e["offset"]:e["offset"] + e["nbytes"]]
        if raw.size != e["nbytes"] or hashlib.sha256(memoryview(raw)).hexdigest() != e["sha256"]:
            return None
        arrays[e["name"]] = raw.view(np.dtype(e["dtype"])).reshape(e["shape"])
    fields, geo = arrays.pop("_packed_fields"), arrays.pop("_packed_geo")
    views = channel_views(fields)
    for name, c in meta["packed_channels"].items():
        arrays[name] = views[c]
    grid = ClimateGrid(**arrays, name=meta["name"], source=meta["source"],
                       scale_height_m=float.fromhex(meta["scale_height_m"]),
                       wind_factor=float.fromhex(meta["wind_factor"]))
    # the packed kernel arrays and their hash, as ClimateGrid._packed would compute them (verified above)
    fsha = next(e["sha256"] for e in meta["arrays"] if e["name"] == "_packed_fields")
    object.__setattr__(grid, "_packed_cache", (fields, geo, fsha))
    return grid


def cached_climate(build: Callable[[], ClimateGrid], **inputs) -> ClimateGrid:
    """``build()``, or the grid a previous ``build()`` with the same ``inputs`` and code left in the
    cache (checksums verified). A missing, stale or corrupt file is (re)built and replaced; an
    unwritable cache directory only costs the build."""
    if not cache_enabled():
        return build()
    key = climate_key(**inputs)
    path = _path(key)
    if path.is_file():
        try:
            grid = _read(path, key)
        except (OSError, ValueError, KeyError, TypeError, StopIteration, struct.error):
            grid = None  # damaged: rebuilt below
        if grid is not None:
            return grid
    grid = build()
    try:
        _write(path, key, grid)
    except OSError as exc:
        warnings.warn(f"climate cache {path.parent} not writable ({exc}); building the climate on every run",
                      stacklevel=2)
    return grid
