"""Vectorised block-hierarchy helpers for the adaptive planner.

:class:`reflectance6d.transport.BlockGrid` describes one level; these functions answer
the questions the planner asks about millions of blocks at once without Python loops:
the children of many parents in the next grid, which blocks are single pixels, and the
projector pixel of a single-pixel block.
"""

from __future__ import annotations

import numpy as np

from reflectance6d.transport import BlockGrid

__all__ = ["expand_children", "child_maps", "parent_of_blocks", "single_pixel_blocks", "pixel_of_single_block"]


def expand_children(parents: np.ndarray, coarse: BlockGrid, fine: BlockGrid) -> tuple[np.ndarray, np.ndarray]:
    """Children of each parent block.

    parents : (n,) block indices in ``coarse``
    fine : the grid that refines ``coarse`` (every fine edge set contains the coarse one)
    returns (which, child): for every child, the position in ``parents`` it came from
    (int64, ascending) and its block index in ``fine``. A parent has 1, 2 or 4 children.
    """
    parents = np.asarray(parents, np.int64)
    gx = coarse.grid_shape[1]
    fgx = fine.grid_shape[1]
    by, bx = parents // gx, parents % gx
    y0 = np.searchsorted(fine.y_edges, coarse.y_edges[:-1])
    y1 = np.searchsorted(fine.y_edges, coarse.y_edges[1:])
    x0 = np.searchsorted(fine.x_edges, coarse.x_edges[:-1])
    x1 = np.searchsorted(fine.x_edges, coarse.x_edges[1:])
    cy0, ny = y0[by], (y1 - y0)[by]
    cx0, nx = x0[bx], (x1 - x0)[bx]
    whiches, childs = [], []
    for iy in (0, 1):
        for ix in (0, 1):
            ok = (iy < ny) & (ix < nx)
            w = np.flatnonzero(ok)
            whiches.append(w)
            childs.append((cy0[w] + iy) * fgx + cx0[w] + ix)
    which = np.concatenate(whiches)
    child = np.concatenate(childs)
    o = np.argsort(which, kind="stable")
    return which[o], child[o]


def child_maps(coarse: BlockGrid, fine: BlockGrid) -> tuple[int, int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What :func:`capture.adaptive_kernels.scatter_children` needs to find children:
    (coarse gx, fine gx, first child row of each coarse block row, its number of child
    rows, first child column of each coarse block column, its number of child columns)."""
    y0 = np.searchsorted(fine.y_edges, coarse.y_edges[:-1])
    y1 = np.searchsorted(fine.y_edges, coarse.y_edges[1:])
    x0 = np.searchsorted(fine.x_edges, coarse.x_edges[:-1])
    x1 = np.searchsorted(fine.x_edges, coarse.x_edges[1:])
    return int(coarse.grid_shape[1]), int(fine.grid_shape[1]), y0.astype(np.int64), (y1 - y0).astype(np.int64), \
        x0.astype(np.int64), (x1 - x0).astype(np.int64)


def parent_of_blocks(coarse: BlockGrid, fine: BlockGrid) -> np.ndarray:
    """(fine.n_blocks,) int32: the block of ``coarse`` that contains each block of ``fine``."""
    py = np.searchsorted(coarse.y_edges, fine.y_edges[:-1], side="right") - 1
    px = np.searchsorted(coarse.x_edges, fine.x_edges[:-1], side="right") - 1
    return (py[:, None] * coarse.grid_shape[1] + px[None, :]).astype(np.int32).ravel()


def single_pixel_blocks(grid: BlockGrid) -> np.ndarray:
    """(n_blocks,) bool: True where the block is one projector pixel."""
    return grid.block_areas() == 1


def pixel_of_single_block(blocks: np.ndarray, grid: BlockGrid) -> np.ndarray:
    """Row-major projector pixel index ``y * Wp + x`` of the top-left pixel of each block."""
    blocks = np.asarray(blocks, np.int64)
    gx = grid.grid_shape[1]
    wp = grid.projector_shape[1]
    return grid.y_edges[blocks // gx] * wp + grid.x_edges[blocks % gx]
