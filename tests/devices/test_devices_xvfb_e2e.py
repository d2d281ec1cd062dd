"""The real display path end to end on a virtual X display (Xvfb).

Projector = a full-screen pygame-ce window on the Xvfb screen, camera = a screen grab
of the same screen, so the true transport is the identity: projector pixel j lights
camera pixel j with value 1 (output_scale 1/255). Brute force through this loop must
recover it exactly. Lag is injected on the camera side (LaggedCamera) to exercise
latency measurement and stale-frame re-acquisition.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from capture.plan import capture
from reflectance6d.errors import ConfigError, DeviceError
from rig.device_rig import DeviceRig
from rig.devices.config import load_rig_config, open_rig, parse_rig_config
from rig.devices.display import DisplayProjector, pattern_to_codes
from rig.devices.fakes import LaggedCamera
from rig.devices.screen_grab import ScreenGrabCamera
from rig.devices.sync import SyncedCamera, SyncedProjector, SyncSettings, SyncState, measure_latency

CONFIG = Path(__file__).resolve().parents[2] / "datasets" / "rigs" / "virtual-screen.yaml"
REGION = (5, 4, 8, 6)  # x, y, w, h: a small patch of the 32×24 screen for the lag tests


def _identity_error(transport, n: int) -> tuple[int, float]:
    """(number of projector pixels whose column is not e_j, max |T - I|)."""
    d = transport.levels[0].matrix.to_dense()[:, :, 0]
    assert d.shape == (n, n)
    wrong = int(np.sum(np.any(np.abs(d - np.eye(n)) > 1e-6, axis=0)))
    return wrong, float(np.abs(d - np.eye(n)).max())


def test_display_is_full_screen_and_pixel_exact(xvfb):
    rng = np.random.default_rng(3)
    with DisplayProjector(channels=3) as proj, ScreenGrabCamera(channels=3) as cam:
        assert proj.shape == xvfb.shape == cam.shape
        for _ in range(3):
            p = rng.integers(0, 256, proj.shape + (3,)) / 255.0
            proj.show(p)
            got = cam.capture()
            np.testing.assert_array_equal(got, pattern_to_codes(p).astype(np.float32))
        # a region: patterns fill it, the rest of the screen stays black
    with DisplayProjector(region=REGION) as proj, ScreenGrabCamera() as cam:
        assert proj.shape == (REGION[3], REGION[2])
        proj.show(np.ones(proj.shape))
        full = cam.capture()[:, :, 0]
        x, y, w, h = REGION
        assert np.all(full[y : y + h, x : x + w] == 255) and full.sum() == 255 * w * h


def test_display_rejects_a_wrong_resolution(xvfb):
    with pytest.raises(ConfigError, match=r"32×24 .*expects shape \[1080, 1920\]"):
        DisplayProjector(shape=(1080, 1920))
    with pytest.raises(ConfigError, match="display=3"):
        DisplayProjector(display=3)


def test_brute_force_through_the_rig_config_recovers_the_identity(xvfb):
    with open_rig(CONFIG) as rig:
        assert rig.projector_shape == (24, 32) and rig.camera_shapes == ((24, 32),)
        result = capture(rig, "brute-force", {"threshold": 0})
        meta = rig.metadata()
    n = 24 * 32
    assert result.frames == n
    t = result.transports[0]
    assert t.levels[0].matrix.nnz == n
    wrong, err = _identity_error(t, n)
    assert wrong == 0 and err == 0.0
    stats = meta["sync"]["stats"]
    assert stats["patterns"] == n + 1  # every pixel + the black frame
    assert stats["stale_frames"] == 0 and stats["unchanged_accepted"] == 0
    assert meta["cameras"][0]["controls"]["exposure"]["state"] == "unsupported"


def test_config_refuses_an_hdr_bracket_for_a_camera_without_exposure(xvfb):
    data = yaml.safe_load(CONFIG.read_text())
    data["exposures_s"] = [0.5, 1.0]
    with pytest.raises(ConfigError, match="cannot set its exposure"):
        open_rig(parse_rig_config(data, path=CONFIG))


@pytest.mark.parametrize("lag", [0.05, 0.15])
def test_latency_is_measured_by_flashing(xvfb, lag):
    with DisplayProjector(region=REGION) as proj:
        cam = LaggedCamera(ScreenGrabCamera(region=REGION), lag)
        try:
            res = measure_latency(proj, cam, flashes=5, settle_s=0.4)
        finally:
            cam.close()
    assert len(res.samples_s) == 5
    # Arrival is timed from when show() returned. The frame is on the Xvfb screen from the
    # first present, one refresh (~16.7 ms) before the confirming present lets show()
    # return, so arrivals lie in [lag - 2 refreshes, lag + a few grab periods + jitter].
    assert min(res.samples_s) >= lag - 0.035 and np.median(res.samples_s) <= lag + 0.03, res.samples_s
    assert lag - 0.035 <= res.latency_s <= lag + 0.06
    assert res.high_level == pytest.approx(255.0) and res.low_level == pytest.approx(0.0)


def _lagged_brute_force(stale_check: bool):
    spikes = lambda k: 0.2 if k % 6 == 5 else 0.02  # noqa: E731 - every 6th capture is 2 patterns late
    with DisplayProjector(region=REGION) as proj:
        cam = LaggedCamera(ScreenGrabCamera(region=REGION), 0.02, lag_for_call=spikes)
        state = SyncState(SyncSettings(latency_s=0.05, stale_check=stale_check, stale_timeout_s=0.6, min_change_dn=0.5))
        rig = DeviceRig(SyncedProjector(proj, state), [SyncedCamera(cam, state)], black_frames=2, output_scale=1 / 255)
        try:
            result = capture(rig, "brute-force", {"threshold": 0})
        finally:
            cam.close()
    return result, state.stats


def test_stale_frames_from_latency_spikes_are_reacquired(xvfb):
    n = REGION[2] * REGION[3]
    result, stats = _lagged_brute_force(stale_check=True)
    wrong, err = _identity_error(result.transports[0], n)
    assert wrong == 0 and err == 0.0
    # roughly every 6th capture call is late and shows the previous pattern
    assert stats.stale_patterns >= n // 8, stats
    assert stats.unchanged_accepted == 0


def test_without_stale_detection_the_same_spikes_corrupt_the_transport(xvfb):
    n = REGION[2] * REGION[3]
    result, stats = _lagged_brute_force(stale_check=False)
    wrong, _ = _identity_error(result.transports[0], n)
    assert stats.stale_frames == 0
    assert wrong >= n // 8  # the late frames stored the previous pixel's image


def test_only_one_projector_window_per_process(xvfb):
    with DisplayProjector():
        with pytest.raises(DeviceError, match="already open"):
            DisplayProjector()
    DisplayProjector().close()  # free again after closing


def test_fixed_block_through_the_rig_config_recovers_the_identity(xvfb):
    """The seed's fixed block scan (Section 3.1) through the same real loop: far fewer
    frames than brute force, the same exact identity."""
    with open_rig(CONFIG) as rig:
        result = capture(rig, "fixed-block", {"block": 8, "threshold": 0.5})
        stats = rig.sync.stats
    n = 24 * 32
    assert result.frames < n // 4
    # label frames repeat patterns and light large areas: none may be mistaken for stale
    assert stats.unchanged_accepted == 0 and stats.stale_frames == 0
    wrong, err = _identity_error(result.transports[0], n)
    assert wrong == 0 and err == 0.0
