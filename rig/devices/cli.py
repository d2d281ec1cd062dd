"""``reflectance6d devices``: check a real rig and calibrate it radiometrically.

    reflectance6d devices displays                 monitors SDL sees (pick the projector's index)
    reflectance6d devices check RIG.yaml           open every device, print control reports,
                                                   latency, black/white levels; --json for data
    reflectance6d devices latency RIG.yaml         flash patterns, print the measured latency
    reflectance6d devices response RIG.yaml --out cam0.npz --exposures 0.001,0.002,...
                                                   camera response curve (Debevec/Robertson)
    reflectance6d devices gamma RIG.yaml --out projector.npz
                                                   projector response (gamma), to invert

The files written by ``response`` and ``gamma`` go into the rig config as a camera's
or the projector's ``response``. Heavy imports happen inside the handlers.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser("devices", help="check a real rig; measure latency, camera response, projector gamma",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="devices_command", metavar="ACTION", required=True)

    d = sub.add_parser("displays", help="list the monitors SDL sees")
    d.add_argument("--x11-display", default=None, help="X display such as :0 (default: $DISPLAY)")
    d.set_defaults(handler=_displays)

    c = sub.add_parser("check", help="open every device of a rig config and report")
    c.add_argument("config")
    c.add_argument("--json", action="store_true", help="print the report as JSON")
    c.set_defaults(handler=_check)

    lat = sub.add_parser("latency", help="measure display-to-capture latency by flashing")
    lat.add_argument("config")
    lat.add_argument("--camera", type=int, default=0)
    lat.add_argument("--flashes", type=int, default=8)
    lat.add_argument("--settle-s", type=float, default=1.0)
    lat.set_defaults(handler=_latency)

    r = sub.add_parser("response", help="calibrate a camera's response curve from an exposure series")
    r.add_argument("config")
    r.add_argument("--camera", type=int, default=0)
    r.add_argument("--exposures", required=True, help="comma-separated seconds, e.g. 0.001,0.002,0.004,...")
    r.add_argument("--pattern", type=float, default=1.0, help="uniform projector value shown meanwhile")
    r.add_argument("--method", choices=["debevec", "robertson"], default="debevec")
    r.add_argument("--out", required=True, help="output .npz")
    r.set_defaults(handler=_response)

    g = sub.add_parser("gamma", help="measure the projector's response (gamma)")
    g.add_argument("config")
    g.add_argument("--levels", type=int, default=17)
    g.add_argument("--out", required=True, help="output .npz")
    g.set_defaults(handler=_gamma)


def _displays(args) -> int:
    from .display import list_displays

    for d in list_displays(x11_display=args.x11_display):
        print(f"display {d['index']}: {d['width']}×{d['height']}")
    return 0


def _check(args) -> int:
    from .config import open_rig
    from .radiometry import measure_run_levels

    with open_rig(args.config) as rig:
        levels = measure_run_levels(rig.device_rig)
        report = {**rig.metadata(), "levels": levels.to_dict(), "noise_sigma": rig.noise_sigma()}
    if args.json:
        json.dump(report, sys.stdout, indent=2, default=str)
        print()
        return 0
    print(f"rig {report['rig']}: projector {report['projector']['backend']} {report['projector']['shape']}")
    for k, cam in enumerate(report["cameras"]):
        print(f"camera {k}: {cam.get('backend')} shape {cam.get('shape')} saturation {cam.get('saturation_dn')}")
        for name, rep in cam.get("controls", {}).items():
            print(f"    {name:15s} {rep['state']:12s} {rep['detail']}")
    if report["latency"]:
        print(f"latency: {report['latency']['latency_s']:.4f} s (samples {report['latency']['samples_s']})")
    print(f"levels: {report['levels']}")
    print(f"noise sigma: {report['noise_sigma']}")
    return 0


def _latency(args) -> int:
    from .config import open_rig
    from .sync import measure_latency

    with open_rig(args.config) as rig:
        res = measure_latency(rig.projector, rig.cameras[args.camera], flashes=args.flashes, settle_s=args.settle_s)
    print(json.dumps(res.to_dict(), indent=2))
    return 0


def _without_responses(cfg, *, projector: bool, cameras: bool):
    proj = {**cfg.projector, "response": None} if projector else cfg.projector
    cams = tuple({**c, "response": None} for c in cfg.cameras) if cameras else cfg.cameras
    return dataclasses.replace(cfg, projector=proj, cameras=cams)


def _response(args) -> int:
    import numpy as np

    from reflectance6d.errors import ConfigError

    from .config import load_rig_config, open_rig
    from .radiometry import calibrate_response

    try:
        times = [float(t) for t in args.exposures.split(",") if t.strip()]
    except ValueError:
        raise ConfigError(f"--exposures={args.exposures!r} must be comma-separated seconds") from None
    cfg = _without_responses(load_rig_config(args.config), projector=False, cameras=True)
    with open_rig(cfg) as rig:
        cam = rig.cameras[args.camera]
        # through the synchronised projector, so the frames wait for the pattern
        rig.device_rig.projector.show(np.full(tuple(rig.projector_shape) + (rig.channels,), args.pattern, np.float32))
        frames = []
        for t in times:
            cam.set_exposure(t)
            frames.append(cam.capture())
            print(f"exposure {cam.exposure_s:.6g} s: median {np.median(frames[-1]):.1f} DN", file=sys.stderr)
        curve = calibrate_response(frames, [float(t) for t in times], method=args.method)
    curve.save(args.out)
    print(f"wrote {args.out}: {curve.levels} levels × {curve.channels} channel(s), {curve.method}")
    return 0


def _gamma(args) -> int:
    from .config import load_rig_config, open_rig
    from .radiometry import measure_projector_response

    cfg = _without_responses(load_rig_config(args.config), projector=True, cameras=False)
    with open_rig(cfg) as rig:
        pr = measure_projector_response(rig.device_rig, levels=args.levels)
    pr.save(args.out)
    print(f"wrote {args.out}: gamma ≈ {pr.gamma:.3f}; response {pr.response[:, 0].round(4).tolist()}")
    return 0
