"""Scoring against ground truth: the error measures computed by hand on small transports."""

import math

import numpy as np
import pytest

from reflectance6d.accuracy.pareto import pareto_front
from reflectance6d.accuracy.scoring import (
    area_light,
    area_light_images,
    energy_ratio,
    floodlit_dual_error,
    primal_error,
    random_patterns,
    relative_rms,
    score_field,
)
from reflectance6d.accuracy.storage import csr_bytes, measured_store_bytes
from reflectance6d.errors import ShapeError
from reflectance6d.transport import BlockGrid, SparseTransport, Transport, TransportLevel


def _random_transport(rng, cam=(4, 5), proj=(3, 4), channels=1, density=0.4):
    dense = rng.uniform(0.1, 1.0, (cam[0] * cam[1], proj[0] * proj[1], channels))
    dense *= rng.uniform(size=dense.shape[:2] + (1,)) < density
    return Transport.flat(SparseTransport.from_dense(dense, dtype=np.float64), cam, proj), dense


def _scaled(t: Transport, s: float) -> Transport:
    m = t.levels[0].matrix
    return Transport.flat(SparseTransport(m.shape, m.indptr, m.indices, m.data * s), t.camera_shape, t.projector_shape)


def test_relative_rms_values_and_edge_cases():
    assert relative_rms([3.0, 4.0], [0.0, 5.0]) == pytest.approx(math.sqrt(9 + 1) / 5)
    assert relative_rms(np.zeros(3), np.zeros(3)) == 0.0
    assert relative_rms(np.ones(3), np.zeros(3)) == math.inf
    with pytest.raises(ShapeError, match="shape"):
        relative_rms(np.ones(3), np.ones(4))


def test_scaled_capture_scores_its_scale_error_on_every_measure():
    rng = np.random.default_rng(1)
    truths = [_random_transport(rng, channels=3)[0] for _ in range(3)]  # three views
    est = [_scaled(t, 1.1) for t in truths]
    s = score_field(est, truths, test_patterns=4, rng=np.random.default_rng(0))
    for v in (s.primal, s.dual, s.area):
        assert v == pytest.approx(0.1, rel=1e-9)
    assert s.energy == pytest.approx(1.1, rel=1e-12)
    exact = score_field(truths, truths, test_patterns=4, rng=np.random.default_rng(0))
    assert exact.primal == exact.dual == exact.area == 0.0 and exact.energy == pytest.approx(1.0)


def test_primal_error_pools_patterns_and_views_like_dense_algebra():
    rng = np.random.default_rng(2)
    pairs = [_random_transport(rng) for _ in range(2)]
    truths = [p[0] for p in pairs]
    noisy_dense = [d + rng.normal(0, 0.05, d.shape) * (d != 0) for _, d in pairs]
    est = [Transport.flat(SparseTransport.from_dense(d, dtype=np.float64), (4, 5), (3, 4)) for d in noisy_dense]
    pats = random_patterns((3, 4), 1, 5, rng=np.random.default_rng(3))
    num = den = 0.0
    for (_, d), e in zip(pairs, noisy_dense):
        for p in pats:
            a = e[:, :, 0] @ p.reshape(-1)
            b = d[:, :, 0] @ p.reshape(-1)
            num += np.sum((a - b) ** 2)
            den += np.sum(b**2)
    assert primal_error(est, truths, pats) == pytest.approx(math.sqrt(num / den), rel=1e-12)
    # floodlit dual: Tᵀ 1 per view, pooled
    num = sum(np.sum((e[:, :, 0].sum(0) - d[:, :, 0].sum(0)) ** 2) for (_, d), e in zip(pairs, noisy_dense))
    den = sum(np.sum(d[:, :, 0].sum(0) ** 2) for _, d in pairs)
    assert floodlit_dual_error(est, truths) == pytest.approx(math.sqrt(num / den), rel=1e-12)
    assert 0 < primal_error(est, truths, pats) < 0.2


def test_area_light_is_a_disk_for_one_view_and_weights_for_many():
    (disk,) = area_light([(20, 30)])
    assert disk.shape == (20, 30) and disk.min() == 0.0 and disk.max() == 1.0
    assert disk[9, 12] == 1.0 and disk[0, 0] == 0.0 and disk[19, 29] == 0.0
    assert disk.mean() == pytest.approx(math.pi * (0.3 * 20) ** 2 / 600, rel=0.05)  # the disk area
    assert area_light([(4, 4)] * 4) == [1.0, 1.0, 0.25, 0.25]
    assert area_light([(4, 4)] * 3) == [1.0, 1.0, 0.25]


def test_area_light_images_over_views_equal_weighted_duals():
    rng = np.random.default_rng(4)
    pairs = [_random_transport(rng, channels=3) for _ in range(4)]
    truths = [p[0] for p in pairs]
    est, tru = area_light_images(truths, truths)
    expected = sum(w * d.sum(axis=0) for w, (_, d) in zip([1, 1, 0.25, 0.25], pairs)).reshape(3, 4, 3)
    np.testing.assert_allclose(tru, expected, rtol=1e-12)
    np.testing.assert_array_equal(est, tru)


def test_hierarchical_estimate_is_scored_at_full_resolution():
    # one coarse level holding the exact block sums: energy is kept exactly, primal
    # error is the within-block variation, not zero
    rng = np.random.default_rng(5)
    truth, dense = _random_transport(rng, cam=(2, 3), proj=(4, 4), density=1.0)
    grid = BlockGrid.uniform((4, 4), 2)
    sums = np.stack([dense[:, grid.block_of_pixel() == b, 0].sum(axis=1) for b in range(grid.n_blocks)], axis=1)
    coarse = Transport((2, 3), (4, 4), (TransportLevel(grid, SparseTransport.from_dense(sums, dtype=np.float64)),))
    assert energy_ratio([coarse], [truth]) == pytest.approx(1.0, rel=1e-12)
    pats = random_patterns((4, 4), 1, 6, rng=np.random.default_rng(0))
    err = primal_error([coarse], [truth], pats)
    assert 0.0 < err < 0.5


def test_mismatched_views_are_refused():
    rng = np.random.default_rng(6)
    a, _ = _random_transport(rng)
    b, _ = _random_transport(rng, cam=(5, 4))
    with pytest.raises(ShapeError, match="does not match"):
        energy_ratio([a], [b])
    with pytest.raises(ShapeError, match="captured views"):
        energy_ratio([a, a], [a])


def test_stored_bytes_formula_and_measured_store():
    rng = np.random.default_rng(7)
    t, _ = _random_transport(rng, channels=3)
    nnz = t.nnz
    assert csr_bytes([t, t]) == 2 * (nnz * (4 + 3 * 4) + (20 + 1) * 8)
    measured = measured_store_bytes([[t], [t]])
    assert measured > 0


def test_pareto_front():
    costs = [1.0, 2.0, 3.0, 4.0, 2.0, float("nan")]
    errs = [0.5, 0.6, 0.2, 0.1, 0.3, 0.0]
    assert pareto_front(costs, errs) == [0, 4, 2, 3]
    assert pareto_front([1.0, 1.0], [0.2, 0.2]) == [0]
    assert pareto_front([], []) == []
    with pytest.raises(ValueError):
        pareto_front([1.0], [])
