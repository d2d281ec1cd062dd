"""Camera arrays (and single cameras): joint intrinsics + extrinsics with mrcal.

Cameras observe the board at the same instants; each instant (a *frame*) is named by
its image file name, shared across cameras (``cam0/f003.png`` and ``cam1/f003.png`` are
one board pose). Cameras that do not see the board in a frame simply have no
observation there.

World frame (docs/conventions.md): by default the board frame of a reference frame
(``world="board"``): the board pose of the first frame camera 0 saw, or the one named
by ``world_frame``. ``world="cam0"`` uses camera 0's frame instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reflectance6d.errors import CalibrationError

from .boards import BoardSpec
from .intrinsics import CalibrationSolve, IntrinsicsSettings, calibrate_cameras
from .models import invert, with_cam_from_world

__all__ = ["ArrayCalibration", "calibrate_array", "stack_detections"]


@dataclass
class ArrayCalibration:
    """names : camera names (camera 0 first); frame_names : frame of each solved frame index
    solve : the mrcal problem; views : (frame name, camera index) of each used observation
    world_from_ref : (4, 4) mrcal reference (camera 0) in the world frame
    world : 'board' or 'cam0'; world_frame : the frame whose board defines the world
    """

    names: list[str]
    frame_names: list[str]
    solve: CalibrationSolve
    views: list[tuple[str, int]]
    world_from_ref: np.ndarray
    world: str
    world_frame: str | None

    def cam_from_world(self, icam: int) -> np.ndarray:
        """(4, 4) pose of camera ``icam`` (world → camera)."""
        return self.solve.cam_from_ref(icam) @ invert(self.world_from_ref)

    def model(self, icam: int):
        """mrcal.cameramodel of camera ``icam``: problem embedded, extrinsics cam_from_world."""
        return with_cam_from_world(self.solve.model(icam), self.cam_from_world(icam))

    def board_in_world(self, frame_name: str) -> np.ndarray:
        """(4, 4) world_from_board of a frame."""
        return self.world_from_ref @ self.solve.ref_from_frame(self.frame_names.index(frame_name))


def stack_detections(detections: list[dict[str, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, list[str], list[tuple[str, int]]]:
    """Observation arrays from per-camera detections ``{frame name: (H, W, 3) grid}``.

    Returns observations (Nobs, H, W, 3), indices_frame_camera (Nobs, 2), the sorted
    frame names, and (frame name, camera) per observation.
    """
    frames = sorted({f for det in detections for f in det})
    fi = {f: i for i, f in enumerate(frames)}
    obs, idx, views = [], [], []
    for f in frames:
        for k, det in enumerate(detections):
            if f in det:
                obs.append(det[f])
                idx.append((fi[f], k))
                views.append((f, k))
    if not obs:
        raise CalibrationError("no board observations at all")
    return np.array(obs, np.float64), np.array(idx, np.int32), frames, views


def calibrate_array(
    detections: list[dict[str, np.ndarray]],
    imagersizes,
    board: BoardSpec,
    *,
    names: list[str] | None = None,
    settings: IntrinsicsSettings = IntrinsicsSettings(),
    world: str = "board",
    world_frame: str | None = None,
    rng: np.random.Generator | None = None,
    progress=None,
) -> ArrayCalibration:
    """Calibrate one or more cameras jointly.

    detections : per camera, ``{frame name: observation grid (H, W, 3)}``
    imagersizes : (W, H) per camera
    """
    if world not in ("board", "cam0"):
        raise CalibrationError(f"world={world!r}; expected 'board' or 'cam0'")
    names = list(names) if names is not None else [f"cam{k}" for k in range(len(detections))]
    obs, idx, frames, views = stack_detections(detections)
    solve, used = calibrate_cameras(obs, idx, imagersizes, board, settings=settings, names=names, rng=rng, progress=progress)
    used_views = [views[i] for i in used]
    # frames that survived, in solve order (renumbered 0..F-1 in frame order)
    solved_frames = sorted({f for f, _ in used_views}, key=frames.index)
    if world == "cam0":
        world_from_ref = np.eye(4)
        world_frame = None
    else:
        if world_frame is None:
            cam0 = [f for f, k in used_views if k == 0]
            world_frame = cam0[0]
        if world_frame not in solved_frames:
            raise CalibrationError(f"world frame {world_frame!r} is not among the calibrated frames {solved_frames[:5]}...")
        ref_from_board = solve.ref_from_frame(solved_frames.index(world_frame))
        world_from_ref = invert(ref_from_board)
    return ArrayCalibration(names, solved_frames, solve, used_views, world_from_ref, world, world_frame)
