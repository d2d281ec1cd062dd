"""The run configuration: one YAML file describing a multi-position capture run.

::

    name: gantry-demo
    rig:                       # what produces the images
      kind: scene              # scene (a simulated scene) | transports (.npz files) | devices (a real rig)
      scene: gantry            # scene kind: reference name or YAML path
      projector: [16, 16]      #   optional: rescale the projector / cameras (H, W)
      camera: [16, 20]
      ideal: false             #   true: exact T·p images (no sensor noise, no black level)
      overrides: {}            #   top-level scene keys replaced (e.g. sensor)
      # files: [a.npz, b.npz]  # transports kind: one transport file per view
      # layout: stations       #   stations: file k is position k | array: one position, one view per file
      # config: ../rigs/lab-genicam.yaml   # devices kind: a rig config (rig.devices.config), the only key
    positioner:                # moving cameras only (scene kinds gantry / robot)
      kind: simulated          # simulated | ur | gantry
      # the ur / gantry kinds take the driver settings here (host or port, workspace, ...)
    positions:                 # moving cameras only
      stations: scene          # 'scene' (the scene's stations) or a list of targets
      # grid: {x: [0.0, 0.3, 3], y: [0, 0, 1], z: [0.0, 0.2, 3]}   (start, stop, count per axis)
    method:
      name: brute-force
      settings: {threshold: 0.0}
    hdr:
      exposures_s: [1.0]       # the HDR bracket: replaces the scene's, or the rig config's exposures_s
    output:
      field: out/gantry.r6d    # the Zarr field store
      journal: null            # default: <field>.journal
      log: null                # default: <field>.log
      value_dtype: float16     # of the stored transport values
      compression: pcodec
    journal: {fsync: true, max_bytes: 8589934592, frame_dtype: float32}
    relight:                   # after the capture: images relit from the field
      - {kind: area-light, positions: all, output: out/gantry-area.png}

A ``devices`` rig is opened once per run with :func:`rig.devices.config.open_rig` and
closed at its end; with no positioner it is one position whose views are its cameras (a
fixed camera or camera array); with a ``ur`` or ``gantry`` positioner the cameras move,
one position per ``positions.stations`` target.

Paths: inputs (scene files, transport files, rig configs) are relative to the YAML file's folder;
outputs (``output.*``, ``relight[*].output``) are relative to the working directory.
Every unknown key raises :class:`ConfigError` naming its path and the allowed keys.

The *run digest* covers what decides the frames (rig, positioner kind, positions,
method and settings, HDR; for a ``devices`` rig the content of its rig config file and
of the response curves it names); the journal and the field store carry it, and a run
whose digest differs refuses to resume into them.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from reflectance6d.errors import ConfigError

from .journal import JournalSettings

__all__ = [
    "RunConfig", "RigConfig", "PositionerConfig", "MethodConfig", "OutputConfig", "RelightConfig",
    "load_run_config", "load_run_configs", "parse_run_config",
]


class _Section:
    """A mapping with a path (for messages) that rejects unknown keys."""

    def __init__(self, data: Any, path: str, allowed: tuple[str, ...], required: tuple[str, ...] = ()):
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ConfigError(f"{path} must be a mapping, got {type(data).__name__} {data!r}")
        unknown = sorted(set(data) - set(allowed))
        if unknown:
            raise ConfigError(f"{path}: unknown key(s) {unknown}; allowed: {sorted(allowed)}")
        missing = [k for k in required if k not in data]
        if missing:
            raise ConfigError(f"{path}: missing required key(s) {missing}")
        self.data, self.path = data, path

    def get(self, key, default=None):
        return self.data.get(key, default)

    def choice(self, key, options, default):
        v = self.data.get(key, default)
        if v not in options:
            raise ConfigError(f"{self.path}.{key}={v!r}; expected one of {list(options)}")
        return v

    def boolean(self, key, default: bool) -> bool:
        v = self.data.get(key, default)
        if not isinstance(v, bool):
            raise ConfigError(f"{self.path}.{key}={v!r} must be true or false")
        return v

    def shape2(self, key):
        v = self.data.get(key)
        if v is None:
            return None
        if not (isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(x, int) and x > 0 for x in v)):
            raise ConfigError(f"{self.path}.{key}={v!r} must be [height, width] positive integers")
        return (int(v[0]), int(v[1]))


@dataclass(frozen=True)
class RigConfig:
    """kind : scene | transports | devices. For ``devices``: ``config`` is the rig config
    path, ``devices`` the parsed :class:`rig.devices.config.RigConfig` (as in the file;
    the session applies ``run.hdr``), ``config_digest`` the content digest of the file
    and of the response curves it names (read once, when the run file is parsed)."""

    kind: str
    scene: str | None = None
    projector: tuple[int, int] | None = None
    camera: tuple[int, int] | None = None
    ideal: bool = False
    overrides: dict = field(default_factory=dict)
    files: tuple[Path, ...] = ()
    layout: str = "stations"
    base_dir: Path = Path(".")
    config: Path | None = None
    devices: Any = None
    config_digest: str | None = None

    def scene_ref(self) -> str:
        """The scene name, or its path resolved against the YAML folder."""
        s = str(self.scene)
        if Path(s).suffix:
            p = Path(s)
            return str(p if p.is_absolute() else (self.base_dir / p))
        return s


@dataclass(frozen=True)
class PositionerConfig:
    """kind : none | simulated | ur | gantry; options : the driver's settings mapping."""

    kind: str = "none"
    options: dict = field(default_factory=dict)
    repeatability_m: float = 0.0


@dataclass(frozen=True)
class MethodConfig:
    name: str
    settings: dict = field(default_factory=dict)


@dataclass(frozen=True)
class OutputConfig:
    field: Path
    journal: Path
    log: Path
    value_dtype: str = "float16"
    compression: str = "pcodec"


@dataclass(frozen=True)
class RelightConfig:
    """kind : area-light; positions : list of position indices or None (= all);
    views : view indices lit at each of those positions, or None (= all; e.g. a block
    of mirrors of a mirror array); weights : one per position (None = equal);
    output : image path (.png also writes .exr; .exr alone)."""

    kind: str
    output: Path
    positions: tuple[int, ...] | None = None
    weights: tuple[float, ...] | None = None
    upsample: str = "bicubic"
    views: tuple[int, ...] | None = None


@dataclass(frozen=True)
class RunConfig:
    name: str
    rig: RigConfig
    positioner: PositionerConfig
    stations: str | np.ndarray | dict | None
    method: MethodConfig
    hdr: dict
    output: OutputConfig
    journal: JournalSettings
    relight: tuple[RelightConfig, ...]
    source: Path | None = None

    def digest(self) -> str:
        """Hex digest of everything that decides the frames of the run."""
        stations = self.stations.tolist() if isinstance(self.stations, np.ndarray) else self.stations
        files = []
        for p in self.rig.files:
            h = hashlib.blake2b(digest_size=12)
            with open(p, "rb") as f:
                for chunk in iter(lambda: f.read(1 << 20), b""):
                    h.update(chunk)
            files.append(h.hexdigest())
        rig = {"kind": self.rig.kind, "scene": self.rig.scene, "projector": self.rig.projector,
               "camera": self.rig.camera, "ideal": self.rig.ideal, "overrides": self.rig.overrides,
               "files": files, "layout": self.rig.layout}
        if self.rig.kind == "devices":  # the other kinds' digests stay as they were
            rig["config"] = self.rig.config_digest
        doc = {
            "rig": rig,
            "positioner": self.positioner.kind,
            "stations": stations,
            "method": {"name": self.method.name, "settings": self.method.settings},
            "hdr": self.hdr,
        }
        text = json.dumps(doc, sort_keys=True, separators=(",", ":"), default=str)
        return hashlib.blake2b(text.encode(), digest_size=12).hexdigest()


def _blake(data: bytes) -> str:
    return hashlib.blake2b(data, digest_size=12).hexdigest()


def _parse_devices_rig(r: "_Section", base_dir: Path) -> RigConfig:
    """``rig: {kind: devices, config: RIG.yaml}``: the rig config is read and validated now."""
    for k, owner in (("scene", "scene"), ("projector", "scene"), ("camera", "scene"), ("overrides", "scene"),
                     ("ideal", "scene"), ("files", "transports"), ("layout", "transports")):
        if r.get(k) is not None:
            raise ConfigError(f"run.rig.{k} belongs to kind {owner!r}, not 'devices' (a real rig's devices, shapes "
                              "and exposures come from its rig config run.rig.config; the HDR bracket from run.hdr)")
    c = r.get("config")
    if not isinstance(c, str) or not c:
        raise ConfigError(f"run.rig.config={c!r} must be the path of a rig config YAML (see datasets/rigs/) "
                          "for kind 'devices'")
    p = Path(os.path.expanduser(c))
    p = p if p.is_absolute() else base_dir / p
    if not p.is_file():
        raise ConfigError(f"run.rig.config: {c!r} does not exist (looked for {str(p)!r})")
    p = p.resolve()
    from rig.devices.config import parse_rig_config

    raw = p.read_bytes()
    try:
        doc = yaml.safe_load(raw.decode("utf-8"))
    except (UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ConfigError(f"run.rig.config: {str(p)!r} is not valid YAML: {exc}") from exc
    try:
        devices = parse_rig_config(doc, path=p)
    except ConfigError as exc:
        raise ConfigError(f"run.rig.config: {exc}") from exc
    # the content decides the frames (device settings, exposures, output scale, and the
    # response curves that linearise them); its path does not
    parts = {"file": _blake(raw), "responses": []}
    for sec in (devices.projector, *devices.cameras):
        resp = sec.get("response")
        parts["responses"].append(None if resp is None else _blake(Path(resp).read_bytes()))
    digest = _blake(json.dumps(parts, sort_keys=True).encode())
    return RigConfig("devices", base_dir=base_dir, config=p, devices=devices, config_digest=digest)


def _number_list(v, path: str, width: int | None = None) -> list[float]:
    if not isinstance(v, (list, tuple)) or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        raise ConfigError(f"{path}={v!r} must be a list of numbers")
    if width is not None and len(v) != width:
        raise ConfigError(f"{path}={v!r} must have {width} numbers")
    return [float(x) for x in v]


def _parse_stations(sec: _Section):
    if "stations" in sec.data and "grid" in sec.data:
        raise ConfigError(f"{sec.path}: give either 'stations' or 'grid', not both")
    if "grid" in sec.data:
        g = _Section(sec.get("grid"), f"{sec.path}.grid", ("x", "y", "z"), ("x", "y", "z"))
        axes = []
        for a in "xyz":
            v = g.get(a)
            if not (isinstance(v, list) and len(v) == 3 and isinstance(v[2], int) and v[2] >= 1):
                raise ConfigError(f"{g.path}.{a}={v!r} must be [start, stop, count] (count a positive integer)")
            axes.append(np.linspace(float(v[0]), float(v[1]), int(v[2])))
        # the order of the scenes' station grids: x outermost, z innermost
        pts = [[x, y, z] for x in axes[0] for y in axes[1] for z in axes[2]]
        return np.asarray(pts, np.float64)
    st = sec.get("stations", "scene")
    if st == "scene":
        return "scene"
    if not isinstance(st, list) or not st:
        raise ConfigError(f"{sec.path}.stations must be 'scene' or a non-empty list of targets, got {st!r}")
    rows = [_number_list(r, f"{sec.path}.stations[{k}]") for k, r in enumerate(st)]
    widths = {len(r) for r in rows}
    if len(widths) != 1 or widths.pop() not in (3, 6):
        raise ConfigError(f"{sec.path}.stations: every target needs 3 (gantry) or 6 (robot pose) numbers")
    return np.asarray(rows, np.float64)


def parse_run_config(data: Any, *, base_dir: Path = Path("."), source: Path | None = None) -> RunConfig:
    """Validate a run-config mapping (see the module docstring)."""
    top = _Section(data, "run", ("name", "rig", "positioner", "positions", "method", "hdr", "output", "journal", "relight"),
                   ("rig", "method", "output"))
    name = top.get("name", source.stem if source else "run")
    if not isinstance(name, str) or not name:
        raise ConfigError(f"run.name={name!r} must be a non-empty string")

    r = _Section(top.get("rig"), "run.rig",
                 ("kind", "scene", "projector", "camera", "ideal", "overrides", "files", "layout", "config"), ("kind",))
    kind = r.get("kind", "scene")
    if kind not in ("scene", "transports", "devices"):
        raise ConfigError(f"run.rig.kind={kind!r}; expected one of ['scene', 'transports'] (simulated) "
                          "or 'devices' (a real rig named by run.rig.config)")
    if kind != "devices" and r.get("config") is not None:
        raise ConfigError(f"run.rig.config belongs to kind 'devices', not {kind!r}")
    if kind == "devices":
        rig = _parse_devices_rig(r, base_dir)
    elif kind == "scene":
        if not isinstance(r.get("scene"), str):
            raise ConfigError("run.rig.scene must name a scene (reference name or YAML path) for kind 'scene'")
        if r.get("files") is not None:
            raise ConfigError("run.rig.files belongs to kind 'transports', not 'scene'")
        ov = r.get("overrides", {}) or {}
        if not isinstance(ov, dict):
            raise ConfigError(f"run.rig.overrides must be a mapping, got {ov!r}")
        rig = RigConfig("scene", scene=r.get("scene"), projector=r.shape2("projector"), camera=r.shape2("camera"),
                        ideal=r.boolean("ideal", False), overrides=dict(ov), base_dir=base_dir)
    else:
        files = r.get("files")
        if not isinstance(files, list) or not files or not all(isinstance(f, str) for f in files):
            raise ConfigError(f"run.rig.files={files!r} must be a non-empty list of transport .npz paths")
        paths = tuple((Path(f) if Path(f).is_absolute() else base_dir / f) for f in files)
        for f, p in zip(files, paths):
            if not p.is_file():
                raise ConfigError(f"run.rig.files: {f!r} does not exist (looked for {str(p)!r})")
        for k in ("scene", "projector", "camera", "overrides"):
            if r.get(k) is not None:
                raise ConfigError(f"run.rig.{k} belongs to kind 'scene', not 'transports'")
        rig = RigConfig("transports", files=paths, layout=r.choice("layout", ("stations", "array"), "stations"),
                        ideal=r.boolean("ideal", True), base_dir=base_dir)

    praw = top.get("positioner")
    if praw is None:
        positioner = PositionerConfig("simulated" if rig.kind == "scene" else "none")
    else:
        if not isinstance(praw, dict) or "kind" not in praw:
            raise ConfigError("run.positioner must be a mapping with a 'kind' (simulated, ur, gantry)")
        pk = praw["kind"]
        if pk not in ("simulated", "ur", "gantry", "none"):
            raise ConfigError(f"run.positioner.kind={pk!r}; expected one of ['simulated', 'ur', 'gantry', 'none']")
        opts = {k: v for k, v in praw.items() if k != "kind"}
        rep = 0.0
        if pk == "simulated":
            _Section(opts, "run.positioner", ("repeatability_m",))
            rep = float(opts.get("repeatability_m", 0.0))
            if rep < 0:
                raise ConfigError(f"run.positioner.repeatability_m={rep} must be >= 0")
            opts = {}
        elif pk in ("ur", "gantry"):
            from rig.drivers.gantry import GantrySettings
            from rig.drivers.ur import URSettings

            (URSettings if pk == "ur" else GantrySettings).from_dict(dict(opts), where="run.positioner")  # validate now
        positioner = PositionerConfig(pk, opts, rep)

    stations = None
    if top.get("positions") is not None:
        stations = _parse_stations(_Section(top.get("positions"), "run.positions", ("stations", "grid")))
    elif rig.kind == "scene":
        stations = "scene"

    m = _Section(top.get("method"), "run.method", ("name", "settings"), ("name",))
    if not isinstance(m.get("name"), str):
        raise ConfigError(f"run.method.name={m.get('name')!r} must be a method name")
    msettings = m.get("settings", {}) or {}
    if not isinstance(msettings, dict):
        raise ConfigError(f"run.method.settings must be a mapping, got {msettings!r}")
    from .plan import get_method

    get_method(m.get("name")).settings_from_dict(msettings)  # unknown method / setting fails here
    method = MethodConfig(m.get("name"), dict(msettings))

    h = _Section(top.get("hdr"), "run.hdr", ("exposures_s",))
    hdr = {}
    if h.get("exposures_s") is not None:
        ex = _number_list(h.get("exposures_s"), "run.hdr.exposures_s")
        if not ex or any(t <= 0 for t in ex):
            raise ConfigError(f"run.hdr.exposures_s={ex} must be positive seconds")
        hdr["exposures_s"] = ex

    o = _Section(top.get("output"), "run.output", ("field", "journal", "log", "value_dtype", "compression"), ("field",))
    if not isinstance(o.get("field"), str):
        raise ConfigError(f"run.output.field={o.get('field')!r} must be a path")
    fpath = Path(o.get("field"))
    output = OutputConfig(
        field=fpath,
        journal=Path(o.get("journal")) if o.get("journal") else fpath.with_name(fpath.name + ".journal"),
        log=Path(o.get("log")) if o.get("log") else fpath.with_name(fpath.name + ".log"),
        value_dtype=o.choice("value_dtype", ("float16", "float32"), "float16"),
        compression=o.choice("compression", ("pcodec", "blosc"), "pcodec"),
    )

    j = _Section(top.get("journal"), "run.journal", ("fsync", "max_bytes", "min_free_bytes", "frame_dtype", "compress_level"))
    jvals = dict(j.data)
    for k in ("max_bytes", "min_free_bytes"):
        if k in jvals and isinstance(jvals[k], float) and jvals[k].is_integer():
            jvals[k] = int(jvals[k])
    journal = JournalSettings(**jvals)

    relights = []
    rl = top.get("relight") or []
    if not isinstance(rl, list):
        raise ConfigError(f"run.relight must be a list, got {rl!r}")
    for k, item in enumerate(rl):
        s = _Section(item, f"run.relight[{k}]", ("kind", "positions", "views", "weights", "output", "upsample"),
                     ("kind", "output"))
        s.choice("kind", ("area-light",), "area-light")
        pos = s.get("positions", "all")
        if pos == "all":
            pos = None
        elif not (isinstance(pos, list) and pos and all(isinstance(p, int) and p >= 0 for p in pos)):
            raise ConfigError(f"{s.path}.positions={pos!r} must be 'all' or a list of position indices")
        w = s.get("weights")
        if w is not None:
            w = tuple(_number_list(w, f"{s.path}.weights"))
        views = s.get("views", "all")
        if views == "all":
            views = None
        elif not (isinstance(views, list) and views and all(isinstance(v, int) and v >= 0 for v in views)):
            raise ConfigError(f"{s.path}.views={views!r} must be 'all' or a list of view indices")
        relights.append(RelightConfig("area-light", Path(s.get("output")), tuple(pos) if pos else None, w,
                                      s.choice("upsample", ("bicubic", "box"), "bicubic"),
                                      tuple(views) if views else None))

    return RunConfig(name, rig, positioner, stations, method, hdr, output, journal, tuple(relights), source)


def _read_yaml(path: str | os.PathLike) -> tuple[Path, Any]:
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"run configuration {str(p)!r} does not exist")
    try:
        return p, yaml.safe_load(p.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ConfigError(f"run configuration {str(p)!r} is not valid YAML: {exc}") from exc


def load_run_config(path: str | os.PathLike) -> RunConfig:
    """Read and validate a single-run YAML file (``yaml.safe_load``)."""
    p, data = _read_yaml(path)
    if isinstance(data, dict) and "runs" in data:
        raise ConfigError(f"{str(p)!r} holds several runs; use load_run_configs")
    return parse_run_config(data, base_dir=p.resolve().parent, source=p)


def load_run_configs(path: str | os.PathLike) -> list[RunConfig]:
    """Read a run file holding one run, or several::

        defaults: {method: {...}, journal: {...}}   # optional, merged into every run
        runs:
          - {name: gantry, rig: {...}, output: {...}, ...}
          - {name: mirror-array, ...}

    A run's own keys replace the defaults' (top-level keys, not merged deeper).
    Names and output fields must be unique.
    """
    p, data = _read_yaml(path)
    base = p.resolve().parent
    if not (isinstance(data, dict) and "runs" in data):
        return [parse_run_config(data, base_dir=base, source=p)]
    top = _Section(data, "file", ("defaults", "runs"), ("runs",))
    defaults = top.get("defaults", {}) or {}
    if not isinstance(defaults, dict):
        raise ConfigError(f"defaults must be a mapping, got {defaults!r}")
    runs = top.get("runs")
    if not isinstance(runs, list) or not runs:
        raise ConfigError("runs must be a non-empty list of run mappings")
    out = []
    for k, item in enumerate(runs):
        if not isinstance(item, dict):
            raise ConfigError(f"runs[{k}] must be a mapping, got {item!r}")
        merged = {**defaults, **item}
        try:
            out.append(parse_run_config(merged, base_dir=base, source=p))
        except ConfigError as exc:
            raise ConfigError(f"runs[{k}] ({item.get('name', '?')}): {exc}") from exc
    names = [c.name for c in out]
    fields = [str(c.output.field) for c in out]
    if len(set(names)) != len(names) or len(set(fields)) != len(fields):
        raise ConfigError(f"runs need distinct names and output fields; got names {names}, fields {fields}")
    return out
