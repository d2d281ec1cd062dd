"""``reflectance6d calibrate board|intrinsics|array|colmap|projector|mirrors|handeye|gantry``.

Thin argument parsing over :mod:`calibration.workflows`; see docs/calibration.md for
how to calibrate each rig kind. Heavy imports happen inside the handlers.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["register"]

_LENS_HELP = "mrcal lens model (default LENSMODEL_OPENCV8, fit for real lenses; LENSMODEL_PINHOLE for ideal simulations)"


def _size(text: str) -> tuple[int, int]:
    try:
        a, b = text.lower().split("x")
        w, h = int(a), int(b)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a size like 1024x768") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: width and height must be positive")
    return w, h


def _common(p: argparse.ArgumentParser, *, out_required: bool = True) -> None:
    p.add_argument("--out-dir", type=Path, required=out_required, help="directory for the models, calibration.json and the report")
    p.add_argument("--report-dir", type=Path, default=None, help="report directory (default OUT_DIR/report)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def _board_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--board", type=Path, required=True, help="board spec YAML written by `calibrate board`")


def _skip_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--skip-empty", action="store_true", help="drop images in which no corners are found (default: error naming the image)")


def _intrinsics_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--lensmodel", default="LENSMODEL_OPENCV8", help=_LENS_HELP)
    p.add_argument("--focal-px", type=float, default=None, help="seed focal length in pixels (default: estimated from the boards)")
    p.add_argument("--no-warp", action="store_true", help="do not fit the board's warp (calobject_warp)")
    p.add_argument("--no-outlier-rejection", action="store_true", help="keep every corner")
    p.add_argument("--min-views", type=int, default=5, help="fewest usable board views per camera (default 5)")


def _settings(args):
    from calibration.intrinsics import IntrinsicsSettings

    return IntrinsicsSettings(
        lensmodel=args.lensmodel, focal_estimate_px=args.focal_px, optimize_warp=not args.no_warp,
        outlier_rejection=not args.no_outlier_rejection, min_views=args.min_views,
    )


def _print_summary(title: str, summary: dict, keys) -> None:
    print(title)
    for k in keys:
        if k in summary:
            v = summary[k]
            print(f"  {k}: {v:.4g}" if isinstance(v, float) else f"  {k}: {v}")


# -- handlers -------------------------------------------------------------------------


def _board(args) -> int:
    from calibration.boards import BoardImage, BoardSpec
    from calibration.workflows import write_board

    sx, sy = args.squares
    board = BoardSpec(kind=args.kind, squares_x=sx, squares_y=sy, square_m=args.square_m,
                      marker_m=args.marker_m if args.marker_m is not None else 0.75 * args.square_m,
                      dictionary=args.dictionary, image=BoardImage(args.px_per_square, args.margin_px))
    s = write_board(board, args.out, args.spec)
    print(f"board image {s['image']} ({s['pixels'][0]}x{s['pixels'][1]} px), spec {s['spec']}")
    print(f"print at {s['print_dpi']:.1f} dpi: {s['print_size_mm'][0]:.1f} x {s['print_size_mm'][1]:.1f} mm, "
          f"{s['corners'][0]}x{s['corners'][1]} inner corners; measure a square and fix square_m in the spec if it differs")
    return 0


def _intrinsics(args) -> int:
    from calibration.workflows import run_cameras

    s = run_cameras(args.board, [(args.name, args.images)], args.out_dir, settings=_settings(args), world="cam0",
                    skip_empty=args.skip_empty, report_dir=args.report_dir, show_progress=not args.quiet)
    cam = s["cameras"][args.name]
    print(f"{args.name}: RMS {s['rms_px']:.3f} px over {cam['views']} views; intrinsics {[round(v, 4) for v in cam['intrinsics']]}")
    print(f"wrote {cam['model']}")
    return 0


def _array(args) -> int:
    from calibration.workflows import run_cameras

    cams = []
    for d in args.camera_dirs:
        name, _, path = d.partition("=")
        if not path:
            path, name = name, Path(name).name
        cams.append((name, [path]))
    s = run_cameras(args.board, cams, args.out_dir, settings=_settings(args), world=args.world, world_frame=args.world_frame,
                    skip_empty=args.skip_empty, report_dir=args.report_dir, show_progress=not args.quiet)
    print(f"RMS {s['rms_px']:.3f} px; world = {s['world']} {s['world_frame'] or ''}")
    for name, c in s["cameras"].items():
        print(f"  {name}: {c['views']} views, RMS {c['rms_px']:.3f} px, centre {[round(v, 4) for v in c['center_in_world_m']]} m")
    return 0


def _colmap(args) -> int:
    from calibration.workflows import run_colmap

    s = run_colmap(args.models, args.images, args.out_dir, reference=args.reference, report_dir=args.report_dir,
                   show_progress=not args.quiet)
    print(f"COLMAP registered {s['registered']}/{s['images']} images, {s['points3d']} points, "
          f"mean reprojection {s['mean_reprojection_px']:.3f} px, scale {s['scale']:.5g}")
    for name, c in s["agreement"].items():
        print(f"  {name}: rotation {c['rotation_deg']:.4f} deg, centre {c['center_mm']:.2f} mm from mrcal")
    return 0


def _projector(args) -> int:
    from calibration.workflows import run_projector, write_patterns

    if args.write_patterns is not None:
        n = write_patterns(args.write_patterns, args.projector_size)
        print(f"wrote {n} patterns to {args.write_patterns} (000 white, 001 black, then Gray codes with inverses)")
        return 0
    if args.out_dir is None or args.board is None or not args.pose_dirs:
        print("calibrate projector: --board, --out-dir and POSE_DIRS are required (or --write-patterns)", file=sys.stderr)
        return 2
    s = run_projector(args.board, args.pose_dirs, args.projector_size, args.out_dir, camera=args.camera,
                      lensmodel=args.lensmodel, threshold=args.threshold,
                      window_px=args.window_px, report_dir=args.report_dir, show_progress=not args.quiet)
    print(f"projector: RMS {s['rms_px']['projector']:.3f} px, camera RMS {s['rms_px']['camera']:.3f} px over {s['poses']} poses")
    print(f"  projector intrinsics {[round(v, 3) for v in s['projector_intrinsics']]}")
    print(f"  projector centre in camera frame {[round(v, 4) for v in s['projector_center_in_camera_m']]} m")
    return 0


def _mirrors(args) -> int:
    from calibration.workflows import run_mirrors

    s = run_mirrors(args.board, args.camera, args.layout, args.images, args.out_dir, skip_empty=args.skip_empty,
                    report_dir=args.report_dir, show_progress=not args.quiet)
    print(f"{len(s['mirrors'])} mirrors, RMS {s['rms_px']:.3f} px over {s['images']} images")
    for name, m in s["mirrors"].items():
        print(f"  {name}: normal {[round(v, 5) for v in m['normal_in_camera']]}, d {m['d_m']:.5f} m, {m['views']} views")
    return 0


def _handeye(args) -> int:
    from calibration.workflows import run_handeye

    s = run_handeye(args.board, args.images, args.robot_poses, args.out_dir, camera=args.camera, method=args.method,
                    world=args.world, lensmodel=args.lensmodel, skip_empty=args.skip_empty,
                    report_dir=args.report_dir, show_progress=not args.quiet)
    print(f"hand-eye ({s['method']} + refinement) from {s['stations']} stations: RMS {s['rms_px']:.3f} px")
    print(f"  tcp_from_cam translation {[round(v, 5) for v in s['tcp_from_cam'][0:3]]} ... see {s['result']}")
    return 0


def _gantry(args) -> int:
    from calibration.workflows import run_gantry

    s = run_gantry(args.board, args.images, args.gantry_poses, args.out_dir, camera=args.camera, lensmodel=args.lensmodel,
                   skip_empty=args.skip_empty, report_dir=args.report_dir, show_progress=not args.quiet)
    print(f"gantry from {s['stations']} stations: RMS {s['rms_px']:.3f} px, centre fit RMS {s['center_fit_rms_mm']:.3f} mm")
    print(f"  axis scales {[round(v, 6) for v in s['axis_scale']]}, axis angles (deg) {[round(v, 4) for v in s['axis_angles_deg']]}")
    return 0


# -- parser ---------------------------------------------------------------------------


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "calibrate", help="calibrate cameras, camera arrays, projectors, mirror arrays, robot and gantry rigs",
        description="Calibration of every rig kind with mrcal, OpenCV and COLMAP. See docs/calibration.md.",
    )
    sub = p.add_subparsers(dest="calibrate_command", metavar="KIND", required=True)

    b = sub.add_parser("board", help="write a printable ChArUco or chessboard image and its spec file",
                       description="Write a printable calibration board (PNG) and its spec (YAML) used by every other subcommand.")
    b.add_argument("--kind", choices=("charuco", "chessboard"), default="charuco")
    b.add_argument("--squares", type=_size, default=(10, 7), help="squares along x and y, e.g. 10x7 (default)")
    b.add_argument("--square-m", type=float, default=0.03, help="square side in metres (default 0.03)")
    b.add_argument("--marker-m", type=float, default=None, help="ArUco marker side in metres (default 0.75 × square)")
    b.add_argument("--dictionary", default="DICT_5X5_100", help="OpenCV ArUco dictionary (default DICT_5X5_100)")
    b.add_argument("--px-per-square", type=int, default=100, help="image pixels per square (default 100)")
    b.add_argument("--margin-px", type=int, default=50, help="white margin in pixels (default 50)")
    b.add_argument("--out", type=Path, required=True, help="PNG to write")
    b.add_argument("--spec", type=Path, default=None, help="spec YAML to write (default: OUT with .yaml)")
    b.set_defaults(handler=_board)

    i = sub.add_parser("intrinsics", help="one camera's intrinsics from board images (mrcal)",
                       description="Calibrate one camera from images of the board (mrcal). Writes NAME.cameramodel "
                                   "(optimisation inputs embedded), calibration.json and a report with residual and "
                                   "uncertainty plots. The world frame is the camera frame.")
    _board_arg(i)
    i.add_argument("images", nargs="+", help="board images: files, directories or glob patterns")
    i.add_argument("--name", default="camera", help="camera name (file name of the model; default 'camera')")
    _intrinsics_args(i)
    _skip_arg(i)
    _common(i)
    i.set_defaults(handler=_intrinsics)

    a = sub.add_parser("array", help="a camera array's intrinsics and extrinsics jointly (mrcal)",
                       description="Calibrate a camera array jointly (mrcal). One directory of board images per camera; "
                                   "images with the same file name were taken at the same instant (one board pose). "
                                   "Writes one .cameramodel per camera with cam_from_world, calibration.json and a report.")
    _board_arg(a)
    a.add_argument("camera_dirs", nargs="+", metavar="[NAME=]DIR", help="per camera: a directory of images (name = directory name)")
    a.add_argument("--world", choices=("board", "cam0"), default="board",
                   help="world frame: the board in the reference frame (default) or the first camera")
    a.add_argument("--world-frame", default=None, help="image name whose board pose is the world (default: camera 0's first)")
    _intrinsics_args(a)
    _skip_arg(a)
    _common(a)
    a.set_defaults(handler=_array)

    c = sub.add_parser("colmap", help="camera-array poses by COLMAP SfM with mrcal intrinsics fixed",
                       description="Structure from motion (pycolmap) on one scene image per camera, with each camera's mrcal "
                                   "intrinsics held fixed; the result is aligned and scaled to the mrcal world frame and its "
                                   "agreement with the mrcal extrinsics is reported.")
    c.add_argument("images", nargs="+", help="scene images, one per camera, named like the models (cam0.png ↔ cam0.cameramodel)")
    c.add_argument("--models", nargs="+", required=True, type=Path, help=".cameramodel files (from `calibrate array`)")
    c.add_argument("--reference", action="append", default=None,
                   help="camera whose mrcal pose anchors the alignment (repeatable; default: every model whose pose is not the identity)")
    _common(c)
    c.set_defaults(handler=_colmap)

    pr = sub.add_parser("projector", help="projector intrinsics and projector-camera extrinsics from Gray codes",
                        description="Projector calibration (Moreno & Taubin): per board pose a directory of camera images of "
                                    "the patterns written by --write-patterns (same file names). The Gray codes are decoded, "
                                    "local homographies give sub-pixel projector corners, and camera and projector (an inverse "
                                    "camera) are solved jointly with mrcal.")
    pr.add_argument("pose_dirs", nargs="*", type=Path, help="one directory per board pose with the captured pattern images")
    pr.add_argument("--projector-size", type=_size, required=True, help="projector resolution WxH, e.g. 1024x768")
    pr.add_argument("--write-patterns", type=Path, default=None, help="write the patterns to show into this directory and exit")
    pr.add_argument("--board", type=Path, default=None, help="board spec YAML")
    pr.add_argument("--camera", type=Path, default=None,
                    help="camera .cameramodel: seeds the camera (intrinsics are re-solved jointly) and gives the world frame")
    pr.add_argument("--lensmodel", default="LENSMODEL_OPENCV8", help="lens model of camera and projector (mrcal solves one model for both; default LENSMODEL_OPENCV8)")
    pr.add_argument("--threshold", type=float, default=0.02, help="least |pattern − inverse| that decodes a bit (image units, default 0.02)")
    pr.add_argument("--window-px", type=int, default=25, help="half-size of the local homography window (camera px, default 25)")
    _common(pr, out_required=False)
    pr.set_defaults(handler=_projector)

    m = sub.add_parser("mirrors", help="planar mirror array: each mirror's plane and its virtual camera",
                       description="Mirror planes from board images seen directly and through each mirror (detected in the "
                                   "flipped image). The layout YAML gives pixel rectangles: direct: [x0, y0, x1, y1] and "
                                   "mirrors: {name: [x0, y0, x1, y1], ...}. Writes mirrors.yaml, one proper virtual .cameramodel "
                                   "per mirror (it images the horizontally flipped crop) and a report.")
    _board_arg(m)
    m.add_argument("images", nargs="+", help="board images")
    m.add_argument("--camera", type=Path, required=True, help="the real camera's .cameramodel (intrinsics)")
    m.add_argument("--layout", type=Path, required=True, help="YAML with the direct and mirror pixel rectangles")
    _skip_arg(m)
    _common(m)
    m.set_defaults(handler=_mirrors)

    h = sub.add_parser("handeye", help="robot-mounted camera: tcp_from_cam and base_from_board",
                       description="Hand-eye calibration from board images and the robot's TCP poses as ur-rtde reports them "
                                   "(getActualTCPPose = base_from_tcp, [x, y, z, rx, ry, rz], metres and axis-angle). Pose file: "
                                   "CSV lines `image, x, y, z, rx, ry, rz` or YAML {image: [x, y, z, rx, ry, rz]}. Degenerate "
                                   "motion sets are refused with the motions to add. OpenCV's method seeds a joint refinement.")
    _board_arg(h)
    h.add_argument("images", nargs="+", help="board images, one per station")
    h.add_argument("--robot-poses", type=Path, required=True, help="CSV or YAML of TCP poses by image name")
    h.add_argument("--camera", type=Path, default=None, help="camera .cameramodel (default: calibrate intrinsics from these images)")
    h.add_argument("--lensmodel", default="LENSMODEL_OPENCV8", help="lens model when no --camera is given")
    h.add_argument("--method", default="PARK", choices=("TSAI", "PARK", "HORAUD", "ANDREFF", "DANIILIDIS"), help="OpenCV hand-eye method for the seed")
    h.add_argument("--world", choices=("base", "board"), default="base", help="world frame of the station models (default base)")
    _skip_arg(h)
    _common(h)
    h.set_defaults(handler=_handeye)

    g = sub.add_parser("gantry", help="gantry-moved camera: axis model C(p) = C0 + A p",
                       description="Gantry calibration from board images and axis readings (CSV `image, x, y, z` in metres or "
                                   "YAML {image: [x, y, z]}): camera centre C(p) = C0 + A p in the board frame, constant "
                                   "orientation; A holds the axis directions, scales and skew.")
    _board_arg(g)
    g.add_argument("images", nargs="+", help="board images, one per station")
    g.add_argument("--gantry-poses", type=Path, required=True, help="CSV or YAML of axis positions by image name")
    g.add_argument("--camera", type=Path, default=None, help="camera .cameramodel (default: calibrate intrinsics from these images)")
    g.add_argument("--lensmodel", default="LENSMODEL_OPENCV8", help="lens model when no --camera is given")
    _skip_arg(g)
    _common(g)
    g.set_defaults(handler=_gantry)
