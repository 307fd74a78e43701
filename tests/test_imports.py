"""The import graph of prefnav has no circles, counting imports at module level and inside functions (deferred).

Edges are read with `ast` from every module under src/prefnav: `import prefnav.a.b`, `from prefnav.a import b`
(an edge to prefnav.a.b when b is a submodule, else to prefnav.a), and relative forms. Implicit imports of parent
packages are not edges (every submodule import runs its package's __init__), and neither are dynamic imports
(`importlib.import_module(name)`, entry-point strings): they name no module the parser can see. A module's
`if __name__ == "__main__":` block is left out: it runs only as a script.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "prefnav"

# Module pairs whose import circle is being removed by other work: their edges in both directions are left out.
# Delete a pair once its modules no longer import each other (test_known_cycles_are_still_cycles says when).
KNOWN_CYCLES: tuple[tuple[str, str], ...] = ()

Edge = tuple[str, int, bool]  # (imported module, line, deferred: inside a function or class body)


def module_names(root: Path, package: str) -> dict[str, Path]:
    """Dotted module name → file, for every .py file under root (a package directory named `package`)."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = [package, *path.relative_to(root).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _resolve(module: str, is_package: bool, level: int, target: str | None) -> str:
    """The absolute module a `from {'.' * level}{target} import ...` in `module` names."""
    if level == 0:
        return target or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([target] if target else []))


def _module_level(body: list[ast.stmt]) -> set[int]:
    """ids of the statements that run at import: the body, and what module-level if / try / with blocks hold."""
    out = set()
    for node in body:
        out.add(id(node))
        if isinstance(node, ast.If | ast.Try | ast.With):
            for block in (getattr(node, "body", []), getattr(node, "orelse", []), getattr(node, "finalbody", []),
                          *(h.body for h in getattr(node, "handlers", []))):
                out |= _module_level(block)
    return out


def _is_main_block(node: ast.stmt) -> bool:
    """`if __name__ == "__main__":` — runs only as a script, never on import."""
    t = node.test if isinstance(node, ast.If) else None
    return (isinstance(t, ast.Compare) and isinstance(t.left, ast.Name) and t.left.id == "__name__"
            and any(isinstance(c, ast.Constant) and c.value == "__main__" for c in t.comparators))


def _imports(tree: ast.Module, module: str, is_package: bool, modules: set[str], package: str) -> list[Edge]:
    tree = ast.Module(body=[n for n in tree.body if not _is_main_block(n)], type_ignores=[])
    top_level = _module_level(tree.body)
    edges: list[Edge] = []

    def add(name: str, node: ast.stmt) -> None:
        while name and name not in modules:  # `import prefnav.a.b.name` of a non-module: its module
            name = name.rpartition(".")[0]
        if name and (name == package or name.startswith(package + ".")):
            edges.append((name, node.lineno, id(node) not in top_level))

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name, node)
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(module, is_package, node.level, node.module)
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                add(sub if sub in modules else base, node)
    return edges


def import_graph(root: Path, package: str) -> dict[str, list[Edge]]:
    """Module → the package's modules it imports (module-level and deferred), with line numbers."""
    files = module_names(root, package)
    names = set(files)
    graph = {}
    for name, path in files.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        graph[name] = _imports(tree, name, path.name == "__init__.py", names, package)
    return graph


def find_cycle(graph: dict[str, list[Edge]], skip: tuple[tuple[str, str], ...] = ()) -> list[str] | None:
    """One import circle as [m0, m1, ..., m0] (each imports the next), or None. Edges within a `skip` pair are
    left out."""
    skipped = {frozenset(p) for p in skip}
    succ = {m: sorted({t for t, _, _ in edges if t != m and frozenset((m, t)) not in skipped} & set(graph))
            for m, edges in graph.items()}
    self_loops = [m for m, edges in graph.items() if any(t == m for t, _, _ in edges)]
    if self_loops:
        return [self_loops[0], self_loops[0]]
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        path.append(m)
        for t in succ[m]:
            if state.get(t) == 1:
                return path[path.index(t):] + [t]
            if t not in state and (found := visit(t)) is not None:
                return found
        path.pop()
        state[m] = 2
        return None

    for m in sorted(succ):
        if m not in state and (found := visit(m)) is not None:
            return found
    return None


def describe(cycle: list[str], graph: dict[str, list[Edge]]) -> str:
    """The circle with where each import is: 'a (line 3, deferred) -> b (line 9) -> a'."""
    hops = []
    for a, b in zip(cycle, cycle[1:], strict=False):
        where = sorted({(line, deferred) for t, line, deferred in graph[a] if t == b})
        hops.append(f"{a} ({'; '.join(f'line {n}' + (', deferred' if d else '') for n, d in where)})")
    return " -> ".join(hops + [cycle[-1]])


@pytest.fixture(scope="module")
def graph():
    return import_graph(SRC, "prefnav")


def test_the_package_has_no_import_cycle(graph):
    cycle = find_cycle(graph, skip=KNOWN_CYCLES)
    assert cycle is None, f"import cycle: {describe(cycle, graph)}"


def test_the_walk_sees_the_whole_package(graph):
    """The graph covers every module and finds both kinds of import (a walk that saw nothing would pass above)."""
    assert len(graph) == len(list(SRC.rglob("*.py")))
    edges = [e for es in graph.values() for e in es]
    assert any(deferred for _, _, deferred in edges) and any(not deferred for _, _, deferred in edges)
    # `from prefnav.learning import nuts` is an edge to the submodule, not to the package
    assert "prefnav.learning.nuts" in {t for t, _, _ in graph["prefnav.learning.belief"]}
    assert "prefnav.sim.towns" in {t for t, _, _ in graph["prefnav.sim.replay"]}


def test_known_cycles_are_still_cycles(graph):
    """An exception that no longer is a circle must leave KNOWN_CYCLES."""
    for a, b in KNOWN_CYCLES:
        assert a in graph and b in graph, f"{a} or {b} no longer exists: delete the pair from KNOWN_CYCLES"
        pair = {a, b}
        sub = {m: [e for e in graph[m] if e[0] in pair] for m in pair}
        assert find_cycle(sub) is not None, f"{a} and {b} no longer import each other: delete them from KNOWN_CYCLES"


def _package(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / "pkg"
    for name, text in files.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)
    return root


def test_a_deferred_cycle_is_found_and_named(tmp_path):
    root = _package(tmp_path, {
        "__init__.py": "",
        "a.py": "def f():\n    from pkg import b\n    return b\n",  # deferred, submodule form
        "sub/__init__.py": "",
        "sub/c.py": "from .. import a\n",  # relative, two levels
        "b.py": "import os\n\nfrom pkg.sub.c import thing\n",  # a name from a module
        "d.py": "import pkg.a\n",
    })
    g = import_graph(root, "pkg")
    assert {t for t, _, _ in g["pkg.a"]} == {"pkg.b"} and g["pkg.a"][0][2] is True
    assert {t for t, _, _ in g["pkg.b"]} == {"pkg.sub.c"} and g["pkg.b"][0][2] is False
    assert {t for t, _, _ in g["pkg.sub.c"]} == {"pkg.a"}
    cycle = find_cycle(g)
    assert cycle is not None and set(cycle) == {"pkg.a", "pkg.b", "pkg.sub.c"} and cycle[0] == cycle[-1]
    assert "line 2, deferred" in describe(cycle, g)
    assert find_cycle(g, skip=(("pkg.a", "pkg.b"),)) is None  # the exception breaks exactly that circle


def test_an_acyclic_package_passes(tmp_path):
    root = _package(tmp_path, {"__init__.py": "from pkg import a\n", "a.py": "import pkg.b\n", "b.py": "import json\n"})
    g = import_graph(root, "pkg")
    assert {t for t, _, _ in g["pkg"]} == {"pkg.a"} and find_cycle(g) is None


# The core works on arrays and files; the adapters (simulators, RL, the web page, plots, commands) import it, never
# the other way round (docs/architecture.md §3).
CORE = ("prefnav.learning", "prefnav.querying", "prefnav.session", "prefnav.study_log", "prefnav.stopping",
        "prefnav.query_planner", "prefnav.store", "prefnav.features", "prefnav.identify", "prefnav.trajectory",
        "prefnav.weights_file", "prefnav.verdict", "prefnav.fsio", "prefnav.config", "prefnav.errors")
ADAPTERS = ("prefnav.plotting", "prefnav.ui", "prefnav.rl", "prefnav.sim", "prefnav.commands", "prefnav.bench",
            "prefnav.policies", "prefnav.gymenv")


def _within(module: str, prefixes: tuple[str, ...]) -> bool:
    return any(module == p or module.startswith(p + ".") for p in prefixes)


def folder(module: str) -> str:
    """The folder group of a module: prefnav.sim.town → prefnav.sim; a top module (prefnav.session) is its own."""
    return ".".join(module.split(".")[:2])


def folder_edges(graph: dict[str, list[Edge]]) -> dict[tuple[str, str], list[str]]:
    """(folder a, folder b) → 'module:line' of each import from a into b (a != b), deferred ones included."""
    out: dict[tuple[str, str], list[str]] = {}
    for m, edges in graph.items():
        for t, line, _ in edges:
            where = f"{m}:{line} -> {t}"
            if folder(m) != folder(t) and where not in out.setdefault((folder(m), folder(t)), []):
                out[folder(m), folder(t)].append(where)
    return out


def test_the_core_imports_no_adapter(graph):
    assert any(_within(m, CORE) for m in graph) and any(_within(m, ADAPTERS) for m in graph)
    bad = [f"{m} (line {line}{', deferred' if deferred else ''}) -> {t}"
           for m, edges in graph.items() if _within(m, CORE)
           for t, line, deferred in edges if _within(t, ADAPTERS)]
    assert not bad, "the core imports an adapter:\n" + "\n".join(bad)


def test_folders_form_no_loop(graph):
    """No two folders (sub-packages, each top module its own) import each other, in any number of hops."""
    edges = folder_edges(graph)
    both = [f"{a} <-> {b}: " + "; ".join(edges[a, b] + edges[b, a]) for a, b in edges if a < b and (b, a) in edges]
    assert not both, "folders that import each other:\n" + "\n".join(both)
    folders = {folder(m) for m in graph}
    as_graph = {f: [(b, 0, False) for a, b in edges if a == f] for f in folders}
    cycle = find_cycle(as_graph)
    assert cycle is None, f"a loop of folders: {' -> '.join(cycle)}"


def test_folder_loops_are_found(tmp_path):
    root = _package(tmp_path, {
        "__init__.py": "", "a/__init__.py": "", "b/__init__.py": "", "c.py": "",
        "a/x.py": "def f():\n    from pkg.b import y\n",  # deferred: still an arrow from a to b
        "b/y.py": "from pkg.a.x import f\nfrom pkg import c\n",
    })
    g = import_graph(root, "pkg")
    assert folder("pkg.a.x") == "pkg.a" and folder("pkg.c") == "pkg.c"
    edges = folder_edges(g)
    assert ("pkg.a", "pkg.b") in edges and ("pkg.b", "pkg.a") in edges and ("pkg.b", "pkg.c") in edges
