"""The package's import graph: no circle between modules, and every arrow points down the layers.

The graph is read from the source (``ast`` over ``parkour_torchrl/**/*.py``), so it holds
every import statement: module-level, function-level and ``if TYPE_CHECKING:`` ones
alike (a circle kept alive by a type hint or a deferred import is still a circle). An
edge ``a -> b`` joins the module that imports to the module imported (``from pkg import
name`` is an edge to ``pkg.name`` when that is a module, else to ``pkg``).

The layers, top to bottom, are :data:`LAYERS` (also listed in ``parkour_torchrl``'s
docstring). A module may import its own subpackage and any subpackage of a lower layer,
never one of its own layer or above.
"""

from __future__ import annotations

import ast
import collections
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "parkour_torchrl"

#: Subpackages (and top-level modules) of ``parkour_torchrl``, top layer first. Why this order:
#: ``configs`` stores the config dataclasses of ``envs`` and ``utils`` for Hydra;
#: ``benchmarks`` and ``deploy`` drive the rest; ``eval`` rolls out ``envs`` with ``modules``'
#: policies and ``objectives`` train them; ``envs`` builds the terrain, the depth camera and the
#: simulator and checks its settings with ``utils``; ``utils`` checks a recipe's camera against
#: the depth pipeline (``sensors``, ``transforms``); the camera casts rays through ``sim`` and
#: crops to ``transforms.depth``'s range; ``layout`` names the tensor keys of ``robots``' Go2.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("configs",),
    ("benchmarks", "deploy"),
    ("eval", "objectives"),
    ("envs", "modules"),
    ("utils",),
    ("sensors",),
    ("terrain", "transforms"),
    ("sim",),
    ("layout",),
    ("robots",),
    ("errors", "_attributes", "_parallel"),
)


def _modules(root: Path) -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (file, whether it is a package's ``__init__``)."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        is_package = parts[-1] == "__init__"
        out[".".join(parts[:-1] if is_package else parts)] = (path, is_package)
    return out


def import_graph(root: Path = ROOT) -> dict[str, set[tuple[str, int]]]:
    """Module -> the set of (module it imports, line), within the package, every import statement counted.

    Examples:
        >>> sorted(target for target, _ in import_graph()["parkour_torchrl.envs.state"])
        ['parkour_torchrl.robots.go2', 'parkour_torchrl.robots.go2_model', 'parkour_torchrl.sim.ops']
    """
    modules = _modules(root)

    def resolve(name: str) -> str | None:  # the longest prefix of ``name`` that is a module of the package
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[tuple[str, int]]] = {}
    for module, (path, is_package) in modules.items():
        package = module if is_package else module.rpartition(".")[0]
        targets: set[tuple[str, int]] = set()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    source = ".".join(base + ([node.module] if node.module else []))
                else:
                    source = node.module or ""
                names = [f"{source}.{alias.name}" if f"{source}.{alias.name}" in modules else source
                         for alias in node.names]
            else:
                continue
            for name in names:
                target = resolve(name) if name.split(".")[0] == root.name else None
                if target is not None and target != module:
                    targets.add((target, node.lineno))
        graph[module] = targets
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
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
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def _part(module: str) -> str:
    """The subpackage (or top-level module) of ``parkour_torchrl`` that ``module`` belongs to."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def layer_violations(graph: dict[str, set[tuple[str, int]]], layers=LAYERS) -> list[str]:
    """``"a:line -> b"`` for every import from a subpackage into one of its own layer or above."""
    rank = {name: k for k, names in enumerate(layers) for name in names}
    bad = []
    for module, targets in sorted(graph.items()):
        for target, line in sorted(targets):
            a, b = _part(module), _part(target)
            if a and b and a != b and rank[a] >= rank[b]:
                bad.append(f"{module}:{line} -> {target}")
    return bad


GRAPH = import_graph()


def test_every_subpackage_has_a_layer():
    placed = {name for names in LAYERS for name in names}
    assert sorted({_part(m) for m in GRAPH} - {""} - placed) == []
    assert sorted(placed - {_part(m) for m in GRAPH}) == []


def test_the_import_graph_has_no_circle():
    assert _cycles({module: {target for target, _ in targets} for module, targets in GRAPH.items()}) == []


def test_every_import_points_down_the_layers():
    assert layer_violations(GRAPH) == []


def test_the_checks_catch_a_circle_and_an_upward_arrow(tmp_path):
    package = tmp_path / "parkour_torchrl"
    (package / "sim").mkdir(parents=True)
    (package / "envs").mkdir()
    for init in ("__init__.py", "sim/__init__.py", "envs/__init__.py"):
        (package / init).write_text("")
    (package / "sim" / "ops.py").write_text("def f():\n    from parkour_torchrl.envs.state import g\n")
    (package / "envs" / "state.py").write_text("from ..sim.ops import f\n")
    graph = import_graph(package)
    assert graph["parkour_torchrl.envs.state"] == {("parkour_torchrl.sim.ops", 1)}  # a relative import
    assert _cycles({m: {t for t, _ in ts} for m, ts in graph.items()}) == [
        ["parkour_torchrl.envs.state", "parkour_torchrl.sim.ops"]]
    assert layer_violations(graph, (("envs",), ("sim",))) == [
        "parkour_torchrl.sim.ops:2 -> parkour_torchrl.envs.state"]


def test_the_package_docstring_lists_the_layers():
    import parkour_torchrl

    doc = " ".join(parkour_torchrl.__doc__.split())
    for names in LAYERS:
        assert " / ".join(f"``{name}``" for name in names) in doc, names


@pytest.mark.parametrize("module", ["parkour_torchrl.sensors.depth_camera", "parkour_torchrl.sim.backends.base"])
def test_the_simulator_layer_and_the_camera_import_no_env(module):
    assert {t for t, _ in GRAPH[module] if _part(t) == "envs"} == set()
