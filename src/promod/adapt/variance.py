"""Local conditioning of the target trajectory: processVariance and cond (Algorithm 2).

The raw covariance of a few demonstrations correlates weights across the whole lap; masked
once with a PSD taper F_k, an observation at one corner reaches only k metres along the lap.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from promod._types import FloatArray
from promod.errors import ModelError
from promod.model.target_trajectory import TargetTrajectory
from promod.promp import factor_matrix

__all__ = ["DEFAULT_BANDWIDTH", "KINDS", "Observation", "cond", "process_variance"]

#: Support radius k [m] of the Wendland taper F_k. Long enough for one corner complex (braking
#: zone, entry and apex lie within ~150 m of each other), short enough that the next corner but
#: one is out of reach: on the built-in circuits corners are 250-600 m apart. Beyond k the
#: masked covariance between basis weights is exactly zero, so a change leaks at most
#: k + 3 basis widths (36 m at the default 12 m basis) from the observation points.
DEFAULT_BANDWIDTH = 150.0
#: What an observation is for: the issue's JSON names (line: back into the corridor after a
#: failure; speed: lower target speed before a failure; envelope: a smaller excursion on a
#: completed lap; scaling: more speed on an acceleration interval).
KINDS = ("line", "speed", "envelope", "scaling")


@dataclass(frozen=True, eq=False)
class Observation:
    """One observation y*_s' (with its confidence Σ*_y) the target is conditioned on.

    A group of control points observed jointly: the three or more points of a speed adaptation
    keep the profile's shape only when conditioned together.

    Attributes
    ----------
    kind : {"line", "speed", "envelope", "scaling"}
    s : ndarray, shape (m,), m
        Control points s' on the reference line.
    variables : tuple of str
        Observed variables of the target ProMP, a subset of ("x", "y", "dt").
    y : ndarray, shape (m, q)
        Observed values (x, y in m; dt in s per grid step) in the order of `variables`.
    var : ndarray, shape (m, q)
        Observation variance per point and variable (m², s²); a (q,) array is the same at every
        point.
    s_ref : float, m
        The one place the log names (the excursion, the speed peak lowered, the interval start).
    info : dict
        What led to it (corner, excursion, factor), for the log.
    """

    kind: str
    s: FloatArray
    variables: tuple[str, ...]
    y: FloatArray
    var: FloatArray
    s_ref: float
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ModelError(f"observation kind must be one of {KINDS}, got {self.kind!r}")
        s = np.atleast_1d(np.asarray(self.s, dtype=float))
        y = np.asarray(self.y, dtype=float).reshape(s.size, len(self.variables))
        var = np.asarray(self.var, dtype=float)
        var = np.broadcast_to(var if var.ndim == 2 else var[None], (s.size, len(self.variables))).copy()
        if not (np.all(np.isfinite(y)) and np.all(var > 0)):
            raise ModelError(
                f"{self.kind} observation at s = {self.s_ref:.1f} m: values must be finite and variances > 0"
            )
        object.__setattr__(self, "s", s)
        object.__setattr__(self, "y", y)
        object.__setattr__(self, "var", var)
        object.__setattr__(self, "variables", tuple(self.variables))
        object.__setattr__(self, "s_ref", float(self.s_ref))

    def to_json(self) -> dict[str, Any]:
        """The log's record: what was conditioned, where, with which observation and variance."""
        return {
            "kind": self.kind,
            "s_m": self.s_ref,
            "points_s_m": self.s.tolist(),
            "variables": list(self.variables),
            "y": self.y.tolist(),
            "variance": self.var.tolist(),
            **({"info": self.info} if self.info else {}),
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Observation:
        return cls(
            d["kind"],
            np.array(d["points_s_m"]),
            tuple(d["variables"]),
            np.array(d["y"]),
            np.array(d["variance"]),
            d["s_m"],
            dict(d.get("info", {})),
        )


def process_variance(
    target: TargetTrajectory, *, bandwidth: float = DEFAULT_BANDWIDTH, kind: str = "wendland"
) -> TargetTrajectory:
    """processVariance: the target with Σ_w masked block-wise by the PSD taper F_k (Eq. (13)).

    The masked Σ_w keeps its diagonal (so each point's spread is the demonstrations') and stays
    positive semi-definite (Schur product theorem); correlations between basis weights further
    apart than `bandwidth` along the lap are removed, so conditioning one corner leaves corners
    beyond that reach unchanged.

    Parameters
    ----------
    target : TargetTrajectory
    bandwidth : float, m
        Support radius k of the taper (chordal distance between basis centres).
    kind : {"wendland", "gaspari_cohn", "gaussian"}

    Returns
    -------
    TargetTrajectory
        Same mean, masked covariance.
    """
    f = factor_matrix(target.promp.basis, bandwidth, kind)
    return TargetTrajectory(target.promp.masked(f), target.s, target.length, target.driver, target.track)


#: The variables each kind of observation is for: a line fix says where the car should be, a
#: speed fix how fast; each also observes the other variables where they are (kept).
MOVES = {"line": ("x", "y"), "envelope": ("x", "y"), "speed": ("dt",), "scaling": ("dt",)}


def cond(
    target: TargetTrajectory,
    observations: Sequence[Observation],
    *,
    keep_spread: bool = False,
    separate: bool = False,
) -> TargetTrajectory:
    """cond: condition the target on each observation in turn (Eq. (10)-(12)).

    The covariance is expected to be masked already (`process_variance`); conditioning keeps it
    local, as the posterior of a masked prior only changes within the taper's reach.

    keep_spread: take the posterior mean (Eq. (11)) but keep the covariance as it was: the
    distribution is shifted, not narrowed. The observations that keep the line or the speed
    where they are over a window (a few cm, a fraction of a percent) otherwise leave the
    driver's lap-to-lap spread there near zero, and laps sampled from the adapted target are
    then all alike.

    separate: the mean of the variables an observation is not for (`MOVES`) stays exactly
    where it was. Observing them where they are pins them at the observation's points only:
    between and beyond the points the demonstrations' line-speed covariances still carry the
    change over (a line fix at kestrevale's hairpin apex lowered the target speed 6 % in the
    braking zone 130 m before it, and the car spun there).
    """
    for obs in observations:
        cov = np.einsum("mq,qr->mqr", obs.var, np.eye(obs.var.shape[1]))  # (m, q, q), diagonal
        post = target.condition(obs.s, obs.y, cov, variables=obs.variables, joseph=False)
        p, q = target.promp, post.promp
        mean = q.mean
        if separate:
            nb = p.basis.n_basis
            mean = p.mean.copy()
            for i in p.var_index(MOVES[obs.kind]):
                mean[i * nb : (i + 1) * nb] = q.mean[i * nb : (i + 1) * nb]
        target = replace(post, promp=(p if keep_spread else q).with_mean(mean))  # keeps the Σ_w factor
    return target


def variances(target: TargetTrajectory, s: FloatArray | float, variables: Sequence[str]) -> FloatArray:
    """Variance of `variables` at points s under the target's distribution, shape (m, q)."""
    idx = target.promp.var_index(tuple(variables))
    c = target.promp.marginal_cov(np.atleast_1d(np.asarray(s, dtype=float)))
    return np.stack([c[:, i, i] for i in idx], axis=1)


#: An observation's variance is at most this share of the distribution's own there, so that the
#: mean moves at least 1/(1 + REL_VAR) ≈ 95 % of the way to it, also where an earlier observation
#: already made the distribution sure of itself (there a fixed variance would move it half way,
#: then a third, …: repeated fixes at one corner would stall).
REL_VAR = 0.05


def observation_variance(
    target: TargetTrajectory, s: FloatArray, variables: Sequence[str], ceiling: Sequence[float] | FloatArray
) -> FloatArray:
    """Per point and variable min(ceiling, REL_VAR × the target's variance there), shape (m, q),
    floored at 1e-12 of the ceiling (a variance never reaches zero)."""
    ceiling = np.broadcast_to(np.asarray(ceiling, dtype=float), (np.size(s), len(variables)))
    own = variances(target, s, variables)
    return np.maximum(np.minimum(ceiling, REL_VAR * own), 1e-12 * ceiling)
