"""The error boundary: every error a user can cause is a `PromodError` (input errors also
`ValueError`s), the CLI says its own flags, and JSON artifacts are strict (NaN is null)."""

from __future__ import annotations

import ast
import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from promod._io import dumps_json, json_ready, read_toml, validate_model, write_json
from promod.cli import app
from promod.errors import ConfigError, DataError, PromodError, TrackError

SRC = Path(__file__).resolve().parents[1] / "src" / "promod"
runner = CliRunner()


def _strict(text: str):
    def reject(token):
        raise ValueError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=reject)


# ---- no bare ValueError / RuntimeError in the library ------------------------------------------


def _validator(fn: ast.AST) -> bool:
    """A pydantic validator: pydantic wraps its ValueError into a ValidationError, which every
    loader turns into one PromodError line (promod._io.validate_model)."""
    names = {ast.unparse(d).split("(")[0].split(".")[-1] for d in getattr(fn, "decorator_list", [])}
    return bool(names & {"model_validator", "field_validator", "validator", "root_validator"})


def _bare_raises(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found = []

    def visit(node, in_validator):
        for child in ast.iter_child_nodes(node):
            inside = in_validator or (isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)) and _validator(child))
            if isinstance(child, ast.Raise) and isinstance(child.exc, ast.Call) and not inside:
                name = ast.unparse(child.exc.func)
                if name in ("ValueError", "RuntimeError", "TypeError", "KeyError"):
                    found.append(f"{path.relative_to(SRC)}:{child.lineno}: raise {name}")
            visit(child, inside)

    visit(tree, False)
    return found


def test_library_raises_only_promod_errors():
    bare = [hit for p in sorted(SRC.rglob("*.py")) for hit in _bare_raises(p)]
    assert bare == [], "use the PromodError family (promod.errors):\n" + "\n".join(bare)


@pytest.mark.parametrize(
    "call, error, match",
    [
        (
            lambda: __import__("promod.lapsim.qss", fromlist=["x"]).speed_profile(np.zeros(2), 1.0, None),
            TrackError,
            "curvature",
        ),
        (
            lambda: __import__("promod.drivers.blend", fromlist=["x"]).BlendedDriver(None, None, 2.0),
            ConfigError,
            "share",
        ),
        (
            lambda: __import__("promod.data.importers.units", fromlist=["x"]).to_si("vx", np.ones(2), "furlong"),
            DataError,
            "furlong",
        ),
    ],
)
def test_library_input_errors_are_promod_value_errors(call, error, match):
    with pytest.raises(error, match=match) as info:
        call()
    assert isinstance(info.value, PromodError) and isinstance(info.value, ValueError)


# ---- the CLI names its flags ----------------------------------------------------------------------


def test_cli_names_the_flag_not_the_library_argument(tmp_path):
    out = tmp_path / "ds"
    out.mkdir()
    (out / "x").write_text("x")
    res = runner.invoke(app, ["demos", "generate", "--out", str(out), "--tracks", "halvorsund", "--laps", "1"])
    assert res.exit_code == 2
    assert "--overwrite" in res.stderr and "overwrite=True" not in res.stderr


def test_narrow_circuit_error_does_not_ask_for_a_margin_flag(tmp_path):
    theta = np.linspace(0.0, 2 * np.pi, 200, endpoint=False)
    rows = [f"{100 * math.cos(t):.4f},{100 * math.sin(t):.4f},0.6,0.6" for t in theta]
    csv = tmp_path / "narrow.csv"
    csv.write_text("# x_m,y_m,w_tr_right_m,w_tr_left_m\n" + "\n".join(rows) + "\n")
    res = runner.invoke(app, ["line", str(csv), "--out", str(tmp_path / "line.csv")])
    assert res.exit_code == 2, res.output
    line = res.stderr.strip()
    assert len(line.splitlines()) == 1 and "narrower than twice the margin" in line
    assert "lower the margin" not in line and "wider circuit" in line


# ---- strict JSON -------------------------------------------------------------------------------------


def test_json_ready_turns_every_non_finite_into_null():
    data = {
        "t": float("nan"),
        "v": [np.float32("inf"), -math.inf, 1.5],
        "a": np.array([np.nan, 2.0]),
        "n": np.int64(3),
        "ok": np.bool_(True),
        4: (1, np.float64("nan")),
    }
    assert json_ready(data) == {"t": None, "v": [None, None, 1.5], "a": [None, 2.0], "n": 3, "ok": True, "4": [1, None]}
    assert _strict(dumps_json(data)) == json_ready(data)


def test_the_old_hook_never_saw_floats():
    """Why json.dumps(default=hook) is not enough: the hook is never called for a float."""
    with pytest.raises(ValueError):
        json.dumps({"t": float("nan")}, allow_nan=False, default=lambda o: None)
    assert _strict(dumps_json({"t": float("nan")})) == {"t": None}


def test_write_json_is_strict_and_atomic(tmp_path):
    path = write_json(tmp_path / "evaluation.json", {"halvorsund": {"lap_time_s": float("nan"), "sim": np.nan}})
    assert _strict(path.read_text()) == {"halvorsund": {"lap_time_s": None, "sim": None}}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["evaluation.json"]


def test_dataset_manifest_is_strict(tmp_path):
    import sys

    sys.path.insert(0, str(Path(__file__).parent / "data"))
    try:
        from data_helpers import make_lap
    finally:
        sys.path.pop(0)
    from promod.data import write_dataset

    path = write_dataset(tmp_path / "ds", [make_lap(1)], {"seeds": [], "noise": float("nan")})
    assert _strict((path / "manifest.json").read_text())["noise"] is None


# ---- TOML and pydantic loading -------------------------------------------------------------------------


def test_read_toml_names_the_file(tmp_path):
    bad = tmp_path / "cfg.toml"
    bad.write_text("[policy\n")
    with pytest.raises(ConfigError, match=r"cfg\.toml: invalid TOML"):
        read_toml(bad)
    with pytest.raises(DataError, match=r"nope\.toml: cannot read mapping"):
        read_toml(tmp_path / "nope.toml", what="mapping", error=DataError)


def test_validate_model_is_one_line_naming_the_field():
    from promod.model.policy import PolicyConfig

    with pytest.raises(ConfigError, match=r"^cfg\.toml: burn_in: ") as info:
        validate_model(PolicyConfig, {"burn_in": "many"}, "cfg.toml")
    assert "\n" not in str(info.value)
