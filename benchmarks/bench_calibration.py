"""Calibration benchmark: accuracy against simulated truth, spread over seeds, and run times.

    .venv/bin/python benchmarks/bench_calibration.py [--quick]

Prints (measured here, nothing typed in):

1. mrcal camera array (3 cameras, LENSMODEL_OPENCV8, 20×14-corner board, 50 poses) at
   0.3 px Gaussian corner noise: focal, extrinsic rotation and translation errors per seed;
2. ChArUco corner detection error on rendered images (the test renderer's settings);
3. projector (Gray codes rendered on the board, 400×300 projector, 10 poses): projector and
   camera focal errors and proj_from_cam errors per pose set;
4. mirror planes (two mirrors, 6 images): normal angle and offset errors;
5. hand-eye from 15 rendered stations: every OpenCV method alone and after the joint
   refinement;
6. gantry axis model from 10 stations;
7. COLMAP SfM with fixed intrinsics on 4 and 8 views: time, registration, agreement.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import mrcal
import numpy as np
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from calibration.array import calibrate_array  # noqa: E402
from calibration.boards import BoardSpec  # noqa: E402
from calibration.colmap_poses import align_to_reference, run_sfm  # noqa: E402
from calibration.detect import DetectSettings, detect_corners  # noqa: E402
from calibration.gantry import calibrate_gantry  # noqa: E402
from calibration.graycode import decode_graycode, graycode_patterns  # noqa: E402
from calibration.handeye import METHODS, calibrate_handeye  # noqa: E402
from calibration.intrinsics import IntrinsicsSettings  # noqa: E402
from calibration.mirrors import calibrate_mirrors  # noqa: E402
from calibration.models import cam_from_world_of, invert, make_model, matrix_from_rt, rotation_angle_deg  # noqa: E402
from calibration.projector import PoseDecode, calibrate_projector_refined  # noqa: E402
from rig.sim.board_render import (  # noqa: E402
    PlanarMirror, RenderSettings, TexturedPlane, noise_texture, random_board_poses, render_board, render_planes, render_projected,
)

RENDER = RenderSettings(supersample=2, noise_sigma=0.004)
BOARD = BoardSpec(squares_x=10, squares_y=8, square_m=0.025, marker_m=0.018)


def camera(fx=450.0, fy=451.0, cx=257.3, cy=190.6, dist=(-0.08, 0.03, 0.0006, -0.0004), T=None, size=(512, 384)):
    d = np.zeros(8)
    d[: len(dist)] = dist
    return make_model("LENSMODEL_OPENCV8", np.r_[[fx, fy, cx, cy], d], size, T)


def look_at(c, target, up=(0.0, -1.0, 0.0)):
    c = np.asarray(c, float)
    z = np.asarray(target, float) - c
    z /= np.linalg.norm(z)
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    wc = np.eye(4)
    wc[:3, :3] = np.stack([x, np.cross(z, x), z], 1)
    wc[:3, 3] = c
    return np.linalg.inv(wc)


def u8(img):
    return np.rint(np.clip(img, 0, 1) * 255) / 255.0


def in_view(model, T, frac, board=BOARD):
    p = board.object_points().reshape(-1, 3) @ T[:3, :3].T + T[:3, 3]
    if np.any(p[:, 2] <= 0):
        return False
    q = mrcal.project(p, *model.intrinsics())
    w, h = model.imagersize()
    return np.mean((q[:, 0] > 3) & (q[:, 0] < w - 4) & (q[:, 1] > 3) & (q[:, 1] < h - 4)) >= frac


def bench_array(seeds):
    print("\n## 1. mrcal camera array at 0.3 px corner noise (3 cameras, OPENCV8, 20x14 corners, 50 poses)")
    board = BoardSpec(squares_x=21, squares_y=15, square_m=0.02, marker_m=0.015, dictionary="DICT_5X5_250")
    W, H = 640, 480
    truth = []
    for k in range(3):
        intr = np.array([600 + 20 * k, 601 + 20 * k, 319.5 + 3 * k, 239.5 - 2 * k, -0.1, 0.05, 0.001, -0.0005, 0, 0, 0, 0.0])
        T = np.eye(4)
        T[:3, 3] = [-0.1 * k, 0, 0.005 * k]
        T[:3, :3] = Rotation.from_rotvec([0, 0.05 * k, 0.01 * k]).as_matrix()
        truth.append(make_model("LENSMODEL_OPENCV8", intr, (W, H), T))
    print("| seed | RMS px | max focal err % | max rotation err deg | max translation err mm | solve s |")
    print("|---|---|---|---|---|---|")
    worst = []
    for seed in seeds:
        np.random.seed(seed)
        q, _ = mrcal.synthesize_board_observations(
            truth, object_width_n=board.corners_w, object_height_n=board.corners_h, object_spacing=board.square_m,
            calobject_warp=None, rt_ref_boardcenter=np.array([0, 0, 0, -0.1, 0, 0.45]),
            rt_ref_boardcenter__noiseradius=np.array([np.radians(45)] * 2 + [np.radians(20)] + [0.15, 0.12, 0.15]),
            Nframes=50, which="some-cameras-must-see-half-board")
        rng = np.random.default_rng(seed)
        det = [dict() for _ in truth]
        for f in range(q.shape[0]):
            for c in range(3):
                o = np.concatenate([q[f, c] + rng.normal(0, 0.3, q[f, c].shape), np.ones(q.shape[2:4] + (1,))], -1)
                inside = (o[..., 0] >= 0) & (o[..., 0] <= W - 1) & (o[..., 1] >= 0) & (o[..., 1] <= H - 1)
                o[~inside, 2] = -1
                if inside.sum() >= 12:
                    det[c][f"f{f:03d}"] = o
        t = time.perf_counter()
        cal = calibrate_array(det, [(W, H)] * 3, board, settings=IntrinsicsSettings(outlier_rejection=False), world="cam0")
        dt = time.perf_counter() - t
        fe = max(np.abs(cal.model(k).intrinsics()[1][:2] / truth[k].intrinsics()[1][:2] - 1).max() * 100 for k in range(3))
        re = max(rotation_angle_deg(cal.cam_from_world(k), cam_from_world_of(truth[k])) for k in range(3))
        te = max(np.linalg.norm(cal.cam_from_world(k)[:3, 3] - cam_from_world_of(truth[k])[:3, 3]) * 1e3 for k in range(3))
        worst.append((fe, re, te))
        print(f"| {seed} | {cal.solve.rms_px:.3f} | {fe:.4f} | {re:.4f} | {te:.3f} | {dt:.1f} |")
    w = np.array(worst)
    print(f"median over seeds: focal {np.median(w[:, 0]):.4f} %, rotation {np.median(w[:, 1]):.4f} deg, translation {np.median(w[:, 2]):.3f} mm; "
          f"worst: {w[:, 0].max():.4f} %, {w[:, 1].max():.4f} deg, {w[:, 2].max():.3f} mm")


def bench_detection(n):
    print(f"\n## 2. ChArUco detection on rendered 512x384 images ({n} random poses, 2x2 supersampling, noise 0.004)")
    cam = camera()
    rng = np.random.default_rng(0)
    errs, t0 = [], time.perf_counter()
    for T in random_board_poses(BOARD, cam, n, rng=rng, distance_m=(0.25, 0.5), tilt_deg=45, min_visible=0.7):
        img = u8(render_board(BOARD, cam, T, settings=RENDER, rng=rng))
        obs = detect_corners(img, BOARD)
        ok = obs[..., 2] > 0
        truth = mrcal.project(BOARD.object_points() @ T[:3, :3].T + T[:3, 3], *cam.intrinsics())
        errs.append(np.linalg.norm(obs[..., :2][ok] - truth[ok], axis=-1))
    e = np.concatenate(errs)
    print(f"{e.size} corners: RMS {np.sqrt(np.mean(e**2) / 2):.3f} px per axis, p95 {np.percentile(e, 95):.3f} px, max {e.max():.3f} px "
          f"(render + detect {(time.perf_counter() - t0) / n:.2f} s per image)")


def bench_projector(seeds, nposes):
    print(f"\n## 3. projector calibration from rendered Gray codes (400x300 projector, 512x384 camera, {nposes} poses)")
    cam = camera()
    WP, HP = 400, 300
    proj = make_model("LENSMODEL_OPENCV8", [520.0, 521.0, 201.3, 270.4, 0.02, -0.01, 0, 0, 0, 0, 0, 0], (WP, HP))
    proj_from_cam = look_at([0.15, -0.03, 0.0], [0.0, 0.06, 0.5])
    pats = graycode_patterns((WP, HP))
    print("| pose set | projector focal err % | camera focal err % | proj_from_cam rot deg | trans mm | RMS px cam/proj | render+decode s/pose | solve s |")
    print("|---|---|---|---|---|---|---|---|")
    for seed in seeds:
        rng = np.random.default_rng(seed)
        poses = [T for T in random_board_poses(BOARD, cam, 400, rng=rng, distance_m=(0.3, 0.5), tilt_deg=45, min_visible=0.6)
                 if in_view(proj, proj_from_cam @ T, 0.6)][:nposes]
        t = time.perf_counter()
        dec = {}
        for k, T in enumerate(poses):
            imgs = [u8(im) for im in render_projected(BOARD, cam, T, proj, proj_from_cam, pats, settings=RENDER, rng=rng)]
            xy, valid, block = decode_graycode(imgs, (WP, HP))
            dec[f"p{k}"] = PoseDecode(detect_corners(imgs[0], BOARD), xy, valid, block)
        tr = (time.perf_counter() - t) / len(poses)
        t = time.perf_counter()
        pc, _ = calibrate_projector_refined(dec, (512, 384), (WP, HP), BOARD)
        ts = time.perf_counter() - t
        pf = np.abs(pc.projector_model().intrinsics()[1][:2] / proj.intrinsics()[1][:2] - 1).max() * 100
        cf = np.abs(pc.camera_model().intrinsics()[1][:2] / cam.intrinsics()[1][:2] - 1).max() * 100
        E = pc.proj_from_cam()
        which = pc.solve.optimization_inputs["indices_frame_camintrinsics_camextrinsics"][:, 1]
        r = pc.solve.residuals
        rc, rp = (float(np.sqrt(np.nanmean(np.sum(r[which == k] ** 2, -1) / 2))) for k in (0, 1))
        print(f"| {seed} | {pf:.3f} | {cf:.3f} | {rotation_angle_deg(E, proj_from_cam):.3f} | "
              f"{np.linalg.norm(E[:3, 3] - proj_from_cam[:3, 3]) * 1e3:.2f} | {rc:.3f}/{rp:.3f} | {tr:.1f} | {ts:.1f} |")


def bench_mirrors():
    print("\n## 4. mirror planes (640x480 camera f=375, two mirrors, 6 images, 6x5-square board)")
    board = BoardSpec(squares_x=6, squares_y=5, square_m=0.04, marker_m=0.03, dictionary="DICT_4X4_50")
    cam = camera(fx=375, fy=375.5, cx=320.8, cy=239.2, dist=(-0.03, 0.01, 0.0004, -0.0003), size=(640, 480))
    B = np.array([0.0, 0.0, 0.5])

    def mirror(M):
        M = np.asarray(M, float)
        n = (B - M) / np.linalg.norm(B - M) - M / np.linalg.norm(M)
        return PlanarMirror(M, n / np.linalg.norm(n), [0, 1, 0], (0.1, 0.1))

    mirrors = {"right": mirror([0.12, 0, 0.23]), "left": mirror([-0.12, 0, 0.23])}
    rois = {"right": (435, 0, 640, 480), "left": (0, 0, 205, 480)}
    rng = np.random.default_rng(3)
    center = np.array([(board.corners_w - 1) * board.square_m / 2, (board.corners_h - 1) * board.square_m / 2, 0])
    direct, mir = {}, {m: {} for m in mirrors}
    for k in range(6):
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(np.radians(rng.uniform(-12, 12, 3)))[0]
        T[:3, 3] = B + rng.uniform(-0.03, 0.03, 3) - T[:3, :3] @ center
        img = u8(render_board(board, cam, T, mirrors=list(mirrors.values()), settings=RENDER, rng=rng))
        direct[k] = detect_corners(img, board, settings=DetectSettings(roi=(205, 0, 435, 480)))
        for m in mirrors:
            mir[m][k] = detect_corners(img, board, mirrored=True, settings=DetectSettings(roi=rois[m], min_markers=1))
    t = time.perf_counter()
    res = calibrate_mirrors(cam, board.object_points(), direct, mir)
    dt = time.perf_counter() - t
    for m, truth in mirrors.items():
        p = res.planes[m]
        ang = np.degrees(np.arccos(np.clip(p.normal @ truth.normal, -1, 1)))
        print(f"{m}: normal error {ang:.4f} deg, d error {(p.d - truth.d) * 1e3:+.3f} mm, {res.views[m]} views")
    print(f"RMS {res.rms_px:.3f} px, {res.outliers} corners dropped as cut by a mirror edge, solve {dt:.1f} s")


def bench_handeye():
    print("\n## 5. hand-eye from 15 rendered stations (512x384, true intrinsics)")
    cam = camera()
    X = matrix_from_rt(np.array([0.05, -0.08, 0.12, 0.031, -0.052, 0.094]))
    Y = matrix_from_rt(np.array([3.05, 0.02, -0.1, 0.55, -0.12, 0.01]))
    rng = np.random.default_rng(4)
    poses = random_board_poses(BOARD, cam, 15, rng=rng, distance_m=(0.3, 0.55), tilt_deg=40, roll_deg=30, min_visible=0.7)
    obs = np.array([detect_corners(u8(render_board(BOARD, cam, C, settings=RENDER, rng=rng)), BOARD) for C in poses])
    T = np.array([Y @ invert(C) @ invert(X) for C in poses])
    print("| method | seed rot err deg | seed trans err mm | refined rot err deg | refined trans err mm | RMS px |")
    print("|---|---|---|---|---|---|")
    for m in METHODS:
        r = calibrate_handeye(T, obs, cam, BOARD.object_points(), method=m)
        print(f"| {m} | {rotation_angle_deg(r.seed_tcp_from_cam, X):.4f} | {np.linalg.norm(r.seed_tcp_from_cam[:3, 3] - X[:3, 3]) * 1e3:.3f} | "
              f"{rotation_angle_deg(r.tcp_from_cam, X):.4f} | {np.linalg.norm(r.tcp_from_cam[:3, 3] - X[:3, 3]) * 1e3:.3f} | {r.rms_px:.3f} |")


def bench_gantry():
    print("\n## 6. gantry axis model from 10 rendered stations")
    cam = camera()
    A = Rotation.from_rotvec([0.02, -0.03, 0.01]).as_matrix() @ np.array([[1.003, np.sin(np.radians(0.3)), 0], [0, 0.998, 0], [0, 0, 1.001]])
    R = Rotation.from_rotvec([0.05, -0.08, 0.03]).as_matrix()
    center = np.array([(BOARD.corners_w - 1) * BOARD.square_m / 2, (BOARD.corners_h - 1) * BOARD.square_m / 2, 0.0])
    C0 = center + np.array([-0.05, -0.04, -0.45])
    P = np.array([(x, y, z) for x in (0.0, 0.1) for y in (0.0, 0.08) for z in (0.0, 0.06)] + [(0.05, 0.04, 0.03), (0.1, 0.0, 0.03)])
    rng = np.random.default_rng(8)
    obs = []
    for p in P:
        B = np.eye(4)
        B[:3, :3], B[:3, 3] = R, C0 + A @ p
        obs.append(detect_corners(u8(render_board(BOARD, cam, invert(B), settings=RENDER, rng=rng)), BOARD))
    g = calibrate_gantry(P, np.array(obs), cam, BOARD.object_points())
    sc = g.axis_scales() / np.linalg.norm(A, axis=0) - 1
    print(f"C0 error {np.linalg.norm(g.C0 - C0) * 1e3:.3f} mm; axis scale errors {np.round(sc * 100, 4).tolist()} %; "
          f"axis angles {np.round(g.axis_angles_deg(), 4).tolist()} deg (true x-y 89.7); orientation error {rotation_angle_deg(g.R, R):.4f} deg; "
          f"RMS {g.rms_px:.3f} px")


def bench_colmap(view_counts):
    print("\n## 7. COLMAP SfM with fixed mrcal intrinsics (512x384 views of textured planes), aligned on 2 reference cameras")
    rng = np.random.default_rng(0)

    def plane(origin, u, v, size_m, texel):
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = u, v, np.cross(u, v), origin
        n = int(size_m / texel)
        return T, TexturedPlane(noise_texture((n, n), rng=rng), texel, (n / 2, n / 2))

    planes = [plane([0, 0, 1.2], [1, 0, 0], [0, 1, 0], 1.6, 0.0015), plane([0, 0.3, 0.8], [1, 0, 0], [0, 0, -1], 1.6, 0.0015),
              plane([-0.5, 0, 0.8], [0, 0, 1], [0, 1, 0], 1.6, 0.0015), plane([0.15, 0.1, 0.85], [0.8, 0, 0.6], [0, 1, 0], 0.3, 0.001)]
    import tempfile

    print("| views | registered | points | COLMAP reproj px | worst non-reference rot err deg | trans err mm | SfM s |")
    print("|---|---|---|---|---|---|---|")
    for n in view_counts:
        with tempfile.TemporaryDirectory() as td:
            models, imgs = {}, {}
            for k in range(n):
                T = look_at([-0.15 + 0.3 * k / (n - 1), -0.04 * (k % 2), 0.0], [0.0, 0.05, 1.0])
                m = camera(fx=450 + 4 * k, fy=451 + 4 * k, cx=257.3 - k, cy=190.6 + k, T=T)
                models[f"cam{k}"] = m
                p = Path(td) / f"cam{k}.png"
                cv2.imwrite(str(p), np.rint(render_planes([(T @ Tw, pl) for Tw, pl in planes], m, settings=RENDER, rng=rng) * 255).astype(np.uint8))
                imgs[f"cam{k}"] = p
            t = time.perf_counter()
            sfm = run_sfm(imgs, models)
            dt = time.perf_counter() - t
            ref = ["cam0", f"cam{n - 1}"]
            al = align_to_reference(sfm.colmap_cam_from_world, models, ref)
            others = [k for k in al.cam_from_world if k not in ref]
            re = max(rotation_angle_deg(al.cam_from_world[k], cam_from_world_of(models[k])) for k in others)
            te = max(np.linalg.norm(al.cam_from_world[k][:3, 3] - cam_from_world_of(models[k])[:3, 3]) * 1e3 for k in others)
            print(f"| {n} | {len(sfm.colmap_cam_from_world)} | {sfm.points3d} | {sfm.mean_reprojection_px:.3f} | {re:.4f} | {te:.3f} | {dt:.1f} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer seeds and views")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    print("# calibration benchmark")
    bench_array([5, 6] if args.quick else [1, 2, 3, 4, 5, 6, 7, 8])
    bench_detection(4 if args.quick else 12)
    bench_projector([7] if args.quick else [5, 6, 7, 8], 10)
    bench_mirrors()
    bench_handeye()
    bench_gantry()
    bench_colmap([4] if args.quick else [4, 8])
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
