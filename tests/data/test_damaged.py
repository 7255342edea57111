"""A damaged dataset (a truncated, foreign or deleted part, a broken manifest) is one `DataError`
line naming the file, in the library and in every command that reads datasets (exit code 2)."""

import json

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from data_helpers import make_lap
from typer.testing import CliRunner

from promod.cli import app
from promod.data import Dataset, dataset_info, write_dataset
from promod.errors import DataError

runner = CliRunner()


def _truncate(part):
    data = part.read_bytes()
    part.write_bytes(data[: len(data) // 2])


def _foreign(part):
    part.write_text("lap,t\n1,0.0\n", encoding="utf-8")


def _other_table(part):
    pq.write_table(pa.table({"a": [1, 2]}), part)


def _delete(part):
    part.unlink()


def _manifest(key, value):
    def damage(part):
        root = part.parents[2]
        doc = json.loads((root / "manifest.json").read_text())
        doc[key] = value
        (root / "manifest.json").write_text(json.dumps(doc))

    return damage


DAMAGE = {
    "truncated part": (_truncate, r"part-0\.parquet: not a readable Parquet part"),
    "foreign part": (_foreign, r"part-0\.parquet: not a readable Parquet part"),
    "other table": (_other_table, r"part-0\.parquet: not a promod dataset part"),
    "deleted part": (_delete, r"driver=bob/track=circle: missing"),
    "drivers null": (_manifest("drivers", None), r"manifest\.json: 'drivers' must be a list"),
    "tracks str": (_manifest("tracks", "circle"), r"manifest\.json: 'tracks' must be a list"),
}


@pytest.fixture(params=list(DAMAGE))
def damaged(request, tmp_path):
    path = write_dataset(tmp_path / "ds", [make_lap(1), make_lap(2), make_lap(1, driver="bob")], {"seeds": []})
    damage, match = DAMAGE[request.param]
    damage(path / "driver=bob" / "track=circle" / "part-0.parquet")
    return path, match


def test_library_raises_one_data_error(damaged):
    path, match = damaged
    with pytest.raises(DataError, match=match):
        Dataset.open(path).laps()
    with pytest.raises(DataError, match=match):
        dataset_info(path)


def _one_line_exit_2(res, match):
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("promod: error: "), res.stderr
    assert pytest.importorskip("re").search(match, lines[0]), lines[0]


def test_demos_info_is_one_line(damaged):
    path, match = damaged
    _one_line_exit_2(runner.invoke(app, ["demos", "info", str(path)]), match)


def test_train_is_one_line(damaged, tmp_path):
    path, match = damaged
    res = runner.invoke(
        app,
        ["train", "--demos", str(path), "--driver", "alice", "--out", str(tmp_path / "bundle"), "--max-epochs", "1"],
    )
    _one_line_exit_2(res, match)
    assert not (tmp_path / "bundle").exists()


def test_evaluate_is_one_line(damaged):
    path, match = damaged
    res = runner.invoke(app, ["evaluate", "--demos", str(path), "--tracks", "circle", "--laps", "1"])
    _one_line_exit_2(res, match)
