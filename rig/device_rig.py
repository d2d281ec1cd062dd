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
    exposure of the bracket, subtracts the black bracket (the same exposures with a
    black pattern: camera dark level, projector black level, ambient light; measured
    once, averaged over ``black_frames`` captures) from each raw frame, and merges
    each camera's bracket into radiance (DN/s). The subtraction is per exposure
    because the dark level does not scale with exposure time.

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
        self._black: list[list[np.ndarray]] | None = None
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

    def _raw_bracket(self, pattern: np.ndarray) -> list[list[np.ndarray]]:
        """Raw frames [camera][exposure] (H, W, C) DN for one pattern."""
        self.projector.show(pattern)
        raws: list[list[np.ndarray]] = [[] for _ in self.cameras]
        for t in self.exposures_s:
            for k, cam in enumerate(self.cameras):
                cam.set_exposure(t)
                raws[k].append(np.asarray(cam.capture(), np.float64))
        return raws

    def _merge(self, raws: list[list[np.ndarray]]) -> list[np.ndarray]:
        black = self.black_bracket()
        return [
            merge_linear_hdr(r, self.exposures_s, saturation_dn=cam.saturation_dn, dark_dn=b) * self.output_scale
            for r, b, cam in zip(raws, black, self.cameras)
        ]

    def black_bracket(self) -> list[list[np.ndarray]]:
        """Raw black frames [camera][exposure] (mean of ``black_frames`` captures), measured once."""
        if self._black is None:
            black = np.zeros(self.projector_shape + (1,), np.float32)
            n = max(1, self.black_frames)
            singles = [self._raw_bracket(black) for _ in range(n)]
            self._black = [
                [np.mean([s[k][e] for s in singles], axis=0) for e in range(len(self.exposures_s))]
                for k in range(len(self.cameras))
            ]
            if n >= 2:
                # noise of one merged, black-subtracted image: spread of the merged
                # single black brackets, plus the (smaller) noise of the mean black
                merged = [self._merge(s) for s in singles]
                self._sigma = [
                    float(np.median(np.std(np.stack([m[k] for m in merged]), axis=0, ddof=1)) * np.sqrt(1 + 1 / n))
                    for k in range(len(self.cameras))
                ]
            else:
                self._sigma = [0.0] * len(self.cameras)
        return self._black

    def black_images(self) -> list[np.ndarray]:
        """Radiance (output units) every camera reads under a black pattern, before any
        subtraction: dark level, projector black level and ambient light together."""
        return [
            (merge_linear_hdr(b, self.exposures_s, saturation_dn=cam.saturation_dn) * self.output_scale)
            for b, cam in zip(self.black_bracket(), self.cameras)
        ]

    def acquire(self, pattern: np.ndarray) -> list[np.ndarray]:
        p = validate_pattern(pattern, self.projector_shape, self.channels)
        self.black_bracket()
        imgs = self._merge(self._raw_bracket(p))
        self.frames_acquired += 1
        return [im.astype(np.float32) for im in imgs]

    def noise_sigma(self) -> list[float]:
        """Noise std of one acquired image, measured from the black frames."""
        self.black_bracket()
        assert self._sigma is not None
        return list(self._sigma)
