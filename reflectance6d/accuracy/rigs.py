"""Rigs to benchmark: reference scenes and transport files, with ground truth.

A :class:`RigSet` holds the exact operators of every camera position once (building a
scene with inter-reflection takes seconds) and makes a *fresh* rig per capture with
the sensor profile and a fixed noise seed, so every case sees the same noise
statistics regardless of the order in which cases run.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

from reflectance6d.errors import ConfigError
from reflectance6d.transport import Transport

from .grid import PROFILES, SceneSpec, SensorProfile

__all__ = ["RigSet", "load_rigset"]


@dataclass(eq=False)
class RigSet:
    """Every camera position of one benchmark scene.

    name : scene label; description : one line; positions : one ideal SimulatedRig per
    position (its ``operators`` are the exact transport); projector_black : the scene's
    projector black level; effects : simulated effects; source : "scene" | "transport-file"
    """

    name: str
    description: str
    positions: list
    projector_black: float = 0.0
    effects: tuple[str, ...] = ()
    source: str = "scene"
    n_positions_total: int = 1
    _truth: dict = field(default_factory=dict)

    @property
    def projector_shape(self) -> tuple[int, int]:
        return tuple(self.positions[0].projector_shape)

    @property
    def channels(self) -> int:
        return int(self.positions[0].channels)

    @property
    def n_views(self) -> int:
        """Views per position (cameras of an array, tiles of a mirror array)."""
        return len(self.positions[0].camera_shapes)

    @property
    def camera_shapes(self) -> tuple[tuple[int, int], ...]:
        return tuple(self.positions[0].camera_shapes)

    def rig(self, position: int, profile: SensorProfile | str, *, seed: int = 0):
        """A fresh rig of one position under a sensor profile (noise seeded by
        ``seed + position``)."""
        from rig.sim.sensor import SensorModel
        from rig.sim.simulated_rig import SimulatedRig

        prof = PROFILES[profile] if isinstance(profile, str) else profile
        base = self.positions[position]
        sensor = None if prof.sensor is None else SensorModel(**prof.sensor)
        black = self.projector_black if sensor is not None else 0.0
        return SimulatedRig(
            base.operators, base.camera_shapes, base.projector_shape, base.channels,
            sensor=sensor, exposures_s=prof.exposures_s, projector_black=black,
            seed=int(seed) + position, name=f"{self.name}[{position}]", effects=self.effects,
        )

    def truth(self, profile: SensorProfile | str) -> list[list[Transport]]:
        """Ground truth per position and view for captures under ``profile``
        (``(1 − projector black) · T`` when the profile has a sensor)."""
        prof = PROFILES[profile] if isinstance(profile, str) else profile
        key = prof.sensor is not None
        if key not in self._truth:
            self._truth[key] = [self.rig(k, prof).ground_truth() for k in range(len(self.positions))]
        return self._truth[key]


def load_rigset(spec: SceneSpec) -> RigSet:
    """Build the positions of a reference scene, or load transport files."""
    if spec.is_file:
        return _file_rigset(spec)
    from rig.sim.build import build_rig, n_positions
    from rig.sim.scene import load_scene

    scene = load_scene(spec.name, projector=spec.projector, camera=spec.camera)
    total = n_positions(scene)
    n = total if spec.positions is None else max(1, min(int(spec.positions), total))
    if scene.moving is not None:
        rigs = [build_rig(scene, position=k, ideal=True) for k in range(n)]
    else:
        rigs = [build_rig(scene, ideal=True)]
    return RigSet(
        name=spec.name, description=scene.description, positions=rigs,
        projector_black=float(scene.projector_black), effects=tuple(sorted(scene.effects)),
        source="scene", n_positions_total=total,
    )


def _file_rigset(spec: SceneSpec) -> RigSet:
    from reflectance6d.transport_file import load_transport_npz
    from rig.sim.transport_rig import rig_from_transports

    paths: Sequence[str] = spec.transport_files
    transports = [load_transport_npz(p) for p in paths]
    if spec.projector is not None and transports[0].projector_shape != tuple(spec.projector):
        raise ConfigError(
            f"transport file {paths[0]!r} has projector {transports[0].projector_shape}, "
            f"the grid asks for {tuple(spec.projector)}; leave the projector unset for files"
        )
    rig = rig_from_transports(transports, name=spec.name)
    return RigSet(
        name=spec.name, description=f"transport file{'s' if len(paths) > 1 else ''} {', '.join(map(str, paths))}",
        positions=[rig], source="transport-file", n_positions_total=1,
    )
