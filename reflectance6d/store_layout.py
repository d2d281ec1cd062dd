"""Names, codecs and plain-data rules of the field store's on-disk layout.

See ``docs/field-format.md`` for the layout itself. This module holds the parts that
both the writer and the readers need: the schema version, the view key scheme, node
names, the codec chains, conversion of metadata to JSON-able plain data, and the
validation of calibration records.

Key scheme
----------
A field is a set of **views**, each addressed by ``ViewKey(position, view)``:

- ``position`` (int ≥ 0): the position grid index of a camera or mirror array, or the
  station index of a gantry or robot. A position is the unit of writing and committing.
- ``view`` (int ≥ 0): the camera (or virtual mirror camera) at that position, in the
  order the transports were given to ``write_position``. A single camera is view 0.

On disk position ``3`` is the group ``positions/p000003`` and its view ``1`` the group
``positions/p000003/v001``; level ``l`` of a view is ``.../l00``, ``.../l01``, …
(coarse → fine). On the command line a key is written ``3`` (view 0) or ``3:1``.
"""

from __future__ import annotations

import math
import re
from typing import Any, NamedTuple

import numpy as np

from .errors import ConfigError, ShapeError

__all__ = [
    "FORMAT",
    "SCHEMA_VERSION",
    "ATTRS_KEY",
    "VALUE_DTYPES",
    "COMPRESSIONS",
    "MARKER_NAME",
    "ViewKey",
    "parse_key",
    "position_name",
    "view_name",
    "level_name",
    "parse_position_name",
    "array_codecs",
    "to_plain",
    "normalise_calibration",
    "camera_model",
    "check_value_dtype",
    "check_shape2",
    "encode_values",
    "decode_values",
    "F16_TOP_EXPONENT",
]

FORMAT = "reflectance6d-field"
SCHEMA_VERSION = 1
ATTRS_KEY = "reflectance6d"  # every node keeps its attributes under this one key
VALUE_DTYPES = ("float16", "float32")
COMPRESSIONS = ("pcodec", "blosc")
MARKER_NAME = "COMMIT.json"

_POSITION_RE = re.compile(r"^p(\d{6,})$")


class ViewKey(NamedTuple):
    """One camera (or virtual view) at one position: ``(position, view)``."""

    position: int
    view: int = 0

    def __str__(self) -> str:
        return f"{self.position}:{self.view}"


def parse_key(key: "ViewKey | tuple[int, int] | int | str") -> ViewKey:
    """Accept ``ViewKey``, ``(position, view)``, ``position`` (view 0) or ``"P[:V]"``."""
    if isinstance(key, ViewKey):
        pos, view = key
    elif isinstance(key, str):
        parts = key.strip().split(":")
        if len(parts) not in (1, 2) or not all(p.strip().isdigit() for p in parts):
            raise ConfigError(f"view key {key!r} is not 'POSITION' or 'POSITION:VIEW' (non-negative integers)")
        pos, view = int(parts[0]), int(parts[1]) if len(parts) == 2 else 0
    elif isinstance(key, (tuple, list)) and len(key) == 2:
        pos, view = key
    elif isinstance(key, (int, np.integer)) and not isinstance(key, bool):
        pos, view = int(key), 0
    else:
        raise ConfigError(f"view key {key!r} is not a position, (position, view) or 'P:V'")
    for name, v in (("position", pos), ("view", view)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or int(v) < 0:
            raise ConfigError(f"{name} {v!r} in view key {key!r} must be a non-negative integer")
    return ViewKey(int(pos), int(view))


def position_name(position: int) -> str:
    return f"p{int(position):06d}"


def view_name(view: int) -> str:
    return f"v{int(view):03d}"


def level_name(level: int) -> str:
    return f"l{int(level):02d}"


def parse_position_name(name: str) -> int | None:
    """``"p000003"`` → 3; anything else → None."""
    m = _POSITION_RE.match(name)
    return int(m.group(1)) if m else None


def array_codecs(kind: str, compression: str, value_itemsize: int = 2) -> dict:
    """Keyword arguments for ``zarr.create_array`` for one of the level arrays.

    kind : "indptr" | "indices" | "data" | "tiles"
    compression : "pcodec" (smallest; codec ``numcodecs.pcodec``) or "blosc" (only
        codecs of the Zarr v3 core spec: Blosc-zstd with bit shuffle)
    Every chain ends in a CRC32C checksum, so a damaged chunk fails to decode.
    """
    from zarr.codecs import BloscCodec, Crc32cCodec, Delta, PCodec, ZstdCodec

    if compression not in COMPRESSIONS:
        raise ConfigError(f"compression {compression!r} is not one of {COMPRESSIONS}")
    crc = Crc32cCodec()
    if kind == "indptr":
        return {"filters": [Delta(dtype="<i8")], "compressors": [ZstdCodec(level=3), crc]}
    if kind == "tiles":
        return {"filters": None, "compressors": [ZstdCodec(level=3), crc]}
    if kind not in ("indices", "data"):
        raise ValueError(f"unknown array kind {kind!r}")
    if compression == "pcodec":
        return {"filters": None, "serializer": PCodec(level=8), "compressors": [crc]}
    typesize = 4 if kind == "indices" else int(value_itemsize)
    return {
        "filters": None,
        "compressors": [BloscCodec(cname="zstd", clevel=3, shuffle="bitshuffle", typesize=typesize), crc],
    }


# --------------------------------------------------------------------------- plain data


def to_plain(obj: Any, *, where: str = "metadata") -> Any:
    """Convert metadata to JSON-able plain data.

    numpy scalars and arrays become Python numbers and (nested) lists, tuples become
    lists, dataclasses become dicts; non-finite floats become the strings ``"NaN"``,
    ``"Infinity"``, ``"-Infinity"`` (the Zarr v3 convention). Anything else that JSON
    cannot hold raises ConfigError naming the path of the offending value.
    """
    import dataclasses

    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        if math.isfinite(v):
            return v
        return "NaN" if math.isnan(v) else ("Infinity" if v > 0 else "-Infinity")
    if isinstance(obj, np.ndarray):
        return to_plain(obj.tolist(), where=where)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return to_plain(dataclasses.asdict(obj), where=where)
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                raise ConfigError(f"{where}: key {k!r} is not a string (JSON keys must be strings)")
            out[k] = to_plain(v, where=f"{where}.{k}")
        return out
    if isinstance(obj, (list, tuple)):
        return [to_plain(v, where=f"{where}[{i}]") for i, v in enumerate(obj)]
    raise ConfigError(f"{where} has a value of type {type(obj).__name__} ({obj!r:.60}); only plain data can be stored")


def camera_model(
    lensmodel: str,
    intrinsics,
    a_from_world,
    shape: tuple[int, int] | None = None,
    *,
    frame: str = "cam",
) -> dict:
    """A camera (``frame="cam"``) or projector (``frame="proj"``) model as plain data.

    lensmodel : mrcal lens model name, e.g. ``"LENSMODEL_OPENCV8"``
    intrinsics : mrcal intrinsics vector
    a_from_world : (4, 4) ``cam_from_world`` or ``proj_from_world`` (metres)
    shape : (H, W) pixels; stored as mrcal's ``imagersize`` = [W, H]
    """
    d = {"lensmodel": lensmodel, "intrinsics": np.asarray(intrinsics, np.float64).tolist(),
         f"{frame}_from_world": np.asarray(a_from_world, np.float64).tolist()}
    if shape is not None:
        d["imagersize"] = [int(shape[1]), int(shape[0])]
    return d


def _model_from_object(obj: Any, frame: str) -> Any:
    """Objects with lensmodel / intrinsics / cam_from_world (/ shape) become dicts."""
    if isinstance(obj, dict) or obj is None:
        return obj
    if all(hasattr(obj, a) for a in ("lensmodel", "intrinsics", "cam_from_world")):
        return camera_model(obj.lensmodel, obj.intrinsics, obj.cam_from_world, getattr(obj, "shape", None), frame=frame)
    return obj


def _check_model(model: Any, where: str, frame: str, shape: tuple[int, int] | None) -> dict:
    if not isinstance(model, dict):
        raise ConfigError(f"{where} is {type(model).__name__}, expected a dict with lensmodel, intrinsics, {frame}_from_world")
    lens = model.get("lensmodel")
    if not isinstance(lens, str) or not lens.startswith("LENSMODEL_"):
        raise ConfigError(f"{where}.lensmodel={lens!r} is not an mrcal lens model name (LENSMODEL_...)")
    intr = model.get("intrinsics")
    if intr is None:
        raise ConfigError(f"{where} has no intrinsics")
    intr = np.asarray(intr, np.float64)
    if intr.ndim != 1 or not np.all(np.isfinite(intr)):
        raise ConfigError(f"{where}.intrinsics={intr.tolist()} must be a finite vector")
    try:
        import mrcal

        n = mrcal.lensmodel_num_params(lens)
    except ImportError:  # pragma: no cover - mrcal is a dependency; tolerate its absence
        n = None
    except Exception as exc:  # noqa: BLE001 - mrcal raises plain errors for unknown models
        raise ConfigError(f"{where}.lensmodel={lens!r} is not known to mrcal: {exc}") from exc
    if n is not None and intr.size != n:
        raise ConfigError(f"{where}.intrinsics has {intr.size} values, {lens} needs {n}")
    key = f"{frame}_from_world"
    if key in model:
        m = np.asarray(model[key], np.float64)
        if m.shape != (4, 4) or not np.all(np.isfinite(m)):
            raise ConfigError(f"{where}.{key} has shape {m.shape}, expected a finite (4, 4) matrix")
        r = m[:3, :3]
        if np.abs(r.T @ r - np.eye(3)).max() > 1e-6 or np.linalg.det(r) < 0 or np.abs(m[3] - [0, 0, 0, 1]).max() > 1e-12:
            raise ConfigError(f"{where}.{key} is not a rigid transform (rotation not orthonormal or bottom row not [0 0 0 1])")
    if shape is not None and "imagersize" in model:
        w, h = (int(v) for v in model["imagersize"])
        if (h, w) != tuple(shape):
            raise ConfigError(f"{where}.imagersize={[w, h]} disagrees with the transport's camera shape {tuple(shape)} (H, W)")
    return to_plain(model, where=where)


def normalise_calibration(calibration: Any, camera_shapes: list[tuple[int, int]]) -> dict:
    """Validate one position's calibration and return it as plain data.

    Accepted form (every part optional)::

        {"projector": {"lensmodel", "intrinsics", "proj_from_world", "imagersize"},
         "cameras": [ {"lensmodel", "intrinsics", "cam_from_world", "imagersize"}, ... one per view ],
         ...any other plain data (board residuals, mirror planes, base_from_tcp, ...)}

    ``"camera": {...}`` is accepted for a single view. Objects with ``lensmodel``,
    ``intrinsics``, ``cam_from_world`` and ``shape`` attributes (e.g. the simulator's
    ``ViewModel``) are converted.
    """
    if calibration is None:
        return {}
    if not isinstance(calibration, dict):
        raise ConfigError(f"calibration is {type(calibration).__name__}, expected a dict")
    cal = dict(calibration)
    if "camera" in cal:
        if "cameras" in cal:
            raise ConfigError("calibration has both 'camera' and 'cameras'; give one")
        cal["cameras"] = [cal.pop("camera")]
    if "cameras" in cal:
        cams = list(cal["cameras"])
        if len(cams) != len(camera_shapes):
            raise ConfigError(f"calibration has {len(cams)} camera models for {len(camera_shapes)} views")
        cal["cameras"] = [
            _check_model(_model_from_object(c, "cam"), f"calibration.cameras[{k}]", "cam", camera_shapes[k])
            for k, c in enumerate(cams)
        ]
    if "projector" in cal:
        p = _model_from_object(cal["projector"], "proj")
        if isinstance(p, dict) and "cam_from_world" in p and "proj_from_world" not in p:
            p = dict(p)
            p["proj_from_world"] = p.pop("cam_from_world")
        cal["projector"] = _check_model(p, "calibration.projector", "proj", None)
    return to_plain(cal, where="calibration")


def check_value_dtype(value_dtype: str) -> np.dtype:
    if str(value_dtype) not in VALUE_DTYPES:
        raise ConfigError(f"value_dtype {value_dtype!r} is not one of {VALUE_DTYPES}")
    return np.dtype(str(value_dtype))


def check_shape2(shape, name: str) -> tuple[int, int]:
    try:
        h, w = (int(s) for s in shape)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{name}={shape!r} is not (H, W)") from exc
    if h < 1 or w < 1:
        raise ShapeError(f"{name}={shape!r} must be positive")
    return h, w


# --------------------------------------------------------------------------- values

F16_TOP_EXPONENT = 14  # float16 values are scaled so that the largest |v| lies in [2^14, 2^15)


def encode_values(data: np.ndarray, value_dtype) -> tuple[np.ndarray, int]:
    """Values as stored: ``(stored, e)`` with ``data ≈ stored · 2**e``.

    float16: one power-of-two scale per level puts the largest magnitude in
    [2¹⁴, 2¹⁵), so values down to ~2⁻²⁸ of the largest stay normal floats with 11
    significant bits (transports in radiometric units are often ~1e-7 … 1e-1, where
    unscaled float16 would be subnormal or zero). Scaling by a power of two is exact,
    so ``decode_values(stored, e)`` equals ``float16(data / 2**e) · 2**e`` bit for bit.
    float32: stored as is, e = 0.
    """
    dt = np.dtype(value_dtype)
    d = np.asarray(data)
    if dt != np.float16:
        return np.ascontiguousarray(d, dtype=dt), 0
    m = float(np.abs(d).max()) if d.size else 0.0
    e = 0 if m == 0.0 else int(math.floor(math.log2(m))) - F16_TOP_EXPONENT
    scaled = d.astype(np.float64) * (2.0 ** -e) if e else d
    return np.ascontiguousarray(scaled, dtype=np.float16), e


def decode_values(stored: np.ndarray, e: int, dtype=np.float32) -> np.ndarray:
    """``stored · 2**e`` in ``dtype`` (exact for float16 → float32 within float32's range)."""
    out = np.asarray(stored).astype(dtype)
    if e:
        out *= dtype(2.0**e) if isinstance(dtype, type) else np.dtype(dtype).type(2.0**e)
    return out
