"""One contract every Camera implementation passes (the zarr-python pattern).

Each ``Test*`` class below only says how to make its camera (and how to make it drop a
frame); the tests come from ``CameraContract``. Implementations: the in-memory
FakeCamera, the OpenCV backend on an image sequence, the GenICam backend on a fake
harvesters, the gphoto2 backend on a fake python-gphoto2, the screen grab on Xvfb,
and the wrappers (LinearizedCamera, SyncedCamera, LaggedCamera).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from reflectance6d.errors import ConfigError, DeviceError, DeviceTimeoutError
from rig.devices.fake_sdks import FakeGenICamDevice, FakeGPhoto2Camera, FakeHarvester, make_fake_gphoto2
from rig.devices.fakes import FakeCamera, LaggedCamera, gamma_response
from rig.devices.genicam_camera import GenICamCamera
from rig.devices.gphoto2_camera import GPhoto2Camera
from rig.devices.opencv_camera import OpenCVCamera
from rig.devices.radiometry import LinearizedCamera, ResponseCurve
from rig.devices.sync import SyncedCamera, SyncState
from rig.interfaces import Camera

STATES = {"set", "unsupported", "failed"}


def _ramp(shape, channels, lo=0.2, hi=1.0):
    h, w = shape
    e = np.linspace(lo, hi, h * w).reshape(h, w, 1)
    return np.repeat(e, channels, axis=2)


class CameraContract:
    """Subclasses implement make(tmp_path) -> Camera; optionally drop(camera) -> bool."""

    base_exposure_s = 0.01

    def make(self, tmp_path) -> Camera:  # pragma: no cover - abstract
        raise NotImplementedError

    def drop(self, camera) -> bool:
        """Make the next capture time out; False if this implementation cannot."""
        return False

    @pytest.fixture()
    def camera(self, tmp_path):
        cam = self.make(tmp_path)
        yield cam
        cam.close()

    def test_is_a_camera(self, camera):
        assert isinstance(camera, Camera)

    def test_frame_shape_dtype_and_range(self, camera):
        camera.set_exposure(self.base_exposure_s)
        f = camera.capture()
        assert f.shape == tuple(camera.shape) + (camera.channels,)
        assert f.dtype == np.float32 and np.all(np.isfinite(f))
        assert f.min() >= 0 and f.max() <= camera.saturation_dn
        assert camera.channels in (1, 3)

    def test_exposure_round_trip(self, camera):
        for t in (self.base_exposure_s, 2 * self.base_exposure_s):
            camera.set_exposure(t)
            got = camera.exposure_s
            assert got > 0 and abs(math.log(got / t)) <= math.log(1.5), (t, got)

    @pytest.mark.parametrize("bad", [0, -0.01, float("nan"), float("inf"), "fast"])
    def test_rejects_a_bad_exposure_naming_it(self, camera, bad):
        with pytest.raises(ConfigError, match=repr(bad).strip("'") if bad != "fast" else "fast"):
            camera.set_exposure(bad)

    def test_controls_are_reported(self, camera):
        ctl = camera.controls
        for name in ("exposure", "auto_exposure", "white_balance", "gamma"):
            assert name in ctl, sorted(ctl)
        for name, rep in ctl.items():
            assert rep.state in STATES, (name, rep)
            assert isinstance(rep.detail, str) and rep.detail, name

    def test_exposure_scales_the_signal_when_reported_set(self, camera):
        camera.set_exposure(self.base_exposure_s)
        if camera.controls["exposure"].state != "set":
            pytest.skip(f"exposure is {camera.controls['exposure'].state}: {camera.controls['exposure'].detail}")
        t1 = camera.exposure_s
        a = camera.capture().astype(np.float64)
        camera.set_exposure(2 * self.base_exposure_s)
        t2 = camera.exposure_s
        b = camera.capture().astype(np.float64)
        ok = (a > 20) & (b < 0.9 * camera.saturation_dn)
        assert ok.sum() > 10
        assert np.median(b[ok] / a[ok]) == pytest.approx(t2 / t1, rel=0.05)

    def test_timestamps_and_ids_advance(self, camera):
        camera.set_exposure(self.base_exposure_s)
        times, ids = [], []
        for _ in range(3):
            camera.capture()
            times.append(camera.last_frame_time_s)
            ids.append(camera.last_frame_id)
        assert all(t is not None for t in times) and times == sorted(times)
        assert len(set(ids)) == 3

    def test_dropped_frame_raises_a_timeout(self, camera):
        if not self.drop(camera):
            pytest.skip("this implementation cannot be made to drop a frame")
        with pytest.raises(DeviceTimeoutError):
            camera.capture()
        camera.capture()  # and the next frame arrives again

    def test_closed_camera_refuses_to_capture(self, tmp_path):
        cam = self.make(tmp_path)
        cam.close()
        with pytest.raises(DeviceError):
            cam.capture()
        cam.close()  # idempotent


# --------------------------------------------------------------------------- cameras


class TestFakeCamera(CameraContract):
    def make(self, tmp_path):
        return FakeCamera((12, 16), 1, light=lambda: _ramp((12, 16), 1), gain_dn=20000, bits=12)

    def drop(self, camera):
        camera.fail_next = 1
        return True


class TestLinearizedCamera(CameraContract):
    def make(self, tmp_path):
        resp = gamma_response(2.2, 255)
        cam = FakeCamera((12, 16), 3, light=lambda: _ramp((12, 16), 3), gain_dn=8000, response=resp, bits=8)
        table = 255.0 * (np.arange(256) / 255.0) ** 2.2
        return LinearizedCamera(cam, ResponseCurve(table[:, None].repeat(3, axis=1), "exact"))

    def drop(self, camera):
        camera.camera.fail_next = 1
        return True


class TestSyncedCamera(CameraContract):
    def make(self, tmp_path):
        return SyncedCamera(FakeCamera((12, 16), 1, light=lambda: _ramp((12, 16), 1), gain_dn=20000), SyncState())

    def drop(self, camera):
        camera.camera.fail_next = 3  # more than capture_retries=2: the drop surfaces
        return True


class TestLaggedCamera(CameraContract):
    def make(self, tmp_path):
        return LaggedCamera(FakeCamera((12, 16), 1, light=lambda: _ramp((12, 16), 1), gain_dn=20000), 0.01)


class TestOpenCVImageSequence(CameraContract):
    def make(self, tmp_path):
        rng = np.random.default_rng(0)
        for k in range(12):
            img = rng.integers(0, 4096, (10, 14), dtype=np.uint16)
            assert cv2.imwrite(str(tmp_path / f"frame_{k:03d}.png"), img)
        return OpenCVCamera(source=str(tmp_path / "frame_%03d.png"), channels=1, bits=12)


class TestGenICamOnFakeHarvesters(CameraContract):
    def make(self, tmp_path):
        self.dev = FakeGenICamDevice("21A07", (12, 16), light=lambda: _ramp((12, 16), 1), gain_dn=2e5)
        return GenICamCamera(cti="/opt/fake/Producer.cti", serial="21A07", pixel_format="Mono12",
                             harvester_factory=lambda: FakeHarvester([FakeGenICamDevice("0001"), self.dev]))

    def drop(self, camera):
        self.dev.drop_next = 1
        return True


class TestGPhoto2OnFakeLibgphoto2(CameraContract):
    base_exposure_s = 1 / 60

    def make(self, tmp_path):
        self.dslr = FakeGPhoto2Camera("0420123", (10, 14), light=lambda: _ramp((10, 14), 3), gain_dn=8000)
        return GPhoto2Camera(gp=make_fake_gphoto2([self.dslr]), exposure_s=1 / 60)

    def drop(self, camera):
        self.dslr.fail_next_timeout = 1
        return True


class TestScreenGrabOnXvfb(CameraContract):
    @pytest.fixture()
    def camera(self, xvfb):
        from rig.devices.screen_grab import ScreenGrabCamera

        cam = ScreenGrabCamera(x11_display=xvfb.display, channels=3)
        yield cam
        cam.close()

    @pytest.fixture()
    def tmp_path(self, xvfb, tmp_path):  # make() needs the display
        self._display = xvfb.display
        return tmp_path

    def make(self, tmp_path):
        from rig.devices.screen_grab import ScreenGrabCamera

        return ScreenGrabCamera(x11_display=self._display)
