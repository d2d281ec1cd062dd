"""DSLRs and mirrorless cameras through libgphoto2 (python ``gphoto2``).

The seed's fixed-pattern experiments used a Canon EOS 20D; libgphoto2 drives most
Canon, Nikon, Sony and Fuji bodies over USB (PTP). Install the ``gphoto2`` extra.

Exposure: DSLRs offer a discrete list of shutter speeds (``shutterspeed`` widget,
"1/4000" … "30"). ``set_exposure`` picks the choice nearest in log time and
``exposure_s`` reports the speed actually used, so an HDR bracket uses the true times.

Controls, each reported in ``controls``:

- exposure program → manual (``autoexposuremode=Manual`` on Canon, ``expprogram=M``
  on Nikon); on bodies where the mode dial decides (EOS 20D) this cannot be set
  from software and the report says to turn the dial to M
- ``iso`` fixed (gain); ``whitebalance`` set to a fixed preset (there is no "off")
- gamma: JPEGs are tone-mapped and cannot be made linear; ``image_format: raw``
  decodes the raw file with rawpy linearly (gamma 1, no auto-brightening, fixed
  white balance) — otherwise calibrate a response curve for the JPEGs
- ``capturetarget`` = internal RAM, and each file is deleted from the camera after
  download (``delete_after``)

Decoded frames are RGB (or grey) float32 DN: 8-bit for JPEG/PNG, 16-bit for raw.
"""

from __future__ import annotations

import io
import math
import re
import time
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from reflectance6d.errors import ConfigError, DeviceError, DeviceTimeoutError

from .base import DeviceCamera, check_exposure_s

__all__ = ["GPhoto2Settings", "GPhoto2Camera", "parse_shutter_speed"]

_GP_ERROR_TIMEOUT = -10


@dataclass(frozen=True)
class GPhoto2Settings:
    """port : libgphoto2 port such as "usb:001,004" (None = autodetect)
    serial : serial number (``serialnumber`` widget) to pick among several bodies
    exposure_s : initial exposure; iso : ISO choice (string as the camera lists it)
    image_format : "jpeg" (decoded with OpenCV, tone-mapped) or "raw" (rawpy, linear)
    white_balance : a fixed ``whitebalance`` choice such as "Daylight"
    channels : 3 (RGB) or 1 (grey)
    config : further widget values set on open, in order ({"picturestyle": "Neutral"})
    delete_after : delete each image from the camera after download
    raw_user_wb : rawpy channel multipliers (R, G, B, G2) for image_format "raw"
    """

    port: str | None = None
    serial: str | None = None
    exposure_s: float = 0.01
    iso: str | int | None = 100
    image_format: str = "jpeg"
    white_balance: str | None = "Daylight"
    channels: int = 3
    config: dict[str, Any] = field(default_factory=dict)
    delete_after: bool = True
    raw_user_wb: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)

    def __post_init__(self):
        if self.image_format not in ("jpeg", "raw"):
            raise ConfigError(f"gphoto2 image_format={self.image_format!r}; expected 'jpeg' or 'raw'")
        if self.channels not in (1, 3):
            raise ConfigError(f"gphoto2 channels={self.channels!r}; expected 1 or 3")
        check_exposure_s(self.exposure_s)
        if self.serial is not None:
            object.__setattr__(self, "serial", str(self.serial))


def parse_shutter_speed(text: str) -> float | None:
    """'1/250' → 0.004, '0.3' → 0.3, '2.5s' → 2.5, '30"' → 30; 'bulb' and others → None."""
    t = str(text).strip().lower().rstrip('s"').strip()
    m = re.fullmatch(r"(\d+(?:\.\d+)?)\s*/\s*(\d+(?:\.\d+)?)", t)
    if m:
        den = float(m.group(2))
        return float(m.group(1)) / den if den > 0 else None
    try:
        v = float(t)
    except ValueError:
        return None
    return v if v > 0 and math.isfinite(v) else None


def _import_gphoto2():
    try:
        import gphoto2
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise DeviceError("the gphoto2 backend needs python-gphoto2: install the 'gphoto2' extra") from exc
    return gphoto2


class GPhoto2Camera(DeviceCamera):
    """A libgphoto2 camera behind the Camera interface (see module docstring).

    gp : the gphoto2 module (injected by tests with :mod:`rig.devices.fake_sdks`)
    """

    def __init__(self, settings: GPhoto2Settings | None = None, *, gp=None, **options) -> None:
        super().__init__()
        if settings is None:
            settings = GPhoto2Settings(**options)
        elif options:
            raise ConfigError(f"give either settings or options, not both (got {sorted(options)})")
        self.settings = settings
        self.gp = gp or _import_gphoto2()
        self._cam = self._open()
        self._frames = 0
        try:
            self._setup()
            first = self._grab()
        except Exception:
            self.close()
            raise
        self._shape = first.shape[:2]

    # -- opening ----------------------------------------------------------------------
    def _open_at(self, name: str | None, port: str | None):
        gp = self.gp
        cam = gp.Camera()
        if port is not None:
            ports = gp.PortInfoList()
            ports.load()
            idx = ports.lookup_path(port)
            cam.set_port_info(ports[idx])
            if name:
                abilities = gp.CameraAbilitiesList()
                abilities.load()
                cam.set_abilities(abilities[abilities.lookup_model(name)])
        cam.init()
        return cam

    def _open(self):
        gp, s = self.gp, self.settings
        try:
            found = [(n, a) for n, a in gp.Camera.autodetect()]
        except gp.GPhoto2Error as exc:
            raise DeviceError(f"gphoto2 autodetect failed: {exc}") from exc
        if s.port is not None:
            names = [n for n, a in found if a == s.port]
            if not names:
                raise DeviceError(f"no gphoto2 camera on port {s.port!r}; found {found}")
            return self._open_at(names[0], s.port)
        if not found:
            raise DeviceError("no gphoto2 camera found (USB connected and switched on? not mounted by the desktop?)")
        if s.serial is None:
            if len(found) > 1:
                raise ConfigError(f"several gphoto2 cameras {found}: give 'serial' or 'port'")
            return self._open_at(*found[0])
        for name, addr in found:
            cam = self._open_at(name, addr)
            if str(self._widget_value(cam, "serialnumber")) == s.serial:
                return cam
            cam.exit()
        raise DeviceError(f"no gphoto2 camera with serial {s.serial!r} among {found}")

    # -- widgets ------------------------------------------------------------------------
    def _widget_value(self, cam, name):
        try:
            return cam.get_config().get_child_by_name(name).get_value()
        except self.gp.GPhoto2Error:
            return None

    def _set_widget(self, control: str, name: str, value, *, report: bool = True, missing_ok: bool = True):
        gp = self.gp
        cfg = self._cam.get_config()
        try:
            w = cfg.get_child_by_name(name)
        except gp.GPhoto2Error:
            if report:
                self._report(control, "unsupported", f"the camera has no '{name}' setting")
            if not missing_ok:
                raise DeviceError(f"the camera has no '{name}' setting") from None
            return None
        value = str(value)
        try:
            choices = [w.get_choice(i) for i in range(w.count_choices())]
        except gp.GPhoto2Error:
            choices = []
        if choices and value not in choices:
            if report:
                self._report(control, "failed", f"{name}={value!r} is not among the camera's choices {choices}")
            return None
        if w.get_readonly():
            ok = str(w.get_value()) == value
            if report:
                self._report(control, "set" if ok else "failed",
                             f"{name} is read-only here (the body's dial decides); it is {w.get_value()!r}, wanted {value!r}")
            return w.get_value() if ok else None
        try:
            w.set_value(value)
            self._cam.set_config(cfg)
        except gp.GPhoto2Error as exc:
            if report:
                self._report(control, "failed", f"{name}={value!r} rejected: {exc}")
            return None
        if report:
            self._report(control, "set", f"{name}={value!r}")
        return value

    def _choices(self, name: str) -> list[str]:
        try:
            w = self._cam.get_config().get_child_by_name(name)
            return [w.get_choice(i) for i in range(w.count_choices())]
        except self.gp.GPhoto2Error:
            return []

    def _setup(self) -> None:
        s = self.settings
        self._set_widget("capture_target", "capturetarget", "Internal RAM")
        if self._choices("autoexposuremode"):
            self._set_widget("auto_exposure", "autoexposuremode", "Manual")
        elif self._choices("expprogram"):
            self._set_widget("auto_exposure", "expprogram", "M")
        else:
            self._report("auto_exposure", "unsupported", "no exposure-program setting: set the body to manual (M) by hand")
        if s.iso is not None:
            self._set_widget("gain", "iso", s.iso)
        if s.white_balance is not None:
            self._set_widget("white_balance", "whitebalance", s.white_balance)
        if s.image_format == "raw":
            self._report("gamma", "set", "raw files decoded linearly by rawpy (gamma 1, no auto-brightening)")
        else:
            self._report("gamma", "unsupported",
                         "JPEGs are tone-mapped by the camera; use image_format: raw or calibrate a response curve")
        for k, v in s.config.items():
            self._set_widget(f"config:{k}", k, v)
        self._speeds = sorted(
            ((t, c) for c in self._choices("shutterspeed") if (t := parse_shutter_speed(c)) is not None),
        )
        if not self._speeds:
            raise DeviceError("the camera lists no numeric shutter speeds ('shutterspeed' setting); is it in manual mode?")
        self._exposure = float("nan")
        self.set_exposure(s.exposure_s)

    # -- Camera -------------------------------------------------------------------------
    @property
    def shape(self):
        return tuple(self._shape)

    @property
    def channels(self):
        return self.settings.channels

    @property
    def saturation_dn(self):
        return 65535.0 if self.settings.image_format == "raw" else 255.0

    @property
    def exposure_s(self):
        return self._exposure

    @property
    def shutter_speeds_s(self) -> list[float]:
        """The shutter speeds the camera offers, seconds, ascending."""
        return [t for t, _ in self._speeds]

    def set_exposure(self, seconds: float) -> None:
        t = check_exposure_s(seconds)
        self._check_open()
        best_t, choice = min(self._speeds, key=lambda tc: abs(math.log(tc[0] / t)))
        if self._set_widget("exposure", "shutterspeed", choice, report=False) is None:
            raise DeviceError(f"the camera refused shutterspeed={choice!r}")
        self._exposure = best_t
        self._report("exposure", "set", f"{t} s requested; nearest shutter speed {choice!r} = {best_t:g} s used")

    def _decode(self, data: bytes) -> np.ndarray:
        if self.settings.image_format == "raw":
            try:
                import rawpy
            except ImportError as exc:  # pragma: no cover
                raise DeviceError("image_format raw needs rawpy: install the 'gphoto2' extra") from exc
            with rawpy.imread(io.BytesIO(data)) as raw:
                rgb = raw.postprocess(gamma=(1, 1), no_auto_bright=True, output_bps=16, use_camera_wb=False,
                                      use_auto_wb=False, user_wb=list(self.settings.raw_user_wb),
                                      output_color=rawpy.ColorSpace.raw, user_flip=0)
            img = np.asarray(rgb)
        else:
            buf = np.frombuffer(data, np.uint8)
            img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
            if img is None:
                raise DeviceError(f"could not decode the {len(data)}-byte image from the camera (not JPEG/PNG/TIFF?)")
            if img.ndim == 3:
                img = cv2.cvtColor(img[:, :, :3], cv2.COLOR_BGR2RGB)
        if img.ndim == 2:
            img = img[:, :, None]
        if self.settings.channels == 1 and img.shape[2] == 3:
            img = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)[:, :, None]
        elif self.settings.channels == 3 and img.shape[2] == 1:
            img = np.repeat(img, 3, axis=2)
        return img.astype(np.float32)

    def _grab(self) -> np.ndarray:
        gp = self.gp
        t0 = time.monotonic()
        try:
            path = self._cam.capture(gp.GP_CAPTURE_IMAGE)
            f = self._cam.file_get(path.folder, path.name, gp.GP_FILE_TYPE_NORMAL)
            data = bytes(f.get_data_and_size())
            if self.settings.delete_after:
                self._cam.file_delete(path.folder, path.name)
        except gp.GPhoto2Error as exc:
            if getattr(exc, "code", None) == _GP_ERROR_TIMEOUT:
                raise DeviceTimeoutError(f"gphoto2 capture timed out: {exc}") from exc
            raise DeviceError(f"gphoto2 capture failed: {exc}") from exc
        self.last_frame_time_s = t0
        return self._decode(data)

    def capture(self) -> np.ndarray:
        self._check_open()
        frame = self._grab()
        if frame.shape[:2] != tuple(self._shape):
            raise DeviceError(f"the camera delivered {frame.shape[1]}×{frame.shape[0]} instead of {self._shape[1]}×{self._shape[0]}")
        self._frames += 1
        self.last_frame_id = self._frames
        return frame

    def close(self) -> None:
        if not self._closed and getattr(self, "_cam", None) is not None:
            try:
                self._cam.exit()
            except self.gp.GPhoto2Error:
                pass
        super().close()
