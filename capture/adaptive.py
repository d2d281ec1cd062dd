"""Adaptive multiplexed illumination (the seed's Section 3.2) with hierarchical assembly
(Section 3.3 and Appendix B).

Two methods share one planner:

``adaptive-pixel``
    Section 3.2: subdivide from the floodlit frame down to single pixels; a candidate
    block measured below the noise threshold is culled (its energy is lost — the seed's
    Fig. 7 failure). The result is one full-resolution level.
``adaptive-hierarchical``
    Appendix B: a candidate block measured below the threshold is *stored* at its level
    and not subdivided further for that camera pixel, so each entry's energy lives at
    exactly one level, the finest at which it was still measured above the noise.

The planner, level by level (grids from :func:`reflectance6d.transport.block_hierarchy`,
so any projector size works):

1. every camera pixel ``k`` (of every camera: rows of all cameras are stacked) holds a
   candidate set ``B_k`` of blocks; level 1 is the whole projector;
2. all pairs within one ``B_k`` conflict; the union over all pixels of all cameras is
   coloured greedily (:mod:`capture.coloring`), and each colour is one frame lighting
   all its blocks at once; blocks in no candidate set are culled (never lit);
3. in the frame of its block's colour each candidate pair ``(k, B)`` reads pixel
   ``k``'s value (no other candidate of ``k`` is lit in that frame): exactly 0 →
   nothing; a single-pixel block → a full-resolution entry; below threshold →
   stored at this level (hierarchical) or culled (pixel); otherwise ``B``'s children
   join ``B_k`` for the next level.

Additions to the seed, each a setting:

- ``subtract_stored`` (hierarchical): blocks already stored for pixel ``k`` at a coarser
  level are lit again as parts of other pixels' candidates; their contribution to ``k``
  is predicted from the stored value (uniform over the block) and subtracted before
  the value is read, so sub-threshold energy is not counted twice.
- ``predict_children`` (both methods, on by default): the seed's rule gives a pixel all
  children of each of its above-threshold blocks, so a pixel on a block corner has 16
  mutually conflicting children and every level needs ≥ 16 frames. With prediction a
  pixel with several such blocks requests only their children next to each other (the
  2×2 of children around the corner, the columns along an edge), siblings never share
  a frame, and after the level's frames each predicted pixel's requested children are
  checked against its parents' readings; a pixel that fails is re-measured in repair
  frames of the same level with the seed's full set (its speculative readings are
  dropped, for every parent), and keeps the seed's rule at the finer levels; a pixel
  that passes keeps its readings, and (hierarchical) the residual within the tolerance
  is stored on its unrequested children. Prediction stops after a level whose frames
  (speculative + repair) exceed the seed's lower bound for it (the largest full
  candidate set): footprints as wide as the blocks, or spread light.
  See :mod:`capture.adaptive_predict`.
- ``max_candidates`` / ``max_pairs``: bounds on the candidate sets (per camera pixel, and
  over all pixels of all cameras). A pixel that would exceed them stops subdividing:
  its blocks are stored at the current level (hierarchical) or culled (pixel). A
  diffusely lit scene where every block conflicts thus degrades towards a brute-force
  scan of blocks at the coarsest level that fits, with bounded memory.

The plan is a deterministic function of the frames it observed (stable sorts, fixed
hashes), so replaying a journal into a fresh plan reproduces it.

Cost: the level change (children, clique merge, colouring, frame buckets, sealing the
stored entries into one CSR by camera row) runs as compiled linear passes
(:mod:`capture.adaptive_kernels`, loaded when the plan is made); a frame's own work
touches only that frame's candidate pairs and, with ``subtract_stored``, the stored
entries of its rows.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from reflectance6d.errors import ConfigError, ShapeError
from reflectance6d.transport import SparseTransport, Transport, TransportLevel, block_hierarchy

from . import adaptive_predict as P
from .adaptive_grid import child_maps, parent_of_blocks, pixel_of_single_block, single_pixel_blocks
from .coloring import Cliques, Owners, greedy_color_csr, lattice_color_csr, tie_order, unique_cliques_csr
from .coloring import kernels as K  # compiled kernels, loaded when the first plan is made
from .plan import Method, Plan, check_frames, register_method

__all__ = ["AdaptiveSettings", "AdaptivePlan", "AdaptivePixel", "AdaptiveHierarchical"]


@dataclass(frozen=True)
class AdaptiveSettings:
    """threshold : noise threshold in the rig's linear units; a value at or below it is
        "not measured". None = ``threshold_sigmas`` × the rig's measured noise sigma
        (filled in by :func:`capture.plan.capture`; 0 if the plan is built directly)
    threshold_sigmas : multiple of the noise sigma used when threshold is None
    subtract_stored : hierarchical only; subtract the predicted light of blocks stored
        at coarser levels before reading a value (see the module docstring)
    max_candidates : most candidate blocks one camera pixel may hold at a level
    max_pairs : most candidate (pixel, block) pairs over all cameras at a level
    coloring : "greedy" (most conflicts first), "lattice" (a periodic colouring of the
        block grid, repaired greedily where a clique is wider than the period) or
        "best" (both; the one with fewer colours = fewer frames)
    predict_children : a pixel with several above-threshold parents requests only
        their children next to each other, verified against the parents' readings and
        re-measured with the seed's full candidate set where that fails
        (:mod:`capture.adaptive_predict`)
    """

    threshold: float | None = None
    threshold_sigmas: float = 3.0
    subtract_stored: bool = True
    max_candidates: int = 1024
    max_pairs: int = 20_000_000
    coloring: str = "best"
    predict_children: bool = True

    def __post_init__(self) -> None:
        if self.threshold is not None and not (np.isfinite(self.threshold) and self.threshold >= 0):
            raise ConfigError(f"threshold={self.threshold} must be a finite value >= 0 (or None)")
        if self.max_candidates < 4:
            raise ConfigError(f"max_candidates={self.max_candidates} must be >= 4 (one block's children)")
        if self.coloring not in ("greedy", "lattice", "best"):
            raise ConfigError(f"coloring={self.coloring!r}; expected 'greedy', 'lattice' or 'best'")
        if self.max_pairs < 1:
            raise ConfigError(f"max_pairs={self.max_pairs} must be >= 1")


class AdaptivePlan(Plan):
    """The adaptive planner; ``hierarchical`` selects Appendix B's storage."""

    def __init__(self, projector_shape, camera_shapes, channels, settings: AdaptiveSettings, *, hierarchical: bool):
        super().__init__(projector_shape, camera_shapes, channels)
        if not self.camera_shapes:
            raise ConfigError("an adaptive plan needs at least one camera")
        self.settings = settings
        self.hierarchical = bool(hierarchical)
        self.threshold = float(settings.threshold or 0.0)
        self.grids = block_hierarchy(self.projector_shape)
        sizes = [h * w for h, w in self.camera_shapes]
        self._row_offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self.n_rows = int(self._row_offsets[-1])
        if max(self.n_rows, self.grids[-1].n_blocks) > np.iinfo(np.int32).max:
            raise ConfigError(f"{self.n_rows} camera pixels x {self.grids[-1].n_blocks} projector pixels: "
                              "indices must fit in int32")
        K.warm_up()  # compiled kernels loaded before the first frame
        if settings.predict_children:
            P.warm_up()
        # per level: a _Store of (rows, blocks, values) while the level runs, then one CSR
        # by camera row (_sealed[level] = (indptr, blocks, values)); full resolution apart
        self._stored: list[_Store | None] = [None for _ in self.grids]
        self._sealed: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._final: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._requests: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        # statistics
        self.frames_per_level: list[int] = []
        self.level_compute_s: list[float] = []
        self.culled_entries = 0
        self.culled_energy = np.zeros(self.channels)
        self.capped_pixels = 0
        self.max_clique = 0
        self.repair_frames_per_level: list[int] = []
        self.predicted_pixels = 0  # (pixel, level) pairs that dropped a child
        self.repaired_pixels = 0  # of those, re-measured with the full candidate set
        self.repair_short = 0  # inconsistent parents: children's sum short of the parent
        self.repair_over = 0  # ... over the parent (a reading shared a frame with unrequested light)
        self._verify = None
        self._predicting = bool(settings.predict_children)  # off after a level where it did not pay
        self._unpredictable = np.zeros(self.n_rows, bool)  # pixels once repaired: the seed's rule from then on
        self._done = False
        self._start_level(0, np.arange(self.n_rows + 1, dtype=np.int64), np.zeros(self.n_rows, np.int32))

    # -- level set-up ---------------------------------------------------------------
    def _start_level(self, level: int, indptr: np.ndarray, blocks: np.ndarray, requests=None, verify=None) -> None:
        """Candidates for ``level``: row ``k`` holds ``blocks[indptr[k]:indptr[k + 1]]``
        (int32, ascending); ``requests`` : list of (rows, parents) whose children they are
        (all of them: no prediction at this level). ``verify`` : the parents' readings
        (CSR by row: indptr, blocks, values) and the rows that dropped a child, when the
        candidates are predicted: the level's readings are then kept until its last
        frame and verified (:meth:`_end_speculation`)."""
        t0 = time.perf_counter()
        self.level = level
        grid = self.grids[level]
        self._verify = None
        if blocks.size == 0:
            self._done = True
            return
        self.max_clique = max(self.max_clique, int(np.diff(indptr).max()))
        if self.hierarchical:
            self._stored[level] = _Store()
        if verify is None:
            cliques = unique_cliques_csr(indptr, blocks)
            colour = self._color(cliques, grid, self._owners(level, indptr, blocks, requests))
        else:  # the camera pixels' cliques and one per parent (siblings never share a frame)
            pob = verify[4]
            sp, sm = P.sibling_cliques(blocks, pob, self.grids[level - 1].n_blocks)
            cliques = unique_cliques_csr(np.concatenate([indptr, indptr[-1] + sp[1:]]), np.concatenate([blocks, sm]))
            colour = self._color(cliques, grid)
        n_colours = self._set_frames(indptr, blocks, colour, grid)
        self._block_of_pixel = grid.block_of_pixel().astype(np.int32)
        self._single = single_pixel_blocks(grid)
        self.frames_per_level.append(n_colours)
        self.repair_frames_per_level.append(0)
        self._build_prediction(level)
        if verify is not None:
            self._verify = verify
            self._cand = (indptr, blocks)
            self._spec_vals = np.zeros((self._rows.size, self.channels))
        self.level_compute_s.append(time.perf_counter() - t0)

    def _set_frames(self, indptr, blocks, colour, grid) -> int:
        """The frames of a candidate set (CSR by row) coloured by ``colour`` (per block of
        ``grid``; blocks in no candidate set are never lit): one bucket of (row, block)
        pairs per colour, rows ascending in each. Returns the number of frames."""
        active = np.zeros(grid.n_blocks, bool)
        active[blocks] = True
        colour[~active] = -1
        n_colours = int(colour.max()) + 1
        self._rows, self._blocks, self._bounds = K.bucket_by_colour(indptr, blocks, colour, n_colours)
        self._colour = colour.astype(np.int32)
        self.n_colours = n_colours
        self._frame_in_level = 0
        return n_colours

    def _owners(self, level, indptr, blocks, requests):
        """The camera pixels as the greedy colouring's owner sets (a function, made when
        first needed): a block's pixels are those that requested its parent."""
        if requests is None:
            return None
        made = []

        def make() -> Owners:
            if not made:
                coarse, fine = self.grids[level - 1], self.grids[level]
                ptr = np.zeros(coarse.n_blocks + 1, np.int64)
                for r, b in requests:
                    K.count_rows(b, ptr)
                np.cumsum(ptr, out=ptr)
                own = np.empty(int(ptr[-1]), np.int32)
                pos = ptr[:-1].copy()
                for r, b in requests:  # the pixels of every parent (a counting sort)
                    K.scatter_by_key(b, r, pos, own)
                made.append(Owners(indptr, blocks, parent_of_blocks(coarse, fine), ptr, own))
            return made[0]

        return make

    def _color(self, cliques: Cliques, grid, owners=None) -> np.ndarray:
        how = self.settings.coloring
        if how == "greedy":
            return greedy_color_csr(cliques, grid.n_blocks, owners=owners)[0]
        lat = lattice_color_csr(cliques, grid.grid_shape, owners=owners)
        if how == "lattice" or cliques.n == 0:
            return lat[0]
        # the largest clique is a lower bound: a lattice that reaches it is optimal
        if lat[1] <= int(cliques.sizes().max()):
            return lat[0]
        # the greedy colouring is only of use with fewer colours than the lattice's
        greedy = greedy_color_csr(cliques, grid.n_blocks, limit=lat[1] - 1, owners=owners)
        return lat[0] if greedy is None else greedy[0]

    def _seal(self, level: int) -> None:
        """The entries stored at a finished level as one CSR by camera row."""
        store = self._stored[level]
        if not store:
            return
        self._sealed[level] = store.seal(self.n_rows)
        self._stored[level] = None

    def _build_prediction(self, level: int) -> None:
        """The coarser stored levels and block maps for subtract_stored."""
        if self.hierarchical and level > 0:
            self._seal(level - 1)
        self._pred = None
        if not (self.hierarchical and self.settings.subtract_stored):
            return
        levels = [lv for lv in range(level) if lv in self._sealed]
        if not levels:
            return
        parents = {lv: parent_of_blocks(self.grids[lv - 1], self.grids[lv]) for lv in range(levels[0] + 1, level + 1)}
        self._pred = (levels, parents)

    # -- ask / observe --------------------------------------------------------------
    def next_pattern(self) -> np.ndarray | None:
        if self._done:
            return None
        lit = self._colour == self._frame_in_level
        return lit[self._block_of_pixel].reshape(self.projector_shape).astype(np.float32)

    def observe(self, frames) -> None:
        if self._done:
            raise ShapeError("observe() called after the plan finished")
        t0 = time.perf_counter()
        frames = check_frames(frames, self.camera_shapes, self.channels)
        y = np.concatenate([f.reshape(-1, self.channels) for f in frames], axis=0)
        i = self._frame_in_level
        lo, hi = self._bounds[i], self._bounds[i + 1]
        rows, blocks = self._rows[lo:hi], self._blocks[lo:hi]
        vals = y[rows].astype(np.float64)
        if self._pred is not None and rows.size:
            vals -= self._predicted(i, rows)
        if self._verify is not None:
            self._spec_vals[lo:hi] = vals  # classified once verified
        else:
            self._classify(rows, blocks, vals)
        self.frames_observed += 1
        self._frame_in_level += 1
        if self._frame_in_level == 1 < self.n_colours and self.level + 1 < len(self.grids):
            tie_order(self.grids[self.level + 1].n_blocks)  # cached for the level change
        if self._frame_in_level == self.n_colours:
            if self._verify is not None:
                self._end_speculation()
            else:
                self._finish_level()
        self.last_observe_s = time.perf_counter() - t0

    def _end_speculation(self) -> None:
        """After a predicted level's frames: verify every predicted pixel's parents,
        classify the readings of the consistent pixels, and set up the repair frames of
        the others (the seed's full candidate sets, coloured among themselves) in the
        same level; their repaired readings are classified as they come."""
        t0 = time.perf_counter()
        rptr, rblk, rval, predicted, pob = self._verify
        self._verify = None
        vals = self._spec_vals
        self._spec_vals = None
        bad, short, over, acc, mag, cnt = P.verify_parents(self._rows, self._blocks, vals, rptr, rblk, rval, pob,
                                                           predicted, self.threshold, P.FRAME_EPS)
        self.repair_short += int(short)
        self.repair_over += int(over)
        gx, fgx, cy0, ny, cx0, nx = child_maps(self.grids[self.level - 1], self.grids[self.level])
        # the consistent pixels' unmeasured light (within the tolerance): stored on the
        # dropped children (hierarchical), or culled with the sub-threshold light (pixel)
        rr, rb, rv = P.residual_entries(bad, predicted, rptr, rblk, rval, acc, mag, cnt, *self._cand,
                                        gx, fgx, cy0, ny, cx0, nx, P.FRAME_EPS)
        self._cand = None
        if self.hierarchical:
            self._stored[self.level].append(rr, rb, rv)
        elif rr.size:
            self.culled_entries += int(rr.size)
            self.culled_energy += rv.sum(axis=0)
        for i in range(self.n_colours):  # per frame: rows ascending in every piece
            lo, hi = self._bounds[i], self._bounds[i + 1]
            rows = self._rows[lo:hi]
            ok = ~bad[rows]
            self._classify(rows[ok], self._blocks[lo:hi][ok], vals[lo:hi][ok])
        n_bad = int(bad.sum())
        if n_bad == 0:
            self._finish_level()
            return
        self.repaired_pixels += n_bad
        self._unpredictable |= bad
        r, b = P.repair_requests(rptr, rblk, bad)
        indptr = np.zeros(self.n_rows + 1, np.int64)
        K.count_children(r, b, gx, ny, nx, indptr)
        indptr, child = _children_csr(indptr, [(r, b)], (gx, fgx, cy0, ny, cx0, nx))
        self.max_clique = max(self.max_clique, int(np.diff(indptr).max()))
        grid = self.grids[self.level]
        n_colours = self._set_frames(indptr, child, self._color(unique_cliques_csr(indptr, child), grid), grid)
        self.frames_per_level[-1] += n_colours
        self.repair_frames_per_level[-1] = n_colours
        if self.frames_per_level[-1] > self._seed_bound:
            # the footprints are as wide as the blocks (they only grow relative to the
            # finer blocks) or the light is spread: the seed's rule from the next level on
            self._predicting = False
        self.level_compute_s[-1] += time.perf_counter() - t0

    def _predicted(self, colour: int, rows: np.ndarray) -> np.ndarray:
        """(len(rows), C) light of the coarser stored entries under this frame's pattern.

        The lit fraction of every coarser block comes from the lit area of its
        current-level blocks (exact integer sums), each row's entries are added in
        (level, block) order: the same numbers as the pattern's block sums and a CSR
        product over all stored levels.
        """
        levels, parents = self._pred
        grid = self.grids[self.level]
        area = np.where(self._colour == colour, grid.block_areas(), 0).astype(np.float64)
        frac = {}
        for lv in range(self.level - 1, levels[0] - 1, -1):
            area = np.bincount(parents[lv + 1], weights=area, minlength=self.grids[lv].n_blocks)
            if lv in self._sealed:
                frac[lv] = area / self.grids[lv].block_areas()
        acc = np.zeros((rows.size, self.channels))
        for lv in levels:
            indptr, blocks, values = self._sealed[lv]
            K.accumulate_rows(indptr, blocks, values, frac[lv], rows, acc)
        return acc

    def _classify(self, rows, blocks, vals) -> None:
        thr = self.threshold
        strength = vals.max(axis=1)
        nonzero = np.any(vals != 0, axis=1)
        final = self._single[blocks]
        above = strength > thr
        if self.hierarchical:
            keep_final = final & nonzero
            store = ~final & ~above & nonzero
            if store.any():
                self._stored[self.level].append(rows[store], blocks[store], vals[store])
        else:
            keep_final = final & above
            cull = ~final & ~above & nonzero
            self.culled_entries += int(cull.sum())
            self.culled_energy += vals[cull].sum(axis=0)
            cull_final = final & ~above & nonzero
            self.culled_entries += int(cull_final.sum())
            self.culled_energy += vals[cull_final].sum(axis=0)
        if keep_final.any():
            cols = pixel_of_single_block(blocks[keep_final], self.grids[self.level])
            self._final.append((rows[keep_final], cols, vals[keep_final]))
        req = ~final & above
        if req.any():
            self._requests.append((rows[req], blocks[req], vals[req]))

    def _finish_level(self) -> None:
        level = self.level
        if not self._requests or level + 1 >= len(self.grids):
            self._requests = []
            self._done = True
            return
        parts = [(q[0], q[1]) for q in self._requests]
        gx, fgx, cy0, ny, cx0, nx = child_maps(self.grids[level], self.grids[level + 1])
        # children per row (a counting sort's counts, over the per-frame pieces)
        indptr = np.zeros(self.n_rows + 1, np.int64)
        for r, b in parts:
            K.count_children(r, b, gx, ny, nx, indptr)
        if indptr[1:].max() > self.settings.max_candidates or indptr.sum() > self.settings.max_pairs:
            r = np.concatenate([q[0] for q in self._requests])
            b = np.concatenate([q[1] for q in self._requests])
            v = np.concatenate([q[2] for q in self._requests])
            n_child = K.child_counts(b, gx, ny, nx)
            keep, stop, n_capped = K.bound_requests(r, v.max(axis=1), n_child, self.n_rows,
                                                    int(self.settings.max_candidates), int(self.settings.max_pairs))
            if stop.size:
                self.capped_pixels += int(n_capped)
                if self.hierarchical:
                    self._stored[level].append(r[stop], b[stop], v[stop])  # a piece: rows ascending
                else:
                    self.culled_entries += int(stop.size)
                    self.culled_energy += v[stop].sum(axis=0)
                parts = [(r[keep], b[keep])]
                indptr = np.zeros(self.n_rows + 1, np.int64)
                K.count_children(parts[0][0], parts[0][1], gx, ny, nx, indptr)
                if self._predicting:  # one piece, rows ascending
                    o = np.flatnonzero(keep)[np.argsort(r[keep], kind="stable")]
                    self._requests = [(r[o], b[o], v[o])]
        indptr, child = _children_csr(indptr, parts, (gx, fgx, cy0, ny, cx0, nx))
        if self._predicting:
            self._predict_level(level, indptr, child, parts)
            return
        self._requests = []
        self._start_level(level + 1, indptr, child, parts)

    def _predict_level(self, level: int, indptr: np.ndarray, child: np.ndarray, parts) -> None:
        """The next level's candidates under prediction (see :mod:`capture.adaptive_predict`):
        of all children of the kept requests (CSR by row), a pixel with several parents
        keeps those next to another parent's children."""
        coarse, fine = self.grids[level], self.grids[level + 1]
        self._seed_bound = int(np.diff(indptr).max())  # the seed's frames at this level are at least this
        pob = parent_of_blocks(coarse, fine)
        keep, predicted = P.predict_children(indptr, child, pob, coarse.n_blocks, *fine.grid_shape,
                                             self._unpredictable)
        if not predicted.any():  # every pixel keeps all its children: the seed's level
            self._requests = []
            self._start_level(level + 1, indptr, child, parts)
            return
        self.predicted_pixels += int(predicted.sum())
        # the parents' readings by row, ascending block: what the children are checked against
        store = _Store()
        for r, b, v in self._requests:
            store.append(r, b, v)
        self._requests = []
        rptr, rblk, rval = store.seal(self.n_rows)
        ip, ch = P.compact_pairs(indptr, child, keep)
        del indptr, child, keep
        self._start_level(level + 1, ip, ch, verify=(rptr, rblk, rval, predicted, pob))

    def _within_bounds(self, rows, strength, n_child) -> np.ndarray:
        """(n,) bool: which requested blocks may be subdivided within the bounds.

        Per camera pixel, blocks are admitted strongest first while the pixel's children
        stay within ``max_candidates``; if all pixels together would still exceed
        ``max_pairs``, the per-pixel bound is lowered (the same for every pixel) until
        they fit. The others stop here.

        The readable reference of :func:`capture.adaptive_kernels.bound_requests`, which
        the planner runs (same result, one compiled pass instead of a lexsort and a
        bisection over numpy passes).
        """
        order = np.lexsort((-strength, rows))
        r, c = rows[order], n_child[order]
        starts = np.flatnonzero(np.r_[True, r[1:] != r[:-1]])
        seg = np.repeat(starts, np.diff(np.r_[starts, r.size]))
        csum = np.cumsum(c)
        within = csum - np.r_[0, csum][seg]  # children so far in this pixel, inclusive

        def admitted(cap: int) -> np.ndarray:
            ok = within <= cap
            ok[starts] = c[starts] <= cap  # the strongest block alone must fit too
            return ok

        cap = int(self.settings.max_candidates)
        ok = admitted(cap)
        if int(c[ok].sum()) > self.settings.max_pairs:
            lo, hi = 0, cap  # largest cap whose total fits
            while lo < hi:
                mid = (lo + hi + 1) // 2
                if int(c[admitted(mid)].sum()) <= self.settings.max_pairs:
                    lo = mid
                else:
                    hi = mid - 1
            ok = admitted(lo)
        keep = np.empty_like(ok)
        keep[order] = ok
        return keep

    # -- result ---------------------------------------------------------------------
    def result(self) -> list[Transport]:
        out = []
        pix = self.grids[-1]
        n_proj = pix.n_blocks
        parts = {lv: self._sealed[lv] if lv in self._sealed else _seal_pieces(store, self.n_rows)
                 for lv, store in enumerate(self._stored[:-1]) if self.hierarchical and (lv in self._sealed or store)}
        final_store = _Store()
        for r, c, v in self._final:
            final_store.append(r, c, v)
        final = _seal_pieces(final_store, self.n_rows)
        for k, shape in enumerate(self.camera_shapes):
            lo, hi = self._row_offsets[k], self._row_offsets[k + 1]
            n_cam = int(hi - lo)
            levels = []
            for lv, sealed in parts.items():
                m = _sealed_rows(sealed, lo, hi, (n_cam, self.grids[lv].n_blocks))
                if m is not None:
                    levels.append(TransportLevel(self.grids[lv], m))
            m = _sealed_rows(final, lo, hi, (n_cam, n_proj)) if final is not None else None
            if m is None:
                m = SparseTransport.empty((n_cam, n_proj), self.channels)
            levels.append(TransportLevel(pix, m))
            meta = {
                "method": "adaptive-hierarchical" if self.hierarchical else "adaptive-pixel",
                "frames": self.frames_observed,
                "frames_per_level": list(self.frames_per_level),
                "threshold": self.threshold,
                "culled_entries": self.culled_entries,
                "capped_pixels": self.capped_pixels,
                "repair_frames_per_level": list(self.repair_frames_per_level),
                "predicted_pixels": self.predicted_pixels,
                "repaired_pixels": self.repaired_pixels,
            }
            out.append(Transport(shape, self.projector_shape, tuple(levels), meta))
        return out


def _children_csr(counts: np.ndarray, parts, maps) -> tuple[np.ndarray, np.ndarray]:
    """The children of every ``(rows, parents)`` piece grouped by row, ascending in each.

    counts : (n_rows + 1,) int64, the children per row at ``[1:]`` (from
    ``K.count_children``), turned into the row pointer in place; maps : ``child_maps``
    of the two grids. Returns ``(indptr, children int32)``.
    """
    gx, fgx, cy0, ny, cx0, nx = maps
    np.cumsum(counts, out=counts)
    child = np.empty(int(counts[-1]), np.int32)
    pos = counts[:-1].copy()
    for r, b in parts:
        K.scatter_children(r, b, gx, fgx, cy0, ny, cx0, nx, pos, child)
    K.sort_segments(counts, child)
    return counts, child


class _Store:
    """The entries stored at one level while it runs: per-frame pieces, rows ascending
    in each."""

    def __init__(self):
        self.pieces: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def __bool__(self) -> bool:
        return bool(self.pieces)

    def append(self, rows, blocks, values) -> None:
        if rows.size:
            self.pieces.append((np.ascontiguousarray(rows, np.int32), np.ascontiguousarray(blocks, np.int32),
                                np.ascontiguousarray(values, np.float64)))

    def seal(self, n_rows: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One CSR by row: (indptr, blocks, values), ascending block within a row."""
        return K.group_pieces(*(K.typed_list(p[k] for p in self.pieces) for k in range(3)), n_rows, 4096)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return tuple(np.concatenate([p[k] for p in self.pieces]) for k in range(3))


def _sealed_rows(sealed, lo, hi, shape) -> SparseTransport | None:
    """Rows lo..hi of a sealed level (sorted, unique) as SparseTransport.from_coo would give them."""
    indptr, blocks, values = sealed
    s, e = int(indptr[lo]), int(indptr[hi])
    if s == e:
        return None
    ip = indptr[lo:hi + 1] - s
    b, v = blocks[s:e], values[s:e]
    keep = np.any(v != 0, axis=1)
    if not keep.all():
        row = np.repeat(np.arange(shape[0]), np.diff(ip))
        ip = np.zeros(shape[0] + 1, np.int64)
        np.cumsum(np.bincount(row[keep], minlength=shape[0]), out=ip[1:])
        b, v = b[keep], v[keep]
    return SparseTransport(shape=shape, indptr=ip.astype(np.int64), indices=b.astype(np.int32),
                           data=v.astype(np.float32))


def _seal_pieces(store: "_Store", n_rows: int):
    """A store's pieces as one CSR by row (None if empty). (row, column) pairs are unique
    by construction (a candidate is read once); duplicates would be summed, in order."""
    if not store:
        return None
    indptr, cols, values = store.seal(n_rows)
    if cols.size > 1:
        row = np.repeat(np.arange(n_rows), np.diff(indptr))
        dup = (cols[1:] == cols[:-1]) & (row[1:] == row[:-1])
        if dup.any():  # not reached; keep the from_coo semantics
            first = np.r_[True, ~dup]
            start = np.flatnonzero(first)
            values = np.add.reduceat(values, start, axis=0)
            cols, row = cols[start], row[start]
            indptr = np.zeros(n_rows + 1, np.int64)
            np.cumsum(np.bincount(row, minlength=n_rows), out=indptr[1:])
    return indptr, cols, values


class _AdaptiveMethod(Method):
    Settings = AdaptiveSettings
    journal_legacy_settings = {"predict_children": False}  # journals from before it replay with the seed's rule
    hierarchical: bool

    def plan(self, projector_shape, camera_shapes, *, channels=1, settings=None):
        return AdaptivePlan(projector_shape, camera_shapes, channels, settings or AdaptiveSettings(),
                            hierarchical=self.hierarchical)


@register_method
class AdaptivePixel(_AdaptiveMethod):
    """Section 3.2: pixel-level adaptive multiplexed illumination (sub-threshold blocks culled)."""

    name = "adaptive-pixel"
    hierarchical = False


@register_method
class AdaptiveHierarchical(_AdaptiveMethod):
    """Sections 3.2–3.3 + Appendix B: adaptive illumination with hierarchical assembly."""

    name = "adaptive-hierarchical"
    hierarchical = True
