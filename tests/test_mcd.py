"""MCD reader against the analytic synthetic MCD (sim_core.testing.mcd_fixtures).

Expected values are written here from the fixture's closed forms and the reader's documented
formulas (neutral log profile, MCD's hydrostatic level-1 height, hydrostatic reduction with H),
independently of the reader's code; interpolated values are compared with the multilinear
interpolation of the closed-form node values (season between month centres, UT, lat, lon).
"""

import inspect
import os
import time
import warnings

import numpy as np
import pytest

from sim_core.constants import R_CO2_JKGK
from sim_core.environment import mcd
from sim_core.environment.mcd import (MCD_GRAVITY_MS2, MCDFileError, MCDWarning, list_mcd_scenarios, load_mcd,
                                      read_mcd)
from sim_core.kernel._physics import climate_sample
from sim_core.testing import write_synthetic_mcd
from sim_core.testing.mcd_fixtures import APS1, BPS1, level1_fields, orography_m, sd_fields, z0_m

H = 10.8e3
_NARGS = len(inspect.signature(getattr(climate_sample, "py_func", climate_sample)).parameters)


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("TUMBLEWEED_CACHE", str(tmp_path / "cache"))


@pytest.fixture(scope="module", params=["6.1", "5.3"])
def mcd_dir(request, tmp_path_factory):
    return write_synthetic_mcd(tmp_path_factory.mktemp(f"mcd{request.param}"), version=request.param,
                               scenarios=("clim", "strm", "warm", "MY24"))


@pytest.fixture(scope="module")
def data(mcd_dir, tmp_path_factory):
    return load_mcd(mcd_dir, "clim", cache_dir=tmp_path_factory.mktemp("c"))


def expected(scen, month, ut, lat, lon, h=2.5):
    """Closed form of the reader's output at a grid node."""
    f = level1_fields(scen, month, ut, lat, lon)
    ps = f["ps"]
    sig = (APS1 + BPS1 * ps) / ps
    z1 = -(R_CO2_JKGK * f["temp"] / MCD_GRAVITY_MS2) * np.log(sig)  # R1 = p1/(rho1 T1) = R_CO2 here
    z0 = z0_m(lat, lon)
    fac = np.clip(np.log(h / z0) / np.log(z1 / z0), 0.0, 1.0) if h > z0 else 0.0 * z1
    temp = f["tsurf"] + (f["temp"] - f["tsurf"]) * fac
    ln_rho_h = np.log(ps) + (h / z1) * np.log(sig) - np.log(R_CO2_JKGK * temp)
    return {"u": f["u"] * fac, "v": f["v"] * fac, "q": ln_rho_h + orography_m(lat, lon) / H, "T": temp,
            "tau": f["tau_pref_gcm"] * ps / 610.0, "z1": z1, "fac": fac, "ps": ps,
            "flux": f["fluxsurf_dn_sw"], "tsurf": f["tsurf"]}


_KA = {}


def sample(grid, ls, ut, lat, lon):
    """(u, v, ln rho0) from the kernel's own interpolation."""
    if id(grid) not in _KA:
        _KA[id(grid)] = (grid, grid.kernel_arrays())
    fields, cgeom = _KA[id(grid)][1]
    args = (float(ls), float(ut), float(lat), float(lon), fields, cgeom) + ((True,) if _NARGS > 6 else ())
    return np.array(climate_sample(*args)[:3])


def interp_expected(scen, ls, ut, lat, lon, dlat=15.0, dlon=30.0):
    """Multilinear interpolation of the closed-form node values: months at Ls 15 + 30 k (cyclic),
    UT every 2 h (cyclic), latitude clamped, longitude cyclic."""
    fs = ((ls - 15.0) / 30.0) % 12
    m0 = int(fs)
    ws = fs - m0
    ft = (ut % 24.0) / 2.0
    t0 = int(ft)
    wt = ft - t0
    fy = min(max((lat + 90.0) / dlat, 0.0), 180.0 / dlat)
    y0 = min(int(fy), int(180 / dlat) - 1)
    wy = fy - y0
    fx = ((lon + 180.0) / dlon) % (360.0 / dlon)
    x0 = int(fx)
    wx = fx - x0
    out = np.zeros(3)
    for a, wa in ((m0, 1 - ws), ((m0 + 1) % 12, ws)):
        for b, wb in ((t0, 1 - wt), (t0 + 1, wt)):
            for c, wc in ((y0, 1 - wy), (y0 + 1, wy)):
                for d, wd in ((x0, 1 - wx), (x0 + 1, wx)):
                    w = wa * wb * wc * wd
                    if w == 0.0:
                        continue
                    lon_n = -180.0 + dlon * d
                    e = expected(scen, a + 1, 2.0 * b, -90.0 + dlat * c, lon_n)
                    out += w * np.array([e["u"], e["v"], e["q"]])
    return out


# ------------------------------------------------------------------------- layout and axes

def test_axes_flip_and_version(data, mcd_dir):
    g = data.grid
    assert g.ls_deg.tolist() == [15.0 + 30 * k for k in range(12)]
    assert g.ut_h.tolist() == [2.0 * k for k in range(12)]  # Time 2..24 -> UT 0..22, 24 h = 0 h
    assert g.lat_deg[0] == -90.0 and g.lat_deg[-1] == 90.0 and np.all(np.diff(g.lat_deg) == 15.0)
    assert g.lon_deg[0] == -180.0 and g.lon_deg[-1] == 150.0
    assert g.wind_east_ms.shape == (12, 12, 13, 12) and g.wind_east_ms.dtype == np.float32
    version = "6.1" if "6.1" in mcd_dir.name else "5.3"
    assert data.info["version"] == version and g.name == f"MCD v{version} clim"
    assert "clim_aveEUV" in g.source and "Mars Climate Database" in g.source


def test_node_values_match_closed_forms(data):
    g = data.grid
    for s, t, i, j in [(0, 0, 0, 0), (4, 7, 12, 5), (11, 11, 3, 11), (6, 3, 6, 6)]:
        e = expected("clim", s + 1, g.ut_h[t], g.lat_deg[i], g.lon_deg[j])
        assert g.wind_east_ms[s, t, i, j] == pytest.approx(e["u"], rel=1e-5)
        assert g.wind_north_ms[s, t, i, j] == pytest.approx(e["v"], rel=1e-5, abs=1e-6)
        assert g.ln_density0[s, t, i, j] == pytest.approx(e["q"], abs=2e-6)
        assert g.temperature_k[s, t, i, j] == pytest.approx(e["T"], rel=1e-6)
        assert g.dust_opacity[s, t, i, j] == pytest.approx(e["tau"], rel=1e-5)
        assert data.extras["level1_height_m"][s, t, i, j] == pytest.approx(e["z1"], rel=1e-4)
        assert g.surface_sw_flux_wm2[s, t, i, j] == pytest.approx(e["flux"], abs=1e-3)
        assert data.extras["surface_temperature_k"][s, t, i, j] == pytest.approx(e["tsurf"], rel=1e-6)
    # UT 0 is the file's last time index (Time = 24): tsurf's diurnal term tells 0 h from 2 h
    assert not np.allclose(data.extras["surface_temperature_k"][:, 0], data.extras["surface_temperature_k"][:, 1])
    # level-1 height is MCD's ~10 m first layer
    assert 8.0 < data.extras["level1_height_m"].min() < data.extras["level1_height_m"].max() < 15.0


@pytest.mark.parametrize("ls,ut,lat,lon", [
    (15.0, 2.0, 0.0, 0.0),          # a node
    (30.0, 5.0, 10.0, 20.0),        # halfway between month centres 1 and 2
    (0.0, 1.0, 37.0, 100.0),        # month wrap 12 <-> 1 (Ls 345 -> 15)
    (355.0, 23.5, -20.0, 170.0),    # month and UT wrap (22 h -> 0 h), antimeridian (150 -> -180)
    (200.0, 0.3, 89.0, -179.0),     # near the north pole, just east of the antimeridian
    (100.0, 13.0, 90.0, 359.0),     # pole, lon 359 = -1
    (271.0, 11.0, -90.0, -45.0),    # south pole
    (123.0, 17.7, -95.0, 200.0),    # latitude clamped beyond the pole, lon 200 = -160
])
def test_kernel_interpolation_against_closed_form(data, ls, ut, lat, lon):
    got = sample(data.grid, ls, ut, lat, lon)
    ref = interp_expected("clim", ls, ut, lat, lon)
    assert got == pytest.approx(ref, abs=5e-5)


def test_season_interpolation_between_month_centres(data):
    g = data.grid
    i, j, t = 7, 3, 4
    at = lambda ls: sample(g, ls, g.ut_h[t], g.lat_deg[i], g.lon_deg[j])[0]  # noqa: E731
    u = g.wind_east_ms[:, t, i, j]
    assert at(15.0) == pytest.approx(u[0], abs=5e-5)
    assert at(30.0) == pytest.approx(0.5 * (u[0] + u[1]), abs=5e-5)
    assert at(0.0) == pytest.approx(0.5 * (u[11] + u[0]), abs=5e-5)  # wrap 12 <-> 1
    assert at(350.0) == pytest.approx(u[11] + (5 / 30) * (u[0] - u[11]), abs=5e-5)


# ------------------------------------------------------------------------- profile and density

def test_log_profile_wind_at_rover_height(mcd_dir, tmp_path):
    lat, lon, ut, month = 30.0, 60.0, 14.0, 5
    i, j, t = 8, 8, 7
    for h in (1.0, 2.5, 5.0):
        g = read_mcd(mcd_dir, rover_height_m=h, cache_dir=tmp_path)
        assert (g.lat_deg[i], g.lon_deg[j], g.ut_h[t]) == (lat, lon, ut)
        f = level1_fields("clim", month, ut, lat, lon)
        z1 = expected("clim", month, ut, lat, lon)["z1"]
        z0 = z0_m(lat, lon)
        assert g.wind_east_ms[month - 1, t, i, j] == pytest.approx(f["u"] * np.log(h / z0) / np.log(z1 / z0), rel=1e-5)
    # at or below z0: no wind, air at the surface temperature; above level 1: the level-1 wind
    low = read_mcd(mcd_dir, rover_height_m=0.004, cache_dir=tmp_path)
    assert np.all(low.wind_east_ms == 0) and np.all(low.wind_north_ms == 0)
    high = read_mcd(mcd_dir, rover_height_m=50.0, cache_dir=tmp_path)
    assert high.wind_east_ms[month - 1, t, i, j] == pytest.approx(f["u"], rel=1e-6)
    assert low.temperature_k[month - 1, t, i, j] == pytest.approx(f["tsurf"], rel=1e-6)
    assert high.temperature_k[month - 1, t, i, j] == pytest.approx(f["temp"], rel=1e-6)


def test_density_log_interpolation_and_hydrostatic_reduction(data):
    g = data.grid
    s, t, i, j = 2, 5, 9, 2
    lat, lon = g.lat_deg[i], g.lon_deg[j]
    e = expected("clim", s + 1, g.ut_h[t], lat, lon)
    # at the GCM surface height the kernel's rho = exp(q - z/H) is rho(h) = p(h) / (R T(h))
    z_gcm = orography_m(lat, lon)
    rho_gcm = np.exp(g.ln_density0[s, t, i, j] - z_gcm / H)
    f = level1_fields("clim", s + 1, g.ut_h[t], lat, lon)
    p_h = f["ps"] * ((APS1 + BPS1 * f["ps"]) / f["ps"]) ** (2.5 / e["z1"])
    assert rho_gcm == pytest.approx(p_h / (R_CO2_JKGK * e["T"]), rel=2e-6)
    # at another (MOLA) height: corrected hydrostatically with H
    assert np.exp(g.ln_density0[s, t, i, j] - (z_gcm + 800.0) / H) == pytest.approx(rho_gcm * np.exp(-800.0 / H), rel=1e-6)
    # surface pressure reduced the same way
    assert np.exp(data.extras["ln_pressure0"][s, t, i, j] - z_gcm / H) == pytest.approx(f["ps"], rel=1e-6)
    # density is interpolated in log: halfway in UT the kernel gives the geometric mean
    q = sample(g, g.ls_deg[s], g.ut_h[t] + 1.0, lat, lon)[2]
    assert np.exp(q) == pytest.approx(np.sqrt(np.exp(g.ln_density0[s, t, i, j] + g.ln_density0[s, t + 1, i, j])), rel=1e-5)


def test_standard_deviations(data, mcd_dir, tmp_path):
    g = data.grid
    s, i, j = 3, 4, 7
    lat, lon = g.lat_deg[i], g.lon_deg[j]
    sd = sd_fields("clim", s + 1, lat, lon)
    fac = np.mean([expected("clim", s + 1, ut, lat, lon)["fac"] for ut in g.ut_h])
    assert data.extras["level1_wind_sd_east_ms"][s, i, j] == pytest.approx(sd["armsu"], rel=1e-6)
    assert g.wind_sd_east_ms[s, i, j] == pytest.approx(sd["armsu"] * fac, rel=1e-5)
    assert g.wind_sd_north_ms[s, i, j] == pytest.approx(sd["armsv"] * fac, rel=1e-5)
    assert data.extras["density_sd_kgm3"][s, i, j] == pytest.approx(1e-4, rel=1e-6)
    assert data.extras["surface_pressure_sd_pa"][s, i, j] == pytest.approx(5.0)
    # without the altitude-wise arms*, the pressure-wise rms* are used
    d2 = write_synthetic_mcd(tmp_path / "rms", version="6.1", omit_variables=("armsu", "armsv"))
    g2 = read_mcd(d2, cache_dir=tmp_path / "c")
    assert g2.wind_sd_east_ms[s, i, j] == pytest.approx(1.2 * sd["armsu"] * fac, rel=1e-5)


# ------------------------------------------------------------------------- scenarios

def test_scenarios_listed_and_distinct(mcd_dir, tmp_path):
    assert list_mcd_scenarios(mcd_dir) == ["clim", "strm", "warm", "MY24"]
    warm = read_mcd(mcd_dir, "warm", cache_dir=tmp_path)
    e = expected("warm", 3, 4.0, 15.0, 0.0)
    assert warm.wind_east_ms[2, 2, 7, 6] == pytest.approx(e["u"], rel=1e-5)
    my = read_mcd(mcd_dir, "my24", cache_dir=tmp_path)
    assert my.name.endswith("MY24")
    with pytest.raises(MCDFileError, match="unknown MCD scenario"):
        read_mcd(mcd_dir, "hot")
    with pytest.raises(MCDFileError, match="cold"):  # not in this directory
        read_mcd(mcd_dir, "cold")


def test_dust_storm_month_rule(mcd_dir, tmp_path):
    with pytest.warns(MCDWarning, match="Ls < 180"):
        data = load_mcd(mcd_dir, "strm", cache_dir=tmp_path)
    g = data.grid
    assert g.ls_deg.tolist() == [15.0 * k for k in range(24)]
    assert data.info["months_filled_from"] == {m: "clim" for m in range(1, 7)}
    i, j, t = 8, 4, 6
    lat, lon, ut = g.lat_deg[i], g.lon_deg[j], g.ut_h[t]
    storm7, storm12 = expected("strm", 7, ut, lat, lon), expected("strm", 12, ut, lat, lon)
    # Ls >= 180 is the storm, clamped to month 7 at Ls 180-195 and to month 12 at Ls 345-360
    for ls in (180.0, 185.0, 195.0):
        assert sample(g, ls, ut, lat, lon)[0] == pytest.approx(storm7["u"], abs=5e-5)
    for ls in (345.0, 352.0, 359.9):
        assert sample(g, ls, ut, lat, lon)[0] == pytest.approx(storm12["u"], abs=1e-4)
    # between storm month centres: linear, as MCD
    s8 = expected("strm", 8, ut, lat, lon)
    assert sample(g, 210.0, ut, lat, lon)[0] == pytest.approx(0.5 * (storm7["u"] + s8["u"]), abs=5e-5)
    # Ls < 180: the climatology (no storm data in MCD), interpolated between its month centres
    c4, c5 = expected("clim", 4, ut, lat, lon), expected("clim", 5, ut, lat, lon)
    assert sample(g, 120.0, ut, lat, lon)[0] == pytest.approx(0.5 * (c4["u"] + c5["u"]), abs=5e-5)
    assert g.dust_opacity[13, t, i, j] == pytest.approx(storm7["tau"], rel=1e-5)  # tau ~ 5 x ps/610
    # refusing the fill, or no climatology to fill from: clear errors
    with pytest.raises(MCDFileError, match="no data for Ls < 180"):
        read_mcd(mcd_dir, "strm", storm_fill=None)
    only = write_synthetic_mcd(tmp_path / "stormonly", scenarios=("strm",))
    assert list_mcd_scenarios(only) == []  # not loadable without clim for Ls < 180
    with pytest.raises(MCDFileError, match="months 01-06"):
        read_mcd(only, "strm", cache_dir=tmp_path)


# ------------------------------------------------------------------------- cache

def test_cache_hit_opens_no_netcdf(tmp_path, monkeypatch):
    d = write_synthetic_mcd(tmp_path / "m", version="6.1")
    cache = tmp_path / "cache1"
    first = read_mcd(d, cache_dir=cache)
    assert len(list(cache.glob("clim_*.npz"))) == 12
    import netCDF4

    def boom(*a, **k):
        raise AssertionError("netCDF file opened on a cache hit")

    monkeypatch.setattr(netCDF4, "Dataset", boom)
    t = time.perf_counter()
    second = read_mcd(d, cache_dir=cache)
    assert time.perf_counter() - t < 1.0
    assert second.checksum() == first.checksum() and second.name == first.name
    # a changed source file invalidates its month (and only that one would be re-read)
    p = d / "clim_aveEUV" / "clim_05_me.nc"
    st = p.stat()
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns + 10_000_000_000))
    with pytest.raises(MCDFileError, match=r"clim_05_me\.nc: cannot open.*cache hit"):
        read_mcd(d, cache_dir=cache)


def test_unwritable_cache_warns_and_still_reads(tmp_path):
    d = write_synthetic_mcd(tmp_path / "m", version="5.3", months=range(1, 13))
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("x")
    with pytest.warns(MCDWarning, match="not writable"):
        g = read_mcd(d, cache_dir=blocker / "sub")
    assert g.wind_east_ms.shape[0] == 12


def test_prepare_one_full_size_month_under_2s(tmp_path):
    # the real grid: 64 lon x 49 lat x 12 UT x 53 levels (v6.1); variables the reader reads
    d = write_synthetic_mcd(tmp_path / "full", version="6.1", months=[1], full_size=True, all_variables=False)
    me, sd = d / "clim_aveEUV" / "clim_01_me.nc", d / "clim_aveEUV" / "clim_01_sd.nc"
    t = time.perf_counter()
    ds = mcd._open(me)
    grid = mcd._grid_of(ds, me)
    ds.close()
    orog, z0, _ = mcd._read_mountain(d / "mountain.nc", grid.lat, grid.lon.size, grid.lat.size)
    arrays, _ = mcd._prepare_month(me, sd, orog, z0, 2.5, H, None)
    elapsed = time.perf_counter() - t
    assert arrays["wind_east_ms"].shape == (12, 49, 64)
    assert elapsed < 2.0
    e = expected("clim", 1, 2.0, -90.0 + 3.75 * 30, -180.0 + 5.625 * 40)
    assert arrays["wind_east_ms"][1, 30, 40] == pytest.approx(e["u"], rel=1e-5)


# ------------------------------------------------------------------------- bad inputs

def test_missing_inputs_name_the_file(tmp_path):
    with pytest.raises(MCDFileError, match="does not exist"):
        read_mcd(tmp_path / "nowhere")
    d = write_synthetic_mcd(tmp_path / "m", months=[m for m in range(1, 13) if m != 4])
    with pytest.raises(MCDFileError, match=r"clim_04_me\.nc: file not found"):
        read_mcd(d)
    d2 = write_synthetic_mcd(tmp_path / "m2")
    (d2 / "mountain.nc").unlink()
    with pytest.raises(MCDFileError, match=r"mountain\.nc: file not found"):
        read_mcd(d2)
    assert list_mcd_scenarios(d2) == []
    d3 = write_synthetic_mcd(tmp_path / "m3")
    (d3 / "clim_aveEUV" / "clim_09_sd.nc").unlink()
    with pytest.raises(MCDFileError, match=r"clim_09_sd\.nc: file not found"):
        read_mcd(d3)


@pytest.mark.parametrize("var,where", [("rho", "clim_01_me.nc"), ("aps", "clim_01_me.nc"),
                                       ("z0", "mountain.nc"), ("tau_pref_gcm", "clim_01_me.nc")])
def test_missing_variable(tmp_path, var, where):
    d = write_synthetic_mcd(tmp_path / "m", omit_variables=(var,))
    with pytest.raises(MCDFileError, match=rf"{where}: variable '{var}' is missing"):
        read_mcd(d, use_cache=False)


def test_missing_sw_flux_only_warns(tmp_path):
    d = write_synthetic_mcd(tmp_path / "m", version="5.3", with_sw_flux=False)
    with pytest.warns(MCDWarning, match="fluxsurf_dn_sw"):
        g = read_mcd(d, use_cache=False)
    assert g.surface_sw_flux_wm2 is None


def test_truncated_file(tmp_path):
    d = write_synthetic_mcd(tmp_path / "m")
    p = d / "clim_aveEUV" / "clim_05_me.nc"
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(MCDFileError, match=r"clim_05_me\.nc: (truncated|cannot open|cannot read)"):
        read_mcd(d, use_cache=False)


def _rewrite(src, dst, *, drop=(), replace=None):
    """Copy a netCDF file, dropping variables or replacing one variable's data/dims."""
    import netCDF4

    replace = replace or {}
    with netCDF4.Dataset(src) as a, netCDF4.Dataset(dst, "w", format="NETCDF3_64BIT_OFFSET") as b:
        for name, dim in a.dimensions.items():
            b.createDimension(name, len(dim))
        for name, (dims, values) in replace.items():
            for k, n in zip(dims, np.shape(values)):
                if k not in b.dimensions:
                    b.createDimension(k, n)
        for name, v in a.variables.items():
            if name in drop:
                continue
            if name in replace:
                dims, values = replace[name]
                b.createVariable(name, "f4", dims, **({"fill_value": -1e30} if np.ma.isMaskedArray(values) else {}))[:] = values
            else:
                b.createVariable(name, v.dtype, v.dimensions)[:] = v[:]


def test_wrong_dimensions_and_fill_values(tmp_path):
    d = write_synthetic_mcd(tmp_path / "m")
    p = d / "clim_aveEUV" / "clim_03_me.nc"
    tmp = tmp_path / "x.nc"
    # u with (Time, latitude, longitude): wrong dims
    os.replace(p, tmp)
    _rewrite(tmp, p, replace={"u": (("Time", "latitude", "longitude"), np.zeros((12, 13, 12)))})
    with pytest.raises(MCDFileError, match=r"clim_03_me\.nc: variable 'u' has shape"):
        read_mcd(d, use_cache=False)
    # temp dims in the wrong order
    _rewrite(tmp, p, replace={"temp": (("Time", "latitude", "altitude", "longitude"), np.full((12, 13, 4, 12), 200.0))})
    with pytest.raises(MCDFileError, match=r"clim_03_me\.nc: variable 'temp' has dimensions"):
        read_mcd(d, use_cache=False)
    # ps with fill values: no silent zeros
    ps = np.ma.masked_array(np.full((12, 13, 12), 600.0), mask=np.zeros((12, 13, 12), bool))
    ps.mask[3, 4, 5] = True
    _rewrite(tmp, p, replace={"ps": (("Time", "latitude", "longitude"), ps)})
    with pytest.raises(MCDFileError, match=r"clim_03_me\.nc: variable 'ps' has 1 fill"):
        read_mcd(d, use_cache=False)
    os.replace(tmp, p)
    # mountain.nc on another grid
    m = d / "mountain.nc"
    os.replace(m, tmp)
    _rewrite(tmp, m, replace={"z0": (("lat2", "longitude"), np.full((7, 12), 0.01))})
    with pytest.raises(MCDFileError, match=r"mountain\.nc: variable 'z0' has shape"):
        read_mcd(d, use_cache=False)
    os.replace(tmp, m)
    # a month on a different grid
    other = write_synthetic_mcd(tmp_path / "o", months=[6], n_lat=7)
    os.replace(other / "clim_aveEUV" / "clim_06_me.nc", d / "clim_aveEUV" / "clim_06_me.nc")
    with pytest.raises(MCDFileError, match=r"clim_06_me\.nc: grid differs"):
        read_mcd(d, use_cache=False)


def test_read_mcd_rejects_bad_height(tmp_path):
    d = write_synthetic_mcd(tmp_path / "m")
    with pytest.raises(ValueError, match="rover_height_m"):
        read_mcd(d, rover_height_m=0.0)


# ------------------------------------------------------------------------- end to end

@pytest.mark.parametrize("version", ["6.1", "5.3"])
def test_simulate_on_synthetic_mcd(tmp_path, version):
    from sim_core import from_dict
    from sim_core.environment.build import build_environment
    from sim_core.montecarlo import simulate

    d = write_synthetic_mcd(tmp_path / "m", version=version)
    params = from_dict({"environment": {"climate": "mcd", "mcd_dir": str(d)},
                        "mission": {"n_rovers": 4, "duration_sols": 1}})
    res = simulate(params)
    assert res.completed and np.all(np.isfinite(res.lat_deg)) and np.any(res.distance_m > 0)
    assert res.provenance["climate"] == f"MCD v{version} clim"
    terrain, climate = build_environment(params.environment)
    assert build_environment(params.environment)[1] is climate  # cached in-process
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert climate.checksum() == read_mcd(d).checksum()
