"""The error classes every layer raises and the command line reports as one line (`footprobe CMD: error: ...`).

They live here, below the rig and the analysis, so that the command line can catch a drive fault or a bad log
without importing python-can, MuJoCo or the log reader."""

from __future__ import annotations


class DeviceError(RuntimeError):
    """A device did not answer, or answered wrongly."""


class NotConnectedError(DeviceError):
    """A device was used before connect() or after disconnect()."""


class DriveError(DeviceError):
    """A drive faulted, stopped answering, or refused a command."""


class ConfigError(ValueError):
    """A configuration (a TOML file, a field) that cannot be used; the message names the file and the field."""


class RecorderError(RuntimeError):
    """The recorder cannot open, write or close its log."""


class LogError(Exception):
    """A log that cannot be read as asked; the message says why and what to do."""


class TruncatedLogError(LogError):
    """A log that ends before its footer: a writer that died (`footprobe recover` saves what it holds)."""


# What the command line reports as one line and exit 2 (besides ValueError, OSError and TimeoutError).
REPORTED = (DeviceError, RecorderError, LogError)
