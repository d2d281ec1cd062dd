"""Radiometric calibration: camera response, projector response (gamma), run levels.

Camera response
    Consumer cameras (webcams, JPEGs from a DSLR) apply a tone curve, so their raw
    values are not linear in light and an HDR merge of them is wrong.
    :func:`calibrate_response` recovers the inverse curve from an exposure series of
    a static scene with OpenCV's Debevec–Malik or Robertson calibration
    (``cv2.createCalibrateDebevec`` / ``cv2.createCalibrateRobertson``);
    :class:`LinearizedCamera` applies it to every frame, so :mod:`rig.hdr` merges
    linear values. The curve is known up to one scale per channel; it is normalised
    so that the top code maps to itself (saturation stays at ``levels − 1``). The end
    codes 0 and 255 carry no weight in either method and are extrapolated from their
    neighbours.

Projector response
    A pattern value is a drive code, not an irradiance. :func:`measure_projector_response`
    shows uniform drive levels through a *linear* rig and records the black-subtracted
    irradiance relative to white; :class:`LinearizedProjector` inverts it so that a
    pattern value ``v`` emits ``black + v · (white − black)``.

Run levels
    :func:`measure_run_levels` records, per run, the black frame (projector black
    level + ambient + camera dark level, what every acquire subtracts), the white
    frame, and — when the projector can be blanked or covered — the ambient light
    alone, which separates the projector's black level from the room's light.

Curves are saved as ``.npz`` (no pickle) written to a temporary name and renamed.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, ContextManager, Sequence

import cv2
import numpy as np

from reflectance6d.errors import CalibrationError, ConfigError, ShapeError

from ..hdr import merge_linear_hdr
from ..interfaces import Camera, CameraWrapper, Projector, validate_pattern

__all__ = [
    "ResponseCurve",
    "calibrate_response",
    "LinearizedCamera",
    "ProjectorResponse",
    "measure_projector_response",
    "LinearizedProjector",
    "RunLevels",
    "measure_run_levels",
    "bracket_radiance",
]


def _atomic_savez(path: str | os.PathLike, **arrays) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp.npz", dir=path.parent)
    os.close(fd)
    try:
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _load_npz(path, kind: str, keys: Sequence[str]) -> dict:
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z.get("kind", "")) != kind:
                raise CalibrationError(f"{path} is not a {kind} file (kind={str(z.get('kind', None))!r})")
            missing = [k for k in keys if k not in z]
            if missing:
                raise CalibrationError(f"{path} lacks {missing}")
            return {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        if isinstance(exc, CalibrationError):
            raise
        raise CalibrationError(f"cannot read {kind} file {path}: {exc}") from exc


# ------------------------------------------------------------------- camera response


@dataclass(frozen=True, eq=False)
class ResponseCurve:
    """Inverse camera response: raw code → linear value.

    table : (L, C) float64, non-decreasing per channel, ``table[L-1] == L-1``
    method : "debevec", "robertson" or where it came from
    """

    table: np.ndarray
    method: str = ""

    def __post_init__(self):
        t = np.asarray(self.table, np.float64)
        if t.ndim == 1:
            t = t[:, None]
        if t.ndim != 2 or t.shape[0] < 2 or not np.all(np.isfinite(t)):
            raise ShapeError(f"response table has shape {np.shape(self.table)}, expected finite (L, C) with L >= 2")
        if np.any(np.diff(t, axis=0) < 0):
            raise CalibrationError("response table must be non-decreasing in the code")
        object.__setattr__(self, "table", t)

    @property
    def levels(self) -> int:
        return int(self.table.shape[0])

    @property
    def channels(self) -> int:
        return int(self.table.shape[1])

    def linearize(self, raw: np.ndarray) -> np.ndarray:
        """(H, W, C) raw codes → (H, W, C) float32 linear values (codes rounded, clipped)."""
        r = np.asarray(raw)
        if r.ndim == 2:
            r = r[:, :, None]
        if r.shape[2] not in (1, self.channels) and self.channels != 1:
            raise ShapeError(f"frame has {r.shape[2]} channels, response curve {self.channels}")
        idx = np.clip(np.rint(r), 0, self.levels - 1).astype(np.intp)
        if self.channels == 1:
            return self.table[idx[..., 0], 0][..., None].repeat(r.shape[2], axis=2).astype(np.float32)
        if r.shape[2] == 1:
            return self.table[idx[..., 0], 0][..., None].astype(np.float32)
        out = np.stack([self.table[idx[..., k], k] for k in range(r.shape[2])], axis=-1)
        return out.astype(np.float32)

    def save(self, path) -> None:
        _atomic_savez(path, kind=np.array("camera-response"), table=self.table, method=np.array(self.method))

    @classmethod
    def load(cls, path) -> "ResponseCurve":
        z = _load_npz(path, "camera-response", ["table"])
        return cls(z["table"], str(z.get("method", "")))

    @classmethod
    def linear(cls, levels: int = 256, channels: int = 1) -> "ResponseCurve":
        t = np.arange(levels, dtype=np.float64)[:, None].repeat(channels, axis=1)
        return cls(t, "linear")


def _to_8u3(frame: np.ndarray) -> np.ndarray:
    f = np.asarray(frame)
    if f.ndim == 2:
        f = f[:, :, None]
    if f.ndim != 3 or f.shape[2] not in (1, 3):
        raise ShapeError(f"frame has shape {np.shape(frame)}, expected (H, W, 1) or (H, W, 3)")
    if f.dtype != np.uint8:
        if f.size and (np.nanmin(f) < 0 or np.nanmax(f) > 255):
            raise ShapeError(f"response calibration needs 8-bit codes; frame spans [{np.nanmin(f)}, {np.nanmax(f)}]")
        f = np.rint(f).astype(np.uint8)
    if f.shape[2] == 1:
        f = np.repeat(f, 3, axis=2)
    return np.ascontiguousarray(f)


def calibrate_response(
    frames: Sequence[np.ndarray],
    exposures_s: Sequence[float],
    *,
    method: str = "debevec",
    samples: int = 500,
    smoothness: float = 30.0,
    max_iter: int = 30,
    random: bool = False,
) -> ResponseCurve:
    """Recover a camera's inverse response from an exposure series of a static scene.

    frames : K raw frames (H, W, C) of 8-bit codes (uint8 or integral floats), C = 1 or 3
    exposures_s : K exposure times in seconds (distinct; a ratio of 2 apart works well)
    samples, smoothness : Debevec's pixel samples and lambda (500 and 30 hold the curve
        within a few per cent at 0.5 DN read noise, see tests/devices)
    method : "debevec" (``samples`` pixels, ``smoothness`` = Debevec's lambda) or
        "robertson" (every pixel, ``max_iter`` iterations)
    Returns a 256-level :class:`ResponseCurve` with the input's channel count.
    """
    if len(frames) != len(exposures_s) or len(frames) < 2:
        raise CalibrationError(f"need >= 2 frames with one exposure each, got {len(frames)} frames and {len(exposures_s)} exposures")
    t = np.asarray(exposures_s, np.float32)
    if np.any(t <= 0) or len(np.unique(t)) != len(t):
        raise CalibrationError(f"exposures {t.tolist()} must be positive and distinct")
    chans = np.asarray(frames[0]).shape[2] if np.asarray(frames[0]).ndim == 3 else 1
    imgs = [_to_8u3(f) for f in frames]
    if any(im.shape != imgs[0].shape for im in imgs):
        raise ShapeError(f"frames differ in shape: {sorted({im.shape for im in imgs})}")
    if method == "debevec":
        cal = cv2.createCalibrateDebevec(samples=int(samples), lambda_=float(smoothness), random=bool(random))
    elif method == "robertson":
        cal = cv2.createCalibrateRobertson(max_iter=int(max_iter), threshold=0.01)
    else:
        raise ConfigError(f"response method={method!r}; expected 'debevec' or 'robertson'")
    curve = np.asarray(cal.process(imgs, t), np.float64).reshape(256, 3)
    # Both methods weight the end codes 0 and 255 by zero, so their values are unconstrained
    # (Robertson leaves NaN at 0): extrapolate them linearly from their neighbours.
    curve[0] = np.maximum(2 * curve[1] - curve[2], 0.0)
    curve[-1] = 2 * curve[-2] - curve[-3]
    if not np.all(np.isfinite(curve)) or np.any(curve[-1] <= 0):
        raise CalibrationError(f"{method} calibration failed (non-finite or non-positive curve); check the exposure series")
    curve = np.maximum.accumulate(np.maximum(curve, 0.0), axis=0)
    curve = curve / curve[-1] * 255.0
    return ResponseCurve(curve[:, :chans], method)


class LinearizedCamera(CameraWrapper):
    """Applies a :class:`ResponseCurve` to every frame of ``camera``.

    ``saturation_dn`` is the curve's top value (``levels − 1``): a raw code at the
    camera's saturation maps there, so :func:`rig.hdr.merge_linear_hdr` still drops it.
    """

    def __init__(self, camera: Camera, response: ResponseCurve) -> None:
        if response.channels not in (1, camera.channels):
            raise ConfigError(f"response curve has {response.channels} channels, camera {camera.channels}")
        super().__init__(camera)
        self.response = response

    @property
    def saturation_dn(self):
        return float(self.response.table[-1].min())

    def capture(self):
        return self.response.linearize(self.camera.capture())


# ------------------------------------------------------------------ projector response


@dataclass(frozen=True, eq=False)
class ProjectorResponse:
    """Projector drive value → emitted irradiance above black, relative to white.

    drive : (K,) increasing drive values in [0, 1], starting at 0 and ending at 1
    response : (K, C) non-decreasing, ``response[0] == 0`` and ``response[-1] == 1``
    gamma : power-law fit ``response ≈ drive**gamma`` (for reports)
    """

    drive: np.ndarray
    response: np.ndarray
    gamma: float = float("nan")

    def __post_init__(self):
        d = np.asarray(self.drive, np.float64)
        r = np.asarray(self.response, np.float64)
        if r.ndim == 1:
            r = r[:, None]
        if d.ndim != 1 or r.shape[0] != d.shape[0] or d.shape[0] < 2:
            raise ShapeError(f"drive {d.shape} and response {r.shape} must be (K,) and (K, C) with K >= 2")
        if d[0] != 0.0 or d[-1] != 1.0 or np.any(np.diff(d) <= 0):
            raise CalibrationError(f"drive levels must increase from 0 to 1, got {d.tolist()}")
        object.__setattr__(self, "drive", d)
        object.__setattr__(self, "response", r)

    @property
    def channels(self) -> int:
        return int(self.response.shape[1])

    def to_linear(self, drive: np.ndarray) -> np.ndarray:
        """(…, C) or (…) drive values → relative irradiance above black."""
        v = np.asarray(drive, np.float64)
        if self.channels == 1:
            return np.interp(v, self.drive, self.response[:, 0])
        return np.stack([np.interp(v[..., k], self.drive, self.response[:, k]) for k in range(self.channels)], axis=-1)

    def to_drive(self, linear: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_linear`: wanted relative irradiance → drive value."""
        v = np.clip(np.asarray(linear, np.float64), 0.0, 1.0)
        if self.channels == 1:
            return _inverse_interp(v, self.drive, self.response[:, 0])
        if v.ndim == 0 or v.shape[-1] == 1:
            v = np.repeat(np.atleast_1d(v)[..., :1], self.channels, axis=-1)
        return np.stack([_inverse_interp(v[..., k], self.drive, self.response[:, k]) for k in range(self.channels)], axis=-1)

    def save(self, path) -> None:
        _atomic_savez(path, kind=np.array("projector-response"), drive=self.drive, response=self.response, gamma=np.array(self.gamma))

    @classmethod
    def load(cls, path) -> "ProjectorResponse":
        z = _load_npz(path, "projector-response", ["drive", "response"])
        return cls(z["drive"], z["response"], float(z.get("gamma", np.nan)))


def _inverse_interp(v: np.ndarray, drive: np.ndarray, resp: np.ndarray) -> np.ndarray:
    # strictly increasing copy of resp so that np.interp inverts it
    r = np.maximum.accumulate(resp) + np.arange(resp.size) * 1e-12
    return np.interp(v, r, drive)


def bracket_radiance(rig, pattern: np.ndarray) -> list[np.ndarray]:
    """Show ``pattern`` on a DeviceRig and merge each camera's bracket (no black subtraction).

    Returns one (Hc, Wc, C) float32 per camera in the rig's output units.
    """
    p = validate_pattern(pattern, rig.projector_shape, rig.channels)
    rig.projector.show(p)
    out = []
    for cam in rig.cameras:
        frames = []
        for t in rig.exposures_s:
            cam.set_exposure(t)
            frames.append(cam.capture())
        out.append(merge_linear_hdr(frames, rig.exposures_s, saturation_dn=cam.saturation_dn) * rig.output_scale)
    return out


def measure_projector_response(
    rig,
    *,
    levels: int = 17,
    min_snr: float = 20.0,
) -> ProjectorResponse:
    """Measure the projector's drive → irradiance curve through a linear rig.

    rig : a rig whose ``acquire`` is linear (linear camera or a LinearizedCamera) and
        black-subtracted (a DeviceRig)
    levels : uniform drive levels 0, 1/(levels−1), ..., 1 are shown
    min_snr : only camera pixels whose white signal exceeds ``min_snr`` noise stds count
    Each level's response is the median over those pixels (all cameras) of
    ``acquire(level) / acquire(white)``; the result is made non-decreasing.
    """
    if levels < 3:
        raise ConfigError(f"levels={levels} must be >= 3")
    drive = np.linspace(0.0, 1.0, int(levels))
    shape, ch = tuple(rig.projector_shape), int(rig.channels)
    sigma = max(rig.noise_sigma()) if hasattr(rig, "noise_sigma") else 0.0
    white = rig.acquire(np.ones(shape + (ch,), np.float32))
    masks = [np.all(w > max(min_snr * sigma, 1e-12), axis=2) for w in white]
    if sum(int(m.sum()) for m in masks) < 10:
        raise CalibrationError(
            f"fewer than 10 camera pixels see the white pattern above {min_snr} noise stds ({sigma:.3g}); "
            "aim the camera at the projected area or raise the exposure"
        )
    resp = np.zeros((drive.size, ch))
    resp[-1] = 1.0
    for k, v in enumerate(drive[1:-1], start=1):
        imgs = rig.acquire(np.full(shape + (ch,), v, np.float32))
        ratios = np.concatenate([(im[m] / w[m]) for im, w, m in zip(imgs, white, masks)], axis=0)  # (n, C)
        resp[k] = np.median(ratios, axis=0)
    resp = np.clip(np.maximum.accumulate(resp, axis=0), 0.0, 1.0)
    sel = (drive >= 0.1) & (resp[:, 0] > 0)
    gamma = float(np.sum(np.log(drive[sel]) * np.log(resp[sel, 0])) / np.sum(np.log(drive[sel]) ** 2)) if sel.any() else float("nan")
    return ProjectorResponse(drive, resp, gamma)


class LinearizedProjector(Projector):
    """Shows ``response.to_drive(pattern)`` so that pattern values are linear in irradiance."""

    def __init__(self, projector: Projector, response: ProjectorResponse) -> None:
        if response.channels not in (1, projector.channels):
            raise ConfigError(f"projector response has {response.channels} channels, projector {projector.channels}")
        self.projector = projector
        self.response = response

    @property
    def shape(self):
        return self.projector.shape

    @property
    def channels(self):
        return self.projector.channels

    def show(self, pattern):
        p = validate_pattern(pattern, self.shape, self.channels)
        self.projector.show(self.response.to_drive(p).reshape(p.shape).astype(np.float32))

    def close(self):
        self.projector.close()

    def __getattr__(self, name):  # last_shown_s, covered, ...
        if name == "projector":
            raise AttributeError(name)
        return getattr(self.projector, name)


# ------------------------------------------------------------------------ run levels


@dataclass(frozen=True)
class RunLevels:
    """Levels measured at the start of a run (per camera, medians over pixels, rig units).

    black : radiance under a black pattern — projector black + ambient + camera dark
    white : black-subtracted radiance under a white pattern
    ambient : radiance with the projector blanked/covered (None when not measured)
    projector_black : ``black − ambient`` (None without ambient)
    contrast : ``(white + black) / black`` — the projector's on/off contrast as seen
    """

    black: tuple[float, ...]
    white: tuple[float, ...]
    ambient: tuple[float, ...] | None
    projector_black: tuple[float, ...] | None
    contrast: tuple[float, ...]

    def to_dict(self) -> dict:
        return {k: (list(v) if v is not None else None) for k, v in self.__dict__.items()}


def measure_run_levels(rig, *, blank: Callable[[], ContextManager] | None = None) -> RunLevels:
    """Measure black, white and (with ``blank``) ambient levels on a DeviceRig.

    blank : returns a context manager inside which the projector emits nothing (a
        lens cap the user fits, a projector's AV-mute, a fake's ``covered``); the
        black pattern is then captured again as the ambient frame.
    """
    black_imgs = rig.black_images()
    shape, ch = tuple(rig.projector_shape), int(rig.channels)
    white_imgs = rig.acquire(np.ones(shape + (ch,), np.float32))
    black = tuple(float(np.median(b)) for b in black_imgs)
    white = tuple(float(np.median(w)) for w in white_imgs)
    ambient = projector_black = None
    if blank is not None:
        with blank():
            amb = bracket_radiance(rig, np.zeros(shape + (ch,), np.float32))
        ambient = tuple(float(np.median(a)) for a in amb)
        projector_black = tuple(b - a for b, a in zip(black, ambient))
    contrast = tuple((w + b) / b if b > 0 else float("inf") for w, b in zip(white, black))
    return RunLevels(black, white, ambient, projector_black, contrast)
