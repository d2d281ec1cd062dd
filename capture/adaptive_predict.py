"""Neighbour-informed child prediction for the adaptive planner, with verification.

The seed's rule (Section 3.2) gives a camera pixel ``k`` all children of every block
``P_k`` it measured above the threshold. A pixel whose footprint straddles a block edge
or corner sees 2–4 parents, so it gets 8–16 mutually conflicting children and every
level needs ≥ 16 frames although the pixel sees only the children next to the edge.

Prediction (``AdaptiveSettings.predict_children``): a pixel with ≥ 2 parents requests,
of each parent ``B``, only the children that touch (8-neighbourhood on the child grid)
children of the largest number of its other parents — A|B side by side → A's column
next to B and B's next to A; four blocks meeting at a corner → the four corner
children; three blocks in an L → the three children at the junction (touching *any*
other parent would give 3×3 windows there, and 12 frames per level). A parent none of
whose children touches another parent (far-apart blocks), and a pixel with one parent,
keep all children. The candidate sets are then 2×2 windows of the child grid (a king's graph:
4 colours per level). Siblings always conflict (one clique per parent of its active
children), so no frame lights two children of one parent.

Verification after the level's frames, for every pixel with a dropped child and each of
its parents ``B``: the sum of its readings of ``B``'s requested children against its
reading of ``B`` one level up. An unrequested child with light makes ``B``'s sum short
(its sibling readings cannot hide it: siblings never share a frame); if it was lit
beside a requested child of another parent, that parent's sum is over. The tolerance is
the planner's noise threshold scaled to the difference of ``n + 1`` readings,
``threshold · sqrt(n + 1)`` (the threshold is a multiple of one reading's noise sigma),
plus the float32 frames' rounding, ``eps32 · (|parent| + Σ|child|)``. A pixel with any
inconsistent parent is *repaired*: re-measured with the seed's full candidate set in
extra frames of the same level (see :class:`capture.adaptive.AdaptivePlan`).

Not detected: an unrequested child below the tolerance (sub-noise energy, as the
threshold already loses), and a cycle where two parents' shortfall and contamination
cancel exactly within the tolerance.

Compiled linear passes (numba, ``cache=True``), deterministic.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["predict_children", "compact_pairs", "sibling_cliques", "verify_parents", "residual_entries",
           "repair_requests",
           "FRAME_EPS", "warm_up"]

# the planner reads float32 frames (capture.plan.check_frames): one reading's rounding
FRAME_EPS = float(np.finfo(np.float32).eps)


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _find(a, s, e, x):  # pragma: no cover - compiled
    """Position of x in the ascending a[s:e], or -1."""
    lo, hi = s, e
    while lo < hi:
        mid = (lo + hi) >> 1
        if a[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    if lo < e and a[lo] == x:
        return lo
    return -1


@numba.njit(cache=True, nogil=True, boundscheck=False)
def predict_children(indptr, child, pob, n_coarse, fgy, fgx, skip):  # pragma: no cover - compiled
    """Which of every row's children (CSR, ascending within a row; all children of the
    row's parents) are requested under prediction.

    pob : (fine blocks,) parent of every child; fgy, fgx : the child grid's shape;
    skip : (rows,) bool, rows that keep all their children.
    Returns (keep (pairs,) bool, predicted (rows,) bool: the row dropped a child).
    """
    n_rows = indptr.shape[0] - 1
    keep = np.ones(child.shape[0], np.bool_)
    predicted = np.zeros(n_rows, np.bool_)
    stamp = np.full(n_coarse, -1, np.int64)
    best = np.zeros(n_coarse, np.int64)  # most other parents touched by a child of the parent
    touch = np.zeros(child.shape[0], np.int64)
    seen = np.empty(8, np.int64)
    for r in range(n_rows):
        s = indptr[r]
        e = indptr[r + 1]
        if e - s < 2 or skip[r]:
            continue
        n_par = 0
        for p in range(s, e):
            q = pob[child[p]]
            if stamp[q] != r:
                stamp[q] = r
                best[q] = 0
                n_par += 1
        if n_par < 2:
            continue
        for p in range(s, e):  # other parents each child touches
            c = child[p]
            q = pob[c]
            cy = c // fgx
            cx = c - cy * fgx
            n_seen = 0
            for dy in range(-1, 2):
                y = cy + dy
                if y < 0 or y >= fgy:
                    continue
                for dx in range(-1, 2):
                    x = cx + dx
                    if x < 0 or x >= fgx or (dy == 0 and dx == 0):
                        continue
                    nb = y * fgx + x
                    qn = pob[nb]
                    if qn == q or _find(child, s, e, nb) < 0:
                        continue
                    new = True
                    for t in range(n_seen):
                        if seen[t] == qn:
                            new = False
                    if new:
                        seen[n_seen] = qn
                        n_seen += 1
            touch[p] = n_seen
            best[q] = max(best[q], n_seen)
        for p in range(s, e):
            b = best[pob[child[p]]]
            if b == 0:  # no child of this parent touches another: no location information
                continue
            if touch[p] < b:
                keep[p] = False
                predicted[r] = True
    return keep, predicted


@numba.njit(cache=True, nogil=True, boundscheck=False)
def compact_pairs(indptr, child, keep):  # pragma: no cover - compiled
    """The kept pairs of a CSR list: (indptr, child)."""
    n_rows = indptr.shape[0] - 1
    out_ptr = np.zeros(n_rows + 1, np.int64)
    n = 0
    for p in range(child.shape[0]):
        if keep[p]:
            n += 1
    out = np.empty(n, child.dtype)
    k = 0
    for r in range(n_rows):
        for p in range(indptr[r], indptr[r + 1]):
            if keep[p]:
                out[k] = child[p]
                k += 1
        out_ptr[r + 1] = k
    return out_ptr, out


def sibling_cliques(blocks: np.ndarray, pob: np.ndarray, n_coarse: int) -> tuple[np.ndarray, np.ndarray]:
    """One clique per parent of its children among ``blocks`` (the level's candidates),
    as CSR (indptr int64, members int32 ascending), parents ascending."""
    active = np.zeros(pob.size, bool)
    active[blocks] = True
    act = np.flatnonzero(active).astype(np.int32)
    par = pob[act]
    o = np.argsort(par, kind="stable")
    members = act[o]
    counts = np.bincount(par, minlength=n_coarse)
    indptr = np.zeros(counts.size + 1, np.int64)
    np.cumsum(counts, out=indptr[1:])
    return indptr, members


@numba.njit(cache=True, nogil=True, boundscheck=False)
def verify_parents(rows, blocks, vals, rptr, rblk, rval, pob, predicted, thr, rel):  # pragma: no cover - compiled
    """Per predicted row, each parent's reading (rptr, rblk, rval: CSR by row, parents
    ascending) against the sum of the row's readings (rows, blocks, vals) of its
    requested children; see the module docstring for the tolerance.

    Returns (bad (rows,) bool, parents short, parents over, the sums of the requested
    children's readings acc (parents, C), their magnitude mag, their number cnt)."""
    n_rows = rptr.shape[0] - 1
    n = rblk.shape[0]
    nc = vals.shape[1]
    acc = np.zeros((n, nc))
    mag = np.zeros((n, nc))
    cnt = np.zeros(n, np.int64)
    for i in range(rows.shape[0]):
        r = rows[i]
        if not predicted[r]:
            continue
        j = _find(rblk, rptr[r], rptr[r + 1], pob[blocks[i]])
        cnt[j] += 1
        for c in range(nc):
            acc[j, c] += vals[i, c]
            mag[j, c] += abs(vals[i, c])
    bad = np.zeros(n_rows, np.bool_)
    short = 0
    over = 0
    for r in range(n_rows):
        if not predicted[r]:
            continue
        for j in range(rptr[r], rptr[r + 1]):
            tol_n = thr * np.sqrt(cnt[j] + 1.0)
            for c in range(nc):
                d = acc[j, c] - rval[j, c]
                tol = tol_n + rel * (mag[j, c] + abs(rval[j, c]))
                if d < -tol:
                    short += 1
                    bad[r] = True
                    break
                if d > tol:
                    over += 1
                    bad[r] = True
                    break
    return bad, short, over, acc, mag, cnt


@numba.njit(cache=True, nogil=True, boundscheck=False)
def residual_entries(bad, predicted, rptr, rblk, rval, acc, mag, cnt, indptr, cand, gx, fgx, cy0, ny, cx0, nx,
                     rel):  # pragma: no cover - compiled
    """What a consistent predicted pixel did not measure: per parent with dropped
    children, its reading minus the sum of its requested children's, spread evenly over
    the dropped children (left out where it is float rounding, ``rel`` as in
    :func:`verify_parents`). (indptr, cand) : the level's candidates (CSR by row).
    Returns (rows int32 ascending, blocks int32, values (n, C))."""
    n_rows = rptr.shape[0] - 1
    nc = rval.shape[1]
    n = 0
    for r in range(n_rows):
        if predicted[r] and not bad[r]:
            for j in range(rptr[r], rptr[r + 1]):
                by = rblk[j] // gx
                bx = rblk[j] - by * gx
                if cnt[j] < min(ny[by], 2) * min(nx[bx], 2):
                    n += min(ny[by], 2) * min(nx[bx], 2) - cnt[j]
    out_r = np.empty(n, np.int32)
    out_b = np.empty(n, np.int32)
    out_v = np.zeros((n, nc))
    k = 0
    for r in range(n_rows):
        if not predicted[r] or bad[r]:
            continue
        for j in range(rptr[r], rptr[r + 1]):
            by = rblk[j] // gx
            bx = rblk[j] - by * gx
            n_child = min(ny[by], 2) * min(nx[bx], 2)
            if cnt[j] >= n_child:
                continue
            keep = False
            for c in range(nc):
                if abs(rval[j, c] - acc[j, c]) > rel * (mag[j, c] + abs(rval[j, c])):
                    keep = True
            if not keep:
                continue
            share = 1.0 / (n_child - cnt[j])
            for iy in range(min(ny[by], 2)):
                for ix in range(min(nx[bx], 2)):
                    ch = (cy0[by] + iy) * fgx + cx0[bx] + ix
                    if _find(cand, indptr[r], indptr[r + 1], ch) >= 0:
                        continue
                    out_r[k] = r
                    out_b[k] = ch
                    for c in range(nc):
                        out_v[k, c] = (rval[j, c] - acc[j, c]) * share
                    k += 1
    return out_r[:k], out_b[:k], out_v[:k]


def repair_requests(rptr: np.ndarray, rblk: np.ndarray, bad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows int32, parents int32) of the bad rows' requests, rows ascending."""
    row = np.repeat(np.arange(rptr.size - 1, dtype=np.int32), np.diff(rptr))
    sel = bad[row]
    return row[sel], rblk[sel]


_warm = False


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernels for the planner's types."""
    global _warm
    if _warm:
        return
    i32, i64 = np.int32, np.int64
    # one row; a 1x2 parent grid whose children form a 2x4 grid; the row holds two
    # children, one of each parent (the arrays consistent: the kernels do not bound-check)
    indptr = np.array([0, 2], i64)
    child = np.array([1, 2], i32)
    pob = np.array([0, 0, 1, 1, 0, 0, 1, 1], i32)
    keep, pred = predict_children(indptr, child, pob, 2, 2, 4, np.zeros(1, np.bool_))
    compact_pairs(indptr, child, keep)
    rows = np.zeros(2, i32)
    parents = np.array([0, 1], i32)
    bad, _, _, acc, mag, cnt = verify_parents(rows, child, np.zeros((2, 1)), indptr, parents, np.zeros((2, 1)), pob,
                                              pred, 0.0, FRAME_EPS)
    residual_entries(bad, pred, indptr, parents, np.zeros((2, 1)), acc, mag, cnt, indptr, child, 2, 4,
                     np.array([0], i64), np.array([2], i64), np.array([0, 2], i64), np.array([2, 2], i64), FRAME_EPS)
    repair_requests(indptr, parents, bad)
    _warm = True
