"""Hard cases for the structured-light methods: a diffusely lit scene where every
block conflicts with every other, and a caustic that focuses every projector pixel
onto one camera pixel (many projector pixels → one camera pixel), plus the bottle
scene's real caustics."""

import tracemalloc
import warnings

import numpy as np
import pytest

from capture.plan import capture, method_names
from reflectance6d.accuracy.grid import PROFILES
from reflectance6d.accuracy.scoring import relative_rms, score_field
from reflectance6d.accuracy.synthetic import caustic_transport, dense_diffuse_transport
from rig.sim.build import build_rig
from rig.sim.scene import load_scene
from rig.sim.sensor import SensorModel
from rig.sim.transport_rig import rig_from_transports

SENSOR = SensorModel(**PROFILES["seed-hdr"].sensor)
BRACKET = list(PROFILES["seed-hdr"].exposures_s)
STRUCTURED = [m for m in ("brute-force", "fixed-block", "adaptive-pixel", "adaptive-hierarchical") if m in method_names()]


def _capture(rig, method, settings=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tracemalloc.start()
        try:
            res = capture(rig, method, settings)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
    return res, peak


@pytest.fixture(scope="module")
def diffuse():
    truth = dense_diffuse_transport((12, 12), (16, 16), rng=np.random.default_rng(0))
    return truth, rig_from_transports([truth], sensor=SENSOR, exposures_s=BRACKET, seed=4)


@pytest.mark.parametrize("method", ["adaptive-pixel", "adaptive-hierarchical"])
def test_adaptive_degrades_towards_brute_force_when_every_block_conflicts(diffuse, method):
    truth, rig = diffuse
    res, peak = _capture(rig, method)
    pq = 16 * 16
    # every camera pixel sees every block: conflict-free lists hold one block, so the
    # count approaches the 4/3·p·q of a full quadtree, never more
    assert pq / 2 < res.frames <= 1.5 * pq
    assert peak < 64e6  # bounded memory (bytes, Python allocations)
    s = score_field(res.transports, [truth], test_patterns=4, rng=np.random.default_rng(0))
    assert abs(s.energy - 1) < 0.02 and s.primal < 0.05 and s.dual < 0.05


@pytest.mark.parametrize("method", method_names())
def test_every_method_stays_finite_and_bounded_on_the_diffuse_scene(diffuse, method):
    truth, rig = diffuse
    res, peak = _capture(rig, method)
    s = score_field(res.transports, [truth], test_patterns=4, rng=np.random.default_rng(0))
    assert all(np.isfinite([s.primal, s.dual, s.area, s.energy]))
    assert 0.0 <= s.energy < 1.1  # never invents light
    assert s.primal < 1.1  # never much worse than an empty capture (error 1)
    assert peak < 64e6


@pytest.fixture(scope="module")
def caustic():
    truth = caustic_transport((16, 16), caustic_energy=2.0, rng=np.random.default_rng(1))
    return truth, rig_from_transports([truth], sensor=SENSOR, exposures_s=BRACKET, seed=5)


@pytest.mark.parametrize("method", STRUCTURED)
def test_a_caustic_focus_pixel_keeps_its_light(caustic, method):
    truth, rig = caustic
    res, _ = _capture(rig, method)
    focus = 16 * 8 + 8
    est = res.transports[0].to_full(dtype=np.float64).channel(0)
    true = truth.levels[0].matrix.channel(0)
    assert true[[focus]].nnz == 256  # every projector pixel reaches the focus pixel
    assert abs(est[[focus]].sum() / true[[focus]].sum() - 1) < 0.02
    s = score_field(res.transports, [truth], test_patterns=4, rng=np.random.default_rng(0))
    assert s.primal < 0.05 and abs(s.energy - 1) < 0.02


def test_bottle_caustics_hierarchical():
    ov = {"sensor": PROFILES["seed-hdr"].sensor, "exposures_s": BRACKET}
    rig = build_rig(load_scene("bottle", projector=(16, 16), camera=(16, 20), overrides=ov))
    no_caustics = build_rig(load_scene("bottle", projector=(16, 16), camera=(16, 20),
                                       overrides={**ov, "effects": ["direct", "shadows", "refraction"]}))
    truth = rig.ground_truth()
    flood = np.ones((16, 16))
    f = truth[0].primal(flood)[:, :, 0]
    c = f - no_caustics.ground_truth()[0].primal(flood)[:, :, 0]  # the caustic light alone
    assert c.min() >= 0 and c.sum() > 0.02 * f.sum()  # the caustic is not negligible
    caustic_px = np.flatnonzero((c > 0.5 * f).ravel())
    assert caustic_px.size >= 10
    res, _ = _capture(rig, "adaptive-hierarchical")
    s = score_field(res.transports, truth, test_patterns=4, rng=np.random.default_rng(0))
    assert abs(s.energy - 1) < 0.02 and s.primal < 0.05
    e = res.transports[0].primal(flood)[:, :, 0]
    assert relative_rms(e.ravel()[caustic_px], f.ravel()[caustic_px]) < 0.08  # where the caustic dominates
