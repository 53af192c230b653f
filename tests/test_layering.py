"""Import layering: no import circles inside the packages, and layers import one way.

Every ``import`` / ``from ... import`` of the package sources is collected with ``ast``,
including imports inside functions (a lazy import is still a dependency). A module's
imports of names from its own package ``__init__`` are attributed to the ``__init__``.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("qlk", "bridge", "sumo_scenarios")


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            out[_module_name(path)] = path
    return out


def _resolve(name: str, known: dict[str, Path]) -> str | None:
    """The longest known module that ``name`` (a dotted import target) lies in."""
    parts = name.split(".")
    while parts:
        cand = ".".join(parts)
        if cand in known:
            return cand
        parts.pop()
    return None


def import_graph() -> dict[str, set[str]]:
    """``graph[a]`` = the package modules that module ``a`` imports."""
    known = _modules()
    graph: dict[str, set[str]] = {m: set() for m in known}
    for mod, path in known.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        is_pkg = path.name == "__init__.py"
        for node in ast.walk(tree):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    pkg = mod.split(".") if is_pkg else mod.split(".")[:-1]
                    pkg = pkg[: len(pkg) - node.level + 1]
                    base = ".".join([*pkg, base] if base else pkg)
                targets = [f"{base}.{a.name}" for a in node.names] or [base]
            for t in targets:
                dep = _resolve(t, known)
                if dep is not None and dep != mod:
                    graph[mod].add(dep)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circles() -> None:
    graph = import_graph()
    # a package __init__ re-exporting its modules is not a circle of the modules themselves
    trimmed = {
        m: {d for d in deps if not (m.startswith(d + ".") and _is_init(d))}
        for m, deps in graph.items()
    }
    assert _cycles(trimmed) == []


def _is_init(mod: str) -> bool:
    return (ROOT / Path(*mod.split(".")) / "__init__.py").exists()


def test_layers_import_one_way() -> None:
    graph = import_graph()
    forbidden = {
        "qlk": ("bridge", "sumo_scenarios"),
        "sumo_scenarios": ("bridge",),
        "bridge.mapping": ("bridge.data", "bridge.sim", "bridge.pipeline", "bridge.cli"),
        "bridge.data": ("bridge.sim", "bridge.pipeline", "bridge.cli"),
        "bridge.sim": ("bridge.pipeline", "bridge.cli"),
        "bridge.pipeline": ("bridge.cli",),
    }
    bad = []
    for mod, deps in graph.items():
        for layer, banned in forbidden.items():
            if mod == layer or mod.startswith(layer + "."):
                bad += [
                    f"{mod} -> {d}" for d in sorted(deps) for b in banned
                    if d == b or d.startswith(b + ".")
                ]  # fmt: skip
    assert bad == []


def test_the_graph_sees_lazy_imports() -> None:
    # the checker itself: a known lazy import inside a function is an edge
    graph = import_graph()
    assert "bridge.data.demos" in graph["bridge.cli.extract_demos"]  # imported inside a handler
