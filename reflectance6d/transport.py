"""The light-transport data model: multi-channel sparse matrices and hierarchical levels.

Conventions (see docs/conventions.md):

- Projector pixel ``j = y * Wp + x``, camera pixel ``i = y * Wc + x`` (row-major).
- A transport maps a projector image to a camera image, ``c = T p``. Rows are camera
  pixels, columns projector pixels (or projector *blocks* at a coarse level).
- Colour: ``C`` channels share one sparsity pattern; channel ``k`` of the projector
  lights channel ``k`` of the camera (a diagonal colour model). A single-channel
  pattern lights all channels alike.
- A hierarchical transport has several levels, each with a :class:`BlockGrid` of
  rectangular projector blocks. An entry ``T_l[i, B]`` is the camera response to
  block ``B`` lit uniformly at full intensity, so it equals the sum of the
  full-resolution entries ``T[i, j]`` over ``j in B``. Each entry's energy lives at
  exactly one level. A flat transport is the one-level case with the pixel grid.

All products accumulate in float64.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Sequence

import numpy as np
import scipy.sparse as sp

from .errors import ShapeError

__all__ = [
    "SparseTransport",
    "BlockGrid",
    "TransportLevel",
    "Transport",
    "block_hierarchy",
    "as_pattern",
]


# --------------------------------------------------------------------------- sparse


@dataclass(frozen=True, eq=False)
class SparseTransport:
    """A CSR matrix whose entries carry ``C`` channel values.

    Attributes
    ----------
    shape : (n_rows, n_cols)
        Rows are camera pixels, columns projector pixels or blocks.
    indptr : (n_rows + 1,) int64
    indices : (nnz,) int32, sorted and unique within each row.
    data : (nnz, C) float32 or float64
    """

    shape: tuple[int, int]
    indptr: np.ndarray
    indices: np.ndarray
    data: np.ndarray

    def __post_init__(self) -> None:
        n_rows, n_cols = (int(s) for s in self.shape)
        object.__setattr__(self, "shape", (n_rows, n_cols))
        if self.indptr.shape != (n_rows + 1,):
            raise ShapeError(f"indptr has shape {self.indptr.shape}, expected ({n_rows + 1},)")
        if self.data.ndim != 2 or self.data.shape[0] != self.indices.shape[0]:
            raise ShapeError(
                f"data has shape {self.data.shape}, expected (nnz={self.indices.shape[0]}, C)"
            )
        if int(self.indptr[-1]) != self.indices.shape[0]:
            raise ShapeError(f"indptr[-1]={int(self.indptr[-1])} != nnz={self.indices.shape[0]}")

    # -- construction --------------------------------------------------------------
    @classmethod
    def empty(cls, shape: tuple[int, int], channels: int = 1, dtype=np.float32) -> "SparseTransport":
        return cls(
            shape=shape,
            indptr=np.zeros(shape[0] + 1, np.int64),
            indices=np.zeros(0, np.int32),
            data=np.zeros((0, channels), dtype),
        )

    @classmethod
    def from_coo(
        cls,
        rows: np.ndarray,
        cols: np.ndarray,
        values: np.ndarray,
        shape: tuple[int, int],
        *,
        dtype=np.float32,
        drop_zeros: bool = True,
    ) -> "SparseTransport":
        """Build from triplets; duplicate (row, col) pairs are summed in float64.

        values : (n,) or (n, C)
        """
        rows = np.asarray(rows, np.int64).ravel()
        cols = np.asarray(cols, np.int64).ravel()
        values = np.asarray(values, np.float64)
        if values.ndim == 1:
            values = values[:, None]
        if not (rows.shape[0] == cols.shape[0] == values.shape[0]):
            raise ShapeError(
                f"rows {rows.shape}, cols {cols.shape} and values {values.shape} differ in length"
            )
        n_rows, n_cols = shape
        if rows.size and (rows.min() < 0 or rows.max() >= n_rows):
            raise ShapeError(f"row index out of range [0, {n_rows}): {rows.min()}..{rows.max()}")
        if cols.size and (cols.min() < 0 or cols.max() >= n_cols):
            raise ShapeError(f"column index out of range [0, {n_cols}): {cols.min()}..{cols.max()}")
        channels = values.shape[1]
        key = rows * n_cols + cols
        order = np.argsort(key, kind="stable")
        key = key[order]
        values = values[order]
        uniq, start = np.unique(key, return_index=True)
        summed = np.add.reduceat(values, start, axis=0) if uniq.size else np.zeros((0, channels))
        if drop_zeros and uniq.size:
            keep = np.any(summed != 0, axis=1)
            uniq, summed = uniq[keep], summed[keep]
        r = uniq // n_cols
        c = (uniq % n_cols).astype(np.int32)
        indptr = np.zeros(n_rows + 1, np.int64)
        np.cumsum(np.bincount(r, minlength=n_rows), out=indptr[1:])
        return cls(shape=(n_rows, n_cols), indptr=indptr, indices=c, data=summed.astype(dtype))

    @classmethod
    def from_scipy(cls, matrices: Sequence[sp.sparray | sp.spmatrix], *, dtype=np.float32) -> "SparseTransport":
        """Combine one scipy sparse matrix per channel into one shared pattern."""
        if len(matrices) == 0:
            raise ShapeError("from_scipy needs at least one matrix")
        shape = matrices[0].shape
        rows, cols, vals = [], [], []
        for k, m in enumerate(matrices):
            if m.shape != shape:
                raise ShapeError(f"channel {k} has shape {m.shape}, channel 0 has {shape}")
            coo = sp.coo_array(m)
            v = np.zeros((coo.nnz, len(matrices)))
            v[:, k] = coo.data
            rows.append(coo.row)
            cols.append(coo.col)
            vals.append(v)
        return cls.from_coo(np.concatenate(rows), np.concatenate(cols), np.concatenate(vals), shape, dtype=dtype)

    @classmethod
    def from_dense(cls, dense: np.ndarray, *, dtype=np.float32) -> "SparseTransport":
        """dense : (n_rows, n_cols) or (n_rows, n_cols, C)."""
        d = np.asarray(dense)
        if d.ndim == 2:
            d = d[:, :, None]
        r, c = np.nonzero(np.any(d != 0, axis=2))
        return cls.from_coo(r, c, d[r, c], d.shape[:2], dtype=dtype)

    # -- properties ----------------------------------------------------------------
    @property
    def nnz(self) -> int:
        return int(self.indices.shape[0])

    @property
    def channels(self) -> int:
        return int(self.data.shape[1])

    def row_of_entry(self) -> np.ndarray:
        """(nnz,) int64 row index of every stored entry."""
        return np.repeat(np.arange(self.shape[0], dtype=np.int64), np.diff(self.indptr))

    def channel(self, k: int) -> sp.csr_array:
        """Channel ``k`` as a scipy CSR array of shape ``self.shape``."""
        return sp.csr_array((self.data[:, k], self.indices, self.indptr), shape=self.shape)

    def to_dense(self) -> np.ndarray:
        """(n_rows, n_cols, C) float64; for small matrices only."""
        out = np.zeros(self.shape + (self.channels,))
        out[self.row_of_entry(), self.indices] = self.data
        return out

    def astype(self, dtype) -> "SparseTransport":
        return SparseTransport(self.shape, self.indptr, self.indices, self.data.astype(dtype))

    # -- products ------------------------------------------------------------------
    def matvec(self, x: np.ndarray) -> np.ndarray:
        """``T x`` per channel. x : (n_cols,) or (n_cols, C) → (n_rows, C) float64."""
        x = _as_columns(x, self.shape[1], self.channels, "x")
        out = np.empty((self.shape[0], self.channels))
        for k in range(self.channels):
            # float32 data times a float64 vector: scipy computes in float64 without
            # copying the matrix (6x faster than converting it first)
            out[:, k] = self.channel(k) @ x[:, k]
        return out

    def rmatvec(self, y: np.ndarray) -> np.ndarray:
        """``Tᵀ y`` per channel. y : (n_rows,) or (n_rows, C) → (n_cols, C) float64."""
        y = _as_columns(y, self.shape[0], self.channels, "y")
        out = np.empty((self.shape[1], self.channels))
        for k in range(self.channels):
            out[:, k] = self.channel(k).T @ y[:, k]
        return out

    def __add__(self, other: "SparseTransport") -> "SparseTransport":
        if self.shape != other.shape or self.channels != other.channels:
            raise ShapeError(f"cannot add transports {self.shape}x{self.channels} and {other.shape}x{other.channels}")
        return SparseTransport.from_coo(
            np.concatenate([self.row_of_entry(), other.row_of_entry()]),
            np.concatenate([self.indices, other.indices]),
            np.concatenate([self.data.astype(np.float64), other.data.astype(np.float64)]),
            self.shape,
            dtype=np.result_type(self.data.dtype, other.data.dtype),
        )

    def select_rows(self, rows: np.ndarray) -> "SparseTransport":
        """A transport with only the given rows (others empty), same shape."""
        mask = np.zeros(self.shape[0], bool)
        mask[np.asarray(rows)] = True
        keep = mask[self.row_of_entry()]
        return SparseTransport.from_coo(
            self.row_of_entry()[keep], self.indices[keep], self.data[keep], self.shape, dtype=self.data.dtype
        )


def _as_columns(x: np.ndarray, n: int, channels: int, name: str) -> np.ndarray:
    x = np.asarray(x, np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] != n or x.shape[1] not in (1, channels):
        raise ShapeError(f"{name} has shape {x.shape}, expected ({n},) or ({n}, 1|{channels})")
    if x.shape[1] == 1 and channels > 1:
        x = np.repeat(x, channels, axis=1)
    return x


# --------------------------------------------------------------------------- blocks


@dataclass(frozen=True, eq=False)
class BlockGrid:
    """A grid of rectangular projector blocks.

    Block ``(by, bx)`` covers projector rows ``y_edges[by]:y_edges[by+1]`` and columns
    ``x_edges[bx]:x_edges[bx+1]``; its index is ``by * gx + bx``.

    y_edges : (gy + 1,) int, strictly increasing from 0 to Hp
    x_edges : (gx + 1,) int, strictly increasing from 0 to Wp
    """

    y_edges: np.ndarray
    x_edges: np.ndarray

    def __post_init__(self) -> None:
        for name in ("y_edges", "x_edges"):
            e = np.asarray(getattr(self, name), np.int64)
            if e.ndim != 1 or e.size < 2 or e[0] != 0 or np.any(np.diff(e) <= 0):
                raise ShapeError(f"{name}={e!r} must increase strictly from 0")
            object.__setattr__(self, name, e)

    @classmethod
    def whole(cls, projector_shape: tuple[int, int]) -> "BlockGrid":
        """One block covering the whole projector (the floodlit level)."""
        hp, wp = projector_shape
        return cls(np.array([0, hp]), np.array([0, wp]))

    @classmethod
    def pixels(cls, projector_shape: tuple[int, int]) -> "BlockGrid":
        """The full-resolution grid: one block per projector pixel."""
        hp, wp = projector_shape
        return cls(np.arange(hp + 1), np.arange(wp + 1))

    @classmethod
    def uniform(cls, projector_shape: tuple[int, int], block: int) -> "BlockGrid":
        """Square blocks of side ``block`` (the last row/column may be smaller)."""
        hp, wp = projector_shape
        return cls(_edges(hp, block), _edges(wp, block))

    @property
    def projector_shape(self) -> tuple[int, int]:
        return int(self.y_edges[-1]), int(self.x_edges[-1])

    @property
    def grid_shape(self) -> tuple[int, int]:
        return self.y_edges.size - 1, self.x_edges.size - 1

    @property
    def n_blocks(self) -> int:
        gy, gx = self.grid_shape
        return gy * gx

    @property
    def is_pixels(self) -> bool:
        return self.grid_shape == self.projector_shape

    def block_areas(self) -> np.ndarray:
        """(n_blocks,) int64 number of projector pixels in each block."""
        return np.outer(np.diff(self.y_edges), np.diff(self.x_edges)).ravel()

    def block_of_pixel(self) -> np.ndarray:
        """(Hp * Wp,) int64 block index of every projector pixel."""
        hp, wp = self.projector_shape
        by = np.searchsorted(self.y_edges, np.arange(hp), side="right") - 1
        bx = np.searchsorted(self.x_edges, np.arange(wp), side="right") - 1
        return (by[:, None] * self.grid_shape[1] + bx[None, :]).ravel()

    def block_mask(self, blocks: np.ndarray) -> np.ndarray:
        """(Hp, Wp) bool image, True on the pixels of the given blocks."""
        sel = np.zeros(self.n_blocks, bool)
        sel[np.asarray(blocks, np.int64)] = True
        return sel[self.block_of_pixel()].reshape(self.projector_shape)

    def refine(self) -> "BlockGrid":
        """Split every block into (up to) four children at the midpoints."""
        return BlockGrid(_split(self.y_edges), _split(self.x_edges))

    def children(self, block: int | np.ndarray, finer: "BlockGrid") -> list[np.ndarray]:
        """Indices in ``finer`` of the children of each given block of this grid."""
        blocks = np.atleast_1d(np.asarray(block, np.int64))
        gx = self.grid_shape[1]
        fgx = finer.grid_shape[1]
        out = []
        for b in blocks:
            by, bx = divmod(int(b), gx)
            ys = np.searchsorted(finer.y_edges, self.y_edges[by : by + 2])
            xs = np.searchsorted(finer.x_edges, self.x_edges[bx : bx + 2])
            cy = np.arange(ys[0], ys[1])
            cx = np.arange(xs[0], xs[1])
            out.append((cy[:, None] * fgx + cx[None, :]).ravel())
        return out

    def block_sums(self, image: np.ndarray) -> np.ndarray:
        """Sum of a projector image over every block. image (Hp, Wp[, C]) → (n_blocks, C)."""
        img = np.asarray(image, np.float64)
        if img.ndim == 2:
            img = img[:, :, None]
        if self.is_pixels:  # one pixel per block: the image itself (reduceat would take ~40 ms at 1024×768)
            return img.reshape(self.n_blocks, img.shape[2]).copy()
        s = np.add.reduceat(np.add.reduceat(img, self.y_edges[:-1], axis=0), self.x_edges[:-1], axis=1)
        return s.reshape(self.n_blocks, img.shape[2])

    def expand(self, per_block: np.ndarray, *, mode: Literal["box", "bicubic"] = "box") -> np.ndarray:
        """Per-pixel image from per-pixel-mean block values.

        per_block : (n_blocks, C) mean value per pixel of each block
        returns (Hp, Wp, C) float64. ``box`` repeats each block's value (exact
        energy); ``bicubic`` interpolates between block centres with a cubic spline.
        """
        v = np.asarray(per_block, np.float64)
        gy, gx = self.grid_shape
        v = v.reshape(gy, gx, -1)
        if mode == "box" or self.is_pixels:
            return np.repeat(np.repeat(v, np.diff(self.y_edges), axis=0), np.diff(self.x_edges), axis=1)
        if mode != "bicubic":
            raise ValueError(f"upsampling mode {mode!r} is not 'box' or 'bicubic'")
        from scipy.ndimage import map_coordinates

        hp, wp = self.projector_shape
        fy = _fractional_block_coordinate(self.y_edges, hp)
        fx = _fractional_block_coordinate(self.x_edges, wp)
        yy, xx = np.meshgrid(fy, fx, indexing="ij")
        out = np.empty((hp, wp, v.shape[2]))
        for k in range(v.shape[2]):
            out[:, :, k] = map_coordinates(v[:, :, k], [yy, xx], order=3, mode="nearest")
        return out


def _edges(n: int, block: int) -> np.ndarray:
    if block < 1:
        raise ShapeError(f"block size {block} must be >= 1")
    e = np.arange(0, n, block)
    return np.append(e, n)


def _split(edges: np.ndarray) -> np.ndarray:
    lo, hi = edges[:-1], edges[1:]
    mids = lo + (hi - lo + 1) // 2
    mids = mids[(hi - lo) > 1]
    return np.unique(np.concatenate([edges, mids]))


def _fractional_block_coordinate(edges: np.ndarray, n: int) -> np.ndarray:
    """Block-index coordinate (0 = centre of block 0) of every pixel centre."""
    centres = 0.5 * (edges[:-1] + edges[1:]) - 0.5  # pixel-centre coordinates of block centres
    return np.interp(np.arange(n), centres, np.arange(centres.size, dtype=np.float64))


def block_hierarchy(projector_shape: tuple[int, int]) -> list[BlockGrid]:
    """Grids from the whole projector (level 1) down to single pixels.

    Each grid splits every block of the previous one into up to four children at its
    midpoints, so any projector size works (not only powers of two).
    """
    grids = [BlockGrid.whole(projector_shape)]
    while not grids[-1].is_pixels:
        grids.append(grids[-1].refine())
    return grids


# --------------------------------------------------------------------------- levels


@dataclass(frozen=True, eq=False)
class TransportLevel:
    """One level of a hierarchical transport: a block grid and its sparse matrix.

    matrix.shape == (n_camera_pixels, grid.n_blocks).
    """

    grid: BlockGrid
    matrix: SparseTransport

    def __post_init__(self) -> None:
        if self.matrix.shape[1] != self.grid.n_blocks:
            raise ShapeError(
                f"level matrix has {self.matrix.shape[1]} columns, grid has {self.grid.n_blocks} blocks"
            )


@dataclass(frozen=True, eq=False)
class Transport:
    """The transport of one camera (or virtual view) at one position.

    camera_shape : (Hc, Wc); projector_shape : (Hp, Wp); levels ordered coarse → fine.
    """

    camera_shape: tuple[int, int]
    projector_shape: tuple[int, int]
    levels: tuple[TransportLevel, ...]
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "camera_shape", tuple(int(s) for s in self.camera_shape))
        object.__setattr__(self, "projector_shape", tuple(int(s) for s in self.projector_shape))
        object.__setattr__(self, "levels", tuple(self.levels))
        if not self.levels:
            raise ShapeError("a transport needs at least one level")
        n_cam = self.camera_shape[0] * self.camera_shape[1]
        channels = self.levels[0].matrix.channels
        for k, lv in enumerate(self.levels):
            if lv.matrix.shape[0] != n_cam:
                raise ShapeError(f"level {k} has {lv.matrix.shape[0]} rows, camera has {n_cam} pixels")
            if lv.grid.projector_shape != self.projector_shape:
                raise ShapeError(
                    f"level {k} grid covers {lv.grid.projector_shape}, projector is {self.projector_shape}"
                )
            if lv.matrix.channels != channels:
                raise ShapeError(f"level {k} has {lv.matrix.channels} channels, level 0 has {channels}")

    @classmethod
    def flat(cls, matrix: SparseTransport, camera_shape, projector_shape, meta=None) -> "Transport":
        return cls(camera_shape, projector_shape, (TransportLevel(BlockGrid.pixels(projector_shape), matrix),), meta or {})

    @property
    def channels(self) -> int:
        return self.levels[0].matrix.channels

    @property
    def nnz(self) -> int:
        return sum(lv.matrix.nnz for lv in self.levels)

    @property
    def n_camera(self) -> int:
        return self.camera_shape[0] * self.camera_shape[1]

    @property
    def n_projector(self) -> int:
        return self.projector_shape[0] * self.projector_shape[1]

    def primal(self, pattern: np.ndarray) -> np.ndarray:
        """Camera image ``c = T p``. pattern (Hp, Wp[, C]) → (Hc, Wc, C) float64.

        A coarse-level entry is the response to its block lit uniformly, so it is
        weighted by the pattern's mean over the block.
        """
        p = as_pattern(pattern, self.projector_shape)
        out = np.zeros((self.n_camera, self.channels))
        for lv in self.levels:
            means = lv.grid.block_sums(p) / lv.grid.block_areas()[:, None]
            out += lv.matrix.matvec(means)
        return out.reshape(self.camera_shape + (self.channels,))

    def dual(self, camera_light: np.ndarray, *, upsample: Literal["box", "bicubic"] = "bicubic") -> np.ndarray:
        """Dual image ``p'' = Σ_l f_l(T_lᵀ c'')``. camera_light (Hc, Wc[, C]) → (Hp, Wp, C) float64.

        Each level's block totals are divided by the block area and upsampled to
        projector resolution (``box`` is exact in energy; ``bicubic`` as in the seed).
        """
        c = as_pattern(camera_light, self.camera_shape, name="camera light")
        flat = c.reshape(self.n_camera, -1)
        out = np.zeros(self.projector_shape + (self.channels,))
        for lv in self.levels:
            totals = lv.matrix.rmatvec(flat)
            out += lv.grid.expand(totals / lv.grid.block_areas()[:, None], mode=upsample)
        return out

    def to_full(self, *, dtype=np.float32) -> SparseTransport:
        """The full-resolution matrix: each coarse entry spread evenly over its block's pixels."""
        rows, cols, vals = [], [], []
        for lv in self.levels:
            m = lv.matrix
            r = m.row_of_entry()
            if lv.grid.is_pixels:
                rows.append(r)
                cols.append(m.indices.astype(np.int64))
                vals.append(m.data.astype(np.float64))
                continue
            areas = lv.grid.block_areas()
            pix_of_block = np.argsort(lv.grid.block_of_pixel(), kind="stable")
            starts = np.concatenate([[0], np.cumsum(areas)])
            counts = areas[m.indices]
            rows.append(np.repeat(r, counts))
            offs = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
            cols.append(pix_of_block[np.repeat(starts[m.indices], counts) + offs])
            vals.append(np.repeat(m.data.astype(np.float64) / counts[:, None], counts, axis=0))
        return SparseTransport.from_coo(
            np.concatenate(rows), np.concatenate(cols), np.concatenate(vals),
            (self.n_camera, self.n_projector), dtype=dtype,
        )

    def energy(self) -> np.ndarray:
        """(C,) float64 total of all entries (the floodlit image's total)."""
        return np.sum([lv.matrix.data.astype(np.float64).sum(axis=0) for lv in self.levels], axis=0)


def as_pattern(pattern: np.ndarray, shape: tuple[int, int], *, name: str = "pattern",
               check_finite: bool = True) -> np.ndarray:
    """Validate an image of the given (H, W) and return it as (H, W, C) float64.

    Raises ShapeError for a wrong shape or (unless ``check_finite`` is False: for a
    caller whose own pass over the values checks them) for NaN/inf values.
    """
    p = np.asarray(pattern)
    if p.ndim == 2:
        p = p[:, :, None]
    if p.ndim != 3 or p.shape[:2] != tuple(shape):
        raise ShapeError(f"{name} has shape {np.shape(pattern)}, expected {tuple(shape)} or {tuple(shape)} + (C,)")
    if not np.issubdtype(p.dtype, np.number) or np.issubdtype(p.dtype, np.complexfloating):
        raise ShapeError(f"{name} has dtype {p.dtype}, expected a real number type")
    p = p.astype(np.float64, copy=False)
    if check_finite:
        check_finite_values(p, name)
    return p


def check_finite_values(values: np.ndarray, name: str) -> None:
    """Raise ShapeError, naming ``name``, when ``values`` holds NaN or inf."""
    # a finite sum implies finite entries (a NaN or inf makes the sum NaN or inf); only
    # when it is not (NaN/inf inside, or a sum that overflows) are the entries checked
    with np.errstate(over="ignore", invalid="ignore"):
        total = np.sum(values)
    if not np.isfinite(total) and not np.all(np.isfinite(values)):
        raise ShapeError(f"{name} contains {int(np.sum(~np.isfinite(values)))} NaN or infinite values")
