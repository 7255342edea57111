"""Units of logged channels and their conversion to the schema's SI units.

Each mappable schema field has a quantity; each quantity a table of known units with the factor
to SI. Pedals take "%" or "0..1"; brake also "bar" (pressure / the mapping's maximum pressure).
Steering angles are converted to radians here; road-wheel → steering-wheel (× steering ratio)
happens in the mapping step, which knows the ratio.
"""

from __future__ import annotations

import math

import numpy as np

from promod._types import FloatArray
from promod.errors import DataError

__all__ = ["G0", "MAPPABLE", "QUANTITY", "UNITS", "check_unit", "to_si"]

G0 = 9.80665  # m/s², standard gravity (unit "g")

UNITS: dict[str, dict[str, float]] = {
    "speed": {"m/s": 1.0, "km/h": 1.0 / 3.6, "kph": 1.0 / 3.6, "mph": 0.44704},
    "angle": {"rad": 1.0, "deg": math.pi / 180.0},
    "angular_rate": {"rad/s": 1.0, "deg/s": math.pi / 180.0},
    "acceleration": {"m/s²": 1.0, "m/s^2": 1.0, "m/s2": 1.0, "g": G0},
    "pedal": {"0..1": 1.0, "%": 0.01},
    "brake": {"0..1": 1.0, "%": 0.01, "bar": math.nan},  # bar: / brake_max_pressure_bar
    "length": {"m": 1.0},
    "geodetic": {"deg": 1.0, "rad": 180.0 / math.pi},  # to degrees (lat/lon stay in degrees)
    "count": {"-": 1.0, "": 1.0},
}

#: The quantity of every field a mapping can fill (channels, position and lap column).
QUANTITY: dict[str, str] = {
    "vx": "speed",
    "vy": "speed",
    "psi": "angle",
    "r": "angular_rate",
    "ax": "acceleration",
    "ay": "acceleration",
    "steer": "angle",
    "throttle": "pedal",
    "brake": "brake",
    "gear": "count",
    "x": "length",
    "y": "length",
    "lat": "geodetic",
    "lon": "geodetic",
    "lap": "count",
}

#: Schema fields that `[channels]` of a mapping may name.
MAPPABLE: tuple[str, ...] = (
    "vx",
    "vy",
    "psi",
    "r",
    "ax",
    "ay",
    "steer",
    "throttle",
    "brake",
    "gear",
)


def check_unit(field: str, unit: str | None) -> None:
    """Raise ValueError unless `unit` is a known unit of `field`'s quantity (None: unitless)."""
    quantity = QUANTITY[field]
    known = UNITS[quantity]
    if (unit if unit is not None else "-") not in known:
        listed = ", ".join(repr(u) for u in known if u)
        raise DataError(f"unknown unit {unit!r} for {field} ({quantity}); known: {listed}")


def to_si(
    field: str, values: FloatArray, unit: str | None, *, brake_max_pressure_bar: float | None = None
) -> FloatArray:
    """`values` of `field` logged in `unit`, converted to SI (degrees for lat/lon).

    Parameters
    ----------
    field : str
        A key of `QUANTITY`.
    values : ndarray
        Raw logged values.
    unit : str or None
        Their unit (checked by `check_unit`).
    brake_max_pressure_bar : float, optional, bar
        Pressure that counts as full brake, for brake in "bar".

    Returns
    -------
    ndarray
        New array, SI units (pedals 0..1, not clipped here).
    """
    check_unit(field, unit)
    factor = UNITS[QUANTITY[field]][unit if unit is not None else "-"]
    if math.isnan(factor):  # brake pressure
        if brake_max_pressure_bar is None:
            raise DataError("brake in 'bar' needs brake_max_pressure_bar")
        factor = 1.0 / brake_max_pressure_bar
    return np.asarray(values, dtype=float) * factor
