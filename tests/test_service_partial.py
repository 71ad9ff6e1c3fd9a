"""Partial statistics of a running run: combined from per-chunk summaries, equal to the direct values."""

import numpy as np
import pytest

from service import _sim_adapter as sa
from sim_core import from_dict
from sim_core.metrics.stats import per_rover_table
from sim_core.montecarlo import merge_results, simulate_chunk


def test_partial_statistics_from_summaries_equal_direct():
    p = from_dict({"mission": {"n_rovers": 13, "duration_sols": 2, "lifetime": {"model": "exponential", "mean_sols": 1.5}},
                   "seed": 9})
    parts = [simulate_chunk(p, a, b) for a, b in ((0, 1), (1, 6), (6, 13))]
    got = sa.partial_statistics([sa.chunk_summary(r) for r in parts])
    table = per_rover_table(merge_results(parts))
    for q in sa.PARTIAL_QUANTITIES:
        x = np.asarray(table[q], dtype=float)
        assert got[q]["n"] == 13
        assert got[q]["mean"] == pytest.approx(x.mean(), rel=1e-12, abs=1e-15)
        assert got[q]["std"] == pytest.approx(x.std(ddof=1), rel=1e-9, abs=1e-15)
        half = 1.96 * x.std(ddof=1) / np.sqrt(13)
        assert got[q]["ci95"] == pytest.approx([x.mean() - half, x.mean() + half], rel=1e-9, abs=1e-12)
    assert sa.partial_statistics([]) == {}


@pytest.mark.parametrize("n,rovers,max_chunks,sols,work,size", [
    (100, 4, 32, 80.0, 0.0, 4),      # rovers only
    (100, 4, 32, 80.0, 800.0, 10),   # the default run: 10 chunks of ~800 rover-sols
    (10_000, 4, 32, 2.0, 800.0, 400),
    (1000, 4, 32, 80.0, 800.0, 32),  # the chunk cap wins
    (3, 4, 32, 80.0, 800.0, 4),      # one chunk, shorter than asked
])
def test_plan_chunks_covers_every_rover_once(n, rovers, max_chunks, sols, work, size):
    chunks = sa.plan_chunks(n, rovers, max_chunks, sols, work)
    assert chunks[0][0] == 0 and chunks[-1][1] == n
    assert all(a[1] == b[0] for a, b in zip(chunks, chunks[1:]))
    assert chunks[0][1] - chunks[0][0] == min(size, n) and len(chunks) <= max_chunks
