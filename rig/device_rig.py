"""A rig made of devices: one projector, several cameras, HDR and black level behind acquire."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from reflectance6d.errors import ConfigError

from .hdr import merge_linear_hdr
from .interfaces import Camera, Projector, validate_pattern

__all__ = ["DeviceRig"]


class DeviceRig:
    """Implements the rig protocol on top of a projector and cameras.

    ``acquire(pattern)`` shows the pattern once, captures every camera at every
    exposure of the bracket, merges each camera's bracket into radiance (DN/s) and
    subtracts the black frame (the same bracket with a black pattern: projector black
    level, ambient light and camera dark level), measured once and averaged over
    ``black_frames`` captures.

    exposures_s : the HDR bracket in seconds (one entry = no HDR)
    output_scale : multiplies the radiance (e.g. 1 / (gain · full-scale) to get
        convenient units); noise_sigma is reported in the same units.
    """

    def __init__(
        self,
        projector: Projector,
        cameras: Sequence[Camera],
        *,
        exposures_s: Sequence[float] = (1.0,),
        black_frames: int = 4,
        output_scale: float = 1.0,
    ) -> None:
        if not cameras:
            raise ConfigError("a DeviceRig needs at least one camera")
        if not exposures_s or any(t <= 0 for t in exposures_s):
            raise ConfigError(f"exposures_s={list(exposures_s)!r} must be a non-empty list of positive seconds")
        chans = {c.channels for c in cameras}
        if len(chans) != 1:
            raise ConfigError(f"cameras disagree on channel count: {sorted(chans)}")
        self.projector = projector
        self.cameras = list(cameras)
        self.exposures_s = tuple(float(t) for t in sorted(exposures_s))
        self.black_frames = int(black_frames)
        self.output_scale = float(output_scale)
        self._black: list[np.ndarray] | None = None
        self._sigma: list[float] | None = None
        self.frames_acquired = 0

    @property
    def projector_shape(self) -> tuple[int, int]:
        return tuple(self.projector.shape)

    @property
    def camera_shapes(self) -> tuple[tuple[int, int], ...]:
        return tuple(tuple(c.shape) for c in self.cameras)

    @property
    def channels(self) -> int:
        return self.cameras[0].channels

    def _bracket(self, pattern: np.ndarray) -> list[np.ndarray]:
        self.projector.show(pattern)
        raws: list[list[np.ndarray]] = [[] for _ in self.cameras]
        for t in self.exposures_s:
            for k, cam in enumerate(self.cameras):
                cam.set_exposure(t)
                raws[k].append(cam.capture())
        return [
            merge_linear_hdr(r, self.exposures_s, saturation_dn=cam.saturation_dn) * self.output_scale
            for r, cam in zip(raws, self.cameras)
        ]

    def black_images(self) -> list[np.ndarray]:
        """The black frame of every camera (radiance under a black pattern), measured once."""
        if self._black is None:
            black = np.zeros(self.projector_shape + (1,), np.float32)
            acc = [np.zeros(s + (self.channels,)) for s in self.camera_shapes]
            singles = []
            for _ in range(max(1, self.black_frames)):
                imgs = self._bracket(black)
                singles.append(imgs)
                for a, im in zip(acc, imgs):
                    a += im
            self._black = [(a / len(singles)).astype(np.float32) for a in acc]
            if len(singles) >= 2:
                # noise of one black-subtracted frame: spread of single frames, plus
                # the (smaller) noise of the averaged black frame itself
                n = len(singles)
                self._sigma = [
                    float(np.median(np.std(np.stack([s[k] for s in singles]), axis=0, ddof=1)) * np.sqrt(1 + 1 / n))
                    for k in range(len(self.cameras))
                ]
            else:
                self._sigma = [0.0] * len(self.cameras)
        return self._black

    def acquire(self, pattern: np.ndarray) -> list[np.ndarray]:
        p = validate_pattern(pattern, self.projector_shape, self.channels)
        black = self.black_images()
        imgs = self._bracket(p)
        self.frames_acquired += 1
        return [(im - b).astype(np.float32) for im, b in zip(imgs, black)]

    def noise_sigma(self) -> list[float]:
        """Noise std of one acquired image, measured from the black frames."""
        self.black_images()
        assert self._sigma is not None
        return list(self._sigma)
