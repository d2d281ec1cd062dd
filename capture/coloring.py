"""Greedy colouring of a conflict graph given as a union of cliques.

In adaptive multiplexed illumination (the seed's Section 3.2) every camera pixel ``k``
has a candidate set ``B_k`` of projector blocks, and all pairs within ``B_k``
conflict. Enumerating those pairs costs ``Σ_k |B_k|²`` — far too much for a pixel lit
by many blocks — so the graph is kept as its cliques (an incidence list of
``(clique, block)``) and coloured directly on them:

- identical candidate sets are merged first (many neighbouring pixels share one);
- the colouring is the sequential greedy colouring in a fixed priority order (blocks
  with the most conflicts first), computed in parallel rounds (Jones–Plassmann): a
  block is coloured once it has the highest priority among the uncoloured members of
  every clique it belongs to, with the smallest colour no member of those cliques
  uses. Each round is a handful of vectorised passes over the incidences, and the
  result equals the sequential greedy colouring in that order, so it is deterministic.

Memory is linear in the number of incidences plus one bit per (clique, colour).
"""

from __future__ import annotations

import numpy as np

from reflectance6d.errors import ShapeError

__all__ = ["unique_cliques", "color_cliques", "lattice_color_cliques"]

_M1 = np.uint64(0x9E3779B97F4A7C15)
_M2 = np.uint64(0xBF58476D1CE4E5B9)
_M3 = np.uint64(0x94D049BB133111EB)


def _mix(x: np.ndarray, salt: int) -> np.ndarray:
    """splitmix64 finaliser of x + salt (uint64, wrapping)."""
    with np.errstate(over="ignore"):
        z = x.astype(np.uint64) + np.uint64(salt) * _M1
        z = (z ^ (z >> np.uint64(30))) * _M2
        z = (z ^ (z >> np.uint64(27))) * _M3
        return z ^ (z >> np.uint64(31))


def unique_cliques(owner: np.ndarray, member: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge identical member sets.

    owner : (n,) int, sorted ascending (e.g. camera row of each candidate pair)
    member : (n,) int, the block of each pair; unique within an owner
    returns (clique, block): incidences of the distinct sets with at least two members,
    cliques numbered 0.. in order of first appearance, sorted by clique.
    Sets are compared by size and two independent 64-bit hashes of their members.
    """
    owner = np.asarray(owner, np.int64)
    member = np.asarray(member, np.int64)
    if owner.shape != member.shape or owner.ndim != 1:
        raise ShapeError(f"owner {owner.shape} and member {member.shape} must be equal 1-D shapes")
    if owner.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    if np.any(np.diff(owner) < 0):
        raise ShapeError("owner must be sorted ascending")
    starts = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])
    sizes = np.diff(np.r_[starts, owner.size])
    h1 = np.add.reduceat(_mix(member, 1), starts)
    h2 = np.add.reduceat(_mix(member, 2), starts)
    keep = sizes >= 2
    if not keep.any():
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    starts, sizes, h1, h2 = starts[keep], sizes[keep], h1[keep], h2[keep]
    key = np.stack([sizes.astype(np.uint64), h1, h2], axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    first = np.sort(first)
    s, n = starts[first], sizes[first]
    clique = np.repeat(np.arange(first.size, dtype=np.int64), n)
    offs = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    block = member[np.repeat(s, n) + offs]
    return clique, block


def color_cliques(
    clique: np.ndarray, block: np.ndarray, n_blocks: int, *, order: str = "degree", fixed: np.ndarray | None = None
) -> tuple[np.ndarray, int]:
    """Colour blocks so that no two members of a clique share a colour.

    clique, block : (n,) incidences sorted by clique (as from :func:`unique_cliques`)
    n_blocks : blocks are 0 .. n_blocks - 1; blocks in no clique get colour 0
    order : greedy order: "degree" (most conflicts first, ties by a fixed hash),
        "index" (ascending block index: row-major over the grid) or "hash"
    fixed : (n_blocks,) int64 colours already given (-1 = to colour); the greedy pass
        colours only the others, avoiding the fixed colours of their clique mates
    returns (colour (n_blocks,) int64, number of colours used, >= 1 if any block)
    """
    clique = np.asarray(clique, np.int64)
    block = np.asarray(block, np.int64)
    colour = np.zeros(n_blocks, np.int64)
    if clique.size == 0:
        return colour, 1 if n_blocks else 0
    if block.min() < 0 or block.max() >= n_blocks:
        raise ShapeError(f"block index out of range [0, {n_blocks}): {block.min()}..{block.max()}")
    n_cliques = int(clique.max()) + 1
    sizes = np.bincount(clique, minlength=n_cliques)
    # priority: most conflicts first (upper bound of degree), ties by a fixed hash
    degree = np.bincount(block, weights=(sizes[clique] - 1).astype(np.float64), minlength=n_blocks)
    tie = _mix(np.arange(n_blocks, dtype=np.uint64), 7)
    if order == "degree":
        rank = np.lexsort((tie, -degree))
    elif order == "index":
        rank = np.arange(n_blocks)
    elif order == "hash":
        rank = np.argsort(tie, kind="stable")
    else:
        raise ValueError(f"order={order!r} is not 'degree', 'index' or 'hash'")
    prio = np.empty(n_blocks, np.int64)
    prio[rank] = np.arange(n_blocks, 0, -1)
    in_clique = np.zeros(n_blocks, bool)
    in_clique[block] = True
    colour[in_clique] = -1
    full = np.uint64(0xFFFFFFFFFFFFFFFF)
    if fixed is not None:
        fixed = np.asarray(fixed, np.int64)
        colour = np.where(fixed >= 0, fixed, colour)
        max_colours = int(min(degree.max() + 1, n_blocks)) + 1 + max(int(fixed.max()), 0)
    else:
        max_colours = int(min(degree.max() + 1, n_blocks)) + 1
    words = (max_colours + 63) // 64
    used = np.zeros((n_cliques, words), np.uint64)
    pre = colour[block] >= 0
    if pre.any():
        cq, cc = clique[pre], colour[block[pre]]
        np.bitwise_or.at(used, (cq, cc // 64), np.left_shift(np.uint64(1), (cc % 64).astype(np.uint64)))
    q, b = clique[~pre], block[~pre]
    while q.size:
        starts = np.flatnonzero(np.r_[True, q[1:] != q[:-1]])
        p = prio[b]
        cmax = np.maximum.reduceat(p, starts)
        seg = np.repeat(np.arange(starts.size), np.diff(np.r_[starts, q.size]))
        is_max = p == cmax[seg]
        blocked = np.zeros(n_blocks, bool)
        blocked[b[~is_max]] = True
        sel = np.flatnonzero(is_max & ~blocked[b])
        bs, qs = b[sel], q[sel]
        o = np.argsort(bs, kind="stable")
        bs, qs = bs[o], qs[o]
        bstart = np.flatnonzero(np.r_[True, bs[1:] != bs[:-1]])
        forb = np.bitwise_or.reduceat(used[qs], bstart, axis=0)
        wfree = np.argmax(forb != full, axis=1)
        x = forb[np.arange(forb.shape[0]), wfree]
        with np.errstate(over="ignore"):
            low = ~x & (x + np.uint64(1))
        bit = np.round(np.log2(low.astype(np.float64))).astype(np.int64)
        c = wfree * 64 + bit
        ready = bs[bstart]
        colour[ready] = c
        cb = np.repeat(c, np.diff(np.r_[bstart, bs.size]))
        used[qs, cb // 64] |= np.left_shift(np.uint64(1), (cb % 64).astype(np.uint64))
        keep = colour[b] < 0
        q, b = q[keep], b[keep]
    return colour, int(colour.max()) + 1


def lattice_color_cliques(
    clique: np.ndarray, block: np.ndarray, grid_shape: tuple[int, int], *, repair_order: str = "degree"
) -> tuple[np.ndarray, int]:
    """Colour blocks of a ``(gy, gx)`` grid by a lattice, repairing what it breaks.

    Block ``(by, bx)`` gets colour ``(by mod py) * px + (bx mod px)``, with ``(py, px)``
    the most common clique extent (+1) over the grid — the optimal colouring when
    conflicts are local windows, as for direct light. Blocks sharing a colour inside a
    wider clique are re-coloured greedily (:func:`color_cliques` with ``fixed``), so the
    result is always a valid colouring. Returns (colour, number of colours).
    """
    clique = np.asarray(clique, np.int64)
    block = np.asarray(block, np.int64)
    gy, gx = (int(v) for v in grid_shape)
    n_blocks = gy * gx
    if clique.size == 0:
        return np.zeros(n_blocks, np.int64), 1 if n_blocks else 0
    starts = np.flatnonzero(np.r_[True, clique[1:] != clique[:-1]])
    by, bx = block // gx, block % gx
    ey = np.maximum.reduceat(by, starts) - np.minimum.reduceat(by, starts) + 1
    ex = np.maximum.reduceat(bx, starts) - np.minimum.reduceat(bx, starts) + 1
    # periods covering 99 % of the cliques; the rest is repaired
    py = int(min(np.quantile(ey, 0.99, method="higher"), gy))
    px = int(min(np.quantile(ex, 0.99, method="higher"), gx))
    yy, xx = np.divmod(np.arange(n_blocks), gx)
    colour = (yy % py) * px + (xx % px)
    # clique members sharing a colour: keep the first, re-colour the others
    key = clique * (py * px) + colour[block]
    o = np.argsort(key, kind="stable")
    dup = np.zeros(block.size, bool)
    dup[o[1:]] = key[o[1:]] == key[o[:-1]]
    fixed = colour.copy()
    fixed[block[dup]] = -1
    if not dup.any():
        used = np.zeros(py * px, bool)
        used[colour[np.unique(block)]] = True
        return _compact(colour, np.unique(block)), int(used.sum())
    colour, _ = color_cliques(clique, block, n_blocks, order=repair_order, fixed=fixed)
    return _compact(colour, np.unique(block)), int(np.unique(colour[np.unique(block)]).size)


def _compact(colour: np.ndarray, members: np.ndarray) -> np.ndarray:
    """Renumber the colours used by ``members`` as 0..k-1 (others map to 0 or their rank)."""
    used = np.unique(colour[members])
    remap = np.zeros(int(colour.max()) + 1, np.int64)
    remap[used] = np.arange(used.size)
    return remap[colour]
