"""Import structure of sim_core.environment and capella_bridge: no import loops, deferred imports included.

sim_core.environment is layered: terrain and the kernel's point sampler (pointwise) at the bottom, the
climate grid (grid) on them, the climate sources (climate: reference and uniform, mcd) on the grid, the
run's assembly (build) on those, and the public sampler (sampling: sim_core.climate_at) on top. The
capella_bridge defaults generator imports the mapping, never the other way round.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph(package: str) -> dict[str, set[str]]:
    """Module -> the modules of ``package`` it imports anywhere in its source (module level, inside
    functions, under ``if __name__ == "__main__"``): a deferred import is still a loop."""
    files = {_module_name(p): p for p in (ROOT / package).rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        base = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        edges: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                mod = ".".join(base[:len(base) - node.level + 1] + ([node.module] if node.module else [])) \
                    if node.level else node.module
                targets = [mod] + [f"{mod}.{a.name}" for a in node.names]  # `from . import x`: x may be a module
            else:
                continue
            edges |= {t for t in targets if t in files and t != name}
        graph[name] = edges
    return graph


def find_cycles(graph: dict[str, set[str]], nodes: set[str]) -> list[list[str]]:
    out, state, stack = [], {}, []

    def visit(n):
        state[n] = "open"
        stack.append(n)
        for m in sorted(graph[n] & nodes):
            if state.get(m) == "open":
                out.append(stack[stack.index(m):] + [m])
            elif m not in state:
                visit(m)
        stack.pop()
        state[n] = "done"

    for n in sorted(nodes):
        if n not in state:
            visit(n)
    return out


def test_cycle_finder_sees_a_loop():
    # the checker itself: a two-module loop and a deferred three-module loop are found
    g = {"a": {"b"}, "b": {"a"}, "c": {"d"}, "d": {"e"}, "e": {"c"}, "f": set()}
    assert sorted(map(tuple, find_cycles(g, set(g)))) == [("a", "b", "a"), ("c", "d", "e", "c")]


def test_environment_has_no_import_loop():
    g = import_graph("sim_core")
    env = {n for n in g if n.startswith("sim_core.environment")}
    assert "sim_core.environment.grid" in env and "sim_core.environment.sampling" in env
    assert find_cycles(g, env) == []


def test_environment_layers():
    g = import_graph("sim_core")
    e = "sim_core.environment."
    within = {n[len(e):]: {m[len(e):] for m in g[n] if m.startswith(e)} for n in g if n.startswith(e)}
    assert within["terrain"] == set() and within["pointwise"] == {"terrain"}  # the bottom
    assert within["grid"] <= {"terrain", "pointwise"}  # the grid knows no climate source, build or sampler
    assert within["climate"] <= {"grid", "terrain"} and within["mcd"] <= {"grid", "terrain"}
    assert "sampling" not in set().union(*within.values())  # the sampler is on top: nothing below imports it


def test_capella_bridge_has_no_import_loop():
    g = import_graph("capella_bridge")
    assert "capella_bridge.mapping" in g["capella_bridge._defaults_gen"]
    assert "capella_bridge._defaults_gen" not in g["capella_bridge.mapping"]
    assert find_cycles(g, set(g)) == []


ENV_MODULES = sorted(p.stem for p in (ROOT / "sim_core" / "environment").glob("*.py") if p.stem != "__init__")


@pytest.mark.parametrize("module", [f"sim_core.environment.{m}" for m in ENV_MODULES]
                         + ["capella_bridge.mapping", "capella_bridge._defaults_gen", "capella_bridge._defaults"])
def test_each_module_imports_fresh(module):
    # alone in a new interpreter (no other module has set the stage); the environment modules it loads
    # are only those below it
    code = (f"import sys, {module}\n"
            "print(sorted(m for m in sys.modules if m.startswith('sim_core.environment.')))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr
    loaded = set(ast.literal_eval(proc.stdout.strip().splitlines()[-1]))
    if module == "sim_core.environment.grid":
        assert loaded == {module}  # the grid at the bottom pulls in nothing else
    if module.startswith("sim_core.environment.") and module != "sim_core.environment.sampling":
        assert "sim_core.environment.sampling" not in loaded


def test_public_import_paths_still_work():
    import sim_core
    from sim_core.environment import climate, grid, sampling
    from sim_core.environment.climate import (REFERENCE_HEIGHT_M, ClimateGrid, at_height, reference_climate,  # noqa: F401
                                              uniform_climate)
    from sim_core.environment.sampling import climate_at, interpolate_climate

    assert ClimateGrid is grid.ClimateGrid and "ClimateGrid" in climate.__all__
    assert sim_core.climate_at is climate_at and interpolate_climate is sampling.interpolate_climate
    # the grid's own convenience sampler still answers (flat ground, the uniform climate's wind)
    w = uniform_climate(3.0, -1.0, 0.02).climate_at(10.0, 20.0, 30.0, 12.0)
    assert (float(w["u_east_ms"]), float(w["v_north_ms"])) == (3.0, -1.0)
    assert float(w["density_kgm3"]) == pytest.approx(0.02, rel=1e-6)
