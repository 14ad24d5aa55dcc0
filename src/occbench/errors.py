"""Errors that the entry points report as one line (cause and path or key) instead of a traceback."""


class OccbenchError(Exception):
    """Base of every error caused by bad input: a config value, a dataset file, a checkpoint."""


class ConfigError(OccbenchError, ValueError):
    """A config key is missing, unknown or out of range (a ``ValueError``, as a constructor refusing an
    argument raises)."""


class DataError(OccbenchError):
    """A dataset root, file or value does not match what the loader expects."""


class CheckpointError(OccbenchError, ValueError):
    """A checkpoint belongs to another stage or model shape, or cannot be read."""


class OutputError(OccbenchError):
    """An output file cannot be written: a full disk, a read-only or missing folder."""
