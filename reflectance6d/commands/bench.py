"""``reflectance6d bench accuracy``: every capture method side by side, against ground truth.

    reflectance6d bench accuracy --quick --out docs/report --readme README.md
    reflectance6d bench accuracy --scenes box bottle --methods adaptive-hierarchical cs-romp
    reflectance6d bench accuracy --transport-file rendered.npz --name my-render --quick

Without ``--quick`` the full grid runs (it prints its expected duration first and shows
progress). ``--transport-file`` scores a transport rendered or measured elsewhere (one
``.npz`` per view, see :mod:`reflectance6d.transport_file`) through every method, with
the same simulated sensor profiles as the reference scenes.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

__all__ = ["register", "run_accuracy", "build_grid"]

REGENERATE = "./run cli bench accuracy --quick --out docs/report --readme README.md"


def register(sub) -> None:
    from .demo import parse_hw

    p = sub.add_parser("bench", help="benchmarks (accuracy versus time of the capture methods)",
                       description="Benchmarks of the capture methods.")
    bsub = p.add_subparsers(dest="bench_command", metavar="BENCH", required=True)
    a = bsub.add_parser(
        "accuracy",
        help="frames, time, bytes and error against ground truth of every method on every reference scene",
        description="Capture every reference scene (or transport file) with every registered method at a few "
        "settings, score each capture against the exact transport (relative RMS of primal relighting under "
        "random illuminations, of the floodlit dual image and of an area-light relit image; captured energy), "
        "and write a Markdown report with plots. See docs/accuracy.md.",
    )
    a.add_argument("--quick", action="store_true", help="the reduced grid (a few minutes on 2 cores)")
    a.add_argument("--scenes", nargs="+", metavar="SCENE", help="reference scenes (default: all)")
    a.add_argument("--methods", nargs="+", metavar="METHOD", help="methods (default: every registered one)")
    a.add_argument("--projector", type=parse_hw, metavar="HxW", help="projector resolution (quick 24x24, full 32x32)")
    a.add_argument("--camera", type=parse_hw, metavar="HxW", help="camera resolution (quick 24x32, full 32x40)")
    a.add_argument("--positions", type=int, metavar="N", help="at most N positions of a moving camera")
    a.add_argument("--transport-file", nargs="+", type=Path, metavar="NPZ", dest="transport_files",
                   help="score transport file(s) (one per view) instead of the reference scenes")
    a.add_argument("--name", default=None, help="label of the transport-file scene (default: first file's stem)")
    a.add_argument("--seed", type=int, default=0, help="sensor-noise and test-illumination seed (default 0)")
    a.add_argument("--no-store", action="store_true", help="skip writing each capture to a field store to measure its size")
    a.add_argument("--no-sweep", action="store_true", help="skip the frames-versus-resolution sweep (Fig. 9)")
    a.add_argument("--estimate", action="store_true", help="print the expected duration and exit")
    a.add_argument("--out", type=Path, default=Path("out/bench-accuracy"), help="report folder (default out/bench-accuracy)")
    a.add_argument("--readme", type=Path, default=None,
                   help="also rewrite the generated headline block of this README (between its bench-accuracy markers)")
    a.add_argument("--quiet", action="store_true", help="no progress line")
    a.set_defaults(handler=run_accuracy)


def build_grid(args):
    """The grid the arguments ask for, filtered against the method registry."""
    import dataclasses

    from capture.plan import method_names
    from reflectance6d.accuracy.grid import SceneSpec, filter_registered, full_grid, quick_grid
    from reflectance6d.errors import ConfigError

    make = quick_grid if args.quick else full_grid
    kw = {}
    if args.projector is not None:
        kw["projector"] = args.projector
    if args.camera is not None:
        kw["camera"] = args.camera
    if args.transport_files:
        if args.scenes:
            raise ConfigError("give either --scenes or --transport-file, not both")
        for p in args.transport_files:
            if not p.is_file():
                raise ConfigError(f"transport file {str(p)!r} does not exist")
        grid = make(scenes=[], methods=args.methods)
        spec = SceneSpec(args.name or args.transport_files[0].stem,
                         transport_files=tuple(str(p) for p in args.transport_files))
        grid = dataclasses.replace(grid, scenes=(spec,))
    else:
        grid = make(scenes=args.scenes, methods=args.methods, **kw)
    if args.positions is not None:
        if args.positions < 1:
            raise ConfigError(f"--positions {args.positions} must be >= 1")
        grid = dataclasses.replace(grid, scenes=tuple(dataclasses.replace(s, positions=args.positions) for s in grid.scenes))
    if args.no_sweep or args.transport_files:
        grid = dataclasses.replace(grid, sweep=None)
    grid = dataclasses.replace(grid, seed=int(args.seed))
    return filter_registered(grid, method_names())


def run_accuracy(args) -> int:
    from reflectance6d.accuracy.report import update_readme_block, write_report
    from reflectance6d.accuracy.runner import run_grid

    grid = build_grid(args)
    if not grid.cases:
        print("bench accuracy: no registered method to run "
              f"(skipped: {', '.join(grid.skipped_methods) or 'none'})", file=sys.stderr)
        return 2
    command = "reflectance6d " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:2] == ["bench"] else ""
    if args.estimate:
        from reflectance6d.accuracy.runner import estimate_grid

        est = estimate_grid(grid)
        from reflectance6d.accuracy.progress import format_duration

        print(f"bench accuracy ({grid.name}): expected duration about {format_duration(est)}")
        return 0
    result = run_grid(grid, store=not args.no_store, progress=not args.quiet, command=command)
    regenerate = REGENERATE if (args.quick and args.out == Path("docs/report")) else (command or REGENERATE)
    written = write_report(result, args.out, regenerate=regenerate)
    ok = sum(r.ok for r in result.records)
    print(f"{ok} of {len(result.records)} cases ok; report {args.out / 'README.md'} ({len(written)} files)")
    if args.readme is not None:
        import os

        link = os.path.relpath(args.out / "README.md", args.readme.resolve().parent if args.readme.exists() else ".")
        if update_readme_block(args.readme, result, report_link=Path(link).as_posix()):
            print(f"updated the headline block of {args.readme}")
        else:
            print(f"{args.readme} has no bench-accuracy markers; left unchanged", file=sys.stderr)
    return 0
