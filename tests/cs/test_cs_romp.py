"""The batched ROMP against a plain per-row reference, exact recovery, and its pieces."""

import itertools

import numpy as np
import pytest

from capture.cs.patterns import bernoulli_signs
from capture.cs.romp import Sensing, precomputed_batch, regularise, romp_batch, top_b


def reference_romp(y, phi, *, b, iterations, cap, stop=0.0, drop_tol=1e-2, initial=()):
    """Seed Fig. 5 for one row, written plainly: numpy lstsq on the support every iteration.

    y : (m, C); phi : (m, n). Returns (support list, coefficients (K, C)).
    """
    phi = phi.astype(np.float64)
    norms = np.linalg.norm(phi, axis=0)
    support: list[int] = []

    def try_add(j):
        a = phi[:, support]
        col = phi[:, j]
        if support:
            coef, *_ = np.linalg.lstsq(a, col, rcond=None)
            rest = np.linalg.norm(col - a @ coef)
        else:
            rest = np.linalg.norm(col)
        if rest > drop_tol * norms[j]:
            support.append(int(j))

    def solve():
        if not support:
            return np.zeros((0, y.shape[1])), y.copy()
        z, *_ = np.linalg.lstsq(phi[:, support], y, rcond=None)
        return z, y - phi[:, support] @ z

    stop = max(stop, 1e-6 * np.linalg.norm(y))
    for j in initial:
        if j >= 0 and len(support) < cap:
            try_add(j)
    z, r = solve()
    for _ in range(iterations):
        if np.linalg.norm(r) <= stop or len(support) >= cap:
            break
        u = phi.T @ r
        e = np.linalg.norm(u, axis=1) / norms
        e[support] = 0.0
        order = np.argsort(-e)[:b]
        a = e[order]
        best, best_energy = [], 0.0
        for s in range(b):
            run = [k for k in range(s, b) if a[s] < 2 * a[k]]
            energy = float(np.sum(a[run] ** 2))
            if energy > best_energy:
                best, best_energy = run, energy
        for k in best[: cap - len(support)]:
            try_add(order[k])
        z, r = solve()
    return support, z


def _sparse_rows(rng, n_rows, n, k, channels=1):
    t = np.zeros((n_rows, n, channels))
    for i in range(n_rows):
        cols = rng.choice(n, k, replace=False)
        t[i, cols] = rng.uniform(0.2, 1.0, (k, 1)) * rng.uniform(0.5, 1.0, (1, channels))
    return t


def _dense(res, n):
    out = np.zeros((res.indices.shape[0], n, res.values.shape[2]))
    for i in range(res.indices.shape[0]):
        v = res.indices[i] >= 0
        out[i, res.indices[i][v]] = res.values[i][v]
    return out


@pytest.mark.parametrize("channels,equal", [(1, True), (3, True), (1, False)])
def test_batched_romp_equals_the_per_row_reference(channels, equal):
    rng = np.random.default_rng(5)
    m, n, rows = 48, 512, 24
    phi = bernoulli_signs(2, m, n).astype(np.float64)
    if not equal:
        phi = phi * rng.uniform(0.5, 2.0, n)  # unequal column norms: correlations are normalised
    t = _sparse_rows(rng, rows, n, 6, channels)
    y = np.einsum("kj,ijc->ikc", phi, t)
    res = romp_batch(y, Sensing.from_matrix(phi), b=4, iterations=3)
    for i in range(rows):
        sup, z = reference_romp(y[i], phi, b=4, iterations=3, cap=12)
        got = res.indices[i][res.indices[i] >= 0]
        assert got.tolist() == sup, f"row {i}"
        np.testing.assert_allclose(res.values[i][res.indices[i] >= 0], z, rtol=1e-9, atol=1e-12)


def test_batched_precomputed_equals_the_per_row_reference():
    rng = np.random.default_rng(6)
    m, n, rows = 40, 400, 20
    phi = bernoulli_signs(4, m, n).astype(np.float64)
    t = _sparse_rows(rng, rows, n, 8)
    y = phi @ t[:, :, 0].T
    y = y.T[:, :, None]
    # initial support: 5 of the true columns and 3 wrong ones, −1 padded
    init = np.full((rows, 10), -1)
    for i in range(rows):
        true = np.flatnonzero(t[i, :, 0])
        init[i, :8] = np.concatenate([true[:5], rng.choice(np.setdiff1d(np.arange(n), true), 3, replace=False)])
    res = precomputed_batch(y, Sensing.from_matrix(phi), init, b=3, cycles=1)
    for i in range(rows):
        sup, z = reference_romp(y[i], phi, b=3, iterations=1, cap=13, initial=init[i])
        got = res.indices[i][res.indices[i] >= 0]
        assert got.tolist() == sup
        np.testing.assert_allclose(res.values[i][res.indices[i] >= 0], z, rtol=1e-9, atol=1e-12)


def test_romp_recovers_sparse_rows_exactly():
    rng = np.random.default_rng(7)
    m, n, rows, k = 64, 2048, 60, 4
    phi = bernoulli_signs(9, m, n)
    t = _sparse_rows(rng, rows, n, k)
    y = np.einsum("kj,ijc->ikc", phi.astype(np.float64), t)
    res = romp_batch(y, Sensing.from_matrix(phi), b=3, iterations=3)
    est = _dense(res, n)
    err = np.linalg.norm((est - t).reshape(rows, -1), axis=1) / np.linalg.norm(t.reshape(rows, -1), axis=1)
    # ROMP never removes a wrong column, so a few rows may keep a small error; most are exact
    assert np.median(err) < 1e-10
    assert np.mean(err < 1e-8) >= 0.8
    assert np.all(np.isfinite(est))


def test_precomputed_with_the_true_support_is_exact_with_few_patterns():
    rng = np.random.default_rng(8)
    m, n, rows, k = 24, 4096, 30, 12  # k = m / 2: identification alone could not do it
    phi = bernoulli_signs(1, m, n)
    t = _sparse_rows(rng, rows, n, k, channels=3)
    y = np.einsum("kj,ijc->ikc", phi.astype(np.float64), t)
    init = np.stack([np.flatnonzero(t[i, :, 0]) for i in range(rows)])
    res = precomputed_batch(y, Sensing.from_matrix(phi), init, b=0)
    est = _dense(res, n)
    assert np.max(np.abs(est - t)) < 1e-10
    assert np.all(res.residual <= 1e-9 * res.norm + 1e-12)


def test_top_b_equals_a_full_sort():
    rng = np.random.default_rng(0)
    for n in (64 * 200, 64 * 3, 1000):
        e = rng.random((40, n)).astype(np.float32)
        for b in (1, 3, 10):
            idx, val = top_b(e, b)
            ref = np.argsort(-e, axis=1)[:, :b]
            assert np.array_equal(idx, ref)
            assert np.array_equal(val, np.take_along_axis(e, ref, axis=1))


def test_regularise_picks_the_most_energetic_comparable_run():
    rng = np.random.default_rng(1)
    a = -np.sort(-rng.uniform(0, 1, (300, 6)) ** 3, axis=1)
    a[:5] = 0.0  # all-zero rows choose nothing
    chosen = regularise(a)
    assert not chosen[:5].any()
    for row, ch in zip(a[5:], chosen[5:]):
        sel = row[ch]
        assert sel.size >= 1 and sel.max() < 2 * sel.min()
        # brute force over every comparable subset: none has more energy
        best = max(
            float(np.sum(row[list(s)] ** 2))
            for r in range(1, 7)
            for s in itertools.combinations(range(6), r)
            if row[list(s)].max() < 2 * row[list(s)].min()
        )
        assert np.isclose(np.sum(sel**2), best)
