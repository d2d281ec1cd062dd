"""Greedy colouring of a conflict graph given as a union of cliques.

In adaptive multiplexed illumination (the seed's Section 3.2) every camera pixel ``k``
has a candidate set ``B_k`` of projector blocks, and all pairs within ``B_k``
conflict. Enumerating those pairs costs ``Σ_k |B_k|²`` — far too much for a pixel lit
by many blocks — so the graph is kept as its cliques (an incidence list of
``(clique, block)``) and coloured directly on them:

- identical candidate sets are merged first (many neighbouring pixels share one);
- the colouring is the sequential greedy colouring in a fixed priority order (blocks
  with the most conflicts first, ties by a fixed hash): each block gets the smallest
  colour no member of its cliques has. It runs as one compiled pass over the
  incidences (:func:`capture.adaptive_kernels.greedy_color`) and is deterministic.

Memory is linear in the number of incidences plus one bit per (clique, colour).

The ``*_csr`` functions are the planner's entry points: cliques as :class:`Cliques`, a
selection of the owners of a CSR list (the camera pixels whose candidate sets are the
distinct cliques), which saves copying them.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

import numpy as np

from reflectance6d.errors import ShapeError


class _Kernels:
    """:mod:`capture.adaptive_kernels`, imported (with numba) on first use, so importing
    the capture methods stays cheap."""

    def __getattr__(self, name):
        from . import adaptive_kernels

        return getattr(adaptive_kernels, name)


K = kernels = _Kernels()

__all__ = [
    "unique_cliques",
    "color_cliques",
    "lattice_color_cliques",
    "unique_cliques_csr",
    "greedy_color_csr",
    "lattice_color_csr",
    "Cliques",
    "Owners",
]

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


@lru_cache(maxsize=2)
def tie_order(n_blocks: int) -> np.ndarray:
    """(n_blocks,) int32: blocks by ascending fixed hash (ties by index), the greedy's
    tie-break order. Cached (the planner asks for the next level's while it observes)."""
    o = np.argsort(_mix(np.arange(n_blocks, dtype=np.uint64), 7), kind="stable").astype(np.int32)
    o.setflags(write=False)
    return o


@dataclass(frozen=True)
class Cliques:
    """Cliques as selected owners of a CSR list: clique ``q`` is
    ``members[indptr[sel[q]]:indptr[sel[q] + 1]]`` (int64 indptr and sel, int32 members)."""

    indptr: np.ndarray
    members: np.ndarray
    sel: np.ndarray

    @classmethod
    def from_csr(cls, indptr: np.ndarray, members: np.ndarray) -> "Cliques":
        indptr = np.asarray(indptr, np.int64)
        return cls(indptr, members, np.arange(indptr.size - 1, dtype=np.int64))

    @property
    def n(self) -> int:
        return int(self.sel.size)

    def sizes(self) -> np.ndarray:
        return self.indptr[self.sel + 1] - self.indptr[self.sel]

    def incidences(self) -> tuple[np.ndarray, np.ndarray]:
        """(clique, block) int64 incidences sorted by clique."""
        ptr, members = K.gather_segments(self.indptr, self.members, self.sel)
        clique = np.repeat(np.arange(self.n, dtype=np.int64), np.diff(ptr))
        return clique, members.astype(np.int64)


@dataclass(frozen=True)
class Owners:
    """The same conflict graph as a list of cliques, described for the greedy pass by
    *owner sets* — e.g. the planner's camera pixels, duplicates and single members
    allowed — and, for every block, the owners containing it.

    indptr, members : the owner sets (CSR)
    slot : (n_blocks,) int32; block ``b``'s owners are ``own[ptr[slot[b]]:ptr[slot[b] + 1]]``
    """

    indptr: np.ndarray
    members: np.ndarray
    slot: np.ndarray
    ptr: np.ndarray
    own: np.ndarray


def _owner_indptr(owner: np.ndarray) -> np.ndarray:
    """CSR offsets of the runs of equal values in a sorted owner array."""
    starts = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])
    return np.r_[starts, owner.size].astype(np.int64)


def _members(block: np.ndarray) -> np.ndarray:
    """Block indices as the kernels' int32 (int64 only where they do not fit)."""
    if block.size and (block.min() < np.iinfo(np.int32).min or block.max() > np.iinfo(np.int32).max):
        return block
    return block.astype(np.int32)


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
    return unique_cliques_csr(_owner_indptr(owner), _members(member)).incidences()


def unique_cliques_csr(indptr: np.ndarray, members: np.ndarray) -> Cliques:
    """:func:`unique_cliques` on owners given as CSR ``(indptr, members)``: the first
    owner of every distinct set with at least two members, in order."""
    indptr = np.asarray(indptr, np.int64)
    sizes = np.diff(indptr)
    cand = np.flatnonzero(sizes >= 2)
    if cand.size == 0:
        return Cliques(indptr, members, np.zeros(0, np.int64))
    h1, h2 = K.row_hashes(indptr, members)
    s, a, b = sizes[cand], h1[cand], h2[cand]
    o = np.argsort(a, kind="stable")
    a_o, s_o, b_o = a[o], s[o], b[o]
    new = np.r_[True, a_o[1:] != a_o[:-1]]
    clash = ~new[1:] & ((s_o[1:] != s_o[:-1]) | (b_o[1:] != b_o[:-1]))
    if clash.any():  # equal first hash, different sets: compare all three keys
        key = np.stack([s.astype(np.uint64), a, b], axis=1)
        _, first = np.unique(key, axis=0, return_index=True)
    else:  # runs of equal first hash are the distinct sets; o is stable: o[run start] is the first
        first = o[new]
    return Cliques(indptr, members, cand[np.sort(first)])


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
    if clique.size == 0:
        return np.zeros(n_blocks, np.int64), 1 if n_blocks else 0
    return greedy_color_csr(Cliques.from_csr(_owner_indptr(clique), _members(block)), n_blocks, order=order, fixed=fixed)


def greedy_color_csr(
    cliques: Cliques, n_blocks: int, *, order: str = "degree", fixed: np.ndarray | None = None,
    limit: int | None = None, owners: Owners | Callable[[], Owners] | None = None,
) -> tuple[np.ndarray, int] | None:
    """:func:`color_cliques` on :class:`Cliques`.

    limit : give up (return None) as soon as the colouring needs more than ``limit``
        colours, e.g. when only a colouring with at most ``limit`` colours is of use
    owners : the same graph as :class:`Owners` (or a function making it), when the
        caller has the blocks' owner sets at hand; else they are the cliques, found by
        transposing the incidence list. The result is the same.
    """
    indptr, members, sel = cliques.indptr, cliques.members, cliques.sel
    colour = np.zeros(n_blocks, np.int64)
    if sel.size == 0:
        return colour, 1 if n_blocks else 0
    if members.min() < 0 or members.max() >= n_blocks:
        raise ShapeError(f"block index out of range [0, {n_blocks}): {members.min()}..{members.max()}")
    if order not in ("degree", "index", "hash"):
        raise ValueError(f"order={order!r} is not 'degree', 'index' or 'hash'")
    degree, inside = K.clique_degrees(indptr, members, sel, n_blocks)
    colour[inside] = -1
    max_colours = int(min(degree.max() + 1, n_blocks)) + 1
    if fixed is not None:
        fixed = np.asarray(fixed, np.int64)
        colour = np.where(fixed >= 0, fixed, colour)
        max_colours += 1 + max(int(fixed.max()), 0)
    words = (max_colours + 63) // 64
    todo = colour < 0
    if order == "index":
        seq = np.flatnonzero(todo).astype(np.int32)
    else:
        t = tie_order(n_blocks)
        seq = t[todo[t]]
        if order == "degree":  # most conflicts first, then the hash order (a stable sort)
            top = int(degree.max())
            if top <= 4 * seq.size + 1024:
                seq = K.counting_order_desc(seq, degree, top)
            else:
                seq = seq[np.argsort(-degree[seq], kind="stable")]
    if owners is None:
        o_indptr, o_members, o_sel = indptr, members, sel
        slot, ptr, own = K.owners_by_visit(indptr, members, sel, n_blocks, seq)
    else:
        o = owners() if callable(owners) else owners
        o_indptr, o_members, slot, ptr, own = o.indptr, o.members, o.slot, o.ptr, o.own
        o_sel = None
    if fixed is not None:
        if o_sel is None:
            o_sel = np.arange(o_indptr.size - 1, dtype=np.int64)
        used = K.preset_used(o_indptr, o_members, o_sel, colour, words)
    else:  # no member has a colour yet
        used = np.zeros((o_indptr.size - 1 if o_sel is None else o_sel.size, words), np.uint64)
    if not K.greedy_color(seq, colour, words, np.iinfo(np.int64).max if limit is None else limit, used, slot, ptr, own):
        return None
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
    if clique.size == 0:
        return np.zeros(gy * gx, np.int64), 1 if gy * gx else 0
    return lattice_color_csr(Cliques.from_csr(_owner_indptr(clique), _members(block)), grid_shape, repair_order=repair_order)


def lattice_color_csr(
    cliques: Cliques, grid_shape: tuple[int, int], *, repair_order: str = "degree",
    owners: Owners | Callable[[], Owners] | None = None,
) -> tuple[np.ndarray, int]:
    """:func:`lattice_color_cliques` on :class:`Cliques` (``owners`` as for
    :func:`greedy_color_csr`, used by the repair)."""
    indptr, members, sel = cliques.indptr, cliques.members, cliques.sel
    gy, gx = (int(v) for v in grid_shape)
    n_blocks = gy * gx
    if sel.size == 0:
        return np.zeros(n_blocks, np.int64), 1 if n_blocks else 0
    ey, ex = K.clique_extents(indptr, members, sel, gx)
    # periods covering 99 % of the cliques; the rest is repaired
    py = int(min(np.quantile(ey, 0.99, method="higher"), gy))
    px = int(min(np.quantile(ex, 0.99, method="higher"), gx))
    colour = ((np.arange(gy, dtype=np.int64) % py)[:, None] * px + (np.arange(gx, dtype=np.int64) % px)[None, :]).ravel()
    # clique members sharing a colour: keep the first, re-colour the others
    fixed = colour.copy()
    n_dup = K.lattice_unfix(indptr, members, sel, colour, py * px, fixed)
    _, inside = K.clique_degrees(indptr, members, sel, n_blocks)
    inside = np.flatnonzero(inside)
    if not n_dup:
        return _compact(colour, inside), int(np.count_nonzero(np.bincount(colour[inside], minlength=py * px)))
    colour, _ = greedy_color_csr(cliques, n_blocks, order=repair_order, fixed=fixed, owners=owners)
    return _compact(colour, inside), int(np.count_nonzero(np.bincount(colour[inside])))


def _compact(colour: np.ndarray, members: np.ndarray) -> np.ndarray:
    """Renumber the colours used by ``members`` as 0..k-1 (others map to 0 or their rank)."""
    used = np.flatnonzero(np.bincount(colour[members]))
    remap = np.zeros(int(colour.max()) + 1, np.int64)
    remap[used] = np.arange(used.size)
    return remap[colour]
