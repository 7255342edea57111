"""promod: ProMoD, an adaptive human race-driver model for offline lap simulation."""

from promod.errors import ConfigError, DataError, ModelError, PromodError, TrackError

__version__ = "0.1.0"
__all__ = ["ConfigError", "DataError", "ModelError", "PromodError", "TrackError", "__version__"]
