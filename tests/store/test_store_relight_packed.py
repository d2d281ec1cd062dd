"""Packed columns (float16 transports, 8 bytes per entry): format, products, hard cases."""

import pickle
from concurrent.futures import Executor, Future

import numpy as np
import pytest
import scipy.sparse as sp

from reflectance6d import relight
from reflectance6d.errors import ShapeError
from reflectance6d.executors import SerialExecutor, shares_memory
from reflectance6d.relight_gather import TransposedColumns, transpose
from reflectance6d.relight_packed import CHUNK, MAX_OFFSET, QUAD, TAIL, PackedColumns, pack_columns, pack_rows, packable
from reflectance6d.relight_tasks import MemorySource
from reflectance6d.store import FieldStore, ViewKey

PROJECTOR = (24, 40)


def _packed(indptr, indices, values, n_cols):
    n = indptr.shape[0] - 1
    return pack_columns(*transpose(indptr, indices, values, n_cols), n), TransposedColumns.of(
        indptr, indices, values, n_cols, n)


def _field(path, views, positions=2, value_dtype="float16"):
    """A field of ``positions`` positions of two views each (views[2k], views[2k + 1])."""
    s = FieldStore.create(path, projector_shape=PROJECTOR, channels=3, row_block=4, value_dtype=value_dtype)
    for k in range(positions):
        s.write_position(k, views[2 * k : 2 * k + 2])
    return s


def _random_csr(n, m, density, channels, seed):
    rng = np.random.default_rng(seed)
    mat = sp.random(n, m, density=density, random_state=seed, format="csr")
    # magnitudes over 10 decades, both signs: float16 keeps them to 11 bits
    mag = 10.0 ** rng.uniform(-5, 4, (mat.nnz, channels))
    values = (mag * rng.choice([-1, 1], mag.shape)).astype(np.float16)
    return mat.indptr.astype(np.int64), mat.indices.astype(np.uint32), values


def _reference(indptr, indices, values, y, m):
    """(Tᵀ y, |T|ᵀ |y|) in float64 from scipy, per channel."""
    n = indptr.shape[0] - 1
    ref, mag = [], []
    for c in range(values.shape[1]):
        t = sp.csr_matrix((values[:, c].astype(np.float64), indices, indptr), shape=(n, m))
        ref.append(t.T @ y[:, c])
        mag.append(abs(t).T @ np.abs(y[:, c]))
    return np.stack(ref, 1), np.stack(mag, 1)


@pytest.mark.parametrize("channels", [1, 2, 3])
def test_packed_dual_is_within_float32_rounding_of_the_float64_product(channels):
    n, m = 300, 57
    indptr, indices, values = _random_csr(n, m, 0.2, channels, seed=channels)
    pc, tc = _packed(indptr, indices, values, m)
    rng = np.random.default_rng(4)
    y = rng.uniform(-2, 2, (n, channels))
    ref, mag = _reference(indptr, indices, values, y, m)
    x, factor = pc.light(y)
    out = np.full((m, channels), 0.5)  # accumulates into what is there
    pc.dual_into(x, out, 0, m, scale=-0.25 * factor)
    # float32 products and ≤ CHUNK-term float32 sums: a few ulps of Σ|T||y|
    assert np.all(np.abs(out - (0.5 - 0.25 * ref)) <= 1e-6 * 0.25 * mag + 1e-300)
    # and the float64 gather (the reference path) agrees to float64 rounding
    x64, f64 = tc.light(y)
    out64 = np.zeros((m, channels))
    tc.dual_into(x64, out64, 0, m, scale=f64)
    assert np.all(np.abs(out64 - ref) <= 1e-13 * mag)
    # a column range alone gives the same values as in the full product
    part = np.zeros((20, channels))
    pc.dual_into(x, part, 17, 37, scale=factor)
    full = np.zeros((m, channels))
    pc.dual_into(x, full, 0, m, scale=factor)
    np.testing.assert_array_equal(part, full[17:37])


def _as_float16(dense):
    """The dense (pixels, columns, C) values as float16 would store them, in float64."""
    return dense.astype(np.float16).astype(np.float64)


def test_stream_format_headers_records_and_padding():
    # 3 camera pixels × 4 columns: column 0 empty, 1 has pixels 0 and 2, 2 has pixel 1,
    # 3 has all three
    dense = np.zeros((3, 4, 3))
    dense[0, 1] = (1.0, 2.0, 3.0)
    dense[2, 1] = (-0.5, 0.25, 4.0)
    dense[1, 2] = (8.0, 0.0, -1.0)
    dense[:, 3] = ((1.0, 1.0, 1.0), (2.0, 2.0, 2.0), (3.0, 3.0, 3.0))
    mat = sp.csr_matrix(np.abs(dense).sum(2))
    indptr, indices = mat.indptr.astype(np.int64), mat.indices.astype(np.uint32)
    values = dense[np.repeat(np.arange(3), np.diff(indptr)), indices].astype(np.float16)
    pc, _ = _packed(indptr, indices, values, 4)

    def rec(v, off):
        bits = np.asarray(v, np.float16).view(np.uint16).astype(np.uint64)
        return int(bits[0] | bits[1] << 16 | bits[2] << 32 | np.uint64(off) << 48)

    def head(base, n, more=0):
        return base | n << 32 | more << 63

    # segments are padded with zero records to a multiple of QUAD = 4
    expected = [head(0, 0),                                                           # column 0
                head(0, 4), rec(dense[0, 1], 0), rec(dense[2, 1], 2), 0, 0,          # column 1
                head(1, 4), rec(dense[1, 2], 0), 0, 0, 0,                            # column 2
                head(0, 4), rec(dense[0, 3], 0), rec(dense[1, 3], 1), rec(dense[2, 3], 2), 0]
    assert QUAD == 4
    assert pc.stream.tolist() == expected + [0] * TAIL  # TAIL zero words for the look-ahead
    assert pc.offsets.tolist() == [0, 1, 6, 11, 16]
    assert pc.nbytes == (16 + TAIL) * 8 + 5 * 8
    # the product walks from column to column through the headers (an empty column and
    # a padded one on the way), from any first column
    y = np.array([[1.0, 10.0, 100.0], [2.0, 20.0, 200.0], [3.0, 30.0, 300.0]])
    x, factor = pc.light(y)
    ref = np.einsum("ijc,ic->jc", _as_float16(dense), y)
    for j0 in range(4):
        out = np.zeros((4 - j0, 3))
        pc.dual_into(x, out, j0, 4, scale=factor)
        np.testing.assert_array_equal(out, ref[j0:])


def test_wide_columns_take_several_segments_and_stay_exact():
    n = 200_000
    rows = np.array([0, MAX_OFFSET, MAX_OFFSET + 1, 140_000, n - 1])  # spans of 65535 and more
    indptr = np.zeros(n + 1, np.int64)
    indptr[rows + 1] = 1
    indptr = np.cumsum(indptr)
    indices = np.zeros(rows.size, np.uint32)  # all in column 0
    values = np.arange(1, 16, dtype=np.float16).reshape(5, 3)
    pc, _ = _packed(indptr, indices, values, 2)
    heads = [int(pc.stream[0])]
    w = 0
    while heads[-1] >> 63:
        w += 1 + ((heads[-1] >> 32) & 0x7FFFFFFF)
        heads.append(int(pc.stream[w]))
    # [0, 65535], [65536] (140000 is 74464 past it), [140000, 199999]; each of 2 entries
    # padded to QUAD records
    assert [(h & 0xFFFFFFFF, (h >> 32) & 0x7FFFFFFF) for h in heads] == [(0, 4), (MAX_OFFSET + 1, 4), (140_000, 4)]
    y = np.random.default_rng(0).uniform(0, 1, (n, 3))
    x, factor = pc.light(y)
    out = np.zeros((2, 3))
    pc.dual_into(x, out, 0, 2, scale=factor)
    ref = (values.astype(np.float64) * y[rows]).sum(0)
    np.testing.assert_allclose(out[0], ref, rtol=1e-6)
    assert np.all(out[1] == 0)


def test_long_columns_are_summed_in_float32_only_in_short_chunks():
    """One big term then 4999 ones: a float32 running sum would drop every one that
    lands in the big term's accumulator lane group (~1250); chunks of CHUNK entries
    summed into float64 lose at most the ones of the first chunk's group (CHUNK / 4 = 16)."""
    n = 5000
    indptr = np.arange(n + 1, dtype=np.int64)
    indices = np.zeros(n, np.uint32)
    values = np.ones((n, 1), np.float16)
    y = np.ones((n, 1))
    y[0] = 2.0**24
    pc, _ = _packed(indptr, indices, values, 1)
    x, factor = pc.light(y)
    out = np.zeros((1, 1))
    pc.dual_into(x, out, 0, 1, scale=factor)
    exact = 2.0**24 + (n - 1)
    assert CHUNK == 64 and abs(out[0, 0] - exact) <= 16


@pytest.mark.parametrize("magnitude", [1e-200, 1e200])
def test_lights_beyond_float32_range_are_rescaled_not_overflowed(magnitude):
    indptr, indices, values = _random_csr(80, 30, 0.3, 3, seed=5)
    pc, _ = _packed(indptr, indices, values, 30)
    y = np.random.default_rng(6).uniform(0, 1, (80, 3)) * magnitude
    ref, mag = _reference(indptr, indices, values, y, 30)
    x, factor = pc.light(y)
    assert np.all(np.isfinite(x)) and np.abs(x).max() <= 1.0
    out = np.zeros((30, 3))
    pc.dual_into(x, out, 0, 30, scale=factor)
    assert np.all(np.abs(out - ref) <= 1e-6 * mag)


def test_lights_in_range_go_unscaled_and_match_the_scaled_product_bit_for_bit():
    """One pass converts the light and finds its peak: within [2⁻⁶⁴, 2⁶⁴] the factor is
    1, and the product equals the one with the light divided by a power of two near its
    peak (the old way) exactly; only lights beyond that range are converted again."""
    indptr, indices, values = _random_csr(120, 40, 0.3, 3, seed=11)
    pc, _ = _packed(indptr, indices, values, 40)
    rng = np.random.default_rng(12)
    for magnitude, expect_unit in [(1.0, True), (2.0**60, True), (2.0**-60, True), (2.0**70, False), (2.0**-70, False)]:
        y = rng.uniform(-1, 1, (120, 3)) * magnitude
        x, factor = pc.light(y)
        assert (factor == 1.0) == expect_unit
        if expect_unit:
            np.testing.assert_array_equal(x[:, :3], y.astype(np.float32))
        assert not x[:, 3].any()
        e = 2.0 ** np.frexp(np.abs(y).max())[1]
        x_scaled = np.zeros_like(x)
        x_scaled[:, :3] = (y / e).astype(np.float32)
        out, ref = np.zeros((40, 3)), np.zeros((40, 3))
        pc.dual_into(x, out, 0, 40, scale=0.5 * factor)
        pc.dual_into(x_scaled, ref, 0, 40, scale=0.5 * e)
        np.testing.assert_array_equal(out, ref)
    x, factor = pc.light(np.zeros((120, 1)))  # a dark light: no division by its peak
    assert factor == 1.0 and not x.any()


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_lights_are_named_by_both_column_forms(bad):
    indptr, indices, values = _random_csr(30, 10, 0.3, 3, seed=13)
    pc, tc = _packed(indptr, indices, values, 10)
    y = np.ones((30, 3))
    y[7, 2] = bad
    y[9, 0] = bad
    for form in (pc, tc):
        with pytest.raises(ShapeError, match="light of view 3:0 contains 2 NaN or infinite values"):
            form.light(y, name="light of view 3:0")
    with pytest.raises(ShapeError, match=r"expected \(n, C ≤ 4\)"):
        pc.light(np.ones((30, 5)))


def test_dual_by_columns_and_by_rows_reject_a_non_finite_light(tmp_path, views):
    """The dual defers the NaN/inf check to its product: by columns the pass preparing
    the lights makes it, by rows a check before the tasks; both name the view."""
    s = _field(tmp_path / "n.r6d", views, positions=1)
    mem = MemorySource.from_store(s, transposed=True)
    lights = {k: np.ones(views[0].camera_shape + (3,)) for k in mem.keys()}
    lights[ViewKey(0, 1)][3, 4, 1] = np.nan
    for source, product in [(mem, "columns"), (mem, "auto"), (mem, "rows"), (s, "auto")]:
        with pytest.raises(ShapeError, match="light pattern of view 0:1 contains 1 NaN or infinite values"):
            relight.dual(source, lights, product=product, executor="threads:2")


def test_packing_and_products_reject_bad_input():
    indptr, indices, values = _random_csr(10, 8, 0.4, 3, seed=7)
    t = transpose(indptr, indices, values, 8)
    assert packable(values) and not packable(values.astype(np.float32))
    assert not packable(np.zeros((3, 4), np.float16))
    with pytest.raises(ShapeError, match="float16"):
        pack_columns(t[0], t[1], t[2].astype(np.float32), 10)
    with pytest.raises(ShapeError, match="outside"):
        pack_columns(*t, 5)
    j = int(np.argmax(np.diff(t[0]) >= 2))  # a column with two entries or more: swap them
    idx = t[1].copy()
    idx[t[0][j]], idx[t[0][j] + 1] = idx[t[0][j] + 1], idx[t[0][j]]
    with pytest.raises(ShapeError, match=f"column {j}: camera pixels are not strictly ascending"):
        pack_columns(t[0], idx, t[2], 10)
    pc = pack_columns(*t, 10)
    x, _ = pc.light(np.ones((10, 3)))
    with pytest.raises(ShapeError, match="TAIL zeros"):  # the light prefetch reads that far past the end
        PackedColumns(pc.offsets, pc.stream[:-1], pc.channels, pc.n_camera)
    with pytest.raises(ShapeError, match="light"):
        pc.dual_into(x[:5], np.zeros((8, 3)), 0, 8)
    with pytest.raises(ShapeError, match="light"):
        pc.dual_into(x.astype(np.float64), np.zeros((8, 3)), 0, 8)
    with pytest.raises(ShapeError, match="out"):
        pc.dual_into(x, np.zeros((8, 2)), 0, 8)
    with pytest.raises(ShapeError, match="columns"):
        pc.dual_into(x, np.zeros((9, 3)), 0, 9)


def test_float16_field_in_memory_packs_and_relights_like_the_store(tmp_path, views):
    """A float16 field loaded with its transposes holds them packed (8 B per entry plus
    one header per column and segment); its dual by columns equals the rows product on
    the store within float32 rounding of the float16 values."""
    s = _field(tmp_path / "h.r6d", views)
    mem = MemorySource.from_store(s)
    csr_bytes = mem.nbytes
    mem.build_transposed()
    forms = [mem.columns(k, l) for k in mem.keys() for l in range(2)]
    assert all(isinstance(f, PackedColumns) for f in forms)
    nnz = sum(lv.matrix.nnz for v in views[:4] for lv in v.levels)
    words = sum(f.stream.size for f in forms)
    n_cols = sum(f.n_cols for f in forms)
    assert nnz + n_cols <= words <= 1.5 * nnz + n_cols  # records, headers, ≤ 1 pad per segment
    assert mem.nbytes - csr_bytes == sum(f.nbytes for f in forms)
    rng = np.random.default_rng(8)
    lights = {k: rng.uniform(0, 1, views[0].camera_shape + (3,)) for k in mem.keys()}
    by_rows = relight.dual(s, lights, upsample="box")
    for ex in ("serial", "threads:2"):
        by_cols = relight.dual(mem, lights, upsample="box", product="columns", executor=ex)
        assert np.abs(by_cols - by_rows).max() <= 1e-6 * np.abs(by_rows).max()
    assert relight._use_columns(mem, relight.normalise_lights(mem, lights),
                                relight._active_row_blocks(mem, relight.normalise_lights(mem, lights)))
    assert ViewKey(1, 1) in mem.keys()


class _CopyingExecutor(Executor):
    """Runs each task at submit on pickled copies of its arguments, as a process pool
    would: the tasks cannot write into the caller's arrays and must return theirs."""

    def submit(self, fn, /, *args, **kwargs):
        f = Future()
        f.set_result(fn(*pickle.loads(pickle.dumps(args)), **kwargs))
        return f


def test_columns_tasks_add_in_place_only_where_the_executor_shares_memory(tmp_path, views):
    """Serial and thread executors let each task add its block range into the dual's
    own output; any other executor gets copies back; the images are bit for bit equal,
    for the pixel grid and for a coarse level's (upsampled) blocks."""
    s = _field(tmp_path / "p.r6d", views)
    mem = MemorySource.from_store(s, transposed=True)
    assert {lv.grid.is_pixels for k in mem.keys() for lv in mem.view(k).levels} == {True, False}
    rng = np.random.default_rng(9)
    lights = {k: rng.uniform(0, 1, views[0].camera_shape + (3,)) for k in mem.keys()}
    assert shares_memory(SerialExecutor()) and not shares_memory(_CopyingExecutor())
    copied = relight.dual(mem, lights, product="columns", executor=_CopyingExecutor())
    for ex in ("serial", "threads:2"):
        np.testing.assert_array_equal(relight.dual(mem, lights, product="columns", executor=ex), copied)
    by_rows = relight.dual(s, lights)
    assert np.abs(copied - by_rows).max() <= 1e-6 * np.abs(by_rows).max()


def test_scalar_weights_are_lit_in_place_by_every_product(tmp_path, views):
    """A scalar weight becomes a read-only broadcast (no per-pixel array is made); the
    lit-block scan, both light conversions and the rows product read it as it is, and
    every path gives the weighted sum of the views' uniform duals. A zero weight lights
    nothing."""
    s = _field(tmp_path / "w.r6d", views)
    s32 = _field(tmp_path / "w32.r6d", views, value_dtype="float32")
    weights = {(0, 0): 0.5, (0, 1): 2.0, (1, 0): 0.0, (1, 1): -1.25}
    src = relight.as_source(s)
    y = relight.normalise_lights(src, weights)
    assert all(v.strides == (0, 0) and not v.flags.writeable for v in y.values())
    active = relight._active_row_blocks(src, y)
    assert not active[ViewKey(1, 0)].any() and active[ViewKey(0, 1)].all()
    ref = sum(w * views[2 * p + v].dual(np.ones(views[0].camera_shape)) for (p, v), w in weights.items())
    for field, products in [(s, ["rows"]), (MemorySource.from_store(s, transposed=True), ["columns", "rows"]),
                            (MemorySource.from_store(s32, transposed=True), ["columns"])]:
        for product in products:
            for ex in ("serial", "threads:2"):
                got = relight.dual(field, weights, product=product, executor=ex)
                assert np.abs(got - ref).max() <= 2e-3 * np.abs(ref).max(), (product, ex)  # float16 values
    # and the float32 field's columns (float64 gather) match its own views to rounding
    got32 = relight.dual(MemorySource.from_store(s32, transposed=True), weights, product="columns")
    assert np.abs(got32 - ref).max() <= 1e-6 * np.abs(ref).max()


def test_packed_rows_sort_what_is_unsorted_and_multiply_like_the_csr():
    """pack_rows packs a CSR by rows (the packed form's product over a row is T x);
    rows out of order are sorted in a copy, the caller's arrays are left alone."""
    n, m = 200, 70
    indptr, indices, values = _random_csr(n, m, 0.25, 3, seed=21)
    shuffled_idx, shuffled_val = indices.copy(), values.copy()
    rng = np.random.default_rng(22)
    for r in range(0, n, 3):  # every third row reversed or shuffled
        a, b = indptr[r], indptr[r + 1]
        perm = rng.permutation(b - a)
        shuffled_idx[a:b], shuffled_val[a:b] = indices[a:b][perm], values[a:b][perm]
    before = shuffled_idx.copy()
    packed = pack_rows(indptr, shuffled_idx.astype(np.int32), shuffled_val, m)
    np.testing.assert_array_equal(shuffled_idx, before)
    np.testing.assert_array_equal(packed.stream, pack_rows(indptr, indices, values, m).stream)
    x = rng.uniform(-1, 1, (m, 3))
    ref, mag = [], []
    for c in range(3):
        t = sp.csr_matrix((values[:, c].astype(np.float64), indices, indptr), shape=(n, m))
        ref.append(t @ x[:, c])
        mag.append(abs(t) @ np.abs(x[:, c]))
    ref, mag = np.stack(ref, 1), np.stack(mag, 1)
    light, factor = packed.light(x)
    out = np.zeros((n, 3))
    packed.dual_into(light, out, 0, n, scale=factor)
    assert np.all(np.abs(out - ref) <= 1e-6 * mag + 1e-300)
    dup = indices.copy()
    r = int(np.argmax(np.diff(indptr) >= 2))
    dup[indptr[r] + 1] = dup[indptr[r]]
    with pytest.raises(ShapeError, match=f"row {r}: a column index appears twice"):
        pack_rows(indptr, dup, values, m)
    with pytest.raises(ShapeError, match="negative"):
        pack_rows(indptr, np.full(indices.size, -1, np.int32), values, m)
    with pytest.raises(ShapeError, match="float16"):
        pack_rows(indptr, indices, values.astype(np.float32), m)
    with pytest.raises(ShapeError, match="32-bit"):
        pack_rows(indptr, indices.astype(np.int64), values, m)


def test_primal_over_packed_rows_matches_the_csr_product(tmp_path, views):
    """A MemorySource with packed rows gives every float16 level's primal from them
    (float32 products), equal to the CSR's to float32 rounding; the same for any
    executor; float32 levels keep the CSR; the packed rows count in nbytes."""
    s = _field(tmp_path / "r.r6d", views)
    pattern = np.random.default_rng(23).uniform(0, 1, PROJECTOR + (3,))
    plain = MemorySource.from_store(s)
    ref = relight.primal(plain, pattern)
    packed = MemorySource.from_store(s, packed_rows=True)
    keys = packed.keys()
    forms = [packed.packed_rows(k, l) for k in keys for l in range(2)]
    assert all(isinstance(f, PackedColumns) for f in forms)
    assert plain.packed_rows(keys[0], 0) is None and relight.as_source(s).packed_rows(keys[0], 0) is None
    assert packed.nbytes - plain.nbytes == sum(f.nbytes for f in forms)
    images = [relight.primal(packed, pattern, executor=ex) for ex in ("serial", "threads:2", "threads:5")]
    for k in keys:
        assert np.abs(images[0][k] - ref[k]).max() <= 1e-6 * np.abs(ref[k]).max()
        for other in images[1:]:
            np.testing.assert_array_equal(other[k], images[0][k])  # each row's sum is its own
    s32 = _field(tmp_path / "r32.r6d", views, positions=1, value_dtype="float32")
    m32 = MemorySource.from_store(s32, packed_rows=True)
    assert m32.packed_rows(m32.keys()[0], 0) is None
    got = relight.primal(m32, pattern)
    for i, k in enumerate(m32.keys()):
        assert np.abs(got[k] - views[i].primal(pattern)).max() <= 1e-12 * np.abs(got[k]).max()
