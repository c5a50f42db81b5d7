"""The package's dependencies run one way: the import graph of ``ibmdem_jax`` (every ``import``,
module-level or inside a function, read from the source) has no cycles; and a DEM-only scene
imports neither the gas solver, the coupling, the IBM nor the unresolved model."""

import ast
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1] / "ibmdem_jax"


def _graph() -> dict:
    mods = {}
    for p in ROOT.rglob("*.py"):
        name = ".".join(p.relative_to(ROOT.parent).with_suffix("").parts)
        mods[name.removesuffix(".__init__")] = p
    graph = {}
    for name, p in mods.items():
        pkg = p.name == "__init__.py"
        deps = set()
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom):
                base = name.split(".") if pkg else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)] if node.level else []
                mod = ".".join(base + ([node.module] if node.module else []))
                for a in node.names:
                    cand = f"{mod}.{a.name}" if mod else a.name
                    deps.add(cand if cand in mods else mod)
            elif isinstance(node, ast.Import):
                deps |= {a.name for a in node.names}
        # a package's own __init__ re-exports are not a dependency of its modules on it
        graph[name] = {d for d in deps if d in mods and d != name and not name.startswith(d + ".")}
    return graph


def test_import_graph_has_no_cycles():
    graph, state, path, cycles = _graph(), {}, [], []

    def visit(v):
        state[v] = 1
        path.append(v)
        for w in sorted(graph[v]):
            if state.get(w) == 1:
                cycles.append(path[path.index(w) :] + [w])
            elif w not in state:
                visit(w)
        path.pop()
        state[v] = 2

    for v in sorted(graph):
        if v not in state:
            visit(v)
    assert not cycles, [" -> ".join(c) for c in cycles]


def test_a_dem_only_scene_loads_no_fluid_ibm_or_meso_module():
    code = (
        "import sys; from ibmdem_jax.scene import build as scenes; "
        "scenes.build({'domain': {'size': [0.05, 0.05, 0.1]}, 'particles': {'diameter': 0.01, 'density': 900.0, 'count': 4}, "
        "'time': {'end': 0.01}}); "
        "print(sorted(m for m in sys.modules if m.startswith(('ibmdem_jax.ibm', 'ibmdem_jax.meso', "
        "'ibmdem_jax.coupling', 'ibmdem_jax.scene.coupled', 'ibmdem_jax.fluid'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out


def test_every_module_is_in_the_api_reference():
    """docs/api.md renders each module of the package (mkdocstrings ``:::``), so no public name
    is missing from the reference (``show_if_no_docstring: true`` in mkdocs.yml)."""
    text = (ROOT.parent / "docs" / "api.md").read_text()
    listed = {line.split()[1] for line in text.splitlines() if line.startswith("::: ")}
    packages = {".".join(p.relative_to(ROOT.parent).parent.parts) for p in ROOT.rglob("__init__.py")}
    modules = {m for m in _graph() if m not in packages and not m.rsplit(".", 1)[-1].startswith("_")}
    missing = sorted(m for m in modules if m not in listed)
    assert not missing, f"add to docs/api.md: {missing}"
    assert "show_if_no_docstring: true" in (ROOT.parent / "mkdocs.yml").read_text()


PHYSICS = ("ibmdem_jax.dem", "ibmdem_jax.fluid", "ibmdem_jax.ibm", "ibmdem_jax.meso", "ibmdem_jax.coupling")
DRIVERS = (
    "ibmdem_jax.scene",
    "ibmdem_jax.run",
    "ibmdem_jax.inverse",
    "ibmdem_jax.report",
    "ibmdem_jax.studies",
    "ibmdem_jax.validation",
    "ibmdem_jax.api",
    "ibmdem_jax.cli",
)


def test_physics_never_imports_the_drivers_and_the_root_is_small():
    """The physics packages import only each other, ``errors``, ``native`` and the private helpers;
    the package root holds at most 6 modules besides its subpackages (issue 36)."""
    under = lambda m, roots: any(m == r or m.startswith(r + ".") for r in roots)
    bad = sorted(f"{m} -> {d}" for m, deps in _graph().items() if under(m, PHYSICS) for d in deps if under(d, DRIVERS))
    assert not bad, bad
    root = sorted(p.stem for p in ROOT.glob("*.py") if p.name != "__init__.py")
    assert len(root) <= 6, root


def test_no_module_over_500_lines_without_a_reason():
    long = []
    for p in ROOT.rglob("*.py"):
        text = p.read_text()
        doc = ast.get_docstring(ast.parse(text)) or ""
        if text.count("\n") > 500 and "Over 500 lines on purpose" not in doc:
            long.append(f"{p.relative_to(ROOT)}: {text.count(chr(10))} lines")
    assert not long, long
