"""JIT compile cost: first run with an empty numba cache vs a later run (cache hit).

    .venv/bin/python bench/jit_cache.py

Runs `tumbleweed simulate` on a tiny swarm twice in fresh processes with NUMBA_CACHE_DIR
pointing to a new empty directory, and prints the wall time of each (the difference of the
first to the second is the one-off compile cost after install).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=os.path.join(d, "numba"))
        params = os.path.join(d, "p.json")
        with open(params, "w") as fh:
            json.dump({"mission": {"n_rovers": 4, "duration_sols": 0.1}}, fh)
        times = []
        for label in ("first run (empty cache)", "second run (cache hit)", "third run (cache hit)"):
            t = time.perf_counter()
            subprocess.run([sys.executable, "-m", "sim_core.cli", "simulate", params, "--out", os.path.join(d, "out")],
                           env=env, check=True, capture_output=True)
            times.append(time.perf_counter() - t)
            print(f"{label:26s} {times[-1]:6.2f} s wall (whole process)")
        print(f"compile cost on first run: {times[0] - min(times[1:]):.2f} s")


if __name__ == "__main__":
    main()
