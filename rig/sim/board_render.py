"""Synthetic calibration images with known truth: boards, mirrors, Gray codes, textures.

A small ray tracer for calibration tests and demos (the scene simulator elsewhere in
``rig.sim`` does not render textures). Every camera is an mrcal model
(``mrcal.cameramodel``: lens model, intrinsics, imager size); each pixel is
integrated over ``supersample × supersample`` sub-pixel rays (a box pixel), so edges
and corners sit where the geometry puts them.

- :func:`render_board`: the printed board (``calibration.boards.board_image``) placed at
  ``cam_from_board``, seen directly and/or through planar mirrors;
- :func:`render_projected`: the board lit by a projector (an inverse camera at
  ``proj_from_cam``) showing patterns, e.g. Gray codes, plus ambient light;
- :func:`render_planes`: textured planes (see :func:`noise_texture`) for structure from
  motion.

Frames: rays and surfaces are expressed in the camera frame (+z forward, +x right,
+y down); lengths in metres; image values are reflectance × illumination in [0, 1]
(float32, (H, W)). Pixel (0, 0) is the centre of the top-left pixel.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from reflectance6d.errors import ConfigError

__all__ = [
    "RenderSettings",
    "PlanarMirror",
    "TexturedPlane",
    "pixel_rays",
    "board_plane",
    "render_board",
    "render_projected",
    "render_planes",
    "noise_texture",
    "mirror_reflection",
    "random_board_poses",
]


@dataclass(frozen=True)
class RenderSettings:
    """supersample : sub-pixel rays per pixel along each axis
    background : value of rays that hit nothing
    noise_sigma : std of additive Gaussian noise on the [0, 1] image (0 = none)
    blur_sigma_px : Gaussian optical blur (pixels) applied before noise; 0 = none
    ambient : illumination without the projector (render_projected only)
    projector_gain : illumination of a full-on projector pixel (render_projected only)
    """

    supersample: int = 3
    background: float = 0.35
    noise_sigma: float = 0.0
    blur_sigma_px: float = 0.0
    ambient: float = 0.05
    projector_gain: float = 0.9


@dataclass(frozen=True, eq=False)
class PlanarMirror:
    """A front-surface rectangular mirror, in the camera frame (metres).

    center (3,), normal (3,) pointing towards the camera side, u_axis (3,) an in-plane
    direction, size (su, sv) along u and along normal × u.
    """

    center: np.ndarray
    normal: np.ndarray
    u_axis: np.ndarray
    size: tuple[float, float]

    def __post_init__(self):
        n = np.asarray(self.normal, np.float64)
        n = n / np.linalg.norm(n)
        u = np.asarray(self.u_axis, np.float64)
        u = u - (u @ n) * n
        if np.linalg.norm(u) < 1e-12:
            raise ConfigError(f"mirror u_axis {np.asarray(self.u_axis).tolist()} is parallel to its normal")
        object.__setattr__(self, "center", np.asarray(self.center, np.float64))
        object.__setattr__(self, "normal", n)
        object.__setattr__(self, "u_axis", u / np.linalg.norm(u))

    @property
    def d(self) -> float:
        """Plane offset: the plane is ``normal · X = d`` in the camera frame."""
        return float(self.normal @ self.center)


def mirror_reflection(normal: np.ndarray, d: float) -> np.ndarray:
    """(4, 4) reflection across the plane ``n·X = d``: ``[[I − 2nnᵀ, 2dn], [0, 1]]`` (det −1)."""
    n = np.asarray(normal, np.float64)
    n = n / np.linalg.norm(n)
    D = np.eye(4)
    D[:3, :3] -= 2.0 * np.outer(n, n)
    D[:3, 3] = 2.0 * d * n
    return D


@dataclass(frozen=True, eq=False)
class TexturedPlane:
    """A textured rectangle: the plane z = 0 of its own frame (``plane``).

    texture : (Ht, Wt) float reflectance in [0, 1]
    texel_m : size of one texel in metres
    origin_px : texture pixel coordinates (u, v) of the plane-frame origin
    back_value : None = two-sided; else the value seen from the back (−z side looking
        towards +z is the front: rays with direction·z > 0 hit the printed face)
    Texture pixel of plane point (x, y): ``(u, v) = (x, y) / texel_m + origin_px``;
    points outside the texture are not part of the plane.
    """

    texture: np.ndarray
    texel_m: float
    origin_px: tuple[float, float] = (0.0, 0.0)
    back_value: float | None = None

    def __post_init__(self):
        t = np.asarray(self.texture, np.float32)
        if t.ndim != 2:
            raise ConfigError(f"texture has shape {t.shape}, expected (Ht, Wt)")
        object.__setattr__(self, "texture", np.ascontiguousarray(t))


def board_plane(board) -> TexturedPlane:
    """The printed image of a ``calibration.boards.BoardSpec`` as a plane in the board frame.

    Black squares reflect 0.05, white 0.9; the back of the board is blank (0.3).
    """
    from calibration.boards import board_image

    img = board_image(board).astype(np.float32) / 255.0
    tex = 0.05 + 0.85 * img
    pps, m = board.image.px_per_square, board.image.margin_px
    o = pps + m - 0.5
    return TexturedPlane(tex, board.square_m / pps, (o, o), back_value=0.3)


def noise_texture(shape: tuple[int, int], *, rng: np.random.Generator, octaves: int = 5) -> np.ndarray:
    """(Ht, Wt) float32 multi-scale random texture in [0.05, 0.95] (rich in SIFT features)."""
    h, w = shape
    acc = np.zeros((h, w), np.float64)
    for k in range(octaves):
        step = 2 ** (k + 1)
        small = rng.standard_normal((max(2, h // step), max(2, w // step)))
        acc += cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC) * (0.7**k)
    acc = (acc - acc.mean()) / (acc.std() + 1e-12)
    return np.clip(0.5 + 0.18 * acc, 0.05, 0.95).astype(np.float32)


# -- rays ---------------------------------------------------------------------------


def _sample_grid(imagersize, ss: int) -> np.ndarray:
    w, h = (int(v) for v in imagersize)
    x = (np.arange(w * ss) + 0.5) / ss - 0.5
    y = (np.arange(h * ss) + 0.5) / ss - 0.5
    return np.stack(np.meshgrid(x, y), axis=-1)


_RAY_CACHE: dict = {}
_RAY_CACHE_MAX = 4


def pixel_rays(lensmodel: str, intrinsics: np.ndarray, imagersize, supersample: int = 1) -> np.ndarray:
    """(H·s, W·s, 3) unit ray directions in the camera frame through sub-pixel centres.

    Exact to ~1e-7 px: ``mrcal.unproject`` on a coarse grid, bicubic interpolation, then
    Newton steps on ``mrcal.project`` (unprojecting every sample directly is ~10× slower).
    The last few results are cached (read-only arrays).
    """
    intrinsics = np.asarray(intrinsics, np.float64)
    key = (lensmodel, intrinsics.tobytes(), tuple(int(v) for v in imagersize), int(supersample))
    hit = _RAY_CACHE.get(key)
    if hit is not None:
        return hit
    rays = _pixel_rays(lensmodel, intrinsics, imagersize, int(supersample))
    rays.setflags(write=False)
    if len(_RAY_CACHE) >= _RAY_CACHE_MAX:
        _RAY_CACHE.pop(next(iter(_RAY_CACHE)))
    _RAY_CACHE[key] = rays
    return rays


def _pixel_rays(lensmodel, intrinsics, imagersize, ss):
    import mrcal

    q = _sample_grid(imagersize, ss)
    hs, ws = q.shape[:2]
    step = 8
    # coarse samples at fine indices (k + 0.5)·step − 0.5, one extra ring outside, so that
    # cv2.resize by `step` lands exactly on the fine samples
    ky = np.arange(-1, -(-hs // step) + 1)
    kx = np.arange(-1, -(-ws // step) + 1)
    fine_y = (ky + 0.5) * step - 0.5
    fine_x = (kx + 0.5) * step - 0.5
    w, h = (int(v) for v in imagersize)
    to_px = lambda f: (f + 0.5) / ss - 0.5  # noqa: E731
    qc = np.stack(np.meshgrid(to_px(fine_x), to_px(fine_y)), axis=-1)
    vc = mrcal.unproject(np.ascontiguousarray(qc), lensmodel, intrinsics)
    xyc = vc[..., :2] / vc[..., 2:3]
    if not np.all(np.isfinite(xyc)):
        raise ConfigError(f"{lensmodel} cannot unproject pixels near the edge of the {w}x{h} imager; check the intrinsics")
    # finite-difference Jacobian d(q)/d(x, y) on the coarse grid
    eps = 1e-6
    v0 = np.concatenate([xyc, np.ones(xyc.shape[:2] + (1,))], axis=-1)
    p0 = mrcal.project(v0, lensmodel, intrinsics)
    J = np.empty(xyc.shape[:2] + (2, 2))
    for c in range(2):
        v1 = v0.copy()
        v1[..., c] += eps
        J[..., :, c] = (mrcal.project(v1, lensmodel, intrinsics) - p0) / eps
    inv = np.linalg.inv(J).reshape(J.shape[:2] + (4,))

    def up(a, interp):
        big = cv2.resize(np.ascontiguousarray(a), (a.shape[1] * step, a.shape[0] * step), interpolation=interp)
        return big[step : step + hs, step : step + ws]

    xy = up(xyc, cv2.INTER_CUBIC)
    Jinv = up(inv, cv2.INTER_LINEAR).reshape(hs, ws, 2, 2)
    v = np.concatenate([xy, np.ones((hs, ws, 1))], axis=-1)
    for _ in range(4):
        r = q - mrcal.project(v, lensmodel, intrinsics)
        if np.max(np.abs(r)) < 1e-7:
            break
        v[..., :2] += np.einsum("...ij,...j->...i", Jinv, r)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# -- tracing --------------------------------------------------------------------------


def _dot3(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise a · v for a (N, 3) or (3,) and a fixed v (3,) (fast, no BLAS on strided views)."""
    if a.ndim == 1:
        return np.float64(a @ v)
    return a[:, 0] * v[0] + a[:, 1] * v[1] + a[:, 2] * v[2]


def _hit_plane(o, d, cam_from_plane):
    """Ray parameter t (N,) and plane coordinates (N, 2) of rays o + t d, o (N, 3) or (3,), d (N, 3)."""
    R, t0 = cam_from_plane[:3, :3], cam_from_plane[:3, 3]
    n = R[:, 2]
    denom = _dot3(d, n)
    num = float(t0 @ n) - _dot3(o, n)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / denom
    t = np.where((np.abs(denom) > 1e-12) & (t > 1e-9), t, np.inf)
    tt = np.where(np.isfinite(t), t, 0.0)
    rel = o - t0
    xy = np.empty((d.shape[0], 2))
    for c in range(2):
        xy[:, c] = _dot3(rel, R[:, c]) + tt * _dot3(d, R[:, c])
    return t, xy


def _trace(o, d, planes, mirrors):
    """Nearest textured hit of rays (one mirror bounce allowed).

    Returns hit points in the camera frame (N, 3), texture value (N,) and validity (N,).
    """
    n = d.shape[0]
    o = np.asarray(o, np.float64)
    # mirrors first: a mirror closer than every plane reflects the ray
    t_mirror = np.full(n, np.inf)
    refl_n = np.zeros((n, 3))
    for m in mirrors:
        denom = _dot3(d, m.normal)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (float(m.center @ m.normal) - _dot3(o, m.normal)) / denom
        front = (denom < -1e-12) & (t > 1e-9)
        tt = np.where(front, t, 0.0)
        rel = o - m.center
        v_axis = np.cross(m.normal, m.u_axis)
        xu = _dot3(rel, m.u_axis) + tt * _dot3(d, m.u_axis)
        xv = _dot3(rel, v_axis) + tt * _dot3(d, v_axis)
        inside = front & (np.abs(xu) <= m.size[0] / 2) & (np.abs(xv) <= m.size[1] / 2)
        closer = inside & (t < t_mirror)
        t_mirror = np.where(closer, t, t_mirror)
        refl_n[closer] = m.normal
    value, point, valid, t_plane = _shade_planes(o, d, planes)
    bounce = np.isfinite(t_mirror) & (t_mirror < t_plane)
    if bounce.any():
        ob = np.broadcast_to(o, d.shape)[bounce] + t_mirror[bounce, None] * d[bounce]
        nb = refl_n[bounce]
        db = d[bounce] - 2.0 * np.sum(d[bounce] * nb, axis=1, keepdims=True) * nb
        v2, p2, ok2, _ = _shade_planes(ob, db, planes)
        value[bounce], point[bounce], valid[bounce] = v2, p2, ok2
    return point, value, valid


def _shade_planes(o, d, planes):
    n = d.shape[0]
    best_t = np.full(n, np.inf)
    value = np.zeros(n, np.float64)
    for cam_from_plane, plane in planes:
        t, xy = _hit_plane(o, d, cam_from_plane)
        uv = xy / plane.texel_m + np.asarray(plane.origin_px)
        ht, wt = plane.texture.shape
        inside = np.isfinite(t) & (uv[:, 0] >= -0.5) & (uv[:, 0] <= wt - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= ht - 0.5)
        closer = inside & (t < best_t)
        if not closer.any():
            continue
        val = _bilinear(plane.texture, uv[closer])
        if plane.back_value is not None:
            back = _dot3(d[closer], cam_from_plane[:3, 2]) < 0
            val[back] = plane.back_value
        value[closer] = val
        best_t = np.where(closer, t, best_t)
    valid = np.isfinite(best_t)
    tt = np.where(valid, best_t, 0.0)
    point = o + tt[:, None] * d
    return value, point, valid, best_t


def _bilinear(texture: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear texture lookup at (N, 2) pixel coordinates (cv2.remap, in rows of 4096)."""
    n = uv.shape[0]
    cols = 4096
    rows = -(-n // cols)
    pad = np.zeros((rows * cols, 2), np.float32)
    pad[:n] = uv
    pad = pad.reshape(rows, cols, 2)
    out = np.empty(rows * cols, np.float32)
    for r0 in range(0, rows, 8192):
        sl = slice(r0, min(rows, r0 + 8192))
        out[sl.start * cols : sl.stop * cols] = cv2.remap(
            texture, pad[sl, :, 0], pad[sl, :, 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        ).reshape(-1)
    return out[:n]


def _finish(samples: np.ndarray, imagersize, settings: RenderSettings, rng) -> np.ndarray:
    w, h = (int(v) for v in imagersize)
    ss = settings.supersample
    img = samples.reshape(h, ss, w, ss).mean(axis=(1, 3), dtype=np.float64)
    if settings.blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), settings.blur_sigma_px)
    if settings.noise_sigma > 0:
        if rng is None:
            raise ConfigError("noise_sigma > 0 needs an rng (numpy.random.Generator)")
        img = img + rng.normal(0.0, settings.noise_sigma, img.shape)
    return np.clip(img, 0.0, 1.0).astype(np.float32)


def _model_parts(model):
    lensmodel, intrinsics = model.intrinsics()
    return lensmodel, np.asarray(intrinsics, np.float64), tuple(int(v) for v in model.imagersize())


def render_board(
    board,
    model,
    cam_from_board: np.ndarray | None,
    *,
    mirrors: Sequence[PlanarMirror] = (),
    settings: RenderSettings = RenderSettings(),
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """(H, W) float32 image of ``board`` (a BoardSpec) seen by ``model`` (mrcal.cameramodel).

    cam_from_board : (4, 4) pose of the board in the camera frame (None = no board)
    mirrors : planar mirrors in the camera frame; rays that hit one first are reflected once
    """
    planes = [] if cam_from_board is None else [(np.asarray(cam_from_board, np.float64), board_plane(board))]
    return render_planes(planes, model, mirrors=mirrors, settings=settings, rng=rng)


def render_planes(
    planes: Sequence[tuple[np.ndarray, TexturedPlane]],
    model,
    *,
    mirrors: Sequence[PlanarMirror] = (),
    settings: RenderSettings = RenderSettings(),
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """(H, W) float32 image of textured planes, each given as ``(cam_from_plane, plane)``."""
    lensmodel, intr, size = _model_parts(model)
    rays = pixel_rays(lensmodel, intr, size, settings.supersample).reshape(-1, 3)
    _, value, valid = _trace(np.zeros(3), rays, list(planes), list(mirrors))
    samples = np.where(valid, value, settings.background)
    return _finish(samples, size, settings, rng)


def render_projected(
    board,
    model,
    cam_from_board: np.ndarray,
    projector_model,
    proj_from_cam: np.ndarray,
    patterns: Sequence[np.ndarray],
    *,
    settings: RenderSettings = RenderSettings(),
    rng: np.random.Generator | None = None,
) -> list[np.ndarray]:
    """Camera images (H, W) float32 of the board lit by a projector, one per pattern.

    projector_model : mrcal.cameramodel of the projector (an inverse camera)
    proj_from_cam : (4, 4) transform from the camera frame to the projector frame
    patterns : projector images (Hp, Wp) in [0, 1]; each projector pixel is a square
        of constant light (nearest-pixel lookup per sub-pixel sample)
    Image = reflectance × (ambient + projector_gain × pattern). The geometry is traced
    once and shared by all patterns.
    """
    import mrcal

    lensmodel, intr, size = _model_parts(model)
    rays = pixel_rays(lensmodel, intr, size, settings.supersample).reshape(-1, 3)
    point, value, valid = _trace(np.zeros(3), rays, [(np.asarray(cam_from_board, np.float64), board_plane(board))], [])
    T = np.asarray(proj_from_cam, np.float64)
    p_proj = point @ T[:3, :3].T + T[:3, 3]
    front = valid & (p_proj[:, 2] > 1e-6)
    plens, pintr, (wp, hp) = _model_parts(projector_model)
    qp = np.full((len(point), 2), -10.0)
    if front.any():
        qp[front] = mrcal.project(np.ascontiguousarray(p_proj[front]), plens, pintr)
    ix = np.rint(qp[:, 0]).astype(np.int64)
    iy = np.rint(qp[:, 1]).astype(np.int64)
    lit = front & (ix >= 0) & (ix < wp) & (iy >= 0) & (iy < hp)
    flat_index = np.where(lit, iy * wp + ix, wp * hp)  # unlit samples read an appended 0
    ambient_term = np.where(valid, value * settings.ambient, settings.background * settings.ambient).astype(np.float32)
    gain_term = np.where(valid, value * settings.projector_gain, 0.0).astype(np.float32)
    out = []
    for pat in patterns:
        p = np.asarray(pat, np.float32)
        if p.shape[:2] != (hp, wp):
            raise ConfigError(f"pattern has shape {p.shape}, projector is {(hp, wp)}")
        flat = np.append(p.reshape(-1), np.float32(0.0))
        samples = ambient_term + gain_term * flat[flat_index]
        out.append(_finish(samples, size, settings, rng))
    return out


def random_board_poses(
    board,
    model,
    n: int,
    *,
    rng: np.random.Generator,
    distance_m: tuple[float, float] = (0.4, 0.8),
    tilt_deg: float = 40.0,
    roll_deg: float = 20.0,
    min_visible: float = 0.6,
    max_tries: int = 10000,
) -> list[np.ndarray]:
    """``n`` random cam_from_board (4, 4) poses with the board in view of ``model``.

    The board centre lies on the ray of a uniformly drawn pixel, at a distance drawn from
    ``distance_m``, facing the camera, tilted up to ``tilt_deg`` about its x and y axes and
    rolled up to ``roll_deg``; a pose is kept when at least ``min_visible`` of the corners
    project inside the image.
    """
    import mrcal
    from scipy.spatial.transform import Rotation

    lens, intr, (w, h) = _model_parts(model)
    obj = board.object_points().reshape(-1, 3)
    center = 0.5 * (obj.min(axis=0) + obj.max(axis=0))
    out: list[np.ndarray] = []
    for _ in range(max_tries):
        if len(out) == n:
            break
        q = np.array([rng.uniform(0, w - 1), rng.uniform(0, h - 1)])
        v = mrcal.unproject(q, lens, intr, normalize=True)
        c = v * rng.uniform(*distance_m)
        ang = np.radians([rng.uniform(-tilt_deg, tilt_deg), rng.uniform(-tilt_deg, tilt_deg), rng.uniform(-roll_deg, roll_deg)])
        R = Rotation.from_rotvec(ang).as_matrix()
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = c - R @ center
        p = obj @ R.T + T[:3, 3]
        if np.any(p[:, 2] <= 0.05):
            continue
        qq = mrcal.project(p, lens, intr)
        inside = (qq[:, 0] >= 2) & (qq[:, 0] <= w - 3) & (qq[:, 1] >= 2) & (qq[:, 1] <= h - 3)
        if inside.mean() >= min_visible:
            out.append(T)
    if len(out) < n:
        raise ConfigError(f"found only {len(out)} of {n} board poses in view; widen distance_m or lower min_visible")
    return out
