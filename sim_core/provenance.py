"""Identity of the running code, for every product's provenance (one implementation for the CLI,
the service and the Capella bridge)."""

from __future__ import annotations

import functools
import os
import subprocess
from pathlib import Path

__all__ = ["code_commit"]


@functools.lru_cache(maxsize=1)
def code_commit() -> str:
    """Commit of the running code: ``$TUMBLEWEED_COMMIT`` (set in images, which have no git), else
    ``git rev-parse HEAD`` of the checkout this package lives in, else ``"unknown"``."""
    env = os.environ.get("TUMBLEWEED_COMMIT")
    if env:
        return env
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).resolve().parent)
        return (out.stdout.strip() or "unknown") if out.returncode == 0 else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"
