"""The schema: one definition, its markdown page in sync, tables conformed to it."""

from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from data_helpers import make_lap

import promod.data as data
from promod.data import (
    COLUMNS,
    LAP_FIELDS,
    SAMPLE_FIELDS,
    SCHEMA,
    conform_table,
    schema_markdown,
)
from promod.errors import DataError
from promod.sim import TRACE_FIELDS


def test_schema_page_is_in_sync():
    page = Path(data.__file__).with_name("SCHEMA.md").read_text(encoding="utf-8")
    assert page == schema_markdown(), "regenerate src/promod/data/SCHEMA.md from schema_markdown()"


def test_every_column_has_unit_and_doc():
    assert SCHEMA.names == [c.name for c in COLUMNS] == list(LAP_FIELDS + SAMPLE_FIELDS)
    for c in COLUMNS:
        assert c.unit and c.doc.endswith(".")
        assert f"| `{c.name}` |" in schema_markdown()


def test_samples_cover_the_simulator_trace():
    # every trace field but sideslip (= atan2(vy, vx)) is a sample field
    assert set(TRACE_FIELDS) - set(SAMPLE_FIELDS) == {"sideslip"}


def test_conform_casts_compatible_types():
    table = make_lap(1).to_table()
    loose = table.set_column(SCHEMA.names.index("lap"), "lap", pa.array(np.ones(table.num_rows, np.int64))).set_column(
        SCHEMA.names.index("gear"), "gear", pa.array(np.where(np.arange(table.num_rows) < 9, np.nan, 4.0))
    )
    loose = loose.select(list(reversed(loose.column_names)))
    out = conform_table(loose)
    assert out.schema == SCHEMA
    assert out.column("gear").null_count == 9


def test_conform_rejects():
    table = make_lap(1).to_table()
    with pytest.raises(DataError, match=r"extra \['speed'\]"):
        conform_table(table.append_column("speed", pa.array(np.zeros(table.num_rows))))
    bad = table.set_column(SCHEMA.names.index("x"), "x", pa.array(["a"] * table.num_rows))
    with pytest.raises(DataError, match=r"column 'x' cannot be read as double"):
        conform_table(bad)
    nulls = table.set_column(SCHEMA.names.index("vx"), "vx", pa.nulls(table.num_rows, pa.float64()))
    with pytest.raises(DataError, match=r"column 'vx' has 200 null values"):
        conform_table(nulls)
