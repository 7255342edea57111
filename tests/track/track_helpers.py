"""Independent geometry for the track tests (brute force, no promod code)."""

import numpy as np


def brute_force_crossings(a: np.ndarray, b: np.ndarray | None = None, chunk: int = 256) -> int:
    """Number of crossing segment pairs of closed polylines, by testing every pair.

    Orientation tests on all pairs (proper crossings only), in chunks of rows; with b omitted,
    self-crossings of a without neighbouring segments.
    """
    same = b is None
    b = a if same else b
    p0, p1 = a, np.roll(a, -1, axis=0)
    q0, q1 = b, np.roll(b, -1, axis=0)

    def orient(o, d, pts):  # o, d: (n, 1, 2) segment start/end; pts: (1, m, 2)
        return (d[..., 0] - o[..., 0]) * (pts[..., 1] - o[..., 1]) - (d[..., 1] - o[..., 1]) * (pts[..., 0] - o[..., 0])

    count = 0
    m = q0.shape[0]
    for start in range(0, p0.shape[0], chunk):
        i = np.arange(start, min(start + chunk, p0.shape[0]))
        a0, a1 = p0[i][:, None], p1[i][:, None]
        d1, d2 = orient(a0, a1, q0[None]), orient(a0, a1, q1[None])
        d3 = orient(q0[None], q1[None], a0)
        d4 = orient(q0[None], q1[None], a1)
        hit = (d1 * d2 < 0) & (d3 * d4 < 0)
        if same:
            j = np.arange(m)[None, :]
            gap = np.abs(i[:, None] - j)
            hit &= (gap > 1) & (gap < m - 1)
        count += int(hit.sum())
    return count // 2 if same else count


def menger_curvature(points: np.ndarray) -> np.ndarray:
    """Signed curvature [1/m] of the circle through each point and its two neighbours (closed)."""
    a, b, c = np.roll(points, 1, axis=0), points, np.roll(points, -1, axis=0)
    ab, bc, ca = (np.linalg.norm(v, axis=1) for v in (b - a, c - b, a - c))
    cross = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
    return 2.0 * cross / (ab * bc * ca)


def corners(curvature: np.ndarray, ds: float, threshold: float = 1.0 / 1000.0) -> list[dict]:
    """Corners as runs of |κ| > threshold with one sign: turn [rad], min radius [m], span [m].

    Runs wrap around the start/finish line.
    """
    k = np.asarray(curvature)
    sign = np.where(k > threshold, 1, np.where(k < -threshold, -1, 0))
    start = int(np.flatnonzero(sign == 0)[0]) if np.any(sign == 0) else 0
    order = np.roll(np.arange(k.size), -start)
    runs, current = [], []
    for idx in order:
        if current and sign[idx] != sign[current[-1]]:
            runs.append(current)
            current = []
        current.append(idx)
    runs.append(current)
    out = []
    for run in runs:
        if sign[run[0]] == 0:
            continue
        out.append(
            {
                "turn": float(np.sum(k[run]) * ds),
                "min_radius": float(1.0 / np.max(np.abs(k[run]))),
                "start": float(run[0] * ds),
                "end": float(run[-1] * ds),
            }
        )
    return out


def straights(curvature: np.ndarray, ds: float, threshold: float = 1.0 / 2000.0) -> list[float]:
    """Lengths [m] of runs of |κ| < threshold (wrapping around the lap)."""
    flat = np.abs(curvature) < threshold
    if flat.all():
        return [flat.size * ds]
    start = int(np.flatnonzero(~flat)[0])
    f = np.roll(flat, -start)
    lengths, run = [], 0
    for v in f:
        if v:
            run += 1
        elif run:
            lengths.append(run * ds)
            run = 0
    if run:
        lengths.append(run * ds)
    return lengths
