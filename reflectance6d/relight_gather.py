"""Gathering sparse products, vectorised over up to 4 colour channels (numba + LLVM IR).

One kernel serves both relight products when the matrix is stored *by output row*:

    out[r, :C] += scale · Σ_{p ∈ row r} values[p, :C] · x4[indices[p], :C]

- primal ``c = T p``: rows = camera pixels of the CSR as stored, x4 = the pattern's
  block means;
- dual ``p'' = Tᵀ c''``: rows = projector blocks of the transposed matrix
  (:func:`transpose`, built once per view and level when a field is held in memory),
  x4 = the light.

Every product term is read once and summed in registers, so, unlike the scatter of
:func:`reflectance6d.relight_kernels.rmatvec_into`, no entry does a read-modify-write
of a scattered float64 accumulator (that scatter, not the bytes, bounded the dual).

The inner loop is written in LLVM IR (:func:`_row_dot4`): one masked vector load of an
entry's C values (float16 bits, float32 or float64, converted to float64 lanes), one
aligned 4-lane load of ``x4[j]`` and a multiply-add into two independent float64
accumulators. ``x4`` is (n, 4) float64, channel ``c`` in lane ``c``, unused lanes 0
(:func:`pad4`). Results equal the scalar kernels' to float64 rounding (the order of
the additions differs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from .errors import ShapeError
from .relight_kernels import _declare, _prefetch
from .relight_kernels import _order as visit_order
from .relight_kernels import kernel_values
from .transport import check_finite_values

__all__ = ["gather_rows_into", "transpose", "pad4", "aligned4", "TransposedColumns", "warm_up"]

_LANES = 4
_PREFETCH = 128  # entries


@intrinsic
def _row_dot4(typingctx, indices, values, x4, p0, p1, nc):  # pragma: no cover - compiled
    """(float64 × 4) Σ_{p0 ≤ p < p1} values[p, :nc] · x4[indices[p], :nc], lanes ≥ nc = 0.

    indices : 1-D uint32/int32 array; values : C-contiguous (n, nc) uint16 (float16
    bits), float32 or float64; x4 : C-contiguous (m, 4) float64; p0, p1, nc : intp.
    """
    kinds = {types.uint16: ir.HalfType(), types.float32: ir.FloatType(), types.float64: ir.DoubleType()}
    if values.dtype not in kinds or x4.dtype != types.float64 or indices.dtype not in (types.uint32, types.int32):
        return None
    elem = kinds[values.dtype]
    signed_index = indices.dtype == types.int32
    ret = types.UniTuple(types.float64, _LANES)
    sig = ret(indices, values, x4, p0, p1, nc)

    def codegen(context, builder, signature, args):
        i64 = ir.IntType(64)
        i32 = ir.IntType(32)
        vt = ir.VectorType(elem, _LANES)
        vd = ir.VectorType(ir.DoubleType(), _LANES)
        vb = ir.VectorType(ir.IntType(1), _LANES)
        idx_a = context.make_array(signature.args[0])(context, builder, args[0])
        val_a = context.make_array(signature.args[1])(context, builder, args[1])
        x_a = context.make_array(signature.args[2])(context, builder, args[2])
        p_start, p_stop, n_ch = args[3], args[4], args[5]
        suffix = {"half": "f16", "float": "f32", "double": "f64"}[str(elem)]
        mload = _declare(builder.module, f"llvm.masked.load.v4{suffix}.p0",
                         ir.FunctionType(vt, [vt.as_pointer(), i32, vb, vt]))
        lanes = ir.Constant(ir.VectorType(i64, _LANES), list(range(_LANES)))
        splat = builder.insert_element(ir.Constant(ir.VectorType(i64, _LANES), None), n_ch, ir.Constant(i32, 0))
        splat = builder.shuffle_vector(splat, ir.Constant(ir.VectorType(i64, _LANES), None),
                                       ir.Constant(ir.VectorType(i32, _LANES), [0] * _LANES))
        mask = builder.icmp_signed("<", lanes, splat)
        vals_base = builder.bitcast(val_a.data, elem.as_pointer())
        x_base = builder.bitcast(x_a.data, ir.DoubleType().as_pointer())
        zero_v = ir.Constant(vt, None)
        zero_d = ir.Constant(vd, None)
        el_align = {"half": 2, "float": 4, "double": 8}[str(elem)]

        def term(p):
            j = builder.load(builder.gep(idx_a.data, [p]))
            j = builder.sext(j, i64) if signed_index else builder.zext(j, i64)
            vp = builder.bitcast(builder.gep(vals_base, [builder.mul(p, n_ch)]), vt.as_pointer())
            v = builder.call(mload, [vp, ir.Constant(i32, el_align), mask, zero_v])
            v = v if str(elem) == "double" else builder.fpext(v, vd)
            xp = builder.bitcast(builder.gep(x_base, [builder.mul(j, ir.Constant(i64, _LANES))]), vd.as_pointer())
            return builder.fmul(v, builder.load(xp, align=8))

        fn = builder.function
        entry = builder.block
        pair_head = fn.append_basic_block("dot4.pair.head")
        pair_body = fn.append_basic_block("dot4.pair.body")
        tail = fn.append_basic_block("dot4.tail")
        tail_body = fn.append_basic_block("dot4.tail.body")
        done = fn.append_basic_block("dot4.done")
        builder.branch(pair_head)

        builder.position_at_end(pair_head)
        p = builder.phi(i64)
        acc_a = builder.phi(vd)
        acc_b = builder.phi(vd)
        p.add_incoming(p_start, entry)
        acc_a.add_incoming(zero_d, entry)
        acc_b.add_incoming(zero_d, entry)
        p_next = builder.add(p, ir.Constant(i64, 1))
        builder.cbranch(builder.icmp_signed("<", p_next, p_stop), pair_body, tail)

        builder.position_at_end(pair_body)
        # software prefetch of the two entry streams _PREFETCH entries ahead (a hint:
        # never faults, also past the arrays' ends); worth ~10 % on the development VM
        ahead = builder.add(p, ir.Constant(i64, _PREFETCH))
        for ptr in (builder.gep(idx_a.data, [ahead]), builder.gep(vals_base, [builder.mul(ahead, n_ch)])):
            _prefetch(builder, ptr)
        new_a = builder.fadd(acc_a, term(p))
        new_b = builder.fadd(acc_b, term(p_next))
        p.add_incoming(builder.add(p, ir.Constant(i64, 2)), pair_body)
        acc_a.add_incoming(new_a, pair_body)
        acc_b.add_incoming(new_b, pair_body)
        builder.branch(pair_head)

        builder.position_at_end(tail)
        builder.cbranch(builder.icmp_signed("<", p, p_stop), tail_body, done)

        builder.position_at_end(tail_body)
        last_a = builder.fadd(acc_a, term(p))
        builder.branch(done)

        builder.position_at_end(done)
        fin_a = builder.phi(vd)
        fin_a.add_incoming(acc_a, tail)
        fin_a.add_incoming(last_a, tail_body)
        total = builder.fadd(fin_a, acc_b)
        out = context.get_constant_undef(signature.return_type)
        for k in range(_LANES):
            out = builder.insert_value(out, builder.extract_element(total, ir.Constant(i32, k)), k)
        return out

    return sig, codegen


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _add_lanes(out, o, s, scale):  # pragma: no cover - compiled
    """out[o, c] += scale · s[c] for c < out.shape[1] ≤ 4; s a 4-tuple. Constant tuple
    indices: a loop over c would index the tuple through a jump table."""
    nc = out.shape[1]
    out[o, 0] += scale * s[0]
    if nc > 1:
        out[o, 1] += scale * s[1]
    if nc > 2:
        out[o, 2] += scale * s[2]
    if nc > 3:
        out[o, 3] += scale * s[3]


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _gather_rows(indptr, indices, values, x4, out, r0, order, scale):  # pragma: no cover - compiled
    nc = out.shape[1]
    for k in range(order.shape[0]):
        o = order[k]
        r = r0 + o
        _add_lanes(out, o, _row_dot4(indices, values, x4, indptr[r], indptr[r + 1], nc), scale)


def aligned4(n: int, dtype=np.float64) -> np.ndarray:
    """An uninitialised C-contiguous (n, 4) float64/float32 array whose rows are aligned
    to their size (32 or 16 bytes: a 4-lane load never splits a cache line)."""
    dtype = np.dtype(dtype)
    if dtype not in (np.float64, np.float32):
        raise ShapeError(f"4-lane arrays are float64 or float32, not {dtype}")
    raw = np.empty(int(n) * _LANES + _LANES, dtype)
    off = (-(raw.ctypes.data // dtype.itemsize)) % _LANES
    return raw[off : off + int(n) * _LANES].reshape(int(n), _LANES)


@numba.njit(cache=True, nogil=True)
def _fill4(x, scale, out):  # pragma: no cover - compiled
    nc = x.shape[1]
    for i in range(x.shape[0]):
        for c in range(_LANES):
            out[i, c] = x[i, c] * scale if c < nc else 0.0


def light_out(out: np.ndarray | None, n: int, dtype) -> np.ndarray:
    """``out`` checked to be a C-contiguous (n, 4) ``dtype`` array, or a new one
    (:func:`aligned4`) when it is None."""
    if out is None:
        return aligned4(n, dtype)
    if out.dtype != np.dtype(dtype) or out.shape != (n, _LANES) or not out.flags.c_contiguous or \
            not out.flags.writeable:
        raise ShapeError(f"light buffer must be a writeable C-contiguous {np.dtype(dtype)} {(n, _LANES)} array, "
                         f"got {out.dtype} {out.shape}")
    return out


def pad4(x: np.ndarray, scale: float = 1.0, dtype=np.float64, out: np.ndarray | None = None) -> np.ndarray:
    """(n, C ≤ 4) → C-contiguous (n, 4) ``x · scale`` (formed in float64, then rounded
    to ``dtype``: float64 or float32), lanes ≥ C zero, rows aligned (:func:`aligned4`),
    written into ``out`` when given (see :func:`light_out`).
    One compiled pass (numpy's strided multiply into the 4-lane rows is ~20× slower)."""
    x = np.asarray(x)
    if x.ndim != 2 or not 1 <= x.shape[1] <= _LANES:
        raise ShapeError(f"expected (n, C ≤ {_LANES}), got {x.shape}")
    out = light_out(out, x.shape[0], dtype)
    _fill4(np.asarray(x, np.float64), float(scale), out)  # any strides (a broadcast is read in place)
    return out


def gather_rows_into(indptr, indices, values, x4, out, *, rows=None, order=None, scale: float = 1.0,
                     check_indices: bool = True) -> None:
    """``out[r - r0] += scale · Σ_p values[p] · x4[indices[p]]`` for rows ``[r0, r1)``.

    indptr (n + 1,) int64; indices (nnz,) uint32/int32, each < len(x4); values
    (nnz, C) float16/float32/float64 with 1 ≤ C ≤ 4; x4 (m, 4) float64 from
    :func:`pad4`; out (r1 - r0, C) float64, C-contiguous, updated in place.
    rows : (r0, r1), default all rows.
    order : (r1 - r0,) int64, the order rows are visited in, as offsets from r0
        (default ascending; :func:`~reflectance6d.relight_kernels.tile_order` keeps the
        gathered window of ``x4`` small). The result does not depend on it.
    check_indices : scan the rows' indices against ``len(x4)`` first (one more pass
        over them); pass False only for indices known to be in range.
    """
    values = kernel_values(values)
    n = indptr.shape[0] - 1
    r0, r1 = (0, n) if rows is None else (int(rows[0]), int(rows[1]))
    if indptr.dtype != np.int64 or indptr.ndim != 1:
        raise ShapeError(f"indptr must be 1-D int64, got {indptr.dtype} {indptr.shape}")
    if not 0 <= r0 <= r1 <= n:
        raise ShapeError(f"rows {(r0, r1)} outside [0, {n}]")
    if indices.dtype not in (np.uint32, np.int32) or indices.ndim != 1:
        raise ShapeError(f"indices must be 1-D uint32/int32, got {indices.dtype} {indices.shape}")
    c = values.shape[1] if values.ndim == 2 else -1
    if values.ndim != 2 or values.shape[0] != indices.shape[0] or not 1 <= c <= _LANES:
        raise ShapeError(f"values {values.shape} do not match {indices.shape[0]} indices with 1..{_LANES} channels")
    if x4.dtype != np.float64 or x4.ndim != 2 or x4.shape[1] != _LANES or not x4.flags.c_contiguous:
        raise ShapeError(f"x4 must be C-contiguous float64 (m, {_LANES}) (see pad4), got {x4.dtype} {x4.shape}")
    if out.dtype != np.float64 or out.shape != (r1 - r0, c) or not out.flags.c_contiguous:
        raise ShapeError(f"out must be C-contiguous float64 {(r1 - r0, c)}, got {out.dtype} {out.shape}")
    if check_indices and r1 > r0:
        lo, hi = int(indptr[r0]), int(indptr[r1])
        if hi > lo and int(indices[lo:hi].max()) >= x4.shape[0]:
            raise ShapeError(f"an index {int(indices[lo:hi].max())} is outside x4's {x4.shape[0]} rows")
    _gather_rows(indptr, indices, values, x4, out, r0, visit_order(order, r1 - r0), float(scale))


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _transpose(indptr, indices, values, n_cols, t_ptr, t_idx, t_val):  # pragma: no cover - compiled
    n = indptr.shape[0] - 1
    nc = values.shape[1]
    for p in range(indices.shape[0]):
        t_ptr[indices[p] + 1] += 1
    for j in range(n_cols):
        t_ptr[j + 1] += t_ptr[j]
    fill = t_ptr[:-1].copy()
    for r in range(n):
        for p in range(indptr[r], indptr[r + 1]):
            j = indices[p]
            q = fill[j]
            fill[j] = q + 1
            t_idx[q] = r
            for c in range(nc):
                t_val[q, c] = values[p, c]


def transpose(indptr, indices, values, n_cols: int):
    """CSR (rows × n_cols) → the CSR of its transpose: ``(indptr (n_cols + 1,) int64,
    indices (nnz,) uint32 row numbers, ascending within each new row, values (nnz, C)
    in the same dtype)``. One counting pass; values are copied, not converted."""
    values = np.ascontiguousarray(values)
    raw = values.view(np.uint16) if values.dtype == np.float16 else values
    n = indptr.shape[0] - 1
    if n >= 2**32:
        raise ShapeError(f"{n} rows do not fit uint32 indices")
    if indices.size and int(indices.max()) >= n_cols:
        raise ShapeError(f"column {int(indices.max())} outside {n_cols} columns")
    t_ptr = np.zeros(int(n_cols) + 1, np.int64)
    t_idx = np.empty(indices.shape[0], np.uint32)
    t_val = np.empty_like(raw)
    _transpose(np.asarray(indptr, np.int64), indices, raw, int(n_cols), t_ptr, t_idx, t_val)
    return t_ptr, t_idx, (t_val.view(np.float16) if values.dtype == np.float16 else t_val)


@dataclass(frozen=True)
class TransposedColumns:
    """One view-level's transpose as a CSR (:func:`transpose`), for the float64 gather.

    The *column form* interface (shared with
    :class:`~reflectance6d.relight_packed.PackedColumns`): ``work``, ``nbytes``,
    ``LIGHT_DTYPE``, ``light(y, name=, out=)`` and ``dual_into(light, out, j0, j1, scale)``.

    indptr (n_cols + 1,) int64; indices (nnz,) uint32 camera pixels; values (nnz, C ≤ 4)
    float16/32/64 as stored; n_camera : the light's length.
    """

    indptr: np.ndarray
    indices: np.ndarray
    values: np.ndarray
    n_camera: int

    LIGHT_DTYPE = np.float64  # what :meth:`light` makes (class attribute, not a field)

    @classmethod
    def of(cls, indptr, indices, values, n_cols: int, n_camera: int) -> "TransposedColumns":
        """Transpose a (n_camera × n_cols) CSR."""
        return cls(*transpose(indptr, indices, values, n_cols), int(n_camera))

    @property
    def n_cols(self) -> int:
        return self.indptr.shape[0] - 1

    @property
    def work(self) -> np.ndarray:
        """(n_cols + 1,) cumulative entries of the columns, for planning."""
        return self.indptr

    @property
    def nbytes(self) -> int:
        return self.indptr.nbytes + self.indices.nbytes + self.values.nbytes

    @staticmethod
    def light(y: np.ndarray, *, name: str = "light", out: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """(n_camera, C) float64 light → ((n_camera, 4) float64 for :meth:`dual_into`, factor 1),
        into ``out`` when given (see :func:`light_out`). Raises ShapeError, naming
        ``name``, for NaN or infinite values."""
        check_finite_values(y, name)
        return pad4(y, out=out), 1.0

    def dual_into(self, light4: np.ndarray, out: np.ndarray, j0: int, j1: int, scale: float = 1.0) -> None:
        """``out[j - j0] += scale · Σ_i T[i, j] · light[i]`` for columns ``[j0, j1)``, float64 throughout."""
        if light4.shape[0] != self.n_camera:
            raise ShapeError(f"light has {light4.shape[0]} pixels, the view {self.n_camera}")
        # the transpose lists camera pixels < n_camera by construction: no index scan
        gather_rows_into(self.indptr, self.indices, self.values, light4, out, rows=(j0, j1), scale=scale,
                         check_indices=False)


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernels for the common argument types."""
    indptr = np.array([0, 1], np.int64)
    x4 = pad4(np.zeros((1, 3)))
    pad4(np.broadcast_to(1.0, (1, 3)))  # a scalar weight's light (read-only, any strides)
    for idx_dtype in (np.uint32, np.int32):
        idx = np.zeros(1, idx_dtype)
        for vdt in (np.float16, np.float32, np.float64):
            for c in (1, 3):
                data = np.zeros((1, c), vdt)
                gather_rows_into(indptr, idx, data, x4, np.zeros((1, c)))
                if idx_dtype is np.uint32:
                    transpose(indptr, idx, data, 1)
