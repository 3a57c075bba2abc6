"""Errors the study raises on bad input; each names the file, row, key or parameter."""


class SplError(Exception):
    """Base class of every error `spl` raises on purpose."""


class ConfigError(SplError, ValueError):
    """An unknown profile or key, a wrong type or an impossible value in the configuration."""


class InputFormatError(SplError, ValueError):
    """An input file that does not have the expected format; the message names the file."""


class ScanFormatError(InputFormatError):
    """A `velodyne_sync/<utime>.bin` file that cannot be decoded."""


class GroundTruthError(InputFormatError):
    """A `groundtruth_<date>.csv` file that cannot be used."""


class MissingInputError(SplError, FileNotFoundError):
    """A required input is absent; the message lists every place that was searched."""


class ChangedInputError(SplError):
    """A recorded output that is not what its stage recorded (truncated, edited, removed): the
    message names the file, what was recorded and what was found, and the command that rewrites it."""


class UndeclaredInputError(SplError):
    """A stage read a stage spl/stages/__init__.py does not list in its `reads`: that stage's output digests
    would be missing from its cache key."""
