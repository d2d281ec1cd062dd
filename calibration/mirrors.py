"""Planar mirror arrays: mirror planes and virtual cameras from board views.

Each image shows the board directly (pixel rectangle ``direct``) and through planar
mirrors (one rectangle per mirror). In the camera frame, mirror ``m`` is the plane
``n·X = d`` with ``n`` pointing to the camera side (so ``d < 0``); it reflects points by
``D = [[I − 2nnᵀ, 2dn], [0, 1]]`` (det −1). A board corner ``X`` (board frame) of image
``i`` is seen directly at ``π(T_i X)`` and in mirror ``m`` at ``π(D_m T_i X)``, with
``T_i`` = cam_from_board and ``π`` the real camera's projection.

Start: board poses from the direct views (PnP on mrcal-unprojected rays); each mirror
view, detected in the flipped image (ArUco markers are mirror-reversed) and flipped
back, gives the proper pose ``V = F·D_m·T_i`` by PnP on flipped rays
(``F = diag(−1, 1, 1)``), so ``D_m = F·V·T_i⁻¹`` in closed form. Then a joint
least-squares refinement over all board poses and mirror planes minimises the
reprojection error of every corner through the real camera model.

A virtual camera (the camera reflected in mirror ``m``) is exported as a proper camera
that images the horizontally flipped picture: intrinsics
:func:`calibration.models.flip_model_horizontally`, pose ``F·D_m·cam_from_world``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reflectance6d.errors import CalibrationError

from .models import flip_model_horizontally, invert, make_model, matrix_from_rt, rt_from_matrix

__all__ = ["MirrorPlane", "MirrorCalibration", "reflection", "pose_from_rays", "calibrate_mirrors", "virtual_camera"]

F = np.diag([-1.0, 1.0, 1.0, 1.0])


def reflection(normal: np.ndarray, d: float) -> np.ndarray:
    """(4, 4) reflection across ``n·X = d``."""
    n = np.asarray(normal, np.float64)
    n = n / np.linalg.norm(n)
    D = np.eye(4)
    D[:3, :3] -= 2.0 * np.outer(n, n)
    D[:3, 3] = 2.0 * d * n
    return D


@dataclass(frozen=True)
class MirrorPlane:
    """normal (3,) unit, towards the camera; d metres; in the frame named by the caller."""

    normal: np.ndarray
    d: float

    def reflection(self) -> np.ndarray:
        return reflection(self.normal, self.d)

    def transformed(self, b_from_a: np.ndarray) -> "MirrorPlane":
        """The plane expressed in frame b, given b_from_a."""
        R, t = b_from_a[:3, :3], b_from_a[:3, 3]
        n = R @ self.normal
        return MirrorPlane(n, float(self.d + n @ t))


def pose_from_rays(obj: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """cam_from_object (4, 4) from object points (N, 3) and camera rays (N, 3) (PnP)."""
    import cv2

    xy = rays[:, :2] / rays[:, 2:3]
    ok, rvec, tvec = cv2.solvePnP(obj.astype(np.float64), xy.astype(np.float64), np.eye(3), None, flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        raise CalibrationError("PnP failed for a board view")
    rvec, tvec = cv2.solvePnPRefineLM(obj.astype(np.float64), xy.astype(np.float64), np.eye(3), None, rvec, tvec)
    return matrix_from_rt(np.concatenate([rvec.ravel(), tvec.ravel()]))


@dataclass
class MirrorCalibration:
    """planes : mirror name → plane in the camera frame
    cam_from_board : image name → (4, 4) board pose
    residuals : group ('direct' or mirror name) → (N, 2) pixels (inliers)
    views : mirror name → images used; outliers : corners dropped
    """

    planes: dict[str, MirrorPlane]
    cam_from_board: dict[str, np.ndarray]
    residuals: dict[str, np.ndarray]
    views: dict[str, int]
    outliers: int = 0

    @property
    def rms_px(self) -> float:
        r = np.concatenate([v for v in self.residuals.values() if len(v)])
        return float(np.sqrt(np.mean(np.sum(r**2, -1) / 2)))


def _rays(model, q):
    import mrcal

    lens, intr = model.intrinsics()
    return mrcal.unproject(np.ascontiguousarray(q, dtype=np.float64), lens, intr, normalize=True)


def _plane_from_reflection(D: np.ndarray) -> tuple[np.ndarray, float]:
    M = 0.5 * (np.eye(3) - 0.5 * (D[:3, :3] + D[:3, :3].T))  # ≈ n nᵀ
    w, V = np.linalg.eigh(M)
    n = V[:, -1]
    d = 0.5 * float(n @ D[:3, 3])
    if d > 0:
        n, d = -n, -d
    return n, d


def _tangent_basis(n):
    a = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(n, a)
    u /= np.linalg.norm(u)
    return u, np.cross(n, u)


def calibrate_mirrors(
    model,
    object_points: np.ndarray,
    direct: dict[str, np.ndarray],
    mirrored: dict[str, dict[str, np.ndarray]],
    *,
    min_corners: int = 8,
    min_views: int = 2,
    outlier_px: float = 1.0,
) -> MirrorCalibration:
    """Mirror planes in the camera frame.

    model : the real camera (mrcal.cameramodel; intrinsics held fixed)
    object_points : (H, W, 3) board corners in the board frame
    direct : image name → (H, W, 3) observation grid of the direct view
    mirrored : mirror name → {image name → (H, W, 3) grid in original pixel coordinates}
    outlier_px : corners whose residual after a robust first solve exceeds this are
        dropped (corners cut by a mirror's edge are detected off their true place)
    """
    import mrcal
    from scipy.optimize import least_squares

    obj = np.asarray(object_points, np.float64).reshape(-1, 3)
    lens, intr = model.intrinsics()
    images = sorted(n for n, o in direct.items() if np.sum(o[..., 2] > 0) >= min_corners)
    if not images:
        raise CalibrationError(f"no image shows the board directly with >= {min_corners} corners; the direct view fixes each board pose")
    T0 = {}
    for n in images:
        o = direct[n].reshape(-1, 3)
        ok = o[:, 2] > 0
        T0[n] = pose_from_rays(obj[ok], _rays(model, o[ok, :2]))
    mirrors = sorted(mirrored)
    planes0, views = {}, {}
    for m in mirrors:
        ns, ds = [], []
        for n in images:
            o = mirrored[m].get(n)
            if o is None:
                continue
            o = o.reshape(-1, 3)
            ok = o[:, 2] > 0
            if ok.sum() < min_corners:
                continue
            r = _rays(model, o[ok, :2]) * [-1.0, 1.0, 1.0]
            V = pose_from_rays(obj[ok], r)
            nn, dd = _plane_from_reflection(F @ V @ invert(T0[n]))
            ns.append(nn)
            ds.append(dd)
        views[m] = len(ns)
        if len(ns) < min_views:
            raise CalibrationError(f"mirror {m!r} shows the board (>= {min_corners} corners) in {len(ns)} images that also show it directly; "
                                   f"need at least {min_views}")
        nm = np.mean(ns, axis=0)
        planes0[m] = (nm / np.linalg.norm(nm), float(np.mean(ds)))
    # joint refinement: per image rt (6), per mirror 2 tangent angles + d
    bases = {m: _tangent_basis(planes0[m][0]) for m in mirrors}
    blocks = []  # (kind, image index, mirror index or -1, observed (K, 2), obj (K, 3))
    for i, n in enumerate(images):
        o = direct[n].reshape(-1, 3)
        ok = o[:, 2] > 0
        blocks.append((i, -1, o[ok, :2], obj[ok]))
        for j, m in enumerate(mirrors):
            g = mirrored[m].get(n)
            if g is None:
                continue
            g = g.reshape(-1, 3)
            ok = g[:, 2] > 0
            if ok.sum() >= min_corners:
                blocks.append((i, j, g[ok, :2], obj[ok]))
    ni, nm = len(images), len(mirrors)
    x0 = np.concatenate([np.concatenate([rt_from_matrix(T0[n]) for n in images]), np.tile([0.0, 0.0, 0.0], nm)])
    for j, m in enumerate(mirrors):
        x0[6 * ni + 3 * j + 2] = planes0[m][1]

    def unpack(x):
        Ts = matrix_from_rt(x[: 6 * ni].reshape(ni, 6))
        Ds, planes = [], []
        for j, m in enumerate(mirrors):
            a, b, d = x[6 * ni + 3 * j : 6 * ni + 3 * j + 3]
            u, v = bases[m]
            nvec = planes0[m][0] + a * u + b * v
            nvec /= np.linalg.norm(nvec)
            planes.append(MirrorPlane(nvec, float(d)))
            Ds.append(reflection(nvec, d))
        return Ts, Ds, planes

    def residuals(x, blocks):
        Ts, Ds, _ = unpack(x)
        out = []
        for i, j, q, X in blocks:
            M = Ts[i] if j < 0 else Ds[j] @ Ts[i]
            p = X @ M[:3, :3].T + M[:3, 3]
            out.append((mrcal.project(p, lens, intr) - q).ravel())
        return np.concatenate(out)

    def solve(x, blocks):
        f = lambda x: residuals(x, blocks)  # noqa: E731
        return least_squares(f, x, method="lm", x_scale="jac", xtol=1e-12, ftol=1e-12).x

    def prune(x, blocks, limit):
        r = residuals(x, blocks)
        kept, row, n_out = [], 0, 0
        for i, j, q, X in blocks:
            e = np.linalg.norm(r[row : row + 2 * len(q)].reshape(-1, 2), axis=1)
            row += 2 * len(q)
            ok = e <= limit
            n_out += int((~ok).sum())
            if ok.sum() >= 4:
                kept.append((i, j, q[ok], X[ok]))
        return kept, n_out

    # corners cut by a mirror's edge are detected off their true place: a robust solve
    # (soft L1), drop everything beyond outlier_px, then plain least squares
    x = least_squares(lambda x: residuals(x, blocks), x0, method="trf", loss="soft_l1", f_scale=outlier_px / 3, max_nfev=200).x
    blocks, n_out = prune(x, blocks, outlier_px)
    x = solve(x, blocks)
    Ts, _, planes = unpack(x)
    r = residuals(x, blocks)
    groups: dict[str, list] = {"direct": []}
    groups.update({m: [] for m in mirrors})
    row = 0
    for i, j, q, _ in blocks:
        k = 2 * len(q)
        groups["direct" if j < 0 else mirrors[j]].append(r[row : row + k].reshape(-1, 2))
        row += k
    res = {g: (np.concatenate(v) if v else np.zeros((0, 2))) for g, v in groups.items()}
    return MirrorCalibration(dict(zip(mirrors, planes)), dict(zip(images, Ts)), res, views, n_out)


def virtual_camera(model, plane: MirrorPlane, cam_from_world: np.ndarray | None = None):
    """The proper virtual camera of ``model`` in ``plane`` (camera frame) as an mrcal model.

    It images the horizontally flipped picture (x → W − 1 − x) of what the real camera
    sees in the mirror.
    """
    lens, intr = model.intrinsics()
    size = model.imagersize()
    C = np.eye(4) if cam_from_world is None else np.asarray(cam_from_world, np.float64)
    return make_model(lens, flip_model_horizontally(lens, intr, size), size, F @ plane.reflection() @ C)
