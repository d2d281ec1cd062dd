"""Scene files: YAML declarations of simulated scenes, validated strictly.

A scene names its light effects explicitly; the simulator runs only those (see
:mod:`rig.sim.build`). The reference scenes live in ``datasets/scenes/*.yaml``;
``load_scene("box")`` finds them by name, or takes a path.

Top-level keys (``datasets/scenes/README.md`` documents every field)::

    name, description, channels (1|3), effects [...], light_power, blur_px, seed,
    projector {...}, one rig kind: camera | camera_array | mirror_array | gantry | robot,
    objects [...], interreflection {...}, caustics {...}, subsurface {...},
    sensor {...}, exposures_s [...]

Every unknown or misspelled key raises :class:`ConfigError` naming its path and the
keys that are allowed there.
"""

from __future__ import annotations

import difflib
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from reflectance6d.errors import ConfigError

from .cameras import ViewModel, look_at_cam_from_world
from .geometry import Box, Cylinder, Rectangle, Sphere, rotation_from_euler_deg
from .sensor import SensorModel

__all__ = [
    "EFFECTS",
    "Material",
    "SceneObject",
    "MirrorArray",
    "MovingCamera",
    "Scene",
    "load_scene",
    "scene_names",
    "SCENES_DIR",
]

#: every light effect a scene may name
EFFECTS = ("direct", "shadows", "mirror", "refraction", "caustics", "interreflection", "subsurface")

SCENES_DIR = Path(__file__).resolve().parents[2] / "datasets" / "scenes"

_MATERIAL_EFFECT = {"mirror": "mirror", "glass": "refraction", "subsurface": "subsurface"}


@dataclass(frozen=True, eq=False)
class Material:
    """kind : diffuse | mirror | glass | subsurface
    albedo : (C,) diffuse (or subsurface) albedo; checker : optional (cell size m, albedo2 (C,))
    reflectance : (C,) mirror reflectance; ior, transmittance (C,) : glass
    mean_free_path : metres, subsurface diffusion length
    """

    kind: str
    albedo: np.ndarray
    checker: tuple[float, np.ndarray] | None = None
    reflectance: np.ndarray | None = None
    ior: float = 1.5
    transmittance: np.ndarray | None = None
    mean_free_path: float = 0.01

    def albedo_at(self, uv: np.ndarray, sizes: tuple[float, float] | None) -> np.ndarray:
        """(N, C) albedo at surface coordinates uv (N, 2)."""
        base = np.broadcast_to(self.albedo, (uv.shape[0], self.albedo.size)).copy()
        if self.checker is None:
            return base
        cell, alt = self.checker
        su, sv = sizes or (1.0, 1.0)
        parity = (np.floor(uv[:, 0] * su / cell) + np.floor(uv[:, 1] * sv / cell)) % 2 == 1
        base[parity] = alt
        return base


@dataclass(frozen=True, eq=False)
class SceneObject:
    name: str
    shape: Any  # a geometry object (Rectangle, Box, Sphere, Cylinder)
    material: Material

    @property
    def texture_size(self) -> tuple[float, float] | None:
        if isinstance(self.shape, Rectangle):
            return tuple(self.shape.size)
        if isinstance(self.shape, Sphere):
            r = self.shape.radius
            return (2 * np.pi * r, np.pi * r)
        if isinstance(self.shape, Cylinder):
            return (2 * np.pi * self.shape.radius, self.shape.height)
        return None


@dataclass(frozen=True, eq=False)
class MirrorArray:
    """One camera looking at rows × cols planar mirrors; each image tile is a virtual view.

    Mirror m lies on the plane through ``points[m]`` with unit normal ``normals[m]``
    (world frame, towards the camera), chosen so that the tile's centre ray reflects
    towards ``target``.
    """

    camera: ViewModel
    rows: int
    cols: int
    points: np.ndarray  # (M, 3)
    normals: np.ndarray  # (M, 3)
    reflectance: float

    def tile_slices(self) -> list[tuple[slice, slice]]:
        h, w = self.camera.shape
        ys = np.linspace(0, h, self.rows + 1).round().astype(int)
        xs = np.linspace(0, w, self.cols + 1).round().astype(int)
        return [(slice(ys[r], ys[r + 1]), slice(xs[c], xs[c + 1])) for r in range(self.rows) for c in range(self.cols)]


@dataclass(frozen=True, eq=False)
class MovingCamera:
    """A camera carried by a gantry or a robot.

    kind : 'gantry' (readings = axis positions [x, y, z] m; base_from_tcp is a pure
        translation ``axes @ reading``) or 'robot' (readings = UR TCP poses
        [x, y, z, rx, ry, rz] in the base frame).
    world_from_base : (4, 4); tcp_from_cam : (4, 4) hand-eye; stations : (N, 3|6)
    workspace_min/max : (3,) box the tool centre must stay inside (metres, base frame)
    """

    kind: str
    intrinsics_view: ViewModel  # shape and intrinsics; its pose is unused
    world_from_base: np.ndarray
    tcp_from_cam: np.ndarray
    stations: np.ndarray
    axes: np.ndarray
    workspace_min: np.ndarray
    workspace_max: np.ndarray

    def base_from_tcp(self, reading: np.ndarray) -> np.ndarray:
        reading = np.asarray(reading, np.float64)
        T = np.eye(4)
        if self.kind == "gantry":
            T[:3, 3] = self.axes @ reading[:3]
        else:
            from scipy.spatial.transform import Rotation

            T[:3, :3] = Rotation.from_rotvec(reading[3:6]).as_matrix()
            T[:3, 3] = reading[:3]
        return T

    def view_at(self, reading: np.ndarray) -> ViewModel:
        world_from_cam = self.world_from_base @ self.base_from_tcp(reading) @ self.tcp_from_cam
        v = self.intrinsics_view
        return ViewModel(v.shape, v.lensmodel, v.intrinsics, np.linalg.inv(world_from_cam))


@dataclass(frozen=True, eq=False)
class Scene:
    name: str
    description: str
    channels: int
    effects: frozenset[str]
    projector: ViewModel
    projector_black: float
    rig_kind: str  # camera | camera-array | mirror-array | gantry | robot
    cameras: tuple[ViewModel, ...]  # fixed cameras (camera, camera-array)
    mirror_array: MirrorArray | None
    moving: MovingCamera | None
    objects: tuple[SceneObject, ...]
    light_power: float = 1.0
    blur_px: float = 0.5
    patch_size: float = 0.05
    bounces: int = 0  # 0 = all (solved exactly)
    caustic_samples: int = 2
    sensor: SensorModel | None = None
    exposures_s: tuple[float, ...] = (1.0,)
    seed: int = 0
    source: str = ""
    raw: dict = field(default_factory=dict)

    def has(self, effect: str) -> bool:
        return effect in self.effects


# --------------------------------------------------------------------------- loading


def scene_names() -> list[str]:
    """Names of the reference scenes shipped in datasets/scenes/."""
    return sorted(p.stem for p in SCENES_DIR.glob("*.yaml"))


def load_scene(
    name_or_path: str | os.PathLike,
    *,
    projector: tuple[int, int] | None = None,
    camera: tuple[int, int] | None = None,
    overrides: dict | None = None,
) -> Scene:
    """Load a scene by reference name or YAML path.

    projector, camera : (H, W) to rescale the projector / every camera, keeping the
        fields of view (so a small test scene scales to a 1024×768 projector)
    overrides : top-level keys replaced before validation (e.g. {"sensor": {...}})
    """
    p = Path(name_or_path)
    if not p.suffix:
        cand = SCENES_DIR / f"{name_or_path}.yaml"
        if not cand.is_file():
            raise ConfigError(f"unknown scene {str(name_or_path)!r}; reference scenes: {scene_names()}")
        p = cand
    if not p.is_file():
        raise ConfigError(f"scene file {str(p)!r} does not exist")
    with open(p, encoding="utf-8") as f:
        try:
            data = yaml.safe_load(f)
        except yaml.YAMLError as exc:
            raise ConfigError(f"scene file {str(p)!r} is not valid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"scene file {str(p)!r} must hold a mapping at the top level")
    data = dict(data)
    if overrides:
        data.update(overrides)
    scene = parse_scene(data, source=str(p))
    if projector is not None or camera is not None:
        scene = rescale(scene, projector=projector, camera=camera)
    return scene


def rescale(scene: Scene, *, projector=None, camera=None) -> Scene:
    """The same scene at other projector / camera resolutions (fields of view kept)."""
    proj = scene.projector.with_shape(projector) if projector is not None else scene.projector
    if camera is None:
        return replace(scene, projector=proj)
    cams = tuple(c.with_shape(camera) for c in scene.cameras)
    mirror = scene.mirror_array
    if mirror is not None:
        full = (camera[0] * mirror.rows, camera[1] * mirror.cols)  # camera = per-view size
        mirror = replace(mirror, camera=mirror.camera.with_shape(full))
    moving = scene.moving
    if moving is not None:
        moving = replace(moving, intrinsics_view=moving.intrinsics_view.with_shape(camera))
    return replace(scene, projector=proj, cameras=cams, mirror_array=mirror, moving=moving)


class _Section:
    """A mapping being validated: tracks its path and which keys were used."""

    def __init__(self, data: Any, path: str, allowed: tuple[str, ...]):
        if not isinstance(data, dict):
            raise ConfigError(f"{path} must be a mapping, got {type(data).__name__} {data!r}")
        self.data = data
        self.path = path
        unknown = [k for k in data if k not in allowed]
        if unknown:
            k = unknown[0]
            hint = difflib.get_close_matches(str(k), allowed, n=1)
            extra = f" (did you mean {hint[0]!r}?)" if hint else ""
            raise ConfigError(f"unknown key {k!r} in {path}{extra}; allowed keys: {sorted(allowed)}")

    def get(self, key, default=None):
        return self.data.get(key, default)

    def req(self, key):
        if key not in self.data:
            raise ConfigError(f"{self.path} lacks the required key {key!r}")
        return self.data[key]

    def vec(self, key, n, default=None):
        v = self.data.get(key, default) if default is not None else self.req(key)
        try:
            a = np.asarray(v, np.float64).ravel()
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{self.path}.{key} must be {n} numbers, got {v!r}") from exc
        if a.size != n or not np.all(np.isfinite(a)):
            raise ConfigError(f"{self.path}.{key} must be {n} finite numbers, got {v!r}")
        return a

    def num(self, key, default=None, *, lo=None, hi=None, integer=False):
        v = self.data.get(key, default)
        if v is None:
            raise ConfigError(f"{self.path} lacks the required key {key!r}")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(f"{self.path}.{key} must be a number, got {v!r}")
        if integer and int(v) != v:
            raise ConfigError(f"{self.path}.{key} must be an integer, got {v!r}")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise ConfigError(f"{self.path}.{key}={v!r} must lie within [{lo}, {hi}]")
        return int(v) if integer else float(v)

    def shape(self, key, default=None):
        v = self.data.get(key, default)
        if v is None:
            raise ConfigError(f"{self.path} lacks the required key {key!r}")
        if not (isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(x, int) and x > 0 for x in v)):
            raise ConfigError(f"{self.path}.{key} must be [height, width] positive integers, got {v!r}")
        return (int(v[0]), int(v[1]))


_VIEW_KEYS = ("shape", "fov_deg", "position", "look_at", "up", "distortion")


def _view(sec: _Section) -> ViewModel:
    shape = sec.shape("shape")
    fov = sec.num("fov_deg", 40.0, lo=1.0, hi=170.0)
    dist = sec.get("distortion")
    if dist is not None:
        dist = np.asarray(dist, np.float64)
        if dist.ndim != 1 or dist.size > 8:
            raise ConfigError(f"{sec.path}.distortion must be up to 8 OpenCV coefficients, got {sec.get('distortion')!r}")
    pose = look_at_cam_from_world(sec.vec("position", 3), sec.vec("look_at", 3), sec.vec("up", 3, [0, 0, 1]))
    return ViewModel.from_fov(shape, fov, pose, distortion=dist)


def _color(sec: _Section, key, channels, default):
    v = sec.get(key, default)
    a = np.asarray(v, np.float64).ravel()
    if a.size == 1:
        a = np.repeat(a, channels)
    if a.size != channels or np.any(a < 0) or np.any(a > 1):
        raise ConfigError(f"{sec.path}.{key} must be one value or {channels} values in [0, 1], got {v!r}")
    return a


def _material(data, path, channels) -> Material:
    sec = _Section(data, path, ("type", "albedo", "checker", "reflectance", "ior", "transmittance", "mean_free_path"))
    kind = sec.get("type", "diffuse")
    if kind not in ("diffuse", "mirror", "glass", "subsurface"):
        raise ConfigError(f"{path}.type={kind!r}; expected diffuse, mirror, glass or subsurface")
    checker = None
    if sec.get("checker") is not None:
        cs = _Section(sec.get("checker"), path + ".checker", ("size", "albedo"))
        checker = (cs.num("size", lo=1e-6), _color(cs, "albedo", channels, 0.2))
    return Material(
        kind=kind,
        albedo=_color(sec, "albedo", channels, 0.8),
        checker=checker,
        reflectance=_color(sec, "reflectance", channels, 0.9),
        ior=sec.num("ior", 1.5, lo=1.0, hi=4.0),
        transmittance=_color(sec, "transmittance", channels, 0.95),
        mean_free_path=sec.num("mean_free_path", 0.01, lo=1e-5),
    )


_SHAPE_KEYS = {
    "rectangle": ("center", "normal", "u_axis", "size"),
    "box": ("center", "size", "rotation_deg"),
    "sphere": ("center", "radius"),
    "cylinder": ("center", "axis", "radius", "height"),
}


def _object(data, path, channels) -> SceneObject:
    if not isinstance(data, dict):
        raise ConfigError(f"{path} must be a mapping, got {data!r}")
    kind = data.get("shape")
    if kind not in _SHAPE_KEYS:
        raise ConfigError(f"{path}.shape={kind!r}; expected one of {sorted(_SHAPE_KEYS)}")
    sec = _Section(data, path, ("name", "shape", "material") + _SHAPE_KEYS[kind])
    name = str(sec.get("name", path))
    if kind == "rectangle":
        size = sec.vec("size", 2)
        shape = Rectangle(sec.vec("center", 3), sec.vec("normal", 3), sec.vec("u_axis", 3, [1, 0, 0]), (size[0], size[1]))
    elif kind == "box":
        shape = Box(sec.vec("center", 3), sec.vec("size", 3), rotation_from_euler_deg(sec.vec("rotation_deg", 3, [0, 0, 0])))
    elif kind == "sphere":
        shape = Sphere(sec.vec("center", 3), sec.num("radius", lo=1e-6))
    else:
        shape = Cylinder(sec.vec("center", 3), sec.vec("axis", 3, [0, 0, 1]), sec.num("radius", lo=1e-6), sec.num("height", lo=1e-6))
    return SceneObject(name, shape, _material(sec.get("material", {}), path + ".material", channels))


def _stations(sec: _Section, key: str, width: int) -> np.ndarray:
    v = sec.req(key)
    if isinstance(v, dict):
        g = _Section(v, f"{sec.path}.{key}", ("x", "y", "z"))
        axes = []
        for ax in "xyz":
            a = g.get(ax, [0.0, 0.0, 1])
            if not (isinstance(a, list) and len(a) == 3):
                raise ConfigError(f"{g.path}.{ax} must be [start, stop, count], got {a!r}")
            axes.append(np.linspace(float(a[0]), float(a[1]), int(a[2])))
        X, Y, Z = np.meshgrid(*axes, indexing="ij")
        return np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    a = np.asarray(v, np.float64)
    if a.ndim != 2 or a.shape[1] != width or a.shape[0] < 1:
        raise ConfigError(f"{sec.path}.{key} must be a list of [{width} numbers] per station, got shape {a.shape}")
    return a


def _transform(data, path) -> np.ndarray:
    sec = _Section(data or {}, path, ("translation", "rotation_deg"))
    T = np.eye(4)
    T[:3, :3] = rotation_from_euler_deg(sec.vec("rotation_deg", 3, [0, 0, 0]))
    T[:3, 3] = sec.vec("translation", 3, [0, 0, 0])
    return T


def _moving(sec: _Section, kind: str) -> MovingCamera:
    cam = _Section(sec.req("camera"), sec.path + ".camera", ("shape", "fov_deg", "distortion"))
    view = ViewModel.from_fov(cam.shape("shape"), cam.num("fov_deg", 40.0, lo=1, hi=170), np.eye(4), distortion=cam.get("distortion"))
    world_from_base = _transform(sec.get("world_from_base"), sec.path + ".world_from_base")
    tcp_from_cam = _transform(sec.get("tcp_from_cam"), sec.path + ".tcp_from_cam")
    stations = _stations(sec, "stations", 3 if kind == "gantry" else 6)
    axes = np.eye(3)
    if sec.get("axes") is not None:
        axes = np.asarray(sec.get("axes"), np.float64)
        if axes.shape != (3, 3):
            raise ConfigError(f"{sec.path}.axes must be a 3×3 matrix (columns = axis directions), got {axes.shape}")
    ws = _Section(sec.get("workspace", {"min": [-10] * 3, "max": [10] * 3}), sec.path + ".workspace", ("min", "max"))
    lo, hi = ws.vec("min", 3), ws.vec("max", 3)
    m = MovingCamera(kind, view, world_from_base, tcp_from_cam, stations, axes, lo, hi)
    for k, s in enumerate(stations):
        tcp = m.base_from_tcp(s)[:3, 3]
        if np.any(tcp < lo) or np.any(tcp > hi):
            raise ConfigError(f"{sec.path}.stations[{k}] puts the tool at {tcp.tolist()}, outside the workspace {lo.tolist()}..{hi.tolist()}")
    return m


def _mirror_array(sec: _Section) -> MirrorArray:
    camera = _view(_Section(sec.req("camera"), sec.path + ".camera", _VIEW_KEYS))
    rows = sec.num("rows", 4, lo=1, integer=True)
    cols = sec.num("cols", 4, lo=1, integer=True)
    dist = sec.num("plane_distance", lo=1e-3)
    target = sec.vec("target", 3)
    refl = sec.num("reflectance", 0.9, lo=0.0, hi=1.0)
    h, w = camera.shape
    ys = np.linspace(0, h, rows + 1)
    xs = np.linspace(0, w, cols + 1)
    centres = np.array([[(xs[c] + xs[c + 1]) / 2 - 0.5, (ys[r] + ys[r + 1]) / 2 - 0.5] for r in range(rows) for c in range(cols)])
    dirs, origin = camera.rays_in_world(centres)
    axis = camera.world_from_cam[:3, 2]
    t = dist / (dirs @ axis)
    points = origin + t[:, None] * dirs
    to_cam = origin - points
    to_cam /= np.linalg.norm(to_cam, axis=1, keepdims=True)
    to_target = target - points
    to_target /= np.linalg.norm(to_target, axis=1, keepdims=True)
    normals = to_cam + to_target
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return MirrorArray(camera, rows, cols, points, normals, refl)


_TOP_KEYS = (
    "name", "description", "channels", "effects", "light_power", "blur_px", "seed",
    "projector", "camera", "camera_array", "mirror_array", "gantry", "robot", "objects",
    "interreflection", "caustics", "sensor", "exposures_s",
)


def parse_scene(data: dict, *, source: str = "<dict>") -> Scene:
    """Validate a scene mapping (as read from YAML) into a :class:`Scene`."""
    top = _Section(data, "scene", _TOP_KEYS)
    channels = top.num("channels", 1, integer=True)
    if channels not in (1, 3):
        raise ConfigError(f"scene.channels={channels}; expected 1 or 3")
    effects = top.req("effects")
    if not isinstance(effects, list) or not effects:
        raise ConfigError(f"scene.effects must be a non-empty list of effect names, got {effects!r}")
    for e in effects:
        if e not in EFFECTS:
            hint = difflib.get_close_matches(str(e), EFFECTS, n=1)
            extra = f" (did you mean {hint[0]!r}?)" if hint else ""
            raise ConfigError(f"unknown effect {e!r} in scene.effects{extra}; known effects: {list(EFFECTS)}")
    effects = frozenset(effects)
    if "shadows" in effects and "direct" not in effects:
        raise ConfigError("effect 'shadows' needs 'direct' in scene.effects")

    psec = _Section(top.req("projector"), "scene.projector", _VIEW_KEYS + ("black_level",))
    projector = _view(psec)
    black = psec.num("black_level", 0.0, lo=0.0, hi=0.99)

    kinds = [k for k in ("camera", "camera_array", "mirror_array", "gantry", "robot") if k in data]
    if len(kinds) != 1:
        raise ConfigError(f"a scene needs exactly one of camera, camera_array, mirror_array, gantry, robot; got {kinds}")
    kind = kinds[0]
    cameras: tuple[ViewModel, ...] = ()
    mirror = moving = None
    if kind == "camera":
        cameras = (_view(_Section(top.req("camera"), "scene.camera", _VIEW_KEYS)),)
        rig_kind = "camera"
    elif kind == "camera_array":
        sec = _Section(top.req("camera_array"), "scene.camera_array", _VIEW_KEYS + ("rows", "cols", "spacing"))
        rows, cols = sec.num("rows", 2, lo=1, integer=True), sec.num("cols", 2, lo=1, integer=True)
        spacing = sec.num("spacing", 0.1, lo=0.0)
        centre, look, up = sec.vec("position", 3), sec.vec("look_at", 3), sec.vec("up", 3, [0, 0, 1])
        fwd = (look - centre) / np.linalg.norm(look - centre)
        right = np.cross(fwd, up)
        right /= np.linalg.norm(right)
        down = np.cross(fwd, right)
        base = {k: sec.get(k) for k in ("shape", "fov_deg", "distortion", "up") if sec.get(k) is not None}
        cams = []
        for r in range(rows):
            for c in range(cols):
                pos = centre + (c - (cols - 1) / 2) * spacing * right + (r - (rows - 1) / 2) * spacing * down
                cams.append(_view(_Section({**base, "position": pos.tolist(), "look_at": look.tolist()}, f"scene.camera_array[{r},{c}]", _VIEW_KEYS)))
        cameras = tuple(cams)
        rig_kind = "camera-array"
    elif kind == "mirror_array":
        mirror = _mirror_array(_Section(top.req("mirror_array"), "scene.mirror_array", ("camera", "rows", "cols", "plane_distance", "target", "reflectance")))
        rig_kind = "mirror-array"
    else:
        keys = ("camera", "world_from_base", "tcp_from_cam", "stations", "axes", "workspace")
        moving = _moving(_Section(top.req(kind), f"scene.{kind}", keys), kind)
        rig_kind = kind

    objs = top.req("objects")
    if not isinstance(objs, list) or not objs:
        raise ConfigError("scene.objects must be a non-empty list")
    objects = tuple(_object(o, f"scene.objects[{k}]", channels) for k, o in enumerate(objs))
    for o in objects:
        need = _MATERIAL_EFFECT.get(o.material.kind)
        if need and need not in effects:
            raise ConfigError(f"object {o.name!r} has material {o.material.kind!r}, which needs effect {need!r} in scene.effects")
    if "direct" not in effects and "subsurface" not in effects and "interreflection" not in effects and "caustics" not in effects:
        raise ConfigError("scene.effects has no light-carrying effect (direct, caustics, interreflection or subsurface)")

    inter = _Section(top.get("interreflection", {}), "scene.interreflection", ("patch_size", "bounces"))
    caus = _Section(top.get("caustics", {}), "scene.caustics", ("samples",))
    sensor = None
    if top.get("sensor") is not None:
        s = _Section(top.get("sensor"), "scene.sensor", ("gain_dn", "electrons_per_dn", "read_noise_dn", "dark_dn", "bit_depth", "bayer"))
        sensor = SensorModel(**s.data)
        if sensor.bayer and channels != 3:
            raise ConfigError("scene.sensor.bayer needs scene.channels: 3")
    exposures = top.get("exposures_s", [1.0])
    if not isinstance(exposures, list) or not exposures or any((not isinstance(t, (int, float))) or t <= 0 for t in exposures):
        raise ConfigError(f"scene.exposures_s must be a non-empty list of positive seconds, got {exposures!r}")
    return Scene(
        name=str(top.get("name", Path(source).stem)),
        description=str(top.get("description", "")),
        channels=channels,
        effects=effects,
        projector=projector,
        projector_black=black,
        rig_kind=rig_kind,
        cameras=cameras,
        mirror_array=mirror,
        moving=moving,
        objects=objects,
        light_power=top.num("light_power", 1.0, lo=0.0),
        blur_px=top.num("blur_px", 0.5, lo=0.05, hi=5.0),
        patch_size=inter.num("patch_size", 0.05, lo=1e-4),
        bounces=inter.num("bounces", 0, lo=0, integer=True),
        caustic_samples=caus.num("samples", 2, lo=1, hi=16, integer=True),
        sensor=sensor,
        exposures_s=tuple(float(t) for t in exposures),
        seed=top.num("seed", 0, lo=0, integer=True),
        source=source,
        raw=data,
    )
