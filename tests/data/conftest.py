"""Fixtures of the data tests; the synthetic data itself is in data_helpers.py."""

from pathlib import Path

import pytest
from data_helpers import mapping_text


@pytest.fixture
def write_mapping(tmp_path):
    def write(**kw) -> Path:
        path = tmp_path / "mapping.toml"
        path.write_text(mapping_text(**kw), encoding="utf-8")
        return path

    return write
