"""The two halves of the aggregation (``render_maps``: track and coverage maps; ``aggregate``:
metrics, stats, netCDF, plots, result): whichever finishes last succeeds the run, in either
order, and a lost or stuck half is recovered. The real task functions run here, in this
process, on real Redis, with a queue no worker consumes (so the test decides what runs when)."""

from __future__ import annotations

import json

import pytest

from service import tasks
from service.artifacts import run_key
from service.core import config

BODY = {"mission": {"n_rovers": 6, "duration_sols": 1.5}, "seed": 11}


@pytest.fixture()
def finish_env(api_settings, monkeypatch):
    for k, v in api_settings.items():
        monkeypatch.setenv(f"TUMBLEWEED_{k.upper()}", str(v))
    config.get_settings.cache_clear()
    monkeypatch.setattr(tasks, "_store", None)
    yield api_settings
    config.get_settings.cache_clear()


def _run_chunks(api, body) -> str:
    run_id = api.post("/v1/runs", json=body).json()["id"]
    rec = tasks.store().get(run_id)
    for i in range(len(rec["chunks"])):
        assert tasks.run_chunk.apply(args=(run_id, i)).get() == "ok"
    return run_id


def _products(run_id: str) -> set[str]:
    return {k for k in tasks.artifacts().list(run_key(run_id)) if "/" not in k}  # chunk objects excluded


def test_maps_then_summary(finish_env, api):
    run_id = _run_chunks(api, BODY)
    assert tasks.render_maps.apply(args=(run_id,)).get() == "maps done"
    assert tasks.store().get(run_id)["status"] == "running"  # half done is not done
    # the map half also writes the netCDF (tracks and terrain only, no metrics: it balances the halves)
    assert {"map.png", "coverage.png", "trajectories.nc"} <= _products(run_id)
    assert not {"stats.json", "tracks.geojson", "plots.png"} & _products(run_id)
    assert tasks.aggregate.apply(args=(run_id,)).get() == "succeeded"
    rec = tasks.store().get(run_id)
    assert rec["status"] == "succeeded"
    assert set(rec["result"]["provenance"]["finish"]) == {"summary", "maps"}
    assert {"stats.json", "trajectories.nc", "tracks.geojson", "map.png", "coverage.png", "plots.png"} \
        <= _products(run_id)
    stats = json.loads(tasks.artifacts().get(run_key(run_id, "stats.json")))
    assert stats["statistics"] == rec["result"]["statistics"]


def test_lost_render_message_is_rendered_by_the_aggregation(finish_env, api):
    run_id = _run_chunks(api, {**BODY, "seed": 12})
    # render_maps never runs (its message sits in a queue nobody reads)
    assert tasks.aggregate.apply(args=(run_id,)).get() == "succeeded"
    assert {"trajectories.nc", "tracks.geojson", "map.png", "stats.json", "plots.png"} <= _products(run_id)
    # the late message finds nothing to do
    assert tasks.render_maps.apply(args=(run_id,)).get() == "nothing to do"


def test_render_running_elsewhere_then_watchdog(finish_env, api):
    run_id = _run_chunks(api, {**BODY, "seed": 13})
    st = tasks.store()
    assert st.try_lock(run_id, "render", 60)  # another worker is rendering (or died doing so)
    assert tasks.aggregate.apply(args=(run_id,)).get() == "summary done"
    assert st.get(run_id)["status"] == "running" and "map.png" not in _products(run_id)
    assert tasks.render_maps.apply(args=(run_id,)).get() == "locked"
    st.unlock(run_id, "render")  # the lock expired
    # the watchdog re-triggers the aggregation: the summary is not computed again, the maps are drawn
    assert tasks.aggregate.apply(args=(run_id,)).get() == "succeeded"
    rec = st.get(run_id)
    assert rec["status"] == "succeeded" and int(rec["aggregations"]) == 1
    assert "map.png" in _products(run_id)


def test_canceled_before_rendering(finish_env, api):
    run_id = _run_chunks(api, {**BODY, "seed": 14})
    tasks.store().request_cancel(run_id)
    assert tasks.render_maps.apply(args=(run_id,)).get() == "canceled"
    assert tasks.store().get(run_id)["status"] == "canceled"
    assert tasks.aggregate.apply(args=(run_id,)).get() == "nothing to do"
