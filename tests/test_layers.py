"""The packages stand in layers (issue 27): ``tabletop`` (height map, sweep, depth fusion, WorldError) is
the ground floor, ``planners`` and ``hardware`` stand on it side by side, ``sandsim`` on all three. No
package imports one above it or beside it, and no modules import each other in a loop.

The imports are read from the source with :mod:`ast`, every one of them: at module level, inside
functions (the lazy imports of vendor SDKs and backends), under ``if TYPE_CHECKING``, and
``importlib.import_module`` / ``__import__`` with a literal name.
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Each package of the project and the packages it may import besides itself, from the ground up.
LAYERS = {
    "tabletop": set(),
    "planners": {"tabletop"},
    "hardware": {"tabletop"},
    "sandsim": {"tabletop", "planners", "hardware"},
}


def module_names(root: Path = ROOT) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` file of the packages in :data:`LAYERS`."""
    out = {}
    for package in LAYERS:
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def _imported(tree: ast.AST, module: str, is_package: bool):
    """``(dotted name, line)`` of everything ``tree`` imports; ``from a import b`` gives ``a.b`` (the
    submodule ``b``, or the name ``b`` of ``a``, which :func:`import_graph` resolves to ``a``)."""
    here = module.split(".") if is_package else module.split(".")[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            base = ".".join(here[: len(here) - node.level + 1] + ([node.module] if node.module else [])) \
                if node.level else node.module
            for alias in node.names:
                yield (base if alias.name == "*" else f"{base}.{alias.name}"), node.lineno
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            f = node.func
            if (isinstance(f, ast.Name) and f.id == "__import__") or (
                    isinstance(f, ast.Attribute) and f.attr == "import_module"
                    and isinstance(f.value, ast.Name) and f.value.id == "importlib"):
                yield node.args[0].value, node.lineno


def import_graph(root: Path = ROOT) -> dict[str, dict[str, int]]:
    """Module -> {project module it imports: first line}; a name is resolved to the longest project
    module it starts with (``planners.heightmap.Sweep`` -> ``planners.heightmap``)."""
    modules = module_names(root)
    graph = {}
    for module, path in modules.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        edges = {}
        for name, line in _imported(tree, module, path.name == "__init__.py"):
            parts = name.split(".")
            target = next((".".join(parts[:k]) for k in range(len(parts), 0, -1) if ".".join(parts[:k]) in modules), None)
            if target is not None and target != module:
                edges.setdefault(target, line)
        graph[module] = edges
    return graph


def cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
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
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def layer_violations(root: Path = ROOT) -> list[str]:
    """``file:line imports module`` for every import of a package that :data:`LAYERS` does not allow."""
    modules = module_names(root)
    out = []
    for module, edges in import_graph(root).items():
        package = module.split(".")[0]
        for target, line in edges.items():
            other = target.split(".")[0]
            if other != package and other not in LAYERS[package]:
                out.append(f"{modules[module].relative_to(root)}:{line} imports {target}")
    return sorted(out)


def test_the_packages_are_found():
    modules = module_names()
    for package in LAYERS:
        assert package in modules, f"{package}/__init__.py is missing"
    assert {"tabletop.heightmap", "tabletop.sensing", "tabletop.errors", "hardware.errors", "sandsim.world"} <= set(modules)


def test_no_package_imports_one_above_or_beside_it():
    assert layer_violations() == []


def _arrows(sources: set[str], targets: set[str]) -> list[str]:
    """``module -> module`` for each import from a package in ``sources`` of one in ``targets``."""
    return sorted(f"{m} -> {t}" for m, edges in import_graph().items() for t in edges
                  if m.split(".")[0] in sources and t.split(".")[0] in targets)


def test_hardware_planners_and_tabletop_never_import_sandsim():
    assert _arrows({"hardware", "planners", "tabletop"}, {"sandsim"}) == []


def test_tabletop_imports_no_other_package():
    assert _arrows({"tabletop"}, set(LAYERS) - {"tabletop"}) == []


def test_no_import_cycle_between_modules():
    assert cycles(import_graph()) == []


def test_no_import_cycle_between_packages():
    packages = {p: {} for p in LAYERS}
    for module, edges in import_graph().items():
        for target in edges:
            packages[module.split(".")[0]].setdefault(target.split(".")[0], 1)
    for p, edges in packages.items():
        edges.pop(p, None)
    assert cycles(packages) == []


def test_cycles_finds_a_loop():
    assert cycles({"a": {"b": 1}, "b": {"c": 1}, "c": {"a": 1}, "d": {"a": 1}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b": 1}, "b": {}}) == []


def test_lazy_and_relative_imports_are_read():
    tree = ast.parse("def f():\n    from .x import y\n    import sandsim.world\n    importlib.import_module('hardware.ik')\n")
    names = {n for n, _ in _imported(tree, "planners.base", is_package=False)}
    assert names == {"planners.x.y", "sandsim.world", "hardware.ik"}


def test_every_package_is_installed():
    include = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]["include"]
    assert {f"{p}*" for p in LAYERS} <= set(include)


def test_old_paths_name_the_same_objects():
    import hardware.errors
    import planners
    import planners.heightmap
    import tabletop.sensing
    import sandsim.world
    import tabletop

    assert sandsim.world.WorldError is tabletop.WorldError
    assert issubclass(hardware.errors.HardwareError, tabletop.WorldError)
    for name in tabletop.sensing.__all__:
        assert getattr(tabletop.sensing, name) is getattr(tabletop, name)
    for name in planners.heightmap.__all__:
        assert getattr(planners.heightmap, name) is getattr(tabletop, name)
    assert planners.HeightMap is tabletop.HeightMap and planners.Sweep is tabletop.Sweep


#: sandsim's own rooms, from the ground up (issue 27: the tree shows the architecture), each with the
#: rooms it may import besides itself; ``sandsim`` is the top: the commands (``python -m sandsim``,
#: sandsim.validate, sandsim.report, sandsim.dataset) and sandsim.envs, which may import every room
SANDSIM_ROOMS = {
    "sandsim.tasks": set(),
    "sandsim.world": {"sandsim.tasks"},
    "sandsim.experiment": {"sandsim.tasks", "sandsim.world"},
}


def _room(module: str) -> str:
    return next((r for r in SANDSIM_ROOMS if module == r or module.startswith(r + ".")), "sandsim")


def test_sandsims_rooms_point_one_way():
    wrong = sorted(f"{m} -> {t}" for m, edges in import_graph().items() if m.split(".")[0] == "sandsim"
                   for t in edges if t.split(".")[0] == "sandsim" and _room(m) != "sandsim"
                   and _room(t) != _room(m) and _room(t) not in SANDSIM_ROOMS[_room(m)])
    assert wrong == []


def test_sandsims_top_holds_only_the_commands_and_the_environment():
    top = {m for m in module_names() if m.split(".")[0] == "sandsim" and _room(m) == "sandsim"}
    assert top == {"sandsim", "sandsim.__main__", "sandsim.envs", "sandsim.validate", "sandsim.report",
                   "sandsim.dataset"}
