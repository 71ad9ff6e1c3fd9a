"""MkDocs hook: the reference pages, generated from the code at every build.

Nothing under ``docs/reference/`` is committed except its index: the parameter table comes from
``sim_core.params.parameter_schema()``, the metric catalogue from ``sim_core.metrics.catalog``, the
HTTP API from ``openapi/openapi.json`` (which ``tests/test_service_api.py`` keeps equal to the app) and
the CLI from the argparse parsers that ``sim_core.cli.main`` builds (plug-in commands included, from the
``tumbleweed.commands`` entry points). A stale reference page is therefore impossible: the pages are
added to the build in ``on_files`` as generated files and never written into ``docs/``.
"""

from __future__ import annotations

import argparse
import html
import json
import os
import re
import sys
from contextlib import contextmanager
from pathlib import Path

from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:  # the hook may run from a checkout that is not pip-installed
    sys.path.insert(0, str(ROOT))

PAGES = {
    "reference/parameters.md": "_parameters",
    "reference/metrics.md": "_metrics",
    "reference/http-api.md": "_http_api",
    "reference/cli.md": "_cli",
}

GENERATED_NOTE = ("!!! note \"Generated\"\n    This page is generated from the code at every `mkdocs build` "
                  "(`docs/_hooks/reference.py`){source}; do not edit it, and it cannot go stale.\n\n")


def on_files(files, config):
    for uri, fn in PAGES.items():
        files.append(File.generated(config, uri, content=globals()[fn]()))
    return files


# ------------------------------------------------------------------------------------------ helpers

def _cell(text) -> str:
    """Plain text for a table cell: HTML-escaped, markdown punctuation that would change it escaped."""
    s = html.escape("" if text is None else str(text), quote=False)
    s = re.sub(r"([\\`*_\[\]|])", r"\\\1", s)
    return s.replace("\n", " ")


def _code(text) -> str:
    """Inline code; the tables extension keeps a pipe inside a code span in its cell."""
    s = "" if text is None else str(text)
    return f"`` {s} ``" if "`" in s else f"`{s}`"


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


# --------------------------------------------------------------------------------------- parameters

def _bounds(r: dict) -> str:
    if r.get("choices"):
        return "one of " + ", ".join(_code(c) for c in r["choices"])
    lo = ("<", r["gt"]) if r.get("gt") is not None else ("≤", r["ge"]) if r.get("ge") is not None else None
    hi = ("<", r["lt"]) if r.get("lt") is not None else ("≤", r["le"]) if r.get("le") is not None else None
    if not lo and not hi:
        return ""
    return ((f"{lo[1]:g} {lo[0]} " if lo else "") + "x" + (f" {hi[0]} {hi[1]:g}" if hi else ""))


def _parameters() -> str:
    from sim_core.params import parameter_schema

    rows = parameter_schema()
    out = ["# Parameters\n", GENERATED_NOTE.format(source=" from `sim_core.params.parameter_schema()`"),
           f"All {len(rows)} parameters of a run, by dotted name, with unit, default, bounds and meaning. "
           "A parameter file holds only what differs from these defaults (the paper's Table 9); "
           "`tumbleweed simulate --set NAME=VALUE` overrides one, and `tumbleweed params [PREFIX]` prints the "
           "same table in a terminal. The same table generates the service's request schema "
           "([HTTP API](http-api.md)) and the Capella mapping.\n"]
    section = None
    for r in rows:
        top = r["name"].split(".", 1)[0]
        if top != section:
            section = top
            out += [f"\n## `{top}`\n", "| name | type | unit | default | bounds | meaning |", "|---|---|---|---|---|---|"]
        default = json.dumps(r["default"])
        out.append(f"| {_code(r['name'])} | {_cell(r['type'])} | {_cell(r['unit'])} | {_code(default)} | "
                   f"{_bounds(r)} | {_cell(r['doc'])} |")
    return "\n".join(out) + "\n"


# ------------------------------------------------------------------------------------------ metrics

def _metrics() -> str:
    from sim_core.metrics import catalog as c

    out = ["# Metric catalogue\n", GENERATED_NOTE.format(source=" from `sim_core.metrics.catalog`"),
           f"Every key of the mission metrics (`stats.json` → `metrics`, `GET /v1/runs/{{id}}/result` → `metrics`) "
           f"and of the Table-10 statistics, with unit, kind and meaning: {len(c.METRICS)} metric paths and "
           f"{len(c.STATISTICS)} statistics. `[]` stands for any entry of a list (`reachability.targets[].fraction`). "
           "A study response or a Capella threshold names a metric by this path (with `metrics.` in front, or "
           "`statistics.<quantity>.<stat>`).\n",
           "Kinds: `scalar` one number, `count` an integer, `fraction` in [0, 1], `flag` a boolean, `text`, "
           "`summary` a block of statistics (entries below), `per_rover` / `by_sol` / `series` arrays.\n",
           "\n## Summary blocks\n", "| entry | meaning |", "|---|---|"]
    out += [f"| {_code(k)} | {_cell(v)} |" for k, v in c.STAT_DOCS.items()]
    out += ["\n## Statistics (Table 10)\n", "| path | unit | kind | meaning |", "|---|---|---|---|"]
    out += [f"| {_code(p)} | {_cell(m.unit)} | {m.kind} | {_cell(m.doc)} |" for p, m in c.STATISTICS.items()]
    for fam in c.FAMILIES:
        entries = [m for m in c.METRICS.values() if m.family == fam]
        if not entries:
            continue
        out.append(f"\n## `{fam}`\n")
        if fam in c.GROUPS:
            out.append(_cell(c.GROUPS[fam]) + "\n")
        groups = list(dict.fromkeys(m.group for m in entries))  # output order
        for g in groups:
            if g:
                out.append(f"\n### `{fam}.{g}`\n")
                if f"{fam}.{g}" in c.GROUPS:
                    out.append(_cell(c.GROUPS[f"{fam}.{g}"]) + "\n")
            out += ["| path | unit | kind | meaning |", "|---|---|---|---|"]
            for m in (e for e in entries if e.group == g):
                over = f" (over {m.over})" if m.over else ""
                stats = f"; entries {', '.join(m.stats)}" if m.stats else ""
                out.append(f"| {_code(m.path)} | {_cell(m.unit)} | {m.kind} | {_cell(m.doc + over + stats)} |")
    return "\n".join(out) + "\n"


# ------------------------------------------------------------------------------------------ HTTP API

def _schema_type(s: dict) -> str:
    if "$ref" in s:
        name = s["$ref"].rsplit("/", 1)[-1]
        return f"[{name}](#schema-{_slug(name)})"
    if "anyOf" in s or "oneOf" in s:
        return " or ".join(_schema_type(x) for x in s.get("anyOf") or s.get("oneOf"))
    if "allOf" in s and len(s["allOf"]) == 1:
        return _schema_type(s["allOf"][0])
    t = s.get("type", "any")
    if t == "array":
        return "array of " + _schema_type(s.get("items", {}))
    if t == "object" and isinstance(s.get("additionalProperties"), dict):
        return "object of " + _schema_type(s["additionalProperties"])
    if "enum" in s:
        return "one of " + ", ".join(_code(json.dumps(v)) for v in s["enum"])
    if "const" in s:
        return _code(json.dumps(s["const"]))
    return t


def _constraints(s: dict) -> str:
    bits = [f"{k} {s[k]}" for k in ("minimum", "exclusiveMinimum", "maximum", "exclusiveMaximum",
                                    "minLength", "maxLength", "minItems", "maxItems") if k in s]
    if "pattern" in s:
        bits.append("pattern " + _code(s["pattern"]))
    if "default" in s:
        bits.append("default " + _code(json.dumps(s["default"])))
    return "; ".join(bits)


def _http_api() -> str:
    spec = json.loads((ROOT / "openapi" / "openapi.json").read_text(encoding="utf-8"))
    info = spec["info"]
    out = ["# HTTP API\n", GENERATED_NOTE.format(source=" from `openapi/openapi.json`"),
           f"**{_cell(info['title'])}** {info['version']} (OpenAPI {spec['openapi']}): {_cell(info.get('summary', ''))}.\n",
           info.get("description", "") + "\n",
           "A running service serves the same specification interactively at `/docs` (Swagger UI) and `/redoc` "
           "(ReDoc), both offline, and the raw document at `/openapi.json`. "
           + " ".join(f"Authentication: `{v['name']}` {v['in']} — {_cell(v.get('description', ''))}."
                      for v in spec["components"].get("securitySchemes", {}).values()) + "\n",
           "\n## Endpoints\n", "| method | path | summary |", "|---|---|---|"]
    ops = [(p, m.upper(), o) for p, item in spec["paths"].items() for m, o in item.items()]
    for p, m, o in ops:
        out.append(f"| {m} | [`{p}`](#{_slug(m + ' ' + p)}) | {_cell(o.get('summary', ''))} |")
    for p, m, o in ops:
        out += [f"\n### {m} `{p}` {{#{_slug(m + ' ' + p)}}}\n", f"**{_cell(o.get('summary', ''))}**" +
                (f" — tags: {', '.join(o.get('tags', []))}" if o.get("tags") else "") +
                (" — needs `X-API-Key` when the server has keys" if o.get("security") else "") + "\n"]
        if o.get("description"):
            out.append(o["description"] + "\n")
        if o.get("parameters"):
            out += ["| parameter | in | type | required | constraints | meaning |", "|---|---|---|---|---|---|"]
            for par in o["parameters"]:
                sch = par.get("schema", {})
                out.append(f"| {_code(par['name'])} | {par['in']} | {_schema_type(sch)} | "
                           f"{'yes' if par.get('required') else 'no'} | {_constraints(sch)} | "
                           f"{_cell(par.get('description', sch.get('description', '')))} |")
            out.append("")
        body = o.get("requestBody")
        if body:
            for ctype, c in body.get("content", {}).items():
                out.append(f"Request body (`{ctype}`{', required' if body.get('required') else ''}): "
                           f"{_schema_type(c.get('schema', {}))}\n")
        out += ["| status | meaning | body |", "|---|---|---|"]
        for code, r in o.get("responses", {}).items():
            bodies = ", ".join(f"`{ct}` {_schema_type(c.get('schema', {}))}" if c.get("schema") else f"`{ct}`"
                               for ct, c in r.get("content", {}).items())
            out.append(f"| {code} | {_cell(r.get('description', ''))} | {bodies} |")
    out.append("\n## Schemas\n")
    for name, s in sorted(spec["components"]["schemas"].items()):
        out.append(f"\n### {name} {{#schema-{_slug(name)}}}\n")
        if s.get("description"):
            out.append(_cell(s["description"]) + "\n")
        props = s.get("properties")
        if props:
            req = set(s.get("required", []))
            out += ["| field | type | required | constraints | meaning |", "|---|---|---|---|---|"]
            for f, fs in props.items():
                out.append(f"| {_code(f)} | {_schema_type(fs)} | {'yes' if f in req else 'no'} | {_constraints(fs)} | "
                           f"{_cell(fs.get('description', ''))} |")
        elif "enum" in s:
            out.append("One of " + ", ".join(_code(json.dumps(v)) for v in s["enum"]) + ".\n")
        else:
            out.append(f"Type: {_schema_type(s)}\n")
    return "\n".join(out) + "\n"


# ---------------------------------------------------------------------------------------------- CLI

class _Parsed(Exception):
    def __init__(self, parser):
        self.parser = parser


@contextmanager
def _fixed_width(columns: int = 100):
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(columns)  # argparse wraps to the terminal; the page must not depend on it
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old


def build_parser() -> argparse.ArgumentParser:
    """The parser ``tumbleweed`` uses: ``sim_core.cli.build_parser()`` where it exists, else the one
    ``sim_core.cli.main`` builds, caught at ``parse_args`` before any command runs."""
    from sim_core import cli

    if hasattr(cli, "build_parser"):
        return cli.build_parser()
    real = argparse.ArgumentParser.parse_args

    def grab(self, *_a, **_k):
        raise _Parsed(self)

    argparse.ArgumentParser.parse_args = grab
    try:
        cli.main(["--help"])
    except _Parsed as p:
        return p.parser
    finally:
        argparse.ArgumentParser.parse_args = real
    raise RuntimeError("sim_core.cli.main did not call parse_args")


def _subcommands(parser: argparse.ArgumentParser):
    for a in parser._actions:  # argparse has no public walk over subparsers
        if isinstance(a, argparse._SubParsersAction):
            helps = {c.dest: c.help for c in a._choices_actions}
            for name, sub in a.choices.items():
                yield name, helps.get(name, ""), sub


def _plugins() -> str:
    from importlib.metadata import entry_points

    return ", ".join(f"`{ep.name} = {ep.value}`" for ep in sorted(entry_points(group="tumbleweed.commands"),
                                                                  key=lambda e: e.name))


def _cli() -> str:
    with _fixed_width():
        parser = build_parser()
        out = ["# Command line\n", GENERATED_NOTE.format(source=" from the argparse parsers of `sim_core.cli` and "
                                                         "the `tumbleweed.commands` entry points"),
               "`tumbleweed` is installed by the base package; `simulate`, `params`, `verify` and `climate` are "
               "`sim_core`'s own. The other commands are plug-ins, registered under the `tumbleweed.commands` "
               "entry-point group in `pyproject.toml` (" + _plugins() + "); each needs its package's extra "
               "(`service` or `capella`) and says which `pip install` to run when it is missing.\n",
               "```text", parser.format_help().rstrip(), "```\n"]

        def walk(prefix: str, p: argparse.ArgumentParser, level: int):
            for name, helptext, sub in _subcommands(p):
                full = f"{prefix} {name}"
                out.extend([f"{'#' * level} `{full}`\n", (_cell(helptext) + "\n") if helptext else "",
                            "```text", sub.format_help().rstrip(), "```\n"])
                walk(full, sub, min(level + 1, 4))

        walk("tumbleweed", parser, 2)
    return "\n".join(out) + "\n"
