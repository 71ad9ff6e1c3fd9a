"""The documentation site: builds strictly offline, the README stays the short front door, and every
command the tutorials show is checked against the real CLI parser and, where cheap, run.

Tutorial convention (docs/development.md): runnable commands sit in ```console blocks behind a
``$ `` prompt; a file the reader is asked to save is a ```yaml title="NAME" block (written into the
working directory before the page's commands run); a command meant to fail ends in ``# exits N``.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import io
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
TUTORIALS = [DOCS / "getting-started.md", *sorted((DOCS / "tutorials").glob("*.md"))]
CI_RUN = (ROOT / ".ci" / "run").read_text(encoding="utf-8")

# tumbleweed commands run here (in a temporary directory, after the page's files are written); the
# first word after `tumbleweed` (or the first two for capella) decides
CHEAP = {"params", "simulate", "verify", "climate", "capella init"}
# commands that need a running stack: run end to end by these tests instead (checked to exist)
ELSEWHERE = {
    "serve": "tests/test_service_deploy.py::test_tumbleweed_serve_and_submit",
    "submit": "tests/test_service_deploy.py::test_tumbleweed_serve_and_submit",
    "study": "tests/test_studies_service.py::test_study_cli_against_the_live_api",
    "capella run": "tests/test_capella_live.py::test_example_model_as_shipped_runs_on_the_service",
    "capella show": "tests/test_capella_live.py::test_run_round_trip_writes_results_that_match_the_service",
    "capella sweep": "tests/test_capella_live.py::test_sweep_records_every_variant_in_the_model_and_csv",
    "capella fetch": "tests/test_capella_live.py::test_timeout_prints_the_run_id_and_fetch_writes_it_later",
    "worker": "tests/test_multihost.py::test_run_on_two_worker_hosts_is_the_one_process_run",
    "capella optimize": "tests/test_capella_optimize.py::test_example_recommendation_written_design_unchanged_then_applied",
}
# every other command a tutorial shows, and who runs it (a new kind must be added here, with a reason)
OTHER = [
    (r"python3 -m venv \.venv$", ".ci/run creates the venv"),
    (r"\.venv/bin/pip install -q -e (\.|'\.\[(service|capella|docs|test)\]')( -c requirements/test\.txt)?$",
     ".ci/run installs the base package, then the test extras (which include service, capella and docs)"),
    (r"\.venv/bin/python -m pytest$", ".ci/run"),
    (r"\.venv/bin/pip install uv$", "network: development.md's compile command is checked against the lock's header"),
    (r"\.venv/bin/uv pip compile ", "network: checked by test_lock_header_is_the_documented_command"),
    (r"\.venv/bin/mkdocs (serve|build --strict)", "test_site_builds_strictly_offline builds it"),
    (r"docker compose -f docker/docker-compose(\.worker)?\.yml ", "needs Docker; tests/test_service_deploy.py parses the compose files"),
    (r"export \w+=", "sets environment variables only"),
    (r"cp -r examples/tumbleweed_mission \w+$", "run here"),
    (r"cd \w+$", "run here"),
]


def _hook():
    spec = importlib.util.spec_from_file_location("docs_reference_hook", DOCS / "_hooks" / "reference.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def parser():
    return _hook().build_parser()  # the very parser `tumbleweed` uses, plug-ins included


# --------------------------------------------------------------------------------------------- site

def test_site_builds_strictly_offline(tmp_path):
    site = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(ROOT / "mkdocs.yml"),
                        "-d", str(site)], cwd=ROOT, capture_output=True, text=True, timeout=300,
                       env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})  # quiet the theme's banner
    log = r.stdout + r.stderr
    assert r.returncode == 0, log
    assert not re.search(r"^\s*(WARNING|ERROR)\b", log, re.M), log  # --strict aborts on them; belt and braces
    pages = [p.read_text(encoding="utf-8") for p in site.rglob("*.html")]
    for html in pages:  # offline: no web fonts, no scripts or styles from a CDN
        assert not re.search(r"<(script|link)[^>]+(src|href)=\"(https?:)?//", html)

    # the generated reference covers the code it is generated from
    from sim_core.metrics.catalog import METRICS, STATISTICS
    from sim_core.params import parameter_schema

    text = {n: (site / "reference" / f"{n}.html").read_text(encoding="utf-8")
            for n in ("parameters", "metrics", "http-api", "cli")}
    assert all(f"<code>{r['name']}</code>" in text["parameters"] for r in parameter_schema())
    assert all(f"<code>{p}</code>" in text["metrics"] for p in [*METRICS, *STATISTICS])
    spec = json.loads((ROOT / "openapi" / "openapi.json").read_text(encoding="utf-8"))
    assert all(f"<code>{p}</code>" in text["http-api"] for p in spec["paths"])
    hook = _hook()
    for name, _help, sub in hook._subcommands(hook.build_parser()):
        assert f"tumbleweed {name}</code>" in text["cli"], name
    assert not (DOCS / "reference" / "parameters.md").exists()  # generated, never committed


# ------------------------------------------------------------------------------------------- README

def _setup_commands() -> list[str]:
    cmds = [ln.strip() for ln in CI_RUN.splitlines() if ln.startswith("python3 -m venv .venv &&")]
    assert len(cmds) == 2, cmds  # the main command and the test command
    return cmds


def test_readme_is_the_short_front_door():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    lines = readme.splitlines()
    assert len(lines) <= 170, f"README has {len(lines)} lines: move detail into docs/"
    for cmd in _setup_commands():
        assert cmd in (ln.strip() for ln in lines), f"README lacks the set-up command of .ci/run: {cmd}"
    for link in re.findall(r"\]\((docs/[^)#]+)", readme):
        assert (ROOT / link).is_file(), f"README links to a missing page: {link}"


def test_readme_commands_parse_and_its_capella_example_fits_the_shipped_model(parser, tmp_path):
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"^```[^\n]*\n(.*?)^```", readme, re.M | re.S)
    cmds = [argv for b in blocks for ln in b.splitlines() for argv in _argvs(ln) if _is_tumbleweed(argv)]
    assert cmds
    for argv in cmds:
        _parse(parser, argv)
    capella = [a for a in cmds if a[1:3] == ["capella", "init"]]
    assert capella, "the README's Capella example lost its init step"
    for argv in capella:  # the very command, on a copy of the shipped example
        model = tmp_path / "model"
        shutil.copytree(ROOT / "examples" / "tumbleweed_mission", model, dirs_exist_ok=True)
        r = _tumbleweed(argv, model)
        assert r.returncode == 0, r.stderr


# ------------------------------------------------------------------------------------- tutorials

def _argvs(line: str) -> list[list[str]]:
    """One shell line -> its commands (split at ``&&``), leading VAR=value assignments dropped."""
    out = []
    for part in re.split(r"\s&&\s", line.strip()):
        part = re.sub(r"^(\w+=(\$\([^)]*\)|'[^']*'|\"[^\"]*\"|\S+)\s+)+", "", part.strip())
        argv = shlex.split(part, comments=True)
        if argv:
            out.append(argv)
    return out


def _is_tumbleweed(argv: list[str]) -> bool:
    return Path(argv[0]).name == "tumbleweed"


def _key(argv: list[str]) -> str:
    return " ".join(argv[1:3]) if argv[1:2] == ["capella"] else argv[1]


def _parse(parser, argv: list[str]) -> None:
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            parser.parse_args(argv[1:])
    except SystemExit as exc:
        if exc.code == 0 and {"-h", "--help"} & set(argv):
            return
        pytest.fail(f"`{shlex.join(argv)}` does not parse: {err.getvalue().strip()}")


def _tumbleweed(argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sim_core.cli", *argv[1:]], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


def _page_commands(page: Path) -> tuple[dict[str, str], list[tuple[str, int]]]:
    """The page's files to save (title -> content) and its console commands with expected exit codes."""
    md = page.read_text(encoding="utf-8")
    files = dict(re.findall(r'^```\w+ title="([^"]+)"\n(.*?)^```', md, re.M | re.S))
    cmds = []
    for block in re.findall(r"^```(?:console|bash)\n(.*?)^```", md, re.M | re.S):
        for ln in block.splitlines():
            if ln.startswith("$ "):
                m = re.search(r"#\s*exits\s+(\d+)", ln)
                cmds.append((ln[2:], int(m.group(1)) if m else 0))
    return files, cmds


@pytest.mark.parametrize("page", TUTORIALS, ids=lambda p: p.relative_to(DOCS).as_posix())
def test_tutorial_commands_parse_and_the_cheap_ones_run(page, parser, tmp_path):
    files, cmds = _page_commands(page)
    for name, content in files.items():
        (tmp_path / name).write_text(content, encoding="utf-8")
    cwd = tmp_path
    for line, expect in cmds:
        for argv in _argvs(line):
            if not _is_tumbleweed(argv):
                if argv[:3] == ["cp", "-r", "examples/tumbleweed_mission"]:
                    shutil.copytree(ROOT / argv[2], cwd / argv[3])
                elif argv[0] == "cd":
                    cwd = cwd / argv[1]
                shown = shlex.join(argv)
                assert any(re.match(p, shown) for p, _why in OTHER), \
                    f"{page.name}: nobody runs `{shown}`: run it here or add it to OTHER with the reason"
                continue
            _parse(parser, argv)
            key = _key(argv)
            if re.search(rf"(^|\s|/){re.escape(line)}$", CI_RUN, re.M):
                continue  # .ci/run runs it verbatim (the main command)
            if key in CHEAP or (key == "study" and "--local" in argv) or {"-h", "--help"} & set(argv):
                r = _tumbleweed(argv, cwd)
                assert r.returncode == expect, f"{page.name}: `{line}` exited {r.returncode}:\n{r.stderr[-3000:]}"
                continue
            where = ELSEWHERE.get(key)
            assert where, f"{page.name}: `{line}` is neither cheap nor run by another test: add it to ELSEWHERE"
            path, func = where.split("::")
            assert re.search(rf"^def {func}\(", (ROOT / path).read_text(encoding="utf-8"), re.M), where
    # the Python snippets of a tutorial run too, after its commands (they read what the commands wrote)
    for snippet in re.findall(r"^```python\n(.*?)^```", page.read_text(encoding="utf-8"), re.M | re.S):
        r = subprocess.run([sys.executable, "-c", snippet], cwd=tmp_path, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, f"{page.name}: python snippet failed:\n{snippet}\n{r.stderr[-2000:]}"
    # a script the reader saves (```python title="x.py") needs the service: it must compile and its
    # imports must resolve (the end-to-end run of the same client is tests/test_client.py's notebook)
    for name, src in files.items():
        if name.endswith(".py"):
            compile(src, name, "exec")
            for mod, names in re.findall(r"^from ([\w.]+) import ([\w, ]+)$", src, re.M):
                module = importlib.import_module(mod)
                assert all(hasattr(module, n.strip()) for n in names.split(",")), (name, mod, names)


def test_every_tutorial_has_commands_and_the_main_one_is_ci():
    shown = [c for page in TUTORIALS for c, _e in _page_commands(page)[1]]
    assert "tumbleweed simulate --out out" in shown  # the first-run tutorial's main job ...
    assert ".venv/bin/tumbleweed simulate --out out" in CI_RUN  # ... is the one CI runs
    for page in TUTORIALS:
        assert _page_commands(page)[1], f"{page.name} shows no command"


def test_lock_header_is_the_documented_command():
    header = (ROOT / "requirements" / "test.txt").read_text(encoding="utf-8").splitlines()[1].strip("# ").strip()
    dev = (DOCS / "development.md").read_text(encoding="utf-8")
    assert f"$ .venv/bin/{header}\n" in dev, header
