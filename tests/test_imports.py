"""No import circle among the mcaframe modules (issue 20).

The imports are read from the source (``ast``), function-level imports included: a circle
closed only by an import inside a function (``cli`` -> ``replay`` -> ``cli`` was one) still ties
the two modules into one.  ``from X import Y`` is an edge to the module ``X.Y`` when that is a
module, else to ``X``.  A package's lazy ``__getattr__`` (``mcaframe.load``,
``mcaframe.recorders.McapRecorder``) is a node of its own: ``from mcaframe import __version__``
needs the package body, not the API it serves on demand.  Imports under ``if TYPE_CHECKING:``
are left out (they never run).
"""
from __future__ import annotations

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _modules(root: pathlib.Path) -> dict[str, tuple[pathlib.Path, bool]]:
    mods = {}
    for p in (root / "mcaframe").rglob("*.py"):
        parts = list(p.relative_to(root).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        mods[".".join(parts)] = (p, is_pkg)
    return mods


def _resolve(current: str, is_pkg: bool, level: int, module: str | None) -> str:
    if level == 0:
        return module or ""
    base = current.split(".")
    if not is_pkg:
        base = base[:-1]
    base = base[:len(base) - (level - 1)]
    return ".".join(base + ([module] if module else []))


def _bound_names(tree: ast.Module) -> set[str]:
    """Names a module binds at its top level (what ``from pkg import name`` finds without the
    package's ``__getattr__``)."""
    out = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            out |= {n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)}
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            out |= {(a.asname or a.name).split(".")[0] for a in node.names}
    return out


def import_graph(root: pathlib.Path = ROOT) -> dict[str, set[str]]:
    """module -> the mcaframe modules it imports (a lazy ``__getattr__`` of a package is the
    node ``package:__getattr__``)."""
    mods = _modules(root)
    trees = {m: ast.parse(p.read_text(encoding="utf-8")) for m, (p, _) in mods.items()}
    bound = {m: _bound_names(t) for m, t in trees.items()}
    lazy = {m for m, t in trees.items() if mods[m][1] and "__getattr__" in bound[m]}
    graph: dict[str, set[str]] = {m: set() for m in mods}
    graph.update({f"{m}:__getattr__": set() for m in lazy})

    def target(pkg: str, name: str) -> str | None:
        if f"{pkg}.{name}" in mods:
            return f"{pkg}.{name}"
        if pkg in lazy and name not in bound[pkg]:
            return f"{pkg}:__getattr__"
        return pkg if pkg in mods else None

    for m, tree in trees.items():
        skip, owner = set(), {}
        for node in ast.walk(tree):
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
                skip |= {id(n) for n in ast.walk(node)}
        for node in tree.body:
            if m in lazy and isinstance(node, ast.FunctionDef) and node.name == "__getattr__":
                owner.update({id(n): f"{m}:__getattr__" for n in ast.walk(node)})
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            src = owner.get(id(node), m)
            if isinstance(node, ast.Import):
                graph[src] |= {a.name for a in node.names if a.name in mods}
            elif isinstance(node, ast.ImportFrom):
                pkg = _resolve(m, mods[m][1], node.level, node.module)
                if pkg.split(".")[0] != "mcaframe":
                    continue
                graph[src] |= {t for a in node.names if (t := target(pkg, a.name)) is not None}
    for m in graph:
        graph[m].discard(m)
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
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


def test_no_import_circle():
    found = circles(import_graph())
    assert not found, "import circles: " + "; ".join(" <-> ".join(c) for c in found)


def test_the_walker_sees_a_lazy_circle(tmp_path):
    # a circle closed by an import inside a function is found, one under TYPE_CHECKING is not
    pkg = tmp_path / "mcaframe"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("__version__ = '0'\n")
    (pkg / "a.py").write_text("from . import __version__\ndef f():\n    from . import b\n")
    (pkg / "b.py").write_text("from mcaframe.a import f\n")
    (pkg / "c.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                              "    from .a import f\n")
    (pkg / "d.py").write_text("from .c import x\n")
    assert circles(import_graph(tmp_path)) == [["mcaframe.a", "mcaframe.b"]]


def test_replay_readers_sit_below_recording():
    g = import_graph()
    # the readers import the frame type and the read state below them, never the Recording
    # that dispatches to them, nor the command line
    for reader in ("mcaframe.recorders.mcap_reader", "mcaframe.recorders.rrd_reader"):
        assert "mcaframe.recording" not in g[reader] and "mcaframe.cli" not in g[reader]
        assert "mcaframe.snapshot" in g[reader]
    assert "mcaframe.replay" not in g["mcaframe.cli"]
