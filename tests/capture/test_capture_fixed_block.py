"""Fixed block pattern scan: frame counts, exact direct transport, label repair, camera arrays."""

import numpy as np
import pytest

from capture.fixed_block import FixedBlockSettings, frame_count
from capture.plan import capture
from capture.scoring import energy_ratio, primal_error
from capture_synthetic import synthetic_rig


def test_frame_count_of_the_seed_mirror_array_capture():
    # 8x8 blocks on a 1024x768 projector: 64 scan + 4 grids x 20 SECDED bits = 144 (the seed's count)
    c = frame_count((768, 1024))
    assert (c["scan"], c["label_bits"], c["labels"], c["total"]) == (64, 20, 80, 144)
    assert frame_count((604, 864))["total"] == 144
    assert frame_count((256, 256))["total"] == 64 + 4 * 16


@pytest.mark.parametrize("blur", [0.35, 0.6])
def test_direct_scene_is_recovered_exactly_for_a_camera_array(blur):
    rig = synthetic_rig((64, 64), [(48, 64), (40, 56)], blur_sigma=blur)
    res = capture(rig, "fixed-block")
    assert res.frames == frame_count((64, 64))["total"]
    for est, truth in zip(res.transports, rig.ground_truth()):
        a = est.to_full(dtype=np.float64).channel(0)
        b = truth.to_full(dtype=np.float64).channel(0)
        assert abs(a - b).max() < 1e-6
        assert est.meta["labels_rejected"] == 0


def test_shifted_grids_fix_pixels_near_block_edges():
    rig = synthetic_rig((64, 64), [(48, 64)], blur_sigma=0.6)
    truth = rig.ground_truth()[0]
    one = capture(rig, "fixed-block", {"shifted_grids": False}).transports[0]
    four = capture(rig, "fixed-block").transports[0]
    assert primal_error(four, truth) < 1e-6
    assert primal_error(one, truth) > 0.01  # spill-over across block edges is mislabelled


class _CorruptingRig:
    """Wraps a rig and flips label bits of chosen camera pixels in chosen label frames."""

    def __init__(self, rig, n_scan, flips):
        self.rig, self.n_scan, self.flips, self.frame = rig, n_scan, flips, 0
        self.projector_shape, self.camera_shapes, self.channels = rig.projector_shape, rig.camera_shapes, rig.channels
        self._flood = None

    def noise_sigma(self):
        return self.rig.noise_sigma()

    def acquire(self, pattern):
        frames = [f.copy() for f in self.rig.acquire(pattern)]
        if self._flood is None:
            self._flood = [f * 0 for f in frames]
        if self.frame < self.n_scan:
            for acc, f in zip(self._flood, frames):
                acc += f
        else:
            label_frame = self.frame - self.n_scan
            for (y, x), frames_to_flip in self.flips.items():
                if label_frame in frames_to_flip:
                    f, flood = frames[0], self._flood[0]
                    f[y, x] = flood[y, x] - f[y, x]  # bit 1 -> 0, 0 -> 1
        self.frame += 1
        return frames


def test_label_bits_corrupted_on_purpose_are_repaired_or_rejected():
    rig = synthetic_rig((64, 64), [(48, 64)], blur_sigma=0.35, radius=1)
    truth = rig.ground_truth()[0].to_full(dtype=np.float64).channel(0)
    counts = frame_count((64, 64))
    n = counts["label_bits"]
    lit_rows = np.flatnonzero(np.diff(truth.indptr) > 0)
    rng = np.random.default_rng(5)
    rows = rng.choice(lit_rows, 40, replace=False)
    single, double = rows[:20], rows[20:]
    flips = {}
    for r in single:  # one bit of every grid's word: each grid corrects it
        flips[divmod(int(r), 64)] = {g * n + int(rng.integers(n)) for g in range(4)}
    for r in double:  # two bits of every grid's word: every grid rejects, nothing mislabelled
        flips[divmod(int(r), 64)] = {g * n + b for g in range(4) for b in rng.choice(n, 2, replace=False)}
    res = capture(_CorruptingRig(rig, counts["scan"], flips), "fixed-block")
    est = res.transports[0].to_full(dtype=np.float64).channel(0)
    assert res.transports[0].meta["labels_corrected"] >= 20
    assert res.transports[0].meta["labels_rejected"] == 20
    for r in single:
        assert abs(est[[r]] - truth[[r]]).max() < 1e-6
    for r in double:
        assert est[[r]].nnz == 0  # rejected, not written into a wrong block
    others = np.setdiff1d(np.arange(truth.shape[0]), rows)
    assert abs(est[others] - truth[others]).max() < 1e-6


def test_noisy_scan_keeps_energy_and_thresholds_noise():
    from rig.sim.sensor import SensorModel

    rig = synthetic_rig((32, 32), [(24, 32)], blur_sigma=0.4, sensor=SensorModel(gain_dn=1000.0, read_noise_dn=0.5))
    truth = rig.ground_truth()[0]
    res = capture(rig, "fixed-block", {"block": 4})
    est = res.transports[0]
    assert abs(energy_ratio(est, truth)[0] - 1) < 0.02
    assert primal_error(est, truth) < 0.05
    assert est.nnz < 3 * truth.nnz  # noise below the threshold is dropped


def test_settings_are_validated():
    from reflectance6d.errors import ConfigError

    with pytest.raises(ConfigError, match="block=1"):
        FixedBlockSettings(block=1)
    with pytest.raises(ConfigError, match="larger than the projector"):
        capture(synthetic_rig((8, 8), [(6, 8)]), "fixed-block", {"block": 16})
