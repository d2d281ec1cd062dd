"""Packed columns: the dual ``p'' = Tᵀ c''`` over float16 transports in one 8-byte word per entry.

The transposed matrix of one view and level (projector blocks × camera pixels) is held
as a single stream of little-endian uint64 words, column after column:

- a *segment header* ``base | n << 32 | more << 63``: ``base`` the first camera pixel of
  the segment, ``n`` (a multiple of :data:`QUAD`) the number of records that follow,
  ``more`` set when the column goes on in another segment;
- ``n`` *records* ``v0 | v1 << 16 | v2 << 32 | offset << 48``: the entry's (up to) three
  channels as float16 bits and its camera pixel ``base + offset``. A column's camera
  pixels are ascending; a segment ends where the offset would exceed 65535, so any
  column fits (a wide one takes several segments). A segment is padded with zero
  records to a multiple of 4 (1.5 records per segment on average), so the product's
  loop takes four records a step with no tail to branch into: the tail's unpredictable
  branch cost more than the padding's bytes (−11 % time for +5 % bytes on the
  benchmark's field).

The stream array has :data:`TAIL` zero words past its last column: the product reads
records that far ahead to prefetch their light (see :func:`_column_dot`).

Every column has at least one header (an empty one: ``n = 0``), so ``offsets[j]`` (the
word where column ``j`` starts) is all a task needs to start anywhere; from there the
product follows the headers (the last segment of a column ends where the next column
starts) and reads no more of ``offsets``: one stream, no second one per column. (Reading
``offsets[j]`` per column cost 6–8 % more time.)

Against the transposed CSR of :mod:`reflectance6d.relight_gather` (4-byte index + 6-byte
values per entry, two streams) this reads 8 bytes per entry from one stream, and the
inner loop (LLVM IR, :func:`_column_dot`) handles two entries per vector operation: one
16-byte load of two records, the offset lanes masked off, one float16 → float32
conversion of 8 lanes, two 16-byte loads of the light and one fused multiply-add. It
also prefetches the light of two records :data:`_LIGHT_AHEAD` words ahead (with the
current segment's base: a guess once that record is in another column, right as long
as it is in this one). The light's misses, not the stream's bytes, bounded the loop:
a projector row's columns read ~14 k camera pixels, new ones each row, and the hint
took 13–15 % off the time.

The same form serves the primal ``c = T p`` when built from the rows of the CSR
(:func:`pack_rows`: rows in the columns' place, the pattern as the light).

Precision: products are formed in float32 (the light is rounded to float32, relative
error ≤ 6·10⁻⁸, far below the float16 values' own 5·10⁻⁴) and summed in float32 over at
most :data:`CHUNK` entries of a column; those partial sums, the columns and all views
and levels are summed in float64. Only float16 values with at most 3 channels pack;
other transports use the float64 gather of :mod:`~reflectance6d.relight_gather`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from .errors import ShapeError
from .relight_gather import _LANES, _add_lanes, _fill4, light_out
from .relight_kernels import _declare, _prefetch, _prefetch_write
from .transport import check_finite_values

__all__ = ["PackedColumns", "pack_columns", "pack_rows", "packable", "warm_up", "CHUNK", "MAX_OFFSET", "QUAD", "TAIL"]

CHUNK = 64  # records summed in float32 before the float64 accumulator takes them
MAX_OFFSET = 0xFFFF  # largest camera-pixel offset from a segment's base
QUAD = 4  # records per loop step; segments are padded to a multiple of it
_PREFETCH_WORDS = 256  # software prefetch distance along the stream (2 KiB)
_LIGHT_AHEAD = 32  # words ahead whose records' light is prefetched (8 steps)
TAIL = _LIGHT_AHEAD + QUAD  # zero words past the last column (the light prefetch reads them)
_OUT_AHEAD = 64  # write-prefetch distance along the output, in columns
_CHANNELS = 3
# Lights whose largest |value| lies in [2⁻⁶⁴, 2⁶⁴] (or is 0) go to float32 unscaled: their
# products with float16 values and the CHUNK-term float32 sums stay within
# [2⁻⁸⁸, 2⁸⁶] for the peak, far inside float32's normal range [2⁻¹²⁶, 2¹²⁸).
_UNSCALED_PEAK = (2.0**-64, 2.0**64)
_SIGN_OFF = np.uint64(0x7FFF_FFFF_FFFF_FFFF)
_NON_FINITE = 0x7FF0_0000_0000_0000  # |x| bits at or above this: inf or NaN


def packable(values: np.ndarray) -> bool:
    """Whether a level's (nnz, C) values can be packed: float16 with C ≤ 3."""
    return values.dtype == np.float16 and values.ndim == 2 and 1 <= values.shape[1] <= _CHANNELS


@intrinsic
def _column_dot(typingctx, stream, light, w):  # pragma: no cover - compiled
    """(float64 × 4, int64) the dot product of the column starting at word ``w`` of
    ``stream`` with ``light`` ((m, 4) float32, C-contiguous, lane 3 zero), lane c =
    channel c, and the word where the next column starts (its segments' headers chain
    to it: no read of ``offsets`` per column)."""
    if stream.dtype != types.uint64 or light.dtype != types.float32:
        return None
    sig = types.Tuple((types.float64,) * 4 + (types.int64,))(stream, light, w)

    def codegen(context, builder, signature, args):
        i16, i32, i64 = ir.IntType(16), ir.IntType(32), ir.IntType(64)
        f32, f64 = ir.FloatType(), ir.DoubleType()
        v8h, v8f, v4f, v4d = ir.VectorType(ir.HalfType(), 8), ir.VectorType(f32, 8), ir.VectorType(f32, 4), \
            ir.VectorType(f64, 4)
        fma = _declare(builder.module, "llvm.fmuladd.v8f32", ir.FunctionType(v8f, [v8f, v8f, v8f]))
        s_arr = context.make_array(signature.args[0])(context, builder, args[0])
        l_arr = context.make_array(signature.args[1])(context, builder, args[1])
        words = s_arr.data  # i64*
        light_base = builder.bitcast(l_arr.data, f32.as_pointer())
        c64 = lambda v: ir.Constant(i64, v)  # noqa: E731
        zero8 = ir.Constant(v8f, None)
        zero4d = ir.Constant(v4d, None)
        # the three value lanes of each record count; lanes 3 and 7 (offsets) are zeroed
        value_lanes = ir.Constant(ir.VectorType(ir.IntType(1), 8), [1, 1, 1, 0, 1, 1, 1, 0])

        def halves_of(p):
            """word p of the stream as 16-bit lanes (lane 3: a record's offset)"""
            return builder.bitcast(builder.gep(words, [p]), i16.as_pointer())

        def pair(p, acc, lb):
            """acc + (two records at word p) · (their light)."""
            rec = builder.load(builder.bitcast(builder.gep(words, [p]), v8h.as_pointer()), align=8)
            vals = builder.select(value_lanes, builder.fpext(rec, v8f), zero8)
            halves = halves_of(p)
            lights = []
            for lane in (3, 7):
                # an (unordered, i.e. plain) atomic load stays a scalar load (movzwl); a
                # plain one is folded into extracts from the vector load (2 uops each)
                off = builder.load_atomic(builder.gep(halves, [c64(lane)]), "unordered", 2)
                ptr = builder.gep(lb, [builder.shl(builder.zext(off, i64), c64(2))])
                lights.append(builder.load(builder.bitcast(ptr, v4f.as_pointer()), align=4))
            x = builder.shuffle_vector(lights[0], lights[1], ir.Constant(ir.VectorType(i32, 8), list(range(8))))
            return builder.call(fma, [vals, x, acc])

        fn = builder.function
        entry = builder.block
        seg_head = fn.append_basic_block("col.seg")
        chunk_head = fn.append_basic_block("col.chunk")
        chunk_init = fn.append_basic_block("col.chunk.init")
        quad_head = fn.append_basic_block("col.quad")
        quad_body = fn.append_basic_block("col.quad.body")
        chunk_done = fn.append_basic_block("col.chunk.done")
        seg_done = fn.append_basic_block("col.seg.done")
        done = fn.append_basic_block("col.done")
        builder.branch(seg_head)

        builder.position_at_end(seg_head)
        w_phi = builder.phi(i64)
        tot_seg = builder.phi(v4d)
        w_phi.add_incoming(args[2], entry)
        tot_seg.add_incoming(zero4d, entry)
        head = builder.load(builder.gep(words, [w_phi]), align=8)
        base = builder.and_(head, c64(0xFFFFFFFF))
        n = builder.and_(builder.lshr(head, c64(32)), c64(0x7FFFFFFF))
        more = builder.icmp_unsigned("!=", builder.lshr(head, c64(63)), c64(0))
        lb = builder.gep(light_base, [builder.shl(base, c64(2))])
        q0 = builder.add(w_phi, c64(1))
        q_end = builder.add(q0, n)
        builder.branch(chunk_head)

        builder.position_at_end(chunk_head)
        q = builder.phi(i64)
        tot = builder.phi(v4d)
        q.add_incoming(q0, seg_head)
        tot.add_incoming(tot_seg, seg_head)
        builder.cbranch(builder.icmp_signed("<", q, q_end), chunk_init, seg_done)

        builder.position_at_end(chunk_init)
        c_lim = builder.add(q, c64(CHUNK))
        c_end = builder.select(builder.icmp_signed("<", c_lim, q_end), c_lim, q_end)
        builder.branch(quad_head)

        builder.position_at_end(quad_head)
        p = builder.phi(i64)
        acc_a = builder.phi(v8f)
        acc_b = builder.phi(v8f)
        p.add_incoming(q, chunk_init)
        acc_a.add_incoming(zero8, chunk_init)
        acc_b.add_incoming(zero8, chunk_init)
        # a chunk holds a multiple of QUAD records (segments are padded, CHUNK is one)
        builder.cbranch(builder.icmp_signed("<", p, c_end), quad_body, chunk_done)

        builder.position_at_end(quad_body)
        # hints (never fault, also past the stream's end): the stream _PREFETCH_WORDS ahead,
        # and the light of two records _LIGHT_AHEAD words ahead, read with this segment's
        # base (the stream has TAIL words past its end, so those reads stay inside it)
        _prefetch(builder, builder.gep(words, [builder.add(p, c64(_PREFETCH_WORDS))]))
        for r in (0, 2):
            ahead = builder.gep(halves_of(builder.add(p, c64(_LIGHT_AHEAD + r))), [c64(3)])
            off = builder.load_atomic(ahead, "unordered", 2)
            _prefetch(builder, builder.gep(lb, [builder.shl(builder.zext(off, i64), c64(2))]))
        new_a = pair(p, acc_a, lb)
        new_b = pair(builder.add(p, c64(2)), acc_b, lb)
        p.add_incoming(builder.add(p, c64(QUAD)), quad_body)
        acc_a.add_incoming(new_a, quad_body)
        acc_b.add_incoming(new_b, quad_body)
        builder.branch(quad_head)

        builder.position_at_end(chunk_done)
        s8 = builder.fadd(acc_a, acc_b)
        lo = builder.shuffle_vector(s8, s8, ir.Constant(ir.VectorType(i32, 4), [0, 1, 2, 3]))
        hi = builder.shuffle_vector(s8, s8, ir.Constant(ir.VectorType(i32, 4), [4, 5, 6, 7]))
        new_tot = builder.fadd(tot, builder.fpext(builder.fadd(lo, hi), v4d))
        q.add_incoming(c_end, chunk_done)
        tot.add_incoming(new_tot, chunk_done)
        builder.branch(chunk_head)

        builder.position_at_end(seg_done)
        w_phi.add_incoming(q_end, seg_done)
        tot_seg.add_incoming(tot, seg_done)
        builder.cbranch(more, seg_head, done)

        builder.position_at_end(done)
        out = context.get_constant_undef(signature.return_type)
        for k in range(4):
            out = builder.insert_value(out, builder.extract_element(tot, ir.Constant(i32, k)), k)
        return builder.insert_value(out, q_end, 4)

    return sig, codegen


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _packed_dual(offsets, stream, light4, out, j0, scale):  # pragma: no cover - compiled
    w = offsets[j0]
    nc = out.shape[1]
    for k in range(out.shape[0]):
        _prefetch_write(out, (k + _OUT_AHEAD) * nc)
        r = _column_dot(stream, light4, w)
        _add_lanes(out, k, r, scale)
        w = r[4]


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _fill4_peak(x, bits, out):  # pragma: no cover - compiled
    """``out[:, :C] = float32(x)``, lanes ≥ C zero; returns the largest ``bits & ~sign``
    (``bits``: x viewed as uint64), i.e. the IEEE bits of max |x|, ≥ :data:`_NON_FINITE`
    when an entry is NaN or infinite. One pass: the peak and the finiteness check
    cost no read of their own."""
    nc = x.shape[1]
    top = np.uint64(0)
    for i in range(x.shape[0]):
        for c in range(_LANES):
            if c < nc:
                top = max(top, bits[i, c] & _SIGN_OFF)
                out[i, c] = x[i, c]
            else:
                out[i, c] = 0.0
    return top


@numba.njit(cache=True, nogil=True)
def _segment_end(t_idx, p, e):  # pragma: no cover - compiled
    """First entry after p (< e) whose camera pixel is more than MAX_OFFSET past p's."""
    base = np.int64(t_idx[p])
    q = p + 1
    while q < e and np.int64(t_idx[q]) - base <= MAX_OFFSET:
        q += 1
    return q


@numba.njit(cache=True, nogil=True)
def _padded(n):  # pragma: no cover - compiled
    """Records a segment of n entries takes: n rounded up to a multiple of QUAD."""
    return (n + QUAD - 1) // QUAD * QUAD


@numba.njit(cache=True, nogil=True)
def _count_words(t_ptr, t_idx):  # pragma: no cover - compiled
    """(offsets, first column whose camera pixels are not strictly ascending, or -1)."""
    n_cols = t_ptr.shape[0] - 1
    offsets = np.empty(n_cols + 1, np.int64)
    offsets[0] = 0
    unsorted = -1
    for j in range(n_cols):
        p, e = t_ptr[j], t_ptr[j + 1]
        for q in range(p + 1, e):
            if t_idx[q] <= t_idx[q - 1] and unsorted < 0:
                unsorted = j
        w = 1 if p == e else 0
        while p < e:
            q = _segment_end(t_idx, p, e)
            w += 1 + _padded(q - p)
            p = q
        offsets[j + 1] = offsets[j] + w
    return offsets, unsorted


@numba.njit(cache=True, nogil=True)
def _fill(t_ptr, t_idx, t_bits, offsets, stream):  # pragma: no cover - compiled
    n_cols = t_ptr.shape[0] - 1
    nc = t_bits.shape[1]
    for j in range(n_cols):
        p, e = t_ptr[j], t_ptr[j + 1]
        w = offsets[j]
        if p == e:
            stream[w] = np.uint64(0)
            continue
        while p < e:
            base = np.int64(t_idx[p])
            q = _segment_end(t_idx, p, e)
            n = q - p
            n_rec = _padded(n)
            head = np.uint64(base) | (np.uint64(n_rec) << np.uint64(32))
            if q < e:
                head |= np.uint64(1) << np.uint64(63)
            stream[w] = head
            for r in range(n):
                word = np.uint64(np.int64(t_idx[p + r]) - base) << np.uint64(48)
                for c in range(nc):
                    word |= np.uint64(t_bits[p + r, c]) << np.uint64(16 * c)
                stream[w + 1 + r] = word
            for r in range(n, n_rec):
                stream[w + 1 + r] = np.uint64(0)
            w += 1 + n_rec
            p = q


@dataclass(frozen=True)
class PackedColumns:
    """One view-level's transpose as a packed stream (see the module docstring).

    offsets : (n_cols + 1,) int64, the word where each column starts (and the end)
    stream : (offsets[-1] + TAIL,) uint64, the last TAIL words zero
    channels : C ≤ 3
    n_camera : camera pixels (the light's length)
    """

    offsets: np.ndarray
    stream: np.ndarray
    channels: int
    n_camera: int

    LIGHT_DTYPE = np.float32  # what :meth:`light` makes (class attribute, not a field)

    def __post_init__(self) -> None:
        if self.stream.dtype != np.uint64 or self.stream.shape != (int(self.offsets[-1]) + TAIL,):
            raise ShapeError(f"stream must be uint64 of {int(self.offsets[-1])} + {TAIL} words "
                             f"(TAIL zeros), got {self.stream.dtype} {self.stream.shape}")

    @property
    def n_cols(self) -> int:
        return self.offsets.shape[0] - 1

    @property
    def work(self) -> np.ndarray:
        """(n_cols + 1,) cumulative cost of the columns (words read), for planning."""
        return self.offsets

    @property
    def nbytes(self) -> int:
        return self.offsets.nbytes + self.stream.nbytes

    @staticmethod
    def light(y: np.ndarray, *, name: str = "light", out: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """(n_camera, C) float64 light → ((n_camera, 4) float32 for :meth:`dual_into`, factor).

        One pass converts the light and finds its largest magnitude. A light whose peak
        lies outside [2⁻⁶⁴, 2⁶⁴] is converted again divided by a power of two
        ``factor`` near its peak (exact), so float32 neither overflows nor flushes it;
        pass ``scale · factor``. (Within that range the factor is 1 and the result is
        bit for bit what the scaled light gives.) Raises ShapeError, naming ``name``,
        for NaN or infinite values.

        out : an (n_camera, 4) float32 C-contiguous array to fill (default: a new one
            with aligned rows, :func:`~reflectance6d.relight_gather.aligned4`)
        """
        y = np.asarray(y, np.float64)  # any strides (a broadcast scalar light is read in place)
        if y.ndim != 2 or not 1 <= y.shape[1] <= _LANES:
            raise ShapeError(f"{name}: expected (n, C ≤ {_LANES}), got {y.shape}")
        out = light_out(out, y.shape[0], np.float32)
        top = int(_fill4_peak(y, y.view(np.uint64), out)) if y.size else 0
        if top >= _NON_FINITE:  # a NaN or inf is there: the shared check raises, naming it
            check_finite_values(y, name)
        peak = float(np.array([top], np.uint64).view(np.float64)[0])
        if peak == 0.0 or _UNSCALED_PEAK[0] <= peak <= _UNSCALED_PEAK[1]:
            return out, 1.0
        factor = 2.0 ** math.frexp(peak)[1]
        _fill4(y, 1.0 / factor, out)
        return out, factor

    def dual_into(self, light4: np.ndarray, out: np.ndarray, j0: int, j1: int, scale: float = 1.0) -> None:
        """``out[j - j0] += scale · Σ_i T[i, j] · light[i]`` for columns ``[j0, j1)``.

        light4 : the array of :meth:`light` (its factor goes into ``scale``);
        out : (j1 - j0, C) float64, C-contiguous.
        """
        if not 0 <= j0 <= j1 <= self.n_cols:
            raise ShapeError(f"columns {(j0, j1)} outside [0, {self.n_cols}]")
        if light4.dtype != np.float32 or light4.shape != (self.n_camera, 4) or not light4.flags.c_contiguous:
            raise ShapeError(f"light must be C-contiguous float32 {(self.n_camera, 4)}, got "
                             f"{light4.dtype} {light4.shape}")
        if out.dtype != np.float64 or out.shape != (j1 - j0, self.channels) or not out.flags.c_contiguous:
            raise ShapeError(f"out must be C-contiguous float64 {(j1 - j0, self.channels)}, got "
                             f"{out.dtype} {out.shape}")
        _packed_dual(self.offsets, self.stream, light4, out, int(j0), float(scale))


def pack_columns(t_ptr: np.ndarray, t_idx: np.ndarray, t_val: np.ndarray, n_camera: int) -> PackedColumns:
    """The transposed CSR of :func:`~reflectance6d.relight_gather.transpose` → packed.

    t_ptr (n_cols + 1,) int64; t_idx (nnz,) uint32 camera pixels < n_camera, ascending
    within each column; t_val (nnz, C ≤ 3) float16.
    """
    if not packable(t_val):
        raise ShapeError(f"only float16 values with 1..{_CHANNELS} channels pack, got {t_val.dtype} {t_val.shape}")
    if t_idx.dtype != np.uint32 or t_idx.shape != (t_val.shape[0],) or t_ptr.dtype != np.int64:
        raise ShapeError("expected int64 t_ptr, uint32 t_idx matching the values")
    if t_idx.size and int(t_idx.max()) >= n_camera:
        raise ShapeError(f"camera pixel {int(t_idx.max())} outside {n_camera}")
    offsets, unsorted = _count_words(t_ptr, t_idx)
    if unsorted >= 0:
        raise ShapeError(f"column {unsorted}: camera pixels are not strictly ascending")
    stream = np.empty(int(offsets[-1]) + TAIL, np.uint64)
    stream[int(offsets[-1]):] = 0
    _fill(t_ptr, t_idx, np.ascontiguousarray(t_val).view(np.uint16), offsets, stream)
    return PackedColumns(offsets, stream, int(t_val.shape[1]), int(n_camera))


@numba.njit(cache=True, nogil=True)
def _sorted_rows(indptr, indices, values):  # pragma: no cover - compiled
    """Copies of (indices, values (nnz, C) any dtype) with every row's entries in
    ascending index order."""
    idx = indices.copy()
    val = values.copy()
    for r in range(indptr.shape[0] - 1):
        a, b = indptr[r], indptr[r + 1]
        ascending = True
        for q in range(a + 1, b):
            if indices[q] < indices[q - 1]:
                ascending = False
                break
        if ascending:
            continue
        order = np.argsort(indices[a:b], kind="mergesort")
        for t in range(b - a):
            idx[a + t] = indices[a + order[t]]
            val[a + t] = values[a + order[t]]
    return idx, val


def pack_rows(indptr: np.ndarray, indices: np.ndarray, values: np.ndarray, n_cols: int) -> PackedColumns:
    """A CSR (n rows × n_cols) → packed by rows, for ``T x`` through
    :meth:`PackedColumns.dual_into` (rows play the columns' part; the "light" is x, of
    length n_cols). Rows need not be sorted (a sorted copy is made only of the rows
    that are not); an index repeated within a row raises ShapeError.

    indptr (n + 1,) int64; indices (nnz,) 32-bit; values (nnz, C ≤ 3) float16.
    """
    if indices.dtype.kind not in "ui" or indices.dtype.itemsize != 4:
        raise ShapeError(f"expected 32-bit indices, got {indices.dtype}")
    if indices.dtype.kind == "i" and indices.size and int(indices.min()) < 0:
        raise ShapeError("negative column index")
    if not packable(values):
        raise ShapeError(f"only float16 values with 1..{_CHANNELS} channels pack, got {values.dtype} {values.shape}")
    indptr = np.asarray(indptr, np.int64)
    idx = indices.view(np.uint32)
    if _first_unordered_row(indptr, idx, False) >= 0:
        idx, bits = _sorted_rows(indptr, idx, np.ascontiguousarray(values).view(np.uint16))  # numba has no float16
        values = bits.view(np.float16)
    r = _first_unordered_row(indptr, idx, True)
    if r >= 0:
        raise ShapeError(f"row {r}: a column index appears twice (not a canonical CSR)")
    return pack_columns(indptr, idx, values, int(n_cols))


@numba.njit(cache=True, nogil=True)
def _first_unordered_row(indptr, indices, strict):  # pragma: no cover - compiled
    """The first row whose indices descend somewhere (or, ``strict``, do not ascend), or -1."""
    for r in range(indptr.shape[0] - 1):
        for q in range(indptr[r] + 1, indptr[r + 1]):
            if indices[q] < indices[q - 1] or (strict and indices[q] == indices[q - 1]):
                return r
    return -1


def warm_up() -> None:
    """Compile (or load from numba's cache) the packing and product kernels."""
    for c in (1, 3):
        pc = pack_columns(np.array([0, 1], np.int64), np.zeros(1, np.uint32), np.ones((1, c), np.float16), 1)
        x, _ = pc.light(np.ones((1, c)))
        pc.dual_into(x, np.zeros((1, c)), 0, 1)
        pc.light(np.broadcast_to(1.0, (1, c)))  # a scalar weight's light (read-only, any strides)
        pack_rows(np.array([0, 2], np.int64), np.array([1, 0], np.uint32), np.ones((2, c), np.float16), 2)

