"""Simulated projector and camera sensor: noise, dark level, saturation, bit depth, Bayer.

Irradiance units: the simulator's transport maps a projector pattern in [0, 1] to
camera irradiance ``E`` (arbitrary linear units). A camera at exposure ``t`` collects
``E · t · gain_dn`` digital numbers (DN) before noise and quantisation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

from reflectance6d.errors import ConfigError

from ..interfaces import Camera, Projector, validate_pattern

__all__ = ["SensorModel", "SimulatedProjector", "SimulatedCamera"]

_BAYER_CODES = {
    "RGGB": cv2.COLOR_BayerRGGB2RGB,
    "BGGR": cv2.COLOR_BayerBGGR2RGB,
    "GRBG": cv2.COLOR_BayerGRBG2RGB,
    "GBRG": cv2.COLOR_BayerGBRG2RGB,
}


@dataclass(frozen=True)
class SensorModel:
    """gain_dn : DN per unit irradiance per second
    electrons_per_dn : conversion gain for photon (shot) noise; None = no shot noise
    read_noise_dn : std of Gaussian read noise (DN); 0 = none
    dark_dn : dark level added to every pixel (DN)
    bit_depth : ADC bits; values are rounded and clipped to [0, 2**bits - 1]; None = float
    bayer : None, or a mosaic pattern ('RGGB', 'BGGR', 'GRBG', 'GBRG') demosaiced by OpenCV
    """

    gain_dn: float = 1000.0
    electrons_per_dn: float | None = None
    read_noise_dn: float = 0.0
    dark_dn: float = 0.0
    bit_depth: int | None = None
    bayer: str | None = None

    def __post_init__(self):
        if self.gain_dn <= 0:
            raise ConfigError(f"sensor.gain_dn={self.gain_dn} must be positive")
        if self.bayer is not None and self.bayer not in _BAYER_CODES:
            raise ConfigError(f"sensor.bayer={self.bayer!r}; expected one of {sorted(_BAYER_CODES)}")
        if self.bit_depth is not None and not (1 <= self.bit_depth <= 16):
            raise ConfigError(f"sensor.bit_depth={self.bit_depth} must be within 1..16")

    @property
    def saturation_dn(self) -> float:
        return float(2**self.bit_depth - 1) if self.bit_depth else np.inf

    @property
    def is_ideal(self) -> bool:
        return (
            self.electrons_per_dn is None and self.read_noise_dn == 0 and self.dark_dn == 0
            and self.bit_depth is None and self.bayer is None
        )

    def expose(self, irradiance: np.ndarray, exposure_s: float, rng: np.random.Generator) -> np.ndarray:
        """Raw frame (H, W, C) float32 DN from irradiance (H, W, C)."""
        e = np.maximum(np.asarray(irradiance, np.float64), 0.0)
        if self.bayer is not None:
            e = _mosaic(e, self.bayer)
        dn = e * exposure_s * self.gain_dn
        if self.electrons_per_dn is not None:
            dn = rng.poisson(dn * self.electrons_per_dn) / self.electrons_per_dn
        dn = dn + self.dark_dn
        if self.read_noise_dn > 0:
            dn = dn + rng.normal(0.0, self.read_noise_dn, dn.shape)
        if self.bit_depth is not None:
            dn = np.clip(np.rint(dn), 0, self.saturation_dn)
        if self.bayer is not None:
            raw16 = np.clip(np.rint(dn[:, :, 0]), 0, 65535).astype(np.uint16)
            dn = cv2.cvtColor(raw16, _BAYER_CODES[self.bayer]).astype(np.float64)
        return dn.astype(np.float32)


def _mosaic(e: np.ndarray, pattern: str) -> np.ndarray:
    """Sample one colour per pixel: (H, W, 3) → (H, W, 1)."""
    if e.shape[2] != 3:
        raise ConfigError(f"a Bayer sensor needs 3-channel light, got {e.shape[2]} channels")
    idx = {"R": 0, "G": 1, "B": 2}
    layout = np.array([[idx[pattern[0]], idx[pattern[1]]], [idx[pattern[2]], idx[pattern[3]]]])
    h, w = e.shape[:2]
    ch = np.tile(layout, ((h + 1) // 2, (w + 1) // 2))[:h, :w]
    return np.take_along_axis(e, ch[:, :, None], axis=2)


class SimulatedProjector(Projector):
    """Holds the shown pattern; emits ``black + (1 - black) · pattern``."""

    def __init__(self, shape, channels: int = 1, *, black_level: float = 0.0):
        if not 0.0 <= black_level < 1.0:
            raise ConfigError(f"projector black_level={black_level} must be within [0, 1)")
        self._shape = tuple(shape)
        self._channels = channels
        self.black_level = float(black_level)
        self.current = np.zeros(self._shape + (channels,), np.float32)
        self.shown = 0

    @property
    def shape(self):
        return self._shape

    @property
    def channels(self):
        return self._channels

    def show(self, pattern):
        self.current = validate_pattern(pattern, self._shape, self._channels)
        self.shown += 1

    def emitted(self) -> np.ndarray:
        return self.black_level + (1.0 - self.black_level) * self.current


class SimulatedCamera(Camera):
    """A camera whose irradiance comes from a render callback."""

    def __init__(self, shape, channels, sensor: SensorModel, render: Callable[[], np.ndarray], rng: np.random.Generator):
        self._shape = tuple(shape)
        self._channels = channels
        self.sensor = sensor
        self._render = render
        self._rng = rng
        self._exposure = 1.0

    @property
    def shape(self):
        return self._shape

    @property
    def channels(self):
        return self._channels

    @property
    def saturation_dn(self):
        return self.sensor.saturation_dn

    @property
    def exposure_s(self):
        return self._exposure

    def set_exposure(self, seconds):
        if not seconds > 0:
            raise ConfigError(f"exposure {seconds} s must be positive")
        self._exposure = float(seconds)

    def capture(self):
        return self.sensor.expose(self._render(), self._exposure, self._rng)
