"""Row-block distribution of the sparse recovery over a ``concurrent.futures.Executor``.

The rows of a transport (camera pixels) are independent problems, so a capture's
measurements are cut into blocks of rows and every block is one task:

- executors come from :func:`reflectance6d.executors.open_executor` specs:
  ``"serial"`` runs the blocks in this process (no start-up cost, for small jobs),
  ``"processes:N"`` a :class:`~concurrent.futures.ProcessPoolExecutor` (forkserver),
  ``"dask-local:N"`` a local Dask cluster, ``"dask:tcp://host:8786"`` a running
  Dask scheduler through ``Client.get_executor()``; ``"auto"`` picks serial for a
  single block and processes otherwise;
- any object with the ``Executor.submit`` interface can be passed in directly;
- every task limits BLAS to one thread (threadpoolctl), so N workers keep N cores
  busy without oversubscription.

A task carries its block of measurements and, for Bernoulli sensing, only the
ensemble's seed and size: each worker rebuilds (and caches) the sensing matrix, so
no matrix travels with the tasks. Tasks are plain dataclasses of NumPy arrays and
numbers (the executor serialises them for its transport; nothing is written to disk).
Inside a task rows are solved in vectorised batches of ``batch_rows``.

``on_block(start, stop, rows)`` is called in the submitting process, in row order,
with each finished block as a :class:`~reflectance6d.transport.SparseTransport` of
``stop − start`` rows, so a field store can write row chunks as they arrive.
"""

from __future__ import annotations

import contextlib
import functools
import os
import time
from concurrent.futures import Executor, Future
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from reflectance6d.errors import ConfigError, ShapeError
from reflectance6d.executors import executor_workers, open_executor
from reflectance6d.progress import Progress
from reflectance6d.transport import SparseTransport

from .multiline import initial_support
from .patterns import BernoulliEnsemble, MultilineLayout
from .romp import Sensing, precomputed_batch, romp_batch

__all__ = [
    "SolverSpec",
    "RecoveredRows",
    "recover_rows",
    "executor_spec",
]


@dataclass(frozen=True)
class SolverSpec:
    """What to solve for every row (plain data, sent with every task).

    algorithm : "romp" (seed Fig. 5(a)) or "precomputed" (Fig. 5(b))
    b : correlations identified per ROMP iteration
    iterations : ROMP iterations (``it``); for "precomputed" the ROMP cycles after
        the pre-optimisation (the seed: 1)
    max_support : cap on the non-zeros of a row (None: ``b · iterations`` for
        "romp", ``max_initial + b · iterations`` for "precomputed")
    max_initial : cap on the initial support from the multiline images (pixels)
    stop_norm : absolute residual norm at which a row stops growing (noise level)
    rtol : relative residual at which a row stops growing
    drop_tol : relative orthogonal remainder below which a column counts as collinear
    nonnegative : constrain coefficients to be ≥ 0 (see :func:`romp.romp_batch`)
    batch_rows : rows per vectorised batch inside a task
    fallback_cap, flood_ratio : "precomputed" rows whose ℓ1 norm exceeds
        ``flood_ratio ×`` their floodlit response are solved again with at most
        ``fallback_cap`` non-zeros (0 = never); needs the ``flood`` input
    """

    algorithm: str = "romp"
    b: int = 10
    iterations: int = 5
    max_support: int | None = None
    max_initial: int = 50
    stop_norm: float = 0.0
    rtol: float = 1e-6
    drop_tol: float = 1e-2
    nonnegative: bool = False
    batch_rows: int = 128
    fallback_cap: int = 0
    flood_ratio: float = 1.5

    def __post_init__(self) -> None:
        if self.algorithm not in ("romp", "precomputed"):
            raise ConfigError(f"algorithm={self.algorithm!r}; expected 'romp' or 'precomputed'")
        if self.batch_rows < 1:
            raise ConfigError(f"batch_rows={self.batch_rows} must be >= 1")

    @property
    def cap(self) -> int:
        if self.max_support is not None:
            return int(self.max_support)
        if self.algorithm == "romp":
            return self.b * self.iterations
        return self.max_initial + self.b * self.iterations


@dataclass
class _Task:
    start: int
    y: np.ndarray  # (rows, m, C) float32
    sensing: BernoulliEnsemble | np.ndarray
    spec: SolverSpec
    blas_threads: int | None
    h: np.ndarray | None = None  # (rows, n_h) float32 strip responses (precomputed)
    v: np.ndarray | None = None  # (rows, n_v)
    layout: MultilineLayout | None = None
    flood: np.ndarray | None = None  # (rows,) floodlit response (precomputed plausibility check)


@dataclass
class _Solved:
    start: int
    indices: np.ndarray  # (rows, K) int32, −1 empty
    values: np.ndarray  # (rows, K, C) float32
    residual: np.ndarray  # (rows,) float64
    norm: np.ndarray  # (rows,) float64
    hit_cap: np.ndarray  # (rows,) bool
    initial_size: np.ndarray  # (rows,) int32 (0 for "romp")
    fallback_rows: int = 0  # precomputed rows redone on a smaller support
    cpu_s: float = 0.0  # CPU seconds the task took in its worker
    wall_s: float = 0.0  # wall seconds the task took in its worker


@functools.lru_cache(maxsize=4)
def _ensemble_sensing(ensemble: BernoulliEnsemble) -> Sensing:
    return Sensing.from_matrix(ensemble.signs())


def _sensing(s: BernoulliEnsemble | np.ndarray) -> Sensing:
    if isinstance(s, BernoulliEnsemble):
        return _ensemble_sensing(s)
    return Sensing.from_matrix(s)


def _solve_task(task: _Task) -> _Solved:
    """Worker entry point: solve one block of rows (timed in the worker)."""
    cpu0, wall0 = time.process_time(), time.perf_counter()
    if task.blas_threads is not None:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=task.blas_threads, user_api="blas"):
            out = _solve_block(task)
    else:
        out = _solve_block(task)
    out.cpu_s = time.process_time() - cpu0
    out.wall_s = time.perf_counter() - wall0
    return out


def _solve_block(task: _Task) -> _Solved:
    sens = _sensing(task.sensing)
    spec = task.spec
    n_rows = task.y.shape[0]
    parts: list = []
    n_fallback = 0
    init_sizes = np.zeros(n_rows, np.int32)
    for s in range(0, n_rows, spec.batch_rows):
        e = min(n_rows, s + spec.batch_rows)
        y = task.y[s:e]
        common = dict(
            max_support=spec.cap, stop_norm=spec.stop_norm, rtol=spec.rtol, drop_tol=spec.drop_tol,
            nonnegative=spec.nonnegative,
        )
        if spec.algorithm == "romp":
            res = romp_batch(y, sens, b=spec.b, iterations=spec.iterations, **common)
        else:
            init = initial_support(task.h[s:e], task.v[s:e], task.layout, max_pixels=spec.max_initial)
            init_sizes[s:e] = np.count_nonzero(init >= 0, axis=1)
            res = precomputed_batch(y, sens, init, b=spec.b, cycles=spec.iterations, **common)
            if task.flood is not None and spec.fallback_cap:
                n_fallback += _plausible(res, y, sens, init, task.flood[s:e], spec, common)
        parts.append(res)
    width = max((p.indices.shape[1] for p in parts), default=0)
    C = task.y.shape[2]
    idx = np.full((n_rows, width), -1, np.int32)
    val = np.zeros((n_rows, width, C), np.float32)
    row = 0
    for p in parts:
        r = p.indices.shape[0]
        idx[row : row + r, : p.indices.shape[1]] = p.indices
        val[row : row + r, : p.indices.shape[1]] = p.values
        row += r
    return _Solved(
        start=task.start, indices=idx, values=val,
        residual=np.concatenate([p.residual for p in parts]) if parts else np.zeros(0),
        norm=np.concatenate([p.norm for p in parts]) if parts else np.zeros(0),
        hit_cap=np.concatenate([p.hit_cap for p in parts]) if parts else np.zeros(0, bool),
        initial_size=init_sizes,
        fallback_rows=n_fallback,
    )


def _plausible(res, y, sens, init, flood, spec: SolverSpec, common: dict) -> int:
    """Redo implausible precomputed rows on a smaller support; returns how many.

    Transport is non-negative, so a row's ℓ1 norm equals its floodlit response
    (the sum of its horizontal multiline images: every projector pixel is lit once).
    A least-squares solution far above it (``flood_ratio`` times, plus the noise
    stop) oscillates in sign: its support was wrong and too large for the patterns
    to pin down. Such rows are solved again with the first ``fallback_cap − b``
    initial columns (those with the largest ``A``) and the same ROMP cycle, where
    least squares has a noise gain of about 1 (``K ≤ m / 2``), and non-negative
    (the physical prior the check is built on).
    """
    l1 = np.abs(res.values).sum(axis=1).mean(axis=1)
    bad = np.flatnonzero(l1 > spec.flood_ratio * np.maximum(flood, 0.0) + spec.stop_norm)
    if bad.size == 0:
        return 0
    k0 = max(0, spec.fallback_cap - spec.b * spec.iterations)
    opts = dict(common, max_support=spec.fallback_cap, nonnegative=True)
    sub = precomputed_batch(y[bad], sens, init[bad, :k0], b=spec.b, cycles=spec.iterations, **opts)
    w = sub.indices.shape[1]
    if w > res.indices.shape[1]:
        pad = w - res.indices.shape[1]
        res.indices = np.pad(res.indices, ((0, 0), (0, pad)), constant_values=-1)
        res.values = np.pad(res.values, ((0, 0), (0, pad), (0, 0)))
    res.indices[bad] = -1
    res.values[bad] = 0.0
    res.indices[bad, :w] = sub.indices
    res.values[bad, :w] = sub.values
    res.residual[bad] = sub.residual
    res.hit_cap[bad] = sub.hit_cap
    return int(bad.size)


def _to_csr(indices: np.ndarray, values: np.ndarray, n_cols: int) -> SparseTransport:
    """Padded per-row supports → CSR with sorted indices; empty slots and all-zero values dropped."""
    keep = (indices >= 0) & np.any(values != 0, axis=2)
    key = np.where(keep, indices, n_cols).astype(np.int64)
    order = np.argsort(key, axis=1, kind="stable")
    key = np.take_along_axis(key, order, axis=1)
    vals = np.take_along_axis(values, order[:, :, None], axis=1)
    keep = key < n_cols
    counts = np.count_nonzero(keep, axis=1)
    indptr = np.zeros(indices.shape[0] + 1, np.int64)
    np.cumsum(counts, out=indptr[1:])
    return SparseTransport(
        shape=(indices.shape[0], n_cols), indptr=indptr,
        indices=key[keep].astype(np.int32), data=vals[keep].astype(np.float32),
    )


# --------------------------------------------------------------------------- executors


def executor_spec(executor: str, workers: int, n_blocks: int) -> str:
    """Resolve ``"auto"``: serial for a single block, else ``processes:workers``.

    Other strings are :mod:`reflectance6d.executors` specs ("serial", "threads[:N]",
    "processes[:N]", "dask-local[:N]", "dask:ADDRESS") and pass through.
    """
    if executor != "auto":
        return executor
    if n_blocks <= 1:
        return "serial"
    return f"processes:{workers}" if workers else "processes"


# --------------------------------------------------------------------------- driver


@dataclass
class RecoveredRows:
    """Recovered rows of one camera.

    matrix : SparseTransport (n_rows, n_cols), float32 values
    residual : (n_rows,) ‖y − Φ t‖ over all channels; norm : (n_rows,) ‖y‖
    hit_cap : (n_rows,) bool; initial_size : (n_rows,) initial support sizes
    diagnostics : blocks, worker_cpu_s (CPU seconds summed over the tasks — on a
        shared machine, this over the number of cores estimates the wall time on
        dedicated cores), worker_wall_s
    """

    matrix: SparseTransport
    residual: np.ndarray
    norm: np.ndarray
    hit_cap: np.ndarray
    initial_size: np.ndarray
    diagnostics: dict = field(default_factory=dict)


def recover_rows(
    y: np.ndarray,
    sensing: BernoulliEnsemble | np.ndarray,
    spec: SolverSpec,
    *,
    h: np.ndarray | None = None,
    v: np.ndarray | None = None,
    layout: MultilineLayout | None = None,
    flood: np.ndarray | None = None,
    executor: Executor | str = "serial",
    workers: int = 0,
    block_rows: int = 4096,
    on_block: Callable[[int, int, SparseTransport], None] | None = None,
    progress: bool = False,
    label: str = "cs recovery",
) -> RecoveredRows:
    """Solve every row of ``y`` over row blocks.

    y : (n_rows, m) or (n_rows, m, C) measurements (pattern differences) per row
    sensing : the Bernoulli ensemble (rebuilt from its seed in the workers) or an
        explicit (m, n) sensing matrix
    h, v : (n_rows, n_h), (n_rows, n_v) strip responses for "precomputed"
    flood : (n_rows,) floodlit response of every row (the plausibility check)
    executor : an Executor (e.g. a Dask client's ``get_executor()``; BLAS is limited
        to one thread per task), or a spec string:
        "auto" (see :func:`executor_spec`) or one of :mod:`reflectance6d.executors`
    workers : processes for "auto" (0 = all cores)
    block_rows : rows per task
    """
    y = np.asarray(y)
    if y.ndim == 2:
        y = y[:, :, None]
    if y.ndim != 3:
        raise ShapeError(f"measurements have shape {y.shape}, expected (rows, m, C)")
    if isinstance(sensing, BernoulliEnsemble):
        m, n_cols = sensing.count, sensing.n_pixels
    else:
        sensing = np.asarray(sensing)
        if sensing.ndim != 2:
            raise ShapeError(f"sensing matrix has shape {sensing.shape}, expected (m, n)")
        m, n_cols = sensing.shape
    if y.shape[1] != m:
        raise ShapeError(f"measurements have {y.shape[1]} patterns, sensing has {m}")
    if spec.algorithm == "precomputed":
        if h is None or v is None or layout is None:
            raise ConfigError("the precomputed algorithm needs strip responses h, v and their layout")
        if h.shape != (y.shape[0], layout.n_strips[0]) or v.shape != (y.shape[0], layout.n_strips[1]):
            raise ShapeError(
                f"strip responses have shapes {h.shape}, {v.shape}, expected "
                f"({y.shape[0]}, {layout.n_strips[0]}), ({y.shape[0]}, {layout.n_strips[1]})"
            )
    if block_rows < 1:
        raise ConfigError(f"block_rows={block_rows} must be >= 1")
    n_rows = y.shape[0]
    starts = list(range(0, n_rows, block_rows))
    if isinstance(executor, str):
        ctx = open_executor(executor_spec(executor, workers, len(starts)), preload=["capture.cs.batched"])
    else:
        ctx = contextlib.nullcontext(executor)
    with ctx as ex:
        # one BLAS thread per task, also in-process: the products are small, and a
        # multi-threaded BLAS measured ~4x slower per row on the shared 2-core machine
        blas = 1
        return _drive(y, sensing, spec, h, v, layout, flood, ex, blas, starts, block_rows, n_cols, on_block, progress, label)


def _drive(y, sensing, spec, h, v, layout, flood, ex, blas, starts, block_rows, n_cols, on_block, progress, label) -> RecoveredRows:
    n_rows = y.shape[0]
    y32 = y.astype(np.float32, copy=False)

    def task(s: int) -> _Task:
        e = min(n_rows, s + block_rows)
        return _Task(
            start=s, y=np.ascontiguousarray(y32[s:e]), sensing=sensing, spec=spec, blas_threads=blas,
            h=None if h is None else np.ascontiguousarray(h[s:e], np.float32),
            v=None if v is None else np.ascontiguousarray(v[s:e], np.float32),
            layout=layout,
            flood=None if flood is None else np.ascontiguousarray(flood[s:e], np.float64),
        )

    solved: dict[int, _Solved] = {}
    pieces: list[SparseTransport] = []
    bar = Progress(label, total=n_rows, enabled=progress)
    done_rows = 0
    next_emit = 0
    window = 2 * executor_workers(ex) + 1
    try:
        pending: dict[int, Future] = {}
        queue = list(starts)
        while queue or pending:
            while queue and len(pending) < window:
                s = queue.pop(0)
                pending[s] = ex.submit(_solve_task, task(s))
            s0 = min(pending)
            res = pending.pop(s0).result()
            solved[s0] = res
            done_rows += res.indices.shape[0]
            bar.update(done_rows)
            while next_emit < len(starts) and starts[next_emit] in solved:
                s = starts[next_emit]
                blk = _to_csr(solved[s].indices, solved[s].values, n_cols)
                pieces.append(blk)
                if on_block is not None:
                    on_block(s, s + blk.shape[0], blk)
                solved[s] = _strip_arrays(solved[s])
                next_emit += 1
    finally:
        bar.close()
    C = y.shape[2]
    matrix = _concat_rows(pieces, n_cols, C) if pieces else SparseTransport.empty((0, n_cols), C)
    parts = [solved[s] for s in starts]
    residual = np.concatenate([p.residual for p in parts]) if parts else np.zeros(0)
    norm = np.concatenate([p.norm for p in parts]) if parts else np.zeros(0)
    hit_cap = np.concatenate([p.hit_cap for p in parts]) if parts else np.zeros(0, bool)
    init = np.concatenate([p.initial_size for p in parts]) if parts else np.zeros(0, np.int32)
    diag = {
        "blocks": len(parts),
        "fallback_rows": int(sum(p.fallback_rows for p in parts)),
        "worker_cpu_s": float(sum(p.cpu_s for p in parts)),
        "worker_wall_s": float(sum(p.wall_s for p in parts)),
    }
    return RecoveredRows(matrix, residual, norm, hit_cap, init, diag)


def _strip_arrays(s: _Solved) -> _Solved:
    """Keep only the per-row diagnostics of a block once its CSR piece exists."""
    return _Solved(s.start, s.indices[:, :0], s.values[:, :0], s.residual, s.norm, s.hit_cap, s.initial_size,
                   s.fallback_rows, s.cpu_s, s.wall_s)


def _concat_rows(pieces: list[SparseTransport], n_cols: int, channels: int) -> SparseTransport:
    n_rows = sum(p.shape[0] for p in pieces)
    indptr = np.zeros(n_rows + 1, np.int64)
    offset = 0
    row = 0
    for p in pieces:
        indptr[row + 1 : row + p.shape[0] + 1] = p.indptr[1:] + offset
        offset += p.nnz
        row += p.shape[0]
    indices = np.concatenate([p.indices for p in pieces])
    data = np.concatenate([p.data for p in pieces]) if pieces else np.zeros((0, channels), np.float32)
    return SparseTransport(shape=(n_rows, n_cols), indptr=indptr, indices=indices, data=data)
