"""The shape of the package: short functions and an import graph without cycles."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[2] / "robochlam_nodes" / "robochlam_nodes"
MAX_FUNCTION_LINES = 120


def _modules() -> dict[str, ast.Module]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = ast.parse(path.read_text(), filename=str(path))
    return out


def _imports(tree: ast.Module, known: set[str], *, type_level: bool = False) -> set[str]:
    """Project modules a module imports, at any depth; under ``if TYPE_CHECKING`` only when
    ``type_level`` (the imports a type checker follows)."""
    skipped = set() if type_level else {
        id(sub)
        for node in ast.walk(tree)
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)
        for sub in ast.walk(node)
    }
    found = set()
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
    return {name for name in found if name in known}


def test_no_function_is_longer_than_120_lines():
    long = [
        f"{module}.{node.name}: {node.end_lineno - node.lineno + 1} lines"
        for module, tree in _modules().items()
        for node in ast.walk(tree)
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
        and node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES
    ]
    assert not long, long


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    # A package importing its own submodules is not a cycle; a submodule importing its package
    # back (through the package's __init__) is, when the package imports it.
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(name: str) -> None:
        state[name] = 1
        stack.append(name)
        for dep in sorted(graph[name]):
            if state.get(dep) == 1:
                cycles.append([*stack[stack.index(dep):], dep])
            elif dep not in state:
                visit(dep)
        stack.pop()
        state[name] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name)
    return cycles


def test_the_import_graph_has_no_cycle():
    modules = _modules()
    graph = {name: _imports(tree, set(modules)) - {name} for name, tree in modules.items()}
    cycles = _cycles(graph)
    assert not cycles, [" -> ".join(c) for c in cycles]


def test_the_rig_backends_import_no_cycle_even_for_types():
    """A generic protocol and its backends share records from a leaf, never each other."""
    modules = {name: tree for name, tree in _modules().items()
               if name.startswith(("robochlam_nodes.rig.", "robochlam_nodes.devices"))}
    graph = {name: _imports(tree, set(modules), type_level=True) - {name}
             for name, tree in modules.items()}
    cycles = _cycles(graph)
    assert not cycles, [" -> ".join(c) for c in cycles]
