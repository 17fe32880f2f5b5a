"""The low packages stay layered: robot_io imports neither platform_sim nor gss.

platform_sim may use robot_io (frames, the robot's parameters); the other way round the callers
pass platform data in (docs/frames.md).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROBOT_IO = Path(__file__).resolve().parents[1] / "robot_io"
FORBIDDEN = ("platform_sim", "gss")


def _imported(tree: ast.AST) -> list[tuple[int, str]]:
    """(line, module) of every import statement, nested ones (inside functions) included."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module))
    return found


@pytest.mark.parametrize("path", sorted(ROBOT_IO.rglob("*.py")), ids=lambda p: p.name)
def test_robot_io_does_not_import_higher_packages(path):
    bad = [
        f"{path.name}:{line} imports {module}"
        for line, module in _imported(ast.parse(path.read_text()))
        if module.split(".")[0] in FORBIDDEN
    ]
    assert not bad, "\n".join(bad)
