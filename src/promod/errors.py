"""The one exception family of promod.

Every error a user can cause is a `PromodError`; input errors are also `ValueError`s. Messages
say what, where, why and, where there is one, the way out. The CLI turns them into one line on
stderr and exit code 2.
"""


class PromodError(Exception):
    """Base of every error promod raises on purpose."""


class TrackError(PromodError, ValueError):
    """A circuit file or circuit geometry is invalid."""


class DataError(PromodError, ValueError):
    """A dataset, log or mapping is invalid."""


class ConfigError(PromodError, ValueError):
    """A preset, setup or option is invalid."""


class ModelError(PromodError):
    """A model cannot be built or evaluated (numerics, missing artifact)."""
