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

__all__ = ["write_board", "run_cameras", "write_json", "record_path", "load_models"]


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

