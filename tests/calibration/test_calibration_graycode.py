"""Gray-code patterns and the vectorised decoder against OpenCV and exact truth."""

import cv2
import numpy as np
import pytest

from calibration.graycode import DecodeSettings, decode_graycode, graycode_patterns, n_bits
from reflectance6d.errors import CalibrationError


def _camera_images(pats, scale):
    """Camera sees the projector magnified by `scale` (integer), lit = 0.8, ambient 0.05."""
    return [0.05 + 0.8 * np.kron(p, np.ones((scale, scale), np.float32)) for p in pats]


def test_patterns_match_opencv_order():
    pats = graycode_patterns((37, 21))
    nc, nr = n_bits((37, 21))
    assert (nc, nr) == (6, 5)
    assert len(pats) == 2 + 2 * (nc + nr)
    ok, ref = cv2.structured_light.GrayCodePattern.create(37, 21).generate()
    for p, r in zip(pats[2:], ref):
        assert np.array_equal(np.rint(p * 255).astype(np.uint8), r)
    assert pats[0].min() == 1 and pats[1].max() == 0


def test_decoder_is_exact_and_agrees_with_opencv():
    size = (50, 30)
    pats = graycode_patterns(size)
    imgs = _camera_images(pats, 3)
    xy, valid, block = decode_graycode(imgs, size)
    assert block == (1, 1)
    assert valid.all()
    yy, xx = np.mgrid[0 : 30 * 3, 0 : 50 * 3]
    assert np.array_equal(xy[..., 0], xx // 3)
    assert np.array_equal(xy[..., 1], yy // 3)
    g = cv2.structured_light.GrayCodePattern.create(*size)
    u8 = [np.rint(np.clip(im, 0, 1) * 255).astype(np.uint8) for im in imgs[2:]]
    for x, y in [(0, 0), (17, 44), (149, 89), (76, 3)]:
        err, p = g.getProjPixel(u8, x, y)
        assert not err and tuple(p) == (int(xy[y, x, 0]), int(xy[y, x, 1]))


def test_unreadable_fine_stripes_are_dropped_to_a_coarser_block():
    size = (64, 32)
    pats = graycode_patterns(size)
    # a camera pixel covers 2 projector pixels: the finest bit averages to grey
    imgs = [0.05 + 0.8 * cv2.resize(p, (32, 16), interpolation=cv2.INTER_AREA) for p in pats]
    xy, valid, block = decode_graycode(imgs, size, settings=DecodeSettings(threshold=0.05))
    assert block == (2, 2)
    yy, xx = np.mgrid[0:16, 0:32]
    assert valid.mean() > 0.9
    # the block centre 2k + 0.5 is the centre of the 2 projector pixels the camera pixel covers
    assert np.allclose(xy[..., 0][valid], (2 * xx + 0.5)[valid])
    assert np.allclose(xy[..., 1][valid], (2 * yy + 0.5)[valid])


def test_dark_pixels_do_not_decode_and_wrong_counts_are_refused():
    size = (16, 8)
    imgs = _camera_images(graycode_patterns(size), 2)
    imgs = [im.copy() for im in imgs]
    for im in imgs:
        im[:4, :4] = 0.01  # a black patch: no contrast
    _, valid, _ = decode_graycode(imgs, size)
    assert not valid[:4, :4].any() and valid[4:, 4:].all()
    with pytest.raises(CalibrationError, match="needs 16"):
        decode_graycode(imgs[:-1], size)
