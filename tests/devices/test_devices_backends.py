"""Backend-specific behaviour beyond the shared contract: OpenCV image sequences in a
capture loop, GenICam node handling, gphoto2 shutter speeds and camera selection."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from capture.plan import capture
from reflectance6d.errors import ConfigError, DeviceError, DeviceTimeoutError
from rig.device_rig import DeviceRig
from rig.devices.fake_sdks import FakeGenICamDevice, FakeGPhoto2Camera, FakeHarvester, make_fake_gphoto2
from rig.devices.fakes import FakeCamera, FakeProjector
from rig.devices.genicam_camera import GenICamCamera
from rig.devices.gphoto2_camera import GPhoto2Camera, parse_shutter_speed
from rig.devices.opencv_camera import OpenCVCamera
from rig.interfaces import Camera

# ------------------------------------------------------------------------------ OpenCV


def test_opencv_sequence_returns_the_written_frames_in_order(tmp_path):
    rng = np.random.default_rng(1)
    rgb = [rng.integers(0, 256, (6, 9, 3), dtype=np.uint8) for _ in range(4)]
    for k, im in enumerate(rgb):
        cv2.imwrite(str(tmp_path / f"c_{k:02d}.png"), cv2.cvtColor(im, cv2.COLOR_RGB2BGR))
    cam = OpenCVCamera(source=str(tmp_path / "c_%02d.png"), channels=3)
    assert cam.shape == (6, 9) and cam.saturation_dn == 255
    for im in rgb:
        np.testing.assert_array_equal(cam.capture(), im.astype(np.float32))  # RGB order, exact
    with pytest.raises(DeviceError, match="ended after 4 frame"):
        cam.capture()
    cam.close()
    looped = OpenCVCamera(source=str(tmp_path / "c_%02d.png"), channels=3, loop=True)
    frames = [looped.capture() for _ in range(6)]
    np.testing.assert_array_equal(frames[4], rgb[0].astype(np.float32))
    looped.close()


def test_opencv_rejects_a_missing_source_and_bad_settings(tmp_path):
    with pytest.raises(DeviceError, match="could not open"):
        OpenCVCamera(source=str(tmp_path / "none_%03d.png"))
    with pytest.raises(ConfigError, match="api='firewire'"):
        OpenCVCamera(source=0, api="firewire")


class _Recorder(Camera):
    """Saves every frame a camera returns as a 16-bit PNG, in capture order."""

    def __init__(self, cam, folder):
        self.cam, self.folder, self.n = cam, folder, 0

    shape = property(lambda self: self.cam.shape)
    channels = property(lambda self: self.cam.channels)
    saturation_dn = property(lambda self: self.cam.saturation_dn)
    exposure_s = property(lambda self: self.cam.exposure_s)

    def set_exposure(self, seconds):
        self.cam.set_exposure(seconds)

    def capture(self):
        f = self.cam.capture()
        assert cv2.imwrite(str(self.folder / f"f_{self.n:05d}.png"), f[:, :, 0].astype(np.uint16))
        self.n += 1
        return f


def test_brute_force_replayed_from_an_image_sequence_gives_the_same_transport(tmp_path):
    """Record a brute-force capture of a simulated 12-bit camera as a PNG sequence, then
    capture again with the OpenCV backend reading that sequence: identical transport."""
    hp, wp = 4, 6
    proj = FakeProjector((hp, wp), bits=None)
    rng = np.random.default_rng(5)
    gainmap = rng.uniform(0.3, 1.0, (hp, wp, 1))

    def light():  # camera = projector grid, each camera pixel sees its pixel and a dim neighbour
        e = proj.emitted() * gainmap
        return e + 0.25 * np.roll(e, 1, axis=1)

    cam = FakeCamera((hp, wp), 1, light=light, gain_dn=3000.0, bits=12, dark_dn=40.0)
    rec = _Recorder(cam, tmp_path)
    first = capture(DeviceRig(proj, [rec], exposures_s=(1.0,), black_frames=2), "brute-force", {"threshold": 0})
    assert rec.n == 2 + hp * wp
    seq = OpenCVCamera(source=str(tmp_path / "f_%05d.png"), channels=1, bits=12)
    replay = capture(DeviceRig(FakeProjector((hp, wp)), [seq], exposures_s=(1.0,), black_frames=2), "brute-force", {"threshold": 0})
    a = first.transports[0].levels[0].matrix.to_dense()
    b = replay.transports[0].levels[0].matrix.to_dense()
    np.testing.assert_array_equal(a, b)
    # and both are the true transport: (1 + 0.25 neighbour) x gain x 3000 DN/s, dark removed
    truth = np.zeros((hp * wp, hp * wp))
    for j in range(hp * wp):
        y, x = divmod(j, wp)
        truth[j, j] += 3000 * gainmap[y, x, 0]
        truth[y * wp + (x + 1) % wp, j] += 0.25 * 3000 * gainmap[y, x, 0]
    np.testing.assert_allclose(b[:, :, 0], truth, atol=0.51)  # 12-bit rounding of each frame
    seq.close()


# ----------------------------------------------------------------------------- GenICam


def _genicam(dev, **kw):
    return GenICamCamera(cti="/opt/fake/P.cti", harvester_factory=lambda: FakeHarvester([dev]), **kw)


def test_genicam_switches_automatics_off_and_is_linear():
    light = np.linspace(0.1, 1.0, 12 * 16).reshape(12, 16, 1)
    dev = FakeGenICamDevice("S1", (12, 16), light=lambda: light, gain_dn=1e5)
    cam = _genicam(dev, serial="S1", pixel_format="Mono12", exposure_s=0.02, gain_db=0.0)
    n = dev.nodes
    assert (n.ExposureAuto.value, n.GainAuto.value, n.GammaEnable.value) == ("Off", "Off", False)
    assert (n.TriggerMode.value, n.TriggerSource.value, n.PixelFormat.value) == ("On", "Software", "Mono12")
    assert n.ExposureTime.value == pytest.approx(20000.0) and cam.saturation_dn == 4095
    np.testing.assert_array_equal(cam.capture(), np.rint(light * 0.02 * 1e5).astype(np.float32))
    cam.close()
    assert dev.acquiring is False


def test_genicam_without_gamma_enable_sets_gamma_one_and_reports_missing_nodes():
    dev = FakeGenICamDevice("S2", has_gamma_enable=False, color=True)
    cam = _genicam(dev, pixel_format="RGB8")
    assert dev.nodes.Gamma.value == 1.0 and dev.nodes.BalanceWhiteAuto.value == "Off"
    assert cam.channels == 3 and cam.saturation_dn == 255
    assert cam.controls["lut"].state == "unsupported" and "LUTEnable" in cam.controls["lut"].detail
    cam.close()


def test_genicam_selects_by_serial_and_names_the_missing_one():
    devs = [FakeGenICamDevice("A"), FakeGenICamDevice("B")]
    cam = GenICamCamera(cti="/x.cti", serial="B", harvester_factory=lambda: FakeHarvester(devs))
    assert devs[1].acquiring and not devs[0].acquiring
    cam.close()
    with pytest.raises(DeviceError, match=r"serial 'C'.*\['A', 'B'\]"):
        GenICamCamera(cti="/x.cti", serial="C", harvester_factory=lambda: FakeHarvester(devs))
    with pytest.raises(ConfigError, match="pixel_format='Mono9'"):
        GenICamCamera(cti="/x.cti", pixel_format="Mono9", harvester_factory=lambda: FakeHarvester(devs))
    with pytest.raises(DeviceError, match="rejected|failed"):  # exposure outside the camera's range
        _genicam(FakeGenICamDevice("D"), exposure_s=100.0)


# ----------------------------------------------------------------------------- gphoto2


@pytest.mark.parametrize("text, seconds", [("1/250", 0.004), ("0.3", 0.3), ("2.5s", 2.5), ('30"', 30.0),
                                           ("1", 1.0), ("bulb", None), ("auto", None)])
def test_parse_shutter_speed(text, seconds):
    got = parse_shutter_speed(text)
    assert got == (pytest.approx(seconds) if seconds is not None else None)


def test_gphoto2_uses_the_nearest_shutter_speed_and_reports_it():
    dslr = FakeGPhoto2Camera("X1", light=lambda: np.full((16, 24, 3), 1.0), gain_dn=3000)
    cam = GPhoto2Camera(gp=make_fake_gphoto2([dslr]), exposure_s=0.01, iso=100)
    assert dslr.values["autoexposuremode"] == "Manual" and dslr.values["whitebalance"] == "Daylight"
    assert dslr.values["capturetarget"] == "Internal RAM"
    assert cam.exposure_s == pytest.approx(1 / 125)  # 0.01 s: 1/125 is nearer in log time than 1/60
    assert dslr.values["shutterspeed"] == "1/125"
    assert "1/125" in cam.controls["exposure"].detail
    np.testing.assert_array_equal(cam.capture(), np.full((16, 24, 3), round(3000 / 125), np.float32))
    assert dslr.files == {}  # deleted from the camera after download
    cam.close()


def test_gphoto2_reports_a_mode_dial_it_cannot_turn():
    dslr = FakeGPhoto2Camera("X2", mode_settable=False)
    cam = GPhoto2Camera(gp=make_fake_gphoto2([dslr]))
    rep = cam.controls["auto_exposure"]
    assert rep.state == "failed" and "dial" in rep.detail
    assert cam.controls["gamma"].state == "unsupported"  # JPEG
    cam.close()


def test_gphoto2_selects_by_serial_and_refuses_ambiguity():
    a = FakeGPhoto2Camera("A1", port="usb:001,002")
    b = FakeGPhoto2Camera("B2", port="usb:001,003")
    gp = make_fake_gphoto2([a, b])
    with pytest.raises(ConfigError, match="several gphoto2 cameras"):
        GPhoto2Camera(gp=gp)
    cam = GPhoto2Camera(gp=gp, serial="B2")
    shots = b.shots
    cam.capture()
    assert b.shots == shots + 1 and a.shots == 0
    cam.close()
    with pytest.raises(DeviceError, match="serial 'Z9'"):
        GPhoto2Camera(gp=gp, serial="Z9")
    cam = GPhoto2Camera(gp=make_fake_gphoto2([b]), port="usb:001,003")
    b.fail_next_timeout = 1
    with pytest.raises(DeviceTimeoutError):
        cam.capture()
    cam.close()
