"""Tests for sim_core.output (JSON, CF trajectory NetCDF, track map PNG)."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from sim_core import output
from sim_core.output import (
    plot_track_map,
    split_track_segments,
    write_json,
    write_trajectories_netcdf,
)

xr = pytest.importorskip("xarray")


@pytest.fixture()
def dataset() -> dict:
    """3 rovers: #0 dies early (NaN padding), #1 crosses lon 360->0, #2 crosses the N pole."""
    n_obs = 50
    t = np.arange(n_obs) * 3600.0
    k = np.arange(n_obs)
    lat = np.full((3, n_obs), np.nan, dtype=np.float32)
    lon = np.full((3, n_obs), np.nan, dtype=np.float32)
    lat[0, :20], lon[0, :20] = -10.0 + 0.1 * k[:20], 100.0 + 0.2 * k[:20]
    lat[1], lon[1] = 5.0, np.mod(350.0 + 0.5 * k, 360.0)
    colat = 85.0 + 0.4 * k  # walks over the pole along a meridian
    lat[2] = np.where(colat <= 90, colat, 180 - colat)
    lon[2] = np.where(colat <= 90, 40.0, 220.0)
    per_rover = {
        "distance_m": (np.array([1.5e4, 2.2e5, 3.3e4]), "m", "distance travelled"),
        "lifetime_s": (np.array([19 * 3600.0, np.nan, 49 * 3600.0]), "s", "rover lifetime"),
        "alive_at_end": (np.array([False, True, True]), "1", "rover alive at end of run"),
    }
    return dict(time_s=t, lat_deg=lat, lon_deg=lon, rover_id=np.array([7, 8, 9]), per_rover=per_rover,
                global_attrs={"seed": 1234, "parameters_json": json.dumps({"n": 3}), "sim_version": "0.1.0"})


def _open_strict(path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = xr.open_dataset(path)
        ds.load()
    return ds


def test_netcdf_roundtrip_and_cf(tmp_path, dataset):
    path = tmp_path / "tracks.nc"
    write_trajectories_netcdf(path, **dataset)
    ds = _open_strict(path)
    assert ds.sizes == {"trajectory": 3, "obs": 50}
    np.testing.assert_array_equal(ds["trajectory"].values, [7, 8, 9])
    np.testing.assert_array_equal(ds["lat"].values, dataset["lat_deg"])  # NaN == NaN here
    np.testing.assert_array_equal(ds["lon"].values, dataset["lon_deg"])
    assert np.isnan(ds["lat"].values[0, 20:]).all()
    # time decodes to datetimes; elapsed seconds round-trip; padding is NaT
    assert np.issubdtype(ds["time"].dtype, np.datetime64)
    elapsed = (ds["time"].values - np.datetime64("2000-01-01T00:00:00")) / np.timedelta64(1, "s")
    np.testing.assert_allclose(elapsed[1], dataset["time_s"])
    assert np.isnat(ds["time"].values[0, 20:]).all() and not np.isnat(ds["time"].values[0, :20]).any()
    # CF attributes
    assert ds.attrs["Conventions"] == "CF-1.8" and ds.attrs["featureType"] == "trajectory"
    for key in ("title", "history", "source"):
        assert ds.attrs[key]
    assert ds.attrs["seed"] == 1234 and json.loads(ds.attrs["parameters_json"]) == {"n": 3}
    assert ds["trajectory"].attrs["cf_role"] == "trajectory_id"
    assert ds["lat"].attrs["standard_name"] == "latitude" and ds["lat"].attrs["units"] == "degrees_north"
    assert ds["lon"].attrs["standard_name"] == "longitude" and ds["lon"].attrs["units"] == "degrees_east"
    assert ds["time"].attrs["standard_name"] == "time"
    assert ds["time"].encoding["units"].startswith("seconds since ")
    for name, (values, units, long_name) in dataset["per_rover"].items():
        assert ds[name].dims == ("trajectory",)
        assert ds[name].attrs["units"] == units and ds[name].attrs["long_name"] == long_name
        np.testing.assert_array_equal(ds[name].values, values)
    ds.close()
    # compression really on
    import netCDF4

    with netCDF4.Dataset(path) as nc:
        assert nc.data_model == "NETCDF4"
        filters = nc["lat"].filters()
        assert filters["zlib"] and filters["shuffle"]


def test_netcdf_start_utc_and_per_obs(tmp_path, dataset):
    path = tmp_path / "tracks.nc"
    speed = np.where(np.isfinite(dataset["lat_deg"]), 1.0, np.nan)
    write_trajectories_netcdf(path, **dataset, start_utc="2031-03-05T06:00:00Z",
                              per_obs={"speed_m_s": (speed, "m s-1", "rover speed")})
    ds = _open_strict(path)
    assert ds["time"].values[1, 1] == np.datetime64("2031-03-05T07:00:00")
    assert ds["speed_m_s"].encoding["coordinates"] == "time lat lon"
    assert {"time", "lat", "lon"} <= set(ds["speed_m_s"].coords)
    ds.close()
    write_trajectories_netcdf(path, **dataset, start_utc="2031-03-05T08:00:00+02:00")
    with _open_strict(path) as ds:
        assert ds["time"].values[1, 0] == np.datetime64("2031-03-05T06:00:00")


def _snapshot(directory):
    return {p.name: p.read_bytes() for p in directory.iterdir()}


@pytest.mark.parametrize("target_exists", [False, True])
def test_netcdf_atomic_on_failure(tmp_path, dataset, target_exists):
    path = tmp_path / "tracks.nc"
    if target_exists:
        write_trajectories_netcdf(path, **dataset)
    before = _snapshot(tmp_path)
    bad = dict(dataset, per_rover={**dataset["per_rover"], "bad_var": (np.zeros(2), "m", "wrong length")})
    with pytest.raises(ValueError, match="bad_var"):
        write_trajectories_netcdf(path, **bad)
    assert _snapshot(tmp_path) == before  # no temp file, old file byte-identical (or still absent)
    # failure in the very last step (global attributes) behaves the same
    with pytest.raises(TypeError, match="oops"):
        write_trajectories_netcdf(path, **dict(dataset, global_attrs={"oops": object()}))
    assert _snapshot(tmp_path) == before


def test_netcdf_rejects_bad_inputs(tmp_path, dataset):
    with pytest.raises(ValueError, match="lon_deg"):
        write_trajectories_netcdf(tmp_path / "x.nc", **dict(dataset, lon_deg=dataset["lon_deg"][:, :5]))
    with pytest.raises(ValueError, match="Conventions"):
        write_trajectories_netcdf(tmp_path / "x.nc", **dict(dataset, global_attrs={"Conventions": "x"}))
    assert list(tmp_path.iterdir()) == []


def test_write_json(tmp_path):
    path = tmp_path / "summary.json"
    write_json(path, {"b": np.float32(1.5), "a": np.arange(3), "nan": float("nan"),
                      "arr": np.array([1.0, np.nan, np.inf]), "n": np.int64(4), "ok": np.bool_(True),
                      "nested": {"x": (np.float64(np.nan),)}})
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"a": [0, 1, 2], "arr": [1.0, None, None], "b": 1.5, "n": 4,
                                "nan": None, "nested": {"x": [None]}, "ok": True}
    assert text.index('"a"') < text.index('"b"') and '\n  "a"' in text  # sorted, indent 2
    before = _snapshot(tmp_path)
    with pytest.raises(TypeError):
        write_json(path, {"x": object()})
    assert _snapshot(tmp_path) == before


def test_atomic_cleans_up_when_replace_fails(tmp_path, monkeypatch):
    path = tmp_path / "s.json"
    write_json(path, {"v": 1})
    before = _snapshot(tmp_path)

    def boom(src, dst):
        raise OSError("disk on fire")

    monkeypatch.setattr(output.os, "replace", boom)
    with pytest.raises(OSError, match="disk on fire"):
        write_json(path, {"v": 2})
    assert _snapshot(tmp_path) == before


def test_split_track_segments():
    lon = np.array([355.0, 358.0, 1.0, 4.0, np.nan, 10.0, 12.0])
    lat = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    pieces = split_track_segments(lat, lon)
    assert [p[1].tolist() for p in pieces] == [[355.0, 358.0], [1.0, 4.0], [10.0, 12.0]]
    assert [p[0].tolist() for p in pieces] == [[0.0, 1.0], [2.0, 3.0], [5.0, 6.0]]
    # negative longitudes are wrapped; pole crossing (jump of exactly 180) is split
    pieces = split_track_segments([88.0, 89.5, 89.5, 88.0], [-20.0, -20.0, 160.0, 160.0])
    assert [p[1].tolist() for p in pieces] == [[340.0, 340.0], [160.0, 160.0]]
    assert split_track_segments([np.nan], [np.nan]) == []


def test_split_no_long_segments(dataset):
    for la, lo in zip(dataset["lat_deg"], dataset["lon_deg"]):
        for p_la, p_lo in split_track_segments(la, lo):
            assert np.all(np.isfinite(p_la)) and np.all((p_lo >= 0) & (p_lo < 360))
            if p_lo.size > 1:
                assert np.abs(np.diff(p_lo)).max() < 180.0


@pytest.mark.parametrize("dlat", [-1.0, 1.0])
def test_plot_track_map(tmp_path, dataset, dlat):
    import matplotlib.image

    n_lat, n_lon = 180, 3600  # wide grid -> exercises downsampling
    lat0 = 89.5 if dlat < 0 else -89.5
    yy, xx = np.meshgrid(np.arange(n_lat), np.arange(n_lon), indexing="ij")
    height = 4000.0 * np.sin(xx / 300.0) * np.cos(yy / 30.0)
    path = tmp_path / "map.png"
    plot_track_map(path, height_m=height, lat0_deg=lat0, dlat_deg=dlat, lon0_deg=-179.95, dlon_deg=0.1,
                   lat_deg=dataset["lat_deg"], lon_deg=dataset["lon_deg"], title="test", dpi=60)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = matplotlib.image.imread(path)
    assert img.ndim == 3 and img.shape[2] in (3, 4) and img.shape[1] > img.shape[0] > 100
    assert [p.name for p in tmp_path.iterdir()] == ["map.png"]


def test_coverage_map_puts_cells_where_they_are(tmp_path):
    """A covered box at 30-40 N, 90-100 E lands at the right place of the axes (north up, east right)."""
    import matplotlib.image as mpimg

    lat_e, lon_e = np.arange(-90.0, 90.01, 1.0), np.arange(0.0, 360.01, 1.0)
    first = np.full((180, 360), np.nan)
    first[120:130, 90:100] = 3.0  # rows south -> north: row 120 is 30-31 N
    path = tmp_path / "cov.png"
    output.plot_coverage_map(path, first_visit_sol=first, lat_edges_deg=lat_e, lon_edges_deg=lon_e, title="t")
    img = mpimg.imread(path)[..., :3]
    grey = np.all(np.abs(img - 0.92) < 0.01, axis=-1)  # the axes' never-covered background
    # the axes: rows/columns that are mostly background (antialiased text elsewhere is not)
    rows = np.flatnonzero(grey.sum(axis=1) > 0.5 * grey.sum(axis=1).max())
    cols = np.flatnonzero(grey.sum(axis=0) > 0.5 * grey.sum(axis=0).max())
    top, bottom, left, right = rows.min(), rows.max(), cols.min(), cols.max()
    box = img[top:bottom + 1, left:right + 1]
    coloured = (np.ptp(box, axis=-1) > 0.2)  # viridis colours are far from grey
    r, c = np.nonzero(coloured)
    assert r.size > 0
    x = (c.mean() + 0.5) / box.shape[1] * 360.0
    y = 90.0 - (r.mean() + 0.5) / box.shape[0] * 180.0
    assert x == pytest.approx(95.0, abs=2.0) and y == pytest.approx(35.0, abs=2.0)
