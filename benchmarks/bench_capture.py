"""Capture-method benchmark: frames, relighting error, planner time, peak memory.

    .venv/bin/python benchmarks/bench_capture.py [--quick]

Prints (measured on this machine, nothing typed in):

1. the fixed block scan's frame count (scan + label + offset-grid frames) at 256×256
   and 1024×768;
2. adaptive frame counts on direct-only scenes from 64×64 to 1024×768 (the seed's Fig. 9)
   next to 1.5·(4·log4(pq) + 1), with the seed's candidate rule and with
   ``predict_children``, repair frames per level: one projector pixel per camera pixel,
   a sharp-focus scene (footprints of at most 2×2 projector pixels, camera pixels
   smaller than the projector's), two blurred footprints, and the ray-traced ``wall``
   scene (direct light, camera twice the projector's resolution);
3. frames and relighting error (relative RMS of primal relighting over random patterns,
   of the floodlit dual image, captured energy) per method on the `box` scene (noisy
   sensor) and a direct-only synthetic scene;
4. adaptive planner time per frame (max and mean) at a 1024×768 projector and a 640×480
   camera, with the plan's set-up time and peak memory;
5. peak memory of the adaptive planner on a diffusely lit scene where every block
   conflicts.

Sections 4 and 5 run each capture in a fresh process. Peak memory is the growth of
its resident set from just before the plan is made to the end of ``result()`` (Linux
``VmHWM``, reset then), after the compiled kernels are loaded (their own cost is
printed apart): it counts the kernels' arrays, which ``tracemalloc`` does not see.
``--only 4 5`` runs some sections.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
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
from rig.sim.build import build_rig  # noqa: E402
from rig.sim.operators import FactoredOperator  # noqa: E402
from rig.sim.scene import load_scene  # noqa: E402
from rig.sim.simulated_rig import SimulatedRig  # noqa: E402
from rig.sim.transport_rig import rig_from_transports  # noqa: E402


def _rss() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


class PeakMemory:
    """Growth of the resident set from ``start()`` to its peak (Linux: freed heap given
    back with malloc_trim, then VmHWM reset via /proc/self/clear_refs); None where /proc
    does not allow it."""

    def start(self) -> "PeakMemory":
        try:  # give freed heap back first (glibc), or work done before would be reused unseen
            import ctypes

            ctypes.CDLL("libc.so.6").malloc_trim(0)
        except (OSError, AttributeError):
            pass
        try:
            self.base = _rss()
            with open("/proc/self/clear_refs", "w") as f:
                f.write("5")
        except OSError:
            self.base = None
        return self

    def growth_mib(self) -> float | None:
        if self.base is None:
            return None
        with open("/proc/self/status") as f:
            hwm = next(int(line.split()[1]) * 1024 for line in f if line.startswith("VmHWM"))
        return (hwm - self.base) / 2**20


def _mib(v) -> str:
    return "n/a" if v is None else f"{v:.0f} MiB"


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


def _series_scenes(proj):
    """The direct-only scenes of section 2: (label, rig)."""
    five8 = (max(2, proj[0] * 5 // 8), max(2, proj[1] * 5 // 8))
    five4 = (proj[0] * 5 // 4, proj[1] * 5 // 4)
    return [
        ("one-to-one", lambda: one_to_one_rig(proj)),
        ("sharp: blur 0.25, camera 5/4", lambda: synthetic_rig(proj, [five4], blur_sigma=0.25, radius=1)),
        ("blur 0.3, camera 5/8", lambda: synthetic_rig(proj, [five8], blur_sigma=0.3, radius=1)),
        ("blur 0.5, camera 5/8", lambda: synthetic_rig(proj, [five8], blur_sigma=0.5)),
        ("ray-traced wall, camera 2x", lambda: build_rig(load_scene("wall", projector=proj, camera=(2 * proj[0], 2 * proj[1])),
                                                           ideal=True)),
    ]


#: threshold of the section-2 captures, relative to the largest true entry: 0 for the
#: synthetic footprints (exact, finite support); 1e-3 for the ray-traced wall, whose
#: Gaussian footprints have tails below any sensor's noise everywhere
_SERIES_THRESHOLD = {"ray-traced wall, camera 2x": 1e-3}


def _series_run(rig, predict: bool, threshold: float = 0.0) -> AdaptivePlan:
    plan = AdaptivePlan(rig.projector_shape, rig.camera_shapes, rig.channels,
                        AdaptiveSettings(predict_children=predict, threshold=threshold), hierarchical=True)
    while (p := plan.next_pattern()) is not None:
        plan.observe(rig.acquire(p))
    return plan


def section_series(sizes) -> None:
    print("\n## 2. adaptive frames on direct-only scenes (hierarchical; pixel-level is identical without inter-reflection)")
    print("Frames with the seed's rule / with predict_children. Scenes: one projector pixel per camera pixel; "
          "sharp focus (Gaussian footprint sigma 0.25 px: at most 2x2 projector pixels; camera 5/4 of the projector, "
          "so camera pixels are smaller); blurred footprints (sigma 0.3 px: up to 3x3 pixels with weak sides; "
          "sigma 0.5 px: 3x3 to 5x5), camera 5/8 of the projector; the ray-traced `wall` scene (direct light "
          "only, projector blur 0.2 px, camera 2x the projector, threshold 1e-3 of the largest entry). Noise-free; "
          "max |T - T_true| / max T_true of the predicted capture in brackets (for the wall, whose sub-threshold "
          "light is stored at coarser levels: relative RMS of primal relighting over random patterns and the "
          "captured energy).")
    labels = [lab for lab, _ in _series_scenes((64, 64))]
    print("| projector | 4·log4(pq)+1 | 1.5× bound | " + " | ".join(labels) + " |")
    details = []
    for proj in sizes:
        cells = []
        for lab, make in _series_scenes(proj):
            rig = make()
            truth_t = rig.ground_truth()[0]
            rel = _SERIES_THRESHOLD.get(lab, 0.0)
            thr = rel * float(truth_t.levels[0].matrix.data.max())
            seed = _series_run(rig, False, thr)
            pred = _series_run(rig, True, thr)
            ok = "≤" if pred.frames_observed <= 1.5 * ideal(proj) else ">"
            if rel == 0:  # exact: the largest entry error at full resolution
                truth = truth_t.to_full(dtype=np.float64).channel(0)
                est = pred.result()[0].to_full(dtype=np.float64).channel(0)
                score = f"{float(abs(est - truth).max()) / float(truth.max()):.0e}"
                del truth, est
            else:  # sub-threshold light is stored at coarse levels: score relighting, not entries
                est_t = pred.result()[0]
                score = (f"primal {primal_error(est_t, truth_t, n_patterns=4):.1e}, "
                         f"energy {float(energy_ratio(est_t, truth_t)[0]):.4f}")
                del est_t
            cells.append(f"{seed.frames_observed} / **{pred.frames_observed}** ({ok} bound; {score})")
            details.append(f"- {proj[1]}x{proj[0]} {lab}: seed frames per level {seed.frames_per_level}; predicted "
                           f"{pred.frames_per_level}, of which repair {pred.repair_frames_per_level}; "
                           f"pixels predicted {pred.predicted_pixels}, repaired {pred.repaired_pixels} "
                           f"(parents short {pred.repair_short}, over {pred.repair_over}), summed over levels; "
                           f"camera pixels {rig.camera_shapes[0][0] * rig.camera_shapes[0][1]}")
        print(f"| {proj[1]}x{proj[0]} | {ideal(proj):.1f} | {1.5 * ideal(proj):.1f} | " + " | ".join(cells) + " |",
              flush=True)
    print("\nPer level (level 1 = floodlit):")
    print("\n".join(details))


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


def _scene_rig(scene: str, proj, cam):
    from rig.sim.sensor import SensorModel

    if scene == "blur0.3":
        return synthetic_rig(proj, [cam], blur_sigma=0.3, radius=1)
    if scene == "blur0.5":
        return synthetic_rig(proj, [cam], blur_sigma=0.5)
    if scene == "noisy":
        return synthetic_rig(proj, [cam], blur_sigma=0.5, interreflection=0.1,
                             sensor=SensorModel(gain_dn=1000.0, read_noise_dn=1.0), seed=0)
    if scene == "all-conflict":
        n_cam, n_proj = cam[0] * cam[1], proj[0] * proj[1]
        left = SparseTransport.from_dense(np.ones((n_cam, 1)))
        right = SparseTransport.from_dense(np.full((1, n_proj), 1.0 / n_proj))
        return SimulatedRig([FactoredOperator(left, right)], [cam], proj, 1)
    raise ValueError(scene)


def _timed_capture(scene: str, proj, cam, settings: dict) -> dict:
    """Build a scene's rig and run the adaptive planner on it (in a fresh process, see
    :func:`_fresh`): per-frame planner seconds (next_pattern + observe), set-up,
    result(), simulated acquisition, peak memory."""
    rig = _scene_rig(scene, proj, cam)
    sigma = float(np.max(rig.noise_sigma()[0]))
    settings = AdaptiveSettings(threshold=3 * sigma if sigma > 0 else None, **settings)
    rss0, t0 = _rss(), time.perf_counter()
    try:  # the compiled kernels (numba), once per process; the plan would load them
        from capture import adaptive_kernels
        adaptive_kernels.warm_up()
    except ImportError:  # a planner without them
        pass
    load = (time.perf_counter() - t0, (_rss() - rss0) / 2**20)
    mem = PeakMemory().start()
    t0 = time.perf_counter()
    plan = AdaptivePlan(rig.projector_shape, rig.camera_shapes, rig.channels, settings, hierarchical=True)
    setup = time.perf_counter() - t0
    per, acq = [], 0.0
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
    est = plan.result()[0]
    res_s = time.perf_counter() - t0
    return dict(frames=plan.frames_observed, per=np.array(per), setup=setup, result_s=res_s, acq=acq, load=load,
                mem=mem.growth_mib(), level_s=list(plan.level_compute_s), frames_per_level=list(plan.frames_per_level),
                energy=float(est.energy()[0]), nnz=int(est.nnz))


def _fresh(fn, *args):
    """fn(*args) in a new interpreter, so that memory freed by earlier work (kept by the
    allocator) does not hide a capture's peak, and timings start from a cold process."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn")) as ex:
        return ex.submit(fn, *args).result()


def section_timing(proj=(768, 1024), cam=(480, 640), noisy=False) -> None:
    print(f"\n## 4. adaptive planner time per frame, projector {proj[1]}x{proj[0]}, camera {cam[1]}x{cam[0]}")
    scenes = [("one projector pixel per camera pixel region (blur 0.3)", "blur0.3"),
              ("blurred footprint (blur 0.5)", "blur0.5")]
    if noisy:
        scenes.append(("blur 0.5 + 10 % inter-reflection, read noise 1 DN, threshold 3 sigma, stored levels subtracted", "noisy"))
    for label, scene in scenes:
        r = _fresh(_timed_capture, scene, proj, cam, {})
        per = r["per"]
        print(f"- {label}: {r['frames']} frames; planner per frame max {per.max():.3f} s (a level change), "
              f"mean {per.mean():.3f} s, median {np.median(per):.3f}; level changes "
              f"{' '.join(f'{v:.2f}' for v in r['level_s'])} s; plan set-up {r['setup']:.2f} s, result() {r['result_s']:.2f} s; "
              f"compiled kernels loaded in {r['load'][0]:.2f} s (+{r['load'][1]:.0f} MiB, once per process); "
              f"peak memory {_mib(r['mem'])}; simulated acquisition {r['acq'] / len(per):.3f} s/frame; "
              f"frames per level {r['frames_per_level']}", flush=True)


def section_memory(proj=(256, 256), cam=(120, 160), max_pairs=4_000_000) -> None:
    print(f"\n## 5. every block conflicts (each camera pixel sees the whole projector), projector {proj[1]}x{proj[0]}, camera {cam[1]}x{cam[0]}")
    n_cam, n_proj = cam[0] * cam[1], proj[0] * proj[1]
    t0 = time.perf_counter()
    r = _fresh(_timed_capture, "all-conflict", proj, cam, {"max_pairs": max_pairs})
    per = r["per"]
    print(f"- max_pairs {max_pairs:,}: {r['frames']} frames (brute force {n_proj}), frames per level {r['frames_per_level']}, "
          f"peak memory {_mib(r['mem'])} (dense T would be {n_cam * n_proj * 4 / 2**30:.1f} GiB), "
          f"energy {r['energy'] / n_cam:.6f}, stored entries {r['nnz']:,}, planner per frame max {per.max():.2f} s, "
          f"mean {per.mean():.3f} s, {time.perf_counter() - t0:.1f} s in all (rig built in the process)", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes (a couple of minutes)")
    ap.add_argument("--only", type=int, nargs="+", choices=range(1, 6), metavar="N", help="run only these sections")
    args = ap.parse_args()
    run = set(args.only or range(1, 6))
    if 1 in run:
        section_fixed()
    sizes = [(64, 64), (128, 128), (256, 256), (512, 512), (768, 1024)]
    if 2 in run:
        section_series(sizes[:3] if args.quick else sizes)
    if 3 in run:
        section_errors(((32, 32), (32, 40)) if args.quick else ((48, 48), (36, 48)))
    if 4 in run:
        if args.quick:
            section_timing((256, 256), (160, 200), noisy=True)
        else:
            section_timing(noisy=True)
    if 5 in run:
        if args.quick:
            section_memory((64, 64), (30, 40), 200_000)
        else:
            section_memory()


if __name__ == "__main__":
    main()
