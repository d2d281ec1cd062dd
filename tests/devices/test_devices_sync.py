"""Synchronisation on in-memory devices (no X server needed): latency, stale, early,
duplicated and dropped frames, with a noisy camera."""

from __future__ import annotations

import time

import numpy as np
import pytest

from capture.plan import capture
from reflectance6d.errors import DeviceError
from rig.device_rig import DeviceRig
from rig.devices.base import DeviceCamera
from rig.devices.fakes import FakeCamera, FakeProjector, LaggedCamera
from rig.devices.sync import (
    SyncedCamera,
    SyncedProjector,
    SyncSettings,
    SyncState,
    frames_differ,
    measure_latency,
)

SHAPE = (4, 6)
N = SHAPE[0] * SHAPE[1]
GAIN = 2000.0


def _scene(read_noise=2.0, seed=0):
    """Projector pixel j lights camera pixel j (gain 2000 DN/s) over a 100 DN dark level."""
    proj = FakeProjector(SHAPE, bits=None)
    cam = FakeCamera(SHAPE, 1, light=proj.emitted, gain_dn=GAIN, bits=12, dark_dn=100.0,
                     read_noise_dn=read_noise, rng=np.random.default_rng(seed))
    return proj, cam


def _columns_wrong(transport, tol):
    d = transport.levels[0].matrix.to_dense()[:, :, 0]
    return int(np.sum(np.any(np.abs(d - GAIN * np.eye(N)) > tol, axis=0)))


def _lagged_capture(stale_check):
    proj, cam = _scene()
    lagged = LaggedCamera(cam, 0.005, lag_for_call=lambda k: 0.06 if k % 5 == 4 else 0.005, period_s=0.002)
    state = SyncState(SyncSettings(latency_s=0.02, stale_check=stale_check, stale_timeout_s=0.5))
    rig = DeviceRig(SyncedProjector(proj, state), [SyncedCamera(lagged, state)], black_frames=4)
    try:
        res = capture(rig, "brute-force", {"threshold": 0})
    finally:
        lagged.close()
    return res, state.stats


def test_noisy_stale_frames_are_detected_and_reacquired():
    res, stats = _lagged_capture(stale_check=True)
    # 2 DN read noise per frame, black frame averaged over 4: noise of an entry ~2.3 DN
    assert _columns_wrong(res.transports[0], tol=15.0) == 0
    assert stats.stale_patterns >= N // 7 and stats.stale_frames >= stats.stale_patterns
    assert stats.unchanged_accepted == 0


def test_the_same_spikes_without_detection_store_stale_columns():
    res, stats = _lagged_capture(stale_check=False)
    assert stats.stale_frames == 0
    assert _columns_wrong(res.transports[0], tol=15.0) >= N // 7


class _QueuedCamera(DeviceCamera):
    """Returns the frame captured at the previous call first (a one-deep webcam queue),
    with its true (old) timestamp; optionally repeats each frame id once."""

    def __init__(self, cam, *, repeat_ids=False):
        super().__init__()
        self.cam, self.repeat_ids = cam, repeat_ids
        self._queued = None
        self._id = 0
        self._report("exposure", "set", "passed through")

    shape = property(lambda self: self.cam.shape)
    channels = property(lambda self: self.cam.channels)
    saturation_dn = property(lambda self: self.cam.saturation_dn)
    exposure_s = property(lambda self: self.cam.exposure_s)

    def set_exposure(self, seconds):
        self.cam.set_exposure(seconds)

    def capture(self):
        t = time.monotonic()
        new = (t, self.cam.capture())
        old, self._queued = self._queued or new, new
        if self.repeat_ids:
            self._id += 1
            self.last_frame_id = (self._id + 1) // 2  # every id comes twice
        self.last_frame_time_s = old[0]
        return old[1]


def test_early_frames_are_rejected_by_their_timestamp():
    proj, cam = _scene(read_noise=0.0)
    state = SyncState(SyncSettings(latency_s=0.001))
    rig = DeviceRig(SyncedProjector(proj, state), [SyncedCamera(_QueuedCamera(cam), state)], black_frames=2)
    res = capture(rig, "brute-force", {"threshold": 0})
    assert _columns_wrong(res.transports[0], tol=0.6) == 0
    assert state.stats.early_frames >= N  # the queued frame of every pattern was older than the change
    assert state.stats.stale_frames == 0


def test_duplicated_frame_ids_are_reacquired():
    proj, cam = _scene(read_noise=0.0)
    state = SyncState(SyncSettings(latency_s=0.0, stale_check=False))
    sc = SyncedCamera(_QueuedCamera(cam, repeat_ids=True), state)
    sc.capture()  # id 0
    sc.capture()  # id 0 again → skipped, id 1 taken
    assert state.stats.duplicate_frames == 1


def test_dropped_frames_are_retried():
    proj, cam = _scene(read_noise=0.0)
    state = SyncState(SyncSettings(capture_retries=2))
    sc = SyncedCamera(cam, state)
    cam.fail_next = 2
    assert sc.capture().shape == SHAPE + (1,)
    assert state.stats.dropped_frames == 2


def test_an_invisible_pattern_change_is_accepted_after_the_timeout():
    proj = FakeProjector(SHAPE)
    cam = FakeCamera(SHAPE, 1, light=lambda: np.ones(SHAPE + (1,)), gain_dn=GAIN, bits=12)  # sees no projector
    state = SyncState(SyncSettings(latency_s=0.0, stale_timeout_s=0.15))
    sp, sc = SyncedProjector(proj, state), SyncedCamera(cam, state)
    sp.show(np.zeros(SHAPE))
    sc.capture()
    sp.show(np.ones(SHAPE))
    t0 = time.monotonic()
    sc.capture()
    assert 0.14 <= time.monotonic() - t0 < 0.5
    assert state.stats.unchanged_accepted == 1 and state.stats.stale_frames == 0
    sp.show(np.ones(SHAPE))  # the same pattern again: no new generation, no wait
    assert state.stats.patterns == 2


def test_synced_projector_waits_the_latency():
    proj = FakeProjector(SHAPE)
    state = SyncState(SyncSettings(latency_s=0.05, settle_s=0.02))
    sp = SyncedProjector(proj, state)
    t0 = time.monotonic()
    sp.show(np.ones(SHAPE))
    assert time.monotonic() - t0 >= 0.069
    assert state.stats.wait_s == pytest.approx(0.07, abs=0.01)


@pytest.mark.parametrize("lag", [0.03, 0.1])
def test_latency_measurement_on_a_lagging_camera(lag):
    proj, cam = _scene(read_noise=1.0)
    cam.set_exposure(0.5)  # 1000 DN between black and white
    lagged = LaggedCamera(cam, lag, period_s=0.002)
    try:
        res = measure_latency(proj, lagged, flashes=4, settle_s=lag + 0.1)
    finally:
        lagged.close()
    # FakeProjector changes at once, so an arrival is the lag plus a grab period or two
    # (plus scheduling jitter of the grab thread on a loaded machine: hence the max bound)
    assert min(res.samples_s) >= lag and np.median(res.samples_s) <= lag + 0.02, res.samples_s
    assert max(res.samples_s) <= lag + 0.06 and res.latency_s == max(res.samples_s)
    assert res.high_level - res.low_level == pytest.approx(GAIN * 0.5 * 1.0 * 1.0, rel=0.02)


def test_latency_measurement_refuses_a_camera_that_does_not_see_the_projector():
    proj = FakeProjector(SHAPE)
    cam = FakeCamera(SHAPE, 1, light=lambda: np.ones(SHAPE + (1,)), gain_dn=GAIN)
    with pytest.raises(DeviceError, match="barely sees the projector"):
        measure_latency(proj, cam, settle_s=0.01)


def test_frames_differ_counts_pixels_over_the_threshold():
    a = np.zeros((3, 4, 1))
    b = a.copy()
    b[1, 2] = 5.0
    assert frames_differ(a, b, threshold_dn=4.0) and not frames_differ(a, b, threshold_dn=5.0)
    assert not frames_differ(a, b, threshold_dn=1.0, min_pixels=2)
