"""Stand-ins for the harvesters and python-gphoto2 APIs, for contract tests.

They implement only what :mod:`rig.devices.genicam_camera` and
:mod:`rig.devices.gphoto2_camera` call, with the same names and behaviour as the
real libraries (node objects with ``.value``, ``fetch`` as a context manager,
GPhoto2Error with ``.code``, widget trees with choices and read-only flags), and
render frames from a ``light()`` callback linearly in exposure so that a test
can check what the backend did. They are no substitute for the manual hardware
check in docs/real-devices.md.
"""

from __future__ import annotations

import types
from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

__all__ = ["FakeHarvester", "FakeGenICamDevice", "make_fake_gphoto2", "FakeGPhoto2Camera"]


# ------------------------------------------------------------------------ harvesters


class _Node:
    def __init__(self, value, *, choices=None, writable=True, lo=None, hi=None):
        self._value = value
        self.choices = choices
        self.writable = writable
        self.lo, self.hi = lo, hi

    @property
    def value(self):
        return self._value

    @value.setter
    def value(self, v):
        if not self.writable:
            raise RuntimeError("AccessException: node is not writable")
        if self.choices is not None and v not in self.choices:
            raise ValueError(f"InvalidArgumentException: {v!r} not in {self.choices}")
        if self.lo is not None and not (self.lo <= v <= self.hi):
            raise ValueError(f"OutOfRangeException: {v!r} outside [{self.lo}, {self.hi}]")
        self._value = v


class _Command:
    def __init__(self, fn):
        self._fn = fn

    def execute(self):
        self._fn()


class TimeoutException(Exception):
    """Named like genicam.gentl.TimeoutException."""


@dataclass
class _DeviceInfo:
    serial_number: str
    model: str = "FakeCam"


class FakeGenICamDevice:
    """One simulated GenICam camera: nodes + a frame queue.

    light : () -> (H, W, C) irradiance; DN = light · ExposureTime[s] · gain_dn · 10**(Gain/20)
    """

    def __init__(self, serial: str, shape=(24, 32), *, light: Callable[[], np.ndarray] | None = None,
                 gain_dn: float = 1e5, color: bool = False, has_gamma_enable: bool = True):
        self.serial = serial
        self.shape = tuple(shape)
        self.light = light
        self.gain_dn = gain_dn
        self.color = color
        self.queue: list = []
        self.drop_next = 0  # triggered frames that never arrive
        self.frame_id = 0
        fmts = ["Mono8", "Mono12", "Mono16"] + (["RGB8"] if color else [])
        n = types.SimpleNamespace()
        n.Width = _Node(shape[1], writable=False)
        n.Height = _Node(shape[0], writable=False)
        n.PixelFormat = _Node("Mono8", choices=fmts)
        n.ExposureAuto = _Node("Continuous", choices=["Off", "Once", "Continuous"])
        n.GainAuto = _Node("Continuous", choices=["Off", "Once", "Continuous"])
        if color:
            n.BalanceWhiteAuto = _Node("Continuous", choices=["Off", "Once", "Continuous"])
        if has_gamma_enable:
            n.GammaEnable = _Node(True, choices=[True, False])
        else:
            n.Gamma = _Node(0.7, lo=0.25, hi=4.0)
        n.Gain = _Node(6.0, lo=0.0, hi=24.0)
        n.ExposureTime = _Node(10000.0, lo=20.0, hi=1e7)
        n.TriggerSelector = _Node("AcquisitionStart", choices=["AcquisitionStart", "FrameStart"])
        n.TriggerMode = _Node("Off", choices=["On", "Off"])
        n.TriggerSource = _Node("Line1", choices=["Line1", "Software"])
        n.TriggerSoftware = _Command(self._trigger)
        self.nodes = n
        self.acquiring = False

    def bits_channels(self):
        return {"Mono8": (8, 1), "Mono12": (12, 1), "Mono16": (16, 1), "RGB8": (8, 3)}[self.nodes.PixelFormat.value]

    def render(self) -> np.ndarray:
        bits, ch = self.bits_channels()
        e = np.ones(self.shape + (ch,)) if self.light is None else np.asarray(self.light(), np.float64)
        if e.shape[2] != ch:
            e = np.repeat(e.mean(axis=2, keepdims=True), ch, axis=2)
        g = 10 ** (self.nodes.Gain.value / 20)
        dn = e * self.nodes.ExposureTime.value * 1e-6 * self.gain_dn * g
        if self.nodes.ExposureAuto.value != "Off":
            dn = dn / max(dn.mean(), 1e-9) * 0.4 * (2**bits - 1)  # auto exposure: normalised mean
        if getattr(self.nodes, "GammaEnable", None) is not None and self.nodes.GammaEnable.value:
            dn = (2**bits - 1) * np.clip(dn / (2**bits - 1), 0, 1) ** 0.45
        dtype = np.uint8 if bits == 8 else np.uint16
        return np.clip(np.rint(dn), 0, 2**bits - 1).astype(dtype)

    def _trigger(self):
        if not self.acquiring:
            raise RuntimeError("trigger while not acquiring")
        if self.nodes.TriggerMode.value != "On" or self.nodes.TriggerSource.value != "Software":
            raise RuntimeError("TriggerSoftware without software trigger mode")
        if self.drop_next > 0:
            self.drop_next -= 1
            return
        self.frame_id += 1
        self.queue.append((self.frame_id, self.render()))


class _Component:
    def __init__(self, img):
        self.height, self.width = img.shape[:2]
        self.data = img.reshape(-1)


class _Buffer:
    def __init__(self, fid, img):
        self.frame_id = fid
        self.payload = types.SimpleNamespace(components=[_Component(img)])

    def queue(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.queue()


class _ImageAcquirer:
    def __init__(self, dev: FakeGenICamDevice):
        self.dev = dev
        self.remote_device = types.SimpleNamespace(node_map=dev.nodes)
        self.destroyed = False

    def start(self):
        self.dev.acquiring = True

    def stop(self):
        self.dev.acquiring = False

    def destroy(self):
        self.destroyed = True

    def _next(self):
        d = self.dev
        if not d.queue and d.acquiring and d.nodes.TriggerMode.value == "Off":
            d.frame_id += 1
            d.queue.append((d.frame_id, d.render()))
        return d.queue.pop(0) if d.queue else None

    def fetch(self, *, timeout: float = 0):
        item = self._next()
        if item is None:
            raise TimeoutException(f"GenTL timeout after {timeout} s")
        return _Buffer(*item)

    def try_fetch(self, *, timeout: float = 0):
        item = self.dev.queue.pop(0) if self.dev.queue else None
        return None if item is None else _Buffer(*item)


class FakeHarvester:
    """harvesters.core.Harvester over a list of FakeGenICamDevice."""

    def __init__(self, devices: list[FakeGenICamDevice]):
        self._devices = devices
        self.files: list[str] = []
        self.device_info_list: list[_DeviceInfo] = []
        self.acquirers: list[_ImageAcquirer] = []

    def add_file(self, path: str):
        self.files.append(path)

    def update(self):
        self.device_info_list = [_DeviceInfo(d.serial) for d in self._devices] if self.files else []

    def create(self, search_key: dict | int | None = None):
        if isinstance(search_key, dict):
            devs = [d for d in self._devices if d.serial == search_key.get("serial_number")]
        else:
            devs = self._devices[int(search_key or 0):]
        if not devs:
            raise ValueError(f"no device matches {search_key!r}")
        ia = _ImageAcquirer(devs[0])
        self.acquirers.append(ia)
        return ia

    def reset(self):
        self.device_info_list = []


# -------------------------------------------------------------------------- gphoto2


class FakeGPhoto2Camera:
    """State of one simulated DSLR for :func:`make_fake_gphoto2`.

    light : () -> (H, W, 3) irradiance; 8-bit PNG codes = light · t · gain_dn · iso/100
    mode_dial : exposure program; settable only if ``mode_settable``
    """

    SPEEDS = ["bulb", "30", "15", "8", "4", "2", "1", "0.5", "1/4", "1/8", "1/15", "1/30", "1/60",
              "1/125", "1/250", "1/500", "1/1000", "1/2000", "1/4000"]

    def __init__(self, serial: str, shape=(16, 24), *, light=None, gain_dn: float = 2000.0,
                 mode_settable: bool = True, port: str = "usb:001,004"):
        self.serial = serial
        self.shape = tuple(shape)
        self.light = light
        self.gain_dn = gain_dn
        self.port = port
        self.values = {"shutterspeed": "1/60", "iso": "400", "whitebalance": "Auto",
                       "autoexposuremode": "P", "capturetarget": "Memory card", "serialnumber": serial}
        self.choices = {"shutterspeed": self.SPEEDS, "iso": ["100", "200", "400", "800", "1600"],
                        "whitebalance": ["Auto", "Daylight", "Tungsten"],
                        "autoexposuremode": ["P", "TV", "AV", "Manual"],
                        "capturetarget": ["Internal RAM", "Memory card"], "serialnumber": []}
        self.readonly = {"serialnumber"} | (set() if mode_settable else {"autoexposuremode"})
        self.files: dict[str, bytes] = {}
        self.fail_next_timeout = 0
        self.shots = 0

    def render_png(self) -> bytes:
        e = np.ones(self.shape + (3,)) if self.light is None else np.asarray(self.light(), np.float64)
        if e.shape[2] == 1:
            e = np.repeat(e, 3, axis=2)
        from .gphoto2_camera import parse_shutter_speed

        t = parse_shutter_speed(self.values["shutterspeed"])
        dn = e * t * self.gain_dn * float(self.values["iso"]) / 100
        if self.values["autoexposuremode"] != "Manual":
            dn = dn / max(dn.mean(), 1e-9) * 110.0
        img = np.clip(np.rint(dn), 0, 255).astype(np.uint8)
        ok, png = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        assert ok
        return png.tobytes()


def make_fake_gphoto2(cameras: list[FakeGPhoto2Camera]):
    """A module-like namespace with the python-gphoto2 names the backend uses."""

    class GPhoto2Error(Exception):
        def __init__(self, code: int, msg: str = ""):
            super().__init__(f"[{code}] {msg}")
            self.code = code

    class _Widget:
        def __init__(self, cam: FakeGPhoto2Camera, name: str, pending: dict):
            self.cam, self.name, self.pending = cam, name, pending

        def get_value(self):
            return self.pending.get(self.name, self.cam.values[self.name])

        def set_value(self, v):
            ch = self.cam.choices.get(self.name) or []
            if ch and v not in ch:
                raise GPhoto2Error(-2, f"bad value {v!r}")
            self.pending[self.name] = v

        def get_readonly(self):
            return self.name in self.cam.readonly

        def count_choices(self):
            return len(self.cam.choices.get(self.name, []))

        def get_choice(self, i):
            return self.cam.choices[self.name][i]

    class _Config:
        def __init__(self, cam):
            self.cam, self.pending = cam, {}

        def get_child_by_name(self, name):
            if name not in self.cam.values:
                raise GPhoto2Error(-2, f"no widget {name!r}")
            return _Widget(self.cam, name, self.pending)

    class _File:
        def __init__(self, data):
            self._data = data

        def get_data_and_size(self):
            return memoryview(self._data)

    class Camera:
        def __init__(self):
            self._port = None
            self._cam: FakeGPhoto2Camera | None = None

        @staticmethod
        def autodetect():
            return [(f"Fake EOS {c.serial}", c.port) for c in cameras]

        def set_port_info(self, info):
            self._port = info

        def set_abilities(self, abilities):
            pass

        def init(self):
            if not cameras:
                raise GPhoto2Error(-105, "Unknown model")
            self._cam = next((c for c in cameras if c.port == self._port), cameras[0]) if self._port else cameras[0]

        def exit(self):
            self._cam = None

        def _c(self):
            if self._cam is None:
                raise GPhoto2Error(-1, "camera not initialised")
            return self._cam

        def get_config(self):
            return _Config(self._c())

        def set_config(self, cfg):
            c = self._c()
            for k, v in cfg.pending.items():
                if k in c.readonly:
                    raise GPhoto2Error(-2, f"{k} is read-only")
                c.values[k] = v

        def capture(self, kind):
            c = self._c()
            if c.fail_next_timeout > 0:
                c.fail_next_timeout -= 1
                raise GPhoto2Error(_GP_ERROR_TIMEOUT_FAKE, "Timeout reading from or writing to the port")
            c.shots += 1
            name = f"IMG_{c.shots:04d}.png"
            c.files[name] = c.render_png()
            return types.SimpleNamespace(folder="/", name=name)

        def file_get(self, folder, name, kind):
            c = self._c()
            if name not in c.files:
                raise GPhoto2Error(-108, "File not found")
            return _File(c.files[name])

        def file_delete(self, folder, name):
            self._c().files.pop(name, None)

    class PortInfoList:
        def load(self):
            self._ports = [c.port for c in cameras]

        def lookup_path(self, path):
            return self._ports.index(path)

        def __getitem__(self, i):
            return self._ports[i]

    class CameraAbilitiesList:
        def load(self):
            pass

        def lookup_model(self, name):
            return 0

        def __getitem__(self, i):
            return None

    return types.SimpleNamespace(
        GPhoto2Error=GPhoto2Error, Camera=Camera, PortInfoList=PortInfoList,
        CameraAbilitiesList=CameraAbilitiesList, GP_CAPTURE_IMAGE=0, GP_FILE_TYPE_NORMAL=1,
    )


_GP_ERROR_TIMEOUT_FAKE = -10
