"""The ``tumbleweed`` command: main job outputs, verify tables, bad input writes nothing."""

import json
import shutil
import subprocess
import sys
import warnings

import pytest
import xarray as xr

from sim_core.environment.terrain import builtin_terrain


def _run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "sim_core.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=600)


def test_simulate_writes_products(tmp_path):
    params = tmp_path / "p.yaml"
    params.write_text("mission:\n  n_rovers: 12\n  duration_sols: 3\n  lifetime: {model: exponential, mean_sols: 2}\nseed: 5\n")
    out = tmp_path / "out"
    r = _run("simulate", str(params), "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "avg" in r.stdout and "rover-steps" in r.stdout and "100.0 %" in r.stderr
    stats = json.loads((out / "stats.json").read_text())
    assert stats["parameters"]["mission"]["n_rovers"] == 12 and stats["seed"] == 5
    assert stats["statistics"]["distance_km"]["n"] == 12
    assert stats["provenance"]["terrain_sha256"] == builtin_terrain().sha256
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = xr.open_dataset(out / "trajectories.nc")
    assert ds.attrs["featureType"] == "trajectory" and ds.sizes["trajectory"] == 12
    assert float(ds["distance_km"].mean()) == pytest.approx(stats["statistics"]["distance_km"]["avg"], rel=1e-6)
    ds.close()
    assert (out / "map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "coverage.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "plots.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert stats["metrics"]["coverage"]["global_fraction"] > 0


def test_short_run_without_a_complete_sol(tmp_path):
    # a tenth of a sol: no complete local sol, so per-sol budgets are undefined (null), not a crash
    params = tmp_path / "p.json"
    params.write_text('{"mission": {"n_rovers": 3, "duration_sols": 0.1}}')
    r = _run("simulate", str(params), "--out", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    assert "n/a" in r.stdout and (tmp_path / "out" / "stats.json").exists()


@pytest.mark.parametrize("content,field", [
    ('{"rover": {"mass_kg": -3}}', "rover.mass_kg"),
    ('{"rover": {"radius_m": 0}}', "rover.radius_m"),
    ('{"rover": {"rolling_friction": -1}}', "rover.rolling_friction"),
    ('{"numerics": {"dt_s": 0}}', "numerics.dt_s"),
    ('{"mission": {"lifetime": {"mean_sols": -5}}}', "mission.lifetime.mean_sols"),
    ('{"rover": {"mass_kg": NaN}}', "rover.mass_kg"),
    ('{"rover": {"colour": "red"}}', "rover.colour"),
])
def test_invalid_parameters_exit_nonzero_and_write_nothing(tmp_path, content, field):
    params = tmp_path / "p.json"
    params.write_text(content)
    out = tmp_path / "out"
    r = _run("simulate", str(params), "--out", str(out))
    assert r.returncode != 0 and field in r.stderr
    assert not out.exists()


def test_corrupt_terrain_is_named(tmp_path):
    src = builtin_terrain().source
    lbl = tmp_path / "megt90n000cb.lbl"
    shutil.copy(src.replace(".img", ".lbl") if src.endswith(".img") else src, lbl)
    (tmp_path / "megt90n000cb.img").write_bytes(b"\0" * 1000)  # truncated image
    params = tmp_path / "p.json"
    params.write_text(json.dumps({"environment": {"terrain": str(lbl)}, "mission": {"n_rovers": 2, "duration_sols": 1}}))
    r = _run("simulate", str(params), "--out", str(tmp_path / "out"))
    assert r.returncode != 0 and "megt90n000cb" in r.stderr
    assert not (tmp_path / "out").exists()


def test_verify_prints_tables_and_orders():
    r = _run("verify", "--dt", "1,0.1,0.01,0.001")
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("fitted order") == 10
    assert "test3: 0.2 rad slope pulse" in r.stdout and "max|dv|" in r.stdout
