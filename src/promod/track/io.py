"""Circuit files: the TUMFTM racetrack-database CSV format, its validation, load and save.

Errors name the file, the line and the field, so a bad file is fixed at once:
``TrackError("monza.csv line 41: w_tr_left_m must be > 0, got -1.2")``.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from promod._io import atomic_file
from promod._types import FloatArray, IntArray
from promod.errors import TrackError
from promod.track.circuit import DEFAULT_DS, DEFAULT_SMOOTHING, Circuit, from_centerline
from promod.track.geometry import crossing_point, offset_polylines, polyline_crossings

COLUMNS = ("x_m", "y_m", "w_tr_right_m", "w_tr_left_m")
HEADER = "# " + ",".join(COLUMNS)
MIN_POINTS = 10
CLOSURE_SPACINGS = 3.0  # the last point may be this many median spacings from the first,
CLOSURE_LONGEST = 1.5  # or this many times the longest segment (sparse data: 500 m straights)
BRIDGE_MIN_ANGLE = np.deg2rad(30.0)  # a crossover (bridge) crosses at least this steeply
MAX_BRIDGES = 2  # more self-crossings of a centreline mean points out of order


@dataclass(frozen=True, eq=False)
class Centerline:
    """The rows of a circuit file, as read (no validation beyond syntax).

    Attributes
    ----------
    name : str
        File name (with extension), used in messages.
    x, y, w_right, w_left : ndarray, shape (K,), m
    lines : ndarray, shape (K,), int64
        1-based file line of each point.
    """

    name: str
    x: FloatArray
    y: FloatArray
    w_right: FloatArray
    w_left: FloatArray
    lines: IntArray


def read_csv(path: str | os.PathLike[str]) -> Centerline:
    """Parse a TUMFTM CSV file into columns; syntax errors name the line and field.

    Blank lines and lines starting with '#' are skipped; a bare header row `x_m,y_m,...` is
    accepted too. Values must be numbers (Python float syntax); rows must have 4 fields.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise TrackError(f"{path.name}: not a UTF-8 text file ({exc.reason})") from exc
    except OSError as exc:
        raise TrackError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    rows: list[list[float]] = []
    lines: list[int] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f.strip() for f in line.split(",")]
        if not rows and tuple(fields) == COLUMNS:
            continue
        if len(fields) != len(COLUMNS):
            raise TrackError(
                f"{path.name} line {number}: expected {len(COLUMNS)} comma-separated fields "
                f"({','.join(COLUMNS)}), got {len(fields)}"
            )
        values = []
        for column, field in zip(COLUMNS, fields, strict=True):
            try:
                values.append(float(field))
            except ValueError:
                raise TrackError(f"{path.name} line {number}: {column} is not a number: {field!r}") from None
        rows.append(values)
        lines.append(number)
    data = np.array(rows, dtype=float).reshape(-1, len(COLUMNS))
    return Centerline(
        name=path.name,
        x=data[:, 0].copy(),
        y=data[:, 1].copy(),
        w_right=data[:, 2].copy(),
        w_left=data[:, 3].copy(),
        lines=np.asarray(lines, dtype=np.int64),
    )


def validate_centerline(
    name: str,
    x: FloatArray,
    y: FloatArray,
    w_right: FloatArray,
    w_left: FloatArray,
    *,
    lines: IntArray | None = None,
) -> None:
    """Reject a centreline that cannot make a circuit, with a one-line `TrackError`.

    Checks, in order: equal 1-D shapes; at least 10 points; finite values; widths > 0; no
    point repeating its predecessor; the line closes (the last point within 3 median spacings
    of the first, or 1.5 times the longest segment between points: sparse GPS or OpenStreetMap
    data has 500 m straights between 13 m spaced corner points; a repeated first point is
    allowed); the left and right edges (centreline ± width
    along the polyline normals) cross neither themselves nor each other. A crossover, where the
    centreline crosses itself at 30° or more (Suzuka's bridge), is allowed with the edge
    crossings around it; at most two.

    Parameters
    ----------
    name : str
        Used first in messages (a file name).
    x, y, w_right, w_left : ndarray, shape (K,), m
    lines : ndarray, shape (K,), int, optional
        File line of each point; messages say "line L" with it and "point i" without.

    Raises
    ------
    TrackError
    """
    cols = {c: np.asarray(v, dtype=float) for c, v in zip(COLUMNS, (x, y, w_right, w_left), strict=True)}
    shapes = {v.shape for v in cols.values()}
    if len(shapes) != 1 or next(iter(shapes)) == () or len(next(iter(shapes))) != 1:
        got = ", ".join(str(v.shape) for v in cols.values())
        raise TrackError(f"{name}: x, y, w_right, w_left must be 1-D of equal length, got {got}")

    def at(i: int) -> str:
        return f"line {int(lines[i])}" if lines is not None else f"point {i}"

    def where(i: int) -> str:
        return f"{name} {at(i)}"

    k = cols["x_m"].size
    if k < MIN_POINTS:
        raise TrackError(f"{name}: a circuit needs at least {MIN_POINTS} points, got {k}")
    for column, v in cols.items():
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise TrackError(f"{where(bad[0])}: {column} must be finite, got {v[bad[0]]}")
    for column in COLUMNS[2:]:
        bad = np.flatnonzero(cols[column] <= 0)
        if bad.size:
            raise TrackError(f"{where(bad[0])}: {column} must be > 0, got {cols[column][bad[0]]:g}")
    pts = np.column_stack([cols["x_m"], cols["y_m"]])
    step = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    dup = np.flatnonzero(step == 0.0)
    if dup.size:
        raise TrackError(f"{where(dup[0] + 1)}: same position as the previous point")
    repeated_first = bool(np.array_equal(pts[-1], pts[0]))
    m = k - 1 if repeated_first else k
    gap = 0.0 if repeated_first else float(np.linalg.norm(pts[-1] - pts[0]))
    spacing = float(np.median(step[: m - 1]))
    longest = float(np.max(step[: m - 1]))
    if gap > max(CLOSURE_SPACINGS * spacing, CLOSURE_LONGEST * longest):
        raise TrackError(
            f"{where(k - 1)}: the centreline does not close: its last point is {gap:.1f} m from "
            f"the first, more than {CLOSURE_LONGEST:g} times its longest segment ({longest:.2f} m) "
            f"and {CLOSURE_SPACINGS:g} times its median point spacing ({spacing:.2f} m)"
        )
    _check_edges(pts[:m], cols["w_tr_right_m"][:m], cols["w_tr_left_m"][:m], name, at)


def _check_edges(pts: FloatArray, w_right: FloatArray, w_left: FloatArray, name: str, at: Callable[[int], str]) -> None:
    """Raise if the edges cross themselves or each other, away from crossovers of the line.

    `at(i)` names point i in messages ("line 41" or "point 40").
    """
    width = float(np.max(w_right + w_left))
    centre = polyline_crossings(pts)
    if centre.shape[0] > MAX_BRIDGES:
        i, j = centre[0]
        raise TrackError(
            f"{name} {at(i)}: the centreline crosses itself {centre.shape[0]} times (first near "
            f"{at(j)}); are the points in order?"
        )
    bridges = []
    for i, j in centre:
        point, angle = crossing_point(pts, i, pts, j)
        if angle < BRIDGE_MIN_ANGLE:
            raise TrackError(
                f"{name} {at(i)}: the centreline crosses itself at {np.rad2deg(angle):.0f} degrees "
                f"near {at(j)}; a crossover must cross at 30 degrees or more"
            )
        bridges.append((point, width / np.sin(angle) + 2.0))
    left, right = offset_polylines(pts, w_right, w_left)
    checks = (
        ("the left edge crosses itself", left, None),
        ("the right edge crosses itself", right, None),
        ("the left and right edges cross", left, right),
    )
    for what, a, b in checks:
        b_poly = a if b is None else b
        for i, j in polyline_crossings(a, b):
            point, _ = crossing_point(a, i, b_poly, j)
            if any(np.linalg.norm(point - c) < reach for c, reach in bridges):
                continue
            raise TrackError(
                f"{name} {at(i)}: {what} near {at(j)} (widths too large for the "
                f"corner radius, or two parts of the track overlap)"
            )


def load_csv(path: str | os.PathLike[str], *, ds: float = DEFAULT_DS, smoothing: float = DEFAULT_SMOOTHING) -> Circuit:
    """Read, validate and build a circuit from a TUMFTM CSV file; its name is the file stem.

    Parameters
    ----------
    path : path-like
    ds : float, m
        Largest knot spacing of the reference line.
    smoothing : float, m
        Tube radius of the smoothed reference line (`from_centerline`); 0 interpolates.

    A file holds one row per centreline point, `x_m,y_m,w_tr_right_m,w_tr_left_m` (metres; widths
    from the point to the right and left track edge), under the header comment
    `# x_m,y_m,w_tr_right_m,w_tr_left_m`. The line is closed implicitly: the last point is followed
    by the first, so it should lie about one point spacing from it.
    """
    cl = read_csv(path)
    validate_centerline(cl.name, cl.x, cl.y, cl.w_right, cl.w_left, lines=cl.lines)
    stem = Path(path).stem
    try:
        return from_centerline(stem, cl.x, cl.y, cl.w_right, cl.w_left, ds=ds, smoothing=smoothing, lines=cl.lines)
    except TrackError as exc:  # name the file, as validation does
        msg = str(exc)
        raise TrackError(cl.name + msg[len(stem) :] if msg.startswith(stem) else msg) from exc


def write_centerline(
    path: str | os.PathLike[str],
    x: FloatArray,
    y: FloatArray,
    w_right: FloatArray,
    w_left: FloatArray,
) -> Path:
    """Write columns in the TUMFTM format (micrometre resolution) via a temporary file + rename."""
    path = Path(path)
    data = np.column_stack([x, y, w_right, w_left]).astype(float)
    with atomic_file(path, "w") as fh:
        np.savetxt(fh, data, fmt="%.6f", delimiter=",", header=HEADER[2:], comments="# ")
    return path


def save_csv(circuit: Circuit, path: str | os.PathLike[str]) -> Path:
    """Write a circuit's knots (x, y, w_right, w_left) as a TUMFTM CSV file; returns the path.

    Loading the file with ``smoothing=0`` gives the same reference line back to about 1e-5 m.
    """
    return write_centerline(path, circuit.x, circuit.y, circuit.w_right, circuit.w_left)
