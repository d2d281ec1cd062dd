"""``reflectance6d relight FIELD --out IMAGE.exr LIGHT``: relight a captured field.

Lights (exactly one):

    --area [KEY ...] [--weights W ...]   uniform light over views (default: every view)
    --point KEY --aim X,Y [--radius PX]  a spot in one view's pattern, aimed at a camera pixel
    --point KEY --direction DX,DY,DZ --cone DEG
                                         a cone of directions (world frame), via the stored calibration
    --matte KEY=IMAGE                    an EXR/PNG at the view's camera resolution as its pattern
    --light-field PATH                   one pattern per view: a folder of images named P_V.exr
                                         (or P.exr for view 0, or pNNNNNN-vVVV.exr), or a Zarr array
                                         (n_views, Hc, Wc[, C]) in the field's key order
    --primal PATTERN                     a projector pattern: writes every view's camera image
                                         (OUT_pP_vV.exr)

A KEY is ``P`` (view 0) or ``P:V``. The dual image (projector viewpoint) is written as
linear float32 OpenEXR plus a tone-mapped PNG preview beside it. Every input is checked
before any work, and outputs are written to temporary names and renamed, so an error
leaves nothing behind. ``--executor`` picks where the work runs (threads, processes,
dask-local:N, dask:tcp://host:port; see :mod:`reflectance6d.executors`).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

__all__ = ["register", "run_relight", "load_light_field"]

_IMAGE_SUFFIXES = (".exr", ".png", ".tif", ".tiff")
_NAME_RE = re.compile(r"^p?(\d+)(?:[_:-]v?(\d+))?$")


def _triple(text: str):
    import argparse

    try:
        v = [float(t) for t in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 3:
        raise argparse.ArgumentTypeError(f"{text!r} is not DX,DY,DZ (three numbers)")
    return v


def _pair(text: str):
    import argparse

    try:
        v = [float(t) for t in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 2:
        raise argparse.ArgumentTypeError(f"{text!r} is not X,Y (two numbers)")
    return v


def register(sub) -> None:
    p = sub.add_parser("relight", help="relight a field: area, point, matte, 4D light field or primal",
                       description="Relight a captured field from the projector's viewpoint (dual) with an "
                       "area light, a point light with directional control, a matte, or an arbitrary 4D light "
                       "field; or render every view under a projector pattern (primal). Writes OpenEXR plus a "
                       "PNG preview.")
    p.add_argument("field", type=Path, help="the field store (a .r6d directory)")
    p.add_argument("--out", type=Path, required=True, help="output .exr (a .png preview is written beside it)")
    light = p.add_mutually_exclusive_group(required=True)
    light.add_argument("--area", nargs="*", metavar="KEY", help="area light over these views (none listed: all)")
    light.add_argument("--point", metavar="KEY", help="point light at this view")
    light.add_argument("--matte", metavar="KEY=IMAGE", help="this view lit by an image at camera resolution")
    light.add_argument("--light-field", type=Path, metavar="PATH", help="folder of per-view images or a Zarr array")
    light.add_argument("--primal", type=Path, metavar="PATTERN", help="projector pattern image: render every view")
    p.add_argument("--weights", nargs="+", type=float, metavar="W", help="--area: one weight per listed view")
    p.add_argument("--aim", type=_pair, metavar="X,Y", help="--point: camera pixel the spot is centred on")
    p.add_argument("--radius", type=float, default=8.0, metavar="PX", help="--point --aim: spot radius (default 8)")
    p.add_argument("--direction", type=_triple, metavar="DX,DY,DZ", help="--point: central direction (world frame)")
    p.add_argument("--cone", type=float, metavar="DEG", help="--point --direction: cone half angle in degrees")
    p.add_argument("--allow-missing", action="store_true", help="--light-field: views without a pattern are dark")
    p.add_argument("--intensity", type=float, default=1.0, help="scale of the light (default 1)")
    p.add_argument("--upsample", choices=["bicubic", "box"], default="bicubic",
                   help="upsampling of coarse levels (default bicubic, as in the seed; box keeps block energy)")
    p.add_argument("--executor", default="threads", help="serial, threads[:N], processes[:N], dask-local[:N], dask:ADDR")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(handler=run_relight)


def load_light_field(path: Path, keys, *, allow_missing: bool = False):
    """A light field from a folder of per-view images or a Zarr array → mapping or array.

    Folder file names: ``P_V.ext``, ``P.ext`` (view 0) or ``pNNNNNN-vVVV.ext``, ext one
    of .exr .png .tif .tiff. Every view of the field needs a file unless ``allow_missing``.
    """
    import numpy as np

    from reflectance6d.errors import ConfigError, ShapeError, StoreError
    from reflectance6d.store_layout import ViewKey

    path = Path(path)
    if not path.exists():
        raise StoreError(f"light field {str(path)!r} does not exist")
    if (path / "zarr.json").is_file():
        import zarr

        try:
            arr = zarr.open_array(str(path), mode="r")
        except Exception as exc:  # noqa: BLE001 - re-raised with the path
            raise ShapeError(f"light field {str(path)!r} is a Zarr group, not an array (n_views, Hc, Wc[, C]): {exc}") from exc
        if arr.ndim not in (3, 4) or arr.shape[0] != len(keys):
            raise ShapeError(f"light field array {str(path)!r} has shape {arr.shape}; the field has {len(keys)} "
                             "views, so it must be (n_views, Hc, Wc[, C]) in key order")
        return np.asarray(arr[...])
    if not path.is_dir():
        raise ConfigError(f"light field {str(path)!r} is neither a folder of images nor a Zarr array")
    known = set(keys)
    found: dict = {}
    for f in sorted(path.iterdir()):
        if f.suffix.lower() not in _IMAGE_SUFFIXES:
            continue
        m = _NAME_RE.match(f.stem)
        if not m:
            raise ConfigError(f"light field file {f.name!r}: name it P_V{f.suffix} (position, view), e.g. 3_0{f.suffix}")
        key = ViewKey(int(m.group(1)), int(m.group(2) or 0))
        if key not in known:
            raise StoreError(f"light field file {f.name!r} is for view {key}, which the field does not have")
        if key in found:
            raise ConfigError(f"light field has two files for view {key}: {found[key].name} and {f.name}")
        found[key] = f
    if not found:
        raise ShapeError(f"light field folder {str(path)!r} has no images (.exr, .png, .tif)")
    missing = [str(k) for k in keys if k not in found]
    if missing and not allow_missing:
        raise ShapeError(f"light field {str(path)!r} has {len(found)} patterns for {len(keys)} views; missing "
                         f"{', '.join(missing[:8])}{' ...' if len(missing) > 8 else ''} (or pass --allow-missing)")
    return {k: _read(f, 'light field image') for k, f in found.items()}


def _read(path: Path, what: str):
    from reflectance6d.errors import ConfigError
    from reflectance6d.images import read_image

    if not Path(path).is_file():
        raise ConfigError(f"{what} {str(path)!r} does not exist")
    return read_image(path)


def _write_outputs(out: Path, image) -> list[Path]:
    import cv2

    from reflectance6d.images import tonemap, write_exr

    if out.suffix.lower() != ".exr":
        out = out.with_suffix(".exr")
    out.parent.mkdir(parents=True, exist_ok=True)
    write_exr(out, image)
    png = out.with_suffix(".png")
    t = tonemap(image)
    tmp = png.with_name(png.stem + ".partial.png")
    if not cv2.imwrite(str(tmp), t[:, :, ::-1] if t.shape[2] == 3 else t):
        raise OSError(f"could not write PNG {str(png)!r}")
    os.replace(tmp, png)
    return [out, png]


def run_relight(args) -> int:
    import numpy as np

    from reflectance6d import relight
    from reflectance6d.errors import ConfigError
    from reflectance6d.store import FieldStore
    from reflectance6d.store_layout import parse_key

    store = FieldStore.open(args.field, "r")
    keys = store.keys()
    if not keys:
        raise ConfigError(f"field {str(args.field)!r} has no committed positions to relight")
    progress = not args.quiet
    common = dict(upsample=args.upsample, executor=args.executor, progress=progress)
    if args.primal is not None:
        pattern = _read(args.primal, "projector pattern") * args.intensity
        images = relight.primal(store, pattern, executor=args.executor, progress=progress)
        written = []
        for k, img in images.items():
            written += _write_outputs(args.out.with_name(f"{args.out.stem}_p{k.position}_v{k.view}.exr"), img)
    else:
        if args.area is not None:
            sel = [parse_key(k) for k in args.area] or keys
            if args.weights is not None and len(args.weights) != len(sel):
                raise ConfigError(f"--weights has {len(args.weights)} values for {len(sel)} views")
            w = args.weights or [1.0] * len(sel)
            image = relight.area_light(store, {k: wk * args.intensity for k, wk in zip(sel, w)}, **common)
        elif args.point is not None:
            if args.aim is not None and args.direction is not None:
                raise ConfigError("give --aim or --direction, not both")
            if args.direction is not None and args.cone is None:
                raise ConfigError("--direction needs --cone DEG (the half angle)")
            image = relight.point_light(
                store, parse_key(args.point), aim=args.aim, radius_px=args.radius, direction_in_world=args.direction,
                half_angle_rad=None if args.cone is None else float(np.radians(args.cone)), intensity=args.intensity,
                **common)
        elif args.matte is not None:
            if "=" not in args.matte:
                raise ConfigError(f"--matte {args.matte!r} is not KEY=IMAGE (e.g. 0:3=matte.exr)")
            key, image_path = args.matte.split("=", 1)
            image = relight.matte(store, parse_key(key), _read(Path(image_path), "matte") * args.intensity, **common)
        else:
            lf = load_light_field(args.light_field, keys, allow_missing=args.allow_missing)
            if isinstance(lf, dict):
                lf = {k: v * args.intensity for k, v in lf.items()}
            else:
                lf = lf * args.intensity
            image = relight.dual(store, lf, **common)
        written = _write_outputs(args.out, image)
    for w in written:
        print(f"wrote {w}")
    return 0
