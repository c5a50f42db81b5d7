"""MkDocs hook: the reference pages generated from the code at build time, so they cannot drift.

A page asks for a generated block with a marker line ``<!-- generate: NAME -->``; the marker is
replaced by the markdown of ``GENERATORS[NAME]`` before the page is converted. An unknown name is a
build error. The blocks:

- ``scene-reference``: every section and key of the scene schema (``ibmdem_jax.scene.schema.SCHEMA``, the
  ``[boundary.faces]`` options and the ``[sweep]`` keys of ``ibmdem_jax.run.sweep``) with its type,
  allowed range or choices, default and meaning — the table ``ibmdem run --keys`` prints;
- ``cli-reference``: ``ibmdem --help`` and every subcommand's ``--help`` from the argparse parser that
  ``ibmdem_jax.cli.main`` builds (captured without running a command);
- ``validation-cases``: every case of ``ibmdem_jax.validation.registry.load_all()`` with its group,
  tier, reason, description and command (this imports the case modules, which import JAX; nothing
  is run);
- ``bench-index``: every benchmark of ``ibmdem_jax.cli.BENCH_CASES`` with its script, the first
  paragraph of the script's docstring (read as text, not imported) and its command;
- ``bench-peers``: ``benchmarks/peers/README.md`` with its headings moved two levels down;
- ``module-graph``: every module of ``ibmdem_jax`` with the first paragraph of its docstring and the
  package modules it imports at load time and lazily (read with ``ast``; nothing imported);
- ``api-other-modules`` (API page): mkdocstrings blocks for the public modules the page does not
  name yet.

It also adds ``javascripts/mathjax.js`` (the MathJax configuration of ``pymdownx.arithmatex``) as a
generated file. Nothing generated is written into ``docs/``.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import json
import os
import pathlib
import re
import sys

from mkdocs.exceptions import PluginError
from mkdocs.structure.files import File

ROOT = pathlib.Path(__file__).resolve().parents[2]
MARKER = re.compile(r"^<!--\s*generate:\s*([a-z0-9-]+)\s*-->\s*$", re.M)

MATHJAX = """window.MathJax = {
  tex: {inlineMath: [["\\\\(", "\\\\)"]], displayMath: [["\\\\[", "\\\\]"]], processEscapes: true,
        processEnvironments: true},
  options: {ignoreHtmlClass: ".*|", processHtmlClass: "arithmatex"}
};
"""

# where each validation group's measured tables and figures live (pages of this site)
GROUP_PAGES = {
    "dem": ("dem.md", "The DEM"),
    "gas": ("gas.md", "The gas solver"),
    "ibm": ("ibm.md", "The immersed boundary"),
    "bed": ("bed.md", "The fluidized bed study"),
    "meso": ("meso.md", "The unresolved model"),
}
# used only while the registry has no TIERS table of its own
FALLBACK_TIERS = {"default": "run by `ibmdem validate` with no arguments"}

_cache: dict[str, str] = {}


# ---------------------------------------------------------------------------------------- helpers
def cell(text) -> str:
    """Plain text made safe for one markdown table cell (rst ``code`` becomes `code`)."""
    s = " ".join(str(text).split())
    s = re.sub(r"``([^`]+)``", r"`\1`", s)
    s = re.sub(r":(?:mod|func|class|data|meth|attr|obj):`~?([^`]+)`", r"`\1`", s)  # Sphinx roles
    out = []
    for part in re.split(r"(`[^`]*`)", s):  # escape outside code spans only
        if part.startswith("`") and part.endswith("`") and len(part) > 1:
            out.append(part.replace("|", "\\|"))
            continue
        part = part.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
        part = part.replace("|", "\\|").replace("*", "\\*").replace("_", "\\_")
        out.append(part)
    return "".join(out)


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"
    return repr(v)


def table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------- scene reference
def _key_rows(keys: dict, required) -> list[list[str]]:
    rows = []
    for name, spec in keys.items():
        allowed = spec.range_text()
        if spec.kind == "list" and spec.choices:
            allowed = "list, each one of " + ", ".join(repr(c) for c in spec.choices)
        if spec.default is required:
            default = "**required**"
        elif spec.default is None:
            default = "unset"
        else:
            default = f"`{toml_value(spec.default)}`"
        rows.append([f"`{name}`", cell(allowed), default, cell(spec.doc)])
    return rows


def scene_reference() -> str:
    from ibmdem_jax.scene import schema
    from ibmdem_jax.run import sweep

    out = []
    header = ["key", "type and allowed values", "default", "meaning"]
    for sec, keys in schema.SCHEMA.items():
        out.append(f"## `[{sec}]`\n")
        if sec in schema.OPTIONAL_SECTIONS:
            out.append(
                "Optional: a scene with `[fluid]` is a coupled (IBM-DEM) scene; without it the "
                "scene is DEM-only and this section is refused.\n"
                if sec == "boundary"
                else "Optional: a scene with `[fluid]` is a coupled (IBM-DEM) scene; without it the "
                "scene is DEM-only (no grid, no gas solver compiled).\n"
            )
        out.append(table(header, _key_rows(keys, schema.REQUIRED)) + "\n")
        if sec == "boundary":
            out.append("### `[boundary.faces]`\n")
            out.append(
                "Each face ("
                + ", ".join(f"`{f}`" for f in schema.FACES)
                + ") is one of "
                + ", ".join(f"`{toml_value(k)}`" for k in schema.FACE_KINDS)
                + ", given as a string or as a table `{kind = ..., option = ...}` with the "
                "options below. Unnamed faces keep the default:\n"
            )
            out.append(
                table(
                    ["face", "default kind"],
                    [[f"`{f}`", f"`{toml_value(k)}`"] for f, k in schema.DEFAULT_FACES.items()],
                )
                + "\n"
            )
            rows = []
            for kind in schema.FACE_KINDS:
                for name, spec in schema.FACE_OPTIONS[kind].items():
                    r = _key_rows({name: spec}, schema.REQUIRED)[0]
                    rows.append([f"`{toml_value(kind)}`"] + r)
            out.append(table(["kind", "option", "type and allowed values", "default", "meaning"], rows) + "\n")
    out.append("## `[sweep]`\n")
    out.append("Optional: runs the scene as one batch of members ([Sweeps](../sweeps.md)). Options:\n")
    out.append(table(header, _key_rows(sweep.SECTION_KEYS, schema.REQUIRED)) + "\n")
    out.append("Sweepable parameters, each `[v1, v2, ...]` or `{start, stop, num[, log]}`:\n")
    out.append(table(["parameter", "meaning"], [[f"`{k}`", cell(v)] for k, v in sweep.SWEEPABLE.items()]) + "\n")
    out.append("Refused as sweep parameters (they fix array shapes or compiled code):\n")
    out.append(
        table(["key", "why it cannot be swept"], [[f"`{k}`", cell(v)] for k, v in sweep.REFUSED_WHY.items()]) + "\n"
    )
    return "\n".join(out)


# ------------------------------------------------------------------------------------ CLI reference
class _Captured(Exception):
    def __init__(self, parser):
        super().__init__("parser captured")
        self.parser = parser


def _cli_parser() -> argparse.ArgumentParser:
    """The root parser ``ibmdem_jax.cli.main`` builds, captured at its ``parse_known_args`` call."""
    from ibmdem_jax import cli

    original = argparse.ArgumentParser.parse_args, argparse.ArgumentParser.parse_known_args

    def capture(self, *args, **kwargs):
        raise _Captured(self)

    argparse.ArgumentParser.parse_args = argparse.ArgumentParser.parse_known_args = capture
    try:
        cli.main([])
    except _Captured as c:
        return c.parser
    finally:
        argparse.ArgumentParser.parse_args, argparse.ArgumentParser.parse_known_args = original
    raise PluginError("ibmdem_jax.cli.main returned without calling parse_args or parse_known_args")


@contextlib.contextmanager
def _columns(n: int):
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(n)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old


def cli_reference() -> str:
    root = _cli_parser()
    sub = next(a for a in root._actions if isinstance(a, argparse._SubParsersAction))
    helps = {a.dest: a.help or "" for a in sub._choices_actions}
    out = [
        table(
            ["command", "what it does"], [[f"[`ibmdem {n}`](#ibmdem-{n})", cell(helps.get(n, ""))] for n in sub.choices]
        )
        + "\n"
    ]
    with _columns(100):
        out.append("## `ibmdem` {#ibmdem}\n")
        out.append("```text\n" + root.format_help().rstrip() + "\n```\n")
        for name, p in sub.choices.items():
            out.append(f"## `ibmdem {name}` {{#ibmdem-{name}}}\n")
            out.append("```text\n" + p.format_help().rstrip() + "\n```\n")
    return "\n".join(out)


# ---------------------------------------------------------------------------------- validation cases
def validation_cases() -> str:
    from ibmdem_jax.validation import registry

    cases = registry.load_all()
    tiers = dict(getattr(registry, "TIERS", None) or FALLBACK_TIERS)
    for c in cases.values():
        tiers.setdefault(getattr(c, "tier", "default"), "")
    out = [f"{len(cases)} registered cases.\n"]
    rows = []
    for tier, meaning in tiers.items():
        names = [n for n, c in cases.items() if getattr(c, "tier", "default") == tier]
        rows.append([f"`{tier}`", cell(meaning), str(len(names))])
    out.append(table(["tier", "meaning", "cases"], rows) + "\n")
    groups: dict[str, list] = {}
    for c in cases.values():
        groups.setdefault(c.group, []).append(c)
    for group, members in groups.items():
        page = GROUP_PAGES.get(group)
        out.append(f"## {group}\n")
        if page:
            out.append(f"Measured values, tables and figures: [{page[1]}]({page[0]}).\n")
        rows = []
        for c in members:
            tier = getattr(c, "tier", "default")
            reason = getattr(c, "reason", "") or ""
            rows.append(
                [f"`ibmdem validate {c.name}`", f"`{tier}`", cell(c.description), cell(reason) if reason else "—"]
            )
        out.append(table(["command", "tier", "what it checks", "reason (tiers other than default)"], rows) + "\n")
    return "\n".join(out)


# ------------------------------------------------------------------------------ validation results
def validation_results() -> str:
    """The table of the last recorded validation run (docs/validation_results.json, written by
    ``ibmdem validate --record``): every metric with value, reference, tolerance and verdict."""
    path = ROOT / "docs" / "validation_results.json"
    if not path.is_file():
        return "*No recorded run yet: `ibmdem validate --record docs/validation_results.json`.*\n"
    doc = json.loads(path.read_text())
    cases = doc["cases"]
    dates = sorted({c["date"] for c in cases})
    commits = sorted({c["commit"] for c in cases if c.get("commit")})
    total = sum(c["runtime_s"] for c in cases)
    out = [
        f"{len(cases)} cases recorded {dates[0]}–{dates[-1]} (commits {', '.join(commits) or '?'}; "
        f"{cases[0].get('machine', '?')}), {total / 60:.0f} min of case run time in all; "
        f"{sum(1 for c in cases if c['passed'])} passed.\n"
    ]
    rows = []
    for c in cases:
        for k, m in c["metrics"].items():
            tol = f"{m['tolerance']:.3g}" + (" rel" if m["tolerance_kind"] == "relative" else "")
            verdict = (
                "info (" + ("within" if m.get("within_tolerance") else "outside") + " tol)"
                if m.get("info")
                else ("pass" if m["passed"] else "**FAIL**")
            )
            rows.append(
                [
                    f"`{c['case']}`",
                    f"`{c['tier']}`",
                    cell(k),
                    f"{m['value']:.6g}",
                    f"{m['reference']:.6g}",
                    tol,
                    verdict,
                    f"{c['runtime_s']:.0f} s",
                ]
            )
    out.append(table(["case", "tier", "metric", "measured", "reference", "tolerance", "verdict", "case time"], rows))
    return "\n".join(out) + "\n"


# ------------------------------------------------------------------------------------ bench index
def _first_paragraph(path: pathlib.Path) -> str:
    try:
        doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
    except (OSError, SyntaxError):
        return ""
    return doc.strip().split("\n\n")[0]


def bench_index() -> str:
    from ibmdem_jax import cli

    rows = []
    for name, script in cli.BENCH_CASES.items():
        path = ROOT / "benchmarks" / script
        if not path.is_file():
            raise PluginError(f"BENCH_CASES names benchmarks/{script}, which does not exist")
        rows.append(
            [f"`{name}`", f"`benchmarks/{script}`", cell(_first_paragraph(path)), f"`ibmdem bench {name} --json`"]
        )
    return table(["case", "script", "what it measures", "command"], rows) + "\n"


# ------------------------------------------------------------------------------------- module graph
def _module_name(path: pathlib.Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _resolve(current: str, is_pkg: bool, node: ast.ImportFrom, known: set[str]) -> list[str]:
    """The package modules an ``import`` / ``from ... import`` names (static: nothing is imported)."""
    base = current if is_pkg else current.rpartition(".")[0]
    if node.level:
        for _ in range(node.level - 1):
            base = base.rpartition(".")[0]
        mod = f"{base}.{node.module}" if node.module else base
    else:
        mod = node.module or ""
    if not mod.startswith("ibmdem_jax"):
        return []
    out = []
    for alias in node.names:  # `from . import io` names a module; `from .x import f` names x
        sub = f"{mod}.{alias.name}"
        out.append(sub if sub in known else mod)
    return [m for m in out if m in known]


def module_graph() -> str:
    """Every module of the package, its first docstring line, and the package modules it imports at
    load time and inside functions (lazily), read with ``ast`` from the source."""
    files = sorted((ROOT / "ibmdem_jax").rglob("*.py"))
    known = {_module_name(p) for p in files}
    rows = []
    for path in files:
        name = _module_name(path)
        tree = ast.parse(path.read_text(encoding="utf-8"))
        doc = (ast.get_docstring(tree) or "").strip().split("\n\n")[0]
        top, lazy = set(), set()
        is_pkg = path.name == "__init__.py"
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                found = _resolve(name, is_pkg, node, known)
            elif isinstance(node, ast.Import):
                found = [a.name for a in node.names if a.name in known]
            else:
                continue
            (top if node.col_offset == 0 else lazy).update(f for f in found if f != name)
        lazy -= top
        short = lambda m: m.removeprefix("ibmdem_jax.") if m != "ibmdem_jax" else m
        fmt = lambda ms: ", ".join(f"`{short(m)}`" for m in sorted(ms)) or "—"
        rows.append([f"`{short(name)}`", cell(doc), fmt(top), fmt(lazy)])
    return (
        table(
            ["module", "what it is (first paragraph of its docstring)", "imports at load", "imports when called"], rows
        )
        + "\n"
    )


# ----------------------------------------------------------------------------- API: other modules
API_SKIP = re.compile(r"(^|\.)_|^validation\.(?!registry$)")  # private modules; the case modules


def api_other_modules(markdown: str) -> str:
    """mkdocstrings blocks for every public module of the package that the API page does not name
    yet (so a new module appears there without an edit); packages are left out (their
    ``__init__`` re-exports what their modules document)."""
    named = set(re.findall(r"^:::\s*ibmdem_jax\.([\w.]+)", markdown, re.M))
    mods = []
    for path in sorted((ROOT / "ibmdem_jax").rglob("*.py")):
        if path.name == "__init__.py":
            continue
        name = _module_name(path).removeprefix("ibmdem_jax.")
        if name not in named and not API_SKIP.search(name):
            mods.append(name)
    if not mods:
        return ""
    out = ["## Other modules\n", "Public modules not placed in a section above (listed by the build).\n"]
    for m in mods:
        out.append(f"::: ibmdem_jax.{m}\n    options:\n      heading_level: 3\n")
    return "\n".join(out)


def bench_peers() -> str:
    """``benchmarks/peers/README.md`` (the LIGGGHTS peer) with its headings two levels down, so they
    nest under the page's "Peers" section."""
    text = (ROOT / "benchmarks" / "peers" / "README.md").read_text(encoding="utf-8")
    out, fence = [], False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fence = not fence
        if not fence and re.match(r"^#{1,4} ", line):
            line = "##" + line
        out.append(line)
    return "\n".join(out) + "\n"


GENERATORS = {
    "scene-reference": scene_reference,
    "cli-reference": cli_reference,
    "validation-cases": validation_cases,
    "bench-index": bench_index,
    "bench-peers": bench_peers,
    "module-graph": module_graph,
    "validation-results": validation_results,
}
# generators that read the page they are on
PAGE_GENERATORS = {"api-other-modules": api_other_modules}


# --------------------------------------------------------------------------------------- the hooks
def on_config(config, **kwargs):
    # document this checkout's package, whatever else is installed
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    _cache.clear()
    return config


def on_files(files, config, **kwargs):
    files.append(File.generated(config, "javascripts/mathjax.js", content=MATHJAX))
    return files


def on_page_markdown(markdown, page, config, files, **kwargs):
    def replace(m):
        name = m.group(1)
        if name not in GENERATORS and name not in PAGE_GENERATORS:
            raise PluginError(
                f"{page.file.src_uri}: unknown generated block {name!r}; "
                f"known: {', '.join([*GENERATORS, *PAGE_GENERATORS])}"
            )
        if name in PAGE_GENERATORS:
            return PAGE_GENERATORS[name](markdown)
        if name not in _cache:
            _cache[name] = GENERATORS[name]()
        return _cache[name]

    return MARKER.sub(replace, markdown)
