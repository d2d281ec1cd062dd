"""Neighbour-informed child prediction (AdaptiveSettings.predict_children): exact against
ground truth where predictions fail (verification and repair), frame counts within the
issue's 1.5 x (4 log4(pq) + 1) on direct-only scenes with small footprints."""

import numpy as np
import pytest

from capture.adaptive import AdaptivePlan, AdaptiveSettings
from capture.plan import capture, get_method
from capture.scoring import dual_error, energy_ratio
from capture_synthetic import capture_and_replay, direct_matrix, synthetic_rig
from reflectance6d.transport import SparseTransport, Transport
from rig.sim.transport_rig import rig_from_transports


def _max_abs_error(est: Transport, truth: Transport) -> float:
    a, b = est.to_full(dtype=np.float64), truth.to_full(dtype=np.float64)
    return max(float(abs(a.channel(c) - b.channel(c)).max()) for c in range(b.channels))


def _run(rig, hierarchical=True, **settings) -> AdaptivePlan:
    plan = AdaptivePlan(rig.projector_shape, rig.camera_shapes, rig.channels, AdaptiveSettings(**settings),
                        hierarchical=hierarchical)
    while (p := plan.next_pattern()) is not None:
        plan.observe(rig.acquire(p))
    return plan


def _bound(proj) -> float:
    return 1.5 * (4 * np.log(proj[0] * proj[1]) / np.log(4) + 1)


@pytest.mark.parametrize("hierarchical", [False, True])
@pytest.mark.parametrize("blur,radius", [(0.3, 1), (0.5, 2)])
@pytest.mark.parametrize("proj,cam", [((32, 32), (20, 20)), ((24, 40), (30, 50))])
def test_blurred_direct_scene_is_exact_with_repairs(hierarchical, blur, radius, proj, cam):
    rig = synthetic_rig(proj, [cam], blur_sigma=blur, radius=radius)
    truth = rig.ground_truth()[0]
    plan = _run(rig, hierarchical, predict_children=True)
    est = plan.result()[0]
    scale = float(truth.levels[0].matrix.data.max())
    assert _max_abs_error(est, truth) < 1e-6 * scale
    assert plan.predicted_pixels > 0
    assert plan.repaired_pixels > 0  # footprints as wide as the last levels' blocks
    assert sum(plan.repair_frames_per_level) > 0
    seed = _run(rig, hierarchical, predict_children=False)
    assert plan.frames_observed < seed.frames_observed


def test_both_kinds_of_inconsistency_are_seen_and_repaired():
    rig = synthetic_rig((64, 64), [(40, 40)], blur_sigma=0.5)
    truth = rig.ground_truth()[0]
    plan = _run(rig, predict_children=True)
    assert plan.repair_short > 0  # a parent's requested children sum short of it
    assert plan.repair_over > 0  # a requested child's reading shared a frame with unrequested light
    assert _max_abs_error(plan.result()[0], truth) < 1e-6 * float(truth.levels[0].matrix.data.max())


def test_three_channels_and_two_cameras_are_exact():
    rig = synthetic_rig((32, 32), [(24, 32), (20, 28)], blur_sigma=0.5, channels=3)
    plan = _run(rig, predict_children=True)
    assert plan.repaired_pixels > 0
    for est, truth in zip(plan.result(), rig.ground_truth()):
        assert _max_abs_error(est, truth) < 1e-6 * float(truth.levels[0].matrix.data.max())


def _far_ends_rig(proj=(32, 32), cam=(16, 16)):
    """Direct light, plus camera pixels that each see two spots at the far ends of two
    side-by-side level-2 blocks (x = 1 and x = 30, rows 8..23): the prediction (the
    children next to the shared edge) misses both."""
    d = direct_matrix(proj, cam, blur_sigma=0.4)
    n_cam, n_proj = cam[0] * cam[1], proj[0] * proj[1]
    extra = np.zeros((n_cam, n_proj))
    rows = np.arange(0, n_cam, 17)
    for i, r in enumerate(rows):
        y = 8 + i % 16
        extra[r, y * proj[1] + 1] = 0.7
        extra[r, y * proj[1] + proj[1] - 2] = 0.4
    m = d + SparseTransport.from_dense(extra).astype(np.float64)
    return rig_from_transports([Transport.flat(m, cam, proj)]), rows


@pytest.mark.parametrize("method", ["adaptive-pixel", "adaptive-hierarchical"])
def test_light_far_from_the_shared_edge_is_repaired_exactly(method):
    rig, rows = _far_ends_rig()
    truth = rig.ground_truth()[0]
    hier = method == "adaptive-hierarchical"
    plan = _run(rig, hier, predict_children=True)
    est = plan.result()[0]
    assert _max_abs_error(est, truth) < 1e-6
    assert plan.repair_frames_per_level[2] > 0  # caught at level 2, where the spots' blocks meet
    assert plan.repaired_pixels >= rows.size


def test_footprint_wider_than_a_block_is_exact():
    proj, cam = (32, 32), (16, 16)
    rig = synthetic_rig(proj, [cam], blur_sigma=1.5, radius=4)
    truth = rig.ground_truth()[0]
    plan = _run(rig, predict_children=True)
    assert _max_abs_error(plan.result()[0], truth) < 1e-6 * float(truth.levels[0].matrix.data.max())
    assert plan.repaired_pixels > 0


@pytest.mark.parametrize("proj,cam", [((64, 64), (80, 80)), ((256, 256), (160, 160))])
def test_sharp_direct_scene_meets_the_frame_bound(proj, cam):
    """Footprints of at most 2x2 projector pixels (blur 0.25; camera pixels smaller or
    larger than projector pixels): a camera pixel on a block edge or corner sees 2-4
    blocks at every level, which the seed's rule pays with up to 16 frames per level."""
    rig = synthetic_rig(proj, [cam], blur_sigma=0.25, radius=1)
    truth = rig.ground_truth()[0]
    res = capture(rig, "adaptive-hierarchical", {"predict_children": True})
    ideal = 4 * np.log(proj[0] * proj[1]) / np.log(4) + 1
    assert res.frames <= _bound(proj)
    assert res.frames == round(ideal)  # measured: 25 and 33, 4 frames per level
    assert _max_abs_error(res.transports[0], truth) < 1e-6 * float(truth.levels[0].matrix.data.max())
    seed = capture(rig, "adaptive-hierarchical", {"predict_children": False})
    assert seed.frames > _bound(proj)  # measured: 85 and 109


def test_prediction_keeps_the_box_scene_energy():
    """With inter-reflection every pixel sees every level-2 block: the prediction fails
    there and the seed's rule runs from then on; the energy is the seed rule's within
    the noise (four seeds of this scene: 0.987-0.999 with and without prediction)."""
    from rig.sim.build import build_rig
    from rig.sim.scene import load_scene

    scene = load_scene("box", projector=(48, 48), camera=(36, 48),
                       overrides={"sensor": {"gain_dn": 1000, "read_noise_dn": 1.0}})
    rig = build_rig(scene)
    truth = rig.ground_truth()[0]
    pix = capture(rig, "adaptive-pixel", {"predict_children": True}).transports[0]
    hier = capture(rig, "adaptive-hierarchical", {"predict_children": True}).transports[0]
    assert np.all(energy_ratio(hier, truth) >= 0.985)  # measured 0.992 / 0.993 / 0.990
    assert np.all(energy_ratio(pix, truth) < 0.95)
    assert dual_error(hier, truth) < 0.5 * dual_error(pix, truth)
    assert hier.meta["repair_frames_per_level"][2] > 0


def test_journal_replay_with_repairs_reproduces_the_plan():
    from rig.sim.sensor import SensorModel

    rig = synthetic_rig((32, 32), [(20, 20)], blur_sigma=0.5, sensor=SensorModel(gain_dn=1000.0, read_noise_dn=1.0),
                        seed=2)
    method = get_method("adaptive-hierarchical")
    settings = AdaptiveSettings(threshold=3 * rig.noise_sigma()[0], predict_children=True)
    plan = capture_and_replay(method, rig, settings)
    assert plan.repaired_pixels > 0 and plan.predicted_pixels > plan.repaired_pixels
