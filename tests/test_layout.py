"""The solver's code stays readable: short functions, a purpose line per module, examples
that run."""

import ast
import doctest
import importlib
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "fibrewrap"
MAX_LINES = 80  # docs/solver.md: no function in solve/ or contact/ over 80 lines
STAGES = ("solve", "contact")


def _modules():
    return sorted(p for stage in STAGES for p in (SRC / stage).glob("*.py"))


@pytest.mark.parametrize("path", _modules(), ids=lambda p: f"{p.parent.name}/{p.name}")
def test_module_opens_with_its_purpose_and_has_no_long_function(path):
    tree = ast.parse(path.read_text())
    doc = ast.get_docstring(tree)
    assert doc and doc.splitlines()[0].strip(), f"{path}: no one-line docstring"
    long = [
        f"{n.name} ({n.end_lineno - n.lineno + 1} lines)"
        for n in ast.walk(tree)
        if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)
        and n.end_lineno - n.lineno + 1 > MAX_LINES
    ]
    assert not long, f"{path}: over {MAX_LINES} lines: {', '.join(long)}"


@pytest.mark.parametrize("name", ["fibrewrap.solve.equilibrium"])
def test_docstring_examples_run(name):
    result = doctest.testmod(importlib.import_module(name))
    assert result.attempted > 0 and result.failed == 0
