"""Write openapi/openapi.json from the app:  python openapi/export.py  (tests fail when it is stale)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def spec() -> dict:
    from service.core.config import Settings
    from service.main import create_app

    return create_app(Settings(_env_file=None, api_v1_str="/v1", warm_environment=False)).openapi()


def render() -> str:
    return json.dumps(spec(), indent=2, sort_keys=True) + "\n"


if __name__ == "__main__":
    out = ROOT / "openapi" / "openapi.json"
    out.write_text(render(), encoding="utf-8")
    print(f"wrote {out}")
