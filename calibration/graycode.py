"""Gray-code structured light: patterns (OpenCV) and a vectorised decoder.

Pattern set for a projector of W × H pixels, in display order:

- index 0: all white, index 1: all black;
- then ``cv2.structured_light.GrayCodePattern.create(W, H).generate()``: the column bits
  (``ceil(log2 W)``) then the row bits (``ceil(log2 H)``), most significant first, each
  as a pattern followed by its inverse.

Decoding: a bit is 1 where the pattern image is brighter than its inverse and reliable
where they differ by at least ``threshold`` (image units); the Gray code is turned into
binary by a running XOR. A camera pixel decodes when every bit is reliable, the lit
image exceeds the black one by ``min_contrast``, and the column/row fall inside the
projector. (OpenCV's ``getProjPixel`` does the same per pixel at ~25 µs each.)
The decoded value is the integer projector pixel whose square covers the camera
pixel's footprint; projector pixel (0, 0) is centred at (0, 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from reflectance6d.errors import CalibrationError, ShapeError

__all__ = ["n_bits", "graycode_patterns", "decode_graycode", "DecodeSettings"]


def n_bits(projector_size) -> tuple[int, int]:
    """(column bits, row bits) for a (W, H) projector."""
    w, h = (int(v) for v in projector_size)
    return int(np.ceil(np.log2(w))), int(np.ceil(np.log2(h)))


def graycode_patterns(projector_size) -> list[np.ndarray]:
    """The patterns to show, (H, W) float32 in [0, 1], in the order of the module docstring."""
    import cv2

    w, h = (int(v) for v in projector_size)
    if w < 2 or h < 2:
        raise CalibrationError(f"projector size {w}x{h} is too small for Gray codes")
    ok, pats = cv2.structured_light.GrayCodePattern.create(w, h).generate()
    if not ok:
        raise CalibrationError(f"OpenCV could not generate Gray codes for {w}x{h}")
    out = [np.ones((h, w), np.float32), np.zeros((h, w), np.float32)]
    out.extend(np.asarray(p, np.float32) / 255.0 for p in pats)
    return out


@dataclass(frozen=True)
class DecodeSettings:
    """threshold : least |pattern − inverse| of a reliable bit (image units)
    min_contrast : least white − black of a decodable pixel (image units)
    min_bit_reliability : the finest bits are dropped (for columns and rows separately)
        while fewer than this fraction of the lit pixels decode them reliably — stripes
        narrower than a camera pixel cannot be read; the decoded value is then the centre
        of the coarser block
    """

    threshold: float = 0.02
    min_contrast: float = 0.05
    min_bit_reliability: float = 0.75


def decode_graycode(
    images: Sequence[np.ndarray],
    projector_size,
    *,
    settings: DecodeSettings = DecodeSettings(),
) -> tuple[np.ndarray, np.ndarray]:
    """Projector pixel of every camera pixel from the captured pattern images.

    images : camera images (Hc, Wc) of the patterns of :func:`graycode_patterns`, same order
    Returns (Hc, Wc, 2) float64 projector (x, y) (NaN where undecoded), the (Hc, Wc)
    boolean mask of decoded pixels, and the decoded block size (columns, rows) in
    projector pixels (1 = every bit was used).
    """
    nc, nr = n_bits(projector_size)
    expect = 2 + 2 * (nc + nr)
    if len(images) != expect:
        raise CalibrationError(f"got {len(images)} pattern images; a {projector_size[0]}x{projector_size[1]} projector needs {expect} "
                               "(white, black, then each Gray code with its inverse)")
    stack = [np.asarray(im, np.float32) for im in images]
    shape = stack[0].shape
    for k, im in enumerate(stack):
        if im.shape != shape or im.ndim != 2:
            raise ShapeError(f"pattern image {k} has shape {im.shape}, expected {shape} (2-D, like image 0)")
    white, black = stack[0], stack[1]
    valid = (white - black) >= settings.min_contrast

    lit = valid.copy()
    block: list[int] = []
    n_lit = max(int(lit.sum()), 1)

    def bits(first: int, n: int) -> np.ndarray:
        nonlocal valid
        diffs = [stack[first + 2 * k] - stack[first + 2 * k + 1] for k in range(n)]
        used = n
        while used > 1 and np.sum(lit & (np.abs(diffs[used - 1]) >= settings.threshold)) < settings.min_bit_reliability * n_lit:
            used -= 1
        value = np.zeros(shape, np.int64)
        binary = np.zeros(shape, np.int64)
        for k in range(used):
            d = diffs[k]
            valid &= np.abs(d) >= settings.threshold
            binary ^= (d > 0).astype(np.int64)  # running XOR turns Gray into binary
            value = (value << 1) | binary
        dropped = n - used
        block.append(2**dropped)
        # centre of the 2**dropped block the coarse code identifies
        return (value << dropped).astype(np.float64) + (2**dropped - 1) / 2.0

    col = bits(2, nc)
    row = bits(2 + 2 * nc, nr)
    w, h = (int(v) for v in projector_size)
    valid &= (col < w) & (row < h)
    xy = np.stack([col, row], axis=-1)
    xy[~valid] = np.nan
    return xy, valid, tuple(block)
