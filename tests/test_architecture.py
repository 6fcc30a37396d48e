"""The house, drawn from its imports: no cycles, layers that import only downwards, modules of a readable size.

Every ``import`` and ``from ... import`` of an aobake module is read from the source (those inside functions
too: a lazy import is still a dependency), so the test needs no import side effects.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "aobake"

# Bottom to top (docs/architecture.md).  A module may import from its own layer or any below it.
LAYERS = [
    ("floor", ["aobake.core"]),
    ("geometry and files", ["aobake.geometry", "aobake.io"]),
    ("samples and hard cases", ["aobake.sampling", "aobake.analysis", "aobake.projection"]),
    ("fields", ["aobake.fields"]),
    ("estimators", ["aobake.estimators"]),
    ("backends and writers", ["aobake.backends", "aobake.output"]),
    ("the bake", ["aobake.report", "aobake.baked", "aobake.pipeline"]),
    ("the Python API", ["aobake"]),
    ("tools", ["aobake.tools", "aobake.__main__"]),
]

# Modules allowed past MAX_LINES, each with the sentence that defends it.
LONG_MODULES: dict[str, str] = {}  # none now: the command line's options live in tools/bake_options.py
MAX_LINES = 400


def modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The aobake modules that module ``name`` imports (a ``from X import y`` of a submodule y counts as y)."""
    is_package = path.name == "__init__.py"
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.split(".")[0] == "aobake")
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against this module's package
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[:len(base) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            if source.split(".")[0] != "aobake":
                continue
            for alias in node.names:
                sub = f"{source}.{alias.name}"
                out.add(sub if sub in known else source)
    out.discard(name)
    return out


def graph() -> dict[str, set[str]]:
    found = modules()
    return {name: imports(name, path, set(found)) for name, path in found.items()}


def layer_of(module: str) -> int:
    best, rank = -1, None
    for i, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, rank = len(prefix), i
    assert rank is not None, f"{module} is in no layer: add it to LAYERS (and docs/architecture.md)"
    return rank


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module, or with a self-loop (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1 or v in edges.get(v, ()):
                out.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_the_graph_sees_the_imports():
    """The walker finds what the pipeline really imports (so the tests below can fail)."""
    g = graph()
    assert {"aobake.io.load", "aobake.estimators.stage", "aobake.backends", "aobake.core.registry"} <= g["aobake.pipeline"]
    assert "aobake.fields.occlusion" not in g["aobake.pipeline"]
    assert "aobake.core.budget" in g["aobake.fields.grid"]  # a lazy import inside a function counts
    assert "aobake.core.registry" in g["aobake.core.settings"]  # "from aobake.core import registry": the module


def test_no_import_cycles():
    assert cycles(graph()) == []


def test_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def upward(edges: dict[str, set[str]]) -> list[str]:
    return [f"{m} ({LAYERS[layer_of(m)][0]}) imports {t} ({LAYERS[layer_of(t)][0]})"
            for m, targets in sorted(edges.items()) for t in sorted(targets) if layer_of(t) > layer_of(m)]


def test_imports_run_down_the_layers():
    assert upward(graph()) == []


def test_an_import_up_a_layer_is_found():
    assert upward({"aobake.fields.grid": {"aobake.estimators.calcao", "aobake.core.jit"}}) == [
        "aobake.fields.grid (fields) imports aobake.estimators.calcao (estimators)"]


def test_module_sizes():
    long = {name: len(path.read_text().splitlines()) for name, path in modules().items()}
    over = {name: n for name, n in long.items() if n > MAX_LINES and name not in LONG_MODULES}
    assert over == {}, f"split these, or defend them in LONG_MODULES: {over}"


@pytest.mark.parametrize("kind", ["FIELDS", "ESTIMATORS", "BACKENDS"])
def test_every_registry_entry_loads(kind):
    from aobake.core import registry

    table = getattr(registry, kind)
    for name in table:
        assert callable(registry.load(table, name)), name
    for method in registry.METHODS.values():
        assert method.estimator in registry.ESTIMATORS
        assert method.field is None or method.field in registry.FIELDS
