"""Shared synthetic calibration data: a board, true camera models, image writers."""

from __future__ import annotations

import types
from pathlib import Path

import cv2
import numpy as np
import pytest

from calibration.boards import BoardSpec, save_board
from calibration.models import make_model, save_model
from rig.sim.board_render import RenderSettings

W, H = 512, 384
RENDER = RenderSettings(supersample=2, noise_sigma=0.004)


def _write_png(path: Path, img: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), np.rint(np.clip(img, 0, 1) * 255).astype(np.uint8))
    return path


def _camera(fx=450.0, fy=451.0, cx=257.3, cy=190.6, dist=(-0.08, 0.03, 0.0006, -0.0004), cam_from_world=None, size=(W, H)):
    d = np.zeros(8)
    d[: len(dist)] = dist
    return make_model("LENSMODEL_OPENCV8", np.r_[[fx, fy, cx, cy], d], size, cam_from_world)


def _look_at(center, target, up=(0.0, -1.0, 0.0)) -> np.ndarray:
    """cam_from_world for a camera at ``center`` looking at ``target`` (y down in the image ≈ ``up`` negative)."""
    c = np.asarray(center, float)
    z = np.asarray(target, float) - c
    z /= np.linalg.norm(z)
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    wc = np.eye(4)
    wc[:3, :3] = np.stack([x, y, z], 1)
    wc[:3, 3] = c
    return np.linalg.inv(wc)


@pytest.fixture(scope="session")
def sim(tmp_path_factory):
    """Board spec (written to a file), a true camera and helpers."""
    root = tmp_path_factory.mktemp("calib")
    board = BoardSpec(squares_x=10, squares_y=8, square_m=0.025, marker_m=0.018, dictionary="DICT_5X5_100")
    board_file = save_board(root / "board.yaml", board)
    cam = _camera()
    cam_file = save_model(root / "truth_camera.cameramodel", cam)
    return types.SimpleNamespace(
        root=root, board=board, board_file=board_file, camera=cam, camera_file=cam_file, W=W, H=H,
        render=RENDER, write_png=_write_png, make_camera=_camera, look_at=_look_at,
    )
