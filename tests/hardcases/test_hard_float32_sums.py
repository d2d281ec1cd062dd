"""Hard case: relighting sums over 80 positions of float32 transport data.

Values span six decades (1e-3 .. 1e3). The reference is the exactly rounded sum
(``math.fsum``) of the float32 data in float64. Relighting must match it to float64
rounding, far better than accumulating in float32 does on the same data — which the
test measures too, so the bound is shown to matter.
"""

import math

import numpy as np
import pytest

from reflectance6d.accuracy.synthetic import random_float32_transports
from reflectance6d.errors import ShapeError
from reflectance6d.relight import area_light, dual, primal

N_POS, CAM, PROJ = 80, (12, 16), (8, 8)


@pytest.fixture(scope="module")
def positions():
    ts = random_float32_transports(N_POS, CAM, PROJ, channels=3, rng=np.random.default_rng(0))
    assert all(t.levels[0].matrix.data.dtype == np.float32 for t in ts)
    return ts


def _exact_dual(ts, weights):
    """fsum over every (position, camera pixel) term of Σ_k w_k T_kᵀ 1 per projector pixel."""
    n = PROJ[0] * PROJ[1]
    terms = [[[] for _ in range(3)] for _ in range(n)]
    for w, t in zip(weights, ts):
        m = t.levels[0].matrix
        for j, v in zip(m.indices, m.data.astype(np.float64)):
            for c in range(3):
                terms[j][c].append(w * v[c])
    return np.array([[math.fsum(terms[j][c]) for c in range(3)] for j in range(n)])


def _float32_dual(ts, weights):
    """The same sum accumulated in float32, position by position."""
    acc = np.zeros((PROJ[0] * PROJ[1], 3), np.float32)
    for w, t in zip(weights, ts):
        m = t.levels[0].matrix
        part = np.zeros_like(acc)
        np.add.at(part, m.indices, m.data * np.float32(w))
        acc += part
    return acc


def test_area_light_over_80_float32_positions_is_exact_to_float64(positions):
    weights = [1.0 if k < 40 else 0.25 for k in range(N_POS)]
    field = {f"{k}:0": t for k, t in enumerate(positions)}
    got = area_light(field, {f"{k}:0": w for k, w in enumerate(weights)}, upsample="box").reshape(-1, 3)
    ref = _exact_dual(positions, weights)
    assert np.all(np.isfinite(got)) and got.dtype == np.float64
    err = np.max(np.abs(got - ref) / ref)
    naive = np.max(np.abs(_float32_dual(positions, weights) - ref) / ref)
    assert err < 1e-12
    assert naive > 1e-8 > 1e4 * err  # float32 accumulation is measurably worse on this data


def test_dual_with_a_light_field_and_primal_of_80_positions(positions):
    rng = np.random.default_rng(1)
    lights = {f"{k}:0": rng.uniform(0, 1, CAM + (3,)).astype(np.float32) for k in range(N_POS)}
    got = dual({f"{k}:0": t for k, t in enumerate(positions)}, lights, upsample="box").reshape(-1, 3)
    ref = np.zeros_like(got)
    for k, t in enumerate(positions):
        dense = t.levels[0].matrix.to_dense()  # float64 of the float32 data
        ref += np.einsum("ijc,ic->jc", dense, lights[f"{k}:0"].reshape(-1, 3).astype(np.float64))
    assert np.max(np.abs(got - ref) / np.abs(ref)) < 1e-12
    pattern = rng.uniform(0, 1, PROJ + (3,))
    out = primal({f"{k}:0": t for k, t in enumerate(positions)}, pattern)
    for k in (0, 41, 79):
        dense = positions[k].levels[0].matrix.to_dense()
        want = np.einsum("ijc,jc->ic", dense, pattern.reshape(-1, 3)).reshape(CAM + (3,))
        np.testing.assert_allclose(out[(k, 0)], want, rtol=1e-12)
        np.testing.assert_allclose(positions[k].primal(pattern), want, rtol=1e-12)


def test_non_finite_lights_are_refused(positions):
    field = {f"{k}:0": t for k, t in enumerate(positions[:2])}
    bad = np.ones(CAM)
    bad[3, 4] = np.nan
    with pytest.raises(ShapeError, match="NaN"):
        dual(field, {"0:0": bad, "1:0": 1.0})
