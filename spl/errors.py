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
