"""What every real camera backend adds to :class:`rig.interfaces.Camera`.

- a **controls report**: for each control the backend was asked to fix (exposure, gain,
  auto exposure, auto gain, white balance, gamma, ...), whether it could (``"set"``),
  could not because the device or driver lacks it (``"unsupported"``), or tried and
  failed (``"failed"``), with a sentence saying what happened. Backends never fail
  silently: a camera that cannot switch off its gamma says so here, and a user then
  calibrates a response curve (:mod:`rig.devices.radiometry`).
- **frame timestamps**: ``last_frame_time_s``, the ``time.monotonic()`` seconds at which
  the last returned frame's exposure started (or the best estimate the backend has),
  and ``last_frame_id``, a counter or device frame number. :mod:`rig.devices.sync`
  uses them to reject frames exposed before the pattern was on screen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from reflectance6d.errors import ConfigError, DeviceError

from ..interfaces import Camera

__all__ = ["ControlState", "ControlReport", "DeviceCamera", "check_exposure_s"]

ControlState = Literal["set", "unsupported", "failed"]


@dataclass(frozen=True)
class ControlReport:
    """Outcome of setting one camera control.

    state : "set", "unsupported" (the device/driver has no such control) or "failed"
    detail : human-readable sentence (what was requested, what the device answered)
    """

    state: ControlState
    detail: str = ""

    def to_dict(self) -> dict:
        return {"state": self.state, "detail": self.detail}


def check_exposure_s(seconds: float) -> float:
    """Validate an exposure time; return it as float. Raises ConfigError naming it."""
    try:
        t = float(seconds)
    except (TypeError, ValueError):
        raise ConfigError(f"exposure {seconds!r} is not a number of seconds") from None
    if not (math.isfinite(t) and t > 0):
        raise ConfigError(f"exposure {seconds!r} s must be a positive finite number of seconds")
    return t


class DeviceCamera(Camera):
    """Base of the real camera backends: controls report, timestamps, closed-state checks."""

    def __init__(self) -> None:
        self._controls: dict[str, ControlReport] = {}
        self._closed = False
        self.last_frame_time_s: float | None = None
        self.last_frame_id: int | None = None

    @property
    def controls(self) -> dict[str, ControlReport]:
        """Control name → :class:`ControlReport` (a copy)."""
        return dict(self._controls)

    @property
    def exposure_controlled(self) -> bool:
        """True when set_exposure really changes the sensor's exposure time."""
        rep = self._controls.get("exposure")
        return rep is not None and rep.state == "set"

    def _report(self, name: str, state: ControlState, detail: str = "") -> None:
        self._controls[name] = ControlReport(state, detail)

    def _check_open(self) -> None:
        if self._closed:
            raise DeviceError(f"{type(self).__name__} is closed")

    def describe(self) -> dict:
        """Plain-data description for capture metadata."""
        return {
            "backend": type(self).__name__,
            "shape": list(self.shape),
            "channels": self.channels,
            "saturation_dn": self.saturation_dn,
            "exposure_s": self.exposure_s,
            "controls": {k: v.to_dict() for k, v in self._controls.items()},
        }

    def close(self) -> None:
        self._closed = True
