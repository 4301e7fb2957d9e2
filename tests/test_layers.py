"""The package's layers: imports go one way only, there are no import cycles, and no module is left outside a layer.

Every module is parsed (not imported), so function-local imports count as much as top-level
ones. Project imports inside functions are allowed only in ``cli/``, where they keep the start-up
of each command light.
"""

from __future__ import annotations

import ast
from pathlib import Path

import comocavs_sumo

PACKAGE = "comocavs_sumo"
ROOT = Path(comocavs_sumo.__file__).parent
LAYERS = ("base", "geometry", "sim", "control", "envs", "learning", "evaluation", "viz", "cli")
"""Each layer may import only the layers before it in this order (and modules of its own layer)."""


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer_of(module: str) -> int:
    """Index in LAYERS; the package's own ``__init__`` (the version) counts as base."""
    parts = module.split(".")
    if len(parts) == 1:
        return 0
    assert parts[1] in LAYERS, f"{module} is in no layer; put it in one of {LAYERS}"
    return LAYERS.index(parts[1])


def project_imports(path: Path, modules: set[str]) -> list[tuple[str, int, bool]]:
    """(imported module, line, inside a function) of every project import in ``path``, resolved to known modules."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found: list[tuple[str, int, bool]] = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            local = in_function or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
            names: list[str] = []
            if isinstance(child, ast.Import):
                names = [alias.name for alias in child.names]
            elif isinstance(child, ast.ImportFrom) and child.module and child.level == 0:
                # "from pkg import sub" imports the module pkg.sub when there is one, else a name of pkg.
                names = [
                    f"{child.module}.{alias.name}" if f"{child.module}.{alias.name}" in modules else child.module
                    for alias in child.names
                ]
            for name in names:
                if name == PACKAGE or name.startswith(PACKAGE + "."):
                    while name not in modules:  # a name inside a module: the module it comes from
                        name = name.rsplit(".", 1)[0]
                    found.append((name, child.lineno, in_function))
            visit(child, local)

    visit(tree, False)
    return found


def import_graph() -> tuple[dict[str, list[tuple[str, int, bool]]], dict[str, Path]]:
    paths = {module_name(p): p for p in ROOT.rglob("*.py")}
    graph = {name: project_imports(path, set(paths)) for name, path in paths.items()}
    return graph, paths


def test_every_module_is_in_a_layer() -> None:
    graph, _ = import_graph()
    assert len(graph) > 40
    for name in graph:
        layer_of(name)


def test_no_import_goes_up_a_layer() -> None:
    graph, paths = import_graph()
    upward = [
        f"{paths[name].relative_to(ROOT.parent)}:{line} ({LAYERS[layer_of(name)]}) imports {target} "
        f"({LAYERS[layer_of(target)]})"
        for name, edges in graph.items()
        for target, line, _ in edges
        if layer_of(target) > layer_of(name)
    ]
    assert upward == []


def test_no_import_cycles() -> None:
    graph, _ = import_graph()
    edges = {name: sorted({target for target, _, _ in imports if target != name}) for name, imports in graph.items()}
    # A package's __init__ runs before its modules, so "pkg.mod" also depends on "pkg".
    for name in list(edges):
        parent = name.rsplit(".", 1)[0]
        if parent in edges and parent != name:
            edges[name] = sorted({*edges[name], parent})
    cycles: list[list[str]] = []
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in edges[node]:
            if state.get(nxt) == 1:
                cycles.append([*stack[stack.index(nxt) :], nxt])
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for node in sorted(edges):
        if node not in state:
            visit(node)
    assert cycles == []


def test_function_local_project_imports_only_in_the_cli() -> None:
    graph, paths = import_graph()
    local = [
        f"{paths[name].relative_to(ROOT.parent)}:{line} imports {target} inside a function"
        for name, edges in graph.items()
        for target, line, in_function in edges
        if in_function and layer_of(name) != LAYERS.index("cli")
    ]
    assert local == []


def test_the_checks_find_what_they_look_for(tmp_path: Path) -> None:
    """The parser sees top-level, from- and function-local imports (so the tests above can fail)."""
    source = tmp_path / "m.py"
    source.write_text(
        "import comocavs_sumo.sim.cosim\n"
        "from comocavs_sumo.base import units\n"
        "from comocavs_sumo.geometry.track import RingTrack\n"
        "def f():\n    from comocavs_sumo.viz.ring import save_frame\n"
    )
    _, paths = import_graph()
    found = project_imports(source, set(paths))
    assert found == [
        ("comocavs_sumo.sim.cosim", 1, False),
        ("comocavs_sumo.base.units", 2, False),
        ("comocavs_sumo.geometry.track", 3, False),
        ("comocavs_sumo.viz.ring", 5, True),
    ]
    assert layer_of("comocavs_sumo.viz.ring") > layer_of("comocavs_sumo.sim.cosim")
