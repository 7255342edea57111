"""The mapping file: how a log's channels become schema fields (TOML, validated by pydantic).

Its reference, with an example of every table, is docs/mapping.md; a typo (unknown key), an
unknown unit or a missing ratio is a `DataError`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from promod._io import read_toml, validate_model
from promod.data.importers.units import MAPPABLE, check_unit
from promod.errors import DataError

__all__ = [
    "ChannelMap",
    "LapsMap",
    "LogMapping",
    "LongMap",
    "MetaMap",
    "PositionMap",
    "SamplingMap",
    "TimeMap",
    "load_mapping",
]

_STRICT = ConfigDict(frozen=True, extra="forbid")


class ChannelMap(BaseModel):
    """One logged channel feeding one schema field."""

    model_config = _STRICT
    name: str = Field(min_length=1, description="channel name in the log file")
    unit: str | None = Field(None, description="unit of the logged values (see units.UNITS)")
    scale: float = Field(1.0, description="factor applied after unit conversion (−1 flips sign)")
    offset: float = Field(0.0, description="added after scaling, in SI units (e.g. π/2 rad)")
    angle: Literal["steering_wheel", "road_wheel"] | None = Field(
        None, description="steer only: which angle the channel logs"
    )
    max_gap_s: float | None = Field(
        None, gt=0, description="this channel's gap limit [s] (default: sampling.max_gap_s)"
    )


class MetaMap(BaseModel):
    """Lap metadata written on every row."""

    model_config = _STRICT
    session: str | None = Field(None, min_length=1, description="default: the log's file stem")
    driver: str = Field("unknown", min_length=1)
    track: str | None = Field(None, min_length=1, description="default: circuit name or 'unknown'")
    vehicle: str = Field("unknown", min_length=1)
    setup_id: str = Field("default", min_length=1)


class TimeMap(BaseModel):
    """The time-stamp column (CSV)."""

    model_config = _STRICT
    channel: str = Field("time", min_length=1)
    format: Literal["seconds", "milliseconds", "iso8601"] = "seconds"


class SamplingMap(BaseModel):
    """The common grid and the gap limit."""

    model_config = _STRICT
    rate_hz: float = Field(50.0, gt=0, le=10_000, description="grid rate [Hz]")
    max_gap_s: float = Field(0.5, gt=0, description="longest hole interpolated [s]")
    gap_intervals: float = Field(
        2.5, ge=0, description="holes within this many of a channel's median intervals are kept"
    )
    bursts: Literal["spread", "first"] = Field(
        "spread", description="several values at one time stamp: spread back from it, or first"
    )
    on_gap: Literal["flag", "error"] = "flag"


class LongMap(BaseModel):
    """A long-format CSV: one row per (time stamp, channel, value); pivoted on reading."""

    model_config = _STRICT
    name: str = Field(min_length=1, description="column holding the channel names")
    value: str = Field(min_length=1, description="column holding the values")


class PositionMap(BaseModel):
    """Position channels: GPS latitude/longitude or metric x/y."""

    model_config = _STRICT
    lat: ChannelMap | None = None
    lon: ChannelMap | None = None
    x: ChannelMap | None = None
    y: ChannelMap | None = None
    origin: tuple[float, float] | None = Field(
        None, description="(lat, lon) [deg] of the local frame's origin; default: the first fix"
    )

    @model_validator(mode="after")
    def _one_kind(self) -> PositionMap:
        gps = self.lat is not None or self.lon is not None
        xy = self.x is not None or self.y is not None
        if gps == xy or (gps and None in (self.lat, self.lon)) or (xy and None in (self.x, self.y)):
            raise ValueError("give either both lat and lon or both x and y")
        if self.origin is not None and not gps:
            raise ValueError("origin applies to lat/lon positions only")
        return self

    @property
    def is_gps(self) -> bool:
        return self.lat is not None


class LapsMap(BaseModel):
    """How the log is split into laps."""

    model_config = _STRICT
    method: Literal["column", "line"]
    column: str | None = Field(None, min_length=1, description="lap-number channel (column)")
    line: tuple[tuple[float, float], tuple[float, float]] | None = Field(
        None, description="start/finish line: two points, (x, y) [m] or (lat, lon) [deg]"
    )
    line_frame: Literal["xy", "latlon"] = "xy"
    min_lap_time_s: float = Field(10.0, gt=0, description="crossings closer than this are ignored")

    @model_validator(mode="after")
    def _complete(self) -> LapsMap:
        if self.method == "column" and self.column is None:
            raise ValueError("method 'column' needs column = NAME")
        if self.method == "column" and self.line is not None:
            raise ValueError("line applies to method 'line' only")
        return self


class LogMapping(BaseModel):
    """A whole mapping file (see the module docstring)."""

    model_config = _STRICT
    format: Literal["csv", "mdf"] | None = Field(None, description="default: from the suffix")
    steering_ratio: float | None = Field(None, gt=0)
    brake_max_pressure_bar: float | None = Field(None, gt=0)
    meta: MetaMap = MetaMap()
    time: TimeMap = TimeMap()
    sampling: SamplingMap = SamplingMap()
    long: LongMap | None = Field(None, description="long-format CSV columns (default: wide)")
    position: PositionMap
    laps: LapsMap
    channels: dict[str, ChannelMap] = {}
    delimiter: str = Field(",", min_length=1, max_length=1, description="CSV field separator")
    skip_rows: int = Field(0, ge=0, description="CSV lines before the header")
    skip_rows_after_header: int = Field(0, ge=0, description="CSV lines after it (e.g. units)")

    @model_validator(mode="after")
    def _units(self) -> LogMapping:
        for field, ch in self.channels.items():
            if field not in MAPPABLE:
                raise ValueError(f"channels.{field}: not a mappable field; mappable: {MAPPABLE}")
            try:
                check_unit(field, ch.unit)
            except ValueError as exc:
                raise ValueError(f"channels.{field}.unit: {exc}") from None
            if (ch.angle is not None) != (field == "steer"):
                raise ValueError(f"channels.{field}.angle: required for steer, only for steer")
        steer = self.channels.get("steer")
        if steer is not None and steer.angle == "road_wheel" and self.steering_ratio is None:
            raise ValueError("channels.steer logs the road-wheel angle: set steering_ratio")
        brake = self.channels.get("brake")
        if brake is not None and brake.unit == "bar" and self.brake_max_pressure_bar is None:
            raise ValueError("channels.brake is in bar: set brake_max_pressure_bar")
        for field in ("lat", "lon", "x", "y"):
            ch = getattr(self.position, field)
            if ch is not None:
                try:
                    check_unit(field, ch.unit)
                except ValueError as exc:
                    raise ValueError(f"position.{field}.unit: {exc}") from None
        return self

    def sources(self) -> dict[str, ChannelMap]:
        """Every mapped field (channels, position, lap column) → its channel."""
        out = dict(self.channels)
        for field in ("lat", "lon", "x", "y"):
            ch = getattr(self.position, field)
            if ch is not None:
                out[field] = ch
        if self.laps.column is not None:
            out["lap"] = ChannelMap(name=self.laps.column)
        return out


def load_mapping(path: str | os.PathLike[str]) -> LogMapping:
    """Read and validate a mapping TOML file; any problem is one `DataError` line naming it."""
    path = Path(path)
    raw = read_toml(path, what="mapping", error=DataError)
    return validate_model(LogMapping, raw, str(path), error=DataError)
