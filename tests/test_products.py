"""Products of a real (small) run: CF trajectories with per-sample quantities, GeoJSON tracks,
permissions, and maps/plots that say what was run."""

from __future__ import annotations

import json
import os
import stat
import warnings
from datetime import datetime, timezone

import numpy as np
import pytest

from sim_core import marstime
from sim_core.constants import SOL_S
from sim_core.environment.build import build_environment
from sim_core.montecarlo import simulate
from sim_core.params import from_dict
from sim_core.products import PRODUCT_FILES, run_title, save_products, track_samples

xr = pytest.importorskip("xarray")

# Olympus Mons summit (MOLA ~21.2 km) and the floor of Hellas Planitia (5-8 km below the areoid)
OLYMPUS, HELLAS = (18.65, 226.2), (-42.4, 70.5)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    p = from_dict({"mission": {"n_rovers": 4, "duration_sols": 0.6, "start": {"ls_deg": 90.0, "mars_year": 37},
                               "spawn": {"model": "points", "points": [list(OLYMPUS), list(HELLAS)]}},
                   "seed": 3})
    env = build_environment(p.environment, p.rover.radius_m)
    result = simulate(p, environment=env)
    out = tmp_path_factory.mktemp("products")
    old = os.umask(0o022)
    try:
        paths = save_products(result, out, terrain=env[0], climate=env[1])
    finally:
        os.umask(old)
    return result, env, out, paths


def test_every_product_is_written_readable_by_others(run):
    _, _, out, paths = run
    assert set(paths) == set(PRODUCT_FILES)
    assert sorted(p.name for p in out.iterdir()) == sorted(PRODUCT_FILES.values())  # no temporaries left
    for p in out.iterdir():
        assert stat.S_IMODE(p.stat().st_mode) == 0o644, p.name


def test_trajectories_are_cf_and_decode_cleanly(run):
    from test_output import _cf_failures

    result, _, out, _ = run
    path = out / "trajectories.nc"
    assert _cf_failures(path) == []
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = xr.open_dataset(path)
        ds.load()
    assert {"time", "lat", "lon"} <= set(ds.coords)
    for name in ("speed_ms", "height_m", "ls_deg", "ltst_h"):
        assert ds[name].dims == ("trajectory", "obs") and ds[name].attrs["grid_mapping"] == "crs"
    # time: seconds since the start, whose UTC is the instant of Ls 90 in Mars year 37
    start = datetime.fromisoformat(ds.attrs["start_utc"].replace("Z", "+00:00"))
    assert float(marstime.mars_ls_deg(marstime.utc_to_j2000_tt_days(start))) == pytest.approx(90.0, abs=1e-5)
    assert ds.attrs["start_mars_year"] == 37 and ds.attrs["start_ls_deg"] == 90.0
    elapsed = (ds["time"].values[0] - np.datetime64(start.replace(tzinfo=None))) / np.timedelta64(1, "s")
    np.testing.assert_allclose(elapsed, result.time_s, atol=2e-3)
    assert result.time_s[-1] == 52800.0 and ds.attrs["time_coverage_duration"] == "PT14H40M"  # 0.6 sol = 53265 s, every 600 s
    assert ds["lifetime_sols"].attrs["units"].endswith(" s")  # udunits has no "sol"
    np.testing.assert_allclose(ds["lifetime_sols"].values * float(ds["lifetime_sols"].attrs["units"].split()[0]),
                               np.minimum(result.lifetime_s, 0.6 * SOL_S), rtol=1e-9)
    ds.close()


def test_per_sample_quantities(run):
    result, env, _, _ = run
    s = track_samples(result, env[0])
    # heights at the spawn points, against the published MOLA numbers (4 px/deg grid smooths the summit)
    assert s["height_m"][0, 0] > 19_000 and s["height_m"][1, 0] < -5_500  # the Hellas floor lies 5-8 km deep
    # speed integrates to the kernel's own distance (which sums every 20 s step; the track every 600 s)
    dt = np.diff(result.time_s)
    travelled = np.nansum(s["speed_ms"][:, 1:] * dt, axis=1)
    np.testing.assert_allclose(travelled, result.distance_m, rtol=0.05, atol=50.0)
    # Ls: 90 at the start, rising ~0.5 deg per sol (0.46-0.6 over a Mars year)
    assert s["ls_deg"][0, 0] == pytest.approx(90.0, abs=1e-6)
    rate = (s["ls_deg"][0, -1] - s["ls_deg"][0, 0]) / (result.time_s[-1] / SOL_S)
    assert 0.40 < rate < 0.62
    # local true solar time: 24 h per sol, 1 h per 15 deg of longitude (Olympus is 155.7 deg east of Hellas)
    dh = np.mod(s["ltst_h"][0, 0] - s["ltst_h"][1, 0], 24.0)
    assert dh == pytest.approx(np.mod((OLYMPUS[1] - HELLAS[1]) / 15.0, 24.0), abs=0.01)
    k = 40  # Hellas rover: barely moves in 40 samples
    adv = np.mod(s["ltst_h"][1, k] - s["ltst_h"][1, 0] - (result.track_lon_deg[1, k] - HELLAS[1]) / 15.0, 24.0)
    assert adv == pytest.approx(result.time_s[k] / SOL_S * 24.0, abs=0.05)  # equation of time drifts minutes


def test_geojson_product(run):
    result, _, out, _ = run
    doc = json.loads((out / "tracks.geojson").read_text())
    assert len(doc["features"]) == result.rover_index.size
    stats = json.loads((out / "stats.json").read_text())
    for f, d in zip(doc["features"], result.distance_m):
        assert f["properties"]["distance_km"] == pytest.approx(d / 1e3)
        assert f["properties"]["lifetime_sols"] == pytest.approx(0.6, abs=1e-3)  # to the 20 s step
        assert f["geometry"]["type"] in ("LineString", "MultiLineString")
        c = np.array(f["geometry"]["coordinates"] if f["geometry"]["type"] == "LineString"
                     else sum(f["geometry"]["coordinates"], []))
        assert np.all(np.abs(c[:, 0]) <= 180.0) and np.all(np.abs(c[:, 1]) <= 90.0)
    assert doc["seed"] == stats["seed"] == 3
    start = doc["features"][1]["geometry"]["coordinates"]
    start = start[0] if doc["features"][1]["geometry"]["type"] == "LineString" else start[0][0]
    assert start == pytest.approx([HELLAS[1], HELLAS[0]], abs=1e-5)


def test_start_utc_of_a_mars_year():
    """Mars year 37 began (Ls 0) on 2022-12-26 (Piqueux et al. 2015 calendar)."""
    t = marstime.j2000_tt_days_to_utc(marstime.start_instant(ls_deg=0.0, mars_year=37))
    assert t.date().isoformat() == "2022-12-26"
    u = datetime(2030, 5, 1, 12, tzinfo=timezone.utc)
    assert abs((marstime.j2000_tt_days_to_utc(marstime.utc_to_j2000_tt_days(u)) - u).total_seconds()) < 1e-3


def test_titles_say_what_was_run(run):
    import dataclasses

    from sim_core.products import _region

    result = run[0]
    title = run_title(result)
    assert title.splitlines()[0] == "4 rovers, fixed lifetime 80 sol, run 0.6 sol"
    assert "start Ls 90.0 deg, Mars year 37 (" in title and "reference climate" in title
    assert "spawn at 2 points" in title and "seed 3" in title
    # random lifetimes and no duration: the run lasts as long as the longest life
    p = result.params
    p2 = dataclasses.replace(p, mission=dataclasses.replace(
        p.mission, duration_sols=None, lifetime=dataclasses.replace(p.mission.lifetime, model="exponential",
                                                                    mean_sols=2.0)))
    longest = float(result.lifetime_s.max()) / SOL_S
    line = run_title(dataclasses.replace(result, params=p2)).splitlines()[0]
    assert line == f"4 rovers, exponential lifetime, mean 2 sol, run {longest:.3g} sol (to the last rover's end)"
    # the two spawn points are 156 deg of longitude apart: the globe is the better map
    assert _region(result) is None


def test_regional_run_maps_zoom_to_the_landing_ellipse(tmp_path):
    from sim_core.products import _region, save_map_products

    p = from_dict({"mission": {"n_rovers": 5, "duration_sols": 0.3,
                               "spawn": {"model": "landing_site", "lat_deg": -4.6, "lon_deg": 137.4,
                                         "semi_major_km": 30, "semi_minor_km": 10}}, "seed": 1})
    env = build_environment(p.environment, p.rover.radius_m)
    result = simulate(p, environment=env)
    w, e, s, n = _region(result)
    assert w < 137.4 < e and s < -4.6 < n and e - w < 10.0  # a few degrees around the site
    paths = save_map_products(result, tmp_path, env[0])
    assert set(paths) == {"map", "coverage"}
    import matplotlib.image

    assert matplotlib.image.imread(paths["map"]).shape[1] > 1000
    assert "landing ellipse at 4.60 S 137.40 E (30 x 10 km, 1 sigma)" in run_title(result)


def test_tracks_survive_a_failure_in_the_metrics(run, tmp_path, monkeypatch):
    """The products that need only the tracks are on disk before the metrics run."""
    from sim_core.metrics import mission

    result, env, _, _ = run

    def broken(*args, **kwargs):
        raise RuntimeError("metrics broke")

    monkeypatch.setattr(mission, "metrics_with_partial", broken)  # what save_products calls
    with pytest.raises(RuntimeError, match="metrics broke"):
        save_products(result, tmp_path, terrain=env[0], climate=env[1])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tracks.geojson", "trajectories.nc"]
    with pytest.raises(ValueError, match="summary products"):
        from sim_core.products import save_summary_products

        save_summary_products(result, tmp_path, products=("map",))
