"""Compiled (numba) passes of the adaptive planner's level change.

At a 1024×768 projector and a 640×480 camera the last levels hold ~5·10⁶ candidate
(camera pixel, block) pairs; the level change (children of the requested blocks, clique
merge, colouring, one bucket of pairs per frame) is a handful of linear passes over
them, and the greedy colouring is inherently sequential. numpy needed sorts of the
whole pair list and tens of Jones–Plassmann rounds for these (5–28 s on the shared
2-core machine); the loops below do each step in one or two passes.

Everything here is deterministic and equals the vectorised formulation it replaced
(kept in the docstrings): the planner's plan is still a pure function of its
observations. Candidate lists are CSR-like: ``indptr`` (int64, one entry per owner + 1)
and ``members`` (int32 block indices, ascending within an owner).

Compiled once per machine (``cache=True``, numba's on-disk cache); :func:`warm_up`
loads them, and :class:`capture.adaptive.AdaptivePlan` calls it when it is built, so
no frame pays for compilation.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = [
    "expand_group",
    "row_hashes",
    "gather_segments",
    "clique_extents",
    "lattice_duplicates",
    "clique_degrees",
    "greedy_color",
    "owners_by_visit",
    "group_by_parent",
    "preset_used",
    "counting_order_desc",
    "bucket_by_colour",
    "group_rows",
    "accumulate_rows",
    "child_counts",
    "warm_up",
]

_M1 = np.uint64(0x9E3779B97F4A7C15)
_M2 = np.uint64(0xBF58476D1CE4E5B9)
_M3 = np.uint64(0x94D049BB133111EB)
_FULL = np.uint64(0xFFFFFFFFFFFFFFFF)
_ONE = np.uint64(1)


@numba.njit(cache=True, nogil=True, inline="always")
def _mix(x, salt):  # pragma: no cover - compiled
    """splitmix64 finaliser of x + salt·M1 (uint64, wrapping); = coloring._mix."""
    z = x + salt * _M1
    z = (z ^ (z >> np.uint64(30))) * _M2
    z = (z ^ (z >> np.uint64(27))) * _M3
    return z ^ (z >> np.uint64(31))


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _sort_segment(a, s, e):  # pragma: no cover - compiled
    """Sort a[s:e] ascending in place (insertion sort for short segments)."""
    if e - s <= 32:
        for i in range(s + 1, e):
            v = a[i]
            j = i - 1
            while j >= s and a[j] > v:
                a[j + 1] = a[j]
                j -= 1
            a[j + 1] = v
    else:
        a[s:e] = np.sort(a[s:e])


@numba.njit(cache=True, nogil=True, boundscheck=False)
def child_counts(parents, gx, ny, nx):  # pragma: no cover - compiled
    """(n,) int64 number of children (1, 2 or 4) of each parent block."""
    out = np.empty(parents.shape[0], np.int64)
    for i in range(parents.shape[0]):
        by = parents[i] // gx
        bx = parents[i] - by * gx
        out[i] = min(ny[by], 2) * min(nx[bx], 2)
    return out


@numba.njit(cache=True, nogil=True, boundscheck=False)
def expand_group(rows, parents, gx, fgx, cy0, ny, cx0, nx, n_rows):  # pragma: no cover - compiled
    """Children of every requested (row, parent) pair, grouped by row.

    = ``which, child = expand_children(parents, coarse, fine)`` followed by
    ``lexsort((child, rows[which]))``: returns (indptr (n_rows + 1,) int64, children
    int32 ascending within each row). cy0/ny (cx0/nx): first child row (column) and
    number of children rows (columns) of every coarse block row (column).
    """
    indptr = np.zeros(n_rows + 1, np.int64)
    for i in range(rows.shape[0]):
        by = parents[i] // gx
        bx = parents[i] - by * gx
        indptr[rows[i] + 1] += min(ny[by], 2) * min(nx[bx], 2)
    for i in range(n_rows):
        indptr[i + 1] += indptr[i]
    pos = indptr[:-1].copy()
    out = np.empty(indptr[n_rows], np.int32)
    for i in range(rows.shape[0]):
        r = rows[i]
        by = parents[i] // gx
        bx = parents[i] - by * gx
        y0 = cy0[by]
        x0 = cx0[bx]
        for iy in range(min(ny[by], 2)):
            for ix in range(min(nx[bx], 2)):
                out[pos[r]] = (y0 + iy) * fgx + x0 + ix
                pos[r] += 1
    for r in range(n_rows):
        if indptr[r + 1] - indptr[r] > 1:
            _sort_segment(out, indptr[r], indptr[r + 1])
    return indptr, out


@numba.njit(cache=True, nogil=True, boundscheck=False)
def row_hashes(indptr, members):  # pragma: no cover - compiled
    """Per owner: the sums (uint64, wrapping) of ``_mix(member, 1)`` and ``_mix(member, 2)``."""
    n = indptr.shape[0] - 1
    h1 = np.zeros(n, np.uint64)
    h2 = np.zeros(n, np.uint64)
    s1 = np.uint64(1)
    s2 = np.uint64(2)
    for i in range(n):
        a = np.uint64(0)
        b = np.uint64(0)
        for p in range(indptr[i], indptr[i + 1]):
            x = np.uint64(members[p])
            a += _mix(x, s1)
            b += _mix(x, s2)
        h1[i] = a
        h2[i] = b
    return h1, h2


@numba.njit(cache=True, nogil=True, boundscheck=False)
def gather_segments(indptr, members, sel):  # pragma: no cover - compiled
    """The owners ``sel`` (in that order) as a new CSR list: (indptr, members)."""
    out_ptr = np.zeros(sel.shape[0] + 1, np.int64)
    for k in range(sel.shape[0]):
        out_ptr[k + 1] = out_ptr[k] + indptr[sel[k] + 1] - indptr[sel[k]]
    out = np.empty(out_ptr[-1], members.dtype)
    for k in range(sel.shape[0]):
        s = indptr[sel[k]]
        d = out_ptr[k]
        for p in range(indptr[sel[k] + 1] - s):
            out[d + p] = members[s + p]
    return out_ptr, out


@numba.njit(cache=True, nogil=True, boundscheck=False)
def clique_extents(indptr, members, gx):  # pragma: no cover - compiled
    """(ey, ex): number of block rows / columns spanned by each clique."""
    n = indptr.shape[0] - 1
    ey = np.empty(n, np.int64)
    ex = np.empty(n, np.int64)
    for q in range(n):
        y0 = x0 = 1 << 62
        y1 = x1 = -1
        for p in range(indptr[q], indptr[q + 1]):
            b = members[p]
            by = b // gx
            bx = b - by * gx
            y0 = min(y0, by)
            y1 = max(y1, by)
            x0 = min(x0, bx)
            x1 = max(x1, bx)
        ey[q] = y1 - y0 + 1
        ex[q] = x1 - x0 + 1
    return ey, ex


@numba.njit(cache=True, nogil=True, boundscheck=False)
def lattice_duplicates(indptr, members, colour, n_colours):  # pragma: no cover - compiled
    """(n_incidences,) bool: the member shares its colour with an earlier member of its
    clique (= stable sort by ``clique * n_colours + colour`` and compare neighbours)."""
    n = indptr.shape[0] - 1
    dup = np.zeros(members.shape[0], np.bool_)
    stamp = np.full(n_colours, -1, np.int64)
    for q in range(n):
        for p in range(indptr[q], indptr[q + 1]):
            c = colour[members[p]]
            if stamp[c] == q:
                dup[p] = True
            else:
                stamp[c] = q
    return dup


@numba.njit(cache=True, nogil=True, boundscheck=False)
def clique_degrees(indptr, members, n_blocks):  # pragma: no cover - compiled
    """(n_blocks,) int64 Σ over the cliques of a block of (clique size − 1), and whether
    the block is in any clique."""
    deg = np.zeros(n_blocks, np.int64)
    inside = np.zeros(n_blocks, np.bool_)
    for q in range(indptr.shape[0] - 1):
        s = indptr[q + 1] - indptr[q] - 1
        for p in range(indptr[q], indptr[q + 1]):
            deg[members[p]] += s
            inside[members[p]] = True
    return deg, inside


@numba.njit(cache=True, nogil=True, boundscheck=False)
def counting_order_desc(seq, key, max_key):  # pragma: no cover - compiled
    """``seq`` stably reordered by ``key[seq]`` descending (keys in 0..max_key)."""
    cnt = np.zeros(max_key + 2, np.int64)
    for i in range(seq.shape[0]):
        cnt[max_key - key[seq[i]] + 1] += 1
    for k in range(max_key + 1):
        cnt[k + 1] += cnt[k]
    out = np.empty_like(seq)
    for i in range(seq.shape[0]):
        k = max_key - key[seq[i]]
        out[cnt[k]] = seq[i]
        cnt[k] += 1
    return out


@numba.njit(cache=True, nogil=True, boundscheck=False)
def owners_by_visit(indptr, members, n_blocks, order):  # pragma: no cover - compiled
    """The owner sets of every block in ``order``, stored in visiting order (read
    sequentially by :func:`greedy_color`): (slot (n_blocks,) int32 = position in order
    or -1, ptr (len(order) + 1,) int64, owners int32)."""
    n_q = indptr.shape[0] - 1
    n_o = order.shape[0]
    slot = np.full(n_blocks, -1, np.int32)
    for i in range(n_o):
        slot[order[i]] = i
    ptr = np.zeros(n_o + 1, np.int64)
    for p in range(members.shape[0]):
        k = slot[members[p]]
        if k >= 0:
            ptr[k + 1] += 1
    for k in range(n_o):
        ptr[k + 1] += ptr[k]
    pos = ptr[:-1].copy()
    own = np.empty(ptr[n_o], np.int32)
    for q in range(n_q):
        for p in range(indptr[q], indptr[q + 1]):
            k = slot[members[p]]
            if k >= 0:
                own[pos[k]] = q
                pos[k] += 1
    return slot, ptr, own


@numba.njit(cache=True, nogil=True, boundscheck=False)
def group_by_parent(rows, parents, n_parents):  # pragma: no cover - compiled
    """Rows grouped by parent block (counting sort): (ptr (n_parents + 1,) int64, rows int32)."""
    ptr = np.zeros(n_parents + 1, np.int64)
    for i in range(parents.shape[0]):
        ptr[parents[i] + 1] += 1
    for k in range(n_parents):
        ptr[k + 1] += ptr[k]
    pos = ptr[:-1].copy()
    out = np.empty(parents.shape[0], np.int32)
    for i in range(parents.shape[0]):
        out[pos[parents[i]]] = rows[i]
        pos[parents[i]] += 1
    return ptr, out


@numba.njit(cache=True, nogil=True, boundscheck=False)
def preset_used(indptr, members, colour, words):  # pragma: no cover - compiled
    """(n_owners, words) uint64: one bit per colour already given to a member."""
    used = np.zeros((indptr.shape[0] - 1, words), np.uint64)
    for q in range(indptr.shape[0] - 1):
        for p in range(indptr[q], indptr[q + 1]):
            c = colour[members[p]]
            if c >= 0:
                used[q, c >> 6] |= _ONE << np.uint64(c & 63)
    return used


@numba.njit(cache=True, nogil=True, boundscheck=False)
def greedy_color(order, colour, words, limit, used, slot, ptr, own):  # pragma: no cover - compiled
    """Sequential greedy colouring of a union of cliques, in place.

    Blocks are visited in ``order``; a block with ``colour < 0`` gets the smallest
    colour no owner set containing it has (the others keep theirs). The owner sets of
    block ``b`` are ``own[ptr[g]:ptr[g + 1]]`` with ``g = slot[b]``; ``used`` holds
    one bit per (owner, colour), in ``words`` 64-bit words per owner (updated here).
    Stops as soon as a colour >= ``limit`` is given (the colouring would need more
    than ``limit`` colours) and returns False then, True when every block is coloured.
    """
    forb = np.zeros(words, np.uint64)
    for i in range(order.shape[0]):
        b = order[i]
        if colour[b] >= 0:
            continue
        g = slot[b]
        for w in range(words):
            forb[w] = 0
        for p in range(ptr[g], ptr[g + 1]):
            q = own[p]
            for w in range(words):
                forb[w] |= used[q, w]
        w = 0
        while w < words - 1 and forb[w] == _FULL:
            w += 1
        x = forb[w]
        bit = 0
        while bit < 63 and (x >> np.uint64(bit)) & _ONE:
            bit += 1
        c = w * 64 + bit
        colour[b] = c
        if c >= limit:
            return False
        m = _ONE << np.uint64(bit)
        for p in range(ptr[g], ptr[g + 1]):
            used[own[p], w] |= m
    return True


@numba.njit(cache=True, nogil=True, boundscheck=False)
def bucket_by_colour(indptr, members, colour, n_colours):  # pragma: no cover - compiled
    """Pairs (row, member) regrouped by the member's colour, row order kept within one.

    = ``argsort(colour[members], kind="stable")`` over the row-sorted pairs, and the
    bucket bounds. Returns (rows int32, members int32, bounds (n_colours + 1,) int64).
    """
    n_rows = indptr.shape[0] - 1
    bounds = np.zeros(n_colours + 1, np.int64)
    for p in range(members.shape[0]):
        bounds[colour[members[p]] + 1] += 1
    for c in range(n_colours):
        bounds[c + 1] += bounds[c]
    pos = bounds[:-1].copy()
    out_r = np.empty(members.shape[0], np.int32)
    out_b = np.empty(members.shape[0], np.int32)
    for r in range(n_rows):
        for p in range(indptr[r], indptr[r + 1]):
            b = members[p]
            c = colour[b]
            out_r[pos[c]] = r
            out_b[pos[c]] = b
            pos[c] += 1
    return out_r, out_b, bounds


@numba.njit(cache=True, nogil=True, boundscheck=False)
def group_rows(rows, blocks, n_rows):  # pragma: no cover - compiled
    """Pairs grouped by row, ascending block within a row (counting sort + per-row sorts).

    returns (indptr (n_rows + 1,) int64, perm int64): pair ``perm[p]`` is the p-th in
    (row, block) order; (row, block) pairs are unique.
    """
    indptr = np.zeros(n_rows + 1, np.int64)
    for i in range(rows.shape[0]):
        indptr[rows[i] + 1] += 1
    for r in range(n_rows):
        indptr[r + 1] += indptr[r]
    pos = indptr[:-1].copy()
    perm = np.empty(rows.shape[0], np.int64)
    for i in range(rows.shape[0]):
        perm[pos[rows[i]]] = i
        pos[rows[i]] += 1
    for r in range(n_rows):
        s = indptr[r]
        e = indptr[r + 1]
        if e - s > 32:
            seg = perm[s:e].copy()
            perm[s:e] = seg[np.argsort(blocks[seg], kind="mergesort")]
        elif e - s > 1:  # insertion sort by block
            for i in range(s + 1, e):
                v = perm[i]
                key = blocks[v]
                j = i - 1
                while j >= s and blocks[perm[j]] > key:
                    perm[j + 1] = perm[j]
                    j -= 1
                perm[j + 1] = v
    return indptr, perm


@numba.njit(cache=True, nogil=True, boundscheck=False)
def accumulate_rows(indptr, blocks, values, frac, rows, acc):  # pragma: no cover - compiled
    """``acc[j, c] += Σ_p values[p, c] · frac[blocks[p]]`` over row ``rows[j]``'s entries,
    added one at a time in stored order (as a CSR matrix–vector product sums them)."""
    nc = values.shape[1]
    for j in range(rows.shape[0]):
        r = rows[j]
        for p in range(indptr[r], indptr[r + 1]):
            f = frac[blocks[p]]
            for c in range(nc):
                acc[j, c] += values[p, c] * f


_warm = False


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel for the planner's argument types:
    int64 offsets, int32 rows and blocks, int64 colours and orders."""
    global _warm
    if _warm:
        return
    i32, i64 = np.int32, np.int64
    indptr = np.array([0, 2, 3], i64)
    m = np.array([0, 1, 1], i32)
    edges = np.array([0, 1], i64)
    two = np.array([2], i64)
    expand_group(np.array([0], i32), np.array([0], i32), 1, 2, edges, two, edges, two, 2)
    child_counts(np.array([0], i32), 1, two, two)
    row_hashes(indptr, m)
    gather_segments(indptr, m, np.array([1], i64))
    clique_extents(indptr, m, 2)
    lattice_duplicates(indptr, m, np.zeros(2, i64), 1)
    clique_degrees(indptr, m, 2)
    order = np.array([1, 0], i32)
    slot, ptr, own = owners_by_visit(indptr, m, 2, order)
    greedy_color(order, np.array([-1, -1], i64), 1, 64, preset_used(indptr, m, np.zeros(2, i64), 1), slot, ptr, own)
    group_by_parent(np.array([0], i32), np.array([0], i32), 1)
    bucket_by_colour(indptr, m, np.zeros(2, i64), 1)
    counting_order_desc(np.array([1, 0], i32), np.array([0, 1], i64), 1)
    gptr, perm = group_rows(np.array([1, 0], i32), np.array([0, 1], i32), 2)
    accumulate_rows(gptr, m[:2], np.zeros((2, 1)), np.zeros(2), np.array([0], i32), np.zeros((1, 1)))
    _warm = True
