"""``reflectance6d demo``: simulate a scene, capture it, write its primal and dual images."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["register", "run_demo", "parse_hw"]


def parse_hw(text: str) -> tuple[int, int]:
    """'48x64' → (48, 64) (height × width)."""
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r} is not HEIGHTxWIDTH (e.g. 48x64)") from exc
    if h < 1 or w < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: height and width must be positive")
    return h, w


def register(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="simulate the box scene, capture it by brute force and write primal/dual images",
        description="Simulate a reference scene (default: box, diffuse inter-reflection), capture its "
        "transport by brute force through the plan/observe loop, and write the primal image (floodlit "
        "projector) and the dual image (floodlit camera, seen from the projector) as PNG and OpenEXR; "
        "then store the transport as a Zarr field (OUT/field.r6d) and relight the dual image from the field.",
    )
    p.add_argument("--scene", default="box", help="reference scene name or YAML path (default: box)")
    p.add_argument("--projector", type=parse_hw, default=(40, 40), metavar="HxW", help="projector resolution (default 40x40)")
    p.add_argument("--camera", type=parse_hw, default=(60, 80), metavar="HxW", help="camera resolution (default 60x80)")
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(handler=run_demo)


def run_demo(args) -> int:
    import time

    import numpy as np

    from capture.plan import capture
    from reflectance6d.images import write_exr, write_png_preview
    from reflectance6d.progress import Progress
    from rig.sim.build import build_rig
    from rig.sim.scene import load_scene

    t_start = time.perf_counter()
    scene = load_scene(args.scene, projector=args.projector, camera=args.camera)
    if scene.moving is not None:
        rig = build_rig(scene, position=0)
    else:
        rig = build_rig(scene)
    n_frames = args.projector[0] * args.projector[1]
    print(f"scene {scene.name!r}: {scene.description}")
    print(f"  effects {sorted(scene.effects)}, projector {rig.projector_shape}, cameras {list(rig.camera_shapes)}")
    with Progress("brute-force capture", n_frames, enabled=not args.quiet) as bar:
        result = capture(rig, "brute-force", {"threshold": 0.0}, progress=lambda k, plan: bar.update(k))
    truth = rig.ground_truth()
    args.out.mkdir(parents=True, exist_ok=True)
    written = []
    for k, (t, gt) in enumerate(zip(result.transports, truth)):
        primal = t.primal(np.ones(rig.projector_shape))
        dual = t.dual(np.ones(t.camera_shape), upsample="box")
        full, ref = t.to_full(), gt.to_full()
        err = max(float(abs(full.channel(c).astype(np.float64) - ref.channel(c)).max()) for c in range(full.channels))
        rel = float(np.linalg.norm(dual - gt.dual(np.ones(t.camera_shape), upsample="box")) / max(np.linalg.norm(dual), 1e-300))
        tag = "" if len(result.transports) == 1 else f"_view{k:02d}"
        for name, img in ((f"primal{tag}", primal), (f"dual{tag}", dual)):
            written.append(write_exr(args.out / f"{name}.exr", img))
            written.append(write_png_preview(args.out / f"{name}.png", img))
        print(f"  view {k}: {t.nnz} non-zeros; max |T - T_true| = {err:.3g}; dual image relative error {rel:.3g}")
    print(f"captured {result.frames} frames (acquire {result.acquire_s:.1f} s, compute {result.compute_s:.1f} s)")
    written += _store_and_relight(args.out / "field.r6d", scene, result)
    for p in written:
        print(f"wrote {p}")
    print(f"demo finished in {time.perf_counter() - t_start:.1f} s")
    return 0


def _store_and_relight(path: Path, scene, result) -> list[Path]:
    """Write the capture as a one-position field, relight it from the store, compare."""
    import numpy as np

    from reflectance6d import relight
    from reflectance6d.errors import StoreError
    from reflectance6d.images import write_exr, write_png_preview
    from reflectance6d.store import FieldStore

    if path.exists():
        try:
            FieldStore.open(path)  # only ever replace a field (the previous demo's)
        except StoreError as exc:
            raise StoreError(f"{str(path)!r} exists and is not a field; move it away first ({exc})") from exc
    transports = result.transports
    calibration = {"projector": scene.projector}
    if len(scene.cameras) == len(transports):
        calibration["cameras"] = list(scene.cameras)
    store = FieldStore.create(
        path, projector_shape=transports[0].projector_shape, channels=transports[0].channels,
        meta={"scene": scene.name, "effects": sorted(scene.effects)}, overwrite=True,
    )
    store.write_position(0, transports, calibration=calibration, capture=result.metadata())
    field = FieldStore.open(path)
    lights = {key: np.ones(field.view_info(key).camera_shape) for key in field.keys()}
    from_field = relight.dual(field, lights, upsample="box")
    in_memory = sum(t.dual(np.ones(t.camera_shape), upsample="box") for t in transports)
    rel = float(np.linalg.norm(from_field - in_memory) / max(np.linalg.norm(in_memory), 1e-300))
    print(f"field {path}: {field.nbytes()} bytes for {sum(t.nnz for t in transports)} non-zeros "
          f"({field.nbytes() / max(sum(t.nnz for t in transports), 1):.2f} B each, {field.value_dtype}); "
          f"dual relit from the field vs from memory: relative difference {rel:.2g}")
    return [write_exr(path.parent / "dual_from_field.exr", from_field),
            write_png_preview(path.parent / "dual_from_field.png", from_field)]
