"""The built-in circuits, resolving a track spec (name or CSV path), and a circuit's summary.

Built-in circuits are generated, not stored: each invented name maps to a seed of
`generate_circuit`, so the library is reproducible without data files. Built circuits are
cached for the life of the process (they are immutable: frozen, read-only arrays).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from functools import cache
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from promod.errors import TrackError
from promod.track.circuit import Circuit
from promod.track.generate import generate_circuit
from promod.track.io import load_csv

BUILTIN_CIRCUITS: Mapping[str, int] = MappingProxyType(
    {
        "aldenmoor": 1,
        "brackenholt": 2,
        "corvaine": 3,
        "dunmerrow": 4,
        "eskerfall": 5,
        "fenwyck": 6,
        "glimmerford": 7,
        "halvorsund": 8,
        "ironmere": 9,
        "kestrevale": 10,
        "lunegarde": 11,
        "marrowick": 12,
        "norrinthal": 13,
        "ostravel": 14,
    }
)


def builtin_names() -> list[str]:
    """Names of the built-in circuits, in library order."""
    return list(BUILTIN_CIRCUITS)


@cache
def builtin(name: str) -> Circuit:
    """The built-in circuit `name` (generated from its seed once, then cached)."""
    try:
        seed = BUILTIN_CIRCUITS[name]
    except KeyError:
        raise TrackError(f"no built-in circuit {name!r}; built-in circuits: {', '.join(BUILTIN_CIRCUITS)}") from None
    return generate_circuit(seed, name=name)


def load_track(spec: str | os.PathLike[str]) -> Circuit:
    """A circuit from a spec: a built-in name (e.g. "aldenmoor") or a TUMFTM CSV file path."""
    text = os.fspath(spec)
    if text in BUILTIN_CIRCUITS:
        return builtin(text)
    path = Path(text)
    if path.is_file():
        return load_csv(path)
    raise TrackError(
        f"{text!r} is neither a built-in circuit nor an existing CSV file; built-in circuits: "
        f"{', '.join(BUILTIN_CIRCUITS)}"
    )


def track_info(circuit: Circuit) -> dict[str, Any]:
    """Summary of a circuit as plain Python values (for ``promod track info --json``).

    Returns a dict with name, length_m (lap length of the reference line), n_points (knots),
    min_width_m and max_width_m (total width w_left + w_right) and max_abs_curvature [1/m].
    """
    width = circuit.w_left + circuit.w_right
    return {
        "name": circuit.name,
        "length_m": round(float(circuit.length), 3),
        "n_points": int(circuit.n_points),
        "min_width_m": round(float(np.min(width)), 3),
        "max_width_m": round(float(np.max(width)), 3),
        "max_abs_curvature": round(float(np.max(np.abs(circuit.curvature))), 6),
    }
