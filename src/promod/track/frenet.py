"""Frenet coordinates on a circuit: (x, y) → (s, n) by projection, and its inverse.

`s` is the distance along the reference line, wrapped to [0, length); `n` is the signed offset,
positive to the left of the driving direction. The projection is the foot point of the point on
the periodic cubic reference line (Newton's method on ⟨p − c(s), c'(s)⟩ = 0, in `_kernels`),
which is continuous across the start/finish line because the line itself is periodic.
Other packages' numba kernels call the compiled `eval_line(cx, cy, ds, length, s)` and
`project_point(cx, cy, ds, length, px, py, s0)` re-exported here (never `_kernels`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from promod._types import FloatArray
from promod.track import _kernels
from promod.track._kernels import eval_line, interp_knots, project_point

__all__ = ["eval_line", "interp_knots", "project_point", "to_cartesian", "to_frenet"]

if TYPE_CHECKING:
    from promod.track.circuit import Circuit


def to_frenet(
    circuit: Circuit, x: FloatArray, y: FloatArray, s_hint: FloatArray | None = None
) -> tuple[FloatArray, FloatArray]:
    """Project points onto the reference line of `circuit`.

    Without `s_hint`, each point starts from its nearest knot (a k-d tree), which is on the
    right leg of a hairpin for any point on the track; with it (e.g. a car's previous s), Newton's
    method starts there, which is faster and follows a car through a crossover (Suzuka's bridge),
    where the nearest knot may lie on the other level.

    Parameters
    ----------
    circuit : Circuit
    x, y : array_like, m
        Points, any broadcastable shapes.
    s_hint : array_like, optional, m
        Start values of s, broadcastable to the points' shape.

    Returns
    -------
    s : ndarray, m
        Distance along the reference line in [0, length), the points' broadcast shape.
    n : ndarray, m
        Lateral offset, > 0 left of the driving direction, same shape.
    """
    x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    shape = x.shape
    px, py = np.ascontiguousarray(x.ravel()), np.ascontiguousarray(y.ravel())
    if s_hint is None:
        _, idx = circuit._tree.query(np.column_stack([px, py]))
        s0 = circuit.s[idx]
    else:
        s0 = np.ascontiguousarray(np.broadcast_to(np.asarray(s_hint, float), shape).ravel())
    out_s, out_n = np.empty_like(px), np.empty_like(px)
    _kernels.project_batch(
        circuit.cx, circuit.cy, circuit.ds, circuit.length, px, py, s0, out_s, out_n
    )
    return out_s.reshape(shape), out_n.reshape(shape)


def to_cartesian(
    circuit: Circuit, s: FloatArray, n: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Points n metres left of the reference line at distance s, and the line heading there.

    Parameters
    ----------
    circuit : Circuit
    s, n : array_like, m
        Distance along the line (any real value; wraps at `circuit.length`) and lateral offset.

    Returns
    -------
    x, y : ndarray, m
        Positions, the broadcast shape of s and n.
    heading : ndarray, rad
        Heading of the reference line at s, in (-π, π].
    """
    s, n = np.broadcast_arrays(np.asarray(s, dtype=float), np.asarray(n, dtype=float))
    shape = s.shape
    s, n = np.ascontiguousarray(s.ravel()), np.ascontiguousarray(n.ravel())
    x, y, psi = np.empty_like(s), np.empty_like(s), np.empty_like(s)
    _kernels.to_cartesian_batch(circuit.cx, circuit.cy, circuit.ds, circuit.length, s, n, x, y, psi)
    return x.reshape(shape), y.reshape(shape), psi.reshape(shape)
