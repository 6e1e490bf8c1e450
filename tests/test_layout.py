"""The house rules of the package's layout, read from the source with ``ast`` (every
import counts, the ones inside functions too): the library (``jaco_env``, ``policies``)
never imports ``benchmarks``, no import cycle among the modules of ``jaco_env``,
``policies`` and ``benchmarks``, and no module outside ``tests/`` over 500 lines."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("jaco_env", "policies", "benchmarks")
LIBRARY = ("jaco_env", "policies")
MAX_LINES = 500
#: Modules allowed over the limit (none: every split is done); exact, so an entry must
#: go once its module is under the limit.
OVERSIZE_ALLOWED: set[str] = set()


def _modules() -> dict[str, Path]:
    """Dotted module name -> file of every module of the three packages."""
    found = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Modules of the three packages ``name`` imports anywhere in its file; ``from pkg
    import sub`` with a submodule ``sub`` counts as importing ``pkg.sub``."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    targets: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            subs = {f"{stem}.{alias.name}" for alias in node.names}
            targets.update(subs & modules.keys())
            if subs - modules.keys():
                targets.add(stem)
    resolved = set()
    for target in targets:
        # ``import a.b`` (or ``from a.b import name``) with no module ``a.b``: ``a``.
        while target and target not in modules:
            target = target.rpartition(".")[0]
        if target and target != name:
            resolved.add(target)
    return resolved


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_graph_sees_function_level_and_relative_imports(tmp_path):
    pkg = tmp_path / "policies"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "a.py").write_text("def f():\n    from ..sub import b\n    from . import c\n")
    (pkg / "sub" / "b.py").write_text("import policies.sub.a\n")
    (pkg / "sub" / "c.py").write_text("")
    modules = {
        "policies": pkg / "__init__.py",
        "policies.sub": pkg / "sub" / "__init__.py",
        "policies.sub.a": pkg / "sub" / "a.py",
        "policies.sub.b": pkg / "sub" / "b.py",
        "policies.sub.c": pkg / "sub" / "c.py",
    }
    graph = {n: _imports(n, p, modules) for n, p in modules.items()}
    assert graph["policies.sub.a"] == {"policies.sub.b", "policies.sub.c"}
    assert _cycles(graph) == [["policies.sub.a", "policies.sub.b"]]


def _top_level_names(name: str, modules: dict[str, Path]) -> set[str]:
    """Names module ``name`` binds at its top level (definitions, assignments, imports,
    and through ``from m import *`` the names of ``m``)."""
    path = modules[name]
    names = set()
    for node in ast.parse(path.read_text(), str(path)).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.ImportFrom) and node.names[0].name == "*":
            if node.module in modules and node.module != name:
                names |= _top_level_names(node.module, modules)
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names.update((a.asname or a.name).split(".")[0] for a in node.names)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names.update(t.id for t in targets if isinstance(t, ast.Name))
    return names


def test_every_import_names_a_module_of_the_tree():
    """An import of a moved module fails here even where an installed copy of the
    package (an editable install of another checkout) would still answer it."""
    modules = _modules()
    files = [*modules.values(), *sorted((ROOT / "tests").glob("*.py"))]
    bad = []
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                bad += [
                    (path.name, a.name)
                    for a in node.names
                    if a.name.split(".")[0] in PACKAGES and a.name not in modules
                ]
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                if node.module.split(".")[0] not in PACKAGES:
                    continue
                if node.module not in modules:
                    bad.append((path.name, node.module))
                elif modules[node.module].name == "__init__.py":
                    known = _top_level_names(node.module, modules)
                    bad += [
                        (path.name, f"{node.module}.{a.name}")
                        for a in node.names
                        if f"{node.module}.{a.name}" not in modules and a.name not in known
                    ]
    assert bad == []


def test_library_does_not_import_benchmarks():
    graph = _graph()
    bad = {
        name: sorted(t for t in targets if t.split(".")[0] == "benchmarks")
        for name, targets in graph.items()
        if name.split(".")[0] in LIBRARY
    }
    assert not {k: v for k, v in bad.items() if v}


def test_jaco_env_does_not_import_policies():
    graph = _graph()
    bad = {
        name: sorted(t for t in targets if t.split(".")[0] != "jaco_env")
        for name, targets in graph.items()
        if name.split(".")[0] == "jaco_env"
    }
    assert not {k: v for k, v in bad.items() if v}


def test_no_import_cycle():
    assert _cycles(_graph()) == []


def _part(module: str) -> str:
    """The part of the package a module belongs to: ``policies.nmpc`` for
    ``policies.nmpc.expert``, ``policies.blending`` for itself."""
    return ".".join(module.split(".")[:2])


def test_no_import_cycle_among_the_parts_of_policies():
    """The sub-packages and top-level modules of ``policies`` are layered too (core
    below nmpc below assist below learning below teleop), not only the modules."""
    parts: dict[str, set[str]] = {}
    for name, targets in _graph().items():
        if name.split(".")[0] == "policies" and name != "policies":
            edges = parts.setdefault(_part(name), set())
            edges.update(_part(t) for t in targets if t.split(".")[0] == "policies")
    for part, edges in parts.items():
        edges.discard(part)
        edges.discard("policies")
    assert _cycles(parts) == []
    assert parts["policies.core"] == set()  # the base every part may build on


def test_no_module_over_500_lines():
    sizes = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            sizes[path.relative_to(ROOT).as_posix()] = len(path.read_text().splitlines())
    over = {p for p, n in sizes.items() if n > MAX_LINES}
    assert over - OVERSIZE_ALLOWED == set(), {p: sizes[p] for p in over - OVERSIZE_ALLOWED}
    stale = {p: sizes.get(p) for p in OVERSIZE_ALLOWED if p not in over}
    assert not stale, f"under {MAX_LINES} lines now (or gone), drop from OVERSIZE_ALLOWED"
