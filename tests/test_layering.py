"""The packages form layers: no import cycle between them, and the light modules stay light.

A unit is a top-level package (robot_io, platform_sim), a subpackage of gss (gss.control, …) or
a single module at gss's top (gss.catalog, gss.schema, …). Every import counts, also one made
inside a function: a deferred import is still a dependency (docs/design.md#layout).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("gss", "robot_io", "platform_sim")


def _modules() -> dict[str, Path]:
    out = {}
    for top in PACKAGES:
        for path in (ROOT / top).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def _unit(module: str) -> str:
    parts = module.split(".")
    if parts[0] != "gss" or len(parts) == 1:
        return parts[0]
    return f"gss.{parts[1]}"


def _imports(path: Path, modules: dict[str, Path]) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        found.update(n for n in names if n in modules)
    return found


def unit_graph() -> dict[str, dict[str, set[str]]]:
    """unit → {unit it imports: the module-level edges "a -> b" behind it}."""
    modules = _modules()
    graph: dict[str, dict[str, set[str]]] = defaultdict(lambda: defaultdict(set))
    for name, path in modules.items():
        for target in _imports(path, modules):
            a, b = _unit(name), _unit(target)
            if a != b and not (a == "gss" or b == "gss"):  # gss/__init__ holds no code
                graph[a][b].add(f"{name} -> {target}")
    return graph


def _cycle(graph: dict[str, dict[str, set[str]]]) -> list[str] | None:
    """One cycle of units, or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(u: str) -> list[str] | None:
        state[u] = 1
        stack.append(u)
        for v in sorted(graph.get(u, {})):
            if state.get(v) == 1:
                return stack[stack.index(v) :] + [v]
            if v not in state and (found := visit(v)):
                return found
        stack.pop()
        state[u] = 2
        return None

    for u in sorted(graph):
        if u not in state and (found := visit(u)):
            return found
    return None


def test_no_import_cycle_between_packages():
    graph = unit_graph()
    cycle = _cycle(graph)
    if cycle:
        edges = [sorted(graph[a][b])[0] for a, b in zip(cycle, cycle[1:], strict=False)]
        pytest.fail("import cycle " + " -> ".join(cycle) + ": " + "; ".join(edges))


def test_the_cycle_finder_finds_a_cycle():
    graph = {"a": {"b": {"a.x -> b.y"}}, "b": {"c": {"b.y -> c"}}, "c": {"a": {"c -> a"}}}
    assert _cycle(graph) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b": set()}, "b": {}}) is None


def test_the_low_layers_do_not_reach_up():
    graph = unit_graph()
    assert not {u for u in graph["robot_io"] if u != "robot_io"}, graph["robot_io"]
    assert set(graph["platform_sim"]) <= {"robot_io"}, graph["platform_sim"]
    for leaf in ("gss.catalog", "gss.timeline"):
        assert set(graph[leaf]) <= {"robot_io"}, graph[leaf]


@pytest.mark.parametrize(
    ("module", "heavy"),
    [
        ("gss.catalog", ("pinocchio", "pybullet", "zenoh", "rerun")),
        ("gss.run_config", ("pinocchio", "pybullet", "zenoh", "rerun")),
        ("gss.nodes.platform_node", ("pinocchio", "pybullet")),
        ("gss.nodes.recorder_node", ("pinocchio", "pybullet")),
        ("gss.nodes.stabilizer_node", ("pybullet",)),
        ("gss.cli", ("pinocchio", "pybullet", "zenoh", "rerun")),
    ],
)
def test_light_modules_load_no_heavy_library(module, heavy):
    """The configuration, the CLI's start-up and the nodes that neither simulate nor control
    load neither the physics nor the kinematics (nor the transport, for the first three); the
    stabilizer node loads the kinematics but not the physics."""
    code = f"import sys, {module}; print(' '.join(m for m in {heavy!r} if m in sys.modules))"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True
    )
    assert out.stdout.strip() == "", f"{module} loads {out.stdout.strip()}"
