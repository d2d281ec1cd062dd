"""File-in, files-out calibration workflows behind ``reflectance6d calibrate ...``.

Each function reads images (and pose files), runs one calibration, and writes into
``out_dir``: mrcal ``.cameramodel`` files (optimisation inputs embedded where mrcal
solved them), a ``calibration.json`` calibration record where it applies
(:mod:`calibration.record`), and a report directory (``report.md``, ``report.json`` and
PNG plots). They return the report summary (plain data). Every file is written under a
temporary name and renamed.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from reflectance6d.errors import CalibrationError, ConfigError
from reflectance6d.progress import Progress

from .boards import BoardSpec, board_image, load_board, save_board
from .imageset import detect_files, expand_images
from .intrinsics import IntrinsicsSettings
from .models import camera_center, load_model, save_model

__all__ = [
    "write_board", "run_cameras", "write_json", "record_path", "load_models", "write_patterns", "run_projector",
    "read_pose_table", "read_layout", "run_mirrors", "run_handeye", "run_gantry", "run_colmap",
]


def write_json(path: str | os.PathLike, data: dict) -> Path:
    """Write plain data as JSON atomically."""
    from .report import json_ready

    path = Path(path)
    tmp = path.with_name(path.name + ".partial")
    tmp.write_text(json.dumps(json_ready(data), indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path


def record_path(out_dir: str | os.PathLike) -> Path:
    return Path(out_dir) / "calibration.json"


def write_board(board: BoardSpec, image_path: str | os.PathLike, spec_path: str | os.PathLike | None = None) -> dict:
    """Write the printable board image (PNG) and its spec YAML; returns a summary."""
    import cv2

    image_path = Path(image_path)
    spec_path = Path(spec_path) if spec_path is not None else image_path.with_suffix(".yaml")
    img = board_image(board)
    tmp = image_path.with_name(image_path.stem + ".partial" + image_path.suffix)
    if not cv2.imwrite(str(tmp), img):
        raise ConfigError(f"could not write board image {str(image_path)!r}")
    os.replace(tmp, image_path)
    save_board(spec_path, board)
    h, w = img.shape
    dpi = board.print_dpi()
    return {
        "image": str(image_path),
        "spec": str(spec_path),
        "pixels": [w, h],
        "print_dpi": dpi,
        "print_size_mm": [w / dpi * 25.4, h / dpi * 25.4],
        "corners": [board.corners_w, board.corners_h],
    }


def _camera_figures(cal, report_dir: Path, obs_by_cam, res_by_cam, names_by_cam) -> tuple[list[Path], dict]:
    from .report import plot_residuals, plot_uncertainty

    figs, unc = [], {}
    for k, name in enumerate(cal.names):
        m = cal.solve.model(k)
        figs.append(plot_residuals(report_dir / f"residuals_{name}.png", obs_by_cam[k], res_by_cam[k], m.imagersize(),
                                   title=f"{name}: reprojection residuals", view_names=names_by_cam[k]))
        p, s = plot_uncertainty(report_dir / f"uncertainty_{name}.png", m, title=name, observations=obs_by_cam[k])
        figs.append(p)
        unc[name] = s
    return figs, unc


def run_cameras(
    board_path: str | os.PathLike,
    cameras: Sequence[tuple[str, Sequence[str | os.PathLike]]],
    out_dir: str | os.PathLike,
    *,
    settings: IntrinsicsSettings = IntrinsicsSettings(),
    world: str = "board",
    world_frame: str | None = None,
    skip_empty: bool = False,
    report_dir: str | os.PathLike | None = None,
    show_progress: bool = True,
) -> dict:
    """Calibrate one camera (``intrinsics``) or a camera array (``array``).

    cameras : (name, image paths/dirs/globs) per camera; frames match by file name
    Writes ``<name>.cameramodel`` per camera, ``calibration.json`` and the report.
    """
    from .array import calibrate_array
    from .record import CalibrationRecord, view_from_model
    from .report import write_report

    board = load_board(board_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rep = Path(report_dir) if report_dir is not None else out / "report"
    rep.mkdir(parents=True, exist_ok=True)
    names = [n for n, _ in cameras]
    if len(set(names)) != len(names):
        raise ConfigError(f"camera names must be unique, got {names}")
    detections, sizes = [], []
    for name, items in cameras:
        paths = expand_images(items)
        det, size = detect_files(paths, board, skip_empty=skip_empty, label=f"detect {name}", show_progress=show_progress)
        detections.append(det)
        sizes.append(size)
    steps = Progress("mrcal solve", None, enabled=show_progress)
    cal = calibrate_array(detections, sizes, board, names=names, settings=settings, world=world,
                          world_frame=world_frame, progress=lambda s: steps.update(note=s))
    steps.close()
    oi = cal.solve.optimization_inputs
    obs_all = oi["observations_board"]
    cam_of = oi["indices_frame_camintrinsics_camextrinsics"][:, 1]
    obs_by_cam = [obs_all[cam_of == k] for k in range(len(names))]
    res_by_cam = [cal.solve.residuals[cam_of == k] for k in range(len(names))]
    names_by_cam = [[f for (f, kk) in cal.views if kk == k] for k in range(len(names))]
    models = []
    for k, name in enumerate(names):
        m = cal.model(k)
        save_model(out / f"{name}.cameramodel", m, note=f"reflectance6d calibrate: {name}, world={cal.world}")
        models.append(m)
    record = CalibrationRecord(tuple(view_from_model(m) for m in models), None, cal.world,
                               {"method": "mrcal", "board": str(board_path), "world_frame": cal.world_frame})
    write_json(record_path(out), record.to_dict())
    figs, unc = _camera_figures(cal, rep, obs_by_cam, res_by_cam, names_by_cam)
    summary = {
        "lensmodel": settings.lensmodel,
        "rms_px": cal.solve.rms_px,
        "outliers": int(np.sum(obs_all[..., 2] <= 0)),
        "corners_used": int(np.sum(obs_all[..., 2] > 0)),
        "world": cal.world,
        "world_frame": cal.world_frame,
        "cameras": {},
    }
    for k, name in enumerate(names):
        lens, intr = models[k].intrinsics()
        T = cal.cam_from_world(k)
        summary["cameras"][name] = {
            "views": len(names_by_cam[k]),
            "rms_px": float(np.sqrt(np.nanmean(np.sum(res_by_cam[k] ** 2, -1) / 2))),
            "intrinsics": intr.tolist(),
            "center_in_world_m": camera_center(T).tolist(),
            "uncertainty": unc[name],
            "model": str(out / f"{name}.cameramodel"),
        }
    write_report(rep, "Camera calibration" if len(names) == 1 else "Camera array calibration", summary, figs)
    return summary


def load_models(paths: Sequence[str | os.PathLike]) -> dict[str, object]:
    """``{name: mrcal.cameramodel}`` from ``.cameramodel`` files (name = file stem)."""
    out = {}
    for p in paths:
        out[Path(p).stem] = load_model(p)
    if not out:
        raise CalibrationError("no camera models given")
    return out



# -- projector --------------------------------------------------------------------------


def write_patterns(out_dir: str | os.PathLike, projector_size) -> int:
    """Write the projector patterns (8-bit PNG, ``000.png`` ...) to show in order."""
    import cv2

    from .graycode import graycode_patterns

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pats = graycode_patterns(projector_size)
    for k, p in enumerate(pats):
        path = out / f"{k:03d}.png"
        tmp = out / f"{k:03d}.partial.png"
        if not cv2.imwrite(str(tmp), np.rint(p * 255).astype(np.uint8)):
            raise ConfigError(f"could not write pattern {str(path)!r}")
        os.replace(tmp, path)
    return len(pats)


def _pattern_files(pose_dir: Path, n: int) -> list[Path]:
    from .imageset import IMAGE_SUFFIXES

    if not pose_dir.is_dir():
        raise ConfigError(f"pose directory {str(pose_dir)!r} does not exist")
    by_stem = {p.stem: p for p in pose_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES}
    files = []
    for k in range(n):
        p = by_stem.get(f"{k:03d}")
        if p is None:
            raise CalibrationError(f"pose directory {str(pose_dir)!r} lacks pattern image {k:03d} (expected {n} images 000..{n - 1:03d}, "
                                   "captured in the order `calibrate projector --write-patterns` writes them)")
        files.append(p)
    return files


def run_projector(
    board_path,
    pose_dirs: Sequence[str | os.PathLike],
    projector_size,
    out_dir,
    *,
    camera: str | os.PathLike | None = None,
    lensmodel: str = "LENSMODEL_OPENCV8",
    threshold: float = 0.02,
    window_px: int = 25,
    report_dir=None,
    show_progress: bool = True,
) -> dict:
    """Projector + camera calibration from Gray-code captures, one directory per board pose."""
    from .detect import count_corners, detect_corners
    from .graycode import DecodeSettings, decode_graycode, n_bits
    from .imageset import read_gray
    from .models import cam_from_world_of, invert, with_cam_from_world
    from .projector import HomographySettings, PoseDecode, calibrate_projector_refined
    from .record import CalibrationRecord, view_from_model
    from .report import plot_residuals, plot_uncertainty, write_report

    board = load_board(board_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rep = Path(report_dir) if report_dir is not None else out / "report"
    rep.mkdir(parents=True, exist_ok=True)
    seed = load_model(camera) if camera is not None else None
    nc, nr = n_bits(projector_size)
    n = 2 + 2 * (nc + nr)
    size = None if seed is None else tuple(int(v) for v in seed.imagersize())
    decodes, coverage = {}, {}
    first_decode = None
    with Progress("decode poses", len(pose_dirs), enabled=show_progress) as prog:
        for d in pose_dirs:
            d = Path(d)
            files = _pattern_files(d, n)
            imgs = []
            for f in files:
                im = read_gray(f)
                wh = (im.shape[1], im.shape[0])
                if size is None:
                    size = wh
                elif wh != tuple(size):
                    raise CalibrationError(f"image {str(f)!r} is {wh[0]}x{wh[1]}, expected {size[0]}x{size[1]} like the other camera images")
                imgs.append(im)
            obs = detect_corners(imgs[0], board)
            if count_corners(obs) == 0:
                raise CalibrationError(f"no board corners found in image {str(files[0])!r} (the white-lit image of pose {d.name})")
            xy, valid, block = decode_graycode(imgs, projector_size, settings=DecodeSettings(threshold=threshold))
            name = d.name
            decodes[name] = PoseDecode(obs, xy, valid, block)
            coverage[name] = {"decoded_fraction": float(valid.mean()), "camera_corners": int(count_corners(obs)), "block_px": list(block)}
            if first_decode is None:
                first_decode = (name, xy, valid)
            prog.update()
    steps = Progress("mrcal solve", None, enabled=show_progress)
    pc, proj_obs = calibrate_projector_refined(decodes, size, projector_size, board, lensmodel=lensmodel, camera_seed=seed,
                                               homography=HomographySettings(window_px=window_px), progress=lambda s: steps.update(note=s))
    steps.close()
    for name, po in proj_obs.items():
        coverage[name]["projector_corners"] = int(count_corners(po))
    cam_from_world = np.eye(4) if seed is None else cam_from_world_of(seed)
    proj_from_cam = pc.proj_from_cam()
    cm = with_cam_from_world(pc.camera_model(), cam_from_world)
    pm = with_cam_from_world(pc.projector_model(), proj_from_cam @ cam_from_world)
    save_model(out / "camera.cameramodel", cm, note="reflectance6d calibrate projector: camera")
    save_model(out / "projector.cameramodel", pm, note="reflectance6d calibrate projector: projector as an inverse camera")
    world = "camera" if seed is None else "camera model world"
    rec = CalibrationRecord((view_from_model(cm),), view_from_model(pm), world, {"method": "graycode+mrcal", "board": str(board_path)})
    write_json(record_path(out), rec.to_dict())
    oi = pc.solve.optimization_inputs
    which = oi["indices_frame_camintrinsics_camextrinsics"][:, 1]
    figs = []
    for k, label in enumerate(("camera", "projector")):
        m = pc.solve.model(k)
        figs.append(plot_residuals(rep / f"residuals_{label}.png", oi["observations_board"][which == k], pc.solve.residuals[which == k],
                                   m.imagersize(), title=f"{label}: reprojection residuals", view_names=pc.pose_names))
        p, _ = plot_uncertainty(rep / f"uncertainty_{label}.png", m, title=label, observations=oi["observations_board"][which == k])
        figs.append(p)
    if first_decode is not None:
        figs.append(_plot_decode(rep / f"decode_{first_decode[0]}.png", *first_decode[1:], projector_size, first_decode[0]))
    res = pc.solve.residuals
    summary = {
        "poses": len(pc.pose_names),
        "lensmodel": pm.intrinsics()[0],
        "rms_px": {
            "all": pc.solve.rms_px,
            "camera": float(np.sqrt(np.nanmean(np.sum(res[which == 0] ** 2, -1) / 2))),
            "projector": float(np.sqrt(np.nanmean(np.sum(res[which == 1] ** 2, -1) / 2))),
        },
        "projector_size": list(projector_size),
        "projector_intrinsics": pm.intrinsics()[1].tolist(),
        "camera_intrinsics": cm.intrinsics()[1].tolist(),
        "proj_from_cam": proj_from_cam.tolist(),
        "projector_center_in_camera_m": invert(proj_from_cam)[:3, 3].tolist(),
        "world": world,
        "coverage": coverage,
    }
    if seed is not None:
        summary["camera_focal_change_vs_given_percent"] = float((cm.intrinsics()[1][0] / seed.intrinsics()[1][0] - 1) * 100)
    write_report(rep, "Projector calibration", summary, figs)
    return summary


def _plot_decode(path: Path, xy: np.ndarray, valid: np.ndarray, projector_size, name: str) -> Path:
    from .report import _plt, _save

    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    for ax, c, label in zip(axes, range(2), ("projector column", "projector row")):
        im = ax.imshow(np.where(valid, xy[..., c], np.nan), cmap="turbo", vmin=0, vmax=projector_size[c] - 1)
        fig.colorbar(im, ax=ax, label=label)
        ax.set_title(f"{label} decoded ({valid.mean() * 100:.1f} % of pixels)")
    fig.suptitle(f"Gray-code decoding, pose {name}")
    fig.tight_layout()
    return _save(fig, path)


# -- pose tables ----------------------------------------------------------------------


def read_pose_table(path: str | os.PathLike, ncols: int, *, what: str) -> dict[str, np.ndarray]:
    """``{image name: (ncols,) float}`` from CSV (``name, v1, ..., vn``; ``#`` comments and a
    header line allowed) or YAML (``{name: [v1, ..., vn]}``). Names may carry a suffix."""
    import csv

    import yaml

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{what} file {str(path)!r} does not exist")
    out: dict[str, np.ndarray] = {}
    if path.suffix.lower() in (".yaml", ".yml"):
        with open(path, encoding="utf-8") as f:
            d = yaml.safe_load(f)
        if not isinstance(d, dict):
            raise ConfigError(f"{what} file {str(path)!r} must map image names to lists of {ncols} numbers")
        items = d.items()
    else:
        with open(path, encoding="utf-8", newline="") as f:
            rows = [r for r in csv.reader(f) if r and not r[0].lstrip().startswith("#")]
        items = []
        for k, r in enumerate(rows):
            try:
                vals = [float(v) for v in r[1:]]
            except ValueError:
                if k == 0:
                    continue  # header
                raise ConfigError(f"{what} file {str(path)!r} line {k + 1}: {r!r} is not `name, {ncols} numbers`") from None
            items.append((r[0].strip(), vals))
    for name, vals in items:
        v = np.asarray(vals, np.float64).reshape(-1)
        if v.size != ncols or not np.all(np.isfinite(v)):
            raise ConfigError(f"{what} file {str(path)!r}: entry {name!r} has {v.size} values {v.tolist()}, expected {ncols} finite numbers")
        out[Path(str(name)).stem] = v
    if not out:
        raise ConfigError(f"{what} file {str(path)!r} holds no entries")
    return out


def _match_poses(det: dict[str, np.ndarray], poses: dict[str, np.ndarray], what: str) -> list[str]:
    missing = sorted(set(det) - set(poses))
    if missing:
        raise CalibrationError(f"images {missing[:5]} have no entry in the {what} file")
    return sorted(det)


def _camera_for(board, paths, camera, lensmodel, skip_empty, show_progress, rep: Path):
    """The camera model: loaded, or calibrated from the same images (moving camera)."""
    from .array import calibrate_array
    from .intrinsics import IntrinsicsSettings
    from .report import plot_residuals, plot_uncertainty

    if camera is not None:
        m = load_model(camera)
        det, size = detect_files(paths, board, skip_empty=skip_empty, show_progress=show_progress, imagersize=tuple(m.imagersize()))
        return m, det, []
    det, size = detect_files(paths, board, skip_empty=skip_empty, show_progress=show_progress)
    cal = calibrate_array([det], [size], board, names=["camera"], settings=IntrinsicsSettings(lensmodel=lensmodel), world="cam0")
    m = cal.solve.model(0)
    figs = [plot_residuals(rep / "residuals_intrinsics.png", cal.solve.optimization_inputs["observations_board"], cal.solve.residuals,
                           m.imagersize(), title="camera intrinsics: residuals", view_names=[f for f, _ in cal.views])]
    figs.append(plot_uncertainty(rep / "uncertainty_camera.png", m, title="camera")[0])
    return m, det, figs


# -- mirrors --------------------------------------------------------------------------


def read_layout(path: str | os.PathLike) -> tuple[tuple[int, int, int, int], dict[str, tuple[int, int, int, int]]]:
    """Mirror layout YAML: ``direct: [x0, y0, x1, y1]`` and ``mirrors: {name: [x0, y0, x1, y1]}``."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"mirror layout {str(path)!r} does not exist")
    with open(path, encoding="utf-8") as f:
        d = yaml.safe_load(f)
    if not isinstance(d, dict) or "direct" not in d or not isinstance(d.get("mirrors"), dict) or not d["mirrors"]:
        raise ConfigError(f"mirror layout {str(path)!r} needs `direct: [x0, y0, x1, y1]` and `mirrors: {{name: [x0, y0, x1, y1], ...}}`")

    def rect(v, who):
        if not isinstance(v, (list, tuple)) or len(v) != 4:
            raise ConfigError(f"mirror layout {str(path)!r}: {who} = {v!r}, expected [x0, y0, x1, y1] pixels")
        return tuple(int(x) for x in v)

    return rect(d["direct"], "direct"), {str(k): rect(v, f"mirror {k}") for k, v in d["mirrors"].items()}


def run_mirrors(board_path, camera, layout, images, out_dir, *, skip_empty: bool = False, report_dir=None, show_progress: bool = True) -> dict:
    """Mirror planes and virtual cameras (see :mod:`calibration.mirrors`)."""
    import yaml

    from .detect import DetectSettings, count_corners, detect_corners
    from .imageset import frame_name, read_gray
    from .mirrors import calibrate_mirrors, virtual_camera
    from .models import cam_from_world_of, invert
    from .record import CalibrationRecord, view_from_model
    from .report import plot_points_residuals, write_report

    board = load_board(board_path)
    model = load_model(camera)
    direct_roi, mirror_rois = read_layout(layout)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rep = Path(report_dir) if report_dir is not None else out / "report"
    rep.mkdir(parents=True, exist_ok=True)
    paths = expand_images(images)
    size = tuple(int(v) for v in model.imagersize())
    direct, mirrored = {}, {m: {} for m in mirror_rois}
    with Progress("detect direct + mirrored", len(paths), enabled=show_progress) as prog:
        for p in paths:
            img = read_gray(p)
            if (img.shape[1], img.shape[0]) != size:
                raise CalibrationError(f"image {str(p)!r} is {img.shape[1]}x{img.shape[0]} but the camera model is {size[0]}x{size[1]}")
            name = frame_name(p)
            o = detect_corners(img, board, settings=DetectSettings(roi=direct_roi))
            found = count_corners(o)
            if found:
                direct[name] = o
            for m, roi in mirror_rois.items():
                om = detect_corners(img, board, mirrored=True, settings=DetectSettings(roi=roi, min_markers=1))
                if count_corners(om):
                    mirrored[m][name] = om
                    found += count_corners(om)
            if not found:
                msg = f"no board corners found in image {str(p)!r} (neither directly nor in a mirror)"
                if not skip_empty:
                    raise CalibrationError(msg + "; check the layout rectangles or pass --skip-empty")
            prog.update()
    cal = calibrate_mirrors(model, board.object_points(), direct, mirrored)
    cam_from_world = cam_from_world_of(model)
    world_from_cam = invert(cam_from_world)
    planes_out, views = {}, []
    for m, pl in cal.planes.items():
        vm = virtual_camera(model, pl, cam_from_world)
        save_model(out / f"{m}.cameramodel", vm, note=f"reflectance6d calibrate mirrors: virtual camera of mirror {m} (images the flipped crop)")
        views.append(view_from_model(vm))
        pw = pl.transformed(world_from_cam)
        planes_out[m] = {"normal_in_camera": pl.normal.tolist(), "d_m": pl.d, "normal_in_world": pw.normal.tolist(), "d_world_m": pw.d,
                         "roi": list(mirror_rois[m]), "views": cal.views[m],
                         "rms_px": float(np.sqrt(np.mean(np.sum(cal.residuals[m] ** 2, -1) / 2))) if len(cal.residuals[m]) else None}
    tmp = out / "mirrors.yaml.partial"
    with open(tmp, "w", encoding="utf-8") as f:
        yaml.safe_dump({"frame": "camera (n·X = d, n towards the camera)", "camera": str(camera), "mirrors": planes_out}, f, sort_keys=False)
    os.replace(tmp, out / "mirrors.yaml")
    rec = CalibrationRecord(tuple([view_from_model(model)] + views), None, "camera model world",
                            {"method": "mirrors", "mirrors": list(cal.planes), "note": "cameras[0] = real camera, then one virtual camera per mirror"})
    write_json(record_path(out), rec.to_dict())
    figs = [plot_points_residuals(rep / "residuals_mirrors.png", cal.residuals, title="mirror calibration: residuals (direct and per mirror)")]
    summary = {"images": len(paths), "rms_px": cal.rms_px, "direct_views": len(direct), "outliers": cal.outliers, "mirrors": planes_out}
    write_report(rep, "Mirror array calibration", summary, figs)
    return summary


# -- hand-eye -------------------------------------------------------------------------


def run_handeye(board_path, images, robot_poses, out_dir, *, camera=None, method: str = "PARK", world: str = "base",
                lensmodel: str = "LENSMODEL_OPENCV8", skip_empty: bool = False, report_dir=None, show_progress: bool = True) -> dict:
    """Hand-eye calibration (see :mod:`calibration.handeye`)."""
    import yaml

    from .handeye import base_from_tcp_ur, calibrate_handeye
    from .models import invert, rt_from_matrix
    from .record import CalibrationRecord, view_from_model
    from .report import plot_points_residuals, write_report

    board = load_board(board_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rep = Path(report_dir) if report_dir is not None else out / "report"
    rep.mkdir(parents=True, exist_ok=True)
    poses = read_pose_table(robot_poses, 6, what="robot pose")
    paths = expand_images(images)
    model, det, figs = _camera_for(board, paths, camera, lensmodel, skip_empty, show_progress, rep)
    names = _match_poses(det, poses, "robot pose")
    T = base_from_tcp_ur(np.array([poses[n] for n in names]))
    res = calibrate_handeye(T, np.array([det[n] for n in names]), model, board.object_points(), method=method)
    tcp_from_cam, base_from_board = res.tcp_from_cam, res.base_from_board
    world_from_base = np.eye(4) if world == "base" else invert(base_from_board)
    st_dir = out / "stations"
    st_dir.mkdir(exist_ok=True)
    views = []
    for n, t in zip(names, T):
        cam_from_world = invert(world_from_base @ t @ tcp_from_cam)
        m = _model_with_pose(model, cam_from_world)
        save_model(st_dir / f"{n}.cameramodel", m, note=f"reflectance6d calibrate handeye: station {n}, world={world}")
        views.append(view_from_model(m))
        write_json(st_dir / f"{n}.calibration.json", CalibrationRecord((views[-1],), None, world, {"method": "handeye", "station": n}).to_dict())
    result = {
        "tcp_from_cam": tcp_from_cam.tolist(),
        "base_from_board": base_from_board.tolist(),
        "tcp_from_cam_rt": rt_from_matrix(tcp_from_cam).tolist(),
        "base_from_board_rt": rt_from_matrix(base_from_board).tolist(),
        "method": method,
        "camera": str(camera) if camera is not None else str(out / "camera.cameramodel"),
    }
    tmp = out / "handeye.yaml.partial"
    with open(tmp, "w", encoding="utf-8") as f:
        yaml.safe_dump(result, f, sort_keys=False)
    os.replace(tmp, out / "handeye.yaml")
    if camera is None:
        save_model(out / "camera.cameramodel", model, note="reflectance6d calibrate handeye: intrinsics from the station images")
    figs.append(plot_points_residuals(rep / "residuals_stations.png", dict(zip(names, res.residuals)), title="hand-eye: residuals per station"))
    summary = {
        "stations": len(names),
        "method": method,
        "rms_px": res.rms_px,
        "tcp_from_cam": tcp_from_cam[:3, 3].tolist() + rt_from_matrix(tcp_from_cam).tolist()[:3],
        "tcp_from_cam_translation_m": tcp_from_cam[:3, 3].tolist(),
        "base_from_board_translation_m": base_from_board[:3, 3].tolist(),
        "motion": res.motion,
        "world": world,
        "result": str(out / "handeye.yaml"),
    }
    write_report(rep, "Hand-eye calibration", summary, figs)
    return summary


def _model_with_pose(model, cam_from_world):
    """A copy of ``model``'s intrinsics with extrinsics cam_from_world (no optimisation inputs)."""
    from .models import make_model

    lens, intr = model.intrinsics()
    return make_model(lens, intr, model.imagersize(), cam_from_world)


# -- gantry ---------------------------------------------------------------------------


def run_gantry(board_path, images, gantry_poses, out_dir, *, camera=None, lensmodel: str = "LENSMODEL_OPENCV8",
               skip_empty: bool = False, report_dir=None, show_progress: bool = True) -> dict:
    """Gantry axis model (see :mod:`calibration.gantry`)."""
    import yaml

    from .gantry import calibrate_gantry
    from .record import CalibrationRecord, view_from_model
    from .report import plot_points_residuals, write_report

    board = load_board(board_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rep = Path(report_dir) if report_dir is not None else out / "report"
    rep.mkdir(parents=True, exist_ok=True)
    poses = read_pose_table(gantry_poses, 3, what="gantry pose")
    paths = expand_images(images)
    model, det, figs = _camera_for(board, paths, camera, lensmodel, skip_empty, show_progress, rep)
    names = _match_poses(det, poses, "gantry pose")
    P = np.array([poses[n] for n in names])
    g = calibrate_gantry(P, np.array([det[n] for n in names]), model, board.object_points())
    st_dir = out / "stations"
    st_dir.mkdir(exist_ok=True)
    for n, p in zip(names, P):
        m = _model_with_pose(model, g.cam_from_world(p))
        save_model(st_dir / f"{n}.cameramodel", m, note=f"reflectance6d calibrate gantry: station {n}, world=board")
        write_json(st_dir / f"{n}.calibration.json", CalibrationRecord((view_from_model(m),), None, "board", {"method": "gantry", "station": n}).to_dict())
    tmp = out / "gantry.yaml.partial"
    with open(tmp, "w", encoding="utf-8") as f:
        yaml.safe_dump({"model": "board_from_cam(p) = [R | C0 + A p]", **g.to_dict(),
                        "camera": str(camera) if camera is not None else str(out / "camera.cameramodel")}, f, sort_keys=False)
    os.replace(tmp, out / "gantry.yaml")
    if camera is None:
        save_model(out / "camera.cameramodel", model, note="reflectance6d calibrate gantry: intrinsics from the station images")
    figs.append(plot_points_residuals(rep / "residuals_stations.png", dict(zip(names, g.residuals)), title="gantry: residuals per station"))
    cres = np.linalg.norm(g.center_residuals_m, axis=1) * 1e3
    summary = {
        "stations": len(names),
        "rms_px": g.rms_px,
        "center_fit_rms_mm": float(np.sqrt(np.mean(cres**2))),
        "C0_m": g.C0.tolist(),
        "A": g.A.tolist(),
        "axis_scale": g.axis_scales().tolist(),
        "axis_angles_deg": g.axis_angles_deg(),
        "used_axes": g.used_axes,
        "result": str(out / "gantry.yaml"),
    }
    write_report(rep, "Gantry calibration", summary, figs)
    return summary


# -- COLMAP ---------------------------------------------------------------------------


def run_colmap(models, images, out_dir, *, reference=None, report_dir=None, show_progress: bool = True) -> dict:
    """COLMAP poses of a camera array, aligned to the mrcal world (see :mod:`calibration.colmap_poses`)."""
    from .colmap_poses import align_to_reference, run_sfm
    from .imageset import frame_name
    from .models import cam_from_world_of
    from .record import CalibrationRecord, view_from_model
    from .report import write_report

    ms = load_models(models)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rep = Path(report_dir) if report_dir is not None else out / "report"
    rep.mkdir(parents=True, exist_ok=True)
    paths = expand_images(images)
    imgs = {frame_name(p): p for p in paths}
    if reference is None:
        # cameras whose mrcal pose is known (not the identity of an intrinsics-only model)
        reference = [n for n in sorted(imgs) if n in ms and not np.allclose(cam_from_world_of(ms[n]), np.eye(4))]
    unknown = sorted(set(reference) - set(imgs))
    if unknown:
        raise CalibrationError(f"reference cameras {unknown} have no image among {sorted(imgs)}")
    if len(reference) < 2:
        raise CalibrationError(f"alignment needs at least 2 reference cameras with mrcal poses, got {list(reference)}; "
                               "give models from `calibrate array` or name them with --reference")
    steps = Progress("COLMAP", None, enabled=show_progress)
    sfm = run_sfm(imgs, ms, progress=lambda s: steps.update(note=s))
    steps.close()
    al = align_to_reference(sfm.colmap_cam_from_world, ms, reference)
    views = []
    for n in sorted(al.cam_from_world):
        m = _model_with_pose(ms[n], al.cam_from_world[n])
        save_model(out / f"{n}.cameramodel", m, note="reflectance6d calibrate colmap: pose from COLMAP aligned to the mrcal world")
        views.append(view_from_model(m))
    write_json(record_path(out), CalibrationRecord(tuple(views), None, "mrcal world", {"method": "colmap", "cameras": sorted(al.cam_from_world)}).to_dict())
    figs = [_plot_agreement(rep / "agreement.png", al)]
    summary = {
        "images": sfm.images,
        "registered": len(sfm.colmap_cam_from_world),
        "points3d": sfm.points3d,
        "mean_reprojection_px": sfm.mean_reprojection_px,
        "scale": al.scale,
        "reference": al.reference,
        "agreement": al.agreement,
        "not_registered": sorted(set(imgs) - set(sfm.colmap_cam_from_world)),
    }
    write_report(rep, "Camera-array poses by COLMAP", summary, figs)
    return summary


def _plot_agreement(path: Path, al) -> Path:
    from .report import _plt, _save

    plt = _plt()
    names = sorted(al.agreement)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    axes[0].bar(names, [al.agreement[n]["rotation_deg"] for n in names], color="tab:blue")
    axes[0].set_title("rotation difference COLMAP vs mrcal (deg)")
    axes[1].bar(names, [al.agreement[n]["center_mm"] for n in names], color="tab:orange")
    axes[1].set_title("centre difference COLMAP vs mrcal (mm)")
    for ax in axes:
        ax.tick_params(axis="x", rotation=90 if len(names) > 8 else 0)
    fig.tight_layout()
    return _save(fig, path)
