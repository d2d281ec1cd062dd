"""Rig configuration files for real rigs, and the loader that builds a capturable rig.

A rig config is YAML (read with ``yaml.safe_load``)::

    name: lab-basler
    projector:
      backend: display          # the only projector backend: a monitor output (pygame-ce)
      display: 1                # SDL display index: the projector's monitor
      shape: [1080, 1920]       # its native resolution (H, W); checked on open
      response: calib/projector_response.npz   # optional: gamma inverted (rig.devices.radiometry)
    cameras:
      - backend: genicam        # screen-grab | opencv | genicam | gphoto2
        serial: "40123456"
        cti: /opt/pylon/lib/gentlproducer/gtl/ProducerU3V.cti
        pixel_format: Mono12
        gain_db: 0
        response: null          # optional camera response curve (.npz) for non-linear cameras
    exposures_s: [0.004, 0.016, 0.064]   # HDR bracket
    black_frames: 4
    output_scale: 1.0
    sync:
      latency_s: auto           # or seconds; auto = measure_latency at open
      stale_timeout_s: 0.5
      measure: {flashes: 6, settle_s: 1.0}

Every section's keys are the fields of that backend's settings dataclass
(:class:`rig.devices.display.DisplaySettings`, ``ScreenGrabSettings``,
``OpenCVCameraSettings``, ``GenICamSettings``, ``GPhoto2Settings``,
:class:`rig.devices.sync.SyncSettings`); unknown keys are errors naming the key.
Relative paths are relative to the YAML file.

:func:`open_rig` builds a :class:`RealRig`: the projector and cameras, each wrapped
for radiometry (response curves) and synchronisation, inside a
:class:`rig.device_rig.DeviceRig` that does the HDR bracket and the black frame. It
implements the rig protocol, so ``capture.plan.capture(rig, method)`` runs on it.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import yaml

from reflectance6d.errors import ConfigError

from ..device_rig import DeviceRig
from ..interfaces import Camera, Projector
from .sync import LatencyResult, SyncedCamera, SyncedProjector, SyncSettings, SyncState, measure_latency

__all__ = ["RigConfig", "load_rig_config", "open_rig", "RealRig", "CAMERA_BACKENDS", "PROJECTOR_BACKENDS"]

#: camera backend name → (module, settings class, camera class); imported lazily
CAMERA_BACKENDS = {
    "screen-grab": ("rig.devices.screen_grab", "ScreenGrabSettings", "ScreenGrabCamera"),
    "opencv": ("rig.devices.opencv_camera", "OpenCVCameraSettings", "OpenCVCamera"),
    "genicam": ("rig.devices.genicam_camera", "GenICamSettings", "GenICamCamera"),
    "gphoto2": ("rig.devices.gphoto2_camera", "GPhoto2Settings", "GPhoto2Camera"),
}
PROJECTOR_BACKENDS = {
    "display": ("rig.devices.display", "DisplaySettings", "DisplayProjector"),
}

_TOP_KEYS = {"name", "projector", "cameras", "exposures_s", "black_frames", "output_scale", "sync"}
_MEASURE_KEYS = {"flashes", "timeout_s", "settle_s", "camera"}


@dataclass(frozen=True)
class RigConfig:
    """A parsed, validated rig config (plain data; build it with :func:`load_rig_config`).

    projector / cameras : dicts with "backend", optional "response" (absolute path or
        None) and the backend's settings fields
    sync : SyncSettings fields; ``latency_s`` may be "auto"
    measure : options of :func:`measure_latency` for ``latency_s: auto``
    """

    name: str
    projector: dict
    cameras: tuple[dict, ...]
    exposures_s: tuple[float, ...] = (1.0,)
    black_frames: int = 4
    output_scale: float = 1.0
    sync: dict = field(default_factory=dict)
    measure: dict = field(default_factory=dict)
    path: str | None = None


def _import(spec: tuple[str, str, str]):
    import importlib

    mod = importlib.import_module(spec[0])
    return getattr(mod, spec[1]), getattr(mod, spec[2])


def _settings(cls, values: dict, where: str):
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known: {sorted(known)}")
    try:
        return cls(**values)
    except TypeError as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def _resolve(base: Path | None, p: str | None) -> str | None:
    if p is None:
        return None
    q = Path(os.path.expanduser(str(p)))
    if not q.is_absolute() and base is not None:
        q = base / q
    return str(q)


def _device_section(d: Any, where: str, backends: dict, base: Path | None) -> dict:
    if not isinstance(d, dict):
        raise ConfigError(f"{where} must be a mapping, got {type(d).__name__}")
    d = dict(d)
    backend = d.get("backend")
    if backend not in backends:
        raise ConfigError(f"{where}.backend={backend!r}; expected one of {sorted(backends)}")
    if d.get("response") is not None:
        d["response"] = _resolve(base, d["response"])
        if not os.path.isfile(d["response"]):
            raise ConfigError(f"{where}.response file {d['response']!r} does not exist")
    if backend == "opencv" and isinstance(d.get("source"), str):
        src = d["source"]
        if not src.isdigit() and "://" not in src and not src.startswith("/dev/"):
            d["source"] = _resolve(base, src)
    if backend == "genicam" and d.get("cti"):
        ctis = [d["cti"]] if isinstance(d["cti"], str) else list(d["cti"])
        d["cti"] = tuple(_resolve(base, c) for c in ctis)
    settings_cls, _ = _import(backends[backend])
    rest = {k: v for k, v in d.items() if k not in ("backend", "response")}
    _settings(settings_cls, rest, where)  # validate now, build again at open
    return d


def parse_rig_config(data: Any, *, path: str | os.PathLike | None = None) -> RigConfig:
    """Validate a loaded YAML document; ``path`` anchors relative paths."""
    where = str(path) if path else "rig config"
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: the top level must be a mapping, got {type(data).__name__}")
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise ConfigError(f"{where}: unknown top-level key(s) {unknown}; known: {sorted(_TOP_KEYS)}")
    base = Path(path).resolve().parent if path else None
    if "projector" not in data or not data.get("cameras"):
        raise ConfigError(f"{where}: needs a 'projector' section and a non-empty 'cameras' list")
    proj = _device_section(data["projector"], f"{where}: projector", PROJECTOR_BACKENDS, base)
    cams = data["cameras"]
    if not isinstance(cams, list):
        raise ConfigError(f"{where}: 'cameras' must be a list, got {type(cams).__name__}")
    cams = tuple(_device_section(c, f"{where}: cameras[{k}]", CAMERA_BACKENDS, base) for k, c in enumerate(cams))
    exps = data.get("exposures_s", [1.0])
    if not isinstance(exps, list) or not exps or not all(isinstance(t, (int, float)) and t > 0 for t in exps):
        raise ConfigError(f"{where}: exposures_s={exps!r} must be a non-empty list of positive seconds")
    sync = dict(data.get("sync") or {})
    measure = dict(sync.pop("measure", None) or {})
    bad = sorted(set(measure) - _MEASURE_KEYS)
    if bad:
        raise ConfigError(f"{where}: sync.measure has unknown key(s) {bad}; known: {sorted(_MEASURE_KEYS)}")
    lat = sync.get("latency_s", 0.0)
    if lat != "auto" and not isinstance(lat, (int, float)):
        raise ConfigError(f"{where}: sync.latency_s={lat!r}; expected seconds or 'auto'")
    _settings(SyncSettings, {**sync, "latency_s": 0.0 if lat == "auto" else lat}, f"{where}: sync")
    scale = data.get("output_scale", 1.0)
    if not isinstance(scale, (int, float)) or not scale > 0:
        raise ConfigError(f"{where}: output_scale={scale!r} must be a positive number")
    bf = data.get("black_frames", 4)
    if not isinstance(bf, int) or bf < 1:
        raise ConfigError(f"{where}: black_frames={bf!r} must be an integer >= 1")
    return RigConfig(
        name=str(data.get("name") or (Path(path).stem if path else "rig")),
        projector=proj, cameras=cams, exposures_s=tuple(float(t) for t in exps), black_frames=bf,
        output_scale=float(scale), sync=sync, measure=measure, path=str(path) if path else None,
    )


def load_rig_config(path: str | os.PathLike) -> RigConfig:
    """Read and validate a rig config YAML file."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read rig config {str(path)!r}: {exc}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"rig config {str(path)!r} is not valid YAML: {exc}") from exc
    return parse_rig_config(data, path=path)


class RealRig:
    """A rig built from a config: implements the rig protocol through a DeviceRig.

    Attributes: ``device_rig`` (the DeviceRig), ``projector`` / ``cameras`` (the devices
    as opened, before the sync wrappers), ``sync`` (the SyncState with its stats),
    ``latency`` (the LatencyResult when it was measured), ``config``.
    """

    def __init__(self, config: RigConfig, projector: Projector, cameras: Sequence[Camera], device_rig: DeviceRig,
                 sync: SyncState, latency: LatencyResult | None) -> None:
        self.config = config
        self.projector = projector
        self.cameras = list(cameras)
        self.device_rig = device_rig
        self.sync = sync
        self.latency = latency

    # rig protocol
    @property
    def projector_shape(self):
        return self.device_rig.projector_shape

    @property
    def camera_shapes(self):
        return self.device_rig.camera_shapes

    @property
    def channels(self):
        return self.device_rig.channels

    def acquire(self, pattern: np.ndarray) -> list[np.ndarray]:
        return self.device_rig.acquire(pattern)

    def noise_sigma(self) -> list[float]:
        return self.device_rig.noise_sigma()

    def metadata(self) -> dict:
        """Plain data describing the rig and this run's synchronisation, for capture metadata."""
        cams = []
        for c in self.cameras:
            d = c.describe() if hasattr(c, "describe") else {"backend": type(c).__name__}
            cams.append(d)
        return {
            "rig": self.config.name,
            "config": self.config.path,
            "projector": {"backend": type(self.projector).__name__, "shape": list(self.projector_shape)},
            "cameras": cams,
            "exposures_s": list(self.device_rig.exposures_s),
            "sync": {**dataclasses.asdict(self.sync.settings), "stats": self.sync.stats.to_dict()},
            "latency": self.latency.to_dict() if self.latency else None,
        }

    def remeasure_black(self) -> None:
        """Forget the black bracket (and the noise measured from it): the next
        ``acquire`` or ``noise_sigma`` measures it again. A capture run calls this when
        the cameras have moved, since the ambient light they see has changed."""
        self.device_rig._black = None
        self.device_rig._sigma = None

    def close(self) -> None:
        errors = []
        for dev in [*self.cameras, self.projector]:
            try:
                dev.close()
            except Exception as exc:  # noqa: BLE001 - close everything, then report
                errors.append(exc)
        if errors:
            raise errors[0]

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _open_projector(section: dict) -> Projector:
    settings_cls, proj_cls = _import(PROJECTOR_BACKENDS[section["backend"]])
    rest = {k: v for k, v in section.items() if k not in ("backend", "response")}
    proj = proj_cls(_settings(settings_cls, rest, "projector"))
    if section.get("response"):
        from .radiometry import LinearizedProjector, ProjectorResponse

        proj = LinearizedProjector(proj, ProjectorResponse.load(section["response"]))
    return proj


def _open_camera(section: dict, k: int) -> Camera:
    settings_cls, cam_cls = _import(CAMERA_BACKENDS[section["backend"]])
    rest = {k2: v for k2, v in section.items() if k2 not in ("backend", "response")}
    cam = cam_cls(_settings(settings_cls, rest, f"cameras[{k}]"))
    if section.get("response"):
        from .radiometry import LinearizedCamera, ResponseCurve

        cam = LinearizedCamera(cam, ResponseCurve.load(section["response"]))
    return cam


def open_rig(
    config: RigConfig | str | os.PathLike,
    *,
    camera_hook: Callable[[int, Camera], Camera] | None = None,
    projector_hook: Callable[[Projector], Projector] | None = None,
) -> RealRig:
    """Open every device of a rig config and return a capturable :class:`RealRig`.

    camera_hook / projector_hook : optional wrappers applied to each opened device
        before synchronisation (tests use them to inject lag)
    Devices already opened are closed again if a later one fails.
    """
    cfg = config if isinstance(config, RigConfig) else load_rig_config(config)
    opened: list = []
    try:
        projector = _open_projector(cfg.projector)
        opened.append(projector)
        if projector_hook is not None:
            projector = projector_hook(projector)
            opened[-1] = projector
        cameras: list[Camera] = []
        for k, sec in enumerate(cfg.cameras):
            cam = _open_camera(sec, k)
            opened.append(cam)
            if camera_hook is not None:
                cam = camera_hook(k, cam)
                opened[-1] = cam
            cam.set_exposure(cfg.exposures_s[0])
            if len(cfg.exposures_s) > 1 and not getattr(cam, "exposure_controlled", True):
                rep = getattr(cam, "controls", {}).get("exposure")
                raise ConfigError(
                    f"cameras[{k}] ({sec['backend']}) cannot set its exposure ({rep.detail if rep else 'no report'}), "
                    f"so the HDR bracket exposures_s={list(cfg.exposures_s)} cannot be used; give one exposure"
                )
            cameras.append(cam)
        sync_values = dict(cfg.sync)
        latency = None
        if sync_values.get("latency_s", 0.0) == "auto":
            m = dict(cfg.measure)
            which = int(m.pop("camera", 0))
            if not 0 <= which < len(cameras):
                raise ConfigError(f"sync.measure.camera={which} but the rig has {len(cameras)} camera(s)")
            latency = measure_latency(projector, cameras[which], **m)
            sync_values["latency_s"] = latency.latency_s + latency.capture_period_s
        state = SyncState(_settings(SyncSettings, sync_values, "sync"))
        rig = DeviceRig(
            SyncedProjector(projector, state),
            [SyncedCamera(c, state) for c in cameras],
            exposures_s=cfg.exposures_s,
            black_frames=cfg.black_frames,
            output_scale=cfg.output_scale,
        )
        return RealRig(cfg, projector, cameras, rig, state, latency)
    except BaseException:
        for dev in reversed(opened):
            try:
                dev.close()
            except Exception:  # noqa: BLE001 - already failing
                pass
        raise
