"""A simulated moving camera: the rig's camera pose follows a positioner's reading."""

from __future__ import annotations

import numpy as np

from reflectance6d.errors import ConfigError

from ..interfaces import Positioner
from .build import build_rig
from .scene import Scene

__all__ = ["MovingCameraRig"]


class MovingCameraRig:
    """Implements the rig protocol for a scene with a gantry or robot camera.

    Each acquire reads the positioner and renders the scene from
    ``world_from_base · base_from_tcp(reading) · tcp_from_cam``; the simulated rig of a
    reading is cached (readings rounded to 1 µm / 1 µrad). ``ground_truth()`` is the
    transport at the current reading.
    """

    def __init__(self, scene: Scene, positioner: Positioner, *, ideal: bool = False):
        if scene.moving is None:
            raise ConfigError(f"scene {scene.name!r} has no gantry or robot camera")
        self.scene = scene
        self.positioner = positioner
        self.ideal = ideal
        self._cache: dict[tuple, object] = {}

    def _rig(self):
        reading = np.asarray(self.positioner.reading(), np.float64)
        key = tuple(np.round(reading, 6))
        if key not in self._cache:
            m = self.scene.moving
            world_from_cam = m.world_from_base @ self.positioner.base_from_tcp(reading) @ m.tcp_from_cam
            v = m.intrinsics_view
            from .cameras import ViewModel

            view = ViewModel(v.shape, v.lensmodel, v.intrinsics, np.linalg.inv(world_from_cam))
            self._cache = {key: build_rig(self.scene, view=view, ideal=self.ideal, seed=self.scene.seed + len(self._cache))}
        return self._cache[key]

    @property
    def projector_shape(self):
        return self.scene.projector.shape

    @property
    def camera_shapes(self):
        return (self.scene.moving.intrinsics_view.shape,)

    @property
    def channels(self):
        return self.scene.channels

    def acquire(self, pattern):
        return self._rig().acquire(pattern)

    def noise_sigma(self):
        return self._rig().noise_sigma()

    def ground_truth(self, **kw):
        return self._rig().ground_truth(**kw)

    def cam_from_world(self) -> np.ndarray:
        """(4, 4) the camera pose at the current reading."""
        m = self.scene.moving
        return np.linalg.inv(m.world_from_base @ self.positioner.base_from_tcp(self.positioner.reading()) @ m.tcp_from_cam)
