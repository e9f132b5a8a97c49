"""The layering docs/architecture.md promises, read from the source: the library never
imports the app, nothing but the app's CLI takes the whole app object, and the packages'
modules import each other without circles (imports only for type checking excepted)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("robograsp", "teleop_app")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST, package: str) -> list[tuple[str, tuple[str, ...], bool]]:
    """(module, names, at run time) of every absolute or relative import in the tree."""
    found: list[tuple[str, tuple[str, ...], bool]] = []

    def visit(node: ast.AST, runtime: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                for sub in child.body:
                    visit_stmt(sub, False)
                for sub in child.orelse:
                    visit_stmt(sub, runtime)
            else:
                visit_stmt(child, runtime)

    def visit_stmt(node: ast.AST, runtime: bool) -> None:
        if isinstance(node, ast.Import):
            found.extend((a.name, (), runtime) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = package.split(".")
                base = ".".join(pkg[: len(pkg) - node.level + 1] + ([base] if base else []))
            found.append((base, tuple(a.name for a in node.names), runtime))
        visit(node, runtime)

    visit(tree, True)
    return found


def _graph() -> dict[str, list[tuple[str, tuple[str, ...], bool]]]:
    graph = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            name = _module_name(path)
            pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
            graph[name] = _imports(ast.parse(path.read_text(), str(path)), pkg)
    return graph


def test_the_library_never_imports_the_app() -> None:
    bad = [(m, target) for m, imports in _graph().items() if m.startswith("robograsp")
           for target, _, _ in imports if target.split(".")[0] == "teleop_app"]
    assert not bad, f"robograsp/ imports teleop_app/: {bad}"


def test_only_the_cli_takes_the_whole_app() -> None:
    bad = [m for m, imports in _graph().items()
           if m not in ("teleop_app.app", "teleop_app.cli")
           for target, names, _ in imports
           if target == "teleop_app.app" or (target == "teleop_app" and "app" in names)]
    assert not bad, (f"{sorted(set(bad))} import teleop_app.app: give them the narrow parts "
                     f"they use (e.g. DashboardParts, RecordingSession), not the app")


def test_no_import_circles() -> None:
    graph = _graph()
    modules = set(graph)
    edges: dict[str, set[str]] = {m: set() for m in modules}
    for m, imports in graph.items():
        for target, names, runtime in imports:
            if not runtime:
                continue
            # `from pkg import sub` imports the submodule when there is one.
            hits = {f"{target}.{n}" for n in names} & modules or {target} & modules
            edges[m] |= {h for h in hits if h != m and not m.startswith(h + ".")}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []
    counter = [0]

    def strong(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                strong(w)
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
                cycles.append(sorted(component))

    for v in sorted(modules):
        if v not in index:
            strong(v)
    assert not cycles, f"modules that import each other in a circle: {cycles}"
