"""Result writers: JSON summaries, CF-1.8 trajectory NetCDF files and track maps.

Every writer is atomic (:func:`atomic_path`, the package's one atomic writer): the content
goes to a temporary file in the target directory, which is fsync'ed, given normal permissions
(``0o666 & ~umask``) and then moved over the target with :func:`os.replace`.  On any exception
the temporary file is removed, so a failed write never leaves a partial result, and a
pre-existing file at the target path is left untouched.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import json
import math
import os
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "DEFAULT_TIME_EPOCH",
    "atomic_path",
    "atomic_write_bytes",
    "iso8601_duration",
    "MOLA_SPHERE_RADIUS_M",
    "plot_track_map",
    "plot_coverage_map",
    "plot_metrics_panels",
    "warm_up",
    "map_region",
    "split_track_segments",
    "tracks_geojson",
    "write_json",
    "write_tracks_geojson",
    "write_trajectories_netcdf",
]

#: Nominal reference epoch of the CF time axis when no real start date is given.
DEFAULT_TIME_EPOCH = "2000-01-01 00:00:00"
_RESERVED_ATTRS = ("Conventions", "featureType")
_PerVar = Mapping[str, tuple[ArrayLike, str, str]]


def _file_mode() -> int:
    """Mode a plain ``open()`` would give a new file: 0o666 less the process umask."""
    try:  # Linux >= 4.7 reports the umask without changing it (os.umask would, for all threads)
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return 0o666 & ~int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o077)  # the strict value for the instant it is set
    os.umask(mask)
    return 0o666 & ~mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[str]:
    """Yield a temporary path next to ``path``; on success move it onto ``path``.

    The one atomic writer of the package: the caller writes the whole file at the temporary
    path (any library, any way); on leaving the block the file is fsync'ed, given the mode a
    plain ``open()`` would give (``0o666 & ~umask``, 0644 under the usual umask 022, not the
    0600 of :func:`tempfile.mkstemp`) and moved over ``path`` with :func:`os.replace`. On any
    exception the temporary file is removed and a file already at ``path`` is left untouched.
    """
    target = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, _file_mode())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    with contextlib.suppress(OSError):  # persist the rename itself (POSIX only)
        dfd = os.open(target.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


_atomic_path = atomic_path  # the name used before it was public


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically, with normal permissions (see :func:`atomic_path`)."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(data)


def _jsonable(obj: Any) -> Any:
    """Recursively convert numpy / dataclass / Path objects; non-finite floats to None."""
    t = type(obj)
    if t is float:
        return obj if math.isfinite(obj) else None
    if t is int or t is str or t is bool or obj is None:
        return obj
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        obj = dataclasses.asdict(obj)
    if isinstance(obj, Mapping):
        return {str(_jsonable(k)): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind in "biu":  # tolist() gives plain ints / bools: nothing to convert
            return obj.tolist()
        if obj.dtype.kind == "f" and np.isfinite(obj).all():
            return obj.tolist()
        obj = obj.tolist()
    if isinstance(obj, (list, tuple)):
        return _jsonable_seq(obj)
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _jsonable_seq(seq) -> list:
    # the per-rover lists of a 10 000-rover run hold ~10^6 numbers: plain ones inline, no recursion
    out = []
    append = out.append
    isfinite = math.isfinite
    for v in seq:
        t = type(v)
        if t is float:
            append(v if isfinite(v) else None)
        elif t is int or t is str or t is bool or v is None:
            append(v)
        else:
            append(_jsonable(v))
    return out


def write_json(path: str | os.PathLike[str], obj: Any) -> None:
    """Write ``obj`` as strict JSON (indent 2, sorted keys), atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Target file.
    obj : Any
        JSON-like structure; numpy scalars/arrays, dataclasses and paths are
        converted, NaN and +/-inf become ``null``.
    """
    text = json.dumps(_jsonable(obj), indent=2, sort_keys=True, allow_nan=False) + "\n"
    with _atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)


def _attr_value(name: str, value: Any) -> Any:
    """Validate/convert one global attribute value for netCDF4."""
    if isinstance(value, (bool, np.bool_)):
        return np.int8(value)
    if isinstance(value, (str, int, float, np.integer, np.floating)):
        return value
    if isinstance(value, (Mapping, list, tuple)):
        return json.dumps(_jsonable(value), sort_keys=True, allow_nan=False)
    raise TypeError(f"global attribute {name!r}: unsupported type {type(value).__name__}")


#: Radius of the Mars reference sphere of the MOLA products [m] (IAU 2000 Mars sphere, MEGDR
#: A_AXIS_RADIUS 3396.19 km): the CRS of the written latitudes/longitudes.
MOLA_SPHERE_RADIUS_M = 3396190.0
_MARS_CRS_WKT = (
    'GEOGCRS["Mars (2015) - Sphere / Ocentric",DATUM["Mars (2015) - Sphere",'
    'ELLIPSOID["Mars (2015) - Sphere",3396190,0,LENGTHUNIT["metre",1]]],'
    'PRIMEM["Reference Meridian",0,ANGLEUNIT["degree",0.0174532925199433]],'
    'CS[ellipsoidal,2],AXIS["geodetic latitude (Lat)",north,ORDER[1],ANGLEUNIT["degree",0.0174532925199433]],'
    'AXIS["geodetic longitude (Lon)",east,ORDER[2],ANGLEUNIT["degree",0.0174532925199433]],'
    'ID["IAU",49900,2015]]'
)


def iso8601_duration(seconds: float) -> str:
    """ISO 8601 duration of ``seconds`` [s], e.g. ``"P82DT4H13M20S"``, ``"PT10M"``, ``"PT0.5S"``.

    Days are exact 86400 s days (as in ``time_coverage_duration``); seconds keep up to
    millisecond precision.
    """
    if not (math.isfinite(seconds) and seconds >= 0):
        raise ValueError(f"duration must be finite and >= 0, got {seconds!r} s")
    ms = round(seconds * 1000.0)
    days, ms = divmod(ms, 86_400_000)
    hours, ms = divmod(ms, 3_600_000)
    minutes, ms = divmod(ms, 60_000)
    sec = f"{ms // 1000}" + (f".{ms % 1000:03d}".rstrip("0") if ms % 1000 else "")
    clock = "".join(f"{v}{u}" for v, u in ((hours, "H"), (minutes, "M")) if v) + (f"{sec}S" if ms else "")
    out = "P" + (f"{days}D" if days else "") + (f"T{clock}" if clock else "")
    return out if out != "P" else "PT0S"


def _utc(start_utc: str) -> _dt.datetime:
    start = _dt.datetime.fromisoformat(start_utc.replace("Z", "+00:00"))
    return start.astimezone(_dt.timezone.utc) if start.tzinfo is not None else start.replace(tzinfo=_dt.timezone.utc)


def _iso(t: _dt.datetime) -> str:
    """``YYYY-MM-DDTHH:MM:SS[.fff]Z`` (milliseconds only when not whole)."""
    ms = round(t.microsecond / 1000)
    t = t.replace(microsecond=0) + _dt.timedelta(milliseconds=ms)
    return t.strftime("%Y-%m-%dT%H:%M:%S") + (f".{t.microsecond // 1000:03d}" if t.microsecond else "") + "Z"


def write_trajectories_netcdf(
    path: str | os.PathLike[str],
    *,
    time_s: ArrayLike,
    lat_deg: ArrayLike,
    lon_deg: ArrayLike,
    rover_id: ArrayLike,
    per_rover: _PerVar,
    global_attrs: Mapping[str, Any],
    per_obs: _PerVar | None = None,
    start_utc: str | None = None,
    start_mars_year: int | None = None,
    start_ls_deg: float | None = None,
    standard_names: Mapping[str, str] | None = None,
) -> None:
    """Write rover tracks as a CF-1.8 DSG file (featureType trajectory), atomically.

    Uses the *incomplete multidimensional array* representation: dimensions
    ``trajectory`` and ``obs``; ``lat``/``lon``/``time`` are ``(trajectory, obs)``
    and are NaN (``_FillValue``) after each rover's last valid fix.  Every ``per_obs``
    variable names them in ``coordinates`` (so xarray makes them coordinates) and refers to
    the grid mapping ``crs``: latitude/longitude on the MOLA Mars sphere
    (:data:`MOLA_SPHERE_RADIUS_M`, planetocentric, east-positive).

    Time: CF requires ``<unit> since <date>``, so ``time`` is written as
    ``seconds since <start_utc>``: the values are the elapsed seconds of the run, and
    the start's UTC, Mars year and Ls are attributes of ``time`` and global
    attributes.  Without ``start_utc`` the nominal epoch :data:`DEFAULT_TIME_EPOCH` is used
    (documented in the variable ``comment``).  ``time_coverage_duration`` is an ISO 8601
    duration (:func:`iso8601_duration`).

    Parameters
    ----------
    path : str or os.PathLike
        Target ``.nc`` file (NETCDF4 format, zlib + shuffle).
    time_s : array_like, shape (n_obs,)
        Output times [s] since simulation start, strictly increasing.
    lat_deg, lon_deg : array_like, shape (n_rovers, n_obs)
        Planetocentric latitude [deg N] and east longitude [deg E]; NaN padding.
    rover_id : array_like of int, shape (n_rovers,)
        Rover identifiers (``trajectory`` variable, ``cf_role = trajectory_id``).
    per_rover : mapping
        ``name -> (values (n_rovers,), units, long_name)`` instance variables.
    global_attrs : mapping
        Extra global attributes (str/number; mappings/lists are JSON-encoded).
        May override ``title``/``history``/``source``, not ``Conventions``/``featureType``.
    per_obs : mapping, optional
        ``name -> (values (n_rovers, n_obs), units, long_name)`` data variables,
        written with ``coordinates = "time lat lon"`` and ``grid_mapping = "crs"``.
    start_utc : str, optional
        ISO-8601 UTC date/time of simulation start, e.g. ``"2030-05-01T12:00:00"``.
    start_mars_year : int, optional
        Mars year of the start (Clancy et al.) [-], written as an attribute.
    start_ls_deg : float, optional
        Areocentric solar longitude at the start [deg], written as an attribute.
    standard_names : mapping, optional
        ``variable name -> CF standard_name`` for ``per_rover``/``per_obs`` variables.

    Raises
    ------
    ValueError
        On inconsistent shapes (the message names the offending variable).
    """
    t = np.asarray(time_s, dtype=np.float64)
    lat = np.asarray(lat_deg, dtype=np.float32)
    lon = np.asarray(lon_deg, dtype=np.float32)
    ids = np.asarray(rover_id)
    if t.ndim != 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError("time_s must be 1-D, finite and strictly increasing")
    shape = (ids.size, t.size)
    for name, arr in (("lat_deg", lat), ("lon_deg", lon)):
        if arr.shape != shape:
            raise ValueError(f"{name} has shape {arr.shape}, expected {shape}")
    if ids.ndim != 1 or not np.issubdtype(ids.dtype, np.integer) or np.any(np.abs(ids) >= 2**31 - 1):
        raise ValueError("rover_id must be a 1-D array of int32-range integers")
    epoch, start_attrs = DEFAULT_TIME_EPOCH, {}
    if start_utc is not None:
        try:
            start = _utc(start_utc)
        except ValueError as exc:
            raise ValueError(f"start_utc is not an ISO 8601 date: {start_utc!r}") from exc
        epoch = _iso(start).rstrip("Z").replace("T", " ")
        start_attrs["start_utc"] = _iso(start)
        if t.size:
            start_attrs["time_coverage_start"] = _iso(start + _dt.timedelta(seconds=float(t[0])))
            start_attrs["time_coverage_end"] = _iso(start + _dt.timedelta(seconds=float(t[-1])))
    if start_mars_year is not None:
        start_attrs["start_mars_year"] = np.int32(start_mars_year)
    if start_ls_deg is not None:
        start_attrs["start_ls_deg"] = float(start_ls_deg)
    std = dict(standard_names or {})
    valid = np.isfinite(lat) & np.isfinite(lon)
    n_valid = np.where(valid.any(axis=1), shape[1] - np.argmax(valid[:, ::-1], axis=1), 0)
    time2d = np.where(np.arange(shape[1]) < n_valid[:, None], t, np.nan)
    # level 1: on the default run 0.49 s against level 4's 0.70-0.94 s, for a file 8 % larger
    # (6.1 against 5.7 MB); the values are the same (lossless)
    comp = {"zlib": True, "shuffle": True, "complevel": 1}
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")

    import netCDF4

    with _atomic_path(path) as tmp, netCDF4.Dataset(tmp, "w", format="NETCDF4") as ds:
        ds.createDimension("trajectory", shape[0])
        ds.createDimension("obs", shape[1])
        v = ds.createVariable("crs", "i4")
        v.setncatts({"grid_mapping_name": "latitude_longitude", "earth_radius": MOLA_SPHERE_RADIUS_M,
                     "semi_major_axis": MOLA_SPHERE_RADIUS_M, "inverse_flattening": 0.0,
                     "longitude_of_prime_meridian": 0.0, "reference_ellipsoid_name": "Mars (2015) - Sphere",
                     "horizontal_datum_name": "Mars (2015) - Sphere", "prime_meridian_name": "Reference Meridian",
                     "crs_wkt": _MARS_CRS_WKT,
                     "comment": "Mars sphere of the MOLA products (planetocentric latitude, east longitude); "
                                "earth_radius is CF's name for the body's radius"})
        v.assignValue(0)
        v = ds.createVariable("trajectory", "i4", ("trajectory",), **comp)
        v.setncatts({"cf_role": "trajectory_id", "long_name": "rover identifier"})
        v[:] = ids
        v = ds.createVariable("time", "f8", ("trajectory", "obs"), fill_value=np.nan, **comp)
        v.setncatts({"standard_name": "time", "long_name": "time since the start of the run",
                     "units": f"seconds since {epoch}", "calendar": "standard", "axis": "T",
                     "comment": "elapsed time since simulation start"
                     + ("" if start_utc else f" (nominal epoch {epoch}, not a real date)"),
                     **{k: v_ for k, v_ in start_attrs.items() if k.startswith("start_")}})
        v[:] = time2d
        for name, arr, sname, units, axis in (("lat", lat, "latitude", "degrees_north", "Y"),
                                              ("lon", lon, "longitude", "degrees_east", "X")):
            v = ds.createVariable(name, "f4", ("trajectory", "obs"), fill_value=np.float32(np.nan), **comp)
            v.setncatts({"standard_name": sname, "long_name": f"planetocentric {sname}", "units": units,
                         "axis": axis})
            v[:] = arr
        for group, dims, coords in ((per_rover, ("trajectory",), None),
                                    (per_obs or {}, ("trajectory", "obs"), "time lat lon")):
            for name, (values, units, long_name) in group.items():
                arr = np.asarray(values)
                if arr.shape != shape[: len(dims)]:
                    raise ValueError(f"variable {name!r} has shape {arr.shape}, expected {shape[:len(dims)]}")
                if arr.dtype == np.bool_:
                    arr = arr.astype(np.int8)
                fill = np.nan if np.issubdtype(arr.dtype, np.floating) else None
                v = ds.createVariable(name, arr.dtype, dims, fill_value=fill, **comp)
                v.setncatts({"units": units, "long_name": long_name})
                if name in std:
                    v.standard_name = std[name]
                if coords:
                    v.setncatts({"coordinates": coords, "grid_mapping": "crs"})
                v[:] = arr
        attrs: dict[str, Any] = {
            "title": "Tumbleweed rover swarm trajectories",
            "source": "tumbleweed-swarm Monte Carlo simulator (sim_core)",
            "history": f"{now} created by sim_core.output.write_trajectories_netcdf",
            "time_coverage_duration": iso8601_duration(float(t[-1] - t[0])) if t.size else "PT0S",
            **start_attrs,
        }
        if t.size > 1:
            attrs["time_coverage_resolution"] = iso8601_duration(float(np.median(np.diff(t))))
        for key, value in global_attrs.items():
            if key in _RESERVED_ATTRS:
                raise ValueError(f"global attribute {key!r} is reserved")
            attrs[key] = _attr_value(key, value)
        ds.setncatts({"Conventions": "CF-1.8", "featureType": "trajectory", **attrs})


def split_track_segments(
    lat: ArrayLike, lon: ArrayLike, max_dlon_deg: float = 90.0, lon_min_deg: float = 0.0
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Split one track into drawable pieces for an equirectangular map.

    Longitudes are wrapped to [lon_min_deg, lon_min_deg + 360) (default [0, 360)).  The track is broken at NaNs and where
    consecutive fixes differ by more than ``max_dlon_deg`` in longitude: a wrap
    across 0/360 (jump ~360) or a pole crossing (jump ~180, which a "> 180"
    rule would miss half of the time).

    Parameters
    ----------
    lat, lon : array_like, shape (n,)
        Latitude [deg N] and longitude [deg E] of one track.
    max_dlon_deg : float
        Longitude jump [deg] above which the line is broken.
    lon_min_deg : float
        West edge of the map's longitude frame [deg E].

    Returns
    -------
    list of (ndarray, ndarray)
        ``(lat, lon)`` pieces with at least one point each.
    """
    la = np.asarray(lat, dtype=np.float64).ravel()
    lo = lon_min_deg + np.mod(np.asarray(lon, dtype=np.float64).ravel() - lon_min_deg, 360.0)
    ok = np.isfinite(la) & np.isfinite(lo)
    brk = np.zeros(la.size, dtype=bool)
    brk[1:] = ~ok[:-1] | (np.abs(np.diff(lo)) > max_dlon_deg)
    pieces = []
    for idx in np.split(np.arange(la.size), np.flatnonzero(brk)):
        idx = idx[ok[idx]]
        if idx.size:
            pieces.append((la[idx], lo[idx]))
    return pieces


def _antimeridian_pieces(la: np.ndarray, lo: np.ndarray) -> list[np.ndarray]:
    """One track (finite fixes) as GeoJSON line pieces, arrays ``(n, 2)`` of [lon, lat] in
    [-180, 180] deg E: cut at the antimeridian (the crossing point interpolated onto both +180
    and -180, RFC 7946 section 3.1.9) and broken where a step jumps by 90 deg or more in longitude
    (a pole crossing). Positions are rounded to 1e-5 deg and consecutive repeats dropped (a parked
    rover is one point)."""
    lo = (np.asarray(lo, dtype=np.float64) + 180.0) % 360.0 - 180.0
    la = np.asarray(la, dtype=np.float64)
    if lo.size == 0:
        return []
    d = np.diff(lo)
    short = (d + 180.0) % 360.0 - 180.0  # shortest signed step
    pole = np.abs(short) >= 90.0
    cross = (np.abs(d) > 180.0) & ~pole
    pieces, start, head = [], 0, None
    for i in np.flatnonzero(pole | cross):  # breaks are rare: a loop over them only
        body = np.column_stack((lo[start:i + 1], la[start:i + 1]))
        if head is not None:
            body = np.vstack((head, body))
        head = None
        if cross[i]:
            edge = 180.0 if short[i] > 0 else -180.0
            y = la[i] + (edge - lo[i]) / short[i] * (la[i + 1] - la[i])
            body = np.vstack((body, [edge, y]))
            head = np.array([[-edge, y]])
        pieces.append(body)
        start = i + 1
    body = np.column_stack((lo[start:], la[start:]))
    pieces.append(body if head is None else np.vstack((head, body)))
    out = []
    for piece in pieces:
        piece = np.round(piece, 5)
        keep = np.r_[True, np.any(piece[1:] != piece[:-1], axis=1)]
        out.append(piece[keep])
    return out


def tracks_geojson(
    *,
    lat_deg: ArrayLike,
    lon_deg: ArrayLike,
    rover_id: ArrayLike,
    distance_km: ArrayLike,
    lifetime_sols: ArrayLike,
    max_points_per_track: int | None = 2000,
    properties: Mapping[str, Any] | None = None,
    _coords_as_text: bool = False,
) -> dict[str, Any]:
    """Rover tracks as a GeoJSON FeatureCollection (RFC 7946), one Feature per rover.

    Each Feature's geometry is a ``LineString`` of ``[lon, lat]`` [deg E in -180..180, deg N],
    or a ``MultiLineString`` where the track crosses the antimeridian (cut there, RFC 7946
    section 3.1.9) or a pole; a rover that never moved is a one-point ``LineString`` with
    the point twice.  Properties: ``rover`` (id), ``distance_km`` [km] and ``lifetime_sols``
    [sol].  Coordinates are on the Mars sphere (planetocentric; the collection's ``crs_wkt``
    says so), rounded to 1e-5 deg (0.6 m).

    Parameters
    ----------
    lat_deg, lon_deg : array_like, shape (n_rovers, n_obs)
        Tracks [deg N, deg E], NaN-padded.
    rover_id : array_like of int, shape (n_rovers,)
        Rover identifiers.
    distance_km : array_like, shape (n_rovers,)
        Distance travelled [km] (from the simulation, not from the drawn line).
    lifetime_sols : array_like, shape (n_rovers,)
        Mobile lifetime [sol].
    max_points_per_track : int or None
        Keep every k-th fix (the first and last always) so that a track has at most about this
        many; ``None`` keeps every fix.
    properties : mapping, optional
        Extra collection-level members (e.g. seed, parameters).
    """
    lats, lons = np.atleast_2d(np.asarray(lat_deg, dtype=np.float64)), np.atleast_2d(np.asarray(lon_deg, dtype=np.float64))
    ids, dist, life = np.asarray(rover_id).ravel(), np.asarray(distance_km, float).ravel(), np.asarray(lifetime_sols, float).ravel()
    if lats.shape != lons.shape:
        raise ValueError(f"lon_deg has shape {lons.shape}, expected {lats.shape} (as lat_deg)")
    for name, arr in (("rover_id", ids), ("distance_km", dist), ("lifetime_sols", life)):
        if arr.size != lats.shape[0]:
            raise ValueError(f"{name} has {arr.size} values, expected {lats.shape[0]} (one per rover)")
    if max_points_per_track is not None and max_points_per_track < 2:
        raise ValueError(f"max_points_per_track must be >= 2 or None, got {max_points_per_track}")
    step = 1 if max_points_per_track is None else max(1, math.ceil(lats.shape[1] / max_points_per_track))
    if _coords_as_text:
        from .metrics._textfmt import format_coords, track_coords  # compiled (numba), imported on use
    features = []
    for r in range(lats.shape[0]):
        geom: dict[str, Any] | None
        if _coords_as_text:
            # write_tracks_geojson: the whole track to JSON text in two compiled calls, the same
            # text as the lists below (tests/test_metrics_speed.py compares them byte for byte)
            k, neg, lens, exact = track_coords(lats[r], lons[r], step)
            if exact:
                text = _CoordsText(format_coords(k, neg, lens, lens.size > 1).tobytes().decode("ascii")) \
                    if lens.size else None
                geom = None if text is None else {"type": "LineString" if lens.size == 1 else "MultiLineString",
                                                  "coordinates": text}
                features.append(_feature(ids[r], geom, dist[r], life[r]))
                continue
        ok = np.flatnonzero(np.isfinite(lats[r]) & np.isfinite(lons[r]))
        keep = np.unique(np.r_[ok[::step], ok[-1:]]) if ok.size else ok
        arrs = [p if len(p) > 1 else np.vstack((p, p))  # a LineString needs two positions
                for p in _antimeridian_pieces(lats[r, keep], lons[r, keep])]
        text = _coords_text(arrs, len(arrs) > 1) if _coords_as_text and arrs else None
        pieces = [p.tolist() for p in arrs] if text is None else None
        if not arrs:
            geom = None  # no valid fix at all
        elif len(arrs) == 1:
            geom = {"type": "LineString", "coordinates": text if text is not None else pieces[0]}
        else:
            geom = {"type": "MultiLineString", "coordinates": text if text is not None else pieces}
        features.append(_feature(ids[r], geom, dist[r], life[r]))
    doc = {"type": "FeatureCollection", "planet": "Mars", "crs_wkt": _MARS_CRS_WKT, **_jsonable(dict(properties or {})),
           "features": features}
    return doc


def _feature(rover_id, geom: dict | None, distance_km: float, lifetime_sols: float) -> dict[str, Any]:
    return {"type": "Feature", "id": int(rover_id), "geometry": geom,
            "properties": {"rover": int(rover_id), "distance_km": _jsonable(float(distance_km)),
                           "lifetime_sols": _jsonable(float(lifetime_sols))}}


def write_tracks_geojson(
    path: str | os.PathLike[str],
    *,
    lat_deg: ArrayLike,
    lon_deg: ArrayLike,
    rover_id: ArrayLike,
    distance_km: ArrayLike,
    lifetime_sols: ArrayLike,
    max_points_per_track: int | None = 2000,
    properties: Mapping[str, Any] | None = None,
) -> None:
    """Write :func:`tracks_geojson` to ``path`` (compact JSON), atomically; same arguments."""
    doc = tracks_geojson(lat_deg=lat_deg, lon_deg=lon_deg, rover_id=rover_id, distance_km=distance_km,
                         lifetime_sols=lifetime_sols, max_points_per_track=max_points_per_track,
                         properties=properties, _coords_as_text=True)
    text = _dumps_with_coords(doc)
    with _atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)


#: Stands for a geometry's coordinates in the document handed to json.dumps (see _dumps_with_coords).
_COORDS_MARK = "\x00tw-coords\x00"


def _dumps_with_coords(doc: dict) -> str:
    """``json.dumps(doc, separators=(",", ":"))`` of a :func:`tracks_geojson` document whose
    coordinates were formatted by :func:`_coords_text`: each ``_CoordsText`` goes into the text
    where json.dumps put its mark, so the output is the same bytes as dumping the lists."""
    marks = []
    for f in doc["features"]:
        g = f["geometry"]
        if g is not None and isinstance(g["coordinates"], _CoordsText):
            marks.append(g["coordinates"])
            g["coordinates"] = _COORDS_MARK
    text = json.dumps(doc, separators=(",", ":"), allow_nan=False)  # plain Python values already
    if not marks:
        return text
    quoted = json.dumps(_COORDS_MARK)
    parts = text.split(quoted)
    if len(parts) != len(marks) + 1:  # the mark also occurs elsewhere (a property): the slow way
        for f, m in zip((f for f in doc["features"] if f["geometry"] is not None
                         and f["geometry"]["coordinates"] == _COORDS_MARK), marks):
            f["geometry"]["coordinates"] = json.loads(m)
        return json.dumps(doc, separators=(",", ":"), allow_nan=False)
    out = [parts[0]]
    for m, rest in zip(marks, parts[1:]):
        out.append(m)
        out.append(rest)
    return "".join(out)


class _CoordsText(str):
    """JSON text of a geometry's coordinates, already formatted."""


def _coords_text(pieces: list[np.ndarray], multi: bool) -> _CoordsText | None:
    """The JSON text json.dumps writes for ``[p.tolist() for p in pieces]`` (``multi``) or
    ``pieces[0].tolist()``, for pieces rounded to 1e-5 deg; None when a value is not one that the
    integer formatting reproduces (then the caller dumps the lists).

    A value x = np.round(v, 5) is the double nearest to k / 10^5 (k an integer), and repr(x), which
    json.dumps writes, is the shortest decimal that reads back as x: k / 10^5 written out, trailing
    zeros dropped (``12.5``, ``-0.0``, ``3.0``; ``5e-05`` below 1e-4). Formatting k in a compiled
    loop costs a fiftieth of repr per value; tracks are most of a large run's output."""
    cat = np.concatenate(pieces) if len(pieces) > 1 else pieces[0]
    k = np.rint(cat * 1e5)
    if not (np.all(np.abs(k) < 1e12) and np.array_equal(k / 1e5, cat)):
        return None
    lens = np.array([len(p) for p in pieces], dtype=np.int64)
    buf = _format_coords(k.astype(np.int64).ravel(), np.signbit(cat).ravel(), lens, multi)
    return _CoordsText(buf.tobytes().decode("ascii"))


def _format_coords(k, neg, lens, multi):
    from .metrics._textfmt import format_coords  # compiled (numba), imported on first use

    return format_coords(k, neg, lens, bool(multi))


def map_region(
    lat_deg: ArrayLike, lon_deg: ArrayLike, *, margin: float = 0.15, min_span_deg: float = 1.0,
    max_lon_span_deg: float = 90.0, max_lat_span_deg: float = 60.0,
) -> tuple[float, float, float, float] | None:
    """The box ``(lon_min, lon_max, lat_min, lat_max)`` [deg E, deg N] around every finite fix, or
    ``None`` when it is too large to be worth a regional map (then draw the globe).

    Longitudes are cyclic: the box is the shortest arc holding all of them (it may start west of
    0 E, e.g. ``(-12.0, 8.0, ...)``).  ``margin`` is added on each side as a fraction of the span;
    spans are at least ``min_span_deg``, and the box's height and width are balanced (at the
    box's latitude) so that it fills a map.
    """
    la, lo = np.asarray(lat_deg, dtype=float).ravel(), np.asarray(lon_deg, dtype=float).ravel()
    ok = np.isfinite(la) & np.isfinite(lo)
    if not ok.any():
        return None
    la, lo = la[ok], np.sort(np.mod(lo[ok], 360.0))
    gaps = np.diff(np.r_[lo, lo[0] + 360.0])
    k = int(np.argmax(gaps))  # the box starts after the widest empty arc
    west = lo[(k + 1) % lo.size]
    span_lon = 360.0 - gaps[k]
    west = west - 360.0 if west + span_lon > 360.0 else west
    lat_min, lat_max = float(la.min()), float(la.max())
    if span_lon > max_lon_span_deg or lat_max - lat_min > max_lat_span_deg:
        return None
    cos_lat = max(math.cos(math.radians(0.5 * (lat_min + lat_max))), 0.05)
    w = max(span_lon, min_span_deg) * (1 + 2 * margin)
    h = max(lat_max - lat_min, min_span_deg) * (1 + 2 * margin)
    # as wide (in km) as the figure's map box: 1.9 times its height
    w = max(w, 1.9 * h / cos_lat)
    h = max(h, w * cos_lat / 1.9)
    if w > 2 * max_lon_span_deg or h > 2 * max_lat_span_deg:  # balanced, it is nearly the globe
        return None
    c_lon, c_lat = west + 0.5 * span_lon, 0.5 * (lat_min + lat_max)
    lat_lo, lat_hi = c_lat - h / 2, c_lat + h / 2
    if lat_lo < -90.0:
        lat_lo, lat_hi = -90.0, min(90.0, -90.0 + h)
    if lat_hi > 90.0:
        lat_lo, lat_hi = max(-90.0, 90.0 - h), 90.0
    return (float(c_lon - w / 2), float(c_lon + w / 2), float(lat_lo), float(lat_hi))


def _relief_image(h, lat0_deg, dlat_deg, lon0_deg, dlon_deg, region):
    """(image rows N->S, imshow extent) of a height grid for the whole globe (0-360 E) or ``region``."""
    h = np.asarray(h)
    if dlat_deg > 0:  # normalise to rows N->S, columns W->E
        h, lat0_deg, dlat_deg = h[::-1], lat0_deg + (h.shape[0] - 1) * dlat_deg, -dlat_deg
    if dlon_deg < 0:
        h, lon0_deg, dlon_deg = h[:, ::-1], lon0_deg + (h.shape[1] - 1) * dlon_deg, -dlon_deg
    n_lat, n_lon = h.shape
    if region is None:
        if abs(n_lon * dlon_deg - 360.0) < 0.5 * dlon_deg:  # global grid: start at 0 E
            centres = np.mod(lon0_deg + dlon_deg * np.arange(n_lon), 360.0)
            k = int(np.argmin(centres))
            h, lon0_deg = np.roll(h, -k, axis=1), centres[k]
        else:
            lon0_deg = lon0_deg % 360.0
        rows, j = np.arange(n_lat), np.arange(h.shape[1])
    else:
        w, e, s_, n_ = region
        j = np.arange(math.floor((w - lon0_deg) / dlon_deg) - 1, math.ceil((e - lon0_deg) / dlon_deg) + 2)
        if abs(n_lon * dlon_deg - 360.0) >= 0.5 * dlon_deg:  # a regional grid: only what it holds
            j = j[(j >= 0) & (j < n_lon)]
        lo_row = max(0, math.floor((lat0_deg - n_) / -dlat_deg) - 1)
        hi_row = min(n_lat - 1, math.ceil((lat0_deg - s_) / -dlat_deg) + 1)
        rows = np.arange(lo_row, hi_row + 1)
        if j.size == 0 or rows.size == 0:
            return None, None
    step = max(1, math.ceil(max(j.size, rows.size / 2) / 1440))
    j, rows = j[::step], rows[::step]
    img = np.asarray(h[rows[0]:rows[-1] + 1:step][:, np.mod(j, n_lon)], dtype=np.float64)
    dlo, dla = dlon_deg * step, dlat_deg * step
    x0, y0 = lon0_deg + j[0] * dlon_deg, lat0_deg + rows[0] * dlat_deg
    extent = (x0 - dlo / 2, x0 + (j.size - 0.5) * dlo, y0 + (rows.size - 0.5) * dla, y0 - dla / 2)
    return img, extent


def plot_track_map(
    path: str | os.PathLike[str] | None,
    *,
    height_m: ArrayLike,
    lat0_deg: float,
    dlat_deg: float,
    lon0_deg: float,
    dlon_deg: float,
    lat_deg: ArrayLike,
    lon_deg: ArrayLike,
    title: str = "",
    dpi: int = 120,
    max_points_per_track: int = 2000,
    region_deg: tuple[float, float, float, float] | None = None,
    radius_m: float = MOLA_SPHERE_RADIUS_M,
    moved: ArrayLike | None = None,
) -> Any:
    """Draw rover tracks over a topography grid as a PNG map, atomically; returns the matplotlib Figure.

    Parameters
    ----------
    path : str, os.PathLike or None
        Target PNG file; ``None``: only return the figure.
    height_m : array_like, shape (n_lat, n_lon)
        Height above the areoid [m]; row ``i`` centred at ``lat0_deg + i*dlat_deg``,
        column ``j`` at ``lon0_deg + j*dlon_deg`` (either step may be negative).
    lat0_deg, dlat_deg, lon0_deg, dlon_deg : float
        Grid geometry [deg].
    lat_deg, lon_deg : array_like, shape (n_rovers, n_obs) or (n_obs,)
        Tracks [deg N, deg E], NaN-padded.
    title : str
        Figure title.
    dpi : int
        Output resolution [dots per inch].
    max_points_per_track : int
        Tracks with more samples are drawn through every k-th one (both ends of every piece
        kept): a map ~1000 px wide cannot show more, and drawing 10^4 vertices per track is slow.
    region_deg : (lon_min, lon_max, lat_min, lat_max), optional
        Draw only this box [deg E, deg N] (see :func:`map_region`), with a scale bar; default the globe.
    radius_m : float
        Planet radius for the scale bar [m].
    moved : array_like of bool, shape (n_rovers,), optional
        Whether each rover moved; default: whether its track has more than one distinct fix.
        Rovers that never moved are drawn as their own marker and counted in the legend.
    """
    from matplotlib import colormaps
    from matplotlib.collections import LineCollection

    lon_min = 0.0 if region_deg is None else float(region_deg[0])
    img, extent = _relief_image(height_m, lat0_deg, dlat_deg, lon0_deg, dlon_deg, region_deg)
    fig, ax, cax = _map_figure()
    if img is not None:
        im = ax.imshow(img / 1000.0, extent=extent, origin="upper", cmap="gray", interpolation="nearest")
        fig.colorbar(im, cax=cax).set_label("Height above areoid [km]")

    lats, lons = np.atleast_2d(lat_deg), np.atleast_2d(lon_deg)
    if moved is None:
        span = np.fmax(np.nanmax(lats, axis=1) - np.nanmin(lats, axis=1),
                       np.nanmax(lons, axis=1) - np.nanmin(lons, axis=1)) if lats.size else np.zeros(0)
        moved = np.nan_to_num(span) > 0
    moved = np.asarray(moved, dtype=bool).ravel()
    cmap = colormaps["tab10"]
    segs, cols, starts, ends, parked = [], [], [], [], []
    step = max(1, math.ceil(lats.shape[-1] / max_points_per_track))
    for r, (la, lo) in enumerate(zip(lats, lons)):
        pieces = [(p_la[k], p_lo[k]) for p_la, p_lo in split_track_segments(la, lo, lon_min_deg=lon_min)
                  for k in [np.unique(np.r_[0:p_la.size:step, p_la.size - 1])]]
        if not pieces:
            continue
        if not moved[r]:
            parked.append((pieces[0][1][0], pieces[0][0][0]))
            continue
        segs += [np.column_stack((p_lo, p_la)) for p_la, p_lo in pieces]
        cols += [cmap(r % 10)] * len(pieces)
        starts.append((pieces[0][1][0], pieces[0][0][0]))
        ends.append((pieces[-1][1][-1], pieces[-1][0][-1]))
    ax.add_collection(LineCollection(segs, colors=cols, linewidths=0.9 if region_deg is None else 1.4))
    n_drawn = len(starts) + len(parked)
    if starts:
        s, e = np.array(starts), np.array(ends)
        ax.scatter(s[:, 0], s[:, 1], s=18, facecolors="none", edgecolors="lime", linewidths=1.0,
                   label=f"start ({len(starts)} moving rover{'s' if len(starts) != 1 else ''})", zorder=3,
                   clip_on=True)
        ax.scatter(e[:, 0], e[:, 1], s=22, marker="x", c="red", linewidths=1.2, label="end", zorder=3, clip_on=True)
    if parked:
        q = np.array(parked)
        ax.scatter(q[:, 0], q[:, 1], s=34, marker="D", facecolors="gold", edgecolors="black", linewidths=0.8,
                   label=f"never moved: {len(parked)} of {n_drawn} rovers", zorder=4, clip_on=True)
    if n_drawn:
        ax.legend(loc="lower left" if region_deg is None else "best", fontsize="small", framealpha=0.85)
    _finish_map(fig, ax, path, title, dpi, region_deg, radius_m)
    return fig


def _map_figure():
    """(figure, map axes, colourbar axes) of a global equirectangular map. A fixed layout: the
    content is always the same, and constrained layout would draw every map twice."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 6.6))
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.06, 0.08, 0.85, 0.80))  # the 2:1 map box fills the width
    cax = fig.add_axes((0.925, 0.16, 0.012, 0.64))
    return fig, ax, cax


def warm_up() -> None:
    """Draw one throw-away map in memory: the first figure of a process pays ~0.5 s for fonts and
    the Agg backend (long-lived workers call this at start-up, not during a user's run)."""
    import io

    fig, ax, cax = _map_figure()
    ax.set(xlim=(0, 360), ylim=(-90, 90), xticks=np.arange(0, 361, 30), yticks=np.arange(-90, 91, 30),
           xlabel="East longitude [deg]", ylabel="Latitude [deg]", title="warm-up", aspect="equal")
    cax.set_ylabel("x")
    fig.savefig(io.BytesIO(), format="png", dpi=30)


def _nice_length_km(max_km: float) -> float:
    """Largest 1, 2 or 5 x 10^k [km] not above ``max_km``."""
    e = 10.0 ** math.floor(math.log10(max_km))
    return max(m * e for m in (1.0, 2.0, 5.0) if m * e <= max_km)


def _finish_map(fig, ax, path, title: str, dpi: int, region=None, radius_m: float = MOLA_SPHERE_RADIUS_M) -> None:
    """Equirectangular Mars axes (the globe: 0-360 deg E, 90 S-90 N, 30 deg ticks; a region: its box,
    true shapes at its mid-latitude and a scale bar) and an atomic PNG write."""
    ax.set(xlabel="East longitude [deg]", ylabel="Latitude [deg]")
    if title:
        fig.suptitle(title, y=0.975, fontsize="medium")
    if region is None:
        ax.set(xlim=(0, 360), ylim=(-90, 90), xticks=np.arange(0, 361, 30), yticks=np.arange(-90, 91, 30),
               aspect="equal")
    else:
        from matplotlib.ticker import FuncFormatter
        from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

        w, e, s_, n_ = region
        cos_lat = max(math.cos(math.radians(0.5 * (s_ + n_))), 0.05)
        ax.set(xlim=(w, e), ylim=(s_, n_), aspect=1.0 / cos_lat)
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x % 360:g}"))  # 0-360 E labels
        km_per_deg = radius_m * math.pi / 180.0 * cos_lat / 1e3
        length = _nice_length_km(0.25 * (e - w) * km_per_deg)
        bar = AnchoredSizeBar(ax.transData, length / km_per_deg, f"{length:g} km", "lower right", pad=0.5,
                              size_vertical=0.006 * (n_ - s_), color="black", frameon=True, sep=4)
        bar.patch.set(facecolor="white", alpha=1.0)
        ax.add_artist(bar)
    _save_png(fig, path, dpi)


def _save_png(fig, path, dpi: int) -> None:
    if path is None:  # the caller wants the figure only
        return
    with _atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, pil_kwargs={"compress_level": 1})  # speed over bytes


def plot_coverage_map(
    path: str | os.PathLike[str] | None,
    *,
    first_visit_sol: ArrayLike,
    lat_edges_deg: ArrayLike,
    lon_edges_deg: ArrayLike,
    title: str = "",
    dpi: int = 120,
    height_m: ArrayLike | None = None,
    lat0_deg: float | None = None,
    dlat_deg: float | None = None,
    lon0_deg: float | None = None,
    dlon_deg: float | None = None,
    region_deg: tuple[float, float, float, float] | None = None,
    radius_m: float = MOLA_SPHERE_RADIUS_M,
) -> Any:
    """Draw the swarm's coverage as a PNG map, atomically (returns the Figure): covered cells coloured by the sol of their
    first visit over the topography (grey shades; never-covered ground shows through).

    Parameters
    ----------
    path : str, os.PathLike or None
        Target PNG file; ``None``: only return the figure.
    first_visit_sol : array_like, shape (n_lat, n_lon)
        Sol of the first visit of each cell [sol], NaN where never covered; rows south to north.
    lat_edges_deg, lon_edges_deg : array_like
        Cell edges [deg N], [deg E] (n_lat + 1, n_lon + 1), equally spaced.
    title : str
        Figure title.
    dpi : int
        Output resolution [dots per inch].
    height_m, lat0_deg, dlat_deg, lon0_deg, dlon_deg : optional
        Topography underlay, as for :func:`plot_track_map`; none: a plain grey background.
    region_deg : (lon_min, lon_max, lat_min, lat_max), optional
        Draw only this box [deg E, deg N], with a scale bar; default the globe.
    radius_m : float
        Planet radius for the scale bar [m].
    """
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import ListedColormap, Normalize

    v = np.asarray(first_visit_sol, dtype=np.float64)
    ok = np.isfinite(v)
    fig, ax, cax = _map_figure()
    ax.set_facecolor("0.92")
    if height_m is not None:
        img, extent = _relief_image(height_m, lat0_deg, dlat_deg, lon0_deg, dlon_deg, region_deg)
        if img is not None:  # light greys: the coloured cells stand out on every kind of ground
            ax.imshow(img, extent=extent, origin="upper", cmap="gray", interpolation="nearest",
                      vmin=np.nanmin(img) - 0.6 * np.ptp(img), vmax=np.nanmax(img))
    lon_e, lat_e = np.asarray(lon_edges_deg, float), np.asarray(lat_edges_deg, float)
    hi = float(v[ok].max()) if ok.any() else 1.0
    norm = Normalize(0.0, hi if hi > 0 else 1.0)
    # plasma without its near-black end: every first-visit sol is a bright colour on grey ground
    cmap = ListedColormap(colormaps["plasma"](np.linspace(0.12, 0.95, 256)), name="plasma_bright")
    # the raster is regular: one RGBA image (never-covered cells transparent) draws in a fraction
    # of the time of a 1.6-million-quad mesh or of a masked array
    rgba = cmap(norm(np.where(ok, v, 0.0)), bytes=True)
    rgba[..., 3] = np.where(ok, 255, 0)
    ax.imshow(rgba, extent=(lon_e[0], lon_e[-1], lat_e[0], lat_e[-1]), origin="lower", interpolation="nearest",
              aspect="auto")
    fig.colorbar(ScalarMappable(norm, cmap), cax=cax).set_label("First visit [sol since start]")
    _finish_map(fig, ax, path, title, dpi, region_deg, radius_m)
    return fig


def plot_metrics_panels(
    path: str | os.PathLike[str] | None,
    *,
    distance_km: ArrayLike,
    coverage_time_sols: ArrayLike | None = None,
    coverage_fraction: ArrayLike | None = None,
    power_sol: ArrayLike | None = None,
    power_mean_margin_wh: ArrayLike | None = None,
    power_min_margin_wh: ArrayLike | None = None,
    title: str = "",
    dpi: int = 110,
) -> Any:
    """Three labelled panels as one PNG, atomically: distance CDF [km], coverage versus time
    [% of Mars], and energy margin per sol [Wh] (swarm mean and worst rover). Panels whose data
    are ``None`` say so instead of plotting. Returns the Figure (``path`` None: not saved)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(15, 4.8))  # fixed layout, as for the maps
    FigureCanvasAgg(fig)
    a1, a2, a3 = fig.subplots(1, 3, gridspec_kw=dict(left=0.05, right=0.99, bottom=0.12, top=0.80, wspace=0.22))
    d = np.sort(np.asarray(distance_km, dtype=float))
    if d.size:
        a1.step(np.r_[0.0, d], np.arange(d.size + 1) / d.size, where="post")
        parked = int(np.count_nonzero(d == 0))
        if parked:
            a1.annotate(f"{parked} of {d.size} never moved", (0.0, parked / d.size), xytext=(8, -4),
                        textcoords="offset points", fontsize="small", va="top")
    a1.set(xlabel="Distance travelled [km]", ylabel="Fraction of rovers [-]", title="Distance CDF", ylim=(0, 1.02))
    if coverage_time_sols is not None and coverage_fraction is not None:
        a2.plot(np.asarray(coverage_time_sols), 100 * np.asarray(coverage_fraction, dtype=float))
    else:
        a2.text(0.5, 0.5, "coverage not computed", ha="center", va="center", transform=a2.transAxes)
    a2.set(xlabel="Time since start [sol]", ylabel="Area covered [% of Mars]", title="Coverage versus time")
    if power_sol is not None and power_mean_margin_wh is not None and np.size(power_sol):
        few = np.size(power_sol) < 8  # a handful of sols: markers, a line alone would hide them
        a3.plot(np.asarray(power_sol), np.asarray(power_mean_margin_wh, dtype=float), label="swarm mean",
                marker="o" if few else None)
        if power_min_margin_wh is not None:
            a3.plot(np.asarray(power_sol), np.asarray(power_min_margin_wh, dtype=float), label="worst rover",
                    marker="s" if few else None)
        a3.axhline(0.0, color="k", linewidth=0.8)
        a3.legend(fontsize="small")
        from matplotlib.ticker import MaxNLocator

        a3.xaxis.set_major_locator(MaxNLocator(integer=True))
    else:
        a3.text(0.5, 0.5, "power budget not computed\n(or no complete local sol)", ha="center", va="center",
                transform=a3.transAxes)
    a3.set(xlabel="Complete local sol of each rover (0 = first)", ylabel="Energy margin [Wh per sol]",
           title="Power margin per sol")
    for ax in (a1, a2, a3):
        ax.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title, fontsize="medium")
    _save_png(fig, path, dpi)
    return fig
