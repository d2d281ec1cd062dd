"""The ask/observe acquisition loop shared by every capture method.

A method is a pure planner over observations::

    plan = method.plan(projector_shape, camera_shapes, channels=C, settings=...)
    while (pattern := plan.next_pattern()) is not None:
        frames = rig.acquire(pattern)        # one linear image per camera
        plan.observe(frames)
    transports = plan.result()               # one Transport per camera

Plans are deterministic functions of the observations they were given, so replaying
a journal of frames into a fresh plan reproduces the interrupted plan exactly.
"""

from __future__ import annotations

import abc
import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar

import numpy as np

from reflectance6d.errors import ConfigError, ShapeError
from reflectance6d.transport import Transport

__all__ = [
    "Plan",
    "Method",
    "CaptureResult",
    "capture",
    "register_method",
    "get_method",
    "method_names",
    "check_frames",
    "resolve_settings",
]


class Plan(abc.ABC):
    """One capture in progress. Subclasses implement the three methods below."""

    def __init__(self, projector_shape, camera_shapes, channels: int) -> None:
        self.projector_shape = tuple(int(s) for s in projector_shape)
        self.camera_shapes = tuple(tuple(int(s) for s in cs) for cs in camera_shapes)
        self.channels = int(channels)
        self.frames_observed = 0
        self.compute_s = 0.0  # planner time spent inside observe/next_pattern/result

    @abc.abstractmethod
    def next_pattern(self) -> np.ndarray | None:
        """The next projector pattern (Hp, Wp[, C]) in [0, 1], or None when done."""

    @abc.abstractmethod
    def observe(self, frames: list[np.ndarray]) -> None:
        """Take the frames acquired for the last pattern (one (Hc, Wc, C) per camera)."""

    @abc.abstractmethod
    def result(self) -> list[Transport]:
        """The measured transport of every camera (call after next_pattern() is None)."""


class Method(abc.ABC):
    """A capture method: settings dataclass + plan factory."""

    name: ClassVar[str]
    Settings: ClassVar[type]
    #: settings added after journals were first written, with the value that reproduces
    #: the behaviour before them: a journal whose start record lacks one replays with it
    journal_legacy_settings: ClassVar[dict[str, Any]] = {}

    @abc.abstractmethod
    def plan(self, projector_shape, camera_shapes, *, channels: int = 1, settings=None) -> Plan: ...

    def settings_from_dict(self, values: dict[str, Any] | None):
        """Build the settings dataclass, rejecting unknown keys by name."""
        values = dict(values or {})
        known = {f.name for f in dataclasses.fields(self.Settings)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(
                f"unknown setting(s) {unknown} for method {self.name!r}; known: {sorted(known)}"
            )
        return self.Settings(**values)


_METHODS: dict[str, Callable[[], Method]] = {}


def register_method(factory: Callable[[], Method]) -> Callable[[], Method]:
    """Class decorator: make a method selectable by its ``name``."""
    _METHODS[factory.name] = factory
    return factory


def get_method(name: str) -> Method:
    import capture.methods  # noqa: F401 - registers the built-in methods

    if name not in _METHODS:
        raise ConfigError(f"unknown capture method {name!r}; available: {sorted(_METHODS)}")
    return _METHODS[name]()


def method_names() -> list[str]:
    import capture.methods  # noqa: F401

    return sorted(_METHODS)


def check_frames(frames: list[np.ndarray], camera_shapes, channels: int) -> list[np.ndarray]:
    """Validate what a rig returned: one finite (Hc, Wc, C) image per camera."""
    if len(frames) != len(camera_shapes):
        raise ShapeError(f"got {len(frames)} frames for {len(camera_shapes)} cameras")
    out = []
    for k, (f, s) in enumerate(zip(frames, camera_shapes)):
        f = np.asarray(f)
        if f.ndim == 2:
            f = f[:, :, None]
        if f.shape != tuple(s) + (channels,):
            raise ShapeError(f"frame {k} has shape {f.shape}, expected {tuple(s) + (channels,)}")
        if not np.all(np.isfinite(f)):
            raise ShapeError(f"frame {k} contains NaN or infinite values")
        out.append(f.astype(np.float32, copy=False))
    return out


@dataclass
class CaptureResult:
    """What one capture at one position produced."""

    transports: list[Transport]
    method: str
    settings: dict
    frames: int
    acquire_s: float
    compute_s: float
    extra: dict = field(default_factory=dict)

    def metadata(self) -> dict:
        """Plain-data description (JSON-able) for the field store."""
        return {
            "method": self.method,
            "settings": self.settings,
            "frames": self.frames,
            "acquire_s": self.acquire_s,
            "compute_s": self.compute_s,
            **self.extra,
        }


def resolve_settings(method: Method, settings, rig):
    """The method's settings dataclass (from a dataclass, a dict of its fields or None),
    with a ``None`` noise threshold filled in from the rig's measured noise:
    ``threshold_sigmas`` (default 3) × the largest camera's ``noise_sigma()``."""
    if settings is None or isinstance(settings, dict):
        settings = method.settings_from_dict(settings)
    if hasattr(settings, "threshold") and getattr(settings, "threshold") is None and hasattr(rig, "noise_sigma"):
        k = getattr(settings, "threshold_sigmas", 3.0)
        settings = dataclasses.replace(settings, threshold=float(k * max(rig.noise_sigma())))
    return settings


def capture(rig, method: str | Method, settings=None, *, progress: Callable[[int, Plan], None] | None = None) -> CaptureResult:
    """Run one method on one rig to completion.

    settings : the method's Settings dataclass, a dict of its fields, or None
    progress : called as ``progress(frames_so_far, plan)`` after every frame
    """
    m = get_method(method) if isinstance(method, str) else method
    settings = resolve_settings(m, settings, rig)
    plan = m.plan(rig.projector_shape, rig.camera_shapes, channels=rig.channels, settings=settings)
    acquire_s = 0.0
    while True:
        t0 = time.perf_counter()
        pattern = plan.next_pattern()
        plan.compute_s += time.perf_counter() - t0
        if pattern is None:
            break
        t0 = time.perf_counter()
        frames = check_frames(rig.acquire(pattern), rig.camera_shapes, rig.channels)
        acquire_s += time.perf_counter() - t0
        t0 = time.perf_counter()
        plan.observe(frames)
        plan.compute_s += time.perf_counter() - t0
        if progress is not None:
            progress(plan.frames_observed, plan)
    t0 = time.perf_counter()
    transports = plan.result()
    plan.compute_s += time.perf_counter() - t0
    return CaptureResult(
        transports=transports,
        method=m.name,
        settings=dataclasses.asdict(settings),
        frames=plan.frames_observed,
        acquire_s=acquire_s,
        compute_s=plan.compute_s,
    )
