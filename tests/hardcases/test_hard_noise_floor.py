"""Hard case: a dark scene near the noise floor.

A black scene must not turn noise into light (every method), and a scene whose
per-pixel transport lies below the noise must keep its energy when the method stores
it at a coarser level (hierarchical assembly), while the adaptive search stays short.
"""

import warnings

import numpy as np
import pytest

from capture.plan import capture, method_names
from reflectance6d.accuracy.grid import PROFILES
from reflectance6d.accuracy.scoring import score_field
from reflectance6d.transport import SparseTransport, Transport
from rig.sim.build import build_rig
from rig.sim.scene import load_scene
from rig.sim.sensor import SensorModel
from rig.sim.transport_rig import rig_from_transports

SENSOR = SensorModel(**PROFILES["seed-hdr"].sensor)
BRACKET = list(PROFILES["seed-hdr"].exposures_s)


@pytest.mark.parametrize("method", method_names())
def test_a_black_scene_stays_black(method):
    cam, proj = (12, 16), (8, 8)
    black = Transport.flat(SparseTransport.empty((cam[0] * cam[1], proj[0] * proj[1])), cam, proj)
    rig = rig_from_transports([black], sensor=SENSOR, exposures_s=BRACKET, seed=2)
    sigma = rig.noise_sigma()[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = capture(rig, method)
    t = res.transports[0]
    values = np.concatenate([lv.matrix.data[:, 0].astype(np.float64) for lv in t.levels])
    assert np.all(np.isfinite(values))
    n_cam, n_proj = cam[0] * cam[1], proj[0] * proj[1]
    # at most a few per cent of the measurements pass a noise threshold, and what
    # passes is noise: a few sigma per camera pixel in total, not a scene
    assert t.nnz <= 0.02 * n_cam * n_proj, t.nnz
    assert np.abs(values).sum() <= 5 * sigma * n_cam
    if method.startswith("adaptive"):
        assert res.frames <= 8  # nothing lit: the search stops after the first levels


@pytest.fixture(scope="module")
def dim_cylinder():
    # light power 3e-3: the floodlit image is ~12 sigma, single projector pixels ~1 sigma
    scene = load_scene("cylinder", projector=(16, 16), camera=(12, 16),
                       overrides={"light_power": 3e-3, "sensor": PROFILES["seed-hdr"].sensor, "exposures_s": BRACKET})
    rig = build_rig(scene)
    truth = rig.ground_truth()
    sigma = rig.noise_sigma()[0]
    full = truth[0].to_full(dtype=np.float64)
    assert full.data.max() < 6 * sigma < truth[0].primal(np.ones((16, 16))).max()
    return rig, truth


def test_hierarchical_assembly_keeps_the_energy_below_the_noise_floor(dim_cylinder):
    rig, truth = dim_cylinder
    res = capture(rig, "adaptive-hierarchical")
    s = score_field(res.transports, truth, test_patterns=4, rng=np.random.default_rng(0))
    assert all(np.isfinite([s.primal, s.dual, s.area, s.energy]))
    assert 0.8 < s.energy < 1.25
    assert s.dual < 0.6 and s.area < 0.6  # better than no image (error 1) by a margin
    assert res.frames <= 64  # the search stops where the signal ends, far below p·q = 256

