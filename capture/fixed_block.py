"""Fixed block pattern scanning with Hamming-coded block labels (the seed's Section 3.1).

Frames, in order (all known in advance; the plan does not adapt):

1. **scan** — ``b²`` frames for blocks of ``b × b`` projector pixels: frame ``(dy, dx)``
   lights pixel ``(dy, dx)`` of every block, so lit pixels are a block apart and the
   projector is covered once. Their sum is the floodlit image, the bits' reference.
2. **labels** — four block grids: unshifted, and shifted by half a block horizontally,
   vertically and diagonally. Each block of a grid carries the label ``index + 1``
   (never the all-zero word) encoded with an extended Hamming (SECDED) code, shown as
   one frame per code bit: a block is lit in a frame when its bit is 1.

Decoding, per camera pixel of every camera (a camera array decodes the same frames):
the pixel's brightest scan frame tells where in a block its light comes from; the grids
are ranked by how central that place is in their blocks, and the pixel takes its label
from the most central grid whose code word decodes (single-bit errors are corrected;
double errors are rejected and the next grid is tried). Bits are thresholded at half the
pixel's floodlit value. Each scan value above the threshold then becomes the entry of
the one projector pixel of the labelled block that the scan frame lit; the rest are
dropped (the seed's simple compression).

Frame count: ``b² + 4·n`` with ``n`` the code length, e.g. 64 + 4·20 = 144 for 8×8
blocks on a 1024×768 projector (the seed's mirror-array capture took 144 HDR images).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reflectance6d.errors import ConfigError, ShapeError
from reflectance6d.transport import SparseTransport, Transport

from .hamming import DECODE_CORRECTED, DECODE_REJECTED, SecdedCode
from .plan import Method, Plan, check_frames, register_method

__all__ = ["FixedBlockSettings", "FixedBlockPlan", "FixedBlock", "frame_count"]


@dataclass(frozen=True)
class FixedBlockSettings:
    """block : side of the square blocks in projector pixels (the seed: 8)
    threshold : entries with every channel at or below it are dropped (linear units);
        None = threshold_sigmas × the rig's measured noise sigma
    threshold_sigmas : multiple of the noise sigma used when threshold is None
    shifted_grids : also label with the three half-block shifted grids (the seed's fix
        for pixels near block edges); False labels with the unshifted grid only
    """

    block: int = 8
    threshold: float | None = None
    threshold_sigmas: float = 3.0
    shifted_grids: bool = True

    def __post_init__(self) -> None:
        if self.block < 2:
            raise ConfigError(f"block={self.block} must be >= 2")
        if self.threshold is not None and not (np.isfinite(self.threshold) and self.threshold >= 0):
            raise ConfigError(f"threshold={self.threshold} must be a finite value >= 0 (or None)")


def _shifts(settings: FixedBlockSettings) -> list[tuple[int, int]]:
    h = settings.block // 2
    return [(0, 0), (0, h), (h, 0), (h, h)] if settings.shifted_grids else [(0, 0)]


def _grid_shape(projector_shape, block, shift) -> tuple[int, int]:
    hp, wp = projector_shape
    return -(-(hp + shift[0]) // block), -(-(wp + shift[1]) // block)


def frame_count(projector_shape, settings: FixedBlockSettings | None = None) -> dict:
    """{'scan': b², 'label_bits': n, 'grids': g, 'labels': g·n, 'total': ...}."""
    s = settings or FixedBlockSettings()
    shifts = _shifts(s)
    n_labels = max(int(np.prod(_grid_shape(projector_shape, s.block, sh))) for sh in shifts) + 1
    n = SecdedCode.for_labels(n_labels).length
    return {"scan": s.block**2, "label_bits": n, "grids": len(shifts), "labels": len(shifts) * n,
            "total": s.block**2 + len(shifts) * n}


class FixedBlockPlan(Plan):
    def __init__(self, projector_shape, camera_shapes, channels, settings: FixedBlockSettings):
        super().__init__(projector_shape, camera_shapes, channels)
        hp, wp = self.projector_shape
        b = settings.block
        if b > min(hp, wp):
            raise ConfigError(f"block={b} is larger than the projector {self.projector_shape}")
        self.settings = settings
        self.threshold = float(settings.threshold or 0.0)
        self.shifts = _shifts(settings)
        self.grid_shapes = [_grid_shape(self.projector_shape, b, sh) for sh in self.shifts]
        self.code = SecdedCode.for_labels(max(gy * gx for gy, gx in self.grid_shapes) + 1)
        counts = frame_count(self.projector_shape, settings)
        self.n_scan, self.n_bits, self.n_frames = counts["scan"], counts["label_bits"], counts["total"]
        sizes = [h * w for h, w in self.camera_shapes]
        self._row_offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        n_rows = int(self._row_offsets[-1])
        self._flood = np.zeros((n_rows, self.channels))
        self._best = np.full(n_rows, -np.inf)
        self._best_offset = np.zeros(n_rows, np.int64)
        self._scan_rows, self._scan_offsets, self._scan_vals = [], [], []
        self._bits = np.zeros((n_rows, len(self.shifts), self.n_bits), bool)
        yy, xx = np.mgrid[0:hp, 0:wp]
        self._yy, self._xx = yy, xx
        self.decode_status: np.ndarray | None = None
        self._next = 0

    def _label_words(self, g: int) -> np.ndarray:
        """(Hp, Wp, n) bool code word of the grid-g block under every projector pixel."""
        sy, sx = self.shifts[g]
        b = self.settings.block
        gx = self.grid_shapes[g][1]
        label = ((self._yy + sy) // b) * gx + (self._xx + sx) // b + 1
        return self.code.encode(label)

    def next_pattern(self):
        i = self._next
        if i >= self.n_frames:
            return None
        b = self.settings.block
        if i < self.n_scan:
            dy, dx = divmod(i, b)
            return ((self._yy % b == dy) & (self._xx % b == dx)).astype(np.float32)
        g, bit = divmod(i - self.n_scan, self.n_bits)
        if bit == 0:
            self._words = self._label_words(g)
        return self._words[:, :, bit].astype(np.float32)

    def observe(self, frames):
        if self._next >= self.n_frames:
            raise ShapeError("observe() called after the plan finished")
        frames = check_frames(frames, self.camera_shapes, self.channels)
        y = np.concatenate([f.reshape(-1, self.channels) for f in frames], axis=0).astype(np.float64)
        i = self._next
        if i < self.n_scan:
            self._flood += y
            strength = y.max(axis=1)
            better = strength > self._best
            self._best[better] = strength[better]
            self._best_offset[better] = i
            rows = np.flatnonzero(strength > self.threshold)
            self._scan_rows.append(rows)
            self._scan_offsets.append(np.full(rows.size, i, np.int64))
            self._scan_vals.append(y[rows])
        else:
            g, bit = divmod(i - self.n_scan, self.n_bits)
            self._bits[:, g, bit] = y.sum(axis=1) > 0.5 * self._flood.sum(axis=1)
        self._next += 1
        self.frames_observed += 1

    def _labels(self) -> tuple[np.ndarray, np.ndarray]:
        """Per row: (grid index, block label) from the most central decodable grid; -1 if none."""
        b = self.settings.block
        n_rows = self._flood.shape[0]
        dy, dx = np.divmod(self._best_offset, b)
        centre = (b - 1) / 2
        dist = np.stack([
            np.maximum(np.abs((dy + sy) % b - centre), np.abs((dx + sx) % b - centre)) for sy, sx in self.shifts
        ], axis=1)
        rank = np.argsort(dist, axis=1, kind="stable")
        labels, status = self.code.decode(self._bits)  # (n_rows, g)
        valid = (status != DECODE_REJECTED) & (labels >= 1)
        limits = np.array([gy * gx for gy, gx in self.grid_shapes])
        valid &= labels <= limits[None, :]
        grid = np.full(n_rows, -1, np.int64)
        block = np.full(n_rows, -1, np.int64)
        chosen_status = np.full(n_rows, DECODE_REJECTED, np.int8)
        for r in range(len(self.shifts) - 1, -1, -1):  # most central valid grid wins
            g = rank[:, r]
            ok = valid[np.arange(n_rows), g]
            grid[ok] = g[ok]
            block[ok] = labels[np.arange(n_rows), g][ok] - 1
            chosen_status[ok] = status[np.arange(n_rows), g][ok]
        self.decode_status = chosen_status
        return grid, block

    def result(self):
        hp, wp = self.projector_shape
        b = self.settings.block
        grid, block = self._labels()
        rows = np.concatenate(self._scan_rows) if self._scan_rows else np.zeros(0, np.int64)
        offs = np.concatenate(self._scan_offsets) if self._scan_offsets else np.zeros(0, np.int64)
        vals = np.concatenate(self._scan_vals) if self._scan_vals else np.zeros((0, self.channels))
        g = grid[rows]
        ok = g >= 0
        rows, offs, vals, g = rows[ok], offs[ok], vals[ok], g[ok]
        blk = block[rows]
        sy = np.array([s[0] for s in self.shifts])[g]
        sx = np.array([s[1] for s in self.shifts])[g]
        gx = np.array([s[1] for s in self.grid_shapes])[g]
        by, bx = blk // gx, blk % gx
        dy, dx = np.divmod(offs, b)
        y0, x0 = by * b - sy, bx * b - sx
        py = y0 + (dy - y0) % b
        px = x0 + (dx - x0) % b
        inside = (py >= 0) & (py < hp) & (px >= 0) & (px < wp)
        rows, vals, col = rows[inside], vals[inside], (py * wp + px)[inside]
        out = []
        n_proj = hp * wp
        for k, shape in enumerate(self.camera_shapes):
            lo, hi = self._row_offsets[k], self._row_offsets[k + 1]
            sel = (rows >= lo) & (rows < hi)
            m = SparseTransport.from_coo(rows[sel] - lo, col[sel], vals[sel], (int(hi - lo), n_proj))
            st = self.decode_status[lo:hi]
            lit = self._best[lo:hi] > self.threshold
            meta = {
                "method": "fixed-block", "frames": self.frames_observed, "block": b,
                "scan_frames": self.n_scan, "label_frames": len(self.shifts) * self.n_bits,
                "label_bits": self.n_bits, "grids": len(self.shifts), "threshold": self.threshold,
                "labels_corrected": int(np.sum(lit & (st == DECODE_CORRECTED))),
                "labels_rejected": int(np.sum(lit & (grid[lo:hi] < 0))),
            }
            out.append(Transport.flat(m, shape, self.projector_shape, meta))
        return out


@register_method
class FixedBlock(Method):
    name = "fixed-block"
    Settings = FixedBlockSettings

    def plan(self, projector_shape, camera_shapes, *, channels=1, settings=None):
        return FixedBlockPlan(projector_shape, camera_shapes, channels, settings or FixedBlockSettings())
