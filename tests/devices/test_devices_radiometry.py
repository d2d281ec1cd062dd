"""Radiometric calibration against simulated devices whose curves are known exactly.

Stated tolerances (measured margins are in docs/real-devices.md):
- camera response, noise-free 8-bit camera, exposure series of 11 doublings:
  Debevec within 1.5 % (Robertson 3 %) of the true inverse curve over codes 10..250;
  with 0.5 DN read noise (before the tone curve), within 4 % over codes 64..250
- HDR merge after linearisation: every pixel of a 3-decade scene (irradiance > 0.1)
  within 4 % of the true irradiance (one common scale); without it, > 10 % median error
- projector gamma 2.2 recovered within 0.03; after inversion, acquire(v)/acquire(1) = v
  within 0.0045 for v in [0.05, 1] (the 8-bit drive quantisation bound)
"""

from __future__ import annotations

import numpy as np
import pytest

from reflectance6d.errors import CalibrationError, ShapeError
from rig.device_rig import DeviceRig
from rig.devices.fakes import FakeCamera, FakeProjector, gamma_response, srgb_response
from rig.devices.radiometry import (
    LinearizedCamera,
    LinearizedProjector,
    ProjectorResponse,
    ResponseCurve,
    calibrate_response,
    measure_projector_response,
    measure_run_levels,
)
from rig.hdr import merge_linear_hdr

H, W = 48, 64
SERIES_S = [1e-4 * 2**k for k in range(11)]
BRACKET_S = [1e-3, 4e-3, 1.6e-2, 6.4e-2]
CURVES = {"gamma-2.2": gamma_response(2.2, 255.0), "srgb": srgb_response(255.0)}


def _scene(seed=1):
    rng = np.random.default_rng(seed)
    return np.logspace(-2, 1, H * W)[rng.permutation(H * W)].reshape(H, W, 1)  # 3 decades


def _true_inverse(curve):
    x = np.linspace(0.0, 255.0, 400001)
    return np.interp(np.arange(256.0), curve(x), x)


def _camera(curve, irradiance, *, read_noise=0.0, channels=1, seed=2):
    e = np.repeat(irradiance, channels, axis=2)
    return FakeCamera((H, W), channels, light=lambda: e, gain_dn=1000.0, response=curve, bits=8,
                      read_noise_dn=read_noise, rng=np.random.default_rng(seed))


def _series(cam, times):
    out = []
    for t in times:
        cam.set_exposure(t)
        out.append(cam.capture())
    return out


def _curve_error(rc, truth, lo, hi=250, channel=0):
    z = np.arange(256)
    mid = (z >= 20) & (z <= 230)
    scale = np.median(truth[mid] / rc.table[mid, channel])  # the curve is known up to scale
    sel = (z >= lo) & (z <= hi)
    return np.abs(rc.table[sel, channel] * scale / truth[sel] - 1.0).max()


@pytest.mark.parametrize("curve_name", sorted(CURVES))
@pytest.mark.parametrize("method, tol", [("debevec", 0.015), ("robertson", 0.03)])
def test_response_curve_is_recovered(curve_name, method, tol):
    curve = CURVES[curve_name]
    cam = _camera(curve, _scene())
    rc = calibrate_response(_series(cam, SERIES_S), SERIES_S, method=method)
    assert rc.levels == 256 and rc.channels == 1 and rc.table[-1, 0] == 255.0
    assert np.all(np.diff(rc.table[:, 0]) >= 0)
    assert _curve_error(rc, _true_inverse(curve), lo=10) < tol


def test_response_curve_with_read_noise_and_colour():
    curve = CURVES["gamma-2.2"]
    cam = _camera(curve, _scene(), read_noise=0.5, channels=3)
    rc = calibrate_response(_series(cam, SERIES_S), SERIES_S, method="debevec")
    assert rc.channels == 3
    truth = _true_inverse(curve)
    for k in range(3):
        assert _curve_error(rc, truth, lo=64, channel=k) < 0.04


@pytest.mark.parametrize("method", ["debevec", "robertson"])
def test_hdr_merge_is_linear_after_the_response_curve(method):
    e = _scene()
    curve = CURVES["srgb"]
    cam = _camera(curve, e)
    rc = calibrate_response(_series(cam, SERIES_S), SERIES_S, method=method)
    lin = LinearizedCamera(cam, rc)
    merged = merge_linear_hdr(_series(lin, BRACKET_S), BRACKET_S, saturation_dn=lin.saturation_dn)[..., 0]
    raw = merge_linear_hdr(_series(cam, BRACKET_S), BRACKET_S, saturation_dn=cam.saturation_dn)[..., 0]
    bright = e[..., 0] > 0.1
    ratio = merged[bright] / e[bright, 0]
    err = np.abs(ratio / np.median(ratio) - 1.0)
    assert err.max() < 0.04
    raw_ratio = raw[bright] / e[bright, 0]
    assert np.median(np.abs(raw_ratio / np.median(raw_ratio) - 1.0)) > 0.10  # the test can fail


def test_response_curve_files_round_trip(tmp_path):
    rc = ResponseCurve(np.sqrt(np.arange(256.0))[:, None] * np.sqrt(255.0), "test")
    rc.save(tmp_path / "cam.npz")
    back = ResponseCurve.load(tmp_path / "cam.npz")
    np.testing.assert_array_equal(back.table, rc.table)
    assert back.method == "test"
    ProjectorResponse(np.linspace(0, 1, 5), np.linspace(0, 1, 5) ** 2, 2.0).save(tmp_path / "proj.npz")
    with pytest.raises(CalibrationError, match="not a camera-response file"):
        ResponseCurve.load(tmp_path / "proj.npz")
    with pytest.raises(CalibrationError, match="non-decreasing"):
        ResponseCurve(np.array([0.0, 2.0, 1.0]))
    with pytest.raises(ShapeError, match="8-bit codes"):
        calibrate_response([np.full((4, 4, 1), 300.0), np.zeros((4, 4, 1))], [0.1, 0.2])
    with pytest.raises(CalibrationError, match="distinct"):
        calibrate_response([np.zeros((4, 4, 1))] * 2, [0.1, 0.1])


def _projector_rig(gamma=2.2, black=0.02, ambient=0.01):
    shape = (12, 16)
    proj = FakeProjector(shape, gamma=gamma, black_level=black, bits=8)
    albedo = np.random.default_rng(4).uniform(0.5, 1.0, shape + (1,))
    cam = FakeCamera(shape, 1, light=lambda: albedo * (proj.emitted() + ambient), gain_dn=30000.0, bits=16)
    return proj, DeviceRig(proj, [cam], exposures_s=(1.0,), black_frames=2, output_scale=1 / 30000.0)


def test_projector_gamma_is_measured_and_inverted():
    proj, rig = _projector_rig()
    pr = measure_projector_response(rig, levels=17)
    assert pr.gamma == pytest.approx(2.2, abs=0.03)
    q = np.rint(pr.drive * 255) / 255  # the display quantises drive values to 8 bits
    np.testing.assert_allclose(pr.response[:, 0], q**2.2, atol=0.002)
    lin_rig = DeviceRig(LinearizedProjector(proj, pr), rig.cameras, exposures_s=(1.0,), black_frames=2,
                        output_scale=rig.output_scale)
    white = lin_rig.acquire(np.ones(proj.shape))[0]
    # residual = 8-bit drive quantisation: half a step times the slope γ·d^(γ−1) ≤ 2.2/510
    for v in np.linspace(0.05, 1.0, 20):
        got = float(np.median(lin_rig.acquire(np.full(proj.shape, v))[0] / white))
        assert got == pytest.approx(v, abs=0.0045), v
    raw = float(np.median(rig.acquire(np.full(proj.shape, 0.5))[0] / white))
    assert abs(raw - 0.5) > 0.2  # uncorrected: 0.5**2.2 ≈ 0.22


def test_run_levels_separate_projector_black_from_ambient():
    proj, rig = _projector_rig(black=0.02, ambient=0.01)
    lv = measure_run_levels(rig, blank=proj.covered)
    med_albedo = float(np.median(rig.cameras[0]._light() / (proj.emitted() + 0.01)))  # noqa: SLF001
    # black = albedo·(black + ambient), ambient = albedo·ambient, white = albedo·(1 − black)
    assert lv.black[0] == pytest.approx(0.03 * med_albedo, rel=0.01)
    assert lv.ambient[0] == pytest.approx(0.01 * med_albedo, rel=0.01)
    assert lv.projector_black[0] == pytest.approx(0.02 * med_albedo, rel=0.02)
    assert lv.white[0] == pytest.approx(0.98 * med_albedo, rel=0.01)
    assert lv.contrast[0] == pytest.approx((0.98 + 0.03) / 0.03, rel=0.02)
    assert measure_run_levels(rig).ambient is None
