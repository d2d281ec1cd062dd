"""Cameras through OpenCV's ``cv2.VideoCapture``: UVC webcams, video files, image sequences.

OpenCV is a core dependency, so this backend needs no extra. ``source`` is a device
index (``0``), a device path (``/dev/video2``), a video file, or an image-sequence
pattern with a printf field (``frames/img_%04d.png``, read with ``CAP_IMAGES``; 16-bit
PNG/TIFF frames keep their 16 bits).

Controls. OpenCV's property units depend on the capture API, so exposure is
converted per API and read back:

=========  ========================================  ===========================
API        CAP_PROP_EXPOSURE                         manual CAP_PROP_AUTO_EXPOSURE
=========  ========================================  ===========================
V4L2       units of 100 µs (``exposure_time_absolute``)  1 (V4L2 "manual mode")
DSHOW/MSMF log2(seconds), integer steps              0.25
others     not settable: reported as unsupported
=========  ========================================  ===========================

Auto white balance (``CAP_PROP_AUTO_WB``) and autofocus are switched off where the
driver accepts it. UVC cameras have no way to switch off their tone curve through
OpenCV (``CAP_PROP_GAMMA`` only moves it), so ``gamma`` is always reported as
unsupported for live devices: calibrate a response curve
(:func:`rig.devices.radiometry.calibrate_response`). Every outcome is in ``controls``.

Stale frames: webcams queue frames. ``buffer_size`` asks the driver for a short
queue and ``flush_frames`` grabs and discards that many frames before each capture.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

import cv2
import numpy as np

from reflectance6d.errors import ConfigError, DeviceError

from .base import DeviceCamera, check_exposure_s

__all__ = ["OpenCVCameraSettings", "OpenCVCamera", "CAPTURE_APIS"]

#: rig-config names of OpenCV capture APIs
CAPTURE_APIS = {
    "any": cv2.CAP_ANY,
    "v4l2": cv2.CAP_V4L2,
    "dshow": cv2.CAP_DSHOW,
    "msmf": cv2.CAP_MSMF,
    "avfoundation": cv2.CAP_AVFOUNDATION,
    "gstreamer": cv2.CAP_GSTREAMER,
    "ffmpeg": cv2.CAP_FFMPEG,
    "images": cv2.CAP_IMAGES,
}


@dataclass(frozen=True)
class OpenCVCameraSettings:
    """source : device index, device path, video file or image-sequence pattern
    api : one of CAPTURE_APIS (None: "images" for a pattern with '%', else "any")
    width, height : requested frame size (None = the device's default)
    channels : 1 (grey) or 3 (RGB)
    exposure_s : exposure set at start (None = leave the device's, but auto stays off)
    gain : CAP_PROP_GAIN in the driver's units (None = leave)
    white_balance_k : fixed white-balance temperature in kelvin (None = leave)
    bits : significant bits of the data (e.g. 12 in a 16-bit container); None = from the dtype
    buffer_size : CAP_PROP_BUFFERSIZE request (None = leave)
    flush_frames : frames grabbed and discarded before each capture
    loop : restart a file or sequence at its end instead of raising DeviceError
    """

    source: int | str = 0
    api: str | None = None
    width: int | None = None
    height: int | None = None
    channels: int = 3
    exposure_s: float | None = None
    gain: float | None = None
    white_balance_k: float | None = None
    bits: int | None = None
    buffer_size: int | None = 1
    flush_frames: int = 0
    loop: bool = False

    def __post_init__(self):
        if self.api is not None and self.api not in CAPTURE_APIS:
            raise ConfigError(f"opencv api={self.api!r}; expected one of {sorted(CAPTURE_APIS)}")
        if self.channels not in (1, 3):
            raise ConfigError(f"opencv channels={self.channels!r}; expected 1 or 3")
        if self.bits is not None and not 1 <= self.bits <= 16:
            raise ConfigError(f"opencv bits={self.bits!r} must be within 1..16")
        if self.flush_frames < 0:
            raise ConfigError(f"opencv flush_frames={self.flush_frames!r} must be >= 0")
        if self.exposure_s is not None:
            check_exposure_s(self.exposure_s)

    @property
    def is_sequence(self) -> bool:
        return isinstance(self.source, str) and "%" in self.source


class OpenCVCamera(DeviceCamera):
    """A ``cv2.VideoCapture`` source behind the Camera interface (see module docstring)."""

    def __init__(self, settings: OpenCVCameraSettings | None = None, **options) -> None:
        super().__init__()
        if settings is None:
            settings = OpenCVCameraSettings(**options)
        elif options:
            raise ConfigError(f"give either settings or options, not both (got {sorted(options)})")
        self.settings = settings
        api_name = settings.api or ("images" if settings.is_sequence else "any")
        src = settings.source
        if isinstance(src, str) and src.isdigit():
            src = int(src)
        if isinstance(src, str) and api_name in ("images", "ffmpeg") and not settings.is_sequence and not os.path.exists(src):
            raise ConfigError(f"opencv source {src!r} does not exist")
        self._cap = cv2.VideoCapture(src, CAPTURE_APIS[api_name])
        if not self._cap.isOpened():
            raise DeviceError(f"OpenCV could not open source {settings.source!r} with api {api_name!r}")
        self.backend_name = self._cap.getBackendName()
        self._live = not (settings.is_sequence or (isinstance(src, str) and os.path.isfile(src)))
        self._frames = 0
        self._exposure = float(settings.exposure_s) if settings.exposure_s else float("nan")
        if settings.width is not None:
            self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, settings.width)
        if settings.height is not None:
            self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, settings.height)
        if settings.buffer_size is not None and self._live:
            self._cap.set(cv2.CAP_PROP_BUFFERSIZE, settings.buffer_size)
        self._setup_controls()
        first = self._read()
        self._shape = first.shape[:2]
        self._dtype = first.dtype
        if settings.width is not None and settings.height is not None and self._shape != (settings.height, settings.width):
            self.close()
            raise DeviceError(
                f"source {settings.source!r} delivers {self._shape[1]}×{self._shape[0]} frames, "
                f"not the requested {settings.width}×{settings.height}"
            )
        self._pending = None if self._live else first  # a file's first frame is a real frame

    # -- controls ---------------------------------------------------------------------
    def _kind(self) -> str:
        b = self.backend_name.upper()
        if b == "V4L2":
            return "v4l2"
        if b in ("DSHOW", "MSMF"):
            return "log2"
        return "none"

    def _setup_controls(self) -> None:
        s, cap = self.settings, self._cap
        if not self._live:
            why = f"{self.backend_name} replays recorded frames"
            for name in ("exposure", "gain", "auto_exposure", "white_balance", "gamma"):
                self._report(name, "unsupported", f"{why}; {name} is whatever it was when they were recorded")
            return
        kind = self._kind()
        if kind == "none":
            self._report("auto_exposure", "unsupported", f"OpenCV's {self.backend_name} API has no exposure controls")
        else:
            manual = 1.0 if kind == "v4l2" else 0.25
            ok = cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, manual)
            got = cap.get(cv2.CAP_PROP_AUTO_EXPOSURE)
            self._report("auto_exposure", "set" if ok and math.isclose(got, manual, abs_tol=1e-3) else "failed",
                         f"CAP_PROP_AUTO_EXPOSURE={manual} requested, driver reports {got}")
        if s.exposure_s is not None:
            self.set_exposure(s.exposure_s)
        elif kind == "none":
            self._report("exposure", "unsupported", f"OpenCV's {self.backend_name} API cannot set exposure")
        if s.gain is not None:
            ok = cap.set(cv2.CAP_PROP_GAIN, float(s.gain))
            got = cap.get(cv2.CAP_PROP_GAIN)
            self._report("gain", "set" if ok and math.isclose(got, s.gain, rel_tol=0.05, abs_tol=0.5) else "failed",
                         f"CAP_PROP_GAIN={s.gain} requested, driver reports {got}")
        else:
            self._report("gain", "unsupported", "no gain requested; the driver's gain is left as it is")
        ok = cap.set(cv2.CAP_PROP_AUTO_WB, 0)
        detail = f"CAP_PROP_AUTO_WB=0 requested, driver reports {cap.get(cv2.CAP_PROP_AUTO_WB)}"
        if ok and s.white_balance_k is not None:
            ok = cap.set(cv2.CAP_PROP_WB_TEMPERATURE, float(s.white_balance_k))
            detail += f"; CAP_PROP_WB_TEMPERATURE={s.white_balance_k} K → {cap.get(cv2.CAP_PROP_WB_TEMPERATURE)}"
        self._report("white_balance", "set" if ok else "unsupported", detail)
        cap.set(cv2.CAP_PROP_AUTOFOCUS, 0)
        self._report("gamma", "unsupported",
                     "UVC/OpenCV cannot switch off the camera's tone curve; calibrate a response curve "
                     "(reflectance6d rig response) and give it as the camera's 'response'")

    def set_exposure(self, seconds: float) -> None:
        t = check_exposure_s(seconds)
        self._check_open()
        kind = self._kind() if self._live else "none"
        if kind == "none":
            self._exposure = t
            if "exposure" not in self._controls:
                self._report("exposure", "unsupported", f"{self.backend_name} cannot set exposure; {t} s only recorded")
            return
        value = t * 1e4 if kind == "v4l2" else float(round(math.log2(t)))
        ok = self._cap.set(cv2.CAP_PROP_EXPOSURE, value)
        got = self._cap.get(cv2.CAP_PROP_EXPOSURE)
        actual = got * 1e-4 if kind == "v4l2" else 2.0**got
        if ok and got > (0 if kind == "v4l2" else -math.inf) and math.isclose(actual, t, rel_tol=0.05 if kind == "v4l2" else 0.42):
            self._exposure = actual
            self._report("exposure", "set", f"{t} s requested as CAP_PROP_EXPOSURE={value:g}; driver reports {got:g} = {actual:g} s")
        else:
            self._exposure = t
            self._report("exposure", "failed", f"{t} s requested as CAP_PROP_EXPOSURE={value:g}; driver answered {ok}, reports {got:g}")

    # -- Camera -------------------------------------------------------------------------
    @property
    def shape(self):
        return tuple(self._shape)

    @property
    def channels(self):
        return self.settings.channels

    @property
    def saturation_dn(self) -> float:
        bits = self.settings.bits or (16 if self._dtype == np.uint16 else 8)
        return float(2**bits - 1)

    @property
    def exposure_s(self) -> float:
        return self._exposure

    def _read(self) -> np.ndarray:
        t0 = time.monotonic()
        ok, frame = self._cap.read()
        if not ok and not self._live and self.settings.loop:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, frame = self._cap.read()
        if not ok or frame is None:
            what = "sequence/file ended" if not self._live else "no frame delivered"
            raise DeviceError(f"OpenCV source {self.settings.source!r}: {what} after {self._frames} frame(s)")
        self.last_frame_time_s = t0
        return frame

    def _convert(self, frame: np.ndarray) -> np.ndarray:
        f = frame
        if f.ndim == 2:
            f = f[:, :, None]
        if self.settings.channels == 1 and f.shape[2] >= 3:
            f = cv2.cvtColor(f[:, :, :3], cv2.COLOR_BGR2GRAY)[:, :, None]
        elif self.settings.channels == 3:
            f = cv2.cvtColor(f, cv2.COLOR_GRAY2RGB) if f.shape[2] == 1 else cv2.cvtColor(f[:, :, :3], cv2.COLOR_BGR2RGB)
        return f.astype(np.float32)

    def capture(self) -> np.ndarray:
        self._check_open()
        if self._pending is not None:
            frame, self._pending = self._pending, None
        else:
            for _ in range(self.settings.flush_frames):
                self._cap.grab()
            frame = self._read()
        if frame.shape[:2] != tuple(self._shape):
            raise DeviceError(f"OpenCV source {self.settings.source!r} changed frame size to {frame.shape[:2]} from {self._shape}")
        self._frames += 1
        self.last_frame_id = self._frames
        return self._convert(frame)

    def close(self) -> None:
        if not self._closed and hasattr(self, "_cap"):
            self._cap.release()
        super().close()
