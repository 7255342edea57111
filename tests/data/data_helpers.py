"""Synthetic demonstration data for the data tests (no promod code beyond the records): laps with
known values and a logged car on a known circle.

The logged car drives counter-clockwise on a circle of radius R_CAR = 98 m about the origin at
SPEED = 30 m/s, starting at θ0 < 0 (so the log begins inside an out lap); on the 100 m
`circle_circuit` it is at n = +2 m and s = 100·θ, and every lap takes 2π·R_CAR/SPEED. Channels
are logged the way real loggers do: speed in km/h, road-wheel angle in deg, throttle in %,
brake pressure in bar, lateral acceleration in g, yaw rate in deg/s, GPS at a lower rate.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

from promod.data import LapRecord
from promod.data.importers import enu_to_geodetic
from promod.data.importers.units import G0
from promod.errors import DataError

R_CAR = 98.0  # m
SPEED = 30.0  # m/s
LAP_TIME = 2 * np.pi * R_CAR / SPEED  # s
THETA0 = -0.6  # rad, start angle: 0.6·98 m before the line
WHEELBASE = 2.9718  # m
RATIO = 15.0  # steering ratio
P_MAX = 100.0  # bar, full brake
ORIGIN = (48.2, 11.6)  # deg, (lat, lon) of the circle's centre
T0 = datetime(2026, 5, 1, 12, 0, 0, tzinfo=UTC)


@dataclass
class Log:
    """A synthetic log: channel name → (t [s], values, unit), plus the ground truth."""

    channels: dict[str, tuple[np.ndarray, np.ndarray, str]] = field(default_factory=dict)
    duration: float = 0.0

    def drop(self, t_from: float, t_to: float) -> Log:
        """The log with every channel's samples in [t_from, t_to] removed (a logger dropout)."""
        out = {}
        for name, (t, v, u) in self.channels.items():
            keep = (t < t_from) | (t > t_to)
            out[name] = (t[keep], v[keep], u)
        return Log(out, self.duration)

    def with_values(self, name: str, values: np.ndarray) -> Log:
        t, _, u = self.channels[name]
        return Log({**self.channels, name: (t, np.asarray(values, float), u)}, self.duration)


def truth(t: np.ndarray) -> dict[str, np.ndarray]:
    """Ground truth in SI at log times t [s]."""
    theta = THETA0 + SPEED * t / R_CAR
    return {
        "theta": theta,
        "x": R_CAR * np.cos(theta),
        "y": R_CAR * np.sin(theta),
        "throttle": 0.40 + 0.005 * t,  # linear: exact under linear interpolation
        "brake": 0.005 * t,
        "steer": RATIO * np.arctan(WHEELBASE / R_CAR),
    }


def circle_log(*, laps: float = 3.4, rate_hz: float = 20.0, gps_hz: float = 10.0) -> Log:
    """The logged car, `laps` laps long; GPS at `gps_hz`, everything else at `rate_hz`."""
    duration = laps * LAP_TIME
    t = np.arange(0.0, duration, 1.0 / rate_hz)
    tg = np.arange(0.0, duration, 1.0 / gps_hz)
    tr = truth(t)
    lat, lon = enu_to_geodetic(truth(tg)["x"], truth(tg)["y"], *ORIGIN)
    n = t.size
    ch = {
        "GPS_Lat": (tg, lat, "deg"),
        "GPS_Lon": (tg, lon, "deg"),
        "Speed": (t, np.full(n, SPEED * 3.6), "km/h"),
        "SteerAngle": (t, np.full(n, np.degrees(np.arctan(WHEELBASE / R_CAR))), "deg"),
        "Throttle": (t, 100.0 * tr["throttle"], "%"),
        "BrakePress": (t, P_MAX * tr["brake"], "bar"),
        "LatAcc": (t, np.full(n, SPEED**2 / R_CAR / G0), "g"),
        "YawRate": (t, np.full(n, np.degrees(SPEED / R_CAR)), "deg/s"),
        "Gear": (t, np.full(n, 4.0), ""),
        "Lap": (t, np.floor(tr["theta"] / (2 * np.pi)) + 1.0, ""),
    }
    return Log(ch, duration)


def write_csv(log: Log, path: Path, *, iso: bool = True) -> Path:
    """A wide CSV: the union of all time stamps, empty cells where a channel did not log."""
    stamps = np.unique(np.concatenate([t for t, _, _ in log.channels.values()]))
    names = list(log.channels)
    cols = []
    for name in names:
        t, v, _ = log.channels[name]
        col = np.full(stamps.size, "", dtype=object)
        col[np.searchsorted(stamps, t)] = [repr(float(x)) for x in v]
        cols.append(col)
    if iso:
        times = [(T0 + timedelta(seconds=float(s))).isoformat(timespec="microseconds") for s in stamps]
    else:
        times = [repr(float(s)) for s in stamps]
    lines = [",".join(["Time"] + names)]
    lines += [",".join([tm] + [c[i] for c in cols]) for i, tm in enumerate(times)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def write_mdf(log: Log, path: Path) -> Path:
    """An MDF 4 file written by asammdf, one channel group per channel (each its own rate)."""
    asammdf = pytest.importorskip("asammdf")
    mdf = asammdf.MDF(version="4.10")
    for name, (t, v, unit) in log.channels.items():
        mdf.append([asammdf.Signal(samples=v, timestamps=t, name=name, unit=unit)], comment=name)
    mdf.save(path, overwrite=True)
    mdf.close()
    return path


MAPPING = """
steering_ratio = {ratio}
brake_max_pressure_bar = {pmax}

[meta]
driver = "Test Driver"
vehicle = "av21"
setup_id = "base"

[time]
channel = "Time"
format = "iso8601"

[sampling]
rate_hz = 50.0
max_gap_s = 0.5
on_gap = "{on_gap}"

[position]
lat = {{ name = "GPS_Lat", unit = "deg" }}
lon = {{ name = "GPS_Lon", unit = "deg" }}
{origin}

[laps]
{laps}

[channels]
vx = {{ name = "{speed}", unit = "{speed_unit}" }}
steer = {{ name = "SteerAngle", unit = "deg", angle = "road_wheel" }}
throttle = {{ name = "Throttle", unit = "{throttle_unit}" }}
brake = {{ name = "BrakePress", unit = "bar" }}
ay = {{ name = "LatAcc", unit = "g" }}
r = {{ name = "YawRate", unit = "deg/s" }}
gear = {{ name = "Gear" }}
"""


def mapping_text(
    *,
    laps: str = 'method = "column"\ncolumn = "Lap"',
    origin: bool = True,
    on_gap: str = "flag",
    speed: str = "Speed",
    speed_unit: str = "km/h",
    throttle_unit: str = "%",
) -> str:
    """The test mapping (TOML) with a few knobs."""
    org = f"origin = [{ORIGIN[0]}, {ORIGIN[1]}]" if origin else ""
    return MAPPING.format(
        ratio=RATIO,
        pmax=P_MAX,
        on_gap=on_gap,
        origin=org,
        laps=laps,
        speed=speed,
        speed_unit=speed_unit,
        throttle_unit=throttle_unit,
    )


def make_lap(
    lap: int = 1,
    *,
    n: int = 200,
    driver: str = "alice",
    track: str = "circle",
    session: str = "s1",
    completed: bool = True,
    dt: float = 0.02,
) -> LapRecord:
    """A lap with analytic signals: s = 25 t, x = cos t, vx = 25, throttle = t / T."""
    t = np.arange(n) * dt + 0.007
    return LapRecord(
        session=session,
        driver=driver,
        track=track,
        vehicle="av21",
        setup_id="base",
        lap=lap,
        completed=completed,
        lap_time=n * dt if completed else np.nan,
        track_length=np.nan,
        samples={
            "t": t,
            "s": 25.0 * t,
            "x": np.cos(t),
            "y": np.sin(t),
            "vx": np.full(n, 25.0),
            "throttle": t / t[-1],
            "gear": np.where(t < 1.0, 3.0, 4.0),
        },
    )


@contextmanager
def one_line_error(match: str):
    """Expect a DataError matching `match` whose message is one line (the CLI prints it as is)."""
    with pytest.raises(DataError, match=match) as err:
        yield err
    assert "\n" not in str(err.value), str(err.value)
