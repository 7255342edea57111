"""Imports flow one way (STYLE.md §1): no package imports a later layer or another's _private."""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "promod"
# rank of each package; a module may import packages of its own rank or lower
LAYERS = {
    "errors": 0,
    "_types": 0,
    "_io": 0,
    "track": 1,
    "vehicle": 1,
    "lines": 2,
    "lapsim": 2,
    "data": 3,
    "promp": 4,
    "model": 5,
    "sim": 6,
    "drivers": 7,
    "generalize": 8,
    "adapt": 8,
    "evaluate": 9,
    "gym": 9,
    "workflows": 10,
    "sweep": 10,
    "cli": 11,
}


def _package(module: str) -> str:
    return module.split(".")[1] if module.count(".") else "__init__"


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append(node.module)
            base = SRC.joinpath(*node.module.split(".")[1:])
            found += [
                f"{node.module}.{a.name}"
                for a in node.names
                if (base / a.name).is_dir() or (base / f"{a.name}.py").is_file()
            ]
    return [m for m in found if m.startswith("promod.")]


MODULES = sorted(p for p in SRC.rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(SRC)))
def test_imports_flow_one_way(path):
    rel = path.relative_to(SRC)
    own = rel.parts[0].removesuffix(".py")
    if own == "__init__":
        return
    assert own in LAYERS, f"{rel}: package '{own}' has no layer in tests/test_layers.py"
    for target in _imports(path):
        pkg = _package(target)
        if pkg == own or pkg == "__init__":
            continue
        assert pkg in LAYERS, f"{rel} imports unknown package {target}"
        assert LAYERS[pkg] <= LAYERS[own], f"{rel} imports upward: {target}"
        private = [p for p in target.split(".")[2:] if p.startswith("_")]
        assert not private, f"{rel} imports another package's private module: {target}"
