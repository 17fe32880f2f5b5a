"""The tree stays ruff-clean (lint and format) and its public functions typed, so CI catches a
style regression."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _ruff() -> list[str]:
    exe = shutil.which("ruff", path=str(Path(sys.executable).parent))
    if exe is None:
        pytest.skip("ruff is not installed (pip install -e '.[test]')")
    return [exe]


@pytest.mark.parametrize("args", [["check", "."], ["format", "--check", "."]])
def test_ruff(args):
    run = subprocess.run([*_ruff(), *args], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr


def _untyped_public_functions(path: Path) -> list[str]:
    """Public functions and methods (and __init__) with an unannotated argument or return."""
    found: list[str] = []

    def visit(node: ast.AST, private: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.ClassDef):
                visit(child, private or child.name.startswith("_"))
            elif isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                name = child.name
                if not private and (not name.startswith("_") or name == "__init__"):
                    a = child.args
                    args = [*a.posonlyargs, *a.args, *a.kwonlyargs, a.vararg, a.kwarg]
                    bare = [
                        x.arg
                        for x in args
                        if x is not None and x.annotation is None and x.arg not in ("self", "cls")
                    ]
                    if child.returns is None and name != "__init__":
                        bare.append("return")
                    if bare:
                        found.append(f"{path.relative_to(ROOT)}:{child.lineno} {name}: {bare}")
                # functions nested in a function are not public

    visit(ast.parse(path.read_text()), False)
    return found


def test_public_functions_have_types():
    files = [p for pkg in ("gss", "robot_io", "platform_sim") for p in (ROOT / pkg).rglob("*.py")]
    missing = [line for p in sorted(files) for line in _untyped_public_functions(p)]
    assert not missing, "untyped public functions:\n" + "\n".join(missing)
