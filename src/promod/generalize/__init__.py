"""Track generalization (Algorithm 1): ProMoD on a circuit it has never seen.

From the circuit's boundaries (BuildDrivingLine), the driver's corner experience on known tracks
(BuildProMP, EstimateVariance), sampled and reconstructed lines with QSS speeds (EstimateSpeed)
to a target trajectory, and the preparation and warm-up laps on a growing share of the envelope.
"""

from promod.generalize.driving_line import MeanLine, build_driving_line
from promod.generalize.experience import (
    EXPERIENCE_FILE,
    Experience,
    TrackExperience,
    attach_experience,
    build_experience,
    build_promp,
    experience_from_dataset,
    experience_path,
    load_experience,
)
from promod.generalize.generalization import Generalization, generalize_track
from promod.generalize.reconstruct import reconstruct
from promod.generalize.speed import estimate_speed
from promod.generalize.variance import estimate_variance

__all__ = [
    "EXPERIENCE_FILE",
    "Experience",
    "Generalization",
    "MeanLine",
    "TrackExperience",
    "attach_experience",
    "build_driving_line",
    "build_experience",
    "build_promp",
    "estimate_speed",
    "estimate_variance",
    "experience_from_dataset",
    "experience_path",
    "generalize_track",
    "load_experience",
    "reconstruct",
]
