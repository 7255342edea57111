"""Module docstrings say what and why in 2 to 6 lines (STYLE.md §6); details live with the code."""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "promod"
# model/bundles/ holds shipped artifacts' code, not promod's own modules
SKIP = ("model/bundles/",)
NOT_YET: set[str] = set()
# a package's one-line summary: an `__init__.py` (or `_types.py`, shared aliases) may say only what
ONE_LINE_OK = ("__init__.py", "_types.py")
MODULES = sorted(
    p
    for p in SRC.rglob("*.py")
    if not p.relative_to(SRC).as_posix().startswith(SKIP) and p.relative_to(SRC).as_posix() not in NOT_YET
)


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.relative_to(SRC).as_posix())
def test_module_docstring_is_short(path):
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8")))
    assert doc, "no module docstring"
    lines = doc.strip().splitlines()
    least = 1 if path.name in ONE_LINE_OK else 2
    assert least <= len(lines) <= 6, f"{len(lines)} lines: say what and why; move the details to the code"
    assert len(lines) == 1 or lines[1] == "", "the first line says what, alone"
