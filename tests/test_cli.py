"""The ``tumbleweed`` command: main job outputs, verify tables, bad input writes nothing."""

import json
import shutil
import subprocess
import sys
import warnings

import numpy as np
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
    # a verdict per test and integrator, and the summary line
    assert r.stdout.count("PASS ") == 10 and "FAIL" not in r.stdout
    assert "10 of 10 passed" in r.stdout


def test_verify_fails_with_nonzero_exit_when_a_reference_disagrees(monkeypatch, capsys):
    # fault injection: a reference 0.5 m/s off makes the error independent of dt (order ~0)
    import sim_core.verification as V
    from sim_core.cli import main

    real = V.reference_velocity
    monkeypatch.setattr(V, "reference_velocity", lambda case, t: real(case, t) + 0.5)
    assert main(["verify", "--dt", "1,0.1"]) == 1
    out = capsys.readouterr().out
    assert "FAIL  test1" in out and "FAILED:" in out and "test3" not in out.split("FAILED:")[1]  # test 3 checks vmax


def test_verdict_rules():
    from sim_core.verification import ERROR_PER_STEP_MAX, verdict

    good = [{"dt_s": dt, "err_max": 0.5 * dt} for dt in (1.0, 0.1, 0.01)]
    assert verdict(good)[0]
    flat = [{"dt_s": dt, "err_max": 1e-3} for dt in (1.0, 0.1, 0.01)]  # does not converge
    ok, why = verdict(flat)
    assert not ok and "order" in why
    big = [{"dt_s": 0.1, "err_max": 2 * ERROR_PER_STEP_MAX * 0.1}]
    ok, why = verdict(big)
    assert not ok and "exceeds" in why


def test_all_parameter_errors_reported_at_once(tmp_path):
    params = tmp_path / "p.yaml"
    params.write_text("rover: {mass_kg: -3, colour: red}\nnumerics: {dt_s: 0}\nmetrics: {network: {relays: [[100, 0]]}}\n")
    out = tmp_path / "out"
    r = _run("simulate", str(params), "--set", "mission.n_rovers=0", "--set", "mission.lifetime.shape=2", "--out", str(out))
    assert r.returncode == 2
    for field in ("rover.mass_kg", "rover.colour", "numerics.dt_s", "metrics.network.relays[0].lat_deg",
                  "mission.n_rovers", "mission.lifetime.shape"):
        assert field in r.stderr, field
    assert "6 invalid parameters" in r.stderr
    assert not out.exists()


def test_set_and_seed_override_the_file(tmp_path):
    params = tmp_path / "p.yaml"
    params.write_text("mission: {n_rovers: 50, duration_sols: 5}\nseed: 1\n")
    out = tmp_path / "out"
    r = _run("simulate", str(params), "--set", "mission.n_rovers=3", "--set", "mission.duration_sols=0.2",
             "--set", "metrics.enabled=false", "--set", "mission.spawn={model: points, points: [[10, 20]]}",
             "--seed", "7", "--out", str(out))
    assert r.returncode == 0, r.stderr
    stats = json.loads((out / "stats.json").read_text())
    p = stats["parameters"]
    assert p["mission"]["n_rovers"] == 3 and p["mission"]["duration_sols"] == 0.2 and stats["seed"] == 7
    assert p["metrics"]["enabled"] is False and p["mission"]["spawn"]["points"] == [[10.0, 20.0]]
    # the file's other values stay; a malformed assignment is named
    r = _run("simulate", str(params), "--set", "rover.radius_m", "--out", str(tmp_path / "o2"))
    assert r.returncode == 2 and "KEY=VALUE" in r.stderr and not (tmp_path / "o2").exists()
    r = _run("simulate", "--set", "rover.radius_m.x=1", "--out", str(tmp_path / "o3"))
    assert r.returncode == 2 and "rover.radius_m: expected a number" in r.stderr


def test_params_lists_every_parameter():
    from sim_core.params import parameter_schema

    schema = parameter_schema()
    r = _run("params")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    heads = [ln for ln in lines if not ln.startswith(" ")]
    assert len(heads) == len(schema)
    by_name = {ln.split()[0]: ln for ln in heads}
    assert "[kg]" in by_name["rover.mass_kg"] and "default 20.0" in by_name["rover.mass_kg"]
    assert "0 < x <= 10000" in by_name["rover.mass_kg"]
    assert "one of semi_implicit | euler" in by_name["numerics.integrator"]
    assert any("total rover mass" in ln for ln in lines)
    r = _run("params", "--json", "numerics.")
    rows = json.loads(r.stdout)
    assert [x["name"] for x in rows] == [x["name"] for x in schema if x["name"].startswith("numerics.")]
    assert _run("params", "nosuch.").returncode == 2


def test_cost_estimate_and_refusal(tmp_path):
    out = tmp_path / "out"
    r = _run("simulate", "--set", "mission.n_rovers=10000000", "--out", str(out))
    assert r.returncode == 2 and "refusing" in r.stderr and "--force" in r.stderr
    assert "rover-steps" in r.stderr and not out.exists()
    # --force lifts the cap; --dry-run stops after the estimate (nothing runs, nothing written)
    r = _run("simulate", "--set", "mission.n_rovers=10000000", "--force", "--dry-run", "--out", str(out))
    assert r.returncode == 0 and "3.55e+12 rover-steps" in r.stderr and not out.exists()


def test_cost_estimate_counts():
    from sim_core.constants import SOL_S
    from sim_core.cost import estimate_cost
    from sim_core.params import from_dict

    p = from_dict({"mission": {"n_rovers": 10, "duration_sols": 2}, "numerics": {"dt_s": 10, "output_interval_s": 100}})
    c = estimate_cost(p, threads=1)
    assert c.rover_steps == pytest.approx(10 * 2 * SOL_S / 10)
    assert c.samples_per_rover == int(2 * SOL_S / 10) // 10 + 1
    assert c.memory_bytes >= 10 * c.samples_per_rover * 8
    # exponential lifetimes capped by the duration: E[min(T, c)] = mean (1 - exp(-c / mean))
    p = from_dict({"mission": {"n_rovers": 1, "duration_sols": 80, "lifetime": {"model": "exponential", "mean_sols": 80}}})
    assert estimate_cost(p).rover_sols == pytest.approx(80 * (1 - np.exp(-1)))


def test_progress_phases_and_euler_warning(tmp_path):
    # without the semi-stochastic gusts explicit Euler at 20 s overshoots but stays bounded
    r = _run("simulate", "--set", "mission.n_rovers=2", "--set", "mission.duration_sols=0.05",
             "--set", "numerics.integrator=euler", "--set", "environment.variability.enabled=false",
             "--out", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    err = r.stderr
    assert "warning" in err and "euler" in err and "numerics.dt_s = 20 s" in err
    assert ("compiling the kernel (first run only) ... done in" in err) or ("loading the compiled kernel ... done in" in err)
    order = [err.index(s) for s in ("cost estimate", "loading terrain and climate ... done in", "kernel ... done in",
                                    "100.0 %", "writing trajectories.nc and tracks.geojson ... done in",
                                    "mission metrics ... done in", "writing maps, stats.json and plots ... done in")]
    assert order == sorted(order)
    r = _run("simulate", "--set", "mission.n_rovers=2", "--set", "mission.duration_sols=0.05",
             "--set", "numerics.integrator=euler", "--set", "numerics.dt_s=1", "--out", str(tmp_path / "o2"))
    assert r.returncode == 0 and "warning" not in r.stderr


def test_diverging_euler_is_a_clear_error_not_a_crash(tmp_path):
    # with gusts explicit Euler at 20 s diverges: the kernel stops the rover and the run is refused
    out = tmp_path / "out"
    r = _run("simulate", "--set", "mission.n_rovers=2", "--set", "mission.duration_sols=0.05",
             "--set", "numerics.integrator=euler", "--set", "environment.variability.enabled=true", "--out", str(out))
    assert r.returncode == 2, r.stderr
    assert "numerics.dt_s" in r.stderr and "diverged" in r.stderr and "semi_implicit" in r.stderr
    assert not out.exists()


def test_simulate_at_a_chosen_precision(tmp_path):
    """mission.precision in the CLI: rovers are added until the interval is narrow, the run is the
    fixed-size run of the final count and stats.json says how many rovers it took."""
    from sim_core.metrics import swarm_statistics
    from sim_core.montecarlo import simulate
    from sim_core.params import from_dict

    body = {"mission": {"n_rovers": 4, "duration_sols": 0.5,
                        "precision": {"response": "distance_km", "ci_halfwidth_rel": 0.3, "max_rovers": 2000}},
            "metrics": {"enabled": False}, "seed": 2}
    (tmp_path / "p.json").write_text(json.dumps(body))
    r = _run("simulate", str(tmp_path / "p.json"), "--out", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    assert "at mission.precision.max_rovers" in r.stderr and "precision: distance_km = " in r.stdout
    stats = json.loads((tmp_path / "out" / "stats.json").read_text())
    rep = stats["provenance"]["precision"]
    n = stats["parameters"]["mission"]["n_rovers"]
    assert rep["reached"] and rep["n_rovers"] == n > 4 and rep["batches"][0] == 4 and rep["batches"][-1] == n
    d = stats["statistics"]["distance_km"]
    assert 1.96 * d["std"] / d["n"] ** 0.5 / d["avg"] <= 0.3  # the interval really is that narrow
    fixed = simulate(from_dict({**body, "mission": {**body["mission"], "n_rovers": n, "precision": {}}}))
    assert d["avg"] == swarm_statistics(fixed)["distance_km"]["avg"]
    # max_rovers below the first batch is named before anything runs
    r = _run("simulate", str(tmp_path / "p.json"), "--set", "mission.precision.max_rovers=2", "--out",
             str(tmp_path / "o2"))
    assert r.returncode == 2 and "mission.precision.max_rovers" in r.stderr and not (tmp_path / "o2").exists()
