"""Board corner detection with OpenCV into mrcal observation grids.

mrcal's own detector (mrgingham) is not available here, so corners are found with
OpenCV: ChArUco boards with ``cv2.aruco.CharucoDetector`` (partial views allowed),
plain chessboards with ``cv2.findChessboardCornersSB`` (whole board only).

An *observation grid* is ``(H, W, 3)`` float64: ``(x, y, weight)`` per board corner
``(i, j)`` in image pixels ((0, 0) = centre of the top-left pixel); ``weight`` is 1 for a
detected corner and −1 for a missing one (mrcal ignores weight < 0).

Views through a planar mirror show the board mirror-reversed; ArUco markers are not
found in them. ``detect_corners(..., mirrored=True)`` detects in the horizontally
flipped image and maps the corners back to the original pixel coordinates, keeping the
true corner identities.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from reflectance6d.errors import CalibrationError, ShapeError

from .boards import BoardSpec

__all__ = ["DetectSettings", "to_gray_u8", "detect_corners", "count_corners"]


@dataclass(frozen=True)
class DetectSettings:
    """min_corners : fewest corners that make a usable view (fewer → treated as not found)
    subpix_window : half-size (px) of a final ``cv2.cornerSubPix`` pass; 0 = none
    roi : (x0, y0, x1, y1) pixel rectangle to search (others are masked out); None = all
    min_markers : ChArUco corners need this many adjacent detected markers (OpenCV's
        ``minMarkers``); 1 recovers more corners of boards cut by a mirror's edge
    """

    min_corners: int = 6
    subpix_window: int = 0
    roi: tuple[int, int, int, int] | None = None
    min_markers: int = 2


def to_gray_u8(image: np.ndarray) -> np.ndarray:
    """(H, W) uint8 from an image (H, W[, C]) in [0, 1] float or uint8/uint16."""
    a = np.asarray(image)
    if a.ndim == 3:
        if a.shape[2] == 1:
            a = a[:, :, 0]
        elif a.shape[2] == 3:
            a = a.astype(np.float64) @ np.array([0.299, 0.587, 0.114])
        else:
            raise ShapeError(f"image has {a.shape[2]} channels, expected 1 or 3")
    if a.ndim != 2:
        raise ShapeError(f"image has shape {np.shape(image)}, expected (H, W) or (H, W, C)")
    if a.dtype == np.uint8:
        return a
    if a.dtype == np.uint16:
        return (a >> 8).astype(np.uint8)
    a = np.asarray(a, np.float64)
    return np.clip(np.rint(a * 255.0), 0, 255).astype(np.uint8)


def _mask_roi(gray: np.ndarray, roi) -> np.ndarray:
    if roi is None:
        return gray
    x0, y0, x1, y1 = (int(v) for v in roi)
    h, w = gray.shape
    if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
        raise CalibrationError(f"roi {tuple(roi)} does not lie inside the {w}x{h} image")
    out = np.full_like(gray, int(np.median(gray[y0:y1, x0:x1])))
    out[y0:y1, x0:x1] = gray[y0:y1, x0:x1]
    return out


def _detect_charuco(gray: np.ndarray, board: BoardSpec, min_markers: int = 2) -> tuple[np.ndarray, np.ndarray]:
    params = cv2.aruco.CharucoParameters()
    params.minMarkers = int(min_markers)
    det = cv2.aruco.CharucoDetector(board.opencv_board(), params)
    corners, ids, _, _ = det.detectBoard(gray)
    if ids is None or len(ids) == 0:
        return np.zeros((0, 2)), np.zeros(0, int)
    return corners.reshape(-1, 2).astype(np.float64), ids.reshape(-1).astype(int)


def _detect_chessboard(gray: np.ndarray, board: BoardSpec) -> tuple[np.ndarray, np.ndarray]:
    W, H = board.corners_w, board.corners_h
    ok, corners = cv2.findChessboardCornersSB(gray, (W, H), flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)
    if not ok:
        return np.zeros((0, 2)), np.zeros(0, int)
    c = corners.reshape(H, W, 2).astype(np.float64)
    # OpenCV's corner order is not canonical: keep the orderings with the board's handedness
    # (x then y turn clockwise in the image, as printed) and pick the one whose corner (0, 0)
    # has the black top-left square diagonally outside it.

    def sample(p):
        x = int(np.clip(round(p[0]), 1, gray.shape[1] - 2))
        y = int(np.clip(round(p[1]), 1, gray.shape[0] - 2))
        return float(gray[y - 1 : y + 2, x - 1 : x + 2].mean())

    best, best_val = c, np.inf
    for cand in (c, c[::-1, ::-1], c[::-1, :], c[:, ::-1]):
        ex, ey = cand[0, 1] - cand[0, 0], cand[1, 0] - cand[0, 0]
        if ex[0] * ey[1] - ex[1] * ey[0] <= 0:
            continue
        v = sample(cand[0, 0] - 0.5 * ex - 0.5 * ey)
        if v < best_val:
            best, best_val = cand, v
    c = np.ascontiguousarray(best)
    return c.reshape(-1, 2), np.arange(W * H)


def detect_corners(
    image: np.ndarray,
    board: BoardSpec,
    *,
    mirrored: bool = False,
    settings: DetectSettings = DetectSettings(),
) -> np.ndarray:
    """Observation grid (H, W, 3) of the board corners found in ``image``.

    image : (H_img, W_img[, C]) float in [0, 1] or uint8
    mirrored : the board is seen through a planar mirror (detect in the flipped image)
    Returns all weights −1 when fewer than ``settings.min_corners`` corners were found.
    """
    gray = _mask_roi(to_gray_u8(image), settings.roi)
    w_img = gray.shape[1]
    if mirrored:
        gray = np.ascontiguousarray(gray[:, ::-1])
    if board.kind == "charuco":
        xy, ids = _detect_charuco(gray, board, settings.min_markers)
    else:
        xy, ids = _detect_chessboard(gray, board)
    obs = np.zeros((board.corners_h, board.corners_w, 3))
    obs[..., 2] = -1.0
    if len(ids) < settings.min_corners:
        return obs
    if settings.subpix_window > 0:
        win = int(settings.subpix_window)
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
        xy = cv2.cornerSubPix(gray, xy.astype(np.float32).reshape(-1, 1, 2), (win, win), (-1, -1), crit).reshape(-1, 2).astype(np.float64)
    if mirrored:
        xy = xy.copy()
        xy[:, 0] = (w_img - 1) - xy[:, 0]
    i, j = np.divmod(ids, board.corners_w)
    obs[i, j, :2] = xy
    obs[i, j, 2] = 1.0
    return obs


def count_corners(observations: np.ndarray) -> np.ndarray:
    """Number of detected corners per grid: observations (..., H, W, 3) → (...) int."""
    return np.sum(np.asarray(observations)[..., 2] > 0, axis=(-1, -2))
