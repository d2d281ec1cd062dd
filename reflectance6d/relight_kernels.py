"""Sparse products of multi-channel CSR blocks, accumulated in float64 (numba).

The relight work is two products over a CSR block (rows = camera pixels, columns =
projector blocks, C values per entry):

- :func:`rmatvec_into` (dual): ``out[j, c] += Σ_i T[i, j, c] · y[i, c]``
- :func:`matvec` (primal):    ``out[i, c]  = Σ_j T[i, j, c] · x[j, c]``

Both read the index array once for all channels, accumulate in float64 whatever the
stored value type, and release the GIL (so a thread pool runs them in parallel).
float16 values are read as their raw bits (``uint16``; numba has no float16 arrays)
and converted by the CPU (:func:`_as_f64`, one LLVM ``fpext``): values stay 2 bytes in
memory, exactly as stored. (A 65536-entry float64 lookup table did this before; its
512 KiB competed with the output for the caches, and the rows dual took 16 % longer.)
Each entry also prefetches the output (scatter) or input (primal) element of the entry
:data:`_AHEAD` places on: the next rows' projector pixels miss the caches, and the
scattered read-modify-write waited on them.
"""

from __future__ import annotations

import functools

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from .errors import ShapeError

__all__ = ["rmatvec_into", "matvec", "tile_order", "nonzero_blocks", "kernel_values", "warm_up"]

# Entries ahead whose output (scatter) or input (primal) element is prefetched: the
# projector pixels of the next camera rows, which the caches do not hold yet. A full
# view's rows dual took 51 → 35 ms (serial, interleaved A/B; 16–128 tried, 64 best).
_AHEAD = 64


def _declare(module, name: str, fnty):
    try:
        return module.get_global(name)
    except KeyError:
        return ir.Function(module, fnty, name)


def _prefetch(builder, ptr, *, write: bool = False) -> None:
    """Emit a data-prefetch hint for ``ptr`` (any pointer; never faults, also past an
    array's end) into all cache levels, for a read or a write."""
    i8p, i32 = ir.IntType(8).as_pointer(), ir.IntType(32)
    fn = _declare(builder.module, "llvm.prefetch.p0", ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32]))
    builder.call(fn, [builder.bitcast(ptr, i8p), ir.Constant(i32, int(write)), ir.Constant(i32, 3), ir.Constant(i32, 1)])


def _element_hint(write: bool):
    """An intrinsic ``(arr, i)``: a read or write hint for element ``i`` of C-contiguous
    ``arr`` (flat index; never faults)."""

    def hint(typingctx, arr, i):  # pragma: no cover - compiled
        def codegen(context, builder, signature, args):
            data = context.make_array(signature.args[0])(context, builder, args[0]).data
            _prefetch(builder, builder.gep(data, [args[1]]), write=write)
            return context.get_dummy_value()

        return types.void(arr, i), codegen

    hint.__name__ = hint.__qualname__ = "_prefetch_write" if write else "_prefetch_read"
    return intrinsic(hint)


_prefetch_write = _element_hint(True)
_prefetch_read = _element_hint(False)


@intrinsic
def _as_f64(typingctx, v):  # pragma: no cover - compiled
    """float64 of a stored value: uint16 read as float16 bits, float32 or float64."""
    if v not in (types.uint16, types.float32, types.float64):
        return None

    def codegen(context, builder, signature, args):
        x = args[0]
        if signature.args[0] == types.uint16:
            x = builder.bitcast(x, ir.HalfType())
        return x if signature.args[0] == types.float64 else builder.fpext(x, ir.DoubleType())

    return types.float64(v), codegen


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _rmatvec(indptr, indices, data, y, out, order):  # pragma: no cover - compiled
    n = order.shape[0]
    nc = data.shape[1]
    last = indices.shape[0] - 1
    if nc == 3:  # unrolled: the common RGB case
        for ii in range(n):
            i = order[ii]
            y0 = y[i, 0]
            y1 = y[i, 1]
            y2 = y[i, 2]
            for p in range(indptr[i], indptr[i + 1]):
                _prefetch_write(out, np.int64(indices[min(p + _AHEAD, last)]) * 3)
                j = indices[p]
                out[j, 0] += _as_f64(data[p, 0]) * y0
                out[j, 1] += _as_f64(data[p, 1]) * y1
                out[j, 2] += _as_f64(data[p, 2]) * y2
    elif nc == 1:
        for ii in range(n):
            i = order[ii]
            y0 = y[i, 0]
            for p in range(indptr[i], indptr[i + 1]):
                _prefetch_write(out, np.int64(indices[min(p + _AHEAD, last)]))
                out[indices[p], 0] += _as_f64(data[p, 0]) * y0
    else:
        for ii in range(n):
            i = order[ii]
            for p in range(indptr[i], indptr[i + 1]):
                _prefetch_write(out, np.int64(indices[min(p + _AHEAD, last)]) * nc)
                j = indices[p]
                for c in range(nc):
                    out[j, c] += _as_f64(data[p, c]) * y[i, c]


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _matvec(indptr, indices, data, x, out, order):  # pragma: no cover - compiled
    n = order.shape[0]
    nc = data.shape[1]
    last = indices.shape[0] - 1
    if nc == 3:
        for ii in range(n):
            i = order[ii]
            a0 = 0.0
            a1 = 0.0
            a2 = 0.0
            for p in range(indptr[i], indptr[i + 1]):
                _prefetch_read(x, np.int64(indices[min(p + _AHEAD, last)]) * 3)
                j = indices[p]
                a0 += _as_f64(data[p, 0]) * x[j, 0]
                a1 += _as_f64(data[p, 1]) * x[j, 1]
                a2 += _as_f64(data[p, 2]) * x[j, 2]
            out[i, 0] = a0
            out[i, 1] = a1
            out[i, 2] = a2
    elif nc == 1:
        for ii in range(n):
            i = order[ii]
            a0 = 0.0
            for p in range(indptr[i], indptr[i + 1]):
                _prefetch_read(x, np.int64(indices[min(p + _AHEAD, last)]))
                a0 += _as_f64(data[p, 0]) * x[indices[p], 0]
            out[i, 0] = a0
    else:
        acc = np.zeros(nc)
        for ii in range(n):
            i = order[ii]
            for c in range(nc):
                acc[c] = 0.0
            for p in range(indptr[i], indptr[i + 1]):
                _prefetch_read(x, np.int64(indices[min(p + _AHEAD, last)]) * nc)
                j = indices[p]
                for c in range(nc):
                    acc[c] += _as_f64(data[p, c]) * x[j, c]
            for c in range(nc):
                out[i, c] = acc[c]


def _order(order, n: int) -> np.ndarray:
    if order is None:
        return _identity(n)
    order = np.asarray(order)
    if order.dtype != np.int64 or order.shape != (n,):
        raise ShapeError(f"order must be int64 ({n},), got {order.dtype} {order.shape}")
    if n and (int(order.min()) < 0 or int(order.max()) >= n):
        raise ShapeError(f"order holds rows outside 0..{n - 1}")
    return order


@functools.lru_cache(maxsize=16)
def _identity(n: int) -> np.ndarray:
    return np.arange(n, dtype=np.int64)


@functools.lru_cache(maxsize=64)
def tile_order(n_image_rows: int, width: int, tile: int = 32) -> np.ndarray:
    """(n_image_rows·width,) int64: camera pixels in ``tile × tile`` tiles, row-major
    inside each tile and across tiles.

    Neighbouring camera pixels light neighbouring projector pixels, so visiting rows
    tile by tile keeps the projector-side accumulator window small enough for the
    caches (the scattered float64 updates, not streaming bandwidth, bound these
    products). Cached; do not modify the returned array.
    """
    yy, xx = np.divmod(np.arange(n_image_rows * width, dtype=np.int64), width)
    tiles_x = -(-width // tile)
    key = ((yy // tile) * tiles_x + xx // tile) * (tile * tile) + (yy % tile) * tile + xx % tile
    order = np.argsort(key, kind="stable").astype(np.int64)
    order.setflags(write=False)
    return order


def kernel_values(data: np.ndarray) -> np.ndarray:
    """The in-memory value array the kernels take: float16 → its uint16 bits (no copy),
    float32/float64 unchanged; C-contiguous (n, C)."""
    d = np.ascontiguousarray(data)
    if d.dtype == np.float16:
        return d.view(np.uint16)
    if d.dtype not in (np.float32, np.float64, np.uint16):
        raise ShapeError(f"values of dtype {d.dtype} are not float16/float32/float64")
    return d


def _check(indptr, indices, data, vec, n_vec: int, name: str):
    if indptr.dtype != np.int64 or indptr.ndim != 1:
        raise ShapeError(f"indptr must be 1-D int64, got {indptr.dtype} {indptr.shape}")
    if data.ndim != 2 or data.shape[0] != indices.shape[0]:
        raise ShapeError(f"data {data.shape} does not match {indices.shape[0]} indices")
    if vec.dtype != np.float64 or vec.ndim != 2 or vec.shape[0] != n_vec or vec.shape[1] != data.shape[1]:
        raise ShapeError(f"{name} must be float64 ({n_vec}, {data.shape[1]}), got {vec.dtype} {vec.shape}")
    if not vec.flags.c_contiguous:
        raise ShapeError(f"{name} must be C-contiguous")


def rmatvec_into(indptr, indices, data, y, out, *, order=None) -> None:
    """``out += Tᵀ y`` per channel.

    indptr (n + 1,) int64; indices (nnz,) uint32/int32; data (nnz, C) float16 bits
    (uint16, see :func:`kernel_values`), float32 or float64; y (n, C) float64;
    out (n_cols, C) float64, updated in place. Column indices must be < n_cols.
    order : (n,) int64, the order rows are visited in (default 0..n-1); see
    :func:`tile_order`. The result does not depend on it beyond rounding.
    """
    data = kernel_values(data)
    order = _order(order, indptr.shape[0] - 1)
    _check(indptr, indices, data, y, indptr.shape[0] - 1, "y")
    if out.dtype != np.float64 or out.ndim != 2 or out.shape[1] != data.shape[1] or not out.flags.c_contiguous:
        raise ShapeError(f"out must be C-contiguous float64 (n_cols, {data.shape[1]}), got {out.dtype} {out.shape}")
    _rmatvec(indptr, indices, data, y, out, order)


def matvec(indptr, indices, data, x, *, order=None) -> np.ndarray:
    """``T x`` per channel → (n, C) float64. x (n_cols, C) float64 (see rmatvec_into)."""
    data = kernel_values(data)
    order = _order(order, indptr.shape[0] - 1)
    n = indptr.shape[0] - 1
    if x.dtype != np.float64 or x.ndim != 2 or x.shape[1] != data.shape[1] or not x.flags.c_contiguous:
        raise ShapeError(f"x must be C-contiguous float64 (n_cols, {data.shape[1]}), got {x.dtype} {x.shape}")
    out = np.empty((n, data.shape[1]))
    _matvec(indptr, indices, data, x, out, order)
    return out


@numba.njit(cache=True, nogil=True)
def _nonzero_blocks(flat, block, out):  # pragma: no cover - compiled
    n = flat.shape[0]
    for b in range(out.shape[0]):
        for i in range(b * block, min((b + 1) * block, n)):
            if flat[i] != 0.0:
                out[b] = True
                break


def nonzero_blocks(values: np.ndarray, block: int) -> np.ndarray:
    """(ceil(len / block),) bool: which consecutive runs of ``block`` items of the
    flattened array hold a non-zero (each run's scan stops at its first one). A
    constant array (every stride 0: a broadcast scalar) is answered without a scan."""
    if block < 1:
        raise ShapeError(f"block={block} must be positive")
    values = np.asarray(values)
    if values.size and not any(values.strides):
        return np.full(-(-values.size // block), bool(values.flat[0] != 0))
    flat = np.ascontiguousarray(values).reshape(-1)
    out = np.zeros(-(-flat.shape[0] // block), bool)
    _nonzero_blocks(flat, int(block), out)
    return out


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernels for the common argument types."""
    from . import relight_tasks  # noqa: F401 - the task code workers will run

    indptr = np.array([0, 1], np.int64)
    for idx_dtype in (np.uint32, np.int32):
        idx = np.zeros(1, idx_dtype)
        for vdt in (np.float16, np.float32):
            for c in (1, 3):
                data = np.zeros((1, c), vdt)
                y = np.zeros((1, c))
                rmatvec_into(indptr, idx, data, y, np.zeros((1, c)))
                matvec(indptr, idx, data, y)
