"""Imports run only downward: the layers of the design ("Layout"), checked on the source.

Every module under src/gazedrive is parsed with ``ast`` (nothing is imported). Every import
counts: module level, inside functions, under ``if TYPE_CHECKING:``, ``import x`` and
``from x import y``, relative ones resolved. A module may import only from strictly lower
layers (or its own package), never sideways into another package of its own layer, and no
modules may import each other round a circle. The package root ``gazedrive/__init__.py`` is
special: it names modules only by string (its Gymnasium entry points), imports none, and every
module may import it (``from gazedrive import __version__``). That ``import gazedrive`` stays
light (no torch, no gymnasium) is checked in a fresh interpreter by tests/sim/test_gym_env.py.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = "gazedrive"
SRC = Path(__file__).resolve().parents[1] / "src" / PACKAGE

# The layer order, lowest first, written down once: each name is a top-level module or
# package of gazedrive; a top-level module missing here fails the test until it is listed.
LAYERS: tuple[tuple[int, tuple[str, ...]], ...] = (
    # Layer 0 is ordered: each module imports only those before it.
    (0, ("errors", "constants", "machine", "io", "locks", "config", "parallel", "policy_factory")),
    (1, ("data",)),
    (2, ("sim", "models")),
    (3, ("gaze",)),
    (4, ("train",)),
    (5, ("eval", "report")),
    (6, ("reproduce", "study")),
    (7, ("cli",)),
)
CHAINED = {0}  # layers whose names are ordered (each imports only earlier ones), not siblings

RANK: dict[str, tuple[int, int]] = {
    name: (layer, i if layer in CHAINED else 0)
    for layer, names in LAYERS
    for i, name in enumerate(names)
}


def layer_name(unit: str) -> str:
    layer, i = RANK[unit]
    return f"layer {layer}" + (f".{i}" if layer in CHAINED else "")


def module_files(src: Path, package: str = PACKAGE) -> dict[str, Path]:
    """Dotted module name → file, for every .py under ``src`` (a package is its __init__)."""
    modules = {}
    for path in sorted(src.rglob("*.py")):
        parts = (package, *path.relative_to(src).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    return modules


def imports_of(module: str, path: Path, modules: dict[str, Path]) -> dict[str, int]:
    """The package's modules ``module`` imports anywhere in its file → first line number."""
    is_package = path.name == "__init__.py"
    found: dict[str, int] = {}

    def add(target: str, line: int) -> None:
        # `import a.b.c` / `from a.b import c`: the deepest name that is one of our modules.
        while target and target not in modules:
            target = target.rpartition(".")[0]
        if target:
            found[target] = min(line, found.get(target, line))

    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == PACKAGE:
                    add(alias.name, node.lineno)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from the module's own package upwards
                base = module.split(".")
                base = base[: len(base) - node.level + (1 if is_package else 0)]
                origin = ".".join([*base, *([node.module] if node.module else [])])
            else:
                origin = node.module or ""
            if origin.split(".")[0] != PACKAGE:
                continue
            for alias in node.names:
                name = f"{origin}.{alias.name}"
                add(name if name in modules else origin, node.lineno)
    found.pop(module, None)
    return found


def import_graph(src: Path = SRC) -> tuple[dict[str, dict[str, int]], dict[str, Path]]:
    modules = module_files(src)
    return {m: imports_of(m, p, modules) for m, p in modules.items()}, modules


def unit_of(module: str) -> str | None:
    """gazedrive.sim.env → "sim"; gazedrive.io → "io"; the root package → None."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def layer_violations(graph: dict[str, dict[str, int]]) -> list[str]:
    problems = []
    for source, targets in sorted(graph.items()):
        here = unit_of(source)
        if here is None:
            problems += [
                f"{source} imports {t} (line {line}): the package root names modules only "
                "by string and imports none"
                for t, line in sorted(targets.items())
            ]
            continue
        if here not in RANK:
            problems.append(f"{source}: {here!r} is in no layer; add it to LAYERS")
            continue
        for target, line in sorted(targets.items()):
            there = unit_of(target)
            if there is None or there == here or there not in RANK:
                continue  # the root, the module's own package; an unknown one is reported above
            if RANK[there] > RANK[here]:
                kind = "upward"
            elif RANK[there] == RANK[here]:
                kind = "sideways"
            else:
                continue
            problems.append(
                f"{source} ({layer_name(here)}) imports {target} ({layer_name(there)}), "
                f"line {line}: {kind}; a module imports only from lower layers"
            )
    return problems


def import_circles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in graph:
                    continue
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    circles.append(sorted(component))
    return sorted(circles)


def describe_circle(component: list[str], graph: dict[str, dict[str, int]]) -> str:
    members = set(component)
    edges = [
        f"{a} → {b} (line {line})"
        for a in component
        for b, line in sorted(graph[a].items())
        if b in members
    ]
    return f"import circle between {', '.join(component)}: " + "; ".join(edges)


# ----- the rules on gazedrive itself ----------------------------------------------------
@pytest.fixture(scope="module")
def graph():
    return import_graph()


def test_every_module_is_parsed_and_in_a_layer(graph):
    edges, modules = graph
    assert len(modules) > 50 and f"{PACKAGE}.sim.env" in modules
    units = {unit_of(m) for m in modules} - {None}
    assert units <= set(RANK), f"not in LAYERS: {sorted(units - set(RANK))}"
    assert sum(len(t) for t in edges.values()) > 100  # the parser does find imports


def test_imports_only_run_downward(graph):
    problems = layer_violations(graph[0])
    assert not problems, "\n".join(problems)


def test_no_import_circles(graph):
    edges, _ = graph
    circles = import_circles(edges)
    assert not circles, "\n".join(describe_circle(c, edges) for c in circles)


# ----- the checker on a made-up package -------------------------------------------------
def _fake_package(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / PACKAGE
    for name, text in {"__init__.py": "", **files}.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


def test_the_checker_catches_each_kind_of_violation(tmp_path):
    root = _fake_package(
        tmp_path,
        {
            "errors.py": "",
            "io.py": "from gazedrive.config import X\n",  # upward within layer 0
            "config.py": "from . import errors\n",
            "data/__init__.py": "",
            "data/a.py": "def f():\n    import gazedrive.sim.c\n",  # lazy, upward
            "sim/__init__.py": "from .b import Y\n",  # a package importing its own: fine
            "sim/b.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
            "    from gazedrive.models import m\n",  # sideways, typing-only
            "sim/c.py": "from .d import Z\n",
            "sim/d.py": "from gazedrive.sim import c\n",  # c ↔ d
            "models/__init__.py": "",
            "models/m.py": "from ..data.a import f\nfrom gazedrive import io\n",  # both fine
            "cli/__init__.py": "from gazedrive import __version__\nfrom gazedrive.sim import b\n",
        },
    )
    (root / "__init__.py").write_text("from gazedrive import errors\n")
    edges, _ = import_graph(root)
    assert edges["gazedrive.models.m"] == {"gazedrive.data.a": 1, "gazedrive.io": 2}
    assert edges["gazedrive.config"] == {"gazedrive.errors": 1}
    assert edges["gazedrive.cli"] == {"gazedrive": 1, "gazedrive.sim.b": 2}
    problems = layer_violations(edges)
    assert len(problems) == 4, problems
    joined = "\n".join(problems)
    assert "gazedrive.io (layer 0.3) imports gazedrive.config (layer 0.5)" in joined
    assert "gazedrive.data.a (layer 1) imports gazedrive.sim.c (layer 2)" in joined
    assert "gazedrive.sim.b (layer 2) imports gazedrive.models.m (layer 2)" in joined
    assert "sideways" in joined and "upward" in joined
    assert "gazedrive imports gazedrive.errors (line 1): the package root" in joined
    assert import_circles(edges) == [["gazedrive.sim.c", "gazedrive.sim.d"]]
    # A submodule importing its package back closes a circle with the package's __init__.
    (root / "sim" / "b.py").write_text("import gazedrive.sim\n")
    edges, _ = import_graph(root)
    assert ["gazedrive.sim", "gazedrive.sim.b"] in import_circles(edges)
