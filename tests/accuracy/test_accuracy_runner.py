"""The runner on tiny scenes: exact captures score zero, noisy ones a bounded error,
failures are recorded, missing methods are skipped."""

import dataclasses

import numpy as np
import pytest

import capture.plan as plan_mod
from capture.brute_force import BruteForce
from reflectance6d.accuracy.anchors import CAMERA_RATES
from reflectance6d.accuracy.grid import Case, Grid, SceneSpec, filter_registered, quick_grid
from reflectance6d.accuracy.rigs import load_rigset
from reflectance6d.accuracy.runner import run_case, run_grid
from reflectance6d.accuracy.storage import csr_bytes


@pytest.fixture(scope="module")
def cylinder():
    return load_rigset(SceneSpec("cylinder", projector=(8, 8), camera=(12, 16)))


def test_ideal_brute_force_is_exact_and_timed_at_the_stated_rates(cylinder):
    rec, img = run_case(cylinder, Case("brute-force", {"threshold": 0.0}, "ideal"), test_patterns=4)
    assert rec.ok, rec.error
    assert rec.frames == 64
    assert rec.capture_s == {k: 64 * v for k, v in CAMERA_RATES.items()}
    assert rec.capture_s["seed 25/min"] == pytest.approx(64 * 2.4)
    assert rec.total_s == pytest.approx(64 * 1.5 + rec.compute_s)
    assert rec.primal < 1e-6 and rec.dual < 1e-6 and rec.area < 1e-6
    assert rec.energy == pytest.approx(1.0, abs=1e-6)
    truth = cylinder.truth("ideal")[0][0]
    assert rec.nnz == truth.nnz
    assert rec.csr_bytes == csr_bytes([truth])
    assert rec.store_bytes and rec.store_bytes > 0
    assert img.shape == (8, 8, 1) and np.all(np.isfinite(img))


def test_noisy_captures_have_a_small_nonzero_error_and_fewer_frames_when_adaptive(cylinder):
    bf, _ = run_case(cylinder, Case("brute-force"), store=False)
    ad, _ = run_case(cylinder, Case("adaptive-hierarchical"), store=False)
    one, _ = run_case(cylinder, Case("adaptive-hierarchical", {}, "single-exposure"), store=False)
    for r in (bf, ad, one):
        assert r.ok, r.error
        assert 1e-4 < r.primal < 0.05, (r.method, r.primal)
        assert 0.97 < r.energy < 1.03
    assert ad.frames < bf.frames == 64
    # the three-exposure bracket beats a single exposure on the same scene
    assert ad.primal < one.primal


def test_same_seed_same_numbers(cylinder):
    a, _ = run_case(cylinder, Case("fixed-block", {"block": 4}), seed=3, store=False)
    b, _ = run_case(cylinder, Case("fixed-block", {"block": 4}), seed=3, store=False)
    c, _ = run_case(cylinder, Case("fixed-block", {"block": 4}), seed=4, store=False)
    assert (a.frames, a.primal, a.dual, a.area, a.energy) == (b.frames, b.primal, b.dual, b.area, b.energy)
    assert a.primal != c.primal


class _Broken(BruteForce):
    name = "broken-for-test"

    def plan(self, projector_shape, camera_shapes, *, channels=1, settings=None):
        p = super().plan(projector_shape, camera_shapes, channels=channels, settings=settings)

        def observe(frames, p=p):
            if p.frames_observed == 3:
                raise RuntimeError("sensor exploded at frame 3")
            type(p).observe(p, frames)

        p.observe = observe
        return p


def test_a_failing_method_is_recorded_and_the_grid_goes_on(monkeypatch):
    monkeypatch.setitem(plan_mod._METHODS, _Broken.name, _Broken)
    grid = Grid("t", (SceneSpec("cylinder", projector=(8, 8), camera=(12, 16)),),
                (Case(_Broken.name, {}, "ideal"), Case("brute-force", {}, "ideal")), test_patterns=2)
    res = run_grid(filter_registered(grid, plan_mod.method_names()), store=False, progress=False, log=None)
    broken, ok = res.records
    assert broken.status == "failed" and "RuntimeError: sensor exploded at frame 3" in broken.error
    assert ok.ok and ok.primal < 1e-6
    assert ("cylinder", "truth") in res.images and ("cylinder", 1) in res.images


def test_unregistered_methods_are_skipped_and_named():
    g = quick_grid(scenes=["cylinder"])
    g = dataclasses.replace(g, cases=g.cases + (Case("not-a-method"),))
    f = filter_registered(g, ["brute-force", "fixed-block"])
    assert f.skipped_methods == tuple(sorted({"adaptive-pixel", "adaptive-hierarchical", "cs-romp", "cs-precomputed",
                                              "not-a-method"}))
    assert {c.method for c in f.cases} == {"brute-force", "fixed-block"}
    assert f.sweep.methods == ("brute-force", "fixed-block")


def test_moving_rig_sums_frames_over_positions():
    rs = load_rigset(SceneSpec("gantry", projector=(8, 8), camera=(12, 16), positions=2))
    assert len(rs.positions) == 2 and rs.n_positions_total == 9
    rec, _ = run_case(rs, Case("brute-force", {"threshold": 0.0}, "ideal"), store=False, test_patterns=2)
    assert rec.ok and rec.frames == 2 * 64 and rec.positions == 2
    assert rec.primal < 1e-6
