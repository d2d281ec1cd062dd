"""Error hierarchy shared by every package.

Each error derives from the builtin that fits it, so callers can catch either the
project's class or the builtin. Messages carry the offending value and say what was
expected.
"""

__all__ = [
    "Reflectance6DError",
    "ConfigError",
    "ShapeError",
    "TransportFileError",
    "StoreError",
    "SchemaError",
    "DeviceError",
    "DeviceTimeoutError",
    "SafetyError",
    "CalibrationError",
    "DeviceStoppedError",
    "DeviceConnectionError",
    "JournalError",
    "SamplingWarning",
]


class Reflectance6DError(Exception):
    """Root of every error this project raises on purpose."""


class ConfigError(Reflectance6DError, ValueError):
    """A scene, run or rig configuration is malformed (unknown key, bad value)."""


class ShapeError(Reflectance6DError, ValueError):
    """An array has the wrong shape, dtype or contains NaN/inf."""


class TransportFileError(Reflectance6DError, ValueError):
    """A transport `.npz` file is missing fields or its shapes disagree."""


class StoreError(Reflectance6DError, OSError):
    """A field store is missing, foreign or damaged."""


class SchemaError(StoreError):
    """A field store was written with a schema this version cannot read."""


class DeviceError(Reflectance6DError, RuntimeError):
    """A device (projector, camera, positioner) failed or reported a fault."""


class DeviceTimeoutError(DeviceError, TimeoutError):
    """A device did not answer within its deadline."""


class SafetyError(Reflectance6DError, ValueError):
    """A motion target or speed lies outside the configured safe workspace."""


class CalibrationError(Reflectance6DError, ValueError):
    """Calibration input cannot be used (too few boards, degenerate motion, ...)."""


class DeviceStoppedError(DeviceError):
    """A device stopped itself: protective or emergency stop, a G-code ALARM."""


class DeviceConnectionError(DeviceError, ConnectionError):
    """The connection to a device was refused, dropped or never answered."""


class JournalError(Reflectance6DError, OSError):
    """A capture journal is damaged, belongs to another run, or would exceed its size limit."""


class SamplingWarning(UserWarning):
    """Fewer measurements than the requested sparsity needs: supports were capped, or
    rows still had signal left when their support was full (a warning, not an error:
    the result is still bounded, but it is an approximation)."""
