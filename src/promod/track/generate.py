"""Procedural race circuits: a seeded mix of hairpins, chicanes, sweepers and straights.

Closed by construction and redrawn from the same generator until valid, so a seed always gives
the same circuit.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from promod._types import FloatArray
from promod.errors import TrackError
from promod.track.circuit import Circuit, TrackWarning, from_centerline
from promod.track.geometry import close_approaches, polyline_crossings

# corner kinds: (turn angle range [deg], radius range [m]); radii of the reference line
CORNER_KINDS: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "hairpin": ((150.0, 185.0), (15.0, 25.0)),
    "slow": ((70.0, 120.0), (25.0, 45.0)),
    "medium": ((45.0, 100.0), (45.0, 110.0)),
    "sweeper": ((25.0, 75.0), (150.0, 400.0)),
    "kink": ((8.0, 20.0), (250.0, 600.0)),
}
CHICANE_TURN = (25.0, 50.0)  # deg, each of the two opposite bends
CHICANE_RADIUS = (20.0, 45.0)  # m
CHICANE_GAP = (5.0, 40.0)  # m, straight between the two bends
WIDTH_RANGE = (10.0, 16.0)  # m, total width w_left + w_right
MIN_RADIUS = 15.0  # m, smallest reference-line radius
INSIDE_MARGIN = 3.0  # m, the radius exceeds the inside width by at least this
EDGE_GAP = 10.0  # m, clear ground between the edges of separate parts of the track
MAX_STRAIGHT = 1100.0  # m, longest straight (the main one has its two halves)
MAX_ATTEMPTS = 400
_STEP = 1.0  # m, integration step inside corners (the points are exact for their own curve)
_POINT_SPACING = 2.0  # m, spacing of the generated centreline points


@dataclass(frozen=True)
class _Corner:
    turn: float  # rad, signed (> 0 left)
    radius: float  # m
    kind: str

    @property
    def clothoid(self) -> float:
        """Length of each clothoid [m]: about a third of the corner, 5 to 80 m."""
        arc = abs(self.turn) * self.radius
        return min(max(0.3 * arc, min(5.0, 0.5 * arc)), 80.0)

    @property
    def length(self) -> float:
        """Arc length of the whole corner [m]: turn = (arc + clothoid) / radius."""
        return abs(self.turn) * self.radius + self.clothoid

    def local_path(self) -> tuple[FloatArray, FloatArray]:
        """Points (P, 2) [m] and headings (P,) [rad] from (0, 0) heading 0, every ~_STEP."""
        lc, total = self.clothoid, self.length
        n = max(int(np.ceil(total / _STEP)), 8)
        t = np.linspace(0.0, total, n + 1)
        k = np.sign(self.turn) / self.radius
        kappa = k * np.clip(np.minimum(t, total - t) / lc, 0.0, 1.0)
        h = total / n
        psi = np.concatenate([[0.0], np.cumsum(0.5 * h * (kappa[1:] + kappa[:-1]))])
        c, s = np.cos(psi), np.sin(psi)
        xy = np.column_stack(
            [
                np.concatenate([[0.0], np.cumsum(0.5 * h * (c[1:] + c[:-1]))]),
                np.concatenate([[0.0], np.cumsum(0.5 * h * (s[1:] + s[:-1]))]),
            ]
        )
        return xy, psi


def _draw_corners(rng: np.random.Generator, target: float) -> list[_Corner] | None:
    """A shuffled set of corners whose signed turns sum to +2π, or None to redraw.

    Longer laps get more slow and medium corners. Right-hand corners are picked at random
    until the left ones, scaled by at most ±25 %, make up one turn more than the right ones.
    """
    extra = max(int(round((target - 3000.0) / 800.0)), 0)
    counts = {
        "hairpin": int(rng.integers(1, 3)),
        "slow": int(rng.integers(2, 4)) + extra // 2,
        "medium": int(rng.integers(1, 4)) + extra - extra // 2,
        "sweeper": int(rng.integers(2, 4)),
        "kink": int(rng.integers(0, 3)),
    }
    kinds = [k for k, c in counts.items() for _ in range(c)]
    angle = np.array([np.deg2rad(rng.uniform(*CORNER_KINDS[k][0])) for k in kinds])
    radius = np.array([rng.uniform(*CORNER_KINDS[k][1]) for k in kinds])
    want_right = 0.5 * (angle.sum() - 2.0 * np.pi)  # right-hand turning for an unscaled sum
    sign = np.ones(len(kinds))
    right = 0.0
    for i in rng.permutation(len(kinds)):
        if right + angle[i] <= 1.1 * want_right:
            sign[i] = -1.0
            right += angle[i]
    left = float(np.sum(angle[sign > 0]))
    scale = (2.0 * np.pi + right) / left  # left turns make up one turn plus the right ones
    if not 0.75 <= scale <= 1.25:
        return None
    angle = np.where(sign > 0, angle * scale, angle)
    if np.any(angle[np.array(kinds) == "hairpin"] > np.deg2rad(190.0)):
        return None
    order = rng.permutation(len(kinds))
    return [_Corner(float(sign[i] * angle[i]), float(radius[i]), kinds[i]) for i in order]


def _chicane(rng: np.random.Generator) -> tuple[_Corner, _Corner]:
    turn = np.deg2rad(rng.uniform(*CHICANE_TURN)) * (1.0 if rng.random() < 0.5 else -1.0)
    r1, r2 = rng.uniform(*CHICANE_RADIUS, size=2)
    return _Corner(float(turn), float(r1), "chicane"), _Corner(float(-turn), float(r2), "chicane")


def _solve_straights(
    directions: FloatArray,
    desired: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    rhs: FloatArray,
) -> FloatArray | None:
    """Lengths lower ≤ L ≤ upper nearest to `desired` (relative squares) with Σ L_k u_k = rhs.

    `directions` (n,) [rad] gives the unit vectors u_k. An active set fixes lengths that leave
    their bounds at the bound they crossed. Returns None when no such lengths are found.
    """
    u = np.vstack([np.cos(directions), np.sin(directions)])  # (2, n)
    weight = desired**2  # inverse of the relative-deviation metric
    fixed = np.zeros(desired.size, dtype=bool)
    value = np.zeros(desired.size)
    for _ in range(desired.size + 1):
        free = ~fixed
        target = rhs - u[:, fixed] @ value[fixed]
        uf, wf = u[:, free], weight[free]
        gram = (uf * wf) @ uf.T
        if free.sum() < 2 or np.linalg.cond(gram) > 1e8:
            return None
        lam = np.linalg.solve(gram, target - uf @ desired[free])
        lengths = value.copy()
        lengths[free] = desired[free] + wf * (uf.T @ lam)
        low = free & (lengths < lower - 1e-9)
        high = free & (lengths > upper + 1e-9)
        if not (low.any() or high.any()):
            return lengths
        value[low], value[high] = lower[low], upper[high]
        fixed |= low | high
    return None


def _widths(rng: np.random.Generator, frac: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Smoothly varying right and left widths [m] at lap fractions `frac` (K,)."""
    base = rng.uniform(WIDTH_RANGE[0] + 0.5, WIDTH_RANGE[1] - 1.0)
    total = np.full(frac.shape, base)
    offset = np.zeros(frac.shape)
    for harmonic in range(1, 4):
        a, b = rng.normal(0.0, 0.5 / harmonic, size=2)
        phase = rng.uniform(0.0, 2 * np.pi, size=2)
        total += a * np.sin(2 * np.pi * harmonic * frac + phase[0])
        offset += 0.3 * b * np.sin(2 * np.pi * harmonic * frac + phase[1])
    total = np.clip(total, WIDTH_RANGE[0] + 0.2, WIDTH_RANGE[1] - 0.2)
    offset = np.clip(offset, -0.5, 0.5)
    return 0.5 * total - offset, 0.5 * total + offset


def _draft(rng: np.random.Generator, length_range: tuple[float, float]) -> FloatArray | None:
    """One draft centreline, points (K, 2) [m] every ~2 m from (0, 0) heading +x, or None."""
    span = length_range[1] - length_range[0]
    target = rng.uniform(length_range[0] + 0.1 * span, length_range[1] - 0.1 * span)
    corners = _draw_corners(rng, target)
    if corners is None:
        return None
    # elements: ("S", index of straight) or a corner; a straight after every corner, chicanes
    # split some straights, the main straight (start/finish inside) is split at s = 0
    n_chicanes = int(rng.integers(1, 3))
    chicane_at = set(rng.choice(len(corners) - 1, size=n_chicanes, replace=False).tolist())
    elements: list[object] = []
    desired: list[float] = []
    lower: list[float] = []
    gaps: list[int] = []  # straights inside chicanes

    def straight(kind: str) -> None:
        elements.append(("S", len(desired)))
        if kind == "main":
            desired.append(rng.uniform(300.0, 550.0))
            lower.append(200.0)
        elif kind == "gap":
            gaps.append(len(desired))
            desired.append(rng.uniform(*CHICANE_GAP))
            lower.append(CHICANE_GAP[0])
        else:
            p = rng.random()  # short 40 %, medium 35 %, long 25 %
            span = (40.0, 120.0) if p < 0.4 else (120.0, 350.0) if p < 0.75 else (350.0, 800.0)
            desired.append(rng.uniform(*span))
            lower.append(20.0)

    straight("main")
    for i, corner in enumerate(corners):
        elements.append(corner)
        if i == len(corners) - 1:
            straight("main")
        elif i in chicane_at:
            straight("any")
            first, second = _chicane(rng)
            elements.append(first)
            straight("gap")
            elements.append(second)
            straight("any")
        else:
            straight("any")
    desired_arr, lower_arr = np.array(desired), np.array(lower)
    corner_len = sum(e.length for e in elements if isinstance(e, _Corner))
    spare = target - corner_len
    if spare < 1.2 * lower_arr.sum():
        return None
    desired_arr *= spare / desired_arr.sum()
    # walk the elements: headings of straights, displacement of the corners
    heading, shift = 0.0, np.zeros(2)
    directions = np.zeros(desired_arr.size)
    paths = []
    for e in elements:
        if isinstance(e, _Corner):
            xy, psi = e.local_path()
            c, s = np.cos(heading), np.sin(heading)
            rot = np.array([[c, -s], [s, c]])
            paths.append((xy @ rot.T, psi + heading))
            shift += paths[-1][0][-1]
            heading += e.turn
        else:
            directions[e[1]] = heading
            paths.append(None)
    upper = np.minimum(2.5 * desired_arr + 50.0, MAX_STRAIGHT)
    upper[[0, -1]] = 0.5 * MAX_STRAIGHT  # the two halves of the main straight
    upper[np.array(gaps, dtype=np.int64)] = CHICANE_GAP[1]
    lengths = _solve_straights(directions, desired_arr, lower_arr, upper, -shift)
    if lengths is None:
        return None
    # assemble the points every ~_POINT_SPACING along each element
    pieces, start = [], np.zeros(2)
    for e, path in zip(elements, paths, strict=True):
        if path is None:
            d = np.array([np.cos(directions[e[1]]), np.sin(directions[e[1]])])
            n = max(int(np.ceil(lengths[e[1]] / _POINT_SPACING)), 1)
            t = np.linspace(0.0, lengths[e[1]], n + 1)[:-1]
            pieces.append(start + t[:, None] * d)
            start = start + lengths[e[1]] * d
        else:
            xy = path[0]
            keep = max(int(round(_POINT_SPACING / _STEP)), 1)
            pieces.append(start + xy[:-1:keep])
            start = start + xy[-1]
    return np.vstack(pieces)


def _problems(circuit: Circuit) -> bool:
    """Whether a built draft breaks a rule: edges crossing, parts too near, radius too small."""
    k = np.abs(circuit.curvature)
    inside = np.where(circuit.curvature > 0, circuit.w_left, circuit.w_right)
    if k.max() > 1.0 / MIN_RADIUS + 1e-4:
        return True
    if np.any(inside + INSIDE_MARGIN > 1.0 / np.maximum(k, 1e-9)):
        return True
    stride = 2
    centre = np.column_stack([circuit.x, circuit.y])[::stride]
    left, right = circuit.left_boundary[::stride], circuit.right_boundary[::stride]
    if any(polyline_crossings(p).size for p in (centre, left, right)):
        return True
    if polyline_crossings(left, right).size:
        return True
    reach = 0.5 * (circuit.w_left + circuit.w_right)[::stride] + 0.5 * EDGE_GAP
    return bool(close_approaches(centre, circuit.s[::stride], circuit.length, reach).size)


def generate_circuit(
    seed: int, *, name: str | None = None, length_range: tuple[float, float] = (3000.0, 7000.0)
) -> Circuit:
    """A realistic closed race circuit drawn from `seed`.

    The circuit has 1–2 hairpins (R 15–25 m), slow and medium corners (more on longer laps),
    2–3 fast sweepers (R 150–400 m), kinks, 1–2 chicanes, straights up to 1.1 km (the
    start/finish line lies on the main straight), left and right turns, a total width of
    10–16 m varying smoothly,
    no reference-line radius below 15 m or below the inside width + 3 m, no crossing of either
    edge, and at least 10 m between the edges of separate parts of the track. Half of the
    circuits run clockwise.

    Parameters
    ----------
    seed : int
        Seed of the `numpy.random.Generator` (PCG64) that draws everything.
    name : str, optional
        Circuit name; default ``"generated-<seed>"``.
    length_range : (float, float), m
        Range of the lap length, lo ≥ 1500 (below about 2500 m the corners rarely fit).

    Returns
    -------
    Circuit
        Reference line through the designed centreline (no smoothing), ds = 1 m.

    Raises
    ------
    TrackError
        If no valid circuit is found in MAX_ATTEMPTS drafts (a too narrow `length_range`).

    A circuit is drawn as a sequence of corners (clothoid in, arc, clothoid out) joined by
    straights. The signed corner angles sum to one full turn, so the heading closes by
    construction; the straight lengths are then solved, as close as possible to drawn lengths, so
    that the position closes too (a small least-squares problem with two equality constraints and
    lower bounds). Drafts whose edges cross, whose separate parts come too near each other, or whose
    length falls outside the requested range are redrawn from the same generator, so a seed always
    gives the same circuit.
    """
    lo, hi = (float(v) for v in length_range)
    if not (1500.0 <= lo < hi):
        raise TrackError(f"length_range must satisfy 1500 <= lo < hi [m], got {length_range}")
    rng = np.random.default_rng(seed)
    name = name or f"generated-{seed}"
    for _ in range(MAX_ATTEMPTS):
        points = _draft(rng, (lo, hi))
        if points is None:
            continue
        mirror = rng.random() < 0.5
        if polyline_crossings(points[::2]).size:  # cheap first look before building
            continue
        seg = np.linalg.norm(np.diff(np.vstack([points, points[:1]]), axis=0), axis=1)
        frac = np.concatenate([[0.0], np.cumsum(seg)[:-1]]) / seg.sum()
        w_right, w_left = _widths(rng, frac)
        if mirror:  # reflect y: left turns become right turns, the edges swap sides
            points = points * np.array([1.0, -1.0])
            w_right, w_left = w_left, w_right
        with warnings.catch_warnings(record=True) as narrowed:
            warnings.simplefilter("always", TrackWarning)
            circuit = from_centerline(name, points[:, 0], points[:, 1], w_right, w_left, smoothing=0.0)
        if narrowed or not lo <= circuit.length <= hi or _problems(circuit):
            continue
        return circuit
    raise TrackError(
        f"{name}: no valid circuit in {MAX_ATTEMPTS} drafts for length_range {length_range}; widen the range"
    )
