"""Tests of sim_core.environment.terrain against the published oracles in
sim_core/data/mars_topography/SOURCE.md (not against the code's own output)."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import numpy as np
import pytest

from sim_core.environment import terrain as T
from sim_core.environment.terrain import (
    BUILTIN_SHA256,
    TerrainFileError,
    TerrainGrid,
    builtin_terrain,
    constant_slope_terrain,
    flat_terrain,
    height_at,
    load_terrain,
    parse_pds_label,
    pixel_index,
    read_megdr,
    read_mola_netcdf,
    slope_angles,
)

DATA = Path(T.__file__).resolve().parent.parent / "data" / "mars_topography"
LBL = DATA / "megt90n000cb.lbl"
IMG = DATA / "megt90n000cb.img"
R_REF = 3396.0e3  # reference radius used for the SOURCE.md slope statistics [m]


@pytest.fixture(scope="module")
def g() -> TerrainGrid:
    return builtin_terrain()


def _weighted_quantile(x: np.ndarray, w: np.ndarray, q: float) -> float:
    o = np.argsort(x)
    cw = np.cumsum(w[o])
    return float(x[o][np.searchsorted(cw, q * cw[-1])])


# ----------------------------------------------------------------- packaged file and geometry

def test_builtin_file_and_checksum(g):
    assert IMG.stat().st_size == 2_073_600
    assert hashlib.sha256(IMG.read_bytes()).hexdigest() == BUILTIN_SHA256
    assert g.sha256 == BUILTIN_SHA256
    assert (g.n_lat, g.n_lon) == (720, 1440)
    assert g.height_m.dtype == np.dtype(np.int16) and g.height_m.dtype.isnative
    assert g.height_m.flags.c_contiguous and not g.height_m.flags.writeable
    assert g.constant_slope_rad is None
    assert "MOLA" in g.credit and "Smith et al., 2003" in g.credit
    assert g.name == "MOLA MEGDR 4 px/deg (megt90n000cb)"
    assert builtin_terrain() is g  # cached in-process
    assert load_terrain(None) is g and load_terrain("builtin") is g and load_terrain("mola4") is g


def test_geometry_from_label(g):
    assert g.lat0_deg == pytest.approx(89.875) and g.dlat_deg == pytest.approx(-0.25)
    assert g.lon0_deg == pytest.approx(0.125) and g.dlon_deg == pytest.approx(0.25)
    assert g.lat_deg()[-1] == pytest.approx(-89.875)
    assert g.lon_deg()[-1] == pytest.approx(359.875)
    # reading through the .img path finds the label and gives the same grid
    g2 = read_megdr(IMG)
    assert np.array_equal(g2.height_m, g.height_m) and g2.lon0_deg == g.lon0_deg


def test_parse_pds_label():
    lab = parse_pds_label(LBL)
    assert lab["IMAGE"]["LINES"] == 720 and isinstance(lab["IMAGE"]["LINES"], int)
    assert lab["IMAGE"]["SAMPLE_TYPE"] == "MSB_INTEGER"
    proj = lab["IMAGE_MAP_PROJECTION"]
    assert proj["MAP_RESOLUTION"] == 4.0 and proj["_units"]["MAP_RESOLUTION"] == "PIXEL/DEGREE"
    assert proj["A_AXIS_RADIUS"] == 3396.0 and proj["_units"]["A_AXIS_RADIUS"] == "KM"
    assert proj["LINE_PROJECTION_OFFSET"] == 360.5 and proj["SAMPLE_PROJECTION_OFFSET"] == 720.5
    assert proj["MAP_PROJECTION_TYPE"] == "SIMPLE CYLINDRICAL"
    assert lab["^IMAGE"] == "MEGT90N000CB.IMG"
    assert "-8068 and 21134 meters" in lab["IMAGE"]["DESCRIPTION"]  # multi-line string joined


# ----------------------------------------------------------------- published oracles

def test_extremes_hellas_and_olympus(g):
    h = np.asarray(g.height_m)
    lat, lon = g.lat_deg(), g.lon_deg()
    i, j = np.unravel_index(np.argmin(h), h.shape)
    assert h[i, j] == -8068 and lat[i] == pytest.approx(-32.875) and lon[j] == pytest.approx(62.125)
    i, j = np.unravel_index(np.argmax(h), h.shape)
    assert h[i, j] == 21134 and lat[i] == pytest.approx(17.375) and lon[j] == pytest.approx(226.875)
    # bilinear interpolation reproduces node values
    assert height_at(g, 17.375, 226.875) == pytest.approx(21134)
    assert height_at(g, -32.875, 62.125) == pytest.approx(-8068)


@pytest.mark.parametrize(
    "lat, lon, expected",
    [(-8.26, 239.9, 16296), (18.65, 226.2, 20009), (-42.4, 70.5, -6151)],  # Arsia Mons, Olympus flank, Hellas
)
def test_named_pixels(g, lat, lon, expected):
    i, j = pixel_index(g, lat, lon)
    assert g.height_m[i, j] == expected
    assert abs(g.lat_deg()[i] - lat) <= 0.125 and abs(g.lon_deg()[j] - lon) <= 0.125


def test_polar_rows_and_global_means(g):
    h = np.asarray(g.height_m, dtype=np.float64)
    assert h[0].mean() == pytest.approx(-1955, abs=1)  # north-up file: north pole low
    assert h[-1].mean() == pytest.approx(3831, abs=1)
    w = np.cos(np.radians(g.lat_deg()))[:, None] * np.ones_like(h)
    assert (h * w).sum() / w.sum() == pytest.approx(-551, abs=1)
    assert h.mean() == pytest.approx(-722, abs=1)
    assert (h[:360] * w[:360]).sum() / w[:360].sum() == pytest.approx(-2180, abs=1)
    assert (h[360:] * w[360:]).sum() / w[360:].sum() == pytest.approx(1077, abs=1)
    assert ((h < 0) * w).sum() / w.sum() == pytest.approx(0.512, abs=0.001)


def test_slope_statistics_central_differences(g):
    h = np.asarray(g.height_m, dtype=np.float64)
    lat = g.lat_deg()
    d = R_REF * np.radians(0.25)
    dy = (h[2:] - h[:-2]) / (2 * d)
    dx = (np.roll(h, -1, 1) - np.roll(h, 1, 1))[1:-1] / (2 * d * np.cos(np.radians(lat[1:-1]))[:, None])
    m = np.abs(lat[1:-1]) < 80
    s = np.degrees(np.arctan(np.hypot(dx, dy)))[m].ravel()
    w = np.broadcast_to(np.cos(np.radians(lat[1:-1]))[:, None], dx.shape)[m].ravel()
    assert _weighted_quantile(s, w, 0.5) == pytest.approx(0.31, abs=0.01)
    assert _weighted_quantile(s, w, 0.9) == pytest.approx(1.75, abs=0.02)
    assert _weighted_quantile(s, w, 0.99) == pytest.approx(5.2, abs=0.05)
    assert s.max() == pytest.approx(19.5, abs=0.1)
    steepest_ns = np.degrees(np.arctan(np.abs(np.diff(h, axis=0)).max() / d))
    assert steepest_ns == pytest.approx(25.8, abs=0.1)


def test_slope_angles_on_real_terrain(g):
    # area-uniform random points: the interpolated corner gradients, but its median must stay near 0.31 deg
    rng = np.random.default_rng(0)
    n = 200_000
    s80 = np.sin(np.radians(80))
    lat = np.degrees(np.arcsin(rng.uniform(-s80, s80, n)))
    lon = rng.uniform(0, 360, n)
    _, _, beta = slope_angles(g, lat, lon, radius_m=R_REF)
    assert np.degrees(np.median(beta)) == pytest.approx(0.31, abs=0.05)
    # sign convention on Olympus Mons (summit 17.375N 226.875E): positive = descends toward +e/+n
    ae_e, _, _ = slope_angles(g, 17.4, 228.0)
    ae_w, _, _ = slope_angles(g, 17.4, 225.5)
    _, an_n, _ = slope_angles(g, 19.75, 226.9)
    _, an_s, _ = slope_angles(g, 16.1, 226.9)
    assert ae_e > 0 > ae_w and an_n > 0 > an_s


# ----------------------------------------------------------------- interpolation (synthetic)

def _plane_grid(a: float, b: float) -> TerrainGrid:
    lat = 89.5 - np.arange(180.0)
    lon = 0.5 + np.arange(360.0)
    h = (a * lat[:, None] + b * lon[None, :]).astype(np.float32)
    return TerrainGrid(h, 89.5, -1.0, 0.5, 1.0, "plane", "built-in", "")


def test_bilinear_exact_on_plane():
    a, b = 37.0, -11.0  # [m/deg]
    grid = _plane_grid(a, b)
    rng = np.random.default_rng(1)
    lat = rng.uniform(-89.0, 89.0, 1000)
    # stay off the cells whose corner gradients straddle the 359.5 -> 0.5 wrap (a plane in
    # longitude is not periodic there)
    lon = rng.uniform(2.0, 357.0, 1000)
    np.testing.assert_allclose(height_at(grid, lat, lon), a * lat + b * lon, atol=2e-3)
    ae, an, beta = slope_angles(grid, lat, lon, radius_m=R_REF)
    k = R_REF * np.pi / 180
    np.testing.assert_allclose(ae, np.arctan(-b / (k * np.cos(np.radians(lat)))), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(an, np.full_like(lat, np.arctan(-a / k)), rtol=1e-9)
    np.testing.assert_allclose(np.cos(beta), np.cos(ae) * np.cos(an), rtol=1e-12)
    assert np.all(ae > 0) and np.all(an < 0)  # h falls toward east (b<0): alpha_e > 0; rises north: alpha_n < 0
    # shape handling: scalar in, scalar out; broadcasting
    assert np.ndim(height_at(grid, 10.0, 20.0)) == 0
    assert height_at(grid, np.zeros((2, 3)), 20.0).shape == (2, 3)
    assert np.isnan(height_at(grid, np.nan, 20.0))


def test_cyclic_longitude_and_latitude_clamp(g):
    lon = np.array([0.0, 0.1, 10.3, 359.9])
    np.testing.assert_allclose(height_at(g, 5.0, lon + 360.0), height_at(g, 5.0, lon))
    np.testing.assert_allclose(height_at(g, 5.0, lon - 720.0), height_at(g, 5.0, lon))
    # midway between the last (359.875) and first (0.125) columns
    i = int(pixel_index(g, 40.125, 0.0)[0])
    assert height_at(g, 40.125, 0.0) == pytest.approx(0.5 * (int(g.height_m[i, -1]) + int(g.height_m[i, 0])))
    # beyond the outermost row centres the first/last rows are used, and the slope stays that
    # of the outermost row (no jump at the row centre)
    np.testing.assert_allclose(height_at(g, 89.95, g.lon_deg()), g.height_m[0])
    np.testing.assert_allclose(height_at(g, -95.0, g.lon_deg()), g.height_m[-1])
    _, an, _ = slope_angles(g, 89.95, 10.0)
    _, an_row, _ = slope_angles(g, 89.875, 10.0)
    assert an == an_row and an != 0.0
    ae, _, _ = slope_angles(g, 90.0, g.lon_deg() + 0.1)  # cos(lat) floor keeps it finite
    assert np.all(np.isfinite(ae))


def test_uniform_environment_grids():
    f = flat_terrain()
    assert (f.n_lat, f.n_lon) == (1, 1) and f.constant_slope_rad is None and f.sha256 == ""
    assert height_at(f, 12.0, 34.0) == 0.0 and slope_angles(f, 12.0, 34.0)[2] == 0.0
    c = constant_slope_terrain(0.1, -0.2)
    assert c.constant_slope_rad == (0.1, -0.2) and (c.n_lat, c.n_lon) == (1, 1)
    ae, an, beta = slope_angles(c, [0.0, 45.0], [0.0, 100.0])
    np.testing.assert_allclose(ae, 0.1) and np.testing.assert_allclose(an, -0.2)
    # beta from the normal e_n = (cos ae sin an, sin ae, cos ae cos an): cos(beta) = e_n . e_h
    np.testing.assert_allclose(np.cos(beta), np.cos(0.1) * np.cos(-0.2))
    with pytest.raises(ValueError):
        constant_slope_terrain(2.0, 0.0)
    with pytest.raises(ValueError):
        TerrainGrid(np.zeros((2, 2)), 0.0, -1.0, 0.0, 180.0, "x", "built-in", "")  # float64 refused


# ----------------------------------------------------------------- corrupt inputs

def _copy_pair(tmp_path: Path) -> tuple[Path, Path]:
    lbl, img = tmp_path / LBL.name, tmp_path / IMG.name
    shutil.copy(LBL, lbl)
    shutil.copy(IMG, img)
    return lbl, img


def test_truncated_image(tmp_path):
    lbl, img = _copy_pair(tmp_path)
    img.write_bytes(IMG.read_bytes()[:-2880])
    with pytest.raises(TerrainFileError, match=r"megt90n000cb\.img.*2070720 bytes"):
        read_megdr(lbl)


@pytest.mark.parametrize(
    "garble",
    [
        lambda t: t.replace("END_OBJECT                    = IMAGE_MAP_PROJECTION", ""),  # unbalanced
        lambda t: t.replace('"SIMPLE CYLINDRICAL"', '"SIMPLE CYLINDRICAL'),  # unterminated string
        lambda t: t[: len(t) // 2],  # truncated label
        lambda t: t.replace(" LINES                        = 720", " LINES 720"),  # no '='
        lambda t: t.replace(" MAP_RESOLUTION               = 4.0 <PIXEL/DEGREE>\r\n", ""),  # key missing
        lambda t: t.replace("LINE_PROJECTION_OFFSET       = 360.5", "LINE_PROJECTION_OFFSET       = 361.5"),
    ],
)
def test_garbled_label(tmp_path, garble):
    lbl, _ = _copy_pair(tmp_path)
    lbl.write_bytes(garble(LBL.read_bytes().decode("ascii")).encode("ascii"))
    with pytest.raises(TerrainFileError, match=r"megt90n000cb\.lbl"):
        read_megdr(lbl)


def test_binary_garbage_label(tmp_path):
    lbl, _ = _copy_pair(tmp_path)
    lbl.write_bytes(np.random.default_rng(2).integers(0, 256, 500, dtype=np.uint8).tobytes())
    with pytest.raises(TerrainFileError, match=r"megt90n000cb\.lbl"):
        read_megdr(lbl)


def test_checksum_mismatch_and_missing(tmp_path):
    lbl, img = _copy_pair(tmp_path)
    raw = bytearray(IMG.read_bytes())
    raw[1000] ^= 0x01
    img.write_bytes(bytes(raw))
    with pytest.raises(TerrainFileError, match=r"megt90n000cb\.img.*SHA-256 mismatch"):
        read_megdr(lbl, verify_sha256=BUILTIN_SHA256)
    with pytest.raises(TerrainFileError, match="nowhere.lbl"):
        read_megdr(tmp_path / "nowhere.lbl")
    img.unlink()
    with pytest.raises(TerrainFileError, match="MEGT90N000CB.IMG"):
        read_megdr(lbl)
    with pytest.raises(TerrainFileError, match="unknown terrain file type"):
        load_terrain(tmp_path / "x.tif")
    bad_nc = tmp_path / "bad.nc"
    bad_nc.write_bytes(b"not netcdf at all")
    with pytest.raises(TerrainFileError, match="bad.nc"):
        load_terrain(bad_nc)


# ----------------------------------------------------------------- 16 px/deg label + .npy cache

def _write_16ppd_band(tmp_path: Path, g: TerrainGrid) -> tuple[Path, np.ndarray]:
    """20N..16N band (full longitude) of the 4 px/deg grid upsampled x4, little-endian."""
    i0 = int(round((g.lat0_deg - 19.875) / -g.dlat_deg))  # row of 19.875N
    crop = np.asarray(g.height_m[i0 : i0 + 16])
    up = np.repeat(np.repeat(crop, 4, axis=0), 4, axis=1)  # (64, 5760)
    text = LBL.read_bytes().decode("ascii")
    for old, new in [
        ("FILE_RECORDS                  = 720", "FILE_RECORDS                  = 64"),
        ("RECORD_BYTES                  = 2880", "RECORD_BYTES                  = 11520"),
        ('"MEGT90N000CB.IMG"', '"MEGT20N000EB.IMG"'),
        (" LINES                        = 720", " LINES                        = 64"),
        (" LINE_SAMPLES                 = 1440", " LINE_SAMPLES                 = 5760"),
        ("MSB_INTEGER", "LSB_INTEGER"),
        ("MAP_RESOLUTION               = 4.0", "MAP_RESOLUTION               = 16.0"),
        ("MAXIMUM_LATITUDE             = 90.0", "MAXIMUM_LATITUDE             = 20.0"),
        ("MINIMUM_LATITUDE             = -90.0", "MINIMUM_LATITUDE             = 16.0"),
        ("LINE_PROJECTION_OFFSET       = 360.5", "LINE_PROJECTION_OFFSET       = 320.5"),
        ("SAMPLE_PROJECTION_OFFSET     = 720.5", "SAMPLE_PROJECTION_OFFSET     = 2880.5"),
    ]:
        assert old in text
        text = text.replace(old, new)
    (tmp_path / "megt20n000eb.lbl").write_bytes(text.encode("ascii"))
    (tmp_path / "megt20n000eb.img").write_bytes(up.astype("<i2").tobytes())  # lower-case name on disk
    return tmp_path / "megt20n000eb.lbl", up


def test_16ppd_label_geometry_and_npy_cache(tmp_path, monkeypatch, g):
    cache = tmp_path / "cache"
    monkeypatch.setenv("TUMBLEWEED_CACHE", str(cache))
    lbl, up = _write_16ppd_band(tmp_path, g)

    ram = read_megdr(lbl)  # small: read into RAM, no cache
    assert not cache.exists()
    assert ram.lat0_deg == pytest.approx(20 - 1 / 32) and ram.dlat_deg == pytest.approx(-1 / 16)
    assert ram.lon0_deg == pytest.approx(1 / 32) and ram.dlon_deg == pytest.approx(1 / 16)
    assert ram.name == "MOLA MEGDR 16 px/deg (megt20n000eb)"
    assert np.array_equal(ram.height_m, up)

    grid = read_megdr(tmp_path / "megt20n000eb.img", use_cache=True)
    files = list(cache.iterdir())
    assert [f.suffix for f in files] == [".npy"] and grid.sha256 in files[0].name  # no tmp left over
    assert isinstance(grid.height_m, np.memmap) and not grid.height_m.flags.writeable
    assert grid.height_m.dtype == np.dtype(np.int16) and grid.height_m.dtype.isnative
    assert np.array_equal(grid.height_m, up)
    # Olympus summit pixel (17.375N 226.875E) falls between sub-pixels of the same parent
    assert height_at(grid, 17.375, 226.875) == pytest.approx(21134)

    mtime = files[0].stat().st_mtime_ns
    again = read_megdr(lbl, use_cache=True)  # reuses the cache
    assert files[0].stat().st_mtime_ns == mtime and np.array_equal(again.height_m, up)
    del grid, again
    files[0].write_bytes(b"damaged")  # damaged cache is rebuilt
    assert np.array_equal(read_megdr(lbl, use_cache=True).height_m, up)

    # a file above the threshold takes the cache path automatically
    monkeypatch.setattr(T, "MMAP_THRESHOLD_BYTES", 1000)
    assert isinstance(load_terrain(lbl).height_m, np.memmap)


# ----------------------------------------------------------------- mola32.nc-style netCDF

def test_mola32_style_netcdf(tmp_path, monkeypatch):
    netCDF4 = pytest.importorskip("netCDF4")
    monkeypatch.setenv("TUMBLEWEED_CACHE", str(tmp_path / "cache"))
    n_lat, n_lon = 16, 32
    lat = (90 - 180 / n_lat * (np.arange(n_lat) + 0.5)).astype(np.float32)  # N -> S
    lon = (360 / n_lon * (np.arange(n_lon) + 0.5)).astype(np.float32)
    alt = (100 * lat[:, None] + 3 * lon[None, :]).astype(np.int16)
    p = tmp_path / "mola32.nc"
    with netCDF4.Dataset(p, "w") as ds:
        ds.title = "MOLA Topography - 32 pixels/degree"
        ds.createDimension("latitude", n_lat)
        ds.createDimension("longitude", n_lon)
        v = ds.createVariable("latitude", "f4", ("latitude",))
        v[:] = lat
        v.units = "degrees_north"
        v = ds.createVariable("longitude", "f4", ("longitude",))
        v[:] = lon
        v.units = "degrees_east"
        v = ds.createVariable("alt", "i2", ("latitude", "longitude"))
        v.units = "meters"
        v.long_name = "MOLA topography"
        v[:] = alt
    grid = load_terrain(p, use_cache=True)
    assert grid.height_m.dtype == np.dtype(np.int16) and isinstance(grid.height_m, np.memmap)
    assert np.array_equal(grid.height_m, alt)
    assert grid.lat0_deg == pytest.approx(84.375) and grid.dlat_deg == pytest.approx(-11.25)
    assert grid.lon0_deg == pytest.approx(5.625) and grid.dlon_deg == pytest.approx(11.25)
    assert "MOLA" in grid.credit and grid.sha256 == hashlib.sha256(p.read_bytes()).hexdigest()
    assert len(list((tmp_path / "cache").glob("terrain-*.npy"))) == 1
    ram = read_mola_netcdf(p)  # small file: in RAM by default
    assert not isinstance(ram.height_m, np.memmap) and np.array_equal(ram.height_m, alt)
    assert height_at(ram, float(lat[3]), float(lon[7])) == pytest.approx(float(alt[3, 7]))
