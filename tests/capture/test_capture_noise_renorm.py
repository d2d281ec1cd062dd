"""Noise threshold from dark frames; the seed's Bayer renormalisation; clique colouring."""

import numpy as np
import pytest

from capture.coloring import color_cliques, lattice_color_cliques, unique_cliques
from capture.noise import measure_rig_noise, noise_from_dark_frames
from capture.plan import capture
from capture.renormalize import renormalize_to_floodlit
from capture.scoring import relative_rms
from capture_synthetic import direct_matrix, synthetic_rig
from reflectance6d.errors import ShapeError
from rig.sim.operators import SparseOperator
from rig.sim.sensor import SensorModel
from rig.sim.simulated_rig import SimulatedRig


def test_noise_from_raw_dark_frames_matches_the_read_noise():
    sensor = SensorModel(gain_dn=1000.0, read_noise_dn=3.0, dark_dn=40.0)
    rng = np.random.default_rng(0)
    frames = [sensor.expose(np.zeros((40, 50, 1)), 0.1, rng) for _ in range(16)]
    est = noise_from_dark_frames(frames)
    assert est.sigma == pytest.approx(3.0, rel=0.05)
    assert float(est.black.mean()) == pytest.approx(40.0, abs=0.1)
    assert est.threshold(3.0) == pytest.approx(9.0, rel=0.05)
    assert not est.hot_pixels().any()
    with pytest.raises(ShapeError, match="at least 2"):
        noise_from_dark_frames(frames[:1])


def test_noise_through_the_rig_is_what_the_planner_thresholds():
    # read noise 2 DN at gain 1000 DN per unit: the temporal sigma of an acquired image is
    # 0.002; the rig's own figure adds the fixed error of its averaged black frame (4 frames)
    rig = synthetic_rig((16, 16), [(12, 16)], sensor=SensorModel(gain_dn=1000.0, read_noise_dn=2.0), seed=2)
    est = measure_rig_noise(rig, n_frames=12)[0]
    assert est.sigma == pytest.approx(0.002, rel=0.1)
    assert rig.noise_sigma()[0] == pytest.approx(est.sigma * np.sqrt(1 + 1 / 4), rel=0.1)


def test_bayer_renormalisation_restores_floodlit_energy_and_colour():
    proj, cam = (16, 16), (32, 32)  # camera finer than the projector: a beam lights few sensor pixels
    d = direct_matrix(proj, cam, blur_sigma=0.3, radius=1, channels=3, shadow=False)
    sensor = SensorModel(gain_dn=2000.0, bayer="RGGB", bit_depth=16)
    rig = SimulatedRig([SparseOperator(d)], [cam], proj, 3, sensor=sensor)
    truth = rig.ground_truth()[0]
    brute = capture(rig, "brute-force", {"threshold": 0.0}).transports[0]
    flood = rig.acquire(np.ones(proj, np.float32))[0]
    fixed = renormalize_to_floodlit(brute, flood)
    flat = fixed.primal(np.ones(proj)).reshape(-1, 3)
    assert np.abs(flat - flood.reshape(-1, 3)).max() < 1e-3 * float(flood.max())
    p = np.random.default_rng(1).uniform(size=proj)
    before = relative_rms(brute.primal(p), truth.primal(p))
    after = relative_rms(fixed.primal(p), truth.primal(p))
    assert after < 0.9 * before  # measured 0.234 -> 0.195 (the colour comes from the floodlit image)
    per_ch = renormalize_to_floodlit(brute, flood, mode="per-channel")
    assert np.abs(per_ch.primal(np.ones(proj)).reshape(-1, 3) - flood.reshape(-1, 3)).max() < 1e-3 * float(flood.max())
    with pytest.raises(ShapeError, match="floodlit"):
        renormalize_to_floodlit(brute, flood[:-1])


def _pairs(cliques):
    owner = np.concatenate([np.full(len(c), k) for k, c in enumerate(cliques)])
    member = np.concatenate([np.sort(c) for c in cliques])
    return owner, member


def _valid(colour, cliques):
    return all(np.unique(colour[np.asarray(c)]).size == len(c) for c in cliques)


def test_clique_colouring_is_valid_and_merges_duplicates():
    rng = np.random.default_rng(3)
    cliques = [rng.choice(200, int(rng.integers(1, 9)), replace=False) for _ in range(300)]
    cliques += [cliques[5], cliques[7]]  # duplicates are merged
    q, b = unique_cliques(*_pairs(cliques))
    assert np.unique(q).size <= sum(len(c) >= 2 for c in cliques) - 2
    for order in ("degree", "index", "hash"):
        colour, n = color_cliques(q, b, 200, order=order)
        assert _valid(colour, cliques)
        assert n >= max(len(c) for c in cliques)
    colour, n = lattice_color_cliques(q, b, (10, 20))
    assert _valid(colour, cliques)


def test_lattice_colouring_is_optimal_for_local_windows():
    gy, gx = 20, 24
    cliques = []
    for y in range(0, gy - 3):
        for x in range(0, gx - 3):
            yy, xx = np.mgrid[y:y + 4, x:x + 4]
            cliques.append((yy * gx + xx).ravel())
    q, b = unique_cliques(*_pairs(cliques))
    colour, n = lattice_color_cliques(q, b, (gy, gx))
    assert _valid(colour, cliques) and n == 16
    # a whole-grid clique cannot be fixed by the lattice: the repair makes it valid
    cliques.append(np.arange(gy * gx))
    q, b = unique_cliques(*_pairs(cliques))
    colour, n = lattice_color_cliques(q, b, (gy, gx))
    assert _valid(colour, cliques) and n == gy * gx
