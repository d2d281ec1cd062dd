"""Capture-method benchmark: frames, relighting error, planner time, peak memory.

    .venv/bin/python benchmarks/bench_capture.py [--quick]

Prints (measured on this machine, nothing typed in):

1. the fixed block scan's frame count (scan + label + offset-grid frames) at 256×256
   and 1024×768;
2. adaptive frame counts on direct-only scenes from 64×64 to 1024×768 (the seed's Fig. 9)
   next to 1.5·(4·log4(pq) + 1): a scene where every camera pixel sees one projector
   pixel, and one with a blurred footprint (several projector pixels per camera pixel);
3. frames and relighting error (relative RMS of primal relighting over random patterns,
   of the floodlit dual image, captured energy) per method on the `box` scene (noisy
   sensor) and a direct-only synthetic scene;
4. adaptive planner time per frame at a 1024×768 projector and a 640×480 camera;
5. peak memory (tracemalloc) of the adaptive planner on a diffusely lit scene where
   every block conflicts.
"""

from __future__ import annotations

import argparse
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "capture"))

from capture.adaptive import AdaptivePlan, AdaptiveSettings  # noqa: E402
from capture.fixed_block import frame_count  # noqa: E402
from capture.plan import capture  # noqa: E402
from capture.scoring import dual_error, energy_ratio, primal_error  # noqa: E402
from capture_synthetic import direct_matrix, synthetic_rig  # noqa: E402
from reflectance6d.transport import SparseTransport, Transport  # noqa: E402
from rig.sim.operators import FactoredOperator  # noqa: E402
from rig.sim.simulated_rig import SimulatedRig  # noqa: E402
from rig.sim.transport_rig import rig_from_transports  # noqa: E402


def ideal(proj) -> float:
    return 4 * np.log(proj[0] * proj[1]) / np.log(4) + 1


def one_to_one_rig(proj):
    n = proj[0] * proj[1]
    vals = np.random.default_rng(0).uniform(0.2, 1.0, n)
    m = SparseTransport.from_coo(np.arange(n), np.arange(n), vals, (n, n))
    return rig_from_transports([Transport.flat(m, proj, proj)])


def section_fixed() -> None:
    print("## 1. fixed block scan (8x8 blocks, 4 grids, SECDED labels)")
    print("| projector | scan | label bits | grids | label+offset frames | total |")
    for proj in [(256, 256), (768, 1024)]:
        c = frame_count(proj)
        print(f"| {proj[1]}x{proj[0]} | {c['scan']} | {c['label_bits']} | {c['grids']} | {c['labels']} | {c['total']} |")


def section_series(sizes) -> None:
    print("\n## 2. adaptive frames on direct-only scenes (hierarchical; pixel-level is identical without inter-reflection)")
    print("| projector | 4·log4(pq)+1 | 1.5× bound | one projector pixel per camera pixel | blurred footprint (sigma 0.5 px, camera 5/8 of projector) |")
    for proj in sizes:
        a = capture(one_to_one_rig(proj), "adaptive-hierarchical").frames
        cam = (max(2, proj[0] * 5 // 8), max(2, proj[1] * 5 // 8))
        b = capture(synthetic_rig(proj, [cam], blur_sigma=0.5), "adaptive-hierarchical").frames
        print(f"| {proj[1]}x{proj[0]} | {ideal(proj):.1f} | {1.5 * ideal(proj):.1f} | {a} | {b} |", flush=True)


def _score_row(scene, method, res, truth) -> str:
    t = res.transports[0]
    e = energy_ratio(t, truth)
    return (f"| {scene} | {method} | {res.frames} | {primal_error(t, truth):.4f} | {dual_error(t, truth):.4f} | "
            f"{dual_error(t, truth, upsample='bicubic'):.4f} | {' '.join(f'{v:.4f}' for v in np.atleast_1d(e))} | {res.compute_s:.2f} |")


def section_errors(box_shape) -> None:
    from rig.sim.build import build_rig
    from rig.sim.scene import load_scene

    print("\n## 3. relighting error against ground truth")
    print("| scene | method | frames | primal rel. RMS (8 random patterns) | floodlit dual (box) | floodlit dual (bicubic) | energy | planner s |")
    proj, cam = box_shape
    rigs = [
        (f"box {proj[1]}x{proj[0]}, read noise 1 DN", build_rig(load_scene(
            "box", projector=proj, camera=cam, overrides={"sensor": {"gain_dn": 1000, "read_noise_dn": 1.0}}))),
        (f"box direct-only {proj[1]}x{proj[0]}, read noise 1 DN", build_rig(load_scene(
            "box", projector=proj, camera=cam,
            overrides={"effects": ["direct", "shadows"], "sensor": {"gain_dn": 1000, "read_noise_dn": 1.0}}))),
        ("synthetic direct 64x64, noise-free", synthetic_rig((64, 64), [(48, 64)], blur_sigma=0.5)),
    ]
    for name, rig in rigs:
        truth = rig.ground_truth()[0]
        for method in ["brute-force", "fixed-block", "adaptive-pixel", "adaptive-hierarchical"]:
            res = capture(rig, method)
            print(_score_row(name, method, res, truth), flush=True)


def section_timing(proj=(768, 1024), cam=(480, 640)) -> None:
    print(f"\n## 4. adaptive planner time per frame, projector {proj[1]}x{proj[0]}, camera {cam[1]}x{cam[0]}")
    for label, rig in [("one projector pixel per camera pixel region (blur 0.3)", synthetic_rig(proj, [cam], blur_sigma=0.3, radius=1)),
                       ("blurred footprint (blur 0.5)", synthetic_rig(proj, [cam], blur_sigma=0.5))]:
        plan = AdaptivePlan(proj, [cam], 1, AdaptiveSettings(), hierarchical=True)
        per = []
        acq = 0.0
        while True:
            t0 = time.perf_counter()
            p = plan.next_pattern()
            t1 = time.perf_counter()
            if p is None:
                break
            frames = rig.acquire(p)
            t2 = time.perf_counter()
            plan.observe(frames)
            t3 = time.perf_counter()
            per.append((t1 - t0) + (t3 - t2))
            acq += t2 - t1
        t0 = time.perf_counter()
        plan.result()
        res_s = time.perf_counter() - t0
        per = np.array(per)
        print(f"- {label}: {plan.frames_observed} frames; planner mean {per.mean():.3f} s/frame, "
              f"median {np.median(per):.3f}, max {per.max():.3f} s (a level change), result() {res_s:.2f} s; "
              f"simulated acquisition {acq / len(per):.3f} s/frame; frames per level {plan.frames_per_level}", flush=True)


def section_memory(proj=(256, 256), cam=(120, 160), max_pairs=4_000_000) -> None:
    print(f"\n## 5. every block conflicts (each camera pixel sees the whole projector), projector {proj[1]}x{proj[0]}, camera {cam[1]}x{cam[0]}")
    n_cam, n_proj = cam[0] * cam[1], proj[0] * proj[1]
    left = SparseTransport.from_dense(np.ones((n_cam, 1)))
    right = SparseTransport.from_dense(np.full((1, n_proj), 1.0 / n_proj))
    rig = SimulatedRig([FactoredOperator(left, right)], [cam], proj, 1)
    tracemalloc.start()
    t0 = time.perf_counter()
    plan = AdaptivePlan(proj, [cam], 1, AdaptiveSettings(max_pairs=max_pairs), hierarchical=True)
    while (p := plan.next_pattern()) is not None:
        plan.observe(rig.acquire(p))
    est = plan.result()[0]
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    e = est.energy()[0] / (n_cam * 1.0)
    print(f"- max_pairs {max_pairs:,}: {plan.frames_observed} frames (brute force {n_proj}), frames per level {plan.frames_per_level}, "
          f"peak traced memory {peak / 2**20:.0f} MiB (dense T would be {n_cam * n_proj * 4 / 2**30:.1f} GiB), "
          f"energy {e:.6f}, stored entries {est.nnz:,}, {time.perf_counter() - t0:.1f} s", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes (a couple of minutes)")
    args = ap.parse_args()
    section_fixed()
    sizes = [(64, 64), (128, 128), (256, 256), (512, 512), (768, 1024)]
    section_series(sizes[:3] if args.quick else sizes)
    section_errors(((32, 32), (32, 40)) if args.quick else ((48, 48), (36, 48)))
    if args.quick:
        section_timing((256, 256), (160, 200))
        section_memory((64, 64), (30, 40), 200_000)
    else:
        section_timing()
        section_memory()


if __name__ == "__main__":
    main()
