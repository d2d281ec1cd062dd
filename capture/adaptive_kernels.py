"""Compiled (numba) passes of the adaptive planner's level change.

At a 1024×768 projector and a 640×480 camera the last levels hold ~5·10⁶ candidate
(camera pixel, block) pairs (2·10⁷ in a diffusely lit scene); the level change
(children of the requested blocks, clique merge, colouring, one bucket of pairs per
frame, the stored entries as one CSR) is a handful of linear passes over them, and the
greedy colouring is inherently sequential. numpy needed sorts of the whole pair list
and tens of Jones–Plassmann rounds for these (5–28 s on the shared 2-core machine); the
loops below do each step in one or two passes, and read the per-frame pieces where
they lie instead of concatenating them (fresh memory costs about as much as the work
here: every new page is a page fault).

Everything here is deterministic and equals the vectorised formulation it replaced
(kept in the docstrings): the planner's plan is still a pure function of its
observations. Lists are CSR-like: ``indptr`` (int64, one entry per owner + 1) and
``members`` (int32 block indices, ascending within an owner); a list of *cliques* is a
selection ``sel`` (int64) of its owners.

Compiled once per machine (``cache=True``, numba's on-disk cache); :func:`warm_up`
loads them, and :class:`capture.adaptive.AdaptivePlan` calls it when it is built, so
no frame pays for compilation.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = [
    "count_children",
    "scatter_children",
    "child_counts",
    "count_rows",
    "scatter_entries",
    "scatter_by_key",
    "sort_segments",
    "sort_segments_rows",
    "group_pieces",
    "typed_list",
    "bound_requests",
    "row_hashes",
    "gather_segments",
    "clique_extents",
    "lattice_unfix",
    "clique_degrees",
    "counting_order_desc",
    "owners_by_visit",
    "preset_used",
    "greedy_color",
    "bucket_by_colour",
    "accumulate_rows",
    "warm_up",
]

_M1 = np.uint64(0x9E3779B97F4A7C15)
_M2 = np.uint64(0xBF58476D1CE4E5B9)
_M3 = np.uint64(0x94D049BB133111EB)
_FULL = np.uint64(0xFFFFFFFFFFFFFFFF)
_ONE = np.uint64(1)
# Ciura's Shell-sort gaps (extended): insertion sort for segments of up to 4 elements
_GAPS = np.array([1, 4, 10, 23, 57, 132, 301, 701, 1750, 4375, 10937, 27343, 68359, 170897, 427243], np.int64)


@numba.njit(cache=True, nogil=True, inline="always")
def _mix(x, salt):  # pragma: no cover - compiled
    """splitmix64 finaliser of x + salt·M1 (uint64, wrapping); = coloring._mix."""
    z = x + salt * _M1
    z = (z ^ (z >> np.uint64(30))) * _M2
    z = (z ^ (z >> np.uint64(27))) * _M3
    return z ^ (z >> np.uint64(31))


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _first_gap(n):  # pragma: no cover - compiled
    k = 0
    while k + 1 < _GAPS.shape[0] and _GAPS[k + 1] < n:
        k += 1
    return k


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _sort_segment(a, s, e):  # pragma: no cover - compiled
    """Sort a[s:e] ascending in place without allocating (Shell sort)."""
    k = _first_gap(e - s)
    while k >= 0:
        gap = _GAPS[k]
        for i in range(s + gap, e):
            v = a[i]
            j = i
            while j - gap >= s and a[j - gap] > v:
                a[j] = a[j - gap]
                j -= gap
            a[j] = v
        k -= 1


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _sort_segment_rows(a, values, s, e):  # pragma: no cover - compiled
    """Sort a[s:e] ascending in place (keys unique), moving the rows of ``values`` along."""
    nc = values.shape[1]
    tmp = np.empty(nc, values.dtype)
    k = _first_gap(e - s)
    while k >= 0:
        gap = _GAPS[k]
        for i in range(s + gap, e):
            v = a[i]
            for c in range(nc):
                tmp[c] = values[i, c]
            j = i
            while j - gap >= s and a[j - gap] > v:
                a[j] = a[j - gap]
                for c in range(nc):
                    values[j, c] = values[j - gap, c]
                j -= gap
            a[j] = v
            for c in range(nc):
                values[j, c] = tmp[c]
        k -= 1


# -- the next level's candidates, the stored entries, the pixels of each parent ------


@numba.njit(cache=True, nogil=True, boundscheck=False)
def child_counts(parents, gx, ny, nx):  # pragma: no cover - compiled
    """(n,) int64 number of children (1, 2 or 4) of each parent block.

    ny (nx): number of child rows (columns) of every coarse block row (column)."""
    out = np.empty(parents.shape[0], np.int64)
    for i in range(parents.shape[0]):
        by = parents[i] // gx
        bx = parents[i] - by * gx
        out[i] = min(ny[by], 2) * min(nx[bx], 2)
    return out


@numba.njit(cache=True, nogil=True, boundscheck=False)
def count_children(rows, parents, gx, ny, nx, cnt):  # pragma: no cover - compiled
    """cnt[row + 1] += number of children of the parent, for every requested pair."""
    for i in range(rows.shape[0]):
        by = parents[i] // gx
        bx = parents[i] - by * gx
        cnt[rows[i] + 1] += min(ny[by], 2) * min(nx[bx], 2)


@numba.njit(cache=True, nogil=True, boundscheck=False)
def scatter_children(rows, parents, gx, fgx, cy0, ny, cx0, nx, pos, out):  # pragma: no cover - compiled
    """Write the children (fine-grid indices) of every requested pair at ``pos[row]``
    (advanced). cy0 (cx0): first child row (column) of every coarse block row (column)."""
    for i in range(rows.shape[0]):
        r = rows[i]
        by = parents[i] // gx
        bx = parents[i] - by * gx
        y0 = cy0[by]
        x0 = cx0[bx]
        k = pos[r]
        for iy in range(min(ny[by], 2)):
            for ix in range(min(nx[bx], 2)):
                out[k] = (y0 + iy) * fgx + x0 + ix
                k += 1
        pos[r] = k


@numba.njit(cache=True, nogil=True, boundscheck=False)
def count_rows(rows, cnt):  # pragma: no cover - compiled
    """cnt[row + 1] += 1 for every entry."""
    for i in range(rows.shape[0]):
        cnt[rows[i] + 1] += 1


@numba.njit(cache=True, nogil=True, boundscheck=False)
def scatter_entries(rows, blocks, values, pos, out_b, out_v):  # pragma: no cover - compiled
    """Write every entry's block and values at ``pos[row]`` (advanced)."""
    nc = values.shape[1]
    for i in range(rows.shape[0]):
        k = pos[rows[i]]
        out_b[k] = blocks[i]
        for c in range(nc):
            out_v[k, c] = values[i, c]
        pos[rows[i]] = k + 1


@numba.njit(cache=True, nogil=True, boundscheck=False)
def scatter_by_key(keys, items, pos, out):  # pragma: no cover - compiled
    """out[pos[key]] = item (pos advanced): a counting sort's scatter."""
    for i in range(keys.shape[0]):
        k = pos[keys[i]]
        out[k] = items[i]
        pos[keys[i]] = k + 1


@numba.njit(cache=True, nogil=True, boundscheck=False)
def sort_segments(indptr, a):  # pragma: no cover - compiled
    """Sort every owner's segment of ``a`` ascending."""
    for r in range(indptr.shape[0] - 1):
        if indptr[r + 1] - indptr[r] > 1:
            _sort_segment(a, indptr[r], indptr[r + 1])


@numba.njit(cache=True, nogil=True, boundscheck=False)
def sort_segments_rows(indptr, a, values):  # pragma: no cover - compiled
    """Sort every owner's segment of ``a`` ascending (unique keys), values alongside."""
    for r in range(indptr.shape[0] - 1):
        if indptr[r + 1] - indptr[r] > 1:
            _sort_segment_rows(a, values, indptr[r], indptr[r + 1])


@numba.njit(cache=True, nogil=True, boundscheck=False)
def group_pieces(rows, blocks, values, n_rows, chunk):  # pragma: no cover - compiled
    """Entries given as pieces (typed lists of arrays; rows ascending within a piece,
    (row, block) unique overall) as one CSR by row, ascending block within a row:
    (indptr, blocks int32, values).

    Rows are gathered ``chunk`` at a time from every piece, so the writes stay within a
    small window (a plain scatter touches a new cache line per entry).
    """
    n_pieces = len(rows)
    nc = values[0].shape[1]
    indptr = np.zeros(n_rows + 1, np.int64)
    for k in range(n_pieces):
        rk = rows[k]
        for i in range(rk.shape[0]):
            indptr[rk[i] + 1] += 1
    for r in range(n_rows):
        indptr[r + 1] += indptr[r]
    n = indptr[n_rows]
    pos = indptr[:-1].copy()
    out_b = np.empty(n, np.int32)
    out_v = np.empty((n, nc), np.float64)
    cur = np.zeros(n_pieces, np.int64)
    for c1 in range(chunk, n_rows + chunk, chunk):
        for k in range(n_pieces):
            rk = rows[k]
            bk = blocks[k]
            vk = values[k]
            i = cur[k]
            e = rk.shape[0]
            while i < e and rk[i] < c1:
                r = rk[i]
                d = pos[r]
                out_b[d] = bk[i]
                for c in range(nc):
                    out_v[d, c] = vk[i, c]
                pos[r] = d + 1
                i += 1
            cur[k] = i
    for r in range(n_rows):
        if indptr[r + 1] - indptr[r] > 1:
            _sort_segment_rows(out_b, out_v, indptr[r], indptr[r + 1])
    return indptr, out_b, out_v


def typed_list(arrays) -> numba.typed.List:
    """A numba typed list of the given arrays (for :func:`group_pieces`)."""
    out = numba.typed.List()
    for a in arrays:
        out.append(a)
    return out


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _stable_sort_desc(idx, key, s, e, tmp):  # pragma: no cover - compiled
    """Sort idx[s:e] by key[idx] descending, equal keys in their order (insertion sort of
    runs of 32, then bottom-up merges through ``tmp``)."""
    for r0 in range(s, e, 32):
        r1 = min(r0 + 32, e)
        for i in range(r0 + 1, r1):
            v = idx[i]
            kv = key[v]
            j = i - 1
            while j >= r0 and key[idx[j]] < kv:
                idx[j + 1] = idx[j]
                j -= 1
            idx[j + 1] = v
    width = 32
    n = e - s
    while width < n:
        for a0 in range(s, e, 2 * width):
            m = min(a0 + width, e)
            b1 = min(a0 + 2 * width, e)
            if m >= b1:
                continue
            i, j, k = a0, m, 0
            while i < m and j < b1:
                if key[idx[j]] > key[idx[i]]:  # strictly stronger from the right run first
                    tmp[k] = idx[j]
                    j += 1
                else:
                    tmp[k] = idx[i]
                    i += 1
                k += 1
            while i < m:
                tmp[k] = idx[i]
                i += 1
                k += 1
            while j < b1:
                tmp[k] = idx[j]
                j += 1
                k += 1
            for t in range(k):
                idx[a0 + t] = tmp[t]
        width *= 2


@numba.njit(cache=True, nogil=True, boundscheck=False)
def bound_requests(rows, strength, n_child, n_rows, cap, max_pairs):  # pragma: no cover - compiled
    """Which requested blocks may be subdivided within the bounds (see
    ``AdaptivePlan._within_bounds``): per row, requests strongest first (ties in the
    given order) are admitted while the row's children stay within ``cap``; if all rows
    together exceed ``max_pairs`` the cap is lowered to the largest that fits.

    = ``lexsort((-strength, rows))``, per-row cumulative children and a bisection on
    the cap. Returns (keep (n,) bool, the stopped requests rows ascending (int64), the
    number of rows with a stopped request).
    """
    n = rows.shape[0]
    indptr = np.zeros(n_rows + 1, np.int64)
    for i in range(n):
        indptr[rows[i] + 1] += 1
    for r in range(n_rows):
        indptr[r + 1] += indptr[r]
    pos = indptr[:-1].copy()
    idx = np.empty(n, np.int64)
    for i in range(n):
        idx[pos[rows[i]]] = i
        pos[rows[i]] += 1
    # each row by strength descending, ties by position (a stable sort)
    longest = 0
    for r in range(n_rows):
        longest = max(longest, indptr[r + 1] - indptr[r])
    tmp = np.empty(longest, np.int64)
    for r in range(n_rows):
        if indptr[r + 1] - indptr[r] > 1:
            _stable_sort_desc(idx, strength, indptr[r], indptr[r + 1], tmp)
    within = np.empty(n, np.int64)  # children so far in the row, inclusive
    for r in range(n_rows):
        acc = 0
        for p in range(indptr[r], indptr[r + 1]):
            acc += n_child[idx[p]]
            within[p] = acc
    total = 0
    for p in range(n):
        if within[p] <= cap:
            total += n_child[idx[p]]
    if total > max_pairs:
        lo = 0
        hi = cap
        while lo < hi:
            mid = (lo + hi + 1) // 2
            t = 0
            for p in range(n):
                if within[p] <= mid:
                    t += n_child[idx[p]]
            if t <= max_pairs:
                lo = mid
            else:
                hi = mid - 1
        cap = lo
    keep = np.zeros(n, np.bool_)
    n_stop = 0
    n_rows_stopped = 0
    for r in range(n_rows):
        stopped = False
        for p in range(indptr[r], indptr[r + 1]):
            if within[p] <= cap:
                keep[idx[p]] = True
            else:
                n_stop += 1
                stopped = True
        if stopped:
            n_rows_stopped += 1
    stop = np.empty(n_stop, np.int64)
    k = 0
    for p in range(n):
        if within[p] > cap:
            stop[k] = idx[p]
            k += 1
    return keep, stop, n_rows_stopped


# -- cliques -------------------------------------------------------------------------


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
def clique_extents(indptr, members, sel, gx):  # pragma: no cover - compiled
    """(ey, ex): number of block rows / columns spanned by each clique."""
    n = sel.shape[0]
    ey = np.empty(n, np.int64)
    ex = np.empty(n, np.int64)
    for q in range(n):
        y0 = x0 = 1 << 62
        y1 = x1 = -1
        for p in range(indptr[sel[q]], indptr[sel[q] + 1]):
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
def lattice_unfix(indptr, members, sel, colour, n_colours, fixed):  # pragma: no cover - compiled
    """``fixed[b] = -1`` for every member sharing its colour with an earlier member of its
    clique (= stable sort by ``clique * n_colours + colour``, compare neighbours).
    Returns the number of such incidences."""
    stamp = np.full(n_colours, -1, np.int64)
    n_dup = 0
    for q in range(sel.shape[0]):
        for p in range(indptr[sel[q]], indptr[sel[q] + 1]):
            b = members[p]
            c = colour[b]
            if stamp[c] == q:
                fixed[b] = -1
                n_dup += 1
            else:
                stamp[c] = q
    return n_dup


@numba.njit(cache=True, nogil=True, boundscheck=False)
def clique_degrees(indptr, members, sel, n_blocks):  # pragma: no cover - compiled
    """(n_blocks,) int64 Σ over the cliques of a block of (clique size − 1), and whether
    the block is in any clique."""
    deg = np.zeros(n_blocks, np.int64)
    inside = np.zeros(n_blocks, np.bool_)
    for q in range(sel.shape[0]):
        s = indptr[sel[q] + 1] - indptr[sel[q]] - 1
        for p in range(indptr[sel[q]], indptr[sel[q] + 1]):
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
def owners_by_visit(indptr, members, sel, n_blocks, order):  # pragma: no cover - compiled
    """The cliques of every block in ``order``, stored in visiting order (read
    sequentially by :func:`greedy_color`): (slot (n_blocks,) int32 = position in order
    or -1, ptr (len(order) + 1,) int64, cliques int32)."""
    n_o = order.shape[0]
    slot = np.full(n_blocks, -1, np.int32)
    for i in range(n_o):
        slot[order[i]] = i
    ptr = np.zeros(n_o + 1, np.int64)
    for q in range(sel.shape[0]):
        for p in range(indptr[sel[q]], indptr[sel[q] + 1]):
            k = slot[members[p]]
            if k >= 0:
                ptr[k + 1] += 1
    for k in range(n_o):
        ptr[k + 1] += ptr[k]
    pos = ptr[:-1].copy()
    own = np.empty(ptr[n_o], np.int32)
    for q in range(sel.shape[0]):
        for p in range(indptr[sel[q]], indptr[sel[q] + 1]):
            k = slot[members[p]]
            if k >= 0:
                own[pos[k]] = q
                pos[k] += 1
    return slot, ptr, own


@numba.njit(cache=True, nogil=True, boundscheck=False)
def preset_used(indptr, members, sel, colour, words):  # pragma: no cover - compiled
    """(len(sel), words) uint64: one bit per colour already given to a member."""
    used = np.zeros((sel.shape[0], words), np.uint64)
    for q in range(sel.shape[0]):
        for p in range(indptr[sel[q]], indptr[sel[q] + 1]):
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


# -- frames ----------------------------------------------------------------------------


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
    int64 offsets, selections, colours and orders; int32 rows, blocks and visit orders;
    float64 values."""
    global _warm
    if _warm:
        return
    i32, i64 = np.int32, np.int64
    indptr = np.array([0, 2, 3], i64)
    m = np.array([0, 1, 1], i32)
    sel = np.array([0, 1], i64)
    one = np.array([0], i32)
    two = np.array([2], i64)
    edges = np.array([0, 1], i64)
    cnt = np.zeros(2, i64)
    child_counts(one, 1, two, two)
    count_children(one, one, 1, two, two, cnt)
    scatter_children(one, one, 1, 2, edges, two, edges, two, np.zeros(1, i64), np.zeros(4, i32))
    count_rows(one, cnt)
    scatter_entries(one, one, np.zeros((1, 1)), np.zeros(1, i64), np.zeros(1, i32), np.zeros((1, 1)))
    scatter_by_key(one, one, np.zeros(1, i64), np.zeros(1, i32))
    sort_segments(indptr, m.copy())
    sort_segments_rows(indptr, m.copy(), np.zeros((3, 1)))
    group_pieces(typed_list([np.array([0, 1], i32)]), typed_list([np.array([0, 0], i32)]),
                 typed_list([np.zeros((2, 1))]), 2, 1)
    bound_requests(one, np.zeros(1), np.array([4], i64), 1, 1024, 10)
    row_hashes(indptr, m)
    gather_segments(indptr, m, sel)
    clique_extents(indptr, m, sel, 2)
    lattice_unfix(indptr, m, sel, np.zeros(2, i64), 1, np.zeros(2, i64))
    clique_degrees(indptr, m, sel, 2)
    counting_order_desc(np.array([1, 0], i32), np.array([0, 1], i64), 1)
    order = np.array([1, 0], i32)
    slot, ptr, own = owners_by_visit(indptr, m, sel, 2, order)
    greedy_color(order, np.array([-1, -1], i64), 1, 64, preset_used(indptr, m, sel, np.zeros(2, i64), 1), slot, ptr, own)
    bucket_by_colour(indptr, m, np.zeros(2, i64), 1)
    accumulate_rows(indptr, m, np.zeros((3, 1)), np.zeros(2), one, np.zeros((1, 1)))
    _warm = True
