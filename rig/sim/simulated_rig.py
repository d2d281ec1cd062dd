"""A rig whose transport is known exactly: the base of every simulated rig."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from reflectance6d.errors import ConfigError
from reflectance6d.transport import SparseTransport, Transport

from ..device_rig import DeviceRig
from ..interfaces import validate_pattern
from .operators import TransportOperator
from .sensor import SensorModel, SimulatedCamera, SimulatedProjector

__all__ = ["SimulatedRig"]


class SimulatedRig:
    """Implements the rig protocol from one ground-truth operator per camera/view.

    operators : one TransportOperator (n_cam_k, Hp·Wp) per camera
    sensor : None for ideal linear output (``acquire(p) == T p`` exactly); otherwise
        every frame goes through simulated cameras and a real :class:`DeviceRig`
        (HDR bracket ``exposures_s``, black frame subtraction)
    projector_black : fraction of full intensity the projector emits for 0
    seed : seeds the sensor noise (one ``numpy.random.Generator``)

    ``acquire`` returns irradiance in the operators' units (DN/s ÷ gain), so noisy
    and ideal rigs agree on scale. ``ground_truth()`` is what a perfect capture of
    this rig must return: ``(1 − projector_black) · T``.
    """

    def __init__(
        self,
        operators: Sequence[TransportOperator],
        camera_shapes: Sequence[tuple[int, int]],
        projector_shape: tuple[int, int],
        channels: int,
        *,
        sensor: SensorModel | None = None,
        exposures_s: Sequence[float] = (1.0,),
        projector_black: float = 0.0,
        black_frames: int = 4,
        seed: int = 0,
        name: str = "simulated",
        effects: Sequence[str] = (),
    ) -> None:
        if len(operators) != len(camera_shapes):
            raise ConfigError(f"{len(operators)} operators for {len(camera_shapes)} cameras")
        n_proj = projector_shape[0] * projector_shape[1]
        for k, (op, cs) in enumerate(zip(operators, camera_shapes)):
            if op.shape != (cs[0] * cs[1], n_proj):
                raise ConfigError(f"operator {k} has shape {op.shape}, camera {cs} × projector {projector_shape} needs {(cs[0] * cs[1], n_proj)}")
        self.operators = list(operators)
        self._camera_shapes = tuple(tuple(int(v) for v in s) for s in camera_shapes)
        self._projector_shape = tuple(int(v) for v in projector_shape)
        self._channels = int(channels)
        self.sensor = sensor
        self.projector_black = float(projector_black)
        self.name = name
        self.effects = tuple(effects)
        self.renders = 0
        self._device: DeviceRig | None = None
        if sensor is not None or projector_black > 0:
            s = sensor or SensorModel()
            rng = np.random.default_rng(seed)
            self.projector = SimulatedProjector(self._projector_shape, self._channels, black_level=projector_black)
            self._cache_key = -1
            self._cache: list[np.ndarray] = []
            cams = [
                SimulatedCamera(cs, self._channels, s, (lambda k=k: self._irradiance(k)), rng)
                for k, cs in enumerate(self._camera_shapes)
            ]
            self._device = DeviceRig(
                self.projector, cams, exposures_s=exposures_s, black_frames=black_frames,
                output_scale=1.0 / s.gain_dn,
            )

    # -- rig protocol --------------------------------------------------------------
    @property
    def projector_shape(self):
        return self._projector_shape

    @property
    def camera_shapes(self):
        return self._camera_shapes

    @property
    def channels(self):
        return self._channels

    def acquire(self, pattern):
        if self._device is not None:
            return self._device.acquire(pattern)
        p = validate_pattern(pattern, self._projector_shape, self._channels)
        return [im.astype(np.float32) for im in self.render(p)]

    def noise_sigma(self):
        if self._device is None:
            return [0.0] * len(self._camera_shapes)
        return self._device.noise_sigma()

    # -- simulation ----------------------------------------------------------------
    def render(self, emitted: np.ndarray) -> list[np.ndarray]:
        """Exact irradiance images (float64) for an emitted projector image (Hp, Wp[, C])."""
        e = np.asarray(emitted, np.float64)
        if e.ndim == 2:
            e = e[:, :, None]
        x = e.reshape(-1, e.shape[2])
        if x.shape[1] == 1 and self._channels > 1:
            x = np.repeat(x, self._channels, axis=1)
        self.renders += 1
        return [op.apply(x).reshape(cs + (self._channels,)) for op, cs in zip(self.operators, self._camera_shapes)]

    def _irradiance(self, k: int) -> np.ndarray:
        key = self.projector.shown
        if key != self._cache_key:
            self._cache = self.render(self.projector.emitted())
            self._cache_key = key
        return self._cache[k]

    def ground_truth(self, *, dtype=np.float64) -> list[Transport]:
        """The exact transport a perfect capture of this rig returns, one per camera."""
        out = []
        gain = 1.0 - self.projector_black
        for op, cs in zip(self.operators, self._camera_shapes):
            m = op.to_sparse()
            m = SparseTransport(m.shape, m.indptr, m.indices, (m.data.astype(np.float64) * gain).astype(dtype))
            out.append(Transport.flat(m, cs, self._projector_shape, {"source": self.name}))
        return out
