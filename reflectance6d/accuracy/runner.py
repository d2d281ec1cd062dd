"""Running the benchmark grid: capture every case on every scene and score it.

For each scene × case the runner captures every camera position with a fresh rig
(:meth:`RigSet.rig`), flattens the views of all positions, and measures

- ``frames``: patterns projected (summed over positions),
- ``capture_s``: ``frames ×`` seconds per HDR frame at each rate of
  :data:`reflectance6d.accuracy.anchors.CAMERA_RATES` (25 HDR/min; 1.5 s video camera),
- ``compute_s``: the planner's measured time (``CaptureResult.compute_s``), and
  ``total_s = capture at the video rate + compute_s``,
- ``nnz``, ``csr_bytes`` and (optionally) ``store_bytes`` measured by writing a field,
- ``energy``, ``primal``, ``dual``, ``area`` from :mod:`reflectance6d.accuracy.scoring`.

A case that raises is recorded as ``failed`` with the exception's type and message,
and the run continues. Warnings raised by a method (e.g. SamplingWarning) are kept
with the record.
"""

from __future__ import annotations

import dataclasses
import math
import os
import platform
import time
import warnings
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .anchors import CAMERA_RATES, VIDEO_S_PER_HDR
from .grid import Case, Grid, SceneSpec
from .progress import WeightedProgress, format_duration
from .rigs import RigSet, load_rigset
from .scoring import score_field
from .storage import csr_bytes, measured_store_bytes

__all__ = ["Record", "BenchResult", "run_grid", "run_case", "estimate_case_s", "estimate_grid", "probe_frame_s", "machine_info"]


@dataclass(eq=False)
class Record:
    """One measured (scene, method, settings, profile) point; times in seconds."""

    scene: str
    method: str
    settings: dict
    profile: str
    label: str
    status: str = "ok"  # "ok" | "failed"
    error: str = ""
    warnings: list = field(default_factory=list)
    positions: int = 0
    views: int = 0
    projector: tuple = ()
    frames: int = 0
    acquire_s: float = 0.0  # wall time of the simulated rig (not a camera time)
    compute_s: float = 0.0
    capture_s: dict = field(default_factory=dict)
    total_s: float = math.nan
    nnz: int = 0
    csr_bytes: int = 0
    store_bytes: int | None = None
    energy: float = math.nan
    primal: float = math.nan
    dual: float = math.nan
    area: float = math.nan
    wall_s: float = 0.0
    estimated_s: float = math.nan  # the runner's estimate before the case ran
    resolved_settings: dict = field(default_factory=dict)  # every field, thresholds as used

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["projector"] = list(self.projector)
        return d


@dataclass(eq=False)
class BenchResult:
    """Everything one run measured. images : (scene, record index or "truth") → the
    area-light relit image (Hp, Wp, C); sweep : Fig. 9 points; scenes : scene info."""

    grid: Grid
    records: list[Record]
    images: dict
    scenes: dict
    sweep: list = field(default_factory=list)
    started_utc: str = ""
    wall_s: float = 0.0
    estimated_s: float = 0.0
    machine: dict = field(default_factory=dict)
    command: str = ""


def machine_info() -> dict:
    """Where the numbers were measured."""
    import numpy

    return {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "cpu_count": os.cpu_count(),
        "affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
    }


def probe_frame_s(rigset: RigSet, profile: str, *, seed: int = 0) -> float:
    """Measured seconds per acquired frame of one position under a profile (the
    second of two random patterns, so the black bracket is not counted)."""
    rig = rigset.rig(0, profile, seed=seed)
    rng = np.random.default_rng(seed)
    shape = rigset.projector_shape
    rig.acquire(rng.uniform(0, 1, shape))
    t0 = time.perf_counter()
    rig.acquire(rng.uniform(0, 1, shape))
    return time.perf_counter() - t0


def estimated_frames(case: Case, rigset: RigSet) -> float:
    """A rough frame count per position, only for the ETA and the expected duration."""
    hp, wp = rigset.projector_shape
    s = case.settings
    if case.method == "brute-force":
        q = int(s.get("square", 1))
        return math.ceil(hp / q) * math.ceil(wp / q)
    if case.method == "fixed-block":
        b = int(s.get("block", 8))
        return b * b + 48
    if case.method.startswith("cs-"):
        return 2 * int(s.get("patterns", 128 if case.method == "cs-romp" else 64)) + (64 if case.method == "cs-precomputed" else 0)
    # adaptive: between the conflict-free count and brute force
    free = 4 * math.log(max(hp * wp, 2), 4) + 1
    return min(hp * wp * 1.2, 8 * free)


def estimate_case_s(case: Case, rigset: RigSet, frame_s: float) -> float:
    """Expected seconds of one case (captures of every position, storing and scoring).

    A cost model for the ETA only, its constants fitted to quick-grid runs on 2 cores:
    acquisition ≈ 0.5 × frames × the probed per-frame time (the probe lights a dense
    random pattern, most method patterns are cheaper); planning ≈ 0.3 × acquisition;
    compressive-sensing recovery ≈ 5e-6 s per camera row and pattern; storing and
    scoring ≈ 0.1 s per position plus 0.05 s per view.
    """
    frames = estimated_frames(case, rigset)
    n = len(rigset.positions)
    rows = sum(h * w for h, w in rigset.camera_shapes)
    acquire = 0.5 * frames * frame_s
    compute = 0.3 * acquire
    if case.method.startswith("cs-"):
        compute = 5e-6 * rows * (frames / 2)
    return n * (acquire + compute + 0.1 + 0.05 * rigset.n_views)


def run_case(rigset: RigSet, case: Case, *, seed: int = 0, test_patterns: int = 8, store: bool = True,
             progress: Callable[[str], None] | None = None) -> tuple[Record, np.ndarray | None]:
    """Capture and score one case on every position; returns (record, area image)."""
    from capture.plan import capture

    rec = Record(scene=rigset.name, method=case.method, settings=dict(case.settings), profile=case.profile,
                 label=case.label, positions=len(rigset.positions), views=rigset.n_views,
                 projector=tuple(rigset.projector_shape))
    t_start = time.perf_counter()
    image = None
    try:
        results = []
        for k in range(len(rigset.positions)):
            rig = rigset.rig(k, case.profile, seed=seed)

            def cb(n, plan, k=k):
                if progress is not None:
                    progress(f"position {k + 1}/{len(rigset.positions)}, frame {n}")

            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                res = capture(rig, case.method, dict(case.settings), progress=cb)
            for w in caught:
                text = f"{w.category.__name__}: {w.message}"
                if text not in rec.warnings:
                    rec.warnings.append(text)
            results.append(res)
        rec.resolved_settings = dict(results[0].settings)
        rec.frames = int(sum(r.frames for r in results))
        rec.acquire_s = float(sum(r.acquire_s for r in results))
        rec.compute_s = float(sum(r.compute_s for r in results))
        rec.capture_s = {name: rec.frames * s for name, s in CAMERA_RATES.items()}
        rec.total_s = rec.frames * VIDEO_S_PER_HDR + rec.compute_s
        est = [t for r in results for t in r.transports]
        truth = [t for pos in rigset.truth(case.profile) for t in pos]
        rec.nnz = int(sum(t.nnz for t in est))
        rec.csr_bytes = csr_bytes(est)
        if store:
            rec.store_bytes = measured_store_bytes([r.transports for r in results], capture_meta=results[0].metadata())
        if progress is not None:
            progress("scoring")
        sc = score_field(est, truth, test_patterns=test_patterns, rng=np.random.default_rng(seed))
        rec.energy, rec.primal, rec.dual, rec.area = sc.energy, sc.primal, sc.dual, sc.area
        image = sc.area_image
        bad = [n for n in ("energy", "primal", "dual", "area") if not math.isfinite(getattr(rec, n))]
        if bad:
            rec.status = "failed"
            rec.error = f"non-finite {', '.join(bad)}"
    except Exception as exc:  # recorded, the grid goes on
        rec.status = "failed"
        rec.error = f"{type(exc).__name__}: {exc}"
    rec.wall_s = time.perf_counter() - t_start
    return rec, image


def run_grid(grid: Grid, *, store: bool = True, progress: bool = True, log: Callable[[str], None] | None = print,
             command: str = "") -> BenchResult:
    """Run every case of the grid on every scene (and the Fig. 9 sweep); see the module text."""
    from .sweep import run_sweep

    say = log or (lambda s: None)
    t_start = time.perf_counter()
    started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    rigsets, scenes, estimates, sweep_est = _prepare(grid)
    total_est = sum(estimates.values()) + sweep_est
    say(f"bench accuracy ({grid.name}): {len(grid.scenes)} scenes × {len(grid.cases)} cases "
        f"({', '.join(grid.methods) or 'no methods'}); expected duration about {format_duration(total_est)} "
        f"(estimate from measured per-frame costs)")
    if grid.skipped_methods:
        say(f"  not registered, skipped: {', '.join(grid.skipped_methods)}")
    bar = WeightedProgress("bench", len(grid.scenes) * len(grid.cases) + (1 if grid.sweep else 0), total_est,
                           enabled=progress)
    records: list[Record] = []
    images: dict = {}
    for spec in grid.scenes:
        rs = rigsets[spec.name]
        for i, c in enumerate(grid.cases):
            note = f"{spec.name} · {c.method} {c.label}"
            bar.note(note, force=True)
            rec, img = run_case(rs, c, seed=grid.seed, test_patterns=grid.test_patterns, store=store,
                                progress=lambda s, note=note: bar.note(f"{note} · {s}"))
            rec.estimated_s = estimates[(spec.name, i)]
            records.append(rec)
            if img is not None:
                images[(spec.name, len(records) - 1)] = img
            if (spec.name, "truth") not in images and rec.ok:
                images[(spec.name, "truth")] = _truth_image(rs, c.profile)
            bar.step(estimates[(spec.name, i)], f"{note}: {rec.status}")
            if not rec.ok:
                say(f"\n  FAILED {spec.name} {c.method} {c.label}: {rec.error}")
        rigsets[spec.name] = None  # free the operators
    sweep = []
    if grid.sweep is not None:
        bar.note("Fig. 9 sweep", force=True)
        sweep = run_sweep(grid.sweep, seed=grid.seed, progress=lambda s: bar.note(f"Fig. 9 sweep · {s}"))
        bar.step(sweep_est, "Fig. 9 sweep done")
    bar.close()
    return BenchResult(grid=grid, records=records, images=images, scenes=scenes, sweep=sweep, started_utc=started,
                       wall_s=time.perf_counter() - t_start, estimated_s=total_est, machine=machine_info(),
                       command=command)


def _prepare(grid: Grid):
    """Build every scene's rigs and estimate every case from measured per-frame costs."""
    rigsets: dict[str, RigSet] = {}
    scenes: dict[str, dict] = {}
    estimates: dict[tuple[str, int], float] = {}
    for spec in grid.scenes:
        t0 = time.perf_counter()
        rs = load_rigset(spec)
        rigsets[spec.name] = rs
        frame_s = {p: probe_frame_s(rs, p, seed=grid.seed) for p in {c.profile for c in grid.cases}}
        for i, c in enumerate(grid.cases):
            estimates[(spec.name, i)] = estimate_case_s(c, rs, frame_s[c.profile])
        scenes[spec.name] = _scene_info(spec, rs, time.perf_counter() - t0)
    sweep_est = 0.0 if grid.sweep is None else _sweep_estimate(grid)
    return rigsets, scenes, estimates, sweep_est


def estimate_grid(grid: Grid) -> float:
    """Expected seconds of the whole grid (builds the scenes to measure per-frame costs)."""
    _, scenes, estimates, sweep_est = _prepare(grid)
    return sum(estimates.values()) + sweep_est + sum(s["build_s"] for s in scenes.values())


def _truth_image(rs: RigSet, profile: str):
    from .scoring import area_light_images

    truth = [t for pos in rs.truth(profile) for t in pos]
    return area_light_images(truth, truth)[1]


def _scene_info(spec: SceneSpec, rs: RigSet, build_s: float) -> dict:
    return {
        "description": rs.description,
        "source": rs.source,
        "effects": list(rs.effects),
        "projector": list(rs.projector_shape),
        "cameras": [list(s) for s in rs.camera_shapes],
        "views_per_position": rs.n_views,
        "positions": len(rs.positions),
        "positions_total": rs.n_positions_total,
        "channels": rs.channels,
        "truth_nnz": int(sum(t.nnz for pos in rs.truth("ideal") for t in pos)),
        "build_s": build_s,
        "transport_files": list(spec.transport_files),
    }


def _sweep_estimate(grid: Grid) -> float:
    sw = grid.sweep
    # frames × ~1 ms per frame at small cameras, brute force dominating
    total = 0.0
    for r in sw.resolutions:
        for m in sw.methods:
            if m == "brute-force":
                if r <= sw.brute_force_max:
                    total += r * r * 2e-3
            else:
                total += 200 * 3e-3 + 1e-6 * r * r * 200
    return total * len(sw.scenes)
