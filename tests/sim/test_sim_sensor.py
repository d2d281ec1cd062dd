"""Sensor effects behind acquire: noise, dark level, saturation, HDR, Bayer, projector black."""

import numpy as np
import pytest

from capture.plan import capture
from rig.sim.build import build_rig
from rig.sim.scene import load_scene

SMALL = dict(projector=(8, 8), camera=(10, 12))
NOISY = {"gain_dn": 4000.0, "electrons_per_dn": 2.0, "read_noise_dn": 2.0, "dark_dn": 64.0, "bit_depth": 12}


def test_hdr_is_needed_and_works():
    """A 12-bit sensor saturates at one long exposure; the bracket recovers the light."""
    truth_rig = build_rig(load_scene("cylinder", **SMALL))
    p = np.ones(truth_rig.projector_shape)
    truth = truth_rig.acquire(p)[0]
    single = build_rig(load_scene("cylinder", overrides={"sensor": NOISY, "exposures_s": [4.0]}, **SMALL))
    hdr = build_rig(load_scene("cylinder", overrides={"sensor": NOISY, "exposures_s": [0.05, 0.4, 4.0]}, **SMALL))
    lit = truth[:, :, 0] > 0.05 * truth.max()
    err_single = np.abs(single.acquire(p)[0] - truth)[lit].max() / truth.max()
    got = hdr.acquire(p)[0]
    rms_hdr = np.sqrt(np.mean(((got - truth)[lit] / truth[lit]) ** 2))
    assert err_single > 0.5, "one long exposure clips the highlights"
    # shot noise at the best unsaturated exposure is ~1-3 %: no bias, no clipping
    assert rms_hdr < 0.04, f"HDR relative RMS error {rms_hdr:.3f}"
    assert abs(np.mean((got - truth)[lit] / truth[lit])) < 0.01, "HDR merge is unbiased"
    # the dark level is subtracted: unlit pixels read about zero
    dark = ~(truth[:, :, 0] > 0)
    assert np.abs(hdr.acquire(p)[0][dark]).mean() < 5 * hdr.noise_sigma()[0] + 1e-12


def test_noise_sigma_is_measured_and_capture_uses_it():
    rig = build_rig(load_scene("cylinder", overrides={"sensor": NOISY, "exposures_s": [0.05, 0.4, 4.0]}, **SMALL))
    sigma = rig.noise_sigma()[0]
    assert 0 < sigma < 1e-2
    res = capture(rig, "brute-force")  # threshold None → 3 σ
    assert res.settings["threshold"] == pytest.approx(3 * sigma)
    truth = build_rig(load_scene("cylinder", **SMALL)).ground_truth()[0].to_full().to_dense()
    got = res.transports[0].to_full().to_dense()
    big = truth > 0.1 * truth.max()
    # entries carry shot noise of a few per cent; nothing is biased or lost
    assert np.linalg.norm(got - truth) / np.linalg.norm(truth) < 0.05
    assert abs(got[big].sum() / truth[big].sum() - 1) < 0.01
    assert np.abs(got - truth).max() < 0.1 * truth.max()


def test_projector_black_level_is_subtracted():
    ideal = build_rig(load_scene("cylinder", **SMALL))
    black = build_rig(load_scene("cylinder", overrides={"projector": {**load_scene("cylinder").raw["projector"], "shape": [8, 8], "black_level": 0.05}, "camera": {**load_scene("cylinder").raw["camera"], "shape": [10, 12]}}))
    p = np.zeros(ideal.projector_shape)
    p[3, 4] = 1
    expected = 0.95 * ideal.acquire(p)[0]
    np.testing.assert_allclose(black.acquire(p)[0], expected, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(black.ground_truth()[0].primal(p), expected, rtol=1e-5, atol=1e-7)


def test_bayer_mosaic_demosaics_to_rgb():
    sensor = {"gain_dn": 1000.0, "bayer": "RGGB"}
    size = dict(projector=(8, 8), camera=(40, 48))
    rig = build_rig(load_scene("box", overrides={"sensor": sensor}, **size))
    ideal = build_rig(load_scene("box", **size))
    p = np.ones(rig.projector_shape)
    got, want = rig.acquire(p)[0], ideal.acquire(p)[0]
    assert got.shape == want.shape == (40, 48, 3)
    # demosaicing keeps each channel's mean (a channel swap would move red by ~20 %)
    np.testing.assert_allclose(got.mean(axis=(0, 1)), want.mean(axis=(0, 1)), rtol=0.03)
    # ... but not single pixels at edges
    assert np.abs(got - want).max() > 0.01
