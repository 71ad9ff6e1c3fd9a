"""Schemathesis against the in-process app: generated requests, zero 5xx, responses match the schema.

The work queue is a recorder (no Celery messages) so fuzzed runs stay queued; the run records
still go to the real Redis under this session's own prefix.
"""

from __future__ import annotations

import uuid

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import positive_data_acceptance
from schemathesis.config import SchemathesisConfig

from service.api.deps import RunQueue
from service.core.config import Settings
from service.main import create_app
from conftest import REDIS_DB_URL, _cleanup


class RecordingQueue(RunQueue):
    def __init__(self):
        self.sent: list[tuple] = []

    def enqueue_chunks(self, run_id, n_chunks):
        self.sent.append((run_id, n_chunks))

    def enqueue_aggregate(self, run_id):
        self.sent.append((run_id, "aggregate"))

    def enqueue_chunk(self, run_id, index):  # the reaper's re-dispatch
        self.sent.append((run_id, index))

    def queue_length(self):
        return 0

    def workers(self, timeout=1.0):
        return ["recorder@fuzz"]  # /readyz's 503 paths are tested in test_service_api


_TAG = uuid.uuid4().hex[:8]
KEY = 'fuzz-' + _TAG
_SETTINGS = Settings(_env_file=None, redis_url=REDIS_DB_URL, key_prefix=f"twfuzz-{_TAG}", queue=f"twfuzz-{_TAG}",
                     warm_environment=False, max_active_runs_per_key=10**6, api_key=KEY,
                     max_wait_s=0.05)  # fuzzed long polls on never-ending runs must not stall the test
app = create_app(_SETTINGS)
app.state.queue = RecordingQueue()
CALLS = {"n": 0, "5xx": 0, "401": 0}


class _Count:
    def __init__(self, inner):
        self.inner = inner

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.inner(scope, receive, send)
        CALLS["n"] += 1

        async def _send(msg):
            if msg["type"] == "http.response.start" and msg["status"] >= 500:
                CALLS["5xx"] += 1
            if msg["type"] == "http.response.start" and msg["status"] == 401:
                CALLS["401"] += 1
            await send(msg)

        return await self.inner(scope, receive, _send)


counted = _Count(app)
# explicit (not discovered): the same checks whatever schemathesis.toml lies around. 413 is how a
# body over max_body_bytes is refused, before it is parsed: a rejection like 400/422
_CONFIG = SchemathesisConfig.from_dict({"checks": {"negative_data_rejection": {"expected-statuses": [
    "400", "401", "403", "404", "405", "406", "409", "413", "415", "422", "428", "429", "5xx"]}}})
schema = schemathesis.openapi.from_asgi("/openapi.json", counted, config=_CONFIG)


@schema.auth()
class _Key:
    """The valid key on every case, except those whose X-API-Key schemathesis removed or mangled
    on purpose (negative auth cases): schemathesis skips the provider there, they go without the
    key and must be refused (401); its ``ignored_auth`` check also re-sends accepted requests
    without the key."""

    def get(self, case, ctx):
        return KEY

    def set(self, case, data, ctx):
        case.headers = {**(case.headers or {}), "X-API-Key": data}


def filter_query(ctx, query):
    # an empty-list value is dropped when the query string is built: the request that goes out is
    # not the (negative) case schemathesis believes it sent, so such cases test nothing
    return not any(v == [] for v in (query or {}).values())


@pytest.fixture(scope="module", autouse=True)
def _clean():
    yield
    _cleanup(REDIS_DB_URL, _SETTINGS.key_prefix, _SETTINGS.queue)


@schema.hooks.apply(filter_query)
@schema.parametrize()
# derandomize: the same generated requests on every CI run (a failure is reproducible, never a flake)
@settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck), database=None, derandomize=True)
def test_api_conforms_to_its_schema(case):
    # sim_core's semantic rules (ISO dates, cross-field checks), the rover-sol cap and the list of
    # offered terrains are not expressible in JSON Schema: those schema-valid bodies get a 422
    # naming the field, which is correct, so "positive data acceptance" is not checked here.
    case.call_and_validate(excluded_checks=[positive_data_acceptance])


def test_zz_generated_at_least_1000_requests_without_5xx():
    assert CALLS["n"] >= 1000, CALLS
    assert CALLS["5xx"] == 0, CALLS
    assert CALLS["401"] >= 20, CALLS  # the negative auth cases went out without a valid key
