"""Generate ``capella_bridge/_defaults.py`` from ``sim_core.params.parameter_schema()`` (development only).

    python -m capella_bridge._defaults_gen

The buttons cannot import sim_core (numpy, numba ...), so the defaults and bounds that ``init`` writes and
describes are generated into a standard-library module; ``tests/test_capella_mapping.py`` keeps it current.
"""

from __future__ import annotations

import os

from .mapping import DESIGN, MISSION


def defaults_source():
    """The text of ``capella_bridge/_defaults.py`` (defaults and bounds of the mapped parameters, from
    ``sim_core.params.parameter_schema()``; the button cannot import sim_core, so they are generated;
    a test keeps the file current)."""
    from sim_core.params import parameter_schema

    sch = {r["name"]: r for r in parameter_schema()}
    lines = ['"""Defaults and bounds of the mapped parameters, generated from sim_core.params.parameter_schema()',
             "(``python -m capella_bridge._defaults_gen``); standard library only: the button imports it.",
             '"""', "", "DEFAULTS = {"]
    for row in DESIGN + MISSION:
        r = sch[row.api]
        d = {k: r.get(k) for k in ("gt", "ge", "lt", "le") if r.get(k) is not None}
        if r.get("choices"):
            d["choices"] = list(r["choices"])
        v = r.get("default")
        d["default"] = [list(x) for x in v] if isinstance(v, tuple) else v
        lines.append("    %r: %r," % (row.api, d))
    lines.append("}")
    return "\n".join(lines) + "\n"


def write():
    with open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "_defaults.py"), "w", encoding="utf-8") as fh:
        fh.write(defaults_source())


if __name__ == "__main__":
    write()
