"""GenICam machine-vision cameras (GigE Vision, USB3 Vision) through harvesters.

harvesters (the GenICam committee's Python consumer) loads any vendor's GenTL
producer (``.cti`` file: Basler pylon, Teledyne Spinnaker, Allied Vision Vimba,
MATRIX VISION mvGenTL, ...) so one backend serves every brand. Install the
``genicam`` extra and point ``cti`` at the producer (or set ``GENICAM_GENTL64_PATH``).

Set on open, each reported in ``controls``:

- ``ExposureAuto = Off``, ``GainAuto = Off``, ``BalanceWhiteAuto = Off`` (colour models)
- ``GammaEnable = False`` or ``Gamma = 1.0``, ``LUTEnable = False``: linear output
- ``PixelFormat`` (Mono12, Mono16, RGB8, ...), ``Gain`` in dB, ``ExposureTime`` in µs
  (``ExposureTimeAbs`` / ``GainRaw`` on older SFNC cameras)
- ``TriggerSelector = FrameStart``, ``TriggerMode = On``, ``TriggerSource = Software``:
  every ``capture`` fires ``TriggerSoftware`` and fetches that frame, so no frame
  exposed before the pattern was shown can be delivered (``trigger: free-run``
  instead drains the queue and takes the next frame).

A fetch that times out raises DeviceTimeoutError (``timeout_s``).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from reflectance6d.errors import ConfigError, DeviceError, DeviceTimeoutError

from .base import DeviceCamera, check_exposure_s

__all__ = ["GenICamSettings", "GenICamCamera", "PIXEL_FORMAT_BITS"]

#: PixelFormat → (bits, channels)
PIXEL_FORMAT_BITS = {
    "Mono8": (8, 1), "Mono10": (10, 1), "Mono12": (12, 1), "Mono14": (14, 1), "Mono16": (16, 1),
    "RGB8": (8, 3), "RGB8Packed": (8, 3), "BGR8": (8, 3), "BGR8Packed": (8, 3),
    "RGB10": (10, 3), "RGB12": (12, 3), "RGB16": (16, 3),
}


@dataclass(frozen=True)
class GenICamSettings:
    """cti : GenTL producer file(s); None = every .cti on ``GENICAM_GENTL64_PATH``
    serial : device serial number (None = the only/first device)
    pixel_format : a key of PIXEL_FORMAT_BITS (prefer 12/16-bit mono for dual photography)
    exposure_s : initial exposure; gain_db : fixed analogue gain in dB
    trigger : "software" (default) or "free-run"
    timeout_s : deadline for one frame beyond its exposure
    nodes : extra node values set on open, in order ({"BinningHorizontal": 2})
    """

    cti: tuple[str, ...] | str | None = None
    serial: str | None = None
    pixel_format: str = "Mono12"
    exposure_s: float = 0.01
    gain_db: float = 0.0
    trigger: str = "software"
    timeout_s: float = 2.0
    nodes: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if self.pixel_format not in PIXEL_FORMAT_BITS:
            raise ConfigError(f"genicam pixel_format={self.pixel_format!r}; expected one of {sorted(PIXEL_FORMAT_BITS)}")
        if self.trigger not in ("software", "free-run"):
            raise ConfigError(f"genicam trigger={self.trigger!r}; expected 'software' or 'free-run'")
        check_exposure_s(self.exposure_s)
        if not self.timeout_s > 0:
            raise ConfigError(f"genicam timeout_s={self.timeout_s!r} must be positive")
        if isinstance(self.cti, str):
            object.__setattr__(self, "cti", (self.cti,))
        if self.serial is not None:
            object.__setattr__(self, "serial", str(self.serial))

    def cti_files(self) -> list[str]:
        if self.cti:
            return list(self.cti)
        found = []
        for d in os.environ.get("GENICAM_GENTL64_PATH", "").split(os.pathsep):
            if d and os.path.isdir(d):
                found += [os.path.join(d, f) for f in sorted(os.listdir(d)) if f.endswith(".cti")]
        if not found:
            raise ConfigError("genicam: no 'cti' given and no .cti producer on GENICAM_GENTL64_PATH")
        return found


def _default_harvester():
    try:
        from harvesters.core import Harvester
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise DeviceError("the GenICam backend needs harvesters: install the 'genicam' extra") from exc
    return Harvester()


def _is_timeout(exc: BaseException) -> bool:
    return isinstance(exc, TimeoutError) or "timeout" in type(exc).__name__.lower()


class GenICamCamera(DeviceCamera):
    """A GenICam camera behind the Camera interface (see module docstring).

    harvester_factory : returns a harvesters ``Harvester`` (injected by tests with
        :mod:`rig.devices.fake_sdks`; default imports harvesters)
    """

    def __init__(self, settings: GenICamSettings | None = None, *, harvester_factory: Callable[[], Any] | None = None,
                 **options) -> None:
        super().__init__()
        if settings is None:
            settings = GenICamSettings(**options)
        elif options:
            raise ConfigError(f"give either settings or options, not both (got {sorted(options)})")
        self.settings = settings
        self._h = (harvester_factory or _default_harvester)()
        try:
            for f in settings.cti_files():
                self._h.add_file(f)
            self._h.update()
            infos = list(self._h.device_info_list)
            if not infos:
                raise DeviceError(f"no GenICam device found through {settings.cti_files()}")
            if settings.serial is None:
                self._ia = self._h.create()
            else:
                serials = [str(getattr(i, "serial_number", "?")) for i in infos]
                if settings.serial not in serials:
                    raise DeviceError(f"no GenICam camera with serial {settings.serial!r}; found {serials}")
                self._ia = self._h.create({"serial_number": settings.serial})
        except Exception as exc:
            self._h.reset()
            if isinstance(exc, (DeviceError, ConfigError)):
                raise
            raise DeviceError(f"could not open the GenICam camera: {exc}") from exc
        self._nm = self._ia.remote_device.node_map
        bits, chans = PIXEL_FORMAT_BITS[settings.pixel_format]
        self._bits, self._chans = bits, chans
        self._frames = 0
        try:
            self._setup()
            self._ia.start()
        except BaseException:
            self._ia.destroy()
            self._h.reset()
            raise

    # -- nodes --------------------------------------------------------------------------
    def _node(self, *names):
        for n in names:
            node = getattr(self._nm, n, None)
            if node is not None:
                return n, node
        return None, None

    def _set_node(self, control: str, names: tuple[str, ...], value, *, required: bool = False, report: bool = True):
        name, node = self._node(*names)
        if node is None:
            if required:
                raise DeviceError(f"the camera has none of the nodes {list(names)} needed for {control}")
            if report:
                self._report(control, "unsupported", f"the camera has none of the nodes {list(names)}")
            return None
        try:
            node.value = value
            got = node.value
        except Exception as exc:  # GenICam access/range errors
            if required:
                raise DeviceError(f"setting {name}={value!r} failed: {exc}") from exc
            if report:
                self._report(control, "failed", f"{name}={value!r} rejected: {exc}")
            return None
        if report:
            self._report(control, "set", f"{name}={got!r}")
        return got

    def _setup(self) -> None:
        s = self.settings
        self._set_node("pixel_format", ("PixelFormat",), s.pixel_format, required=True)
        self._set_node("auto_exposure", ("ExposureAuto",), "Off")
        self._set_node("auto_gain", ("GainAuto",), "Off")
        if self._chans == 3:
            self._set_node("white_balance", ("BalanceWhiteAuto",), "Off")
        else:
            self._report("white_balance", "set", "monochrome pixel format: no white balance")
        name, _ = self._node("GammaEnable")
        if name:
            self._set_node("gamma", ("GammaEnable",), False)
        else:
            self._set_node("gamma", ("Gamma",), 1.0)
        self._set_node("lut", ("LUTEnable",), False)
        self._set_node("gain", ("Gain", "GainRaw"), float(s.gain_db))
        for k, v in s.nodes.items():
            self._set_node(f"node:{k}", (k,), v)
        if s.trigger == "software":
            self._set_node("trigger", ("TriggerSelector",), "FrameStart", report=False)
            self._set_node("trigger", ("TriggerMode",), "On", required=True, report=False)
            got = self._set_node("trigger", ("TriggerSource",), "Software", required=True, report=False)
            self._report("trigger", "set", f"software trigger (TriggerSource={got!r})")
        else:
            self._set_node("trigger", ("TriggerMode",), "Off")
        self._exposure = float("nan")
        self.set_exposure(s.exposure_s)

    # -- Camera -------------------------------------------------------------------------
    @property
    def shape(self):
        return (int(self._nm.Height.value), int(self._nm.Width.value))

    @property
    def channels(self):
        return self._chans

    @property
    def saturation_dn(self):
        return float(2**self._bits - 1)

    @property
    def exposure_s(self):
        return self._exposure

    def set_exposure(self, seconds: float) -> None:
        t = check_exposure_s(seconds)
        self._check_open()
        got = self._set_node("exposure", ("ExposureTime", "ExposureTimeAbs"), t * 1e6, required=True, report=False)
        self._exposure = float(got) * 1e-6
        self._report("exposure", "set", f"{t} s requested; ExposureTime = {float(got):g} µs")

    def _fetch(self, timeout: float):
        try:
            return self._ia.fetch(timeout=timeout)
        except Exception as exc:
            if _is_timeout(exc):
                raise DeviceTimeoutError(f"GenICam camera {self.settings.serial!r}: no frame within {timeout:.3g} s") from exc
            raise DeviceError(f"GenICam fetch failed: {exc}") from exc

    def capture(self) -> np.ndarray:
        self._check_open()
        timeout = self.settings.timeout_s + self._exposure
        if self.settings.trigger == "software":
            t0 = time.monotonic()
            self._nm.TriggerSoftware.execute()
        else:
            # drain frames exposed before now, then take the next one
            while (old := self._ia.try_fetch(timeout=1e-3)) is not None:
                old.queue()
            t0 = time.monotonic()
        with self._fetch(timeout) as buf:
            comp = buf.payload.components[0]
            h, w = int(comp.height), int(comp.width)
            data = np.asarray(comp.data)
            if data.size != h * w * self._chans:
                raise DeviceError(f"GenICam buffer has {data.size} values for {w}×{h}×{self._chans} ({self.settings.pixel_format})")
            frame = data.reshape(h, w, self._chans).astype(np.float32)
            fid = getattr(buf, "frame_id", None)
        if self.settings.pixel_format.startswith("BGR"):
            frame = frame[:, :, ::-1].copy()
        self._frames += 1
        self.last_frame_time_s = t0
        self.last_frame_id = fid if fid is not None else self._frames
        return frame

    def close(self) -> None:
        if not self._closed:
            try:
                self._ia.stop()
                self._ia.destroy()
            finally:
                self._h.reset()
        super().close()
