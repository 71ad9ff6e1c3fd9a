"""docker/ and openapi/ artefacts checked with real parsers; the one-command local stack end to end."""

from __future__ import annotations

import re

import http.client
import json
import os
import signal
import subprocess
import sys
import time
import urllib.request

import pytest
import yaml
from dockerfile_parse import DockerfileParser

from conftest import ROOT, free_port, service_env


def _compose() -> dict:
    return yaml.safe_load((ROOT / "docker" / "docker-compose.yml").read_text())


def _interpolate(value: str, env: dict[str, str]) -> str:
    """Compose's ${VAR}, ${VAR:-default} and ${VAR:?error} (a missing required one raises KeyError)."""
    def one(m):
        name, op, arg = m.group(1), m.group(2), m.group(3) or ""
        if env.get(name):
            return env[name]
        if op == ":?":
            raise KeyError(f"{name}: {arg}")
        return arg if op == ":-" else ""

    return re.sub(r"\$\{([A-Z0-9_]+)(?:(:-|:\?)([^}]*))?\}", one, value)


def _compose_file(name: str) -> dict:
    return yaml.safe_load((ROOT / "docker" / name).read_text())


def _settings_of(env: dict, given: dict[str, str]):
    from service.core.config import Settings

    vals = {k: _interpolate(str(v), given) for k, v in env.items()}
    return Settings(_env_file=None, **{k[len("TUMBLEWEED_"):].lower(): v for k, v in vals.items()
                                       if k.startswith("TUMBLEWEED_") and v}), vals


def test_compose_file():
    c = _compose()
    s = c["services"]
    assert set(s) == {"redis", "minio", "minio-init", "api", "worker"}
    redis_cmd = s["redis"]["command"]
    assert isinstance(redis_cmd, list) and redis_cmd[0] == "redis-server"  # exec form
    assert redis_cmd[redis_cmd.index("--appendonly") + 1] == "yes"
    assert redis_cmd[redis_cmd.index("--maxmemory-policy") + 1] == "noeviction"
    assert redis_cmd[redis_cmd.index("--maxmemory") + 1].endswith("gb}")  # bounded, overridable
    # a password, required (no default): compose refuses to start without one
    pw = redis_cmd[redis_cmd.index("--requirepass") + 1]
    assert pw.startswith("${TUMBLEWEED_REDIS_PASSWORD:?")
    with pytest.raises(KeyError):
        _interpolate(pw, {})
    assert any(v.split(":")[1] == "/data" for v in s["redis"]["volumes"])
    for name in ("redis", "minio", "api", "worker"):
        hc = s[name]["healthcheck"]
        assert isinstance(hc["test"], list) and hc["test"][0] == "CMD"
    given = {"TUMBLEWEED_REDIS_PASSWORD": "pw", "MINIO_ROOT_PASSWORD": "mpw"}
    for name in ("api", "worker"):
        assert s[name]["depends_on"]["redis"]["condition"] == "service_healthy"
        assert s[name]["depends_on"]["minio-init"]["condition"] == "service_completed_successfully"
        assert isinstance(s[name]["command"], list)
        assert "volumes" not in s[name]  # no shared artifacts volume: everything goes through the store
        env = s[name]["environment"]
        settings, vals = _settings_of(env, given)
        assert settings.redis_url == "redis://:pw@redis:6379/0"  # the password reaches every client
        assert settings.artifacts == "s3://tumbleweed/artifacts" and vals["AWS_ENDPOINT_URL"] == "http://minio:9000"
        assert vals["AWS_SECRET_ACCESS_KEY"] == "mpw"  # MinIO's root credentials
        assert int(env["TUMBLEWEED_VISIBILITY_TIMEOUT_S"]) > int(env["TUMBLEWEED_HARD_TIME_LIMIT_S"]) \
            > int(env["TUMBLEWEED_SOFT_TIME_LIMIT_S"])
        # the lease, not the visibility timeout, bounds recovery; settings the app accepts
        assert float(env["TUMBLEWEED_LEASE_TTL_S"]) < int(env["TUMBLEWEED_VISIBILITY_TIMEOUT_S"]) / 10
    w = s["worker"]
    assert "container_name" not in w and "ports" not in w  # --scale worker=N
    assert w["command"][:3] == ["celery", "-A", "service.worker"] and "prefork" in w["command"]
    grace = int(str(w["stop_grace_period"]).rstrip("s"))
    assert grace > float(w["environment"]["TUMBLEWEED_WORKER_SOFT_SHUTDOWN_TIMEOUT_S"]) + 10
    assert set(c["volumes"]) >= {"redis-data", "minio-data"}
    assert s["api"]["build"]["dockerfile"] == "docker/Dockerfile"
    # the image carries the commit it was built from (provenance; the image has no git)
    assert s["api"]["build"]["args"]["TUMBLEWEED_COMMIT"].startswith("${TUMBLEWEED_COMMIT")
    for name in ("api", "minio"):  # loopback unless changed on purpose; Redis and MinIO's API not published
        assert all(p.startswith("127.0.0.1:") for p in s[name].get("ports", []))
    assert "ports" not in s["redis"]
    # the bucket is made by mc against the same credentials
    init = s["minio-init"]
    assert "mc mb --ignore-existing local/tumbleweed" in init["command"][0]
    assert init["environment"]["MINIO_ROOT_PASSWORD"] == s["minio"]["environment"]["MINIO_ROOT_PASSWORD"]


def test_compose_single_volume_mode():
    base, over = _compose(), _compose_file("docker-compose.local-volume.yml")
    for name in ("api", "worker"):
        env = {**base["services"][name]["environment"], **over["services"][name]["environment"]}
        settings, _ = _settings_of(env, {"TUMBLEWEED_REDIS_PASSWORD": "pw", "MINIO_ROOT_PASSWORD": "m"})
        assert settings.artifacts == "file:///artifacts"
        assert "artifacts:/artifacts" in over["services"][name]["volumes"]
    assert "artifacts" in over["volumes"]


def test_compose_worker_host():
    c = _compose_file("docker-compose.worker.yml")
    assert set(c["services"]) == {"worker"}
    w = c["services"]["worker"]
    assert w["command"][:2] == ["tumbleweed", "worker"] and "volumes" not in w and "ports" not in w
    for var in ("TUMBLEWEED_REDIS_URL", "TUMBLEWEED_ARTIFACTS_URL", "AWS_ENDPOINT_URL", "AWS_ACCESS_KEY_ID",
                "AWS_SECRET_ACCESS_KEY"):
        assert w["environment"][var].startswith("${" + var + ":?"), var  # required: no silent default
    # the command it runs exists and takes these settings
    import argparse

    from service.worker_cli import register

    parser = argparse.ArgumentParser(prog="tumbleweed")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(w["command"][1:])
    assert args.command == "worker" and args.concurrency == 1
    base = _compose()["services"]["worker"]["environment"]
    for k in ("TUMBLEWEED_SOFT_TIME_LIMIT_S", "TUMBLEWEED_HARD_TIME_LIMIT_S", "TUMBLEWEED_VISIBILITY_TIMEOUT_S",
              "TUMBLEWEED_LEASE_TTL_S"):
        assert w["environment"][k] == base[k], k  # same limits as the stack's own workers


def test_dockerfile():
    dfp = DockerfileParser(fileobj=open(ROOT / "docker" / "Dockerfile", "rb"))
    instr = dfp.structure
    froms = [i for i in instr if i["instruction"] == "FROM"]
    assert len(froms) >= 2  # multi-stage
    final = instr[[k for k, i in enumerate(instr) if i["instruction"] == "FROM"][-1]:]
    users = [i["value"] for i in final if i["instruction"] == "USER"]
    assert users and users[-1].split(":")[0] not in ("root", "0")
    cmd = [i for i in final if i["instruction"] == "CMD"][-1]["value"]
    assert json.loads(cmd)[0] == "uvicorn"  # exec form parses as a JSON array
    assert any(i["instruction"] == "COPY" and "--from=" in i["value"] for i in final)
    runs = " ".join(i["value"] for i in instr if i["instruction"] == "RUN")
    # the README's install step (venv + pip install of this project), with the service extra
    assert "python3 -m venv" in runs and "pip install -q '.[service]'" in runs
    args = [i["value"] for i in final if i["instruction"] == "ARG"]
    envs = " ".join(i["value"] for i in final if i["instruction"] == "ENV")
    assert any(a.startswith("TUMBLEWEED_COMMIT") for a in args) and "TUMBLEWEED_COMMIT=${TUMBLEWEED_COMMIT}" in envs
    paths = [i["value"].split()[0] for i in instr if i["instruction"] == "COPY" and "--from" not in i["value"]]
    for p in paths:
        assert (ROOT / p).exists(), p


def test_openapi_json_is_current():
    sys.path.insert(0, str(ROOT / "openapi"))
    import export

    committed = (ROOT / "openapi" / "openapi.json").read_text(encoding="utf-8")
    assert committed == export.render(), "openapi/openapi.json is stale: run python openapi/export.py"
    spec = json.loads(committed)
    post = spec["paths"]["/v1/runs"]["post"]
    assert "application/problem+json" in post["responses"]["422"]["content"]
    rover = spec["components"]["schemas"]["RunParametersRover"]
    assert rover["properties"]["mass_kg"]["description"].endswith("[kg]")
    assert rover["additionalProperties"] is False


def test_tumbleweed_serve_and_submit(tmp_path):
    """The laptop path: `tumbleweed serve` (embedded Redis) + `tumbleweed submit`."""
    port = free_port()
    env = service_env(queue=f"twserve-{port}", key_prefix=f"twserve-{port}", max_body_bytes=4096)
    exe = [sys.executable, "-m", "sim_core.cli"]
    log = open(tmp_path / "serve.log", "wb")
    serve = subprocess.Popen([*exe, "serve", "--port", str(port), "--workers", "1", "--redis", "embedded",
                              "--data-dir", str(tmp_path / "data")], env=env, cwd=tmp_path, stdout=log,
                             stderr=subprocess.STDOUT)
    try:
        base = f"http://127.0.0.1:{port}"
        t0 = time.monotonic()
        while True:
            try:
                with urllib.request.urlopen(base + "/readyz", timeout=2) as r:
                    if r.status == 200:
                        break
            except OSError:
                pass
            assert serve.poll() is None, (tmp_path / "serve.log").read_text()
            assert time.monotonic() - t0 < 120, (tmp_path / "serve.log").read_text()
            time.sleep(0.3)
        (tmp_path / "p.yaml").write_text("mission: {n_rovers: 6, duration_sols: 2}\nseed: 8\n")
        r = subprocess.run([*exe, "submit", "p.yaml", "--url", base, "--out", "got"], env=env, cwd=tmp_path,
                           capture_output=True, text=True, timeout=180)
        assert r.returncode == 0, r.stderr
        assert "avg" in r.stdout and "rovers that moved" in r.stdout and "100.0 %" in r.stderr
        assert (tmp_path / "got" / "map.png").read_bytes()[:4] == b"\x89PNG"
        assert (tmp_path / "got" / "trajectories.nc").stat().st_size > 0
        (tmp_path / "bad.json").write_text('{"rover": {"mass_kg": 0}}')
        bad = subprocess.run([*exe, "submit", "bad.json", "--url", base], env=env, cwd=tmp_path,
                             capture_output=True, text=True, timeout=60)
        assert bad.returncode == 2 and "rover.mass_kg" in bad.stderr

        # a chunked body over the cap, to the real uvicorn server: 413 problem, counted not declared
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
        conn.putrequest("POST", "/v1/runs")
        conn.putheader("Content-Type", "application/json")
        conn.putheader("Transfer-Encoding", "chunked")
        conn.endheaders()
        payload = json.dumps({"mission": {"spawn": {"model": "points", "points": [[1.0, 2.0]] * 1000}}}).encode()
        try:
            for i in range(0, len(payload), 1000):
                part = payload[i:i + 1000]
                conn.send(f"{len(part):x}\r\n".encode() + part + b"\r\n")
            conn.send(b"0\r\n\r\n")
        except (BrokenPipeError, ConnectionResetError):
            pass  # the server may answer and close before the whole body is sent
        resp = conn.getresponse()
        assert resp.status == 413 and resp.getheader("content-type").startswith("application/problem+json")
        conn.close()
    finally:
        serve.send_signal(signal.SIGTERM)
        try:
            serve.wait(timeout=60)
        except subprocess.TimeoutExpired:
            serve.kill()
        log.close()
    assert serve.returncode == 0, (tmp_path / "serve.log").read_text()[-3000:]


def test_cli_registers_service_commands():
    r = subprocess.run([sys.executable, "-m", "sim_core.cli", "--help"], capture_output=True, text=True, timeout=60,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert "serve" in r.stdout and "submit" in r.stdout
