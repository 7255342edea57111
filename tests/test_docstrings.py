"""Module docstrings say what and why in 2 to 6 lines (STYLE.md §6); details live with the code."""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "promod"
PACKAGES = ("drivers", "model", "promp", "lapsim", "lines", "vehicle", "sim")
# owned elsewhere for now: the target trajectory's module (issue 10 leaves it), the FMU adapter
NOT_YET = {"model/target_trajectory.py", "vehicle/fmu.py", "vehicle/fmu_example.py"}
MODULES = sorted(
    p for pkg in PACKAGES for p in (SRC / pkg).glob("*.py") if p.relative_to(SRC).as_posix() not in NOT_YET
)


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.relative_to(SRC).as_posix())
def test_module_docstring_is_short(path):
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8")))
    assert doc, "no module docstring"
    lines = doc.strip().splitlines()
    assert 2 <= len(lines) <= 6, f"{len(lines)} lines: say what and why; move the details to the code"
    assert len(lines) == 1 or lines[1] == "", "the first line says what, alone"
