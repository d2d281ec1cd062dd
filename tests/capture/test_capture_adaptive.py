"""Adaptive multiplexed illumination: exactness, frame counts, Fig. 7, bounds, replay."""

import numpy as np
import pytest

from capture.adaptive import AdaptivePlan, AdaptiveSettings
from capture.plan import capture, get_method
from capture.scoring import dual_error, energy_ratio, primal_error
from capture_synthetic import capture_and_replay, direct_matrix, synthetic_rig
from reflectance6d.transport import SparseTransport, Transport
from rig.sim.operators import FactoredOperator, SparseOperator, SumOperator
from rig.sim.simulated_rig import SimulatedRig
from rig.sim.transport_rig import rig_from_transports


def _one_to_one_rig(proj, *, seed=0):
    """Every camera pixel sees exactly one projector pixel (a permuted-free identity map)."""
    n = proj[0] * proj[1]
    rng = np.random.default_rng(seed)
    vals = rng.uniform(0.2, 1.0, n)
    m = SparseTransport.from_coo(np.arange(n), np.arange(n), vals, (n, n))
    return rig_from_transports([Transport.flat(m, proj, proj)])


def _max_abs_error(est: Transport, truth: Transport) -> float:
    a = est.to_full(dtype=np.float64).to_dense()
    b = truth.to_full(dtype=np.float64).to_dense()
    return float(np.abs(a - b).max())


@pytest.mark.parametrize("method", ["adaptive-pixel", "adaptive-hierarchical"])
@pytest.mark.parametrize("proj,cam", [((32, 32), (24, 32)), ((24, 40), (20, 30))])
def test_noise_free_direct_scene_is_recovered_exactly(method, proj, cam):
    rig = synthetic_rig(proj, [cam], blur_sigma=0.5)
    truth = rig.ground_truth()[0]
    res = capture(rig, method)
    est = res.transports[0]
    scale = float(truth.levels[0].matrix.data.max())
    assert _max_abs_error(est, truth) < 1e-6 * scale
    assert res.frames < proj[0] * proj[1] / 4  # far fewer than brute force


@pytest.mark.parametrize("proj", [(8, 8), (32, 32), (64, 64), (48, 40), (30, 50)])
def test_frames_without_conflicts_match_the_seed_formula(proj):
    rig = _one_to_one_rig(proj)
    res = capture(rig, "adaptive-hierarchical")
    ideal = 4 * np.log(proj[0] * proj[1]) / np.log(4) + 1
    assert res.frames <= 1.5 * ideal
    if proj[0] == proj[1] and (proj[0] & (proj[0] - 1)) == 0:
        assert res.frames == round(ideal)  # 13 for 8x8, as in the seed's Fig. 5
    est = res.transports[0].to_full(dtype=np.float64).channel(0)
    truth = rig.ground_truth()[0].to_full(dtype=np.float64).channel(0)
    assert abs(est - truth).max() < 1e-6


def test_frames_grow_linearly_in_log_pq():
    sizes = [(16, 16), (32, 32), (64, 64), (128, 128)]
    frames = [capture(_one_to_one_rig(s), "adaptive-hierarchical").frames for s in sizes]
    steps = np.diff(frames)
    assert np.all(steps == steps[0]) and steps[0] == 4  # 4 frames per quad-tree level


def test_camera_array_shares_every_pattern_and_unions_conflicts():
    proj = (32, 32)
    rig = synthetic_rig(proj, [(24, 32), (20, 28)], blur_sigma=0.5)
    truths = rig.ground_truth()
    res = capture(rig, "adaptive-hierarchical")
    assert len(res.transports) == 2
    for est, truth in zip(res.transports, truths):
        assert _max_abs_error(est, truth) < 1e-6 * float(truth.levels[0].matrix.data.max())
    # one pass: not more frames than the two cameras captured one after the other
    single = [capture(synthetic_rig(proj, [cs], blur_sigma=0.5, seed=k), "adaptive-hierarchical").frames
              for k, cs in enumerate([(24, 32), (20, 28)])]
    assert res.frames < sum(single)


def _weak_dense_rig(proj, cam, *, fraction, read_noise_dn=1.0, seed=0):
    """Direct light plus a dense smooth low-rank part whose entries sit far below the noise."""
    from capture_synthetic import interreflection_operator
    from rig.sim.sensor import SensorModel

    d = direct_matrix(proj, cam, blur_sigma=0.5, scale=0.05)
    op = SumOperator([SparseOperator(d), interreflection_operator(proj, cam, fraction=fraction, direct=d)], d.shape, 1)
    sensor = SensorModel(gain_dn=1000.0, read_noise_dn=read_noise_dn)
    return SimulatedRig([op], [cam], proj, 1, sensor=sensor, seed=seed, black_frames=8)


def test_weak_dense_light_is_kept_by_hierarchical_and_lost_by_pixel_level():
    rig = _weak_dense_rig((32, 32), (24, 32), fraction=0.25)
    truth = rig.ground_truth()[0]
    thr = 3 * rig.noise_sigma()[0]
    full = truth.to_full(dtype=np.float64)
    assert np.median(full.data[:, 0]) < 0.1 * thr  # the inter-reflection is invisible per entry
    pix = capture(rig, "adaptive-pixel").transports[0]
    hier = capture(rig, "adaptive-hierarchical").transports[0]
    e_pix, e_hier = energy_ratio(pix, truth)[0], energy_ratio(hier, truth)[0]
    # measured: 0.985 (threshold decisions bias stored values by about -sigma/2 each)
    assert abs(e_hier - 1.0) < 0.025
    assert e_pix < 0.9  # most of the 20 % inter-reflection is lost
    assert dual_error(hier, truth) < 0.5 * dual_error(pix, truth)
    assert len(hier.levels) > 2  # energy lives at several levels, each entry once


def test_fig7_on_the_box_scene():
    from rig.sim.build import build_rig
    from rig.sim.scene import load_scene

    scene = load_scene("box", projector=(48, 48), camera=(36, 48),
                       overrides={"sensor": {"gain_dn": 1000, "read_noise_dn": 1.0}})
    rig = build_rig(scene)
    truth = rig.ground_truth()[0]
    # the seed's candidate rule (Fig. 7 compares the seed's two assemblies); with
    # predict_children the same scene keeps as much energy, see the test after this one
    seed_rule = {"predict_children": False}
    pix = capture(rig, "adaptive-pixel", seed_rule).transports[0]
    hier = capture(rig, "adaptive-hierarchical", seed_rule).transports[0]
    e_hier, e_pix = energy_ratio(hier, truth), energy_ratio(pix, truth)
    assert np.all(e_hier >= 0.99)  # measured 0.991 / 0.994 / 0.992
    assert np.all(e_pix < 0.95)  # measured 0.78 / 0.80 / 0.87: the inter-reflection is culled
    assert dual_error(hier, truth) < 0.5 * dual_error(pix, truth)


def test_subtracting_stored_levels_prevents_double_counting():
    rig = _weak_dense_rig((32, 32), (24, 32), fraction=0.3)
    truth = rig.ground_truth()[0]
    with_sub = capture(rig, "adaptive-hierarchical", {"subtract_stored": True}).transports[0]
    without = capture(rig, "adaptive-hierarchical", {"subtract_stored": False}).transports[0]
    # measured: 0.987 with, 1.13 without (each sub-threshold block counted again whenever
    # its descendants are lit beside the pixel's candidates)
    assert abs(energy_ratio(with_sub, truth)[0] - 1) < 0.025
    assert energy_ratio(without, truth)[0] > 1.05


def test_journal_replay_reproduces_the_plan_exactly():
    rig = _weak_dense_rig((16, 16), (12, 16), fraction=0.2)
    method = get_method("adaptive-hierarchical")
    settings = AdaptiveSettings(threshold=3 * rig.noise_sigma()[0])
    capture_and_replay(method, rig, settings)


def _all_conflict_rig(proj, cam):
    """Every camera pixel sees every projector pixel (rank-1, uniform): all blocks conflict."""
    n_cam, n_proj = cam[0] * cam[1], proj[0] * proj[1]
    left = SparseTransport.from_dense(np.ones((n_cam, 1)))
    right = SparseTransport.from_dense(np.full((1, n_proj), 1.0 / n_proj))
    return SimulatedRig([FactoredOperator(left, right)], [cam], proj, 1)


def test_all_conflict_scene_degrades_to_brute_force_within_memory_bounds():
    proj, cam = (16, 16), (8, 8)
    rig = _all_conflict_rig(proj, cam)
    truth = rig.ground_truth()[0]
    res = capture(rig, "adaptive-hierarchical", {"predict_children": False})
    # unbounded: every level is a brute-force scan of its blocks
    assert res.frames == 1 + 4 + 16 + 64 + 256
    assert _max_abs_error(res.transports[0], truth) < 1e-9
    # predicted: level 2's 4 corner children fail for every pixel, are repaired (16
    # frames), and the planner keeps the seed's rule from then on: 4 frames more
    res = capture(rig, "adaptive-hierarchical", {"predict_children": True})
    assert res.frames == 1 + 4 + (4 + 16) + 64 + 256
    assert res.transports[0].meta["repair_frames_per_level"] == [0, 0, 16, 0, 0]
    assert _max_abs_error(res.transports[0], truth) < 1e-9
    bounded = AdaptiveSettings(max_pairs=64 * 16, max_candidates=64)
    plan = AdaptivePlan(proj, [cam], 1, bounded, hierarchical=True)
    largest = 0
    while (p := plan.next_pattern()) is not None:
        largest = max(largest, plan._rows.size)
        plan.observe(rig.acquire(p))
    est = plan.result()[0]
    assert largest <= 64 * 16
    # each level refines only the strongest blocks that fit (4 per pixel here), the rest
    # is stored where it is: 1 + 4 + 16 + 16 + 16 frames instead of 341
    assert plan.frames_observed <= 1 + 4 + 16 + 64
    assert plan.capped_pixels >= cam[0] * cam[1]  # every pixel was bounded (counted per level)
    assert abs(energy_ratio(est, truth)[0] - 1) < 1e-9  # kept at the 8x8-block level
    assert primal_error(est, truth) < 1e-6  # uniform truth: block storage is exact


def test_one_pixel_lit_by_many_blocks_stops_at_its_bound():
    proj, cam = (32, 32), (16, 16)
    d = direct_matrix(proj, cam, blur_sigma=0.4)
    n_proj = proj[0] * proj[1]
    row = np.zeros((cam[0] * cam[1], n_proj))
    row[5] = 1.0 / n_proj  # camera pixel 5 also sees the whole projector (a diffuser)
    dense = SparseTransport.from_dense(row)
    rig = rig_from_transports([Transport.flat(d + dense.astype(np.float64), cam, proj)])
    truth = rig.ground_truth()[0]
    seed = capture(rig, "adaptive-hierarchical", {"max_candidates": 64, "predict_children": False})
    assert seed.frames <= 1 + 4 + 16 + 64 + 64 + 64  # bounded by the pixel's 64 candidates
    res = capture(rig, "adaptive-hierarchical", {"max_candidates": 64, "predict_children": True})
    est = res.transports[0]
    assert abs(energy_ratio(est, truth)[0] - 1) < 1e-6
    assert res.transports[0].meta["capped_pixels"] >= 1
    # + level 2's speculative frames: the diffuser pixel's prediction fails there, its
    # repair costs more than the level saved, and the seed's rule runs from then on
    assert res.frames <= 4 + 1 + 4 + 16 + 64 + 64 + 64
    others = np.setdiff1d(np.arange(cam[0] * cam[1]), [5])
    a = est.to_full(dtype=np.float64).select_rows(others).to_dense()
    b = truth.to_full(dtype=np.float64).select_rows(others).to_dense()
    assert np.abs(a - b).max() < 1e-6


def test_noise_floor_and_saturation_stay_finite_and_bounded():
    from rig.sim.sensor import SensorModel

    proj, cam = (32, 32), (24, 32)
    d = direct_matrix(proj, cam, blur_sigma=0.5, scale=1.0)
    # 12-bit sensor: the brightest direct entries saturate the single exposure
    sensor = SensorModel(gain_dn=20000.0, read_noise_dn=2.0, bit_depth=12)
    rig = SimulatedRig([SparseOperator(d)], [cam], proj, 1, sensor=sensor, seed=3)
    truth = rig.ground_truth()[0]
    res = capture(rig, "adaptive-hierarchical")
    est = res.transports[0]
    for lv in est.levels:
        assert np.all(np.isfinite(lv.matrix.data))
    flood = truth.primal(np.ones(proj))
    assert np.mean(flood * 20000 > 4095) > 0.1  # the floodlit frame is saturated
    assert res.frames < proj[0] * proj[1]
    e = energy_ratio(est, truth)[0]
    assert 0.2 < e <= 1.05  # saturation clips energy; nothing explodes
    # a scene darker than the noise floor: everything is stored at level 1 as noise
    dark = SimulatedRig([SparseOperator(SparseTransport(d.shape, d.indptr, d.indices, d.data * 1e-6))],
                        [cam], proj, 1, sensor=SensorModel(gain_dn=1000.0, read_noise_dn=2.0), seed=4)
    res = capture(dark, "adaptive-hierarchical")
    assert res.frames <= 1 + 4 + 16  # only noise peaks above 3 sigma get subdivided, and die out
    assert all(np.all(np.isfinite(lv.matrix.data)) for lv in res.transports[0].levels)
