"""What a run captures with: the rig at each position, its positioner and calibration.

A :class:`RunSession` is built from a :class:`~capture.run_config.RunConfig` without
touching hardware; :meth:`RunSession.connect` opens the positioner (a simulated one,
a UR arm through :mod:`rig.drivers.ur`, or a G-code gantry through
:mod:`rig.drivers.gantry`); :meth:`RunSession.prepare` moves to a position and returns
the rig to capture with there.

Rig kinds:

- ``scene`` with a fixed camera, a camera array or a mirror array: one position whose
  views are every camera (or mirror tile); all views observe each pattern at once.
- ``scene`` with a gantry or robot camera: one position per station; the positioner
  moves, and the simulated camera renders from the pose the positioner *measured*
  (``world_from_base · base_from_tcp(reading) · tcp_from_cam``). With a ``ur`` or
  ``gantry`` positioner this is hardware in the loop: real motion, simulated images.
- ``transports``: transport ``.npz`` files replayed as a rig (layout ``stations``: one
  position per file; ``array``: one position, one view per file).
- ``devices``: a real projector and cameras named by a rig config
  (:mod:`rig.devices.config`). :meth:`RunSession.open_devices` opens them once per run
  with :func:`rig.devices.config.open_rig` (``run.hdr.exposures_s`` replaces the rig
  config's bracket); :meth:`RunSession.close` closes them. Without a positioner the run
  is one position whose views are the rig's cameras (a fixed camera or a camera array);
  with a ``ur`` or ``gantry`` positioner the cameras move, one position per station, and
  the black bracket is measured again at every position. The calibration record of a
  position is empty (a rig config holds none) apart from the positioner's reading, and
  ``rig.metadata()`` goes into each position's capture metadata.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from reflectance6d.errors import ConfigError, DeviceError

from .run_config import RunConfig

__all__ = ["RunSession", "PositionSpec", "PreparedPosition", "PositionerMovedError"]

log = logging.getLogger(__name__)


class PositionerMovedError(DeviceError):
    """The positioner reads elsewhere after a position's capture than before it."""


@dataclass(frozen=True)
class PositionSpec:
    """index : field-store position; target : positioner target or None (fixed rig)."""

    index: int
    target: np.ndarray | None = None


@dataclass
class PreparedPosition:
    rig: object
    reading: np.ndarray | None
    calibration: dict


class RunSession:
    """Rigs, positions and the positioner of one run (see the module docstring)."""

    def __init__(self, cfg: RunConfig):
        self.cfg = cfg
        self.positioner = None
        self.scene = None
        self._transports = None
        self.rig = None  # the opened RealRig of a devices run
        if cfg.rig.kind == "devices":
            self.projector_shape = self.channels = None  # known once the devices are open
            self.positions = self._devices_positions()
        elif cfg.rig.kind == "scene":
            from rig.sim.scene import load_scene

            overrides = dict(cfg.rig.overrides)
            if "exposures_s" in cfg.hdr:
                overrides["exposures_s"] = list(cfg.hdr["exposures_s"])
            self.scene = load_scene(cfg.rig.scene_ref(), projector=cfg.rig.projector, camera=cfg.rig.camera,
                                    overrides=overrides or None)
            self.projector_shape = tuple(self.scene.projector.shape)
            self.channels = int(self.scene.channels)
            self.positions = self._scene_positions()
        else:
            from reflectance6d.transport_file import load_transport_npz

            if cfg.hdr:
                raise ConfigError("run.hdr applies to scene rigs; a transports rig has no sensor")
            self._transports = [load_transport_npz(p) for p in cfg.rig.files]
            t0 = self._transports[0]
            self.projector_shape, self.channels = tuple(t0.projector_shape), int(t0.channels)
            n = len(self._transports) if cfg.rig.layout == "stations" else 1
            targets = self._explicit_stations(n)
            self.positions = [PositionSpec(k, None if targets is None else targets[k]) for k in range(n)]
            if cfg.positioner.kind == "simulated":
                raise ConfigError("run.positioner.kind 'simulated' needs a scene rig with a gantry or robot camera")
            if cfg.positioner.kind in ("ur", "gantry") and targets is None:
                raise ConfigError(f"run.positioner.kind {cfg.positioner.kind!r} needs run.positions.stations")

    # -- positions ------------------------------------------------------------------
    def _devices_positions(self) -> list[PositionSpec]:
        cfg = self.cfg
        kind, st = cfg.positioner.kind, cfg.stations
        if kind == "simulated":
            raise ConfigError("run.positioner.kind 'simulated' needs a scene rig with a gantry or robot camera; a "
                              "devices rig takes 'none' (fixed cameras) or a real positioner ('ur', 'gantry')")
        if isinstance(st, str):
            raise ConfigError(f"run.positions.stations={st!r}: a devices rig has no scene; list the targets")
        if kind == "none":
            if st is not None:
                raise ConfigError("run.positions: a devices rig without a positioner is one position (its cameras "
                                  "are the views); remove run.positions or add a 'ur' or 'gantry' positioner")
            return [PositionSpec(0)]
        if st is None:
            raise ConfigError(f"run.positioner.kind {kind!r} needs run.positions (stations or grid)")
        width = 6 if kind == "ur" else 3
        if st.shape[1] != width:
            raise ConfigError(f"run.positions: a {kind!r} positioner takes targets of {width} numbers "
                              f"({'[x, y, z, rx, ry, rz] TCP poses' if kind == 'ur' else '[x, y, z] axes'}), "
                              f"got {st.shape[1]}")
        return [PositionSpec(k, np.asarray(t, np.float64)) for k, t in enumerate(st)]

    def _explicit_stations(self, n: int) -> np.ndarray | None:
        st = self.cfg.stations
        if st is None or isinstance(st, str):
            return None
        if st.shape[0] != n:
            raise ConfigError(f"run.positions lists {st.shape[0]} stations for {n} positions")
        return st

    def _scene_positions(self) -> list[PositionSpec]:
        sc, cfg = self.scene, self.cfg
        if sc.moving is None:
            if cfg.positioner.kind not in ("none", "simulated"):
                raise ConfigError(f"scene {sc.name!r} has no moving camera; run.positioner.kind "
                                  f"{cfg.positioner.kind!r} has nothing to move")
            if cfg.stations is not None and not isinstance(cfg.stations, str):
                raise ConfigError(f"scene {sc.name!r} has no moving camera; remove run.positions")
            return [PositionSpec(0)]
        width = 3 if sc.moving.kind == "gantry" else 6
        st = sc.moving.stations if (cfg.stations is None or isinstance(cfg.stations, str)) else cfg.stations
        if st.shape[1] != width:
            raise ConfigError(f"scene {sc.name!r} is a {sc.moving.kind}: stations need {width} numbers, got {st.shape[1]}")
        if cfg.positioner.kind == "ur" and sc.moving.kind != "robot":
            raise ConfigError(f"positioner 'ur' needs a robot scene; {sc.name!r} is a {sc.moving.kind}")
        if cfg.positioner.kind == "gantry" and sc.moving.kind != "gantry":
            raise ConfigError(f"positioner 'gantry' needs a gantry scene; {sc.name!r} is a {sc.moving.kind}")
        if cfg.positioner.kind == "none":
            raise ConfigError(f"scene {sc.name!r} has a moving camera: run.positioner.kind must not be 'none'")
        return [PositionSpec(k, np.asarray(t, np.float64)) for k, t in enumerate(st)]

    @property
    def moving(self) -> bool:
        return any(p.target is not None for p in self.positions)

    def describe(self) -> dict:
        """Plain data for the field's metadata."""
        d = {"rig_kind": self.cfg.rig.kind, "positioner": self.cfg.positioner.kind, "positions": len(self.positions)}
        if self.scene is not None:
            d.update({"scene": self.scene.name, "scene_rig": self.scene.rig_kind, "effects": sorted(self.scene.effects)})
        if self.cfg.rig.kind == "devices":
            d.update({"rig_config": str(self.cfg.rig.config), "rig_name": self.cfg.rig.devices.name})
            if self.rig is not None:
                d["devices"] = self.rig.metadata()
        return d

    def rig_metadata(self) -> dict | None:
        """``rig.metadata()`` of an open devices rig (devices, control reports, latency,
        synchronisation counters since the rig was opened); None for simulated rigs."""
        return None if self.rig is None else self.rig.metadata()

    # -- hardware -------------------------------------------------------------------
    def devices_config(self):
        """The rig config a devices run opens: the file's, with ``run.hdr.exposures_s``
        (if given) as its HDR bracket."""
        import dataclasses

        dev = self.cfg.rig.devices
        if "exposures_s" in self.cfg.hdr:
            dev = dataclasses.replace(dev, exposures_s=tuple(float(t) for t in self.cfg.hdr["exposures_s"]))
        return dev

    def open_devices(self) -> None:
        """Open the projector and cameras of a devices rig (no-op for other kinds, or when
        open). Called once per run, before the field or the journal is created."""
        if self.cfg.rig.kind != "devices" or self.rig is not None:
            return
        from rig.devices.config import open_rig

        dev = self.devices_config()
        try:
            rig = open_rig(dev)  # closes what it opened if a later device fails
        except ConfigError as exc:
            if "exposures_s" in self.cfg.hdr:
                raise ConfigError(
                    f"run.hdr.exposures_s={list(dev.exposures_s)} replaces exposures_s="
                    f"{list(self.cfg.rig.devices.exposures_s)} of the rig config {str(self.cfg.rig.config)!r}, and "
                    f"its devices cannot take it: {exc}") from exc
            raise ConfigError(f"run.rig.config {str(self.cfg.rig.config)!r}: {exc}") from exc
        self.rig = rig
        self.projector_shape = tuple(int(v) for v in rig.projector_shape)
        self.channels = int(rig.channels)
        log.info("rig %s opened from %s: projector %s, cameras %s, exposures %s s", dev.name, self.cfg.rig.config,
                 list(self.projector_shape), [list(s) for s in rig.camera_shapes], list(dev.exposures_s))

    def connect(self) -> None:
        """Open the positioner (no-op for fixed rigs)."""
        if not self.moving or self.positioner is not None:
            return
        kind, opts = self.cfg.positioner.kind, dict(self.cfg.positioner.options)
        if kind == "simulated":
            from rig.sim.positioners import positioner_for

            self.positioner = positioner_for(self.scene.moving, repeatability_m=self.cfg.positioner.repeatability_m,
                                             rng=np.random.default_rng(self.scene.seed))
        elif kind == "ur":
            from rig.drivers.ur import URRobot, URSettings

            self.positioner = URRobot(URSettings.from_dict(opts, where="run.positioner"))
        elif kind == "gantry":
            from rig.drivers.gantry import GantryGcode, GantrySettings

            self.positioner = GantryGcode(GantrySettings.from_dict(opts, where="run.positioner"))
        else:
            raise ConfigError(f"positioner kind {kind!r} cannot move to stations")
        log.info("positioner %s connected", kind)

    def close(self) -> None:
        """Close the positioner and the devices (both, even if one fails)."""
        p, self.positioner = self.positioner, None
        r, self.rig = self.rig, None
        try:
            if p is not None:
                p.close()
        finally:
            if r is not None:
                r.close()
                log.info("rig %s closed", self.cfg.rig.devices.name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def check_targets(self) -> None:
        """Check every station against the positioner's workspace before anything moves.

        A run with one unreachable station fails here, naming it, instead of after
        hours of capture at the stations before it.
        """
        from reflectance6d.errors import SafetyError
        from rig.workspace import Workspace

        kind, opts = self.cfg.positioner.kind, self.cfg.positioner.options
        if not self.moving:
            return
        if kind in ("ur", "gantry"):
            ws = Workspace.from_dict(opts["workspace"], where="run.positioner.workspace")
            axes = np.eye(3)
        else:
            m = self.scene.moving
            ws = Workspace(m.workspace_min, m.workspace_max)
            axes = m.axes if m.kind == "gantry" else np.eye(3)
        for p in self.positions:
            try:
                if p.target.size == 6:
                    ws.check_pose(p.target, what=f"station {p.index}")
                else:
                    ws.check_position(axes @ p.target, what=f"station {p.index}")
            except SafetyError as exc:
                raise SafetyError(f"{exc}; no station of the run was visited") from exc

    def confirm(self, pos: PositionSpec, prepared: "PreparedPosition") -> None:
        """Before a position is committed: the positioner still reads where the frames
        were taken (and, for real drivers, is connected and not stopped)."""
        if pos.target is None:
            return
        from .run import _reading_matches

        now = np.asarray(self.positioner.reading(), np.float64)
        if not _reading_matches(now, prepared.reading):
            raise PositionerMovedError(f"position {pos.index}: the positioner moved during the capture (read "
                                       f"{prepared.reading.tolist()} before, {now.tolist()} after); not committed, "
                                       "its frames are discarded")

    # -- per position ---------------------------------------------------------------
    def prepare(self, pos: PositionSpec) -> PreparedPosition:
        """Move to the position (if any) and build the rig to capture with there."""
        reading = None
        if pos.target is not None:
            self.connect()
            reading = np.asarray(self.positioner.move_to(pos.target), np.float64)
        if self.cfg.rig.kind == "devices":
            self.open_devices()
            if pos.target is not None:
                self.rig.remeasure_black()  # a moved camera sees other ambient light
            rig, cal = self.rig, {}  # a rig config holds no calibration
        elif self._transports is not None:
            from rig.sim.transport_rig import rig_from_transports

            ts = self._transports if self.cfg.rig.layout == "array" else [self._transports[pos.index]]
            rig = rig_from_transports(ts, name=f"transports[{pos.index}]")
            cal: dict = {}
        else:
            rig, cal = self._scene_rig(pos, reading)
        if reading is not None:
            cal["positioner"] = {"kind": self.cfg.positioner.kind, "target": pos.target.tolist(),
                                 "reading": reading.tolist(),
                                 "base_from_tcp": np.asarray(self.positioner.base_from_tcp(reading)).tolist()}
        return PreparedPosition(rig, reading, cal)

    def _scene_rig(self, pos: PositionSpec, reading):
        from rig.sim.build import build_rig
        from rig.sim.cameras import ViewModel

        sc = self.scene
        cal: dict = {"projector": sc.projector}
        if sc.moving is None:
            rig = build_rig(sc, ideal=self.cfg.rig.ideal)
            if sc.mirror_array is not None:
                ma = sc.mirror_array
                cal["mirror_array"] = {
                    "camera": {"lensmodel": ma.camera.lensmodel, "intrinsics": ma.camera.intrinsics,
                               "cam_from_world": ma.camera.cam_from_world, "imagersize": list(ma.camera.shape[::-1])},
                    "rows": ma.rows, "cols": ma.cols, "points_in_world": ma.points,
                    "normals_in_world": ma.normals, "reflectance": ma.reflectance,
                }
            else:
                cal["cameras"] = list(sc.cameras)
            return rig, cal
        m = sc.moving
        world_from_cam = m.world_from_base @ self.positioner.base_from_tcp(reading) @ m.tcp_from_cam
        v = m.intrinsics_view
        view = ViewModel(v.shape, v.lensmodel, v.intrinsics, np.linalg.inv(world_from_cam))
        rig = build_rig(sc, view=view, ideal=self.cfg.rig.ideal, seed=sc.seed + pos.index)
        cal["cameras"] = [view]
        cal["world_from_base"] = m.world_from_base
        cal["tcp_from_cam"] = m.tcp_from_cam
        return rig, cal
