"""Relighting a captured 6D field: primal, dual, incident 4D light fields and lights.

In the dual domain every view (camera position) becomes a virtual projector. A light
is one 2D pattern ``c''_k`` (camera resolution, linear units) per view ``k``, and the
relit image from the projector's viewpoint is

    p'' = Σ_k Σ_l f_l(T_klᵀ c''_k)            (Hp, Wp, C)

with ``T_kl`` level ``l`` of view ``k`` and ``f_l`` its upsampling to projector
resolution (block totals / block area, then ``box`` or ``bicubic`` as in
:meth:`Transport.dual`). The sums over views and row blocks run in float64, the
per-level totals are summed over views before upsampling (``f_l`` is linear).

Functions (``field`` is a :class:`~reflectance6d.store.FieldStore`, a path, a
:class:`~reflectance6d.relight_tasks.MemorySource`, a Transport, a sequence of
Transports (keys ``0:0, 1:0, ...``) or a mapping key → Transport)::

    dual(field, lights)                    # lights: {key: image | weight} or (n_keys, Hc, Wc[, C])
    area_light(field, weights=None)        # uniform patterns weighted over views (soft shadows)
    point_light(field, key, aim=(x, y), radius_px=8)                       # a spot, aimed by pixel
    point_light(field, key, direction_in_world=d, half_angle_rad=0.1)      # ... or by direction
    matte(field, key, image)               # an image at camera resolution as one view's pattern
    primal(field, pattern)                 # c_k = T_k p for every view → {key: (Hc, Wc, C)}

Every function takes ``executor=`` (an Executor or a spec for
:func:`reflectance6d.executors.open_executor`; default serial) and ``progress=``. A spec
starts and stops its pool on every call; for many relights pass one open executor
(``with open_executor("processes") as ex: ...``). Relighting a field repeatedly is
fastest from memory: ``MemorySource.from_store(store)`` keeps float16 values as stored
(use a thread executor with it; the kernels release the GIL). In memory the dual
can gather over transposed copies of the matrices (``from_store(...,
transposed=True)`` or :meth:`MemorySource.build_transposed`; float16 levels are
packed at 8 bytes per entry, others take as much memory again), each worker owning a
range of projector blocks; from a store, without the copies, or for a light on few
camera rows, it scatters over camera row blocks (``dual(..., product=...)``).
Inputs are validated before any work: wrong shapes, unknown views, NaN or inf raise
ShapeError / StoreError naming the problem.
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from .errors import ConfigError, ShapeError, StoreError
from .executors import executor_workers, open_executor, run_tasks, shares_memory
from .relight_kernels import nonzero_blocks
from .relight_tasks import (MemorySource, StoreSource, as_source, column_lights, dual_columns_task, dual_task, grid_id,
                            light_name, plan_tasks, primal_task)
from .store_layout import ViewKey, parse_key
from .transport import as_pattern, check_finite_values

__all__ = [
    "dual",
    "primal",
    "area_light",
    "point_light",
    "matte",
    "normalise_lights",
    "spot_pattern",
    "cone_pattern",
    "MemorySource",
    "StoreSource",
]

_PRELOAD = ("reflectance6d.relight_preload",)


def _tasks_per_worker(source) -> int:
    """In memory every entry costs the same, so one nnz-balanced task per worker;
    from a store (decode times vary, workers may differ) two, for balance."""
    return 1 if isinstance(source, MemorySource) else 2



# ---------------------------------------------------------------------- light fields


def normalise_lights(source, lights, *, check_finite: bool = True) -> dict[ViewKey, np.ndarray]:
    """Validate a light field against the field's views.

    lights : mapping key → image (Hc, Wc[, C]) or scalar weight (a uniform pattern), or
        an array (n_keys, Hc, Wc[, C]) holding one pattern per view in ``keys()`` order
    check_finite : False leaves the NaN/inf check of the patterns to the caller (the
        dual checks them in the pass that prepares them for its product)
    returns key → (Hc·Wc, C) float64 (a scalar weight as a read-only broadcast)
    """
    keys = source.keys()
    if isinstance(lights, Mapping):
        items = [(parse_key(k), v) for k, v in lights.items()]
    else:
        arr = np.asarray(lights)
        if arr.ndim not in (3, 4):
            raise ShapeError(
                f"light field array has shape {arr.shape}; expected (n_keys={len(keys)}, Hc, Wc[, C]) "
                "or a mapping key → pattern"
            )
        if arr.shape[0] != len(keys):
            raise ShapeError(f"light field has {arr.shape[0]} patterns, the field has {len(keys)} views")
        items = list(zip(keys, arr))
    if not items:
        raise ShapeError("the light field is empty: give at least one view's pattern")
    known = set(keys)
    out: dict[ViewKey, np.ndarray] = {}
    c = source.channels
    for key, value in items:
        if key not in known:
            raise StoreError(f"light given for view {key}, which the field does not have (views: {', '.join(map(str, keys))})")
        if key in out:
            raise ConfigError(f"light given twice for view {key}")
        v = source.view(key)
        if np.ndim(value) == 0:
            w = float(value)
            if not math.isfinite(w):
                raise ShapeError(f"weight {value!r} of view {key} is not finite")
            # one value seen n_camera times (a read-only broadcast: nothing to allocate or fill)
            out[key] = np.broadcast_to(np.float64(w), (v.n_camera, c))
            continue
        p = as_pattern(value, v.camera_shape, name=light_name(key), check_finite=check_finite)
        if p.shape[2] not in (1, c):
            raise ShapeError(f"{light_name(key)} has {p.shape[2]} channels, the field has {c}")
        p = p.reshape(v.n_camera, p.shape[2])
        out[key] = np.ascontiguousarray(np.repeat(p, c, axis=1) if p.shape[1] == 1 and c > 1 else p)
    return out


def dual(
    field,
    lights,
    *,
    upsample: str = "bicubic",
    executor=None,
    progress: bool = False,
    product: str = "auto",
) -> np.ndarray:
    """The dual image ``p'' = Σ_k Σ_l f_l(T_klᵀ c''_k)`` → (Hp, Wp, C) float64.

    lights : see :func:`normalise_lights`
    upsample : "bicubic" (as in the seed) or "box" (exact block energy)
    product : how ``Tᵀ c''`` is computed: "rows" (scatter over camera row blocks; the
        only way from a store), "columns" (gather over projector-block ranges of the
        transposed matrices; in memory, ≤ 4 channels; builds the transposed copies
        if needed: ~9.5 B per entry for float16 levels, as much memory again for
        others) or "auto" (columns when the field is in
        memory with its transposed copies built — ``MemorySource.from_store(...,
        transposed=True)`` — and the light covers at least half of the entries,
        else rows). Results agree to float64 rounding, except that packed float16
        levels (columns) form their products in float32: relative error ≤ 10⁻⁵ of
        Σ|T||c''| per block, far below the float16 values' own 5·10⁻⁴.
    """
    if upsample not in ("bicubic", "box"):
        raise ConfigError(f"upsample={upsample!r} is not 'bicubic' or 'box'")
    if product not in ("auto", "rows", "columns"):
        raise ConfigError(f"product={product!r} is not 'auto', 'rows' or 'columns'")
    source = as_source(field)
    # NaN/inf: checked below, by rows here, by columns in the pass preparing the lights
    y = normalise_lights(source, lights, check_finite=False)
    active = _active_row_blocks(source, y)
    grids: dict = {}  # grid_id → BlockGrid, filled by the product
    hp, wp = source.projector_shape
    out = np.zeros((hp, wp, source.channels))
    if product == "columns" and (not isinstance(source, MemorySource) or source.channels > 4):
        raise ConfigError("product='columns' needs an in-memory field (MemorySource) with at most 4 channels")
    if product == "columns" or (product == "auto" and _use_columns(source, y, active)):
        totals = _dual_by_columns(source, y, executor, progress, grids, out.reshape(-1, source.channels))
    else:
        for key, yk in y.items():
            check_finite_values(yk, light_name(key))
        totals = _dual_by_rows(source, y, active, executor, progress, grids)
    for gid, t in totals.items():
        g = grids[gid]
        if g.is_pixels:
            out += t.reshape(out.shape)
        else:
            out += g.expand(t / g.block_areas()[:, None], mode=upsample)
    return out


def _active_row_blocks(source, y) -> dict[ViewKey, np.ndarray]:
    """key → (n_row_blocks,) bool: the camera row blocks where the light is not zero."""
    rb = source.row_block
    active = {}
    for key, yk in y.items():
        v = source.view(key)
        active[key] = nonzero_blocks(yk, v.camera_shape[1] * rb * yk.shape[1])  # ceil(Hc / rb) blocks
    return active


def _use_columns(source, y, active) -> bool:
    """The transposed (gathering) dual for in-memory fields whose transposed copies are
    built (never doubling memory unasked) and whose light covers at least half of the
    entries; a light on a few camera rows (a spot, a small matte) is cheaper by rows,
    which skips the unlit row blocks."""
    if not isinstance(source, MemorySource) or source.channels > 4:
        return False
    if not all(source.has_transposed(key, li) for key in y for li in range(len(source.view(key).levels))):
        return False
    lit = total = 0
    for key in y:
        for lv in source.view(key).levels:
            counts = np.diff(lv.block_ptr)
            total += int(counts.sum())
            lit += int(counts[active[key]].sum())
    return total > 0 and 2 * lit >= total


def _dual_by_columns(source, y, executor, progress, grids, out_pixels) -> dict[str, np.ndarray]:
    """Block totals per coarse grid; the pixel grid's ranges go straight into
    ``out_pixels`` ((Hp·Wp, C), the tasks' ranges are disjoint). On an executor that
    shares memory the tasks add into these arrays themselves."""
    keys = sorted(y)
    for key in keys:
        for lv in source.view(key).levels:
            grids[grid_id(lv.grid)] = lv.grid
    totals = {gid: np.zeros((g.n_blocks, source.channels)) for gid, g in grids.items() if not g.is_pixels}
    with open_executor(executor, preload=_PRELOAD) as ex:
        lights = column_lights(source, {key: y[key] for key in keys}, executor=ex)
        tasks = source.column_plan(keys, executor_workers(ex))
        in_place = shares_memory(ex)

        def into(gid, j0, j1):
            return (out_pixels if grids[gid].is_pixels else totals[gid])[j0:j1] if in_place else None

        results = run_tasks(ex, dual_columns_task,
                            [(source, gid, j0, j1, pairs, lights, into(gid, j0, j1)) for gid, j0, j1, pairs in tasks],
                            label="relight dual", progress=progress)
    source.recycle_lights(lights)  # every task is done (after an error they are simply dropped)
    for gid, j0, part in results:
        if part is not None:
            (out_pixels if grids[gid].is_pixels else totals[gid])[j0 : j0 + part.shape[0]] += part
    return totals


def _dual_by_rows(source, y, active, executor, progress, grids) -> dict[str, np.ndarray]:
    with open_executor(executor, preload=_PRELOAD) as ex:
        tasks = plan_tasks(source, sorted(y), executor_workers(ex) * _tasks_per_worker(source), active_rows=active)
        args = []
        for t in tasks:
            items = []
            for key, level, r0, r1 in t:
                g = source.view(key).levels[level].grid
                gid = grid_id(g)
                grids[gid] = g
                items.append((key, level, r0, r1, gid, g.n_blocks, y[key][r0:r1]))
            args.append((source, items))
        results = run_tasks(ex, dual_task, args, label="relight dual", progress=progress)
    totals: dict[str, np.ndarray] = {}
    for r in results:
        for gid, t in r.items():
            if gid in totals:
                totals[gid] += t
            else:
                totals[gid] = t
    return totals


def primal(field, pattern, *, keys=None, executor=None, progress: bool = False) -> dict[ViewKey, np.ndarray]:
    """Camera images ``c_k = T_k p`` of every (selected) view → {key: (Hc, Wc, C) float64}.

    pattern : projector image (Hp, Wp[, C]) in linear units (1 = full intensity)

    Sums are float64. In memory, levels whose rows were packed
    (``MemorySource.from_store(..., packed_rows=True)``) form their products in float32
    (relative error ≤ 10⁻⁵ of Σ|T||p|, far below float16's own 5·10⁻⁴), ~2× faster.
    """
    source = as_source(field)
    p = as_pattern(pattern, source.projector_shape, name="projector pattern")
    c = source.channels
    if p.shape[2] not in (1, c):
        raise ShapeError(f"projector pattern has {p.shape[2]} channels, the field has {c}")
    if p.shape[2] == 1 and c > 1:
        p = np.repeat(p, c, axis=2)
    ks = source.keys() if keys is None else [parse_key(k) for k in keys]
    views = {k: source.view(k) for k in ks}
    with open_executor(executor, preload=_PRELOAD) as ex:
        tasks = plan_tasks(source, ks, executor_workers(ex) * _tasks_per_worker(source))
        results = run_tasks(ex, primal_task, [(source, t, p) for t in tasks], label="relight primal", progress=progress)
    out: dict[ViewKey, np.ndarray] = {}
    for r in results:
        for key, r0, r1, vals in r:
            acc = out.get(key)
            if acc is None and (r0, r1) == (0, views[key].n_camera) and vals.flags.writeable:
                out[key] = vals  # a task's own array for all the view's rows: it becomes the sum
                continue
            if acc is None:
                acc = out[key] = np.zeros((views[key].n_camera, c))
            acc[r0:r1] += vals
    return {k: out.get(k, np.zeros((views[k].n_camera, c))).reshape(views[k].camera_shape + (c,)) for k in ks}


# ---------------------------------------------------------------------- lights


def area_light(field, weights: Mapping | None = None, *, upsample: str = "bicubic", executor=None,
               progress: bool = False) -> np.ndarray:
    """An area light over views: every covered view lit by a uniform pattern of its
    weight (default: all views, weight 1). Its dual image shows soft shadows."""
    source = as_source(field)
    lights = {k: 1.0 for k in source.keys()} if weights is None else dict(weights)
    return dual(source, lights, upsample=upsample, executor=executor, progress=progress)


def spot_pattern(camera_shape, aim, radius_px: float, *, edge_px: float = 1.0) -> np.ndarray:
    """(Hc, Wc) a disk of ``radius_px`` around camera pixel ``aim = (x, y)``, 1 inside,
    falling smoothly to 0 over ``edge_px`` (pixel centres at integer coordinates)."""
    hc, wc = camera_shape
    x0, y0 = (float(v) for v in aim)
    if not (math.isfinite(x0) and math.isfinite(y0)):
        raise ShapeError(f"aim {aim!r} is not finite")
    if not radius_px > 0:
        raise ConfigError(f"radius_px={radius_px} must be positive")
    yy, xx = np.mgrid[0:hc, 0:wc]
    r = np.hypot(xx - x0, yy - y0)
    return _smooth_edge(r, float(radius_px), float(edge_px))


def cone_pattern(camera: dict, camera_shape, direction_in_world, half_angle_rad: float, *,
                 edge_rad: float | None = None) -> np.ndarray:
    """(Hc, Wc) the camera pixels whose rays lie within ``half_angle_rad`` of a direction.

    camera : the view's calibration record (``lensmodel``, ``intrinsics``,
        ``cam_from_world``); rays come from ``mrcal.unproject``
    direction_in_world : (3,) the light's central direction, world frame
    """
    import mrcal

    if not half_angle_rad > 0:
        raise ConfigError(f"half_angle_rad={half_angle_rad} must be positive")
    d = np.asarray(direction_in_world, np.float64)
    if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) < 1e-12:
        raise ShapeError(f"direction_in_world={direction_in_world!r} must be a finite non-zero 3-vector")
    try:
        lens = camera["lensmodel"]
        intr = np.asarray(camera["intrinsics"], np.float64)
        cam_from_world = np.asarray(camera["cam_from_world"], np.float64)
    except (KeyError, TypeError) as exc:
        raise ConfigError(f"camera calibration lacks {exc}; needs lensmodel, intrinsics, cam_from_world") from exc
    hc, wc = camera_shape
    yy, xx = np.mgrid[0:hc, 0:wc]
    q = np.stack([xx.ravel(), yy.ravel()], axis=1).astype(np.float64)
    rays = mrcal.unproject(q, lens, intr, normalize=True)
    d_cam = cam_from_world[:3, :3] @ (d / np.linalg.norm(d))
    ang = np.arccos(np.clip(rays @ d_cam, -1.0, 1.0)).reshape(hc, wc)
    edge = half_angle_rad * 0.05 if edge_rad is None else edge_rad
    return _smooth_edge(ang, float(half_angle_rad), float(edge))


def point_light(
    field,
    key,
    *,
    aim=None,
    radius_px: float | None = None,
    direction_in_world=None,
    half_angle_rad: float | None = None,
    intensity: float = 1.0,
    calibration: dict | None = None,
    upsample: str = "bicubic",
    executor=None,
    progress: bool = False,
) -> np.ndarray:
    """A point light at one view's position with directional control.

    Aim it by camera pixel (``aim=(x, y)``, ``radius_px``) or by a world direction and a
    cone (``direction_in_world``, ``half_angle_rad``; needs the view's camera
    calibration, read from the store or given as ``calibration``). Neither: the
    light shines in every direction the view saw (a uniform pattern).
    """
    source = as_source(field)
    key = parse_key(key)
    v = source.view(key)
    if aim is not None and direction_in_world is not None:
        raise ConfigError("give either aim (pixel) or direction_in_world, not both")
    if aim is not None:
        pattern = spot_pattern(v.camera_shape, aim, 8.0 if radius_px is None else radius_px)
    elif direction_in_world is not None:
        if half_angle_rad is None:
            raise ConfigError("direction_in_world needs half_angle_rad (the cone's half angle, radians)")
        cam = calibration
        if cam is None:
            if not isinstance(source, StoreSource):
                raise ConfigError("a directional light on an in-memory field needs calibration= (the view's camera model)")
            cams = source.store.calibration(key.position).get("cameras")
            if not cams or key.view >= len(cams):
                raise StoreError(f"position {key.position} has no camera calibration for view {key.view}; aim by pixel instead")
            cam = cams[key.view]
        pattern = cone_pattern(cam, v.camera_shape, direction_in_world, half_angle_rad)
    else:
        pattern = np.ones(v.camera_shape)
    if not math.isfinite(intensity):
        raise ShapeError(f"intensity {intensity!r} is not finite")
    return dual(source, {key: pattern * float(intensity)}, upsample=upsample, executor=executor, progress=progress)


def matte(field, key, image, *, upsample: str = "bicubic", executor=None, progress: bool = False) -> np.ndarray:
    """An image at the view's camera resolution (Hc, Wc[, C]) applied as its pattern."""
    source = as_source(field)
    return dual(source, {parse_key(key): image}, upsample=upsample, executor=executor, progress=progress)


def _smooth_edge(distance: np.ndarray, radius: float, edge: float) -> np.ndarray:
    """1 for distance ≤ radius − edge/2, 0 beyond radius + edge/2, smoothstep between."""
    if edge <= 0:
        return (distance <= radius).astype(np.float64)
    t = np.clip((radius + edge / 2 - distance) / edge, 0.0, 1.0)
    return t * t * (3 - 2 * t)
