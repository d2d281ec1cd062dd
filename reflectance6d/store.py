"""The chunked Zarr 6D field store.

A field is one Zarr v3 group on the local file system holding, per camera position,
the sparse transport levels of every view at that position, the position's calibration
and its capture metadata. The on-disk layout is documented in ``docs/field-format.md``;
keys are ``ViewKey(position, view)`` (see :mod:`reflectance6d.store_layout`).

Usage::

    from reflectance6d.store import FieldStore

    store = FieldStore.create("scene.r6d", projector_shape=(768, 1024), channels=3)
    store.write_position(0, [transport_cam0, transport_cam1],
                         calibration={"projector": {...}, "cameras": [{...}, {...}]},
                         capture=result.metadata())       # committed when this returns
    store = FieldStore.open("scene.r6d")                  # read-only
    store.positions()            # [0, ...]   committed positions only
    store.keys()                 # [ViewKey(0, 0), ViewKey(0, 1), ...]
    t = store.read_view((0, 1))  # one view's Transport (all levels)
    ts = store.read_position(0)  # every view of position 0
    lv = store.read_level((0, 1), level=0)
    rows = store.read_rows((0, 1), level=0, image_rows=(32, 64))
    rf = store.reflectance_function((x, y))     # one camera pixel across all views
    img = store.projector_pixel_image((0, 1), (u, v))
    report = store.verify()                     # digests, incomplete positions

Every read touches only the arrays (and, for row slices, the chunks) it needs.

Crash safety: ``write_position`` holds a per-position lock, removes any earlier
content of the position (commit marker first), writes all arrays and attributes,
fsyncs them (``durable=True``), then writes the commit marker last. Readers only see
committed positions. Opening a store for writing (``mode="a"``) runs :meth:`cleanup`,
which removes uncommitted positions that no live process is writing and the
``.partial`` files a killed writer can leave. Field-level attributes are written once,
at creation, and never updated (Zarr rewrites a node's ``zarr.json`` on every
attribute update, so concurrent updates would lose writes); the list of positions is
the list of commit markers. Several processes may write different positions at once.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from .errors import SchemaError, ShapeError, StoreError
from .store_commit import (
    MARKER_FORMAT,
    _fsync_dir,
    digest,
    fsync_tree,
    new_write_id,
    position_lock,
    read_marker,
    remove_tree,
    try_position_lock,
    write_json_atomic,
)
from .store_layout import (
    ATTRS_KEY,
    COMPRESSIONS,
    FORMAT,
    MARKER_NAME,
    SCHEMA_VERSION,
    ViewKey,
    array_codecs,
    check_shape2,
    check_value_dtype,
    decode_values,
    encode_values,
    level_name,
    normalise_calibration,
    parse_key,
    parse_position_name,
    position_name,
    to_plain,
    view_name,
)
from .transport import BlockGrid, SparseTransport, Transport, TransportLevel

__all__ = ["FieldStore", "ViewInfo", "LevelInfo", "PixelReflectance", "ViewKey", "parse_key"]

_TILES_PER_AXIS = 32


@dataclass(frozen=True, eq=False)
class LevelInfo:
    """What a level's attributes say, without its arrays.

    grid : the level's projector block grid
    nnz : stored entries
    block_ptr : (n_row_blocks + 1,) entry offset at the start of every row block
    tile : (ty, tx, nty, ntx) block-tile size and tile-grid shape of the ``tiles`` array
    value_exponent : stored values are ``value · 2**-value_exponent`` (see
        :func:`reflectance6d.store_layout.encode_values`; 0 for float32 fields)
    """

    grid: BlockGrid
    nnz: int
    block_ptr: np.ndarray
    tile: tuple[int, int, int, int]
    value_exponent: int = 0

    @property
    def value_scale(self) -> float:
        """Multiply stored values by this to get transport values."""
        return 2.0**self.value_exponent

    def tile_of_block(self, block: int) -> int:
        ty, tx, _nty, ntx = self.tile
        by, bx = divmod(int(block), self.grid.grid_shape[1])
        return (by // ty) * ntx + bx // tx


@dataclass(frozen=True, eq=False)
class ViewInfo:
    """One view's shapes and levels. camera_shape (Hc, Wc); levels coarse → fine."""

    key: ViewKey
    camera_shape: tuple[int, int]
    levels: tuple[LevelInfo, ...]
    transport_meta: dict
    write_id: str

    @property
    def n_camera(self) -> int:
        return self.camera_shape[0] * self.camera_shape[1]

    @property
    def nnz(self) -> int:
        return sum(lv.nnz for lv in self.levels)


@dataclass(frozen=True, eq=False)
class PixelReflectance:
    """One camera pixel's reflectance function in every selected view.

    keys : the views, one matrix row each
    pixel : (x, y) camera pixel
    matrix : (len(keys), Hp·Wp) full-resolution rows (coarse-level entries spread
        evenly over their block's pixels, as in ``Transport.to_full``), C channels
    """

    keys: tuple[ViewKey, ...]
    pixel: tuple[int, int]
    projector_shape: tuple[int, int]
    matrix: SparseTransport

    def image(self, key) -> np.ndarray:
        """(Hp, Wp, C) float64: the reflectance function of one view as an image."""
        k = self.keys.index(parse_key(key))
        lo, hi = self.matrix.indptr[k], self.matrix.indptr[k + 1]
        out = np.zeros((self.projector_shape[0] * self.projector_shape[1], self.matrix.channels))
        out[self.matrix.indices[lo:hi]] = self.matrix.data[lo:hi]
        return out.reshape(self.projector_shape + (self.matrix.channels,))


_STALE_CREATE_S = 60.0  # a field's creation takes milliseconds: an older half-made one was interrupted


class FieldStore:
    """A reflectance field on disk. Make one with :meth:`create` or :meth:`open`."""

    def __init__(self, path: Path, attrs: dict, *, writable: bool, durable: bool = True) -> None:
        import zarr.storage

        self._path = Path(path)
        self._attrs = attrs
        self._writable = writable
        self._durable = durable
        self._zstore = zarr.storage.LocalStore(str(self._path), read_only=not writable)
        self._info_cache: dict[ViewKey, ViewInfo] = {}

    # ------------------------------------------------------------------ open / create
    @classmethod
    def create(
        cls,
        path: str | os.PathLike,
        *,
        projector_shape: tuple[int, int],
        channels: int = 3,
        value_dtype: str = "float16",
        compression: str = "pcodec",
        row_block: int = 32,
        chunk_entries: int = 2**18,
        meta: dict | None = None,
        overwrite: bool = False,
        durable: bool = True,
    ) -> "FieldStore":
        """Create an empty field and return it open for writing.

        projector_shape : (Hp, Wp) projector pixels, shared by every position
        channels : C, shared by every view
        value_dtype : "float16" (11 significant bits, with a power-of-two scale per level, see
            ``store_layout.encode_values``) or "float32"
        compression : "pcodec" (smallest) or "blosc" (Zarr v3 core codecs only)
        row_block : camera image rows per row block (the unit of parallel work and of
            the ``block_ptr`` / ``tiles`` indexes)
        chunk_entries : entries per chunk of the flat index and value arrays
        meta : field-level plain data (rig, scene, ...), written once, never updated
        overwrite : replace an existing directory at ``path``
        durable : fsync every position before its commit marker
        """
        import zarr

        path = Path(path)
        projector_shape = check_shape2(projector_shape, "projector_shape")
        if int(channels) < 1:
            raise ShapeError(f"channels={channels} must be >= 1")
        check_value_dtype(value_dtype)
        if compression not in COMPRESSIONS:
            from .errors import ConfigError

            raise ConfigError(f"compression {compression!r} is not one of {COMPRESSIONS}")
        if int(row_block) < 1 or int(chunk_entries) < 1:
            raise ShapeError(f"row_block={row_block} and chunk_entries={chunk_entries} must be >= 1")
        if path.exists() and not overwrite and (not path.is_dir() or any(path.iterdir())):
            raise StoreError(f"{str(path)!r} already exists; open it, or pass overwrite=True to replace it")
        attrs = {
            "format": FORMAT,
            "schema_version": SCHEMA_VERSION,
            "projector_shape": list(projector_shape),
            "channels": int(channels),
            "value_dtype": str(value_dtype),
            "compression": compression,
            "row_block": int(row_block),
            "chunk_entries": int(chunk_entries),
            "created_utc": _utc_now(),
            "meta": to_plain(meta or {}, where="meta"),
        }
        # built beside its place and renamed into it: a writer killed meanwhile leaves no
        # half-made field at ``path`` (only a hidden sibling, removed by the next create)
        path.parent.mkdir(parents=True, exist_ok=True)
        for stale in path.parent.glob(f".{path.name}.creating-*"):
            if time.time() - stale.stat().st_mtime > _STALE_CREATE_S:  # not another writer's, in progress
                remove_tree(stale)
        tmp = path.parent / f".{path.name}.creating-{new_write_id()}"
        tmp.mkdir()
        try:
            store = zarr.storage.LocalStore(str(tmp))
            zarr.open_group(store=store, mode="w", zarr_format=3, attributes={ATTRS_KEY: attrs})
            zarr.open_group(store=store, path="positions", mode="w", zarr_format=3)
            read_root_attrs(tmp)  # what was written reads back as a field
            if durable:
                fsync_tree(tmp)
            if path.is_dir():
                remove_tree(path)  # empty, or overwrite=True
            elif path.exists():
                path.unlink()
            os.rename(tmp, path)
        except BaseException:
            remove_tree(tmp)
            raise
        if durable:
            _fsync_dir(path.parent)
        return cls(path, attrs, writable=True, durable=durable)

    @classmethod
    def open(
        cls, path: str | os.PathLike, mode: str = "r", *, cleanup: bool = True, durable: bool = True
    ) -> "FieldStore":
        """Open an existing field. mode "r" (read-only) or "a" (read and write).

        With mode "a" and ``cleanup`` (default) the leftovers of interrupted writes are
        removed first (see :meth:`cleanup`). Raises StoreError for a missing or foreign
        store and SchemaError for a newer schema.
        """
        if mode not in ("r", "a"):
            raise StoreError(f"mode {mode!r} is not 'r' or 'a'")
        path = Path(path)
        attrs = read_root_attrs(path)
        s = cls(path, attrs, writable=(mode == "a"), durable=durable)
        if mode == "a" and cleanup:
            s.cleanup()
        return s

    @classmethod
    def open_or_create(cls, path: str | os.PathLike, **create_options) -> "FieldStore":
        """Open for writing if the field exists (its settings must match), else create it."""
        path = Path(path)
        if not (path / "zarr.json").exists():
            return cls.create(path, **create_options)
        s = cls.open(path, "a", durable=create_options.get("durable", True))
        for name in ("projector_shape", "channels", "value_dtype", "compression", "row_block", "chunk_entries"):
            if name in create_options:
                want = create_options[name]
                want = list(want) if name == "projector_shape" else want
                have = s._attrs[name]
                if (list(have) if name == "projector_shape" else have) != (
                    [int(v) for v in want] if name == "projector_shape" else want
                ):
                    raise StoreError(f"field {str(path)!r} has {name}={have!r}, the run asks for {want!r}")
        return s

    # ------------------------------------------------------------------ properties
    @property
    def path(self) -> Path:
        return self._path

    @property
    def writable(self) -> bool:
        return self._writable

    @property
    def projector_shape(self) -> tuple[int, int]:
        return tuple(int(v) for v in self._attrs["projector_shape"])  # type: ignore[return-value]

    @property
    def n_projector(self) -> int:
        hp, wp = self.projector_shape
        return hp * wp

    @property
    def channels(self) -> int:
        return int(self._attrs["channels"])

    @property
    def value_dtype(self) -> np.dtype:
        return np.dtype(self._attrs["value_dtype"])

    @property
    def compression(self) -> str:
        return str(self._attrs["compression"])

    @property
    def row_block(self) -> int:
        return int(self._attrs["row_block"])

    @property
    def chunk_entries(self) -> int:
        return int(self._attrs["chunk_entries"])

    @property
    def meta(self) -> dict:
        return dict(self._attrs.get("meta", {}))

    @property
    def attrs(self) -> dict:
        """The field-level attributes (format, schema_version, settings, meta)."""
        return dict(self._attrs)

    def __repr__(self) -> str:
        return (
            f"FieldStore({str(self._path)!r}, projector={self.projector_shape}, C={self.channels}, "
            f"{self.value_dtype}, positions={len(self.positions())})"
        )

    # ------------------------------------------------------------------ listing
    def _positions_dir(self) -> Path:
        return self._path / "positions"

    def _position_dir(self, position: int) -> Path:
        return self._positions_dir() / position_name(position)

    def _position_dirs(self) -> dict[int, Path]:
        d = self._positions_dir()
        out = {}
        if d.is_dir():
            for entry in os.scandir(d):
                p = parse_position_name(entry.name)
                if p is not None and entry.is_dir():
                    out[p] = Path(entry.path)
        return out

    def positions(self) -> list[int]:
        """Committed positions, sorted."""
        return sorted(p for p, d in self._position_dirs().items() if (d / MARKER_NAME).is_file())

    def incomplete_positions(self) -> list[int]:
        """Positions with data but no commit marker (interrupted or in progress)."""
        return sorted(p for p, d in self._position_dirs().items() if not (d / MARKER_NAME).is_file())

    def is_committed(self, position: int) -> bool:
        return (self._position_dir(int(position)) / MARKER_NAME).is_file()

    def marker(self, position: int) -> dict:
        """The commit marker of a committed position (StoreError otherwise)."""
        position = parse_key(position).position
        m = read_marker(self._position_dir(position))
        if m is None:
            if self._position_dir(position).exists():
                raise StoreError(
                    f"position {position} of {str(self._path)!r} is not committed (an interrupted or "
                    "running write); `reflectance6d verify` lists such positions"
                )
            raise StoreError(f"position {position} is not in field {str(self._path)!r}; it has {self.positions()}")
        return m

    def views(self, position: int) -> list[int]:
        """The view indices of a committed position."""
        return [int(v["view"]) for v in self.marker(position)["views"]]

    def keys(self, positions: Iterable[int] | None = None) -> list[ViewKey]:
        """Every committed view, sorted by (position, view)."""
        pos = self.positions() if positions is None else [int(p) for p in positions]
        return [ViewKey(p, v) for p in pos for v in self.views(p)]

    def position_info(self, position: int) -> dict:
        """Plain data of a committed position: calibration, capture, views, written_utc."""
        import zarr

        m = self.marker(position)
        g = zarr.open_group(store=self._zstore, path=f"positions/{position_name(position)}", mode="r", use_consolidated=False)
        info = dict(g.attrs.get(ATTRS_KEY, {}))
        info["write_id"] = m["write_id"]
        info["bytes"] = m.get("bytes")
        return info

    def calibration(self, position: int) -> dict:
        return self.position_info(position).get("calibration", {})

    def capture_meta(self, position: int) -> dict:
        return self.position_info(position).get("capture", {})

    def nbytes(self, position: int | None = None) -> int:
        """Bytes on disk of one position or of the whole field."""
        root = self._path if position is None else self._position_dir(int(position))
        return sum(e.stat().st_size for e in _walk_files(root))

    # ------------------------------------------------------------------ writing
    def write_position(
        self,
        position: int,
        transports: Transport | Sequence[Transport],
        *,
        calibration: dict | None = None,
        capture: dict | None = None,
        replace: bool = False,
    ) -> dict:
        """Write every view of one position and commit it; returns the commit marker.

        transports : one Transport per view (view k = transports[k]), or a single one
        calibration : see :func:`reflectance6d.store_layout.normalise_calibration`
        capture : capture metadata (method, settings, frames, acquire_s, compute_s, ...)
        replace : allow replacing an already committed position

        All input is validated before anything is written. An uncommitted leftover of
        the position (an interrupted write) is always replaced.
        """
        import zarr

        if not self._writable:
            raise StoreError(f"field {str(self._path)!r} is open read-only; open it with mode='a'")
        position = parse_key(position).position
        views = [transports] if isinstance(transports, Transport) else list(transports)
        if not views:
            raise ShapeError(f"position {position}: no transports given")
        prepared = [self._prepare_view(position, k, t) for k, t in enumerate(views)]
        cal = normalise_calibration(calibration, [t.camera_shape for t in views])
        cap = to_plain(capture or {}, where="capture")
        t0 = time.perf_counter()
        with position_lock(self._path, position):
            pdir = self._position_dir(position)
            if (pdir / MARKER_NAME).is_file() and not replace:
                raise StoreError(
                    f"position {position} of {str(self._path)!r} is already committed; pass replace=True to rewrite it"
                )
            self._remove_position(pdir)
            write_id = new_write_id()
            pgroup = zarr.open_group(
                store=self._zstore, path=f"positions/{position_name(position)}", mode="w", zarr_format=3,
                attributes={ATTRS_KEY: {
                    "position": position, "n_views": len(views), "calibration": cal, "capture": cap,
                    "written_utc": _utc_now(), "write_id": write_id,
                }},
            )
            view_records = []
            for k, prep in enumerate(prepared):
                view_records.append(self._write_view(pgroup, k, prep, write_id))
            if self._durable:
                fsync_tree(pdir)
            marker = {
                "format": MARKER_FORMAT,
                "schema_version": SCHEMA_VERSION,
                "position": position,
                "write_id": write_id,
                "written_utc": _utc_now(),
                "write_s": time.perf_counter() - t0,
                "bytes": sum(e.stat().st_size for e in _walk_files(pdir)),
                "views": view_records,
            }
            write_json_atomic(pdir / MARKER_NAME, marker, durable=self._durable)
        return marker

    def _remove_position(self, pdir: Path) -> None:
        marker = pdir / MARKER_NAME
        if marker.exists():
            marker.unlink()  # uncommitted first, so a crash below leaves an uncommitted leftover
            if self._durable:
                from .store_commit import _fsync_dir

                _fsync_dir(pdir)
        remove_tree(pdir)
        self._info_cache = {k: v for k, v in self._info_cache.items() if k.position != parse_position_name(pdir.name)}

    def _prepare_view(self, position: int, view: int, t: Transport) -> list[dict]:
        """Validate one view and cast its arrays to the stored dtypes (nothing written)."""
        where = f"position {position} view {view}"
        if not isinstance(t, Transport):
            raise ShapeError(f"{where}: expected a Transport, got {type(t).__name__}")
        if t.projector_shape != self.projector_shape:
            raise ShapeError(f"{where}: projector_shape {t.projector_shape}, the field has {self.projector_shape}")
        if t.channels != self.channels:
            raise ShapeError(f"{where}: {t.channels} channels, the field has {self.channels}")
        hc, wc = t.camera_shape
        rows_per_block = self.row_block * wc
        n_rb = math.ceil(hc / self.row_block)
        out = []
        for li, lv in enumerate(t.levels):
            m = lv.matrix
            w = f"{where} level {li}"
            indptr = np.asarray(m.indptr, np.int64)
            if indptr[0] != 0 or np.any(np.diff(indptr) < 0):
                raise ShapeError(f"{w}: indptr does not start at 0 or decreases")
            if m.nnz and (int(m.indices.min()) < 0 or int(m.indices.max()) >= lv.grid.n_blocks):
                raise ShapeError(
                    f"{w}: column index range {int(m.indices.min())}..{int(m.indices.max())} outside "
                    f"[0, {lv.grid.n_blocks}) blocks"
                )
            if not np.all(np.isfinite(m.data)):
                raise ShapeError(f"{w}: {int(np.sum(~np.isfinite(m.data)))} NaN or infinite values")
            data, exponent = encode_values(m.data, self.value_dtype)
            indices = np.ascontiguousarray(m.indices, dtype=np.uint32)
            block_ptr = indptr[np.minimum(np.arange(n_rb + 1) * rows_per_block, hc * wc)]
            tile, tiles = _tile_occupancy(lv.grid, block_ptr, indices)
            out.append({
                "grid": lv.grid, "indptr": indptr, "indices": indices, "data": data,
                "block_ptr": block_ptr, "tile": tile, "tiles": tiles, "camera_shape": (hc, wc), "exponent": exponent,
                "transport_meta": to_plain(t.meta, where=f"{where} transport meta"),
            })
        return out

    def _write_view(self, pgroup, view: int, levels: list[dict], write_id: str) -> dict:
        hc, wc = levels[0]["camera_shape"]
        vgroup = pgroup.create_group(view_name(view), attributes={ATTRS_KEY: {
            "view": view, "camera_shape": [hc, wc], "n_levels": len(levels),
            "transport_meta": levels[0]["transport_meta"], "write_id": write_id,
        }})
        rows_per_block = self.row_block * wc
        records = []
        for li, lv in enumerate(levels):
            g: BlockGrid = lv["grid"]
            lgroup = vgroup.create_group(level_name(li), attributes={ATTRS_KEY: {
                "y_edges": g.y_edges.tolist(), "x_edges": g.x_edges.tolist(),
                "nnz": int(lv["indices"].shape[0]), "block_ptr": lv["block_ptr"].tolist(),
                "tile": list(lv["tile"]), "value_exponent": int(lv["exponent"]),
            }})
            nnz = int(lv["indices"].shape[0])
            ce = max(1, min(self.chunk_entries, nnz))
            itemsize = self.value_dtype.itemsize
            lgroup.create_array("indptr", data=lv["indptr"], chunks=(max(1, min(rows_per_block, hc * wc + 1)),),
                                fill_value=0, **array_codecs("indptr", self.compression))
            lgroup.create_array("indices", data=lv["indices"], chunks=(ce,), fill_value=0,
                                **array_codecs("indices", self.compression))
            lgroup.create_array("data", data=lv["data"], chunks=(ce, self.channels), fill_value=0,
                                **array_codecs("data", self.compression, itemsize))
            lgroup.create_array("tiles", data=lv["tiles"], chunks=lv["tiles"].shape, fill_value=0,
                                **array_codecs("tiles", self.compression))
            records.append({
                "nnz": nnz,
                "digests": {name: digest(lv[name]) for name in ("indptr", "indices", "data", "tiles")},
            })
        return {"view": view, "camera_shape": [hc, wc], "levels": records}

    # ------------------------------------------------------------------ reading
    def _array(self, key: ViewKey, level: int, name: str):
        import zarr

        return zarr.open_array(
            store=self._zstore,
            path=f"positions/{position_name(key.position)}/{view_name(key.view)}/{level_name(level)}/{name}",
            mode="r",
        )

    def view_info(self, key) -> ViewInfo:
        """Shapes, grids and entry counts of a committed view (reads only attributes)."""
        import zarr

        key = parse_key(key)
        m = self.marker(key.position)
        cached = self._info_cache.get(key)
        if cached is not None and cached.write_id == m["write_id"]:
            return cached
        if key.view not in [int(v["view"]) for v in m["views"]]:
            raise StoreError(f"position {key.position} has views {[v['view'] for v in m['views']]}, not {key.view}")
        base = f"positions/{position_name(key.position)}/{view_name(key.view)}"
        va = zarr.open_group(store=self._zstore, path=base, mode="r", use_consolidated=False).attrs[ATTRS_KEY]
        levels = []
        for li in range(int(va["n_levels"])):
            la = zarr.open_group(store=self._zstore, path=f"{base}/{level_name(li)}", mode="r",
                                 use_consolidated=False).attrs[ATTRS_KEY]
            levels.append(LevelInfo(
                grid=BlockGrid(np.asarray(la["y_edges"], np.int64), np.asarray(la["x_edges"], np.int64)),
                nnz=int(la["nnz"]),
                block_ptr=np.asarray(la["block_ptr"], np.int64),
                tile=tuple(int(v) for v in la["tile"]),  # type: ignore[arg-type]
                value_exponent=int(la.get("value_exponent", 0)),
            ))
        info = ViewInfo(key, tuple(int(v) for v in va["camera_shape"]), tuple(levels),  # type: ignore[arg-type]
                        dict(va.get("transport_meta", {})), m["write_id"])
        self._info_cache[key] = info
        return info

    def _check_unchanged(self, info: ViewInfo) -> None:
        m = read_marker(self._position_dir(info.key.position))
        if m is None or m["write_id"] != info.write_id:
            self._info_cache.pop(info.key, None)
            raise StoreError(
                f"position {info.key.position} of {str(self._path)!r} was rewritten or removed while it was being read; read again"
            )

    def read_csr_raw(self, key, level: int, pixel_rows: tuple[int, int] | None = None):
        """Stored CSR arrays of camera pixels ``pixel_rows = (r0, r1)`` (T rows) of one level.

        Returns ``(indptr, indices, data)``: indptr (r1 - r0 + 1,) int64 starting at 0,
        indices (n,) uint32, data (n, C) as stored (float16 or float32) — **scaled**:
        transport values are ``data · view_info(key).levels[level].value_scale``. For
        the relight kernels; most callers want :meth:`read_rows` or :meth:`read_level`.
        """
        key = parse_key(key)
        info = self.view_info(key)
        if not 0 <= level < len(info.levels):
            raise StoreError(f"view {key} has levels 0..{len(info.levels) - 1}, not {level}")
        n = info.n_camera
        r0, r1 = (0, n) if pixel_rows is None else (int(pixel_rows[0]), int(pixel_rows[1]))
        if not 0 <= r0 <= r1 <= n:
            raise ShapeError(f"camera pixel rows {(r0, r1)} outside [0, {n}] of view {key}")
        indptr = np.asarray(self._array(key, level, "indptr")[r0 : r1 + 1], np.int64)
        lo, hi = int(indptr[0]), int(indptr[-1])
        if hi > lo:
            indices = np.asarray(self._array(key, level, "indices")[lo:hi])
            data = np.asarray(self._array(key, level, "data")[lo:hi])
        else:
            indices = np.zeros(0, np.uint32)
            data = np.zeros((0, self.channels), self.value_dtype)
        self._check_unchanged(info)
        return indptr - lo, indices, data

    def read_rows(self, key, level: int, image_rows: tuple[int, int], *, dtype=np.float32) -> SparseTransport:
        """Camera image rows ``[y0, y1)`` of one level as a (rows·Wc, n_blocks) matrix."""
        key = parse_key(key)
        info = self.view_info(key)
        hc, wc = info.camera_shape
        y0, y1 = (int(v) for v in image_rows)
        if not 0 <= y0 <= y1 <= hc:
            raise ShapeError(f"image rows {(y0, y1)} outside [0, {hc}] of view {key}")
        indptr, indices, data = self.read_csr_raw(key, level, (y0 * wc, y1 * wc))
        lv = info.levels[level]
        return SparseTransport(((y1 - y0) * wc, lv.grid.n_blocks), indptr,
                               indices.astype(np.int32), decode_values(data, lv.value_exponent, dtype))

    def read_level(self, key, level: int, *, dtype=np.float32) -> TransportLevel:
        """One whole level of one view."""
        key = parse_key(key)
        info = self.view_info(key)
        indptr, indices, data = self.read_csr_raw(key, level)
        lv = info.levels[level]
        if indices.shape[0] != lv.nnz:
            raise StoreError(f"view {key} level {level}: read {indices.shape[0]} entries, attributes say {lv.nnz}")
        m = SparseTransport((info.n_camera, lv.grid.n_blocks), indptr, indices.astype(np.int32),
                            decode_values(data, lv.value_exponent, dtype))
        return TransportLevel(lv.grid, m)

    def read_view(self, key, *, dtype=np.float32) -> Transport:
        """One view's Transport (all levels). Values are decoded to ``dtype`` (exact for
        float16 → float32: ``float16(v / 2**e) · 2**e``, see ``encode_values``)."""
        key = parse_key(key)
        info = self.view_info(key)
        levels = tuple(self.read_level(key, li, dtype=dtype) for li in range(len(info.levels)))
        return Transport(info.camera_shape, self.projector_shape, levels, dict(info.transport_meta))

    def read_position(self, position: int, *, dtype=np.float32) -> list[Transport]:
        """Every view of a committed position, in view order."""
        position = parse_key(position).position
        return [self.read_view(ViewKey(position, v), dtype=dtype) for v in self.views(position)]

    # ------------------------------------------------------------------ 6D slices
    def reflectance_function(self, pixel: tuple[int, int], *, keys: Iterable | None = None) -> PixelReflectance:
        """Camera pixel ``(x, y)``'s reflectance function in every (selected) view.

        Reads one row of every level of every view (one chunk of each array).
        """
        x, y = (int(v) for v in pixel)
        ks = tuple(self.keys() if keys is None else [parse_key(k) for k in keys])
        hp, wp = self.projector_shape
        rows, cols, vals = [], [], []
        for r, key in enumerate(ks):
            info = self.view_info(key)
            hc, wc = info.camera_shape
            if not (0 <= x < wc and 0 <= y < hc):
                raise ShapeError(f"camera pixel (x, y)={(x, y)} outside view {key}'s camera of (H, W)={info.camera_shape}")
            i = y * wc + x
            for li, lv in enumerate(info.levels):
                _ip, idx, dat = self.read_csr_raw(key, li, (i, i + 1))
                c, v = _expand_row(lv.grid, idx.astype(np.int64), decode_values(dat, lv.value_exponent, np.float64), wp)
                rows.append(np.full(c.shape[0], r, np.int64))
                cols.append(c)
                vals.append(v)
        if rows:
            m = SparseTransport.from_coo(np.concatenate(rows), np.concatenate(cols), np.concatenate(vals),
                                         (len(ks), hp * wp), dtype=np.float64, drop_zeros=False)
        else:
            m = SparseTransport.empty((0, hp * wp), self.channels, np.float64)
        return PixelReflectance(ks, (x, y), (hp, wp), m)

    def projector_pixel_image(self, key, pixel: tuple[int, int]) -> np.ndarray:
        """(Hc, Wc, C) float64: the view's image of projector pixel ``(x, y)`` lit alone.

        Column ``j = y·Wp + x`` of the full-resolution transport (a coarse entry counts
        ``1/area`` of its block). Reads only the row blocks whose column-tile index
        (``tiles``) says they touch that pixel's block.
        """
        key = parse_key(key)
        x, y = (int(v) for v in pixel)
        hp, wp = self.projector_shape
        if not (0 <= x < wp and 0 <= y < hp):
            raise ShapeError(f"projector pixel (x, y)={(x, y)} outside the projector (H, W)={(hp, wp)}")
        info = self.view_info(key)
        hc, wc = info.camera_shape
        out = np.zeros((info.n_camera, self.channels))
        rows_per_block = self.row_block * wc
        for li, lv in enumerate(info.levels):
            g = lv.grid
            by = int(np.searchsorted(g.y_edges, y, side="right") - 1)
            bx = int(np.searchsorted(g.x_edges, x, side="right") - 1)
            b = by * g.grid_shape[1] + bx
            area = float((g.y_edges[by + 1] - g.y_edges[by]) * (g.x_edges[bx + 1] - g.x_edges[bx]))
            tiles = np.asarray(self._array(key, li, "tiles")[:, lv.tile_of_block(b)]).astype(bool)
            for rb0, rb1 in _runs(np.flatnonzero(tiles)):
                r0 = rb0 * rows_per_block
                r1 = min(rb1 * rows_per_block, info.n_camera)
                ip, idx, dat = self.read_csr_raw(key, li, (r0, r1))
                hit = np.flatnonzero(idx == b)
                if hit.size:
                    rr = np.searchsorted(ip, hit, side="right") - 1 + r0
                    out[rr] += decode_values(dat[hit], lv.value_exponent, np.float64) / area
        return out.reshape(hc, wc, self.channels)

    # ------------------------------------------------------------------ maintenance
    def cleanup(self) -> list[str]:
        """Remove leftovers of interrupted writes; returns what was removed.

        Uncommitted positions whose write lock no live process holds, LocalStore's
        ``*.partial`` temporary files and stale marker temporaries. Positions another
        process is writing right now are left alone.
        """
        if not self._writable:
            raise StoreError(f"field {str(self._path)!r} is open read-only; cleanup needs mode='a'")
        removed: list[str] = []
        for p, d in sorted(self._position_dirs().items()):
            if (d / MARKER_NAME).is_file():
                continue
            fd = try_position_lock(self._path, p)
            if fd is None:
                continue
            try:
                if not (d / MARKER_NAME).is_file():
                    remove_tree(d)
                    removed.append(str(d.relative_to(self._path)))
            finally:
                from .store_commit import _unlock

                _unlock(fd)
        for f in _stray_files(self._path):
            rel = f.relative_to(self._path)
            parts = rel.parts
            pos = parse_position_name(parts[1]) if len(parts) > 2 and parts[0] == "positions" else None
            fd = try_position_lock(self._path, pos) if pos is not None else None
            if pos is not None and fd is None:
                continue
            try:
                f.unlink(missing_ok=True)
                removed.append(str(rel))
            finally:
                if fd is not None:
                    from .store_commit import _unlock

                    _unlock(fd)
        return removed

    def verify(self, *, positions: Iterable[int] | None = None, progress: bool = False):
        """Check every committed position's digests and list incomplete positions.

        Returns a :class:`reflectance6d.store_verify.VerifyReport`.
        """
        from .store_verify import verify_store

        return verify_store(self, positions=positions, progress=progress)


# ---------------------------------------------------------------------- helpers


def read_root_attrs(path: Path) -> dict:
    """The field attributes at ``path``; StoreError / SchemaError for anything else."""
    import json

    path = Path(path)
    if not path.exists():
        raise StoreError(f"field store {str(path)!r} does not exist")
    meta = path / "zarr.json"
    if not path.is_dir() or not meta.is_file():
        raise StoreError(f"{str(path)!r} is not a Zarr v3 store (no zarr.json); not a reflectance6d field")
    try:
        node = json.loads(meta.read_bytes())
    except json.JSONDecodeError as exc:
        raise StoreError(f"{str(meta)!r} is not valid JSON: {exc}") from exc
    if node.get("node_type") != "group":
        raise StoreError(f"{str(path)!r} is a Zarr {node.get('node_type')!r}, not a reflectance6d field group")
    attrs = (node.get("attributes") or {}).get(ATTRS_KEY)
    if not isinstance(attrs, dict) or attrs.get("format") != FORMAT:
        raise StoreError(
            f"{str(path)!r} is a Zarr group but not a reflectance6d field "
            f"(attributes {sorted((node.get('attributes') or {}))}; expected '{ATTRS_KEY}' with format {FORMAT!r})"
        )
    version = attrs.get("schema_version")
    if not isinstance(version, int) or version < 1:
        raise StoreError(f"{str(path)!r} has schema_version {version!r}; expected an integer >= 1")
    if version > SCHEMA_VERSION:
        raise SchemaError(
            f"field {str(path)!r} has schema_version {version}; this reflectance6d reads up to "
            f"{SCHEMA_VERSION}: upgrade reflectance6d to read it"
        )
    check_value_dtype(attrs.get("value_dtype"))
    return attrs


def _utc_now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _walk_files(root: Path):
    stack = [str(root)]
    while stack:
        d = stack.pop()
        try:
            it = os.scandir(d)
        except FileNotFoundError:
            continue
        with it:
            for e in it:
                if e.is_dir(follow_symlinks=False):
                    stack.append(e.path)
                elif e.is_file(follow_symlinks=False):
                    yield e


def _stray_files(root: Path) -> list[Path]:
    out = []
    for e in _walk_files(root):
        if e.name.endswith(".partial") or (e.name.startswith(f".{MARKER_NAME}.") and e.name.endswith(".tmp")):
            out.append(Path(e.path))
    return sorted(out)


def _tile_occupancy(grid: BlockGrid, block_ptr: np.ndarray, indices: np.ndarray):
    """(ty, tx, nty, ntx) and an (n_row_blocks, nty·ntx) uint8 table: 1 where a row
    block has an entry in a column tile. block_ptr : (n_row_blocks + 1,) entry offsets."""
    gy, gx = grid.grid_shape
    ty = max(1, math.ceil(gy / _TILES_PER_AXIS))
    tx = max(1, math.ceil(gx / _TILES_PER_AXIS))
    nty, ntx = math.ceil(gy / ty), math.ceil(gx / tx)
    n_rb = block_ptr.shape[0] - 1
    table = np.zeros((max(n_rb, 1), nty * ntx), np.uint8)
    if indices.size:
        rb = np.repeat(np.arange(n_rb, dtype=np.int64), np.diff(block_ptr))
        by, bx = np.divmod(indices.astype(np.int64), gx)
        tile = (by // ty) * ntx + bx // tx
        table.reshape(-1)[np.unique(rb * (nty * ntx) + tile)] = 1
    return (ty, tx, nty, ntx), table


def _runs(sorted_ints: np.ndarray) -> list[tuple[int, int]]:
    """Consecutive runs of sorted integers as half-open (start, stop) pairs."""
    if sorted_ints.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(sorted_ints) != 1)
    starts = np.concatenate([[sorted_ints[0]], sorted_ints[breaks + 1]])
    stops = np.concatenate([sorted_ints[breaks] + 1, [sorted_ints[-1] + 1]])
    return list(zip(starts.tolist(), stops.tolist()))


def _expand_row(grid: BlockGrid, blocks: np.ndarray, values: np.ndarray, wp: int):
    """Full-resolution columns and values of one row's block entries (value / area each)."""
    if grid.is_pixels:
        return blocks, values
    gx = grid.grid_shape[1]
    cols, vals = [], []
    for b, v in zip(blocks.tolist(), values):
        by, bx = divmod(b, gx)
        ys = np.arange(grid.y_edges[by], grid.y_edges[by + 1])
        xs = np.arange(grid.x_edges[bx], grid.x_edges[bx + 1])
        c = (ys[:, None] * wp + xs[None, :]).ravel()
        cols.append(c)
        vals.append(np.repeat((v / c.size)[None, :], c.size, axis=0))
    if not cols:
        return np.zeros(0, np.int64), np.zeros((0, values.shape[1]))
    return np.concatenate(cols), np.concatenate(vals)
