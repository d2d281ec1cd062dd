"""The calibration record of one capture position: plain data the field store keeps.

A :class:`CalibrationRecord` holds, for one position, one :class:`ViewCalibration` per
camera (or virtual camera) and optionally the projector's: the mrcal lens model name,
its intrinsics, the imager size and ``cam_from_world`` (4, 4). ``to_dict()`` gives JSON-
and YAML-safe types only (lists of floats, strings, ints); ``from_dict()`` validates and
restores it. Pixel convention: (0, 0) is the centre of the top-left pixel (mrcal).

Build one from ``.cameramodel`` files or models with :func:`view_from_model`, and get a
model back with :meth:`ViewCalibration.to_model` (projection with ``mrcal.project``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from reflectance6d.errors import SchemaError

__all__ = ["ViewCalibration", "CalibrationRecord", "view_from_model", "read_record", "write_record", "RECORD_VERSION"]

RECORD_VERSION = 1


@dataclass(frozen=True, eq=False)
class ViewCalibration:
    """lensmodel : mrcal lens model name; intrinsics : (N,) float64 mrcal intrinsics
    imagersize : (W, H) pixels; cam_from_world : (4, 4) float64 (metres)
    """

    lensmodel: str
    intrinsics: np.ndarray
    imagersize: tuple[int, int]
    cam_from_world: np.ndarray

    def __post_init__(self):
        import mrcal

        intr = np.asarray(self.intrinsics, np.float64).reshape(-1)
        try:
            n = mrcal.lensmodel_num_params(self.lensmodel)
        except Exception as exc:
            raise SchemaError(f"calibration record: unknown lens model {self.lensmodel!r}") from exc
        if intr.size != n:
            raise SchemaError(f"calibration record: {self.lensmodel} needs {n} intrinsics, got {intr.size}")
        T = np.asarray(self.cam_from_world, np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise SchemaError(f"calibration record: cam_from_world must be a finite 4x4 matrix, got shape {T.shape}")
        R = T[:3, :3]
        if np.max(np.abs(R.T @ R - np.eye(3))) > 1e-6 or np.linalg.det(R) < 0 or np.any(T[3] != [0, 0, 0, 1]):
            raise SchemaError("calibration record: cam_from_world is not a rigid transform (rotation + translation)")
        size = tuple(int(v) for v in self.imagersize)
        if len(size) != 2 or min(size) <= 0:
            raise SchemaError(f"calibration record: imagersize {self.imagersize!r} must be (W, H) > 0")
        object.__setattr__(self, "intrinsics", intr)
        object.__setattr__(self, "cam_from_world", T)
        object.__setattr__(self, "imagersize", size)

    @property
    def world_from_cam(self) -> np.ndarray:
        from .models import invert

        return invert(self.cam_from_world)

    def to_model(self):
        """The view as an ``mrcal.cameramodel`` (no optimisation inputs)."""
        from .models import make_model

        return make_model(self.lensmodel, self.intrinsics, self.imagersize, self.cam_from_world)

    def project(self, p_in_world: np.ndarray) -> np.ndarray:
        """Pixel coordinates (..., 2) of world points (..., 3)."""
        import mrcal

        p = np.asarray(p_in_world, np.float64)
        pc = p @ self.cam_from_world[:3, :3].T + self.cam_from_world[:3, 3]
        return mrcal.project(pc, self.lensmodel, self.intrinsics)

    def to_dict(self) -> dict:
        return {
            "lensmodel": self.lensmodel,
            "intrinsics": [float(v) for v in self.intrinsics],
            "imagersize": [int(v) for v in self.imagersize],
            "cam_from_world": [[float(v) for v in row] for row in self.cam_from_world],
        }

    @classmethod
    def from_dict(cls, d: dict) -> "ViewCalibration":
        if not isinstance(d, dict):
            raise SchemaError(f"calibration record view must be a mapping, got {type(d).__name__}")
        need = {"lensmodel", "intrinsics", "imagersize", "cam_from_world"}
        missing = need - set(d)
        if missing:
            raise SchemaError(f"calibration record view lacks {sorted(missing)}")
        return cls(str(d["lensmodel"]), np.asarray(d["intrinsics"], np.float64), tuple(d["imagersize"]), np.asarray(d["cam_from_world"], np.float64))


def view_from_model(model) -> ViewCalibration:
    """A :class:`ViewCalibration` from an ``mrcal.cameramodel`` (or a path to one)."""
    from .models import cam_from_world_of, load_model

    if not hasattr(model, "intrinsics"):
        model = load_model(model)
    lens, intr = model.intrinsics()
    return ViewCalibration(lens, intr, tuple(int(v) for v in model.imagersize()), cam_from_world_of(model))


@dataclass(frozen=True, eq=False)
class CalibrationRecord:
    """Calibration of one capture position.

    cameras : one view per camera / virtual camera, in the order of the rig's cameras
    projector : the projector as an inverse camera, or None
    world : what the world frame is (e.g. 'board', 'base', 'cam0')
    source : free-form provenance (e.g. {'method': 'handeye', 'station': 'p07'})
    """

    cameras: tuple[ViewCalibration, ...]
    projector: ViewCalibration | None = None
    world: str = "board"
    source: dict = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "cameras", tuple(self.cameras))
        if not self.cameras:
            raise SchemaError("calibration record needs at least one camera")

    def to_dict(self) -> dict:
        return {
            "version": RECORD_VERSION,
            "world": self.world,
            "cameras": [c.to_dict() for c in self.cameras],
            "projector": None if self.projector is None else self.projector.to_dict(),
            "source": _plain(self.source),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "CalibrationRecord":
        if not isinstance(d, dict):
            raise SchemaError(f"calibration record must be a mapping, got {type(d).__name__}")
        v = d.get("version")
        if v != RECORD_VERSION:
            raise SchemaError(f"calibration record version {v!r}; this code reads version {RECORD_VERSION}")
        cams = d.get("cameras")
        if not isinstance(cams, list):
            raise SchemaError("calibration record 'cameras' must be a list")
        proj = d.get("projector")
        if isinstance(proj, dict) and "cam_from_world" not in proj and "proj_from_world" in proj:
            # the field store names the projector's pose proj_from_world
            proj = {**{k: v for k, v in proj.items() if k != "proj_from_world"}, "cam_from_world": proj["proj_from_world"]}
        return cls(
            tuple(ViewCalibration.from_dict(c) for c in cams),
            None if proj is None else ViewCalibration.from_dict(proj),
            str(d.get("world", "board")),
            dict(d.get("source") or {}),
        )


def _plain(x):
    from .report import json_ready

    return json_ready(x)


def read_record(path) -> CalibrationRecord:
    """A record from a ``calibration.json`` written by any ``calibrate`` command."""
    import json
    from pathlib import Path

    path = Path(path)
    if not path.is_file():
        raise SchemaError(f"calibration record {str(path)!r} does not exist")
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise SchemaError(f"calibration record {str(path)!r} is not JSON: {exc}") from exc
    return CalibrationRecord.from_dict(d)


def write_record(path, record: CalibrationRecord):
    """Write a record as JSON (temporary name, then rename); returns the path."""
    import json
    import os
    from pathlib import Path

    path = Path(path)
    tmp = path.with_name(path.name + ".partial")
    tmp.write_text(json.dumps(record.to_dict(), indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path
