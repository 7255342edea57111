"""The Parquet store: round trips, selection, the manifest, atomic writes, bad input."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from data_helpers import make_lap
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_array_equal

import promod._io as _atomic
import promod.data.store as store
from promod.data import FORMAT_VERSION, SAMPLE_FIELDS, Dataset, LapRecord, dataset_info, write_dataset
from promod.errors import DataError

MANIFEST = {"seeds": [7, 8], "vehicle": "av21", "setup": {"brake_bias": 0.54}}

names = st.text(st.characters(codec="utf-8", exclude_categories=("Cs", "Cc")), min_size=1, max_size=12)
finite_or_nan = st.floats(allow_infinity=False, allow_nan=True, width=64)


def assert_tables_equal(a: pa.Table, b: pa.Table) -> None:
    """Equal schemas and values, NaN equal to NaN (Table.equals treats NaN as unequal)."""
    assert a.schema == b.schema and a.num_rows == b.num_rows
    for name in a.column_names:
        assert_array_equal(
            a.column(name).to_numpy(zero_copy_only=False),
            b.column(name).to_numpy(zero_copy_only=False),
            err_msg=name,
        )


@st.composite
def laps(draw) -> list[LapRecord]:
    """1–4 laps with arbitrary names (slashes, '=', unicode) and arbitrary values."""
    out = []
    for k in range(draw(st.integers(1, 4))):
        n = draw(st.integers(1, 30))
        dt = draw(st.lists(st.floats(1e-6, 10.0), min_size=n, max_size=n))
        samples = {"t": np.cumsum(dt) - draw(st.floats(0, 1.0))}
        for f in SAMPLE_FIELDS[1:-2]:
            if f in ("throttle", "brake"):
                elems = st.one_of(st.floats(0.0, 1.0), st.just(np.nan))
            else:
                elems = finite_or_nan
            samples[f] = np.array(draw(st.lists(elems, min_size=n, max_size=n)), dtype=float)
        gear = draw(st.lists(st.one_of(st.integers(-1, 9), st.none()), min_size=n, max_size=n))
        samples["gear"] = np.array([np.nan if g is None else g for g in gear], dtype=float)
        samples["gap"] = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)))
        done = draw(st.booleans())
        out.append(
            LapRecord(
                session=draw(names),
                driver=draw(names),
                track=draw(names),
                vehicle=draw(names),
                setup_id=draw(names),
                lap=k,
                completed=done,
                lap_time=draw(st.floats(1.0, 1e4)) if done else np.nan,
                track_length=draw(st.one_of(st.floats(1.0, 1e5), st.just(np.nan))),
                samples=samples,
            )
        )
    return out


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(laps())
def test_round_trip(records):
    with tempfile.TemporaryDirectory() as tmp:
        path = write_dataset(Path(tmp) / "ds", records, MANIFEST)
        data = Dataset.open(path)
        back = data.laps()
        assert data.drivers == sorted({r.driver for r in records})
        assert data.tracks == sorted({r.track for r in records})
    assert sorted(r.key for r in back) == sorted(r.key for r in records)
    by_key = {r.key: r for r in back}
    for rec in records:
        got = by_key[rec.key]
        assert got.meta == pytest.approx(rec.meta, nan_ok=True)
        for f in SAMPLE_FIELDS:
            assert_array_equal(got.samples[f], rec.samples[f], err_msg=f)  # bit-exact, NaN = NaN


def test_selection(tmp_path):
    records = [
        make_lap(k, driver=d, track=t, completed=k > 0)
        for d in ("alice", "bob")
        for t in ("circle", "oval")
        for k in range(3)
    ]
    data = Dataset.open(write_dataset(tmp_path / "ds", records, MANIFEST))
    assert len(data.laps()) == 12
    sel = data.laps(driver="bob", track="oval")
    assert [(r.driver, r.track, r.lap) for r in sel] == [("bob", "oval", k) for k in range(3)]
    assert len(data.laps(lap=0)) == 4 and all(not r.completed for r in data.laps(lap=0))
    assert len(data.laps(completed=True)) == 8
    assert len(data.laps(driver=["alice", "bob"], track="circle", lap=[1, 2])) == 4
    assert data.laps(driver="carol") == []
    assert isinstance(sel[0].x, np.ndarray) and sel[0].x is sel[0].samples["x"]


def test_manifest(tmp_path):
    records = [make_lap(k, driver=d, completed=k > 0) for d in ("alice", "bob") for k in range(3)]
    path = write_dataset(tmp_path / "ds", records, {**MANIFEST, "drivers": ["wrong"], "note": "x"})
    m = json.loads((path / "manifest.json").read_text())
    assert m["format_version"] == FORMAT_VERSION == 2 and m["generator"]["name"] == "promod"
    assert m["seeds"] == [7, 8] and m["vehicle"] == "av21" and m["setup"] == {"brake_bias": 0.54}
    assert m["note"] == "x" and m["drivers"] == ["alice", "bob"] and m["tracks"] == ["circle"]
    assert m["laps"]["total"] == 6 and m["laps"]["completed"] == 4
    assert m["laps"]["by_driver_track"]["bob"]["circle"] == {"laps": 3, "completed": 2}
    assert m["created_utc"].endswith("+00:00")
    # hive layout, one directory per driver and track
    assert (path / "driver=alice" / "track=circle").is_dir()


def test_write_from_a_table(tmp_path):
    data = Dataset.open(write_dataset(tmp_path / "a", [make_lap(1), make_lap(2)], MANIFEST))
    table = data.table()
    copy = Dataset.open(write_dataset(tmp_path / "b", table, data.manifest))
    assert_tables_equal(copy.table(), table)
    assert copy.manifest["seeds"] == [7, 8]


def test_dataset_info(tmp_path):
    times = [100.0, 100.4, 100.2, 99.8, 100.6]
    records = [make_lap(k, completed=True) for k in range(5)]
    records = [LapRecord(**{**r.meta, "lap_time": lt}, samples=r.samples) for r, lt in zip(records, times, strict=True)]
    records.append(make_lap(9, completed=False))
    records.append(make_lap(0, driver="bob", completed=False))
    info = dataset_info(write_dataset(tmp_path / "ds", records, MANIFEST))
    assert info["drivers"] == ["alice", "bob"] and info["tracks"] == ["circle"]
    assert info["laps"] == 7 and info["completed"] == 5
    stats = info["lap_time_s"]["alice"]["circle"]
    assert stats["median"] == pytest.approx(100.2)
    assert stats["iqr_pct"] == pytest.approx((100.4 - 100.0) / 100.2 * 100, abs=1e-4)
    assert stats["best_pct"] == pytest.approx((100.2 - 99.8) / 100.2 * 100, abs=1e-4)
    assert info["lap_time_s"]["bob"]["circle"]["median"] is None
    json.dumps(info)


# ---- atomic writes ------------------------------------------------------------------------


@pytest.fixture
def old(tmp_path) -> Path:
    return write_dataset(tmp_path / "ds", [make_lap(1), make_lap(2)], MANIFEST)


def _entries(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir())


@pytest.mark.parametrize("stage", ["_write_parquet", "_write_manifest", "fsync_tree"])
def test_failed_write_leaves_the_old_dataset(old, monkeypatch, stage):
    module = _atomic if stage == "fsync_tree" else store
    real = getattr(module, stage)

    def fail(*args, **kwargs):
        real(*args, **kwargs)  # do the work, then die, as a kill mid-write would
        raise KeyboardInterrupt

    monkeypatch.setattr(module, stage, fail)
    before = Dataset.open(old).table()
    with pytest.raises(KeyboardInterrupt):
        write_dataset(old, [make_lap(5)], MANIFEST, overwrite=True)
    assert _entries(old.parent) == ["ds"]  # no temporary directory left
    assert_tables_equal(Dataset.open(old).table(), before)


def test_failed_first_write_leaves_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(store, "_write_manifest", lambda *a: (_ for _ in ()).throw(OSError("disk full")))
    with pytest.raises(OSError, match="disk full"):
        write_dataset(tmp_path / "ds", [make_lap(1)], MANIFEST)
    assert _entries(tmp_path) == []


@pytest.mark.parametrize("exchange", [True, False])
def test_overwrite_replaces(old, monkeypatch, exchange):
    if not exchange:
        monkeypatch.setattr(_atomic, "exchange", lambda a, b: False)  # two-rename fallback
    write_dataset(old, [make_lap(7, driver="zoe")], MANIFEST, overwrite=True)
    data = Dataset.open(old)
    assert data.drivers == ["zoe"] and [r.lap for r in data.laps()] == [7]
    assert _entries(old.parent) == ["ds"]


def test_existing_dataset_needs_overwrite(old):
    with pytest.raises(DataError, match=r"ds: already exists; pass overwrite=True to replace it"):
        write_dataset(old, [make_lap(5)], MANIFEST)


def test_never_replaces_a_foreign_directory(tmp_path):
    (tmp_path / "photos").mkdir()
    (tmp_path / "photos" / "a.jpg").write_bytes(b"x")
    with pytest.raises(DataError, match=r"photos: exists and is not a promod dataset; refusing"):
        write_dataset(tmp_path / "photos", [make_lap(1)], MANIFEST, overwrite=True)
    assert (tmp_path / "photos" / "a.jpg").exists()


# ---- bad input ------------------------------------------------------------------------------


def test_duplicate_laps(tmp_path):
    with pytest.raises(DataError, match=r"duplicate lap \('alice', 'circle', 's1', 'av21', 'base', 1\)"):
        write_dataset(tmp_path / "ds", [make_lap(1), make_lap(1)], MANIFEST)
    assert not (tmp_path / "ds").exists()


def test_duplicate_laps_in_a_table(tmp_path):
    table = pa.concat_tables([make_lap(1).to_table(), make_lap(1).to_table()])
    with pytest.raises(DataError, match=r"t is not strictly increasing .* \(or duplicate lap\)"):
        write_dataset(tmp_path / "ds", table, MANIFEST)


def test_no_laps(tmp_path):
    with pytest.raises(DataError, match="no laps to write"):
        write_dataset(tmp_path / "ds", [], MANIFEST)


def test_bad_records():
    base = make_lap(1)
    bad_t = {**base.samples, "t": base.samples["t"][::-1]}
    with pytest.raises(DataError, match=r"lap 1 of 'alice'.*'t' must be 1-D, finite and strictly increasing"):
        LapRecord(**base.meta, samples=bad_t)
    with pytest.raises(DataError, match=r"unknown sample fields \['speed'\]"):
        LapRecord(**base.meta, samples={**base.samples, "speed": base.samples["t"]})
    with pytest.raises(DataError, match=r"'x' has shape \(3,\), 't' has \(200,\)"):
        LapRecord(**base.meta, samples={**base.samples, "x": np.zeros(3)})


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"throttle": 1.5}, r"column 'throttle' must be in \[0, 1\], got 1\.5"),
        ({"vx": np.inf}, r"column 'vx' has infinite values"),
        ({"gear": 3.5}, r"'gear' holds non-integer values"),
    ],
)
def test_bad_values(tmp_path, change, match):
    base = make_lap(1)
    ((name, value),) = change.items()
    samples = dict(base.samples)
    samples[name] = np.where(np.arange(len(base)) == 5, value, samples[name])
    with pytest.raises(DataError, match=match):
        write_dataset(tmp_path / "ds", [LapRecord(**base.meta, samples=samples)], MANIFEST)


@pytest.mark.parametrize(
    ("meta", "match"),
    [
        ({"completed": True, "lap_time": np.nan}, r"'lap_time' must be finite and > 0 exactly when"),
        ({"completed": False, "lap_time": 90.0}, r"'lap_time' must be finite and > 0 exactly when"),
        ({"driver": ""}, r"column 'driver' has empty strings"),
        ({"track": "x" * 300}, r"track name 'x+'\.\.\. is too long"),
    ],
)
def test_bad_metadata(tmp_path, meta, match):
    base = make_lap(1)
    with pytest.raises(DataError, match=match):
        write_dataset(tmp_path / "ds", [LapRecord(**{**base.meta, **meta}, samples=base.samples)], MANIFEST)


def test_bad_manifest(tmp_path):
    with pytest.raises(DataError, match=r"manifest is not JSON-serialisable"):
        write_dataset(tmp_path / "ds", [make_lap(1)], {"seeds": np.random.default_rng(1)})
    assert not (tmp_path / "ds").exists()


def test_table_with_missing_column(tmp_path):
    table = make_lap(1).to_table().drop_columns(["psi"])
    with pytest.raises(DataError, match=r"columns do not match the schema: missing \['psi'\]"):
        write_dataset(tmp_path / "ds", table, MANIFEST)


def test_open_bad_datasets(tmp_path, old):
    with pytest.raises(DataError, match=r"not a promod dataset \(no manifest\.json\)"):
        Dataset.open(tmp_path / "nothing")
    m = json.loads((old / "manifest.json").read_text())
    (old / "manifest.json").write_text(json.dumps({**m, "format_version": 99}))
    with pytest.raises(DataError, match=r"format_version 99 is not supported"):
        Dataset.open(old)
    (old / "manifest.json").write_text("{not json")
    with pytest.raises(DataError, match=r"unreadable manifest"):
        Dataset.open(old)
