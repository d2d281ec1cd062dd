"""The gathering relight kernel, the transpose it runs on, and the two dual paths."""

import numpy as np
import pytest
import scipy.sparse as sp

from reflectance6d import relight
from reflectance6d.errors import ShapeError
from reflectance6d.relight_gather import TransposedColumns, gather_rows_into, pad4, transpose
from reflectance6d.relight_kernels import tile_order
from reflectance6d.relight_tasks import MemorySource, plan_column_tasks
from reflectance6d.store import ViewKey


def _random_csr(n, m, density, channels, vdtype, seed):
    rng = np.random.default_rng(seed)
    mat = sp.random(n, m, density=density, random_state=seed, format="csr")
    indptr = mat.indptr.astype(np.int64)
    indices = mat.indices.astype(np.uint32)
    values = rng.uniform(-1, 1, (indices.size, channels)).astype(vdtype)
    dense = np.zeros((n, m, channels))
    dense[np.repeat(np.arange(n), np.diff(indptr)), indices] = values.astype(np.float64)
    return indptr, indices, values, dense


@pytest.mark.parametrize("channels", [1, 2, 3, 4])
@pytest.mark.parametrize("vdtype", [np.float16, np.float32, np.float64])
def test_gather_equals_dense_product_both_ways(channels, vdtype):
    n, m = 61, 37
    indptr, indices, values, dense = _random_csr(n, m, 0.2, channels, vdtype, seed=channels)
    rng = np.random.default_rng(9)
    x = rng.uniform(-1, 1, (m, channels))
    out = np.full((n, channels), 0.25)  # accumulates into what is there
    gather_rows_into(indptr, indices, values, pad4(x), out, scale=0.5)
    np.testing.assert_allclose(out, 0.25 + 0.5 * np.einsum("ijc,jc->ic", dense, x), rtol=0, atol=1e-13)

    t_ptr, t_idx, t_val = transpose(indptr, indices, values, m)
    assert t_val.dtype == values.dtype and t_idx.dtype == np.uint32 and t_ptr[-1] == indices.size
    for j in range(m):  # rows of the transpose list camera pixels in ascending order
        assert np.all(np.diff(t_idx[t_ptr[j] : t_ptr[j + 1]].astype(np.int64)) > 0)
    y = rng.uniform(-1, 1, (n, channels))
    dual = np.zeros((m, channels))
    gather_rows_into(t_ptr, t_idx, t_val, pad4(y), dual)
    np.testing.assert_allclose(dual, np.einsum("ijc,ic->jc", dense, y), rtol=0, atol=1e-13)


def test_gather_row_range_and_visit_order_do_not_change_the_result():
    indptr, indices, values, dense = _random_csr(48, 30, 0.3, 3, np.float16, seed=3)
    x4 = pad4(np.random.default_rng(1).uniform(0, 1, (30, 3)))
    full = np.zeros((48, 3))
    gather_rows_into(indptr, indices, values, x4, full)
    part = np.zeros((24, 3))
    gather_rows_into(indptr, indices, values, x4, part, rows=(12, 36), order=tile_order(4, 6, 2))
    np.testing.assert_array_equal(part, full[12:36])


def test_gather_handles_empty_rows_and_single_entries():
    indptr = np.array([0, 0, 1, 1, 3], np.int64)  # rows with 0, 1, 0 and 2 entries
    indices = np.array([2, 0, 2], np.uint32)
    values = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]], np.float32)
    x = np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 0.0], [2.0, 3.0, 4.0]])
    out = np.zeros((4, 3))
    gather_rows_into(indptr, indices, values, pad4(x), out)
    np.testing.assert_array_equal(out, [[0, 0, 0], [2, 6, 12], [0, 0, 0], [4 + 14, 5 + 24, 6 + 36]])


def test_gather_rejects_bad_arguments():
    indptr, indices, values, _ = _random_csr(10, 8, 0.3, 3, np.float32, seed=4)
    x4 = pad4(np.zeros((8, 3)))
    with pytest.raises(ShapeError, match="x4"):
        gather_rows_into(indptr, indices, values, np.zeros((8, 3)), np.zeros((10, 3)))
    with pytest.raises(ShapeError, match="outside x4"):
        gather_rows_into(indptr, indices, values, pad4(np.zeros((2, 3))), np.zeros((10, 3)))
    with pytest.raises(ShapeError, match="out must be"):
        gather_rows_into(indptr, indices, values, x4, np.zeros((10, 2)))
    with pytest.raises(ShapeError, match="channels"):
        gather_rows_into(indptr, indices, np.zeros((indices.size, 5)), x4, np.zeros((10, 5)))
    with pytest.raises(ShapeError, match="order"):
        gather_rows_into(indptr, indices, values, x4, np.zeros((10, 3)), order=np.arange(9))
    with pytest.raises(ShapeError, match="outside"):
        transpose(indptr, indices, values, 3)


def _memory(views):
    return MemorySource.from_transports({ViewKey(k // 2, k % 2): v for k, v in enumerate(views)}, row_block=4)


def test_dual_by_columns_and_by_rows_agree_with_transport_dual(views):
    """A dense light takes the transposed path, a small spot the row path; both equal
    the sum of Transport.dual over views (two-level hierarchical views, shared grids)."""
    mem = _memory(views)
    csr_bytes = mem.nbytes
    keys = mem.keys()
    y0 = relight.normalise_lights(mem, {k: 1.0 for k in keys})
    assert not relight._use_columns(mem, y0, relight._active_row_blocks(mem, y0))  # no copies yet: rows
    mem.build_transposed()
    rng = np.random.default_rng(5)
    dense = {k: rng.uniform(0, 1, views[i].camera_shape + (3,)) for i, k in enumerate(keys)}
    spot = {keys[0]: relight.spot_pattern(views[0].camera_shape, (3, 1), 1.0)}
    for lights, uses_columns in [(dense, True), (spot, False)]:
        ref = sum(views[i].dual(lights[k]) for i, k in enumerate(keys) if k in lights)
        y = relight.normalise_lights(mem, lights)
        assert relight._use_columns(mem, y, relight._active_row_blocks(mem, y)) is uses_columns
        for ex in ("serial", "threads:3"):
            got = relight.dual(mem, lights, executor=ex)
            assert np.abs(got - ref).max() <= 1e-12 * np.abs(ref).max()
    # the transposed copies (float32 values: transposed CSRs) are cached, one per view
    # and level, and counted in nbytes, as are the spare lights the dense dual left for
    # the next (one float64 4-lane light per view)
    expected = sum((lv.grid.n_blocks + 1) * 8 + lv.matrix.nnz * (4 + 3 * 4) for v in views for lv in v.levels)
    spares = sum(np.prod(v.camera_shape) * 4 * 8 for v in views)
    assert all(isinstance(mem.columns(k, l), TransposedColumns) for k in keys for l in range(2))
    assert len(mem._columns) == 2 * len(keys) and mem.nbytes - csr_bytes == expected + spares


def test_column_tasks_cover_every_block_once_and_balance_entries(views):
    mem = _memory(views)
    keys = mem.keys()
    tasks = plan_column_tasks(mem, keys, 4)
    covered: dict[str, np.ndarray] = {}
    per_task = []
    for gid, j0, j1, pairs in tasks:
        grid = next(lv.grid for lv in mem.view(pairs[0][0]).levels if relight.grid_id(lv.grid) == gid)
        covered.setdefault(gid, np.zeros(grid.n_blocks, int))[j0:j1] += 1
        per_task.append(sum(int(mem.columns(k, l).work[j1] - mem.columns(k, l).work[j0]) for k, l in pairs))
    for gid, c in covered.items():
        assert np.all(c <= 1)
        # blocks no task covers have no entries in any view
        total = sum(mem.columns(k, l).work for k in keys for l, lv in enumerate(mem.view(k).levels)
                    if relight.grid_id(lv.grid) == gid)
        assert np.all(np.diff(total)[c == 0] == 0)
    assert sum(per_task) == sum(v.nnz for v in views)
    assert max(per_task) < 2.5 * sum(per_task) / len(per_task)


@pytest.mark.parametrize("channels", [1, 2, 3])
def test_scatter_and_primal_kernels_read_every_float16_value_exactly(channels):
    """The row kernels convert float16 bits in the CPU (no lookup table): every finite
    float16 — subnormals, ±0, the largest 65504 — reaches the float64 sums unchanged.
    One entry per output row/column, so the products are exact."""
    from reflectance6d.relight_kernels import matvec, rmatvec_into

    bits = np.arange(0, 65536, dtype=np.uint32).astype(np.uint16)
    vals = bits.view(np.float16)
    vals = vals[np.isfinite(vals)]  # writers never store inf or NaN
    n = vals.size // channels * channels
    vals = vals[:n].reshape(-1, channels)
    m = vals.shape[0]
    assert np.float16(65504) in vals and np.float16(2.0**-24) in vals  # the largest and the smallest subnormal
    indptr = np.arange(m + 1, dtype=np.int64)
    indices = np.arange(m, dtype=np.uint32)[::-1].copy()  # row i → column m - 1 - i
    y = np.full((m, channels), 0.5)
    out = np.zeros((m, channels))
    rmatvec_into(indptr, indices, vals, y, out)
    exact = vals.astype(np.float64) * 0.5
    np.testing.assert_array_equal(out[::-1], exact)
    np.testing.assert_array_equal(matvec(indptr, indices, vals, np.full((m, channels), 0.5)), exact)
