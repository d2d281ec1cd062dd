"""The benchmark grid: which scenes, methods, settings and sensors are measured.

A grid is plain data. :func:`quick_grid` is the reduced grid that finishes in a few
minutes on 2 cores (the committed report, ``docs/report/``); :func:`full_grid` adds
larger projectors, every camera position of the moving rigs and more settings per
method. Both are filtered against the capture-method registry
(:func:`capture.plan.method_names`) so that a method not yet registered is skipped
and named in the report rather than failing the run.

Sensor profiles stand for the HDR side of a capture: ``seed-hdr`` is a 12-bit camera
with shot noise, read noise and a dark level behind a three-exposure bracket (the
seed's Section 3.4); ``single-exposure`` is the same camera with one exposure (no HDR);
``ideal`` returns ``T p`` exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Sequence

from reflectance6d.errors import ConfigError

__all__ = [
    "SensorProfile",
    "PROFILES",
    "SceneSpec",
    "Case",
    "SweepSpec",
    "Grid",
    "REFERENCE_SCENES",
    "quick_grid",
    "full_grid",
    "filter_registered",
    "settings_label",
]

#: the reference scenes of datasets/scenes, in report order
REFERENCE_SCENES = ("box", "bottle", "card", "cylinder", "mirror-array", "gantry", "robot", "array", "wax")

_SEED_SENSOR = {"gain_dn": 4000.0, "electrons_per_dn": 2.0, "read_noise_dn": 2.0, "dark_dn": 64.0, "bit_depth": 12}


@dataclass(frozen=True)
class SensorProfile:
    """name : short label; sensor : SensorModel fields, or None for exact ``T p`` output;
    exposures_s : the HDR bracket in seconds (one exposure = no HDR)."""

    name: str
    sensor: dict | None
    exposures_s: tuple[float, ...] = (1.0,)


PROFILES: dict[str, SensorProfile] = {
    "seed-hdr": SensorProfile("seed-hdr", dict(_SEED_SENSOR), (0.05, 0.4, 4.0)),
    "single-exposure": SensorProfile("single-exposure", dict(_SEED_SENSOR), (0.4,)),
    "ideal": SensorProfile("ideal", None, (1.0,)),
}


@dataclass(frozen=True)
class SceneSpec:
    """One scene of the grid.

    name : reference scene name (or a label for transport files)
    projector, camera : (H, W) resolutions (None = the scene file's own); camera applies
        to every camera, and to every view (tile) of a mirror array
    positions : at most this many camera positions of a moving rig (None = all)
    transport_files : paths of transport ``.npz`` files (one per view) instead of a
        simulated scene
    """

    name: str
    projector: tuple[int, int] | None = None
    camera: tuple[int, int] | None = None
    positions: int | None = None
    transport_files: tuple[str, ...] = ()

    @property
    def is_file(self) -> bool:
        return bool(self.transport_files)


@dataclass(frozen=True, eq=False)
class Case:
    """One measured point: a method with settings under a sensor profile."""

    method: str
    settings: dict = field(default_factory=dict)
    profile: str = "seed-hdr"

    @property
    def label(self) -> str:
        return settings_label(self.settings, self.profile)


@dataclass(frozen=True)
class SweepSpec:
    """Frames versus projector resolution (the seed's Fig. 9).

    scenes : scene names; resolutions : square projector sides; methods : measured at
    every resolution, brute force only up to ``brute_force_max`` (its count is p·q);
    camera : (H, W) camera of the sweep
    """

    scenes: tuple[str, ...] = ("cylinder",)
    resolutions: tuple[int, ...] = (8, 16, 32, 64)
    methods: tuple[str, ...] = ("brute-force", "fixed-block", "adaptive-pixel", "adaptive-hierarchical")
    brute_force_max: int = 32
    camera: tuple[int, int] = (24, 32)
    profile: str = "seed-hdr"


@dataclass(frozen=True, eq=False)
class Grid:
    """name : "quick" | "full" | custom; scenes; cases per method (run on every scene);
    test_patterns : random illuminations of the primal error; sweep : Fig. 9 sweep or None;
    seed : seeds sensor noise and test illuminations."""

    name: str
    scenes: tuple[SceneSpec, ...]
    cases: tuple[Case, ...]
    test_patterns: int = 8
    sweep: SweepSpec | None = None
    seed: int = 0
    skipped_methods: tuple[str, ...] = ()

    @property
    def methods(self) -> list[str]:
        out: list[str] = []
        for c in self.cases:
            if c.method not in out:
                out.append(c.method)
        return out


def settings_label(settings: dict[str, Any], profile: str = "seed-hdr") -> str:
    """Compact text for a settings dict, e.g. ``block=4`` or ``default``; the sensor
    profile is appended unless it is the default ``seed-hdr``."""
    parts = [f"{k}={v}" for k, v in sorted(settings.items())]
    text = ", ".join(parts) if parts else "default"
    if profile != "seed-hdr":
        text += f" [{profile}]"
    return text


def _quick_cases() -> list[Case]:
    return [
        Case("brute-force", {}),
        Case("brute-force", {"square": 2}),
        Case("fixed-block", {}),
        Case("fixed-block", {"block": 4}),
        Case("adaptive-pixel", {}),
        Case("adaptive-hierarchical", {}),
        Case("adaptive-hierarchical", {"threshold_sigmas": 10.0}),
        Case("adaptive-hierarchical", {}, "single-exposure"),
        Case("cs-romp", {}),  # the method's default: 128 Bernoulli patterns, b = 10, 5 iterations
        Case("cs-romp", {"patterns": 64}),
        Case("cs-precomputed", {}),  # the method's default: 64 multiline images + 64 patterns, b = 5
        Case("cs-precomputed", {"patterns": 128}),
    ]


def _full_cases() -> list[Case]:
    return _quick_cases() + [
        Case("brute-force", {}, "single-exposure"),
        Case("brute-force", {"square": 3}),
        Case("fixed-block", {"shifted_grids": False}),
        Case("fixed-block", {}, "single-exposure"),
        Case("adaptive-pixel", {"threshold_sigmas": 10.0}),
        Case("adaptive-hierarchical", {"threshold_sigmas": 1.5}),
        Case("cs-romp", {"patterns": 256}),
        Case("cs-romp", {"patterns": 128, "b": 3, "iterations": 3}),
        Case("cs-precomputed", {"patterns": 256}),
    ]


# the mirror array's camera is given per view (a tile); 16 views
_QUICK_CAMERA = {"mirror-array": (12, 12), "array": (16, 20)}
_FULL_CAMERA = {"mirror-array": (16, 16), "array": (24, 32)}


def _select(names: Sequence[str] | None, known: Sequence[str], what: str) -> list[str]:
    if names is None:
        return list(known)
    out = []
    for n in names:
        if n not in known:
            raise ConfigError(f"unknown {what} {n!r}; known: {', '.join(known)}")
        out.append(n)
    return out


def _cases_for(cases: list[Case], methods: Sequence[str] | None) -> tuple[Case, ...]:
    if methods is None:
        return tuple(cases)
    known = []
    for c in cases:
        if c.method not in known:
            known.append(c.method)
    chosen = set(_select(methods, known, "method"))
    return tuple(c for c in cases if c.method in chosen)


def quick_grid(*, scenes: Sequence[str] | None = None, methods: Sequence[str] | None = None,
               projector: tuple[int, int] = (24, 24), camera: tuple[int, int] = (24, 32)) -> Grid:
    """The reduced grid: 24×24 projector, 24×32 cameras (the mirror array's 16 views
    12×12 each, the array's four cameras 16×20), two positions of a moving rig."""
    names = _select(scenes, REFERENCE_SCENES, "scene")
    specs = tuple(
        SceneSpec(n, projector=projector, camera=_QUICK_CAMERA.get(n, camera), positions=2) for n in names
    )
    sweep = SweepSpec(scenes=("cylinder", "box"))
    return Grid("quick", specs, _cases_for(_quick_cases(), methods), test_patterns=8, sweep=sweep)


def full_grid(*, scenes: Sequence[str] | None = None, methods: Sequence[str] | None = None,
              projector: tuple[int, int] = (32, 32), camera: tuple[int, int] = (32, 40)) -> Grid:
    """The full grid: 32×32 projector, 32×40 cameras (mirror-array views 16×16, the
    scene's own), every position, more settings,
    and a Fig. 9 sweep from 8×8 to 128×128 on two scenes."""
    names = _select(scenes, REFERENCE_SCENES, "scene")
    specs = tuple(SceneSpec(n, projector=projector, camera=_FULL_CAMERA.get(n, camera)) for n in names)
    sweep = SweepSpec(scenes=("cylinder", "box"), resolutions=(8, 16, 32, 64, 128), brute_force_max=64)
    return Grid("full", specs, _cases_for(_full_cases(), methods), test_patterns=16, sweep=sweep)


def filter_registered(grid: Grid, registered: Sequence[str]) -> Grid:
    """The grid without the cases of methods that are not registered (named in
    ``skipped_methods``); the sweep keeps only registered methods too."""
    reg = set(registered)
    skipped = tuple(sorted({c.method for c in grid.cases if c.method not in reg} | set(grid.skipped_methods)))
    cases = tuple(c for c in grid.cases if c.method in reg)
    sweep = grid.sweep
    if sweep is not None:
        sweep = replace(sweep, methods=tuple(m for m in sweep.methods if m in reg))
    return replace(grid, cases=cases, sweep=sweep, skipped_methods=skipped)
