"""Device interfaces: projector, camera, positioner, and the rig protocol.

The **rig protocol** is all a capture method needs. Any object with these members —
a real rig, a simulated one, a third party's renderer — can be captured by every
method::

    rig.projector_shape   -> (Hp, Wp)
    rig.camera_shapes     -> ((Hc, Wc), ...)    one per camera or virtual view
    rig.channels          -> C (1 or 3)
    rig.acquire(pattern)  -> [ (Hc, Wc, C) float32, ... ]
    rig.noise_sigma()     -> [ float, ... ]     noise std of acquire's output, per camera

``pattern`` is a projector image (Hp, Wp) or (Hp, Wp, C), float in [0, 1] (1 = full
projector intensity). ``acquire`` returns linear radiometric images with the projector
black level and the camera dark level already subtracted; HDR bracketing happens
behind it. ``noise_sigma`` is in the same units (0 for a noise-free simulation).

The device classes below are what a :class:`rig.device_rig.DeviceRig` combines into
a rig: a projector that shows a pattern and returns once it is on screen, cameras
that return raw frames at a set exposure, and positioners that move a camera.
"""

from __future__ import annotations

import abc
from typing import Protocol, runtime_checkable

import numpy as np

from reflectance6d.errors import ShapeError

__all__ = ["Rig", "Projector", "Camera", "CameraWrapper", "Positioner", "validate_pattern"]


@runtime_checkable
class Rig(Protocol):
    """What every capture method talks to. See the module docstring."""

    @property
    def projector_shape(self) -> tuple[int, int]: ...

    @property
    def camera_shapes(self) -> tuple[tuple[int, int], ...]: ...

    @property
    def channels(self) -> int: ...

    def acquire(self, pattern: np.ndarray) -> list[np.ndarray]: ...

    def noise_sigma(self) -> list[float]: ...


class Projector(abc.ABC):
    """A projector (or a screen) that shows one pattern at a time."""

    @property
    @abc.abstractmethod
    def shape(self) -> tuple[int, int]:
        """(Hp, Wp) pixels."""

    @property
    def channels(self) -> int:
        return 1

    @abc.abstractmethod
    def show(self, pattern: np.ndarray) -> None:
        """Display ``pattern`` (Hp, Wp[, C]) in [0, 1]; return once it is on screen."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release the display."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class Camera(abc.ABC):
    """A camera that returns raw frames (digital numbers) at a set exposure."""

    @property
    @abc.abstractmethod
    def shape(self) -> tuple[int, int]:
        """(H, W) pixels of a returned frame."""

    @property
    def channels(self) -> int:
        return 1

    @property
    @abc.abstractmethod
    def saturation_dn(self) -> float:
        """Raw value at and above which a pixel is saturated."""

    @property
    @abc.abstractmethod
    def exposure_s(self) -> float:
        """Current exposure time in seconds."""

    @abc.abstractmethod
    def set_exposure(self, seconds: float) -> None:
        """Set the exposure time in seconds (auto exposure off)."""

    @abc.abstractmethod
    def capture(self) -> np.ndarray:
        """One raw frame, (H, W, C) float32 digital numbers, linear in exposure × light."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release the device."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class CameraWrapper(Camera):
    """A camera that adds behaviour to another one (``self.camera``).

    Shape, channels, saturation, exposure and close are delegated; any other attribute
    (a backend's ``controls``, ``last_frame_time_s``, ``describe`` ...) falls through
    to the wrapped camera. Subclasses override what they change, at least ``capture``.
    """

    def __init__(self, camera: Camera) -> None:
        self.camera = camera

    @property
    def shape(self):
        return self.camera.shape

    @property
    def channels(self):
        return self.camera.channels

    @property
    def saturation_dn(self):
        return self.camera.saturation_dn

    @property
    def exposure_s(self):
        return self.camera.exposure_s

    def set_exposure(self, seconds: float) -> None:
        self.camera.set_exposure(seconds)

    def capture(self) -> np.ndarray:
        return self.camera.capture()

    def close(self) -> None:
        self.camera.close()

    def __getattr__(self, name):
        if name == "camera":  # not set yet: no recursion through __getattr__
            raise AttributeError(name)
        return getattr(self.camera, name)


class Positioner(abc.ABC):
    """Moves a camera between stations (robot arm, gantry, or a simulation).

    A *target* is a 1-D float array whose meaning the positioner defines: for a robot
    a TCP pose ``[x, y, z, rx, ry, rz]`` in the base frame (metres, axis-angle
    radians, as ur-rtde reports it); for a gantry axis positions ``[x, y, z]`` in
    metres. ``move_to`` checks the target against the configured workspace before
    anything moves and returns the *measured* reading after the motion settled.
    """

    @abc.abstractmethod
    def move_to(self, target: np.ndarray) -> np.ndarray:
        """Move, wait until steady, return the measured reading (same form as target)."""

    @abc.abstractmethod
    def reading(self) -> np.ndarray:
        """The current measured reading."""

    @abc.abstractmethod
    def base_from_tcp(self, reading: np.ndarray) -> np.ndarray:
        """(4, 4) transform of the tool frame into the positioner's base frame."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Stop and disconnect."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def validate_pattern(pattern: np.ndarray, shape: tuple[int, int], channels: int) -> np.ndarray:
    """Check a projector pattern and return it as (Hp, Wp, C) float32 in [0, 1].

    Raises ShapeError naming the problem: wrong shape, wrong channel count, NaN/inf,
    or values outside [0, 1].
    """
    p = np.asarray(pattern)
    if p.ndim == 2:
        p = p[:, :, None]
    if p.ndim != 3 or p.shape[:2] != tuple(shape):
        raise ShapeError(f"pattern has shape {np.shape(pattern)}, expected {tuple(shape)} or {tuple(shape)} + (C,)")
    if p.shape[2] not in (1, channels):
        raise ShapeError(f"pattern has {p.shape[2]} channels, expected 1 or {channels}")
    if not np.issubdtype(p.dtype, np.number):
        raise ShapeError(f"pattern has dtype {p.dtype}, expected numbers")
    p = p.astype(np.float32, copy=False)
    bad = ~np.isfinite(p)
    if bad.any():
        raise ShapeError(f"pattern contains {int(bad.sum())} NaN or infinite values")
    if p.size and (p.min() < 0.0 or p.max() > 1.0):
        raise ShapeError(f"pattern values span [{p.min():g}, {p.max():g}], expected [0, 1]")
    if p.shape[2] == 1 and channels > 1:
        p = np.repeat(p, channels, axis=2)
    return p
