"""The error types rapt raises. Every message names the file, key or value and says the fix."""

from __future__ import annotations


class RaptError(Exception):
    """Base class for every error rapt raises on purpose."""


class DataError(RaptError, ValueError):
    """A dataset is malformed: wrong shapes, missing keys, non-finite values, unreadable file."""


class ConfigError(RaptError, ValueError):
    """A configuration field has an invalid value."""


class CheckpointError(RaptError):
    """A checkpoint directory is missing, corrupted, tampered with or of an unknown schema."""


class NotFittedError(RaptError, RuntimeError):
    """An object was used before fit() / calibrate()."""


class MissingDependencyError(RaptError, ImportError):
    """An optional dependency is needed: the message gives the pip command."""
