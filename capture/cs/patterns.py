"""Measurement patterns for compressive sensing of light transport.

Bernoulli ±1 patterns (the seed's sensing matrix ``L``)
    Pattern ``k`` assigns every projector pixel ``j`` a sign ``L[k, j] ∈ {−1, +1}``.
    A projector cannot emit −1, so each pattern is shown twice — the positive image
    ``(L[k] > 0)`` and the negative image ``(L[k] < 0)`` — and the two camera frames
    are subtracted: ``c⁺ − c⁻ = T (p⁺ − p⁻) = T L[k]ᵀ``. The projector and camera
    black levels cancel in the difference.

    The signs are the bits of the raw 64-bit output of NumPy's PCG64 bit generator
    seeded with ``seed`` (bit generators' raw streams are stable across NumPy
    versions, unlike ``Generator`` distribution methods), taken row after row, so
    the matrix for ``m`` patterns is the first ``m`` rows of the matrix for any
    ``m' > m``. The seed is all a capture needs to store to rebuild its patterns.

Multiline strips (the seed's pseudo-single-pixel projection)
    Horizontal strips are ``w`` projector rows tall, vertical strips ``w`` columns
    wide; ``z`` strips are lit at once, spread evenly over the projector (strips
    ``k, k + G, k + 2G, …`` with ``G = ceil(n_strips / z)``), so the set needs
    ``ceil(Hp / w / z) + ceil(Wp / w / z)`` images, ``(p + q) / (z w)`` in the seed
    (64 for 128×128, w = 2, z = 2).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from reflectance6d.errors import ConfigError

__all__ = [
    "BernoulliEnsemble",
    "bernoulli_signs",
    "MultilineLayout",
]

_GENERATOR = "pcg64-raw-bits-v1"


@functools.lru_cache(maxsize=8)
def _signs_cached(seed: int, count: int, n_pixels: int) -> np.ndarray:
    words_per_row = -(-n_pixels // 64)
    raw = np.random.PCG64(seed).random_raw(count * words_per_row).astype("<u8")
    bits = np.unpackbits(raw.view(np.uint8).reshape(count, words_per_row * 8), axis=1, bitorder="little")
    signs = bits[:, :n_pixels].astype(np.int8) * 2 - 1
    signs.setflags(write=False)
    return signs


def bernoulli_signs(seed: int, count: int, n_pixels: int) -> np.ndarray:
    """The ±1 sensing matrix ``L`` (count, n_pixels) int8, read-only and cached.

    Rows are patterns, columns projector pixels ``j = y · Wp + x``.
    """
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"Bernoulli seed={seed!r} must be a non-negative integer")
    if count < 1:
        raise ConfigError(f"number of Bernoulli patterns {count} must be >= 1")
    if n_pixels < 1:
        raise ConfigError(f"number of projector pixels {n_pixels} must be >= 1")
    return _signs_cached(int(seed), int(count), int(n_pixels))


@dataclass(frozen=True)
class BernoulliEnsemble:
    """A reproducible set of Bernoulli ±1 patterns.

    seed : non-negative int, stored with the capture
    count : number of ±1 patterns (each is shown as two projector images)
    projector_shape : (Hp, Wp)
    """

    seed: int
    count: int
    projector_shape: tuple[int, int]

    def __post_init__(self) -> None:
        hp, wp = (int(v) for v in self.projector_shape)
        object.__setattr__(self, "projector_shape", (hp, wp))
        bernoulli_signs(self.seed, self.count, hp * wp)  # validates, warms the cache

    @property
    def n_pixels(self) -> int:
        return self.projector_shape[0] * self.projector_shape[1]

    @property
    def frames(self) -> int:
        """Projector images needed: a positive and a negative one per pattern."""
        return 2 * self.count

    def signs(self) -> np.ndarray:
        """(count, Hp·Wp) int8 ±1 matrix ``L``."""
        return bernoulli_signs(self.seed, self.count, self.n_pixels)

    def image(self, frame: int) -> np.ndarray:
        """Projector image of frame ``frame``: (Hp, Wp) float32 in {0, 1}.

        Frame ``2k`` is pattern ``k``'s positive image, frame ``2k + 1`` its negative.
        """
        if not 0 <= frame < self.frames:
            raise ConfigError(f"Bernoulli frame {frame} outside [0, {self.frames})")
        k, negative = divmod(frame, 2)
        row = self.signs()[k]
        lit = row < 0 if negative else row > 0
        return lit.reshape(self.projector_shape).astype(np.float32)

    def metadata(self) -> dict:
        """Plain data that rebuilds these patterns."""
        return {
            "generator": _GENERATOR,
            "seed": int(self.seed),
            "count": int(self.count),
            "projector_shape": list(self.projector_shape),
        }


@dataclass(frozen=True)
class MultilineLayout:
    """Horizontal and vertical line strips, ``lines`` of them lit per image.

    projector_shape : (Hp, Wp)
    width : strip width ``w`` in projector pixels
    lines : strips lit at once ``z``

    Images ``0 … n_h_images − 1`` are horizontal, the rest vertical. Image ``k`` of a
    direction lights strips ``k + g · group`` for ``g = 0 … z − 1`` (those that exist).
    """

    projector_shape: tuple[int, int]
    width: int = 2
    lines: int = 2

    def __post_init__(self) -> None:
        hp, wp = (int(v) for v in self.projector_shape)
        object.__setattr__(self, "projector_shape", (hp, wp))
        if self.width < 1:
            raise ConfigError(f"line width {self.width} must be >= 1 projector pixel")
        if self.lines < 1:
            raise ConfigError(f"lines at once {self.lines} must be >= 1")
        for name, n in (("height", hp), ("width", wp)):
            if -(-n // self.width) < self.lines:
                raise ConfigError(
                    f"projector {name} {n} has fewer than lines={self.lines} strips of width {self.width}"
                )

    # -- strips --------------------------------------------------------------------
    @property
    def n_strips(self) -> tuple[int, int]:
        """(horizontal strips, vertical strips)."""
        hp, wp = self.projector_shape
        return -(-hp // self.width), -(-wp // self.width)

    def group(self, direction: int) -> int:
        """Spacing ``G`` (in strips) between strips lit together; direction 0 = H, 1 = V."""
        return -(-self.n_strips[direction] // self.lines)

    @property
    def n_images(self) -> tuple[int, int]:
        """(horizontal images, vertical images)."""
        return self.group(0), self.group(1)

    @property
    def frames(self) -> int:
        return sum(self.n_images)

    def strips_of_image(self, direction: int, k: int) -> np.ndarray:
        """Strip indices lit by image ``k`` of a direction, ascending. (≤ z,) int64."""
        g = self.group(direction)
        s = k + g * np.arange(self.lines)
        return s[s < self.n_strips[direction]]

    def image_of_strip(self, direction: int) -> np.ndarray:
        """(n_strips,) int64: the image (within its direction) that lights each strip."""
        return np.arange(self.n_strips[direction]) % self.group(direction)

    def strip_of_pixel(self, direction: int) -> np.ndarray:
        """(Hp,) for H or (Wp,) for V: the strip containing each projector row/column."""
        n = self.projector_shape[direction]
        return np.arange(n) // self.width

    # -- images --------------------------------------------------------------------
    def image(self, frame: int) -> np.ndarray:
        """Projector image of frame ``frame``: (Hp, Wp) float32 in {0, 1}."""
        nh, nv = self.n_images
        if not 0 <= frame < nh + nv:
            raise ConfigError(f"multiline frame {frame} outside [0, {nh + nv})")
        direction, k = (0, frame) if frame < nh else (1, frame - nh)
        lit = np.isin(self.strip_of_pixel(direction), self.strips_of_image(direction, k))
        hp, wp = self.projector_shape
        img = np.zeros((hp, wp), np.float32)
        if direction == 0:
            img[lit, :] = 1.0
        else:
            img[:, lit] = 1.0
        return img

    def block_pixels(self) -> np.ndarray:
        """(n_h · n_v, w·w) int64 projector pixels of every strip crossing, −1 padded.

        Block ``(m, n)`` (index ``m · n_v + n``) is where horizontal strip ``m`` crosses
        vertical strip ``n``; blocks at the bottom/right edge may be smaller than w×w.
        """
        hp, wp = self.projector_shape
        w = self.width
        nh, nv = self.n_strips
        dy, dx = np.divmod(np.arange(w * w), w)
        y = np.arange(nh)[:, None, None] * w + dy[None, None, :]
        x = np.arange(nv)[None, :, None] * w + dx[None, None, :]
        y, x = np.broadcast_arrays(y, x)
        inside = (y < hp) & (x < wp)
        pix = np.where(inside, y * wp + x, -1)
        return pix.reshape(nh * nv, w * w)

    def metadata(self) -> dict:
        return {
            "projector_shape": list(self.projector_shape),
            "width": int(self.width),
            "lines": int(self.lines),
            "frames": int(self.frames),
        }
