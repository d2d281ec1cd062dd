"""Simulation cost per frame of every reference scene at full size.

Prints, per scene at a 1024×768 projector and 640×480 camera (per view): the one-off
build time (ray tracing and the effects' transport), the cost of rendering one frame
(``acquire`` of a random pattern, noise off), and the number of stored non-zeros of
the sparse parts. A direct-light-only scene must cost a small fraction of one with
inter-reflection and subsurface scattering.

    .venv/bin/python benchmarks/bench_sim.py [--scenes box cylinder ...] [--frames 5]
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np

from rig.sim.build import build_rig
from rig.sim.scene import load_scene, scene_names


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", nargs="*", default=scene_names())
    ap.add_argument("--projector", default="768x1024", help="HxW (default 768x1024)")
    ap.add_argument("--camera", default="480x640", help="HxW per view (default 480x640)")
    ap.add_argument("--frames", type=int, default=5)
    args = ap.parse_args()
    proj = tuple(int(v) for v in args.projector.split("x"))
    cam = tuple(int(v) for v in args.camera.split("x"))
    rng = np.random.default_rng(0)
    print(f"projector {proj[1]}x{proj[0]}, camera {cam[1]}x{cam[0]} per view, {args.frames} frames each")
    print(f"{'scene':14s} {'effects':42s} {'views':>5s} {'build s':>8s} {'ms/frame':>9s} {'peak RSS GB':>11s}")
    for name in args.scenes:
        # the mirror array's camera size is per view: its 480×640 sensor holds 16 views
        scene = load_scene(name, projector=proj, camera=cam if name != "mirror-array" else (cam[0] // 4, cam[1] // 4))
        t0 = time.perf_counter()
        rig = build_rig(scene, position=0 if scene.moving is not None else None, ideal=True)
        build_s = time.perf_counter() - t0
        pats = [rng.random(proj).astype(np.float32) for _ in range(args.frames)]
        rig.acquire(pats[0])
        t0 = time.perf_counter()
        for p in pats:
            rig.acquire(p)
        per_frame = (time.perf_counter() - t0) / args.frames * 1e3
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
        eff = ",".join(sorted(scene.effects))
        print(f"{name:14s} {eff:42s} {len(rig.camera_shapes):5d} {build_s:8.1f} {per_frame:9.1f} {rss:11.2f}", flush=True)
        detail = ", ".join(f"{k} {v:.1f} s" for k, v in rig.build_timings.items())
        print(f"{'':14s}   build: {detail}", flush=True)
        del rig


if __name__ == "__main__":
    main()
