"""The module import graph of face_filter: face_filter.core has no import cycle.

Edges are read with ``ast`` from every ``import`` and ``from … import`` statement, also those
inside functions (a deferred import still ties the modules together), except under
``if TYPE_CHECKING:``. ``from package import name`` is an edge to ``package.name`` when that is a
module, else to ``package``. Importing a submodule also runs its parent package's ``__init__``;
that implicit edge is not counted (every package would otherwise be a cycle with its modules).
"""

from __future__ import annotations

import ast
import functools
from collections.abc import Iterator
from pathlib import Path

import pytest

import face_filter

ROOT = Path(face_filter.__file__).parent


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports_outside_type_checking(tree: ast.AST) -> Iterator[ast.Import | ast.ImportFrom]:
    """Every import statement of ``tree`` except those in the body of an ``if TYPE_CHECKING:``."""
    pending = [tree]
    while pending:
        node = pending.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            pending.extend(node.orelse)
        else:
            pending.extend(ast.iter_child_nodes(node))


@functools.cache
def import_graph() -> dict[str, set[str]]:
    """{module: the face_filter modules it imports}."""
    files = {module_name(p): p for p in ROOT.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        is_package = path.name == "__init__.py"
        targets: set[str] = set()
        for node in _imports_outside_type_checking(tree):
            if isinstance(node, ast.Import):
                targets.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = name.split(".")
                    anchor = anchor if is_package else anchor[:-1]
                    anchor = anchor[: len(anchor) - (node.level - 1)]
                    base = ".".join(anchor + ([base] if base else []))
                for alias in node.names:
                    full = f"{base}.{alias.name}"
                    targets.add(full if full in files else base)
        graph[name] = {t for t in targets if t in files and t != name}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as [a, b, …, a], or None (depth-first search with colours)."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt) :] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def subgraph(graph: dict[str, set[str]], prefix: str) -> dict[str, set[str]]:
    inside = lambda m: m == prefix or m.startswith(prefix + ".")  # noqa: E731
    return {m: {t for t in ts if inside(t)} for m, ts in graph.items() if inside(m)}


def test_the_checker_reads_the_known_edges_and_finds_a_planted_cycle():
    graph = import_graph()
    assert "face_filter.core.filters.base" in graph["face_filter.core.filters.kalman"]
    assert "face_filter.core.filters.reference" in graph["face_filter.core.filters"]  # deferred
    assert "face_filter.core.filters.models" in graph["face_filter.core.filters.base"]
    planted = {
        **graph,
        "face_filter.core.filters.models": graph["face_filter.core.filters.models"]
        | {"face_filter.core.filters.base"},
    }
    cycle = find_cycle(subgraph(planted, "face_filter.core"))
    assert cycle is not None and cycle[0] == cycle[-1]
    assert {"face_filter.core.filters.models", "face_filter.core.filters.base"} <= set(cycle)


def test_face_filter_core_has_no_import_cycle():
    assert find_cycle(subgraph(import_graph(), "face_filter.core")) is None


def test_face_filter_has_no_import_cycle():
    assert find_cycle(import_graph()) is None


def test_io_imports_nothing_from_the_rest_of_the_package():
    graph = import_graph()
    io_modules = [name for name in graph if name.startswith("face_filter.io")]
    assert io_modules
    outside = {
        (module, target)
        for module in io_modules
        for target in graph[module]
        if target.startswith("face_filter") and not target.startswith("face_filter.io")
    }
    assert outside == set()


@pytest.mark.parametrize(
    "layer, forbidden",
    [
        (
            "face_filter.core",
            ("data", "io", "pipeline", "nodes", "tools", "research", "cli", "cli_args"),
        ),
        ("face_filter.pipeline", ("nodes", "tools", "research", "cli", "cli_args")),
        ("face_filter.tools", ("nodes.filter_node", "nodes.head_pose_node", "research.paper")),
        # The dispatcher is the top: a command's own module (add_parser, run) never imports it.
        ("face_filter.tools", ("cli",)),
        ("face_filter.research", ("cli",)),
        ("face_filter.detector", ("cli",)),
        ("face_filter.data", ("cli",)),
        ("face_filter.cli_args", ("cli",)),
    ],
)
def test_imports_point_down(layer, forbidden):
    """No module of ``layer`` imports a module named in ``forbidden`` (the module itself or one
    inside it: ``cli`` is face_filter.cli, not face_filter.cli_args)."""
    graph = import_graph()
    names = tuple(f"face_filter.{name}" for name in forbidden)
    upward = {
        (module, target)
        for module, targets in graph.items()
        if module == layer or module.startswith(layer + ".")
        for target in targets
        if any(target == name or target.startswith(name + ".") for name in names)
    }
    assert upward == set()


def test_the_layer_check_sees_the_dispatcher_and_the_commands():
    """The edges the layer rows rest on exist: cli imports every command module, and those
    import the shared argparse helpers (a renamed module would make the rows above vacuous)."""
    graph = import_graph()
    commands = {
        "face_filter.data.command",
        "face_filter.research.command",
        "face_filter.tools.demo",
        "face_filter.tools.analyze_command",
        "face_filter.tools.replay_command",
        "face_filter.tools.bag_info",
        "face_filter.tools.annotate_command",
        "face_filter.detector.command",
    }
    assert commands <= graph["face_filter.cli"]
    assert all(
        "face_filter.cli_args" in graph[m] for m in commands - {"face_filter.detector.command"}
    )


def test_only_the_entry_points_import_the_detector():
    """docs/ARCHITECTURE.md: detector/ is a front end that only the face-filter command, the
    live landmark_detector_node (with its detector_params and detector_support) and annotate
    VIDEO (which runs detect's code, through tools.annotate_input alone) import."""
    graph = import_graph()
    importers = {
        module
        for module, targets in graph.items()
        if not module.startswith("face_filter.detector")
        and any(t.startswith("face_filter.detector") for t in targets)
    }
    assert "face_filter.nodes.landmark_detector_node" in importers
    assert any(m.startswith("face_filter.cli") for m in importers)
    entry_points = {m for m in importers if m.startswith("face_filter.cli")}
    node = {  # the node and the two modules it is split into
        "face_filter.nodes.landmark_detector_node",
        "face_filter.nodes.detector_params",
        "face_filter.nodes.detector_support",
    }
    assert importers - entry_points == node | {"face_filter.tools.annotate_input"}
