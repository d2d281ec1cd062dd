"""Sources of transport rows and the picklable tasks that relight over them.

A *source* serves CSR rows of any view and level:

- :class:`StoreSource`: a field store on disk, reopened by path inside each task (so
  it works in worker processes and on Dask workers that see the same path);
- :class:`MemorySource`: views held in memory (from Transports, or a field loaded
  with :meth:`MemorySource.from_store`); use it with the serial or a thread executor
  (a process executor would pickle the arrays into every task).

Work is split into *units* (view, level, block of camera rows) and the units into
tasks of roughly equal entry counts; a task accumulates its units in float64 and
returns per-grid block totals (dual) or camera-row values (primal).

In memory the dual can instead run over the *transposed* matrices (projector blocks ×
camera pixels, :meth:`MemorySource.columns`, built once per view and level and
cached): a task then owns a range of projector blocks of one grid, sums every view's
terms for them in registers and returns just that range (:func:`plan_column_tasks`,
:func:`dual_columns_task`), so workers never update the same accumulator and no
scattered read-modify-write is done. float16 levels with ≤ 3 channels are held packed,
8 bytes per entry (:mod:`reflectance6d.relight_packed`, float32 products); others as a
transposed CSR summed in float64 (:mod:`reflectance6d.relight_gather`).
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from .buffer_pool import BufferPool
from .errors import ConfigError, ShapeError, StoreError
from .executors import open_executor, run_tasks
from .relight_gather import TransposedColumns, aligned4, transpose
from .relight_kernels import matvec, rmatvec_into, tile_order
from .relight_packed import PackedColumns, pack_columns, pack_rows, packable
from .store_layout import ViewKey, parse_key
from .transport import BlockGrid, Transport

__all__ = ["SourceView", "SourceLevel", "StoreSource", "MemorySource", "as_source", "plan_tasks",
           "plan_column_tasks", "dual_task", "dual_columns_task", "column_lights", "primal_task", "grid_id"]


def grid_id(grid: BlockGrid) -> str:
    """A stable identifier of a block grid (views with equal grids share it)."""
    h = hashlib.blake2b(digest_size=12)
    h.update(np.asarray(grid.y_edges, np.int64).tobytes())
    h.update(b"|")
    h.update(np.asarray(grid.x_edges, np.int64).tobytes())
    return h.hexdigest()


@dataclass(frozen=True, eq=False)
class SourceLevel:
    grid: BlockGrid
    block_ptr: np.ndarray  # (n_row_blocks + 1,) entry offsets of the row blocks


@dataclass(frozen=True, eq=False)
class SourceView:
    key: ViewKey
    camera_shape: tuple[int, int]
    levels: tuple[SourceLevel, ...]

    @property
    def n_camera(self) -> int:
        return self.camera_shape[0] * self.camera_shape[1]


class StoreSource:
    """Rows read from a field store by path (each task opens the store itself)."""

    def __init__(self, store) -> None:
        from .store import FieldStore

        self.path = str(store.path if isinstance(store, FieldStore) else Path(store))
        self._store = store if isinstance(store, FieldStore) else None

    def __getstate__(self):
        return {"path": self.path}

    def __setstate__(self, state):
        self.path = state["path"]
        self._store = None

    @property
    def store(self):
        if self._store is None:
            from .store import FieldStore

            self._store = FieldStore.open(self.path, "r")
        return self._store

    @property
    def projector_shape(self) -> tuple[int, int]:
        return self.store.projector_shape

    @property
    def channels(self) -> int:
        return self.store.channels

    @property
    def row_block(self) -> int:
        return self.store.row_block

    def keys(self) -> list[ViewKey]:
        return self.store.keys()

    def view(self, key) -> SourceView:
        info = self.store.view_info(key)
        return SourceView(info.key, info.camera_shape,
                          tuple(SourceLevel(lv.grid, lv.block_ptr) for lv in info.levels))

    def rows(self, key: ViewKey, level: int, r0: int, r1: int):
        """(indptr from 0, indices, stored values, scale) of camera pixels [r0, r1) of one
        level; transport values are ``stored values · scale``."""
        ip, idx, dat = self.store.read_csr_raw(key, level, (r0, r1))
        lv = self.store.view_info(key).levels[level]
        if idx.size and int(idx.max()) >= lv.grid.n_blocks:
            raise StoreError(f"view {key} level {level}: column {int(idx.max())} outside {lv.grid.n_blocks} blocks (damaged store?)")
        return ip, idx, dat, lv.value_scale

    def packed_rows(self, key, level: int) -> None:
        """None: a store's rows are read and multiplied as CSR (see
        :meth:`MemorySource.packed_rows`)."""
        return None


class MemorySource:
    """Views held in memory: ``{ViewKey: [(grid, indptr, indices, values, scale), ...levels]}``
    (transport values are ``values · scale``)."""

    def __init__(self, views: dict, *, projector_shape, channels: int, camera_shapes: dict, row_block: int = 32) -> None:
        self._views = views
        self.projector_shape = tuple(int(v) for v in projector_shape)
        self.channels = int(channels)
        self._camera_shapes = camera_shapes
        self.row_block = int(row_block)
        self._meta = {}
        self._columns: dict[tuple[ViewKey, int], PackedColumns | TransposedColumns] = {}
        self._column_plans: dict[tuple, list] = {}
        self._packed_rows: dict[tuple[ViewKey, int], PackedColumns | None] = {}  # None: not packable
        # the column forms' lights of the last dual, for the next (one per view and form type)
        self._light_buffers = BufferPool(per_kind=len(views))
        for key, levels in views.items():
            hc, wc = camera_shapes[key]
            n = hc * wc
            rpb = self.row_block * wc
            n_rb = math.ceil(hc / self.row_block)
            lv_meta = []
            for li, (grid, indptr, indices, values, _scale) in enumerate(levels):
                if indptr.shape != (n + 1,):
                    raise ShapeError(f"view {key} level {li}: indptr {indptr.shape}, camera has {n} pixels")
                if indices.size and int(indices.max()) >= grid.n_blocks:
                    raise ShapeError(f"view {key} level {li}: column {int(indices.max())} outside {grid.n_blocks} blocks")
                bp = indptr[np.minimum(np.arange(n_rb + 1) * rpb, n)]
                lv_meta.append(SourceLevel(grid, bp))
            self._meta[key] = SourceView(key, (hc, wc), tuple(lv_meta))

    @classmethod
    def from_transports(cls, transports, *, row_block: int = 32) -> "MemorySource":
        """transports : a Transport (key 0:0), a sequence (keys 0:0, 1:0, ... one position
        per transport) or a mapping key → Transport."""
        if isinstance(transports, Transport):
            transports = {ViewKey(0, 0): transports}
        elif not isinstance(transports, Mapping):
            transports = {ViewKey(k, 0): t for k, t in enumerate(transports)}
        views, shapes = {}, {}
        proj = channels = None
        for key, t in transports.items():
            key = parse_key(key)
            if not isinstance(t, Transport):
                raise ShapeError(f"view {key}: expected a Transport, got {type(t).__name__}")
            if proj is None:
                proj, channels = t.projector_shape, t.channels
            if t.projector_shape != proj or t.channels != channels:
                raise ShapeError(f"view {key} has projector {t.projector_shape}×{t.channels}, others {proj}×{channels}")
            views[key] = [(lv.grid, np.asarray(lv.matrix.indptr, np.int64), np.ascontiguousarray(lv.matrix.indices),
                           np.ascontiguousarray(lv.matrix.data), 1.0) for lv in t.levels]
            shapes[key] = t.camera_shape
        if not views:
            raise ShapeError("no transports given")
        return cls(views, projector_shape=proj, channels=channels, camera_shapes=shapes, row_block=row_block)

    @classmethod
    def from_store(cls, store, keys=None, *, transposed: bool = False, packed_rows: bool = False,
                   progress: bool = False, workers: int | None = None) -> "MemorySource":
        """Load views of a field into memory, values kept in the stored dtype (float16
        stays 2 bytes per value), for fast repeated relighting.

        transposed : also build the transposed matrices the dual uses now
            (:meth:`build_transposed`) instead of at the first dual.
        packed_rows : also pack the rows for the primal (:meth:`build_packed_rows`).
        workers : threads that read (and transpose) views side by side (default: one
            per CPU, at most 8; 1 = in this thread). The compiled transposes release
            the GIL: 4 full-size positions transposed in 1.1–1.35 s on 2 threads
            against 2.7–3.9 s in one. The reads gained nothing measurable on the
            2-core development VM (0.85–1.8 s either way: Zarr already decodes a
            read's chunks concurrently); a slower disk or a network file system may
            overlap them.
        """
        ks = store.keys() if keys is None else [parse_key(k) for k in keys]

        def load(key):
            info = store.view_info(key)
            levels = [(lv.grid,) + tuple(store.read_csr_raw(key, li)) + (lv.value_scale,)
                      for li, lv in enumerate(info.levels)]
            return levels, info.camera_shape

        loaded = _threaded("load", load, ks, workers, progress)
        views = {key: lv for key, (lv, _shape) in zip(ks, loaded)}
        shapes = {key: shape for key, (_lv, shape) in zip(ks, loaded)}
        src = cls(views, projector_shape=store.projector_shape, channels=store.channels,
                  camera_shapes=shapes, row_block=store.row_block)
        if transposed:
            src.build_transposed(progress=progress, workers=workers)
        if packed_rows:
            src.build_packed_rows(progress=progress, workers=workers)
        return src

    def keys(self) -> list[ViewKey]:
        return sorted(self._views)

    def view(self, key) -> SourceView:
        key = parse_key(key)
        if key not in self._meta:
            raise StoreError(f"view {key} is not in this field; it has {[str(k) for k in self.keys()]}")
        return self._meta[key]

    def rows(self, key: ViewKey, level: int, r0: int, r1: int):
        _grid, indptr, indices, values, scale = self._views[key][level]
        lo, hi = int(indptr[r0]), int(indptr[r1])
        return indptr[r0 : r1 + 1] - lo, indices[lo:hi], values[lo:hi], scale

    @property
    def nbytes(self) -> int:
        """Bytes held: the CSR arrays, any transposed copies and packed rows built so far
        and the spare light buffers a dual by columns leaves for the next (16 B per
        camera pixel and view for float16 fields)."""
        csr = sum(a.nbytes for lvs in self._views.values() for (_g, *arrs, _s) in lvs for a in arrs)
        packed = sum(r.nbytes for r in self._packed_rows.values() if r is not None)
        return csr + sum(c.nbytes for c in self._columns.values()) + packed + self._light_buffers.nbytes

    def light_buffer(self, n: int, dtype) -> np.ndarray:
        """An (n, 4) ``dtype`` array for a column form's light: a spare left by an
        earlier dual (contents undefined) or a new one with aligned rows."""
        return self._light_buffers.take((n, 4), dtype, lambda: aligned4(n, dtype))

    def drop_spare_lights(self) -> None:
        """Free the light arrays kept from the last dual (the next one makes new ones)."""
        self._light_buffers.clear()

    def recycle_lights(self, lights: Mapping) -> None:
        """Keep the arrays of :func:`column_lights`'s result for the next dual (they must
        no longer be in use; read-only ones, e.g. unpickled from a worker, are dropped)."""
        self._light_buffers.give(x for x, _factor in lights.values() if x.flags.writeable and x.flags.c_contiguous)

    def columns(self, key, level: int) -> PackedColumns | TransposedColumns:
        """Level ``level`` of view ``key`` transposed (projector blocks × camera pixels)
        for the gathering dual, built on first use and cached: packed (8 B per entry
        and ~1.5 pad records per column, float32 products) for float16 values with
        ≤ 3 channels, else a transposed CSR (float64). Values are still to be
        multiplied by the level's :meth:`scale`."""
        key = parse_key(key)
        k = (key, int(level))
        c = self._columns.get(k)
        if c is None:
            grid, indptr, indices, values, _scale = self._views[key][level]
            n_camera = self._meta[key].n_camera
            if packable(values):
                c = pack_columns(*transpose(indptr, indices, values, grid.n_blocks), n_camera)
            else:
                c = TransposedColumns.of(indptr, indices, values, grid.n_blocks, n_camera)
            self._columns[k] = c
        return c

    def column_plan(self, keys, n_tasks: int) -> list[tuple[str, int, int, list[tuple]]]:
        """:func:`plan_column_tasks` for these views, cached (the column forms never change)."""
        k = (tuple(parse_key(key) for key in keys), int(n_tasks))
        plan = self._column_plans.get(k)
        if plan is None:
            plan = self._column_plans[k] = plan_column_tasks(self, list(k[0]), k[1])
        return plan

    def has_transposed(self, key, level: int) -> bool:
        return (parse_key(key), int(level)) in self._columns

    def build_transposed(self, keys=None, *, progress: bool = False, workers: int | None = None) -> None:
        """Build (and cache) the transposed matrices of every level of the given views,
        ``workers`` threads side by side (as in :meth:`from_store`)."""
        ks = self.keys() if keys is None else [parse_key(k) for k in keys]
        _threaded("transpose", lambda key: [self.columns(key, li) for li in range(len(self._views[key]))],
                  ks, workers, progress)

    def scale(self, key, level: int) -> float:
        return float(self._views[parse_key(key)][level][4])

    def packed_rows(self, key, level: int) -> PackedColumns | None:
        """Level ``level`` of view ``key`` with its rows packed for the primal, if
        :meth:`build_packed_rows` packed it (else None: the primal multiplies the CSR).
        The packed form of :mod:`reflectance6d.relight_packed` serves rows as well as
        columns: its product ``Σ_j T[i, j] · p[j]`` over row i is the primal's."""
        return self._packed_rows.get((parse_key(key), int(level)))

    def build_packed_rows(self, keys=None, *, progress: bool = False, workers: int | None = None) -> None:
        """Pack the rows of the given views' float16 levels (≤ 3 channels) for the
        primal (:func:`~reflectance6d.relight_packed.pack_rows`): ~9 B per entry more
        memory; the primal then forms float32 products (≤ 10⁻⁵ of Σ|T||p|,
        as the packed dual) about twice as fast as the float64 CSR product (bench_store:
        0.13 vs 0.28–0.42 s for 16 positions), which the other levels keep. ``workers`` as in :meth:`from_store`."""
        ks = self.keys() if keys is None else [parse_key(k) for k in keys]
        _threaded("pack rows", lambda key: [self._pack_rows(key, li) for li in range(len(self._views[key]))],
                  ks, workers, progress)

    def _pack_rows(self, key: ViewKey, level: int) -> None:
        k = (key, level)
        if k in self._packed_rows:
            return
        grid, indptr, indices, values, _scale = self._views[key][level]
        self._packed_rows[k] = pack_rows(indptr, indices, values, grid.n_blocks) if packable(values) else None


_MAX_LOAD_THREADS = 8  # default cap: each view in flight also holds its transpose's temporaries


def _threaded(label: str, fn, items: list, workers: int | None, progress: bool) -> list:
    """``[fn(x) for x in items]`` on ``workers`` threads (default one per CPU, at most
    :data:`_MAX_LOAD_THREADS`) through :func:`~reflectance6d.executors.run_tasks`: in
    order, with a progress line, the first error re-raised."""
    if workers is not None and int(workers) < 1:
        raise ConfigError(f"workers={workers}: give at least 1 thread (or None: one per CPU)")
    n = min(len(items), min(os.cpu_count() or 1, _MAX_LOAD_THREADS) if workers is None else int(workers))
    with open_executor("serial" if n <= 1 else f"threads:{n}") as ex:
        return run_tasks(ex, fn, [(x,) for x in items], label=label, progress=progress)


def as_source(field):
    """FieldStore / path → StoreSource; Transport(s) → MemorySource; sources pass through."""
    from .store import FieldStore

    if isinstance(field, (StoreSource, MemorySource)):
        return field
    if isinstance(field, FieldStore):
        return StoreSource(field)
    if isinstance(field, (str, Path)):
        return StoreSource(FieldStore.open(field, "r"))
    return MemorySource.from_transports(field)


# ---------------------------------------------------------------------- planning


def plan_tasks(source, keys, n_tasks: int, *, active_rows: Mapping | None = None) -> list[list[tuple]]:
    """Split the row blocks of the given views into ``n_tasks`` groups of similar nnz.

    Returns a list of tasks, each a list of ``(key, level, r0, r1)`` camera-pixel row
    ranges (consecutive row blocks of one level merged). ``active_rows[key]`` (a bool
    array over row blocks) skips row blocks whose light is zero.
    """
    units = []
    for key in keys:
        v = source.view(key)
        wc = v.camera_shape[1]
        rpb = source.row_block * wc
        for li, lv in enumerate(v.levels):
            counts = np.diff(lv.block_ptr)
            for rb, c in enumerate(counts.tolist()):
                if c == 0:
                    continue
                if active_rows is not None and not active_rows[key][rb]:
                    continue
                units.append((key, li, rb * rpb, min((rb + 1) * rpb, v.n_camera), c))
    if not units:
        return []
    total = sum(u[4] for u in units)
    n_tasks = max(1, min(int(n_tasks), len(units)))
    target = total / n_tasks
    tasks: list[list[tuple]] = [[]]
    acc = 0
    for u in units:
        if acc >= target * len(tasks) and len(tasks) < n_tasks:
            tasks.append([])
        t = tasks[-1]
        if t and t[-1][0] == u[0] and t[-1][1] == u[1] and t[-1][3] == u[2]:
            t[-1] = (u[0], u[1], t[-1][2], u[3])  # merge consecutive row blocks
        else:
            t.append((u[0], u[1], u[2], u[3]))
        acc += u[4]
    return [t for t in tasks if t]


def plan_column_tasks(source: "MemorySource", keys, n_tasks: int) -> list[tuple[str, int, int, list[tuple]]]:
    """Split the projector blocks of every grid into ranges of similar work.

    The work of a block range is its entry count summed over the views (and levels)
    with that grid, from the column forms (built here if needed). Returns
    ``[(grid_id, j0, j1, [(key, level), ...]), ...]``: each task covers blocks
    ``[j0, j1)`` of one grid for all the listed (view, level) pairs.
    """
    by_grid: dict[str, list[tuple]] = {}
    grids: dict[str, BlockGrid] = {}
    for key in keys:
        for li, lv in enumerate(source.view(key).levels):
            gid = grid_id(lv.grid)
            grids[gid] = lv.grid
            by_grid.setdefault(gid, []).append((key, li))
    work = {}
    for gid, pairs in by_grid.items():
        cum = np.zeros(grids[gid].n_blocks + 1, np.int64)
        for key, li in pairs:
            cum += source.columns(key, li).work
        work[gid] = cum
    total = sum(int(c[-1]) for c in work.values())
    if total == 0:
        return []
    n_tasks = max(1, int(n_tasks))
    tasks = []
    for gid, cum in work.items():
        if cum[-1] == 0:
            continue
        # this grid's share of the tasks, in proportion to its entries (at least one)
        k = max(1, round(n_tasks * int(cum[-1]) / total))
        cuts = np.searchsorted(cum, np.linspace(0, cum[-1], k + 1)[1:-1], side="left")
        edges = np.unique(np.concatenate([[0], cuts, [grids[gid].n_blocks]]))
        for j0, j1 in zip(edges[:-1].tolist(), edges[1:].tolist()):
            if cum[j1] > cum[j0]:
                tasks.append((gid, j0, j1, by_grid[gid]))
    return tasks


# ---------------------------------------------------------------------- tasks


def dual_columns_task(source: "MemorySource", gid: str, j0: int, j1: int, pairs: list[tuple],
                      lights: dict, into: np.ndarray | None = None) -> tuple[str, int, np.ndarray | None]:
    """Blocks ``[j0, j1)`` of one grid: ``Σ_(key, level) scale · T_klᵀ y_k`` there.

    pairs : ``[(key, level), ...]`` with this grid; lights : ``(key, form type) →
    (array, factor)`` from the forms' ``light`` (:func:`column_lights`)
    into : (j1 - j0, C) float64 C-contiguous, the caller's totals of these blocks, to
        add to in place (an executor that shares memory: :func:`~reflectance6d.executors.shares_memory`)
    returns ``(grid_id, j0, (j1 - j0, C) float64 block totals)``, or ``(grid_id, j0,
    None)`` when they went into ``into``
    """
    out = np.zeros((j1 - j0, source.channels)) if into is None else into
    for key, level in pairs:
        form = source.columns(key, level)
        light = lights.get((key, type(form).__name__))
        if light is None:
            continue
        x, factor = light
        form.dual_into(x, out, j0, j1, scale=source.scale(key, level) * factor)
    return gid, j0, None if into is not None else out


def light_name(key) -> str:
    """How errors name a view's light pattern."""
    return f"light pattern of view {key}"


def column_lights(source: "MemorySource", y: Mapping, *, executor=None) -> dict:
    """The lights the column forms of the lit views read: ``(key, form type) → (array,
    factor)``, prepared as one task per view and form type on ``executor`` (default here)
    in the source's spare buffers (:meth:`MemorySource.light_buffer`; give them back
    with :meth:`MemorySource.recycle_lights` once the product is done).
    Raises ShapeError for a light with NaN or inf (the forms' ``light`` checks it)."""
    todo = []
    for key, yk in y.items():
        if yk.shape[0] != source.view(key).n_camera:
            raise ShapeError(f"light of view {key} has {yk.shape[0]} pixels, the view {source.view(key).n_camera}")
        kinds = {type(source.columns(key, level)) for level in range(len(source.view(key).levels))}
        todo += [(key, kind) for kind in sorted(kinds, key=lambda k: k.__name__)]
    args = [(kind.light, y[key], light_name(key), source.light_buffer(y[key].shape[0], kind.LIGHT_DTYPE))
            for key, kind in todo]
    if executor is None:
        results = [light(yk, name=name, out=buf) for light, yk, name, buf in args]
    else:
        futures = [executor.submit(light, yk, name=name, out=buf) for light, yk, name, buf in args]
        results = [f.result() for f in futures]
    return {(key, kind.__name__): r for (key, kind), r in zip(todo, results)}


def dual_task(source, items: list[tuple]) -> dict[str, np.ndarray]:
    """Σ over items of ``T_lᵀ y`` per level grid.

    items : ``(key, level, r0, r1, grid_id, n_blocks, y)`` with y (r1 - r0, C) float64
    returns grid_id → (n_blocks, C) float64 block totals
    """
    totals: dict[str, np.ndarray] = {}
    for key, level, r0, r1, gid, n_blocks, y in items:
        ip, idx, dat, scale = source.rows(key, level, r0, r1)
        out = totals.get(gid)
        if out is None:
            out = totals[gid] = np.zeros((n_blocks, y.shape[1]))
        yk = np.ascontiguousarray(y, np.float64)
        if scale != 1.0:
            yk = yk * scale  # a power of two: exact, the same as scaling every value
        rmatvec_into(ip, idx, dat, yk, out, order=_order(source, key, r0, r1))
    return totals


def primal_task(source, items: list[tuple], pattern: np.ndarray) -> list[tuple]:
    """``T_l x_l`` for every item, x_l the pattern's block means on level l's grid: over
    the level's packed rows where the source has them (:meth:`MemorySource.packed_rows`),
    else over its CSR.

    items : ``(key, level, r0, r1)``; pattern (Hp, Wp, C) float64
    returns ``[(key, r0, r1, values (r1 - r0, C) float64), ...]``
    """
    means: dict[str, np.ndarray] = {}
    packed_means: dict[str, tuple] = {}  # grid → the means as packed rows read them
    out = []
    for key, level, r0, r1 in items:
        grid = source.view(key).levels[level].grid
        gid = grid_id(grid)
        if gid not in means:
            sums = grid.block_sums(pattern)
            means[gid] = sums if grid.is_pixels else np.ascontiguousarray(sums / grid.block_areas()[:, None])
        packed = source.packed_rows(key, level)
        if packed is not None:
            if gid not in packed_means:
                packed_means[gid] = packed.light(means[gid], name="projector pattern")
            x, factor = packed_means[gid]
            vals = np.zeros((r1 - r0, packed.channels))
            packed.dual_into(x, vals, r0, r1, scale=source.scale(key, level) * factor)
            out.append((key, r0, r1, vals))
            continue
        ip, idx, dat, scale = source.rows(key, level, r0, r1)
        vals = matvec(ip, idx, dat, means[gid], order=_order(source, key, r0, r1))
        if scale != 1.0:
            vals *= scale
        out.append((key, r0, r1, vals))
    return out


def _order(source, key, r0: int, r1: int):
    """Tile order of camera pixels [r0, r1) (whole image rows, as planned)."""
    wc = source.view(key).camera_shape[1]
    if r0 % wc or r1 % wc:
        return None
    return tile_order((r1 - r0) // wc, wc)
