"""The import structure of ``src/rheodem``: no import circles, imports one way between layers.

What counts as an import: every ``import`` and ``from ... import`` statement anywhere in a
module -- at module level, inside functions and methods (lazy imports), under ``if
TYPE_CHECKING:`` and in ``try`` blocks -- read with :mod:`ast`, relative imports resolved.
``from package import name`` is an edge to ``package.name`` when that is a module, else to
``package``. Not counted: the implicit import of a parent package's ``__init__`` when a
submodule is imported, and modules named as strings (``importlib.import_module``: the CLI's
command table and the lazy public API of ``rheodem/__init__.py``).

The layers (docs/ARCHITECTURE.md), lowest first; a module may import its own layer and the
layers before it, never one after it:

1. core -- the root package, ``config``, ``sections``, ``errors``, ``kernels``
2. storage -- ``storage/``
3. model -- ``model/``
4. protocol -- ``protocol/``
5. analysis -- ``analysis/``
6. driver -- ``integrators/``, ``observers/``, ``simulation``
7. sweep -- ``sweep/``
8. experiment -- ``experiment/`` (but ``experiment.workflow``: interface)
9. figures -- ``figures/``
10. interface -- ``results``, ``cli/``, ``experiment.workflow`` (pipelines that write figures)
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

#: (module prefix, layer); the longest matching prefix wins.
LAYER_OF = [
    ("rheodem.config", "core"), ("rheodem.sections", "core"), ("rheodem.errors", "core"),
    ("rheodem.kernels", "core"),
    ("rheodem.storage", "storage"),
    ("rheodem.model", "model"),
    ("rheodem.protocol", "protocol"),
    ("rheodem.analysis", "analysis"),
    ("rheodem.integrators", "driver"), ("rheodem.observers", "driver"), ("rheodem.simulation", "driver"),
    ("rheodem.sweep", "sweep"),
    ("rheodem.experiment", "experiment"),
    ("rheodem.figures", "figures"),
    ("rheodem.results", "interface"), ("rheodem.cli", "interface"), ("rheodem.experiment.workflow", "interface"),
]
ORDER = ["core", "storage", "model", "protocol", "analysis", "driver", "sweep", "experiment", "figures",
         "interface"]
#: Pairs of layers that must not import each other even though the order would allow it.
INDEPENDENT = [("model", "storage"), ("protocol", "storage"), ("analysis", "storage"), ("analysis", "protocol")]


def module_files(src: Path = SRC) -> dict[str, Path]:
    out = {}
    for path in sorted((src / "rheodem").rglob("*.py")):
        parts = list(path.relative_to(src).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def import_graph(src: Path = SRC) -> dict[str, set[str]]:
    """Module -> the package modules it imports (see the module docstring for what counts)."""
    mods = module_files(src)
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for mod, path in mods.items():
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(up + ([base] if base else []))
                names = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
            else:
                continue
            for name in names:
                while name and name not in mods:
                    name = name.rpartition(".")[0]
                if name and name != mod:
                    graph[mod].add(name)
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = 0
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return out


def layer(module: str) -> str:
    if module == "rheodem":
        return "core"
    prefixes = [p for p, _ in LAYER_OF if module == p or module.startswith(p + ".")]
    if not prefixes:
        raise AssertionError(f"{module}: in no layer; add it to LAYER_OF (and to docs/ARCHITECTURE.md)")
    return dict(LAYER_OF)[max(prefixes, key=len)]


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    return import_graph()


def test_the_graph_sees_lazy_and_type_checking_imports(graph):
    # a function-level import (the driver's steady test) and one under TYPE_CHECKING (the schedule)
    assert "rheodem.analysis.statistics" in graph["rheodem.observers.steady"]
    assert "rheodem.model.state" in graph["rheodem.protocol.schedule"]


def test_circles_are_found():
    g = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert circles(g) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set()}) == []


def test_no_import_circles(graph):
    found = circles(graph)
    assert not found, "import circles in src/rheodem:\n" + "\n".join(
        " <-> ".join(c) + ":\n" + "\n".join(f"    {a} -> {sorted(graph[a] & set(c))}" for a in c) for c in found)


def test_every_module_has_a_layer(graph):
    for module in graph:
        assert layer(module) in ORDER


def test_imports_go_one_way_between_layers(graph):
    rank = {name: k for k, name in enumerate(ORDER)}
    wrong = [f"{a} ({layer(a)}) imports {b} ({layer(b)})" for a in sorted(graph) for b in sorted(graph[a])
             if rank[layer(b)] > rank[layer(a)]]
    assert not wrong, "imports against the layers:\n" + "\n".join(wrong)


def test_independent_layers_do_not_import_each_other(graph):
    bad = [f"{a} imports {b}" for a in sorted(graph) for b in sorted(graph[a])
           if (layer(a), layer(b)) in INDEPENDENT or (layer(b), layer(a)) in INDEPENDENT]
    assert not bad, "\n".join(bad)


def test_protocol_imports_one_way(graph):
    """flow <- schedule, flow <- groups; the model never knows the schedule."""
    assert not graph["rheodem.protocol.flow"] & {"rheodem.protocol.schedule", "rheodem.protocol.groups"}
    assert "rheodem.protocol.schedule" not in graph["rheodem.protocol.groups"]
    assert not any(b.startswith("rheodem.protocol") for b in graph["rheodem.model.state"])


def test_no_package_imports_the_cli(graph):
    """Only the interface layer (results, the CLI itself) may use the CLI's modules."""
    bad = [f"{a} imports {b}" for a in sorted(graph) for b in sorted(graph[a])
           if b.startswith("rheodem.cli") and layer(a) != "interface"]
    assert not bad, "\n".join(bad)
