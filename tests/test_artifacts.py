"""The artifact store (service/artifacts.py) on both backends, and downloads through the real ASGI app:
a local directory and moto's S3 server on loopback (real HTTP, real obstore); ranges, presigned
redirects, authorisation, a store that does not answer."""

from __future__ import annotations

import os
import subprocess
import sys
import time
import uuid
from pathlib import Path

import httpx
import pytest

from conftest import free_port, make_client

from service.artifacts import StoreUnavailable, open_store, run_key, store_error_count, study_key

BUCKET = "tw-artifacts-test"


@pytest.fixture(scope="module")
def s3(tmp_path_factory):
    """moto's S3 server on a loopback port; the AWS settings a deployment would set."""
    port = free_port()
    log = tmp_path_factory.mktemp("moto") / "moto.log"
    fh = open(log, "wb")
    proc = subprocess.Popen([str(Path(sys.executable).parent / "moto_server"), "-H", "127.0.0.1", "-p", str(port)],
                            stdout=fh, stderr=subprocess.STDOUT)
    env = {"AWS_ENDPOINT_URL": f"http://127.0.0.1:{port}", "AWS_ACCESS_KEY_ID": "testing",
           "AWS_SECRET_ACCESS_KEY": "testing", "AWS_REGION": "us-east-1"}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        import boto3

        t0 = time.monotonic()
        while True:
            try:
                boto3.client("s3", endpoint_url=env["AWS_ENDPOINT_URL"]).create_bucket(Bucket=BUCKET)
                break
            except Exception:  # noqa: BLE001 - not up yet
                if time.monotonic() - t0 > 30:
                    pytest.fail("moto_server did not start:\n" + log.read_text(errors="replace"))
                time.sleep(0.2)
        yield f"s3://{BUCKET}/t{uuid.uuid4().hex[:6]}"
    finally:
        proc.terminate()
        proc.wait(10)
        fh.close()
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@pytest.fixture(params=["file", "s3"])
def store(request, tmp_path):
    if request.param == "file":
        return open_store((tmp_path / "store").as_uri())
    return open_store(request.getfixturevalue("s3") + "/" + uuid.uuid4().hex[:6])


RID = uuid.uuid4().hex


def test_objects_whole_ranges_lists_and_deletes(store):
    data = os.urandom(3 * (1 << 20) + 17)  # more than one download block
    store.put(run_key(RID, "trajectories.nc"), data)
    store.put(run_key(RID, "chunks", "00000.npz"), b"chunk")
    assert store.get(run_key(RID, "trajectories.nc")) == data
    assert store.get(run_key(RID, "trajectories.nc"), 10, 20) == data[10:20]
    assert b"".join(store.iter_bytes(run_key(RID, "trajectories.nc"), 5)) == data[5:]
    assert store.size(run_key(RID, "trajectories.nc")) == len(data) and store.size(run_key(RID, "x.png")) is None
    assert store.list(run_key(RID)) == {"trajectories.nc": len(data), "chunks/00000.npz": 5}
    assert store.usage("runs") == {RID: len(data) + 5}
    with pytest.raises(FileNotFoundError):
        store.get(run_key(RID, "map.png"))
    store.put(run_key(RID, "trajectories.nc"), b"new")  # replaced whole
    assert store.get(run_key(RID, "trajectories.nc")) == b"new"
    assert store.delete_prefix(run_key(RID)) == 2 and store.list(run_key(RID)) == {}


def test_keys_come_from_ids_only():
    for bad in ("../etc", "ABC", "0" * 31, "0" * 32 + "/x"):
        with pytest.raises(ValueError):
            run_key(bad)
    for bad in ("../x", "a/b", "", ".hidden", "x" * 200):
        with pytest.raises(ValueError):
            run_key(RID, bad)
    assert study_key(RID, "table.csv") == f"studies/{RID}/table.csv"
    with pytest.raises(ValueError, match="scheme"):
        open_store("http://example.org/x")


def test_local_writes_are_renamed_into_place(tmp_path):
    st = open_store((tmp_path / "s").as_uri())
    st.put(run_key(RID, "stats.json"), b"{}")
    assert sorted(p.name for p in (tmp_path / "s" / "runs" / RID).iterdir()) == ["stats.json"]  # no temp left
    # readable as products written with open() are (the umask decides, not mkstemp's 0600)
    assert oct((tmp_path / "s" / "runs" / RID / "stats.json").stat().st_mode & 0o777) == oct(0o666 & ~_umask())


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def test_unreachable_store_fails_naming_it():
    url = f"s3://{BUCKET}/gone"
    old = os.environ.get("AWS_ENDPOINT_URL")
    os.environ["AWS_ENDPOINT_URL"] = f"http://127.0.0.1:{free_port()}"  # nothing listens there
    try:
        st = open_store(url, retry_s=1.5)
        before, t0 = store_error_count(), time.monotonic()
        with pytest.raises(StoreUnavailable, match=url):
            st.put(run_key(RID, "map.png"), b"png")
        assert 1.4 < time.monotonic() - t0 < 15  # retried for the window, then gave up
        assert store_error_count() >= before + 2
    finally:
        if old is None:
            os.environ.pop("AWS_ENDPOINT_URL", None)
        else:
            os.environ["AWS_ENDPOINT_URL"] = old


def _succeeded_run(client, payload: bytes) -> str:
    """A run record that has succeeded, with its netCDF in the app's store (the store and the record
    are the real ones; the simulation is not what these download tests are about)."""
    st, settings = client.app.state.store, client.app.state.settings
    rid = st.create(owner="anonymous", params={"seed": 1}, chunks=[(0, 1)], dedup_key=uuid.uuid4().hex,
                    rover_sols_total=1.0)
    assert st.transition(rid, "running")
    assert st.transition(rid, "succeeded", result={"statistics": {}, "metrics": {}, "provenance": {},
                                                    "wall_time_s": 0.0, "rover_steps": 0})
    settings.artifact_store().put(run_key(rid, "trajectories.nc"), payload)
    return rid


@pytest.mark.parametrize("backend", ["file", "s3"])
def test_downloads_stream_ranges_and_presign(backend, api_settings, tmp_path, request):
    url = (tmp_path / "a").as_uri() if backend == "file" else request.getfixturevalue("s3") + "/dl"
    data = os.urandom(2 * (1 << 20) + 5)
    with make_client(api_settings, artifacts_url=url, api_key="k") as c:
        rid = _succeeded_run(c, data)
        path = f"/v1/runs/{rid}/artifacts/trajectories"
        assert c.get(path).status_code == 401  # same authorisation as every endpoint
        h = {"X-API-Key": "k"}
        full = c.get(path, headers=h)
        assert full.status_code == 200 and full.content == data and full.headers["accept-ranges"] == "bytes"
        part = c.get(path, headers={**h, "Range": "bytes=100-199"})
        assert part.status_code == 206 and part.content == data[100:200]
        assert part.headers["content-range"] == f"bytes 100-199/{len(data)}"
        tail = c.get(path, headers={**h, "Range": "bytes=-10"})
        assert tail.status_code == 206 and tail.content == data[-10:]
        assert c.get(path, headers={**h, "Range": f"bytes={len(data)}-"}).status_code == 416
        assert c.get(f"/v1/runs/{rid}/artifacts/map", headers=h).status_code == 404  # not stored
    if backend == "s3":  # a presigned URL: the bytes come from the store, not through the API
        with make_client(api_settings, artifacts_url=url, api_key="k", artifacts_presign_s=60) as c:
            r = c.get(path, headers={"X-API-Key": "k"}, follow_redirects=False)
            assert r.status_code == 307 and "X-Amz-Signature=" in r.headers["location"]
            assert httpx.get(r.headers["location"]).content == data


def test_download_with_the_store_down_is_503(api_settings, s3):
    os.environ["AWS_ENDPOINT_URL"], old = f"http://127.0.0.1:{free_port()}", os.environ["AWS_ENDPOINT_URL"]
    try:
        with make_client(api_settings, artifacts_url=s3 + "/down", store_retry_s=0.5) as c:
            st = c.app.state.store
            rid = st.create(owner="anonymous", params={"seed": 1}, chunks=[(0, 1)], dedup_key=uuid.uuid4().hex,
                            rover_sols_total=1.0)
            st.transition(rid, "running")
            st.transition(rid, "succeeded", result={"statistics": {}, "metrics": {}, "provenance": {},
                                                    "wall_time_s": 0.0, "rover_steps": 0})
            r = c.get(f"/v1/runs/{rid}/artifacts/trajectories")
            assert r.status_code == 503 and r.headers["retry-after"]
            assert s3 + "/down" in r.json()["detail"]  # names the store
    finally:
        os.environ["AWS_ENDPOINT_URL"] = old
