"""ProMP math: Gaussian RBF basis over s, weight distribution fit, sampling, conditioning, taper.

Plain numpy, independent of tracks and cars: the model package builds the target trajectory on it.
"""

from promod.promp.basis import Basis
from promod.promp.promp import ProMP, ridge_weights
from promod.promp.taper import (
    TAPER_KINDS,
    centre_distance,
    factor_matrix,
    mask_covariance,
    taper_function,
)

__all__ = [
    "TAPER_KINDS",
    "Basis",
    "ProMP",
    "centre_distance",
    "factor_matrix",
    "mask_covariance",
    "ridge_weights",
    "taper_function",
]
