"""Build simulated rigs from scenes, running only the effects a scene names.

    scene = load_scene("box", projector=(32, 32), camera=(32, 32))
    rig = build_rig(scene)                   # SimulatedRig: rig protocol + ground_truth()
    rig = build_rig(load_scene("gantry"), position=3)   # one station of a moving camera

A camera array gives one view per camera, a mirror array one view per mirror tile of
its single camera; moving cameras give one rig per station (or use
:class:`rig.sim.moving.MovingCameraRig` with a positioner).
"""

from __future__ import annotations

import time

import numpy as np

from reflectance6d.errors import ConfigError

from .cameras import ViewModel
from .effects import caustics as caustics_effect
from .effects import direct as direct_effect
from .effects import interreflection as interreflection_effect
from .effects import subsurface as subsurface_effect
from .operators import SumOperator
from .scene import Scene
from .simulated_rig import SimulatedRig
from .tracer import Tracer, ViewRays, trace_specular

__all__ = ["build_rig", "scene_views", "scene_operators", "n_positions"]


def n_positions(scene: Scene) -> int:
    """Number of camera positions: stations of a moving camera, else 1."""
    return scene.moving.stations.shape[0] if scene.moving is not None else 1


def _camera_view(scene: Scene, view: ViewModel) -> ViewRays:
    dirs, origin = view.rays_in_world()
    n = dirs.shape[0]
    h, w = view.shape

    def project(p):
        q, front = view.project_world(p)
        ok = front & (q[:, 0] >= -0.5) & (q[:, 0] < w - 0.5) & (q[:, 1] >= -0.5) & (q[:, 1] < h - 0.5)
        return q, ok

    return ViewRays(
        shape=view.shape, origins=np.broadcast_to(origin, (n, 3)), dirs=dirs,
        omega=view.pixel_solid_angle(), s_hat=np.pi * view.focal**2 * scene.light_power,
        throughput=np.ones((n, scene.channels)), prefix_len=np.zeros(n), eye=origin,
        project=project, visibility_target=lambda p, e=origin: np.broadcast_to(e, p.shape),
    )


def _mirror_views(scene: Scene) -> list[ViewRays]:
    ma = scene.mirror_array
    cam = ma.camera
    grid = cam.pixel_grid()
    omega_all = cam.pixel_solid_angle(grid)
    W = cam.shape[1]
    C = cam.center_in_world
    out = []
    for m, (ys, xs) in enumerate(ma.tile_slices()):
        P, n = ma.points[m], ma.normals[m]
        yy, xx = np.mgrid[ys, xs]
        pix = (yy * W + xx).ravel()
        dirs, _ = cam.rays_in_world(grid[pix])
        denom = dirs @ n
        if np.any(denom >= -1e-9):
            raise ConfigError(f"mirror {m} is seen edge-on or from behind; change mirror_array.target/plane_distance")
        t = ((P - C) @ n) / denom
        hit = C + t[:, None] * dirs
        refl = dirs - 2 * (dirs @ n)[:, None] * n
        eye = C - 2 * ((C - P) @ n) * n  # the virtual camera centre
        y0, x0 = ys.start, xs.start
        th, tw = ys.stop - ys.start, xs.stop - xs.start

        def project(p, P=P, n=n, y0=y0, x0=x0, th=th, tw=tw):
            p_ref = p - 2 * ((p - P) @ n)[:, None] * n  # reflect into the camera's side
            q, front = cam.project_world(p_ref)
            ql = q - [x0, y0]
            ok = front & (ql[:, 0] >= -0.5) & (ql[:, 0] < tw - 0.5) & (ql[:, 1] >= -0.5) & (ql[:, 1] < th - 0.5)
            ok &= ((p - P) @ n) > 0  # in front of the mirror
            return ql, ok

        def target(p, P=P, n=n, eye=eye):
            d = eye - p
            s = ((P - p) @ n) / (d @ n)
            return p + s[:, None] * d

        out.append(ViewRays(
            shape=(th, tw), origins=hit + 1e-6 * refl, dirs=refl, omega=omega_all[pix],
            s_hat=np.pi * cam.focal**2 * scene.light_power,
            throughput=np.full((pix.size, scene.channels), ma.reflectance), prefix_len=t, eye=eye,
            project=project, visibility_target=target, mirror_gain=ma.reflectance,
        ))
    return out


def scene_views(scene: Scene, position: int | None = None, *, view: ViewModel | None = None) -> list[ViewRays]:
    """The camera views of a scene (for a moving camera: at station ``position``, or at ``view``)."""
    if scene.moving is not None:
        if view is None:
            if position is None:
                raise ConfigError(f"scene {scene.name!r} has a moving camera: pass position=0..{n_positions(scene) - 1}")
            if not 0 <= position < n_positions(scene):
                raise ConfigError(f"position {position} outside 0..{n_positions(scene) - 1} for scene {scene.name!r}")
            view = scene.moving.view_at(scene.moving.stations[position])
        return [_camera_view(scene, view)]
    if position not in (None, 0):
        raise ConfigError(f"scene {scene.name!r} has a single position; got position={position}")
    if scene.mirror_array is not None:
        return _mirror_views(scene)
    return [_camera_view(scene, v) for v in scene.cameras]


def scene_operators(scene: Scene, views: list[ViewRays], *, timings: dict | None = None) -> list[SumOperator]:
    """Ground-truth operators (one per view), built from the named effects only."""
    tracer = Tracer(scene)
    timings = {} if timings is None else timings
    t0 = time.perf_counter()
    cam_hits = [trace_specular(tracer, v.origins, v.dirs, v.throughput, start_len=v.prefix_len) for v in views]
    timings["camera_rays"] = time.perf_counter() - t0
    terms: list[list] = [[] for _ in views]

    def add(name, ops):
        for t, op in zip(terms, ops):
            t.append(op)

    if scene.has("direct"):
        t0 = time.perf_counter()
        add("direct", [direct_effect.operator(tracer, v, h, shadows=scene.has("shadows")) for v, h in zip(views, cam_hits)])
        timings["direct"] = time.perf_counter() - t0
    if scene.has("caustics"):
        t0 = time.perf_counter()
        add("caustics", caustics_effect.operators(tracer, views, samples=scene.caustic_samples))
        timings["caustics"] = time.perf_counter() - t0
    if scene.has("interreflection"):
        t0 = time.perf_counter()
        add("interreflection", interreflection_effect.operators(tracer, views, cam_hits, patch_size=scene.patch_size, bounces=scene.bounces))
        timings["interreflection"] = time.perf_counter() - t0
    if scene.has("subsurface"):
        t0 = time.perf_counter()
        add("subsurface", subsurface_effect.operators(tracer, views, cam_hits))
        timings["subsurface"] = time.perf_counter() - t0
    n_proj = scene.projector.shape[0] * scene.projector.shape[1]
    return [SumOperator(t, (v.shape[0] * v.shape[1], n_proj), scene.channels) for t, v in zip(terms, views)]


def build_rig(scene: Scene, *, position: int | None = None, view: ViewModel | None = None, seed: int | None = None, ideal: bool = False) -> SimulatedRig:
    """A :class:`SimulatedRig` for the scene (at one position for a moving camera).

    ideal : ignore the scene's sensor and projector black level (exact ``T p`` output)
    seed : sensor-noise seed (default: the scene's seed + position)
    """
    views = scene_views(scene, position, view=view)
    timings: dict = {}
    ops = scene_operators(scene, views, timings=timings)
    rig = SimulatedRig(
        ops, [v.shape for v in views], scene.projector.shape, scene.channels,
        sensor=None if ideal else scene.sensor,
        exposures_s=scene.exposures_s,
        projector_black=0.0 if ideal else scene.projector_black,
        seed=(scene.seed + (position or 0)) if seed is None else seed,
        name=scene.name if position is None else f"{scene.name}[{position}]",
        effects=sorted(scene.effects),
    )
    rig.build_timings = timings
    return rig
