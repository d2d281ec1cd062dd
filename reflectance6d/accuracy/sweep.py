"""Frames versus projector resolution (the seed's Fig. 9).

For each sweep scene and square projector side ``r``, every sweep method captures the
scene at an ``r × r`` projector and the measured frame count is recorded with the
primal error. The seed's conflict-free count ``4·log4(p·q) + 1`` is the reference
line of the plot.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import asdict, dataclass
from typing import Callable

import numpy as np

from .grid import SceneSpec, SweepSpec
from .rigs import load_rigset
from .scoring import primal_error, random_patterns

__all__ = ["SweepPoint", "run_sweep", "conflict_free_frames"]


@dataclass
class SweepPoint:
    scene: str
    method: str
    resolution: int  # square projector side
    frames: int = 0
    primal: float = math.nan
    compute_s: float = 0.0
    status: str = "ok"
    error: str = ""

    def to_dict(self) -> dict:
        return asdict(self)


def conflict_free_frames(pixels: int | float) -> float:
    """The seed's frame count of the adaptive method with no conflicts: 4·log4(pq) + 1."""
    return 4.0 * math.log(pixels, 4) + 1.0


def run_sweep(spec: SweepSpec, *, seed: int = 0, progress: Callable[[str], None] | None = None) -> list[SweepPoint]:
    """Measure every (scene, resolution, method) of the sweep; failures are recorded."""
    from capture.plan import capture

    out: list[SweepPoint] = []
    for scene in spec.scenes:
        for r in spec.resolutions:
            rs = load_rigset(SceneSpec(scene, projector=(r, r), camera=spec.camera, positions=1))
            truth = [t for pos in rs.truth(spec.profile) for t in pos]
            pats = random_patterns((r, r), rs.channels, 4, rng=np.random.default_rng(seed))
            for m in spec.methods:
                if m == "brute-force" and r > spec.brute_force_max:
                    continue
                if progress is not None:
                    progress(f"{scene} {r}×{r} {m}")
                pt = SweepPoint(scene, m, r)
                t0 = time.perf_counter()
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        res = capture(rs.rig(0, spec.profile, seed=seed), m)
                    pt.frames = int(res.frames)
                    pt.compute_s = float(res.compute_s)
                    pt.primal = primal_error(res.transports, truth, pats)
                except Exception as exc:
                    pt.status = "failed"
                    pt.error = f"{type(exc).__name__}: {exc}"
                    pt.compute_s = time.perf_counter() - t0
                out.append(pt)
    return out
