"""Simulated gantry and robot behind the same Positioner interface as the real drivers.

Both check every target against a :class:`rig.workspace.Workspace` before "moving",
record every command they accepted (``commands``), and return the measured reading,
optionally with repeatability noise (``repeatability_m``, one ``rng``).
"""

from __future__ import annotations

import numpy as np

from reflectance6d.errors import SafetyError

from ..interfaces import Positioner
from ..workspace import Workspace, pose_from_rotvec
from .scene import MovingCamera

__all__ = ["SimulatedGantry", "SimulatedRobot", "positioner_for"]


class _SimulatedPositioner(Positioner):
    width: int

    def __init__(self, workspace: Workspace, *, start=None, repeatability_m: float = 0.0, rng: np.random.Generator | None = None):
        self.workspace = workspace
        self.repeatability_m = float(repeatability_m)
        self.rng = rng or np.random.default_rng(0)
        self._reading = np.zeros(self.width) if start is None else np.asarray(start, np.float64).copy()
        self.commands: list[np.ndarray] = []

    def _check(self, target: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def move_to(self, target):
        t = np.asarray(target, np.float64)
        if t.shape != (self.width,):
            raise SafetyError(f"{type(self).__name__} target must have {self.width} values, got shape {t.shape}")
        self._check(t)
        self.commands.append(t.copy())
        reached = t.copy()
        if self.repeatability_m > 0:
            reached[:3] += self.rng.normal(0.0, self.repeatability_m, 3)
        self._reading = reached
        return reached.copy()

    def reading(self):
        return self._reading.copy()


class SimulatedGantry(_SimulatedPositioner):
    """Readings are axis positions [x, y, z] (m); ``axes`` (3, 3) maps them to the tool
    translation in the base frame (columns = axis directions × scale)."""

    width = 3

    def __init__(self, workspace: Workspace, *, axes: np.ndarray | None = None, **kw):
        super().__init__(workspace, **kw)
        self.axes = np.eye(3) if axes is None else np.asarray(axes, np.float64)

    def _check(self, t):
        self.workspace.check_position(self.axes @ t)

    def base_from_tcp(self, reading):
        T = np.eye(4)
        T[:3, 3] = self.axes @ np.asarray(reading, np.float64)[:3]
        return T


class SimulatedRobot(_SimulatedPositioner):
    """Readings are UR TCP poses [x, y, z, rx, ry, rz] in the base frame (m, axis-angle)."""

    width = 6

    def _check(self, t):
        self.workspace.check_pose(t)

    def base_from_tcp(self, reading):
        return pose_from_rotvec(np.asarray(reading, np.float64))


def positioner_for(moving: MovingCamera, **kw) -> _SimulatedPositioner:
    """The simulated positioner a scene's moving camera declares (workspace from the scene)."""
    ws = Workspace(moving.workspace_min, moving.workspace_max)
    if moving.kind == "gantry":
        return SimulatedGantry(ws, axes=moving.axes, start=moving.stations[0], **kw)
    return SimulatedRobot(ws, start=moving.stations[0], **kw)
