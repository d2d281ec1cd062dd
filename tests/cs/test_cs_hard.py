"""Hard cases stay finite and bounded: collinear columns, dense rows, zero rows, noise, too few patterns."""

import warnings

import numpy as np
import pytest

from capture.cs.patterns import bernoulli_signs
from capture.cs.romp import Sensing, precomputed_batch, romp_batch
from capture.cs.synthetic import synthetic_transport
from capture.plan import capture
from capture.scoring import primal_error
from reflectance6d.errors import SamplingWarning
from rig.sim.sensor import SensorModel
from rig.sim.transport_rig import rig_from_transports


def _dense(res, n):
    out = np.zeros((res.indices.shape[0], n, res.values.shape[2]))
    for i in range(res.indices.shape[0]):
        v = res.indices[i] >= 0
        out[i, res.indices[i][v]] = res.values[i][v]
    return out


def test_near_collinear_columns_give_bounded_coefficients():
    rng = np.random.default_rng(0)
    m, n = 32, 300
    phi = bernoulli_signs(5, m, n).astype(np.float64)
    base = phi[:, 0].copy()
    for j, eps in zip(range(1, 6), (1e-12, 1e-9, 1e-6, 1e-4, 1e-3)):
        phi[:, j] = base + eps * rng.standard_normal(m)  # all but collinear with column 0
    t = np.zeros((4, n))
    t[:, :6] = rng.uniform(0.5, 1.0, (4, 6))
    y = t @ phi.T
    for drop_tol in (1e-2, 1e-3):
        res = romp_batch(y, Sensing.from_matrix(phi), b=6, iterations=3, drop_tol=drop_tol)
        est = _dense(res, n)[:, :, 0]
        assert np.all(np.isfinite(est))
        # no pair of huge opposite coefficients: the whole row is carried by a few columns
        assert np.max(np.abs(est)) < 3 * t.sum(axis=1).max()
        # a dropped twin leaves its tiny difference (≤ 1e-3 of the column) unexplained
        assert np.all(res.residual <= 1e-3 * res.norm)
        # relighting with a flat pattern is right even though the split between twins is not
        np.testing.assert_allclose(est.sum(axis=1), t.sum(axis=1), rtol=1e-2)


def test_duplicate_bernoulli_columns_from_too_few_patterns_stay_finite():
    rng = np.random.default_rng(1)
    m, n = 8, 4096  # only 256 distinct ±1 columns: most columns have exact twins
    phi = bernoulli_signs(2, m, n)
    t = np.zeros((50, n))
    for i in range(50):
        t[i, rng.choice(n, 3, replace=False)] = rng.uniform(0.2, 1.0, 3)
    y = t @ phi.T.astype(np.float64)
    res = romp_batch(y, Sensing.from_matrix(phi), b=3, iterations=3, max_support=4)
    est = _dense(res, n)[:, :, 0]
    assert np.all(np.isfinite(est))
    assert np.max(np.abs(est)) < 10 * np.abs(t).sum(axis=1).max()
    assert np.max(np.count_nonzero(est, axis=1)) <= 4


def test_rows_with_many_non_zeros_are_capped_and_flagged():
    rng = np.random.default_rng(2)
    m, n = 64, 4096
    phi = bernoulli_signs(3, m, n)
    t = np.zeros((30, n))
    for i in range(30):
        t[i, rng.choice(n, 200, replace=False)] = rng.uniform(0.0, 1.0, 200)  # a glass edge
    y = t @ phi.T.astype(np.float64)
    res = romp_batch(y, Sensing.from_matrix(phi), b=10, iterations=5, max_support=32)
    est = _dense(res, n)[:, :, 0]
    assert np.all(np.isfinite(est))
    assert np.max(np.count_nonzero(est, axis=1)) <= 32
    assert res.hit_cap.all()
    # least squares on at most m/2 random ±1 columns is well conditioned: bounded gain
    assert np.max(np.linalg.norm(est, axis=1) / np.linalg.norm(t, axis=1)) < 5


def test_all_zero_rows_give_empty_rows():
    phi = bernoulli_signs(4, 32, 256)
    y = np.zeros((5, 32, 3))
    for res in (
        romp_batch(y, Sensing.from_matrix(phi), b=5, iterations=3),
        precomputed_batch(y, Sensing.from_matrix(phi), np.tile(np.arange(6), (5, 1)), b=5),
    ):
        assert np.all(res.values == 0)
        assert np.all(res.residual == 0) and not res.hit_cap.any()
        assert np.all(np.isfinite(res.values))


def _noisy_rig(transport, read_noise_dn, seed=3):
    sensor = SensorModel(gain_dn=1000.0, read_noise_dn=read_noise_dn)
    return rig_from_transports([transport], sensor=sensor, seed=seed)


@pytest.mark.parametrize("method,settings", [
    ("cs-romp", dict(patterns=48, b=3, iterations=3)),
    ("cs-precomputed", dict(patterns=32)),
])
def test_noise_that_makes_differences_negative_stays_bounded(method, settings):
    truth = synthetic_transport((12, 16), (16, 16), footprint=2, zero_fraction=0.3, rng=4)
    clean = capture(rig_from_transports([truth]), method, settings).transports[0]
    # read noise of 20 DN on ~300 DN signals: dark pixels and ± differences go negative
    rig = _noisy_rig(truth, 20.0)
    sigma = rig.noise_sigma()[0]
    assert sigma > 0.01
    for nonneg in (False, True):
        res = capture(rig, method, settings | {"nonnegative": nonneg})
        est = res.transports[0]
        data = est.levels[0].matrix.data
        assert np.all(np.isfinite(data))
        if nonneg:
            assert data.min() >= 0.0
        err = primal_error(est, rig.ground_truth()[0])
        assert err < max(0.25, 3 * primal_error(clean, rig.ground_truth()[0]))
        # rows whose truth is zero are left (almost) empty: the support stops at the noise level
        zero = np.diff(truth.levels[0].matrix.indptr) == 0
        nnz = np.diff(est.levels[0].matrix.indptr)
        assert nnz[zero].mean() < 1.0


def test_too_few_patterns_warn_and_stay_bounded():
    truth = synthetic_transport((8, 8), (16, 16), footprint=3, rng=5)
    rig = rig_from_transports([truth])
    with pytest.warns(SamplingWarning, match=r"16 Bernoulli patterns cannot identify b·iterations = 50"):
        res = capture(rig, "cs-romp", dict(patterns=16, b=10, iterations=5))
    est = res.transports[0]
    m = est.levels[0].matrix
    assert np.all(np.isfinite(m.data))
    assert np.diff(m.indptr).max() <= 8
    assert est.meta["warnings"]
    # bounded: the relit image is no worse than a dark one (error below 1)
    assert primal_error(est, rig.ground_truth()[0]) < 1.0
    with pytest.warns(SamplingWarning, match="cannot resolve max_initial"):
        capture(rig, "cs-precomputed", dict(patterns=16))


def test_the_too_few_patterns_warning_comes_before_any_frame():
    from capture.plan import get_method

    m = get_method("cs-romp")
    with pytest.warns(SamplingWarning, match="use at least 100 patterns"):
        m.plan((16, 16), [(8, 8)], settings=m.settings_from_dict(dict(patterns=32, b=10, iterations=5)))


def test_no_warning_when_patterns_suffice():
    truth = synthetic_transport((8, 8), (16, 16), footprint=2, rng=6)
    with warnings.catch_warnings():
        warnings.simplefilter("error", SamplingWarning)
        res = capture(rig_from_transports([truth]), "cs-romp", dict(patterns=64, b=3, iterations=3))
    assert res.transports[0].meta["warnings"] == []


def test_precomputed_plausibility_check_repairs_rows_with_a_wrong_support():
    # 20 % of the rows have 60 random non-zeros: their multiline support is wrong and
    # nearly fills the 32 patterns' degrees of freedom
    truth = synthetic_transport((12, 16), (16, 16), footprint=2, dense_fraction=0.2, dense_nnz=60, rng=7)
    rig = rig_from_transports([truth])
    dense_rows = np.diff(truth.levels[0].matrix.indptr) >= 60
    errs = {}
    for check in (False, True):
        est = capture(rig, "cs-precomputed", dict(patterns=32, plausibility=check)).transports[0]
        a = est.levels[0].matrix.to_dense()[:, :, 0]
        b = truth.levels[0].matrix.to_dense()[:, :, 0]
        assert np.all(np.isfinite(a))
        errs[check] = (
            np.linalg.norm(a[dense_rows] - b[dense_rows]) / np.linalg.norm(b[dense_rows]),
            np.linalg.norm(a[~dense_rows] - b[~dense_rows]) / np.linalg.norm(b[~dense_rows]),
        )
        if check:
            assert est.meta["recovery"]["fallback_rows"] > 0
    # the check halves the error of the wrong rows (measured 3.24 -> 1.66; an empty row
    # would score 1.0, so they are still not recovered) and does not hurt the sparse ones
    assert errs[True][0] < 0.6 * errs[False][0]
    assert errs[True][0] < 2.0
    assert errs[True][1] <= errs[False][1] + 0.02
