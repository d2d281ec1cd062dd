"""A camera that reads pixels off the screen (X11 GetImage through mss).

It closes the loop of the real display path without camera hardware: with the
projector being a screen (:class:`rig.devices.display.DisplayProjector`) and this camera
grabbing the same screen region, the transport is the identity (projector pixel j
lights camera pixel j with value 1 in the rig's units), which the end-to-end tests
recover exactly. It is also handy for checking a projector output remotely.

A screen grab has no exposure, gain or optics: ``set_exposure`` records the request
and the controls report says ``exposure: unsupported`` (so a rig config with an HDR
bracket of several exposures is refused for it). Raw values are the 8-bit codes on
screen; nothing saturates in the physical sense, so ``saturation_dn`` is infinite.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import cv2
import numpy as np

from reflectance6d.errors import ConfigError, DeviceError

from .base import DeviceCamera, check_exposure_s

__all__ = ["ScreenGrabSettings", "ScreenGrabCamera"]


@dataclass(frozen=True)
class ScreenGrabSettings:
    """x11_display : X display name such as ":99" (None = ``$DISPLAY``)
    region : (x, y, w, h) pixels of the screen to grab; None = the whole first monitor
    channels : 1 (luma of the RGB codes, exact for grey screens) or 3 (RGB)
    """

    x11_display: str | None = None
    region: tuple[int, int, int, int] | None = None
    channels: int = 1

    def __post_init__(self):
        if self.channels not in (1, 3):
            raise ConfigError(f"screen-grab channels={self.channels!r}; expected 1 or 3")
        if self.region is not None:
            if len(self.region) != 4 or min(self.region[2:]) < 1:
                raise ConfigError(f"screen-grab region={self.region!r}; expected [x, y, w, h] with w, h >= 1")
            object.__setattr__(self, "region", tuple(int(v) for v in self.region))


def _import_mss():
    try:
        import mss
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise DeviceError("the screen-grab camera needs mss: install the 'screengrab' extra") from exc
    return getattr(mss, "MSS", None) or mss.mss


class ScreenGrabCamera(DeviceCamera):
    """Grabs a screen region as a raw frame (H, W, C) float32 of 8-bit codes.

    Thread-safe: each thread that captures opens its own X connection (mss objects
    must not cross threads), so :class:`rig.devices.fakes.LaggedCamera` can grab in a
    background thread.
    """

    def __init__(self, settings: ScreenGrabSettings | None = None, **options) -> None:
        super().__init__()
        if settings is None:
            settings = ScreenGrabSettings(**options)
        elif options:
            raise ConfigError(f"give either settings or options, not both (got {sorted(options)})")
        self.settings = settings
        self._mss_cls = _import_mss()
        self._local = threading.local()
        self._all: list = []
        self._lock = threading.Lock()
        grabber = self._grabber()
        mon = grabber.monitors[1] if len(grabber.monitors) > 1 else grabber.monitors[0]
        if settings.region is None:
            self._box = {"left": mon["left"], "top": mon["top"], "width": mon["width"], "height": mon["height"]}
        else:
            x, y, w, h = settings.region
            full = grabber.monitors[0]
            if x < full["left"] or y < full["top"] or x + w > full["left"] + full["width"] or y + h > full["top"] + full["height"]:
                self.close()
                raise ConfigError(f"screen-grab region {list(settings.region)} lies outside the screen {full}")
            self._box = {"left": x, "top": y, "width": w, "height": h}
        self._exposure = 1.0
        self._frames = 0
        self._report("exposure", "unsupported", "a screen grab has no exposure time; the request is only recorded")
        self._report("gain", "unsupported", "a screen grab has no gain")
        self._report("auto_exposure", "set", "nothing automatic: values are the screen's codes")
        self._report("white_balance", "set", "no white balance: values are the screen's codes")
        self._report("gamma", "set", "no tone curve: values are the screen's codes")

    def _grabber(self):
        g = getattr(self._local, "mss", None)
        if g is None:
            try:
                g = self._mss_cls(display=self.settings.x11_display) if self.settings.x11_display else self._mss_cls()
            except Exception as exc:  # mss raises its own ScreenShotError
                raise DeviceError(f"cannot open X display {self.settings.x11_display!r} for grabbing: {exc}") from exc
            self._local.mss = g
            with self._lock:
                self._all.append(g)
        return g

    @property
    def shape(self) -> tuple[int, int]:
        return (self._box["height"], self._box["width"])

    @property
    def channels(self) -> int:
        return self.settings.channels

    @property
    def saturation_dn(self) -> float:
        return float("inf")

    @property
    def exposure_s(self) -> float:
        return self._exposure

    def set_exposure(self, seconds: float) -> None:
        self._exposure = check_exposure_s(seconds)

    def capture(self) -> np.ndarray:
        self._check_open()
        t0 = time.monotonic()
        try:
            shot = self._grabber().grab(self._box)
        except DeviceError:
            raise
        except Exception as exc:
            raise DeviceError(f"screen grab of {self._box} failed: {exc}") from exc
        bgra = np.asarray(shot)  # (H, W, 4) uint8, BGRA
        if self.settings.channels == 1:
            out = cv2.cvtColor(bgra, cv2.COLOR_BGRA2GRAY)[:, :, None]
        else:
            out = np.ascontiguousarray(bgra[:, :, 2::-1])
        self._frames += 1
        self.last_frame_time_s = t0
        self.last_frame_id = self._frames
        return out.astype(np.float32)

    def close(self) -> None:
        super().close()
        with self._lock:
            grabbers, self._all = self._all, []
        for g in grabbers:
            try:
                g.close()
            except Exception:  # noqa: BLE001 - closing an X connection that already went away
                pass
