"""Redis over TLS with a password (``rediss://``): the API, a real Celery worker (broker, backend and
run records) and ``tumbleweed worker --check`` all reach a TLS-only redis-server whose certificate
comes from a private CA (``TUMBLEWEED_REDIS_CA_FILE``); without that CA, or with a wrong password,
the worker command refuses with one line (exit 2)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from conftest import Worker, free_port, make_client, service_env, wait_status

PASSWORD = uuid.uuid4().hex


def _openssl(*args, cwd):
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


@pytest.fixture(scope="module")
def tls_redis(tmp_path_factory):
    if shutil.which("openssl") is None:
        pytest.fail("openssl is needed to make the test CA")
    d = tmp_path_factory.mktemp("tls")
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.crt", "-days", "2",
             "-subj", "/CN=tumbleweed-test-ca", cwd=d)
    _openssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "srv.key", "-out", "srv.csr", "-subj", "/CN=127.0.0.1",
             cwd=d)
    (d / "ext.cnf").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n")
    _openssl("x509", "-req", "-in", "srv.csr", "-CA", "ca.crt", "-CAkey", "ca.key", "-CAcreateserial", "-out", "srv.crt",
             "-days", "2", "-extfile", "ext.cnf", cwd=d)
    port = free_port()
    proc = subprocess.Popen(["redis-server", "--port", "0", "--tls-port", str(port), "--bind", "127.0.0.1",
                             "--tls-cert-file", "srv.crt", "--tls-key-file", "srv.key", "--tls-ca-cert-file", "ca.crt",
                             "--tls-auth-clients", "no", "--requirepass", PASSWORD, "--save", "", "--appendonly", "no",
                             "--dir", str(d)], cwd=d, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    import redis

    url = f"rediss://:{PASSWORD}@127.0.0.1:{port}/0"
    t0 = time.monotonic()
    while True:
        try:
            redis.Redis.from_url(url, ssl_cert_reqs="required", ssl_ca_certs=str(d / "ca.crt")).ping()
            break
        except redis.RedisError:
            if time.monotonic() - t0 > 20 or proc.poll() is not None:
                proc.kill()
                pytest.fail("redis-server with TLS did not start (built without TLS?)")
            time.sleep(0.1)
    yield url, str(d / "ca.crt"), port
    proc.terminate()
    proc.wait(10)


def _tw(*args, env):
    return subprocess.run([str(Path(sys.executable).parent / "tumbleweed"), *args], env=env, capture_output=True,
                          text=True, timeout=60)


def test_worker_check_needs_the_ca_and_the_password(tls_redis, tmp_path):
    url, ca, port = tls_redis
    art = (tmp_path / "art").as_uri()
    ok = _tw("worker", "--redis", url, "--artifacts", art, "--check", env=service_env(redis_ca_file=ca))
    assert ok.returncode == 0 and "***" in ok.stdout and PASSWORD not in ok.stdout, ok.stdout + ok.stderr
    no_ca = _tw("worker", "--redis", url, "--artifacts", art, "--check", env=service_env())
    assert no_ca.returncode == 2 and "certificate" in no_ca.stderr.lower() and PASSWORD not in no_ca.stderr
    assert "Traceback" not in no_ca.stderr
    bad = _tw("worker", "--redis", url.replace(PASSWORD, "wrong"), "--artifacts", art, "--check",
              env=service_env(redis_ca_file=ca))
    assert bad.returncode == 2 and "does not answer" in bad.stderr and "Traceback" not in bad.stderr


def test_run_over_tls(tls_redis, tmp_path):
    from service.store import json_safe
    from sim_core.metrics import swarm_statistics
    from sim_core.montecarlo import simulate
    from sim_core.params import from_dict

    url, ca, _ = tls_redis
    tag = uuid.uuid4().hex[:8]
    settings = {"redis_url": url, "redis_ca_file": ca, "key_prefix": f"twtls-{tag}", "queue": f"twtls-{tag}",
                "artifacts_dir": str(tmp_path / "artifacts"), "chunk_rovers": 4, "chunk_rover_sols": 0,
                "lease_ttl_s": 5, "reaper_interval_s": 1, "log_format": "json"}
    w = Worker(f"wtls-{tag}", 1, service_env(**settings), tmp_path / "worker.log")
    try:
        w.wait_warm()
        with make_client(settings) as c:
            body = {"mission": {"n_rovers": 8, "duration_sols": 1}, "seed": 5}
            r = c.post("/v1/runs", json=body)
            assert r.status_code == 202, r.text
            s = wait_status(c, r.json()["id"])
            assert s["status"] == "succeeded", s
            got = c.get(f"/v1/runs/{s['id']}/result").json()["statistics"]
        assert got == json.loads(json.dumps(json_safe(swarm_statistics(simulate(from_dict(body))))))
        # TUMBLEWEED_LOG_FORMAT=json: the worker's lines are JSON objects carrying run id and chunk
        lines = [json.loads(x) for x in w.text().splitlines() if x.startswith("{")]
        done = [x for x in lines if x.get("run_id") == s["id"] and "done" in x["message"]]
        assert sorted(x["chunk"] for x in done) == [0, 1], lines[-5:]
        assert all({"time", "level", "logger"} <= set(x) for x in lines)
    finally:
        w.stop()
