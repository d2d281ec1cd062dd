"""Safety limits for positioners: a workspace box, an orientation cone, speed limits.

Every positioner checks each target here *before* it sends anything to the hardware.
All values are in the positioner's base frame: metres, radians, seconds.

A linear move (UR ``moveL``, G-code ``G1``) between two points of a box never leaves
the box (a box is convex), so checking the start and the end of every straight move
is enough. A joint move (``moveJ``) may swing the tool outside: the drivers here use
linear moves only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from reflectance6d.errors import ConfigError, SafetyError

__all__ = ["Workspace", "rotation_angle_between", "pose_from_rotvec", "settings_with_workspace"]


def pose_from_rotvec(reading: np.ndarray) -> np.ndarray:
    """(4, 4) base_from_tcp from a UR pose ``[x, y, z, rx, ry, rz]`` (m, axis-angle rad)."""
    r = np.asarray(reading, np.float64)
    if r.shape != (6,):
        raise SafetyError(f"a pose needs 6 values [x, y, z, rx, ry, rz], got shape {r.shape}")
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(r[3:6]).as_matrix()
    T[:3, 3] = r[:3]
    return T


def rotation_angle_between(rotvec_a: np.ndarray, rotvec_b: np.ndarray) -> float:
    """Angle (rad, in [0, π]) of the rotation taking orientation a to orientation b.

    Axis-angle vectors are not unique (``[0, π, 0]`` and ``[0, -π, 0]`` are the same
    orientation), so orientations are compared as rotations, never as vectors.
    """
    ra = Rotation.from_rotvec(np.asarray(rotvec_a, np.float64))
    rb = Rotation.from_rotvec(np.asarray(rotvec_b, np.float64))
    return float((ra.inv() * rb).magnitude())


def _vec(values: Any, n: int, name: str) -> np.ndarray:
    try:
        v = np.asarray(values, np.float64)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{name}={values!r} must be {n} numbers") from exc
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise ConfigError(f"{name}={values!r} must be {n} finite numbers")
    return v


@dataclass(frozen=True, eq=False)
class Workspace:
    """Where and how fast a positioner may move.

    min_in_base, max_in_base : (3,) metres, the box the tool centre must stay inside
    max_speed_m_s : tool speed limit (m/s); a move asking for more is refused
    max_acceleration_m_s2 : tool acceleration limit (m/s²)
    reference_rotvec : (3,) axis-angle of the nominal tool orientation, or None
    max_rotation_rad : largest rotation away from ``reference_rotvec`` a target may
        have (only with a reference); None = orientation unchecked
    """

    min_in_base: np.ndarray
    max_in_base: np.ndarray
    max_speed_m_s: float = 0.25
    max_acceleration_m_s2: float = 1.2
    reference_rotvec: np.ndarray | None = None
    max_rotation_rad: float | None = None

    def __post_init__(self):
        lo = _vec(self.min_in_base, 3, "workspace.min")
        hi = _vec(self.max_in_base, 3, "workspace.max")
        if np.any(hi <= lo):
            raise ConfigError(f"workspace.max {hi.tolist()} must exceed workspace.min {lo.tolist()} on every axis")
        object.__setattr__(self, "min_in_base", lo)
        object.__setattr__(self, "max_in_base", hi)
        for name in ("max_speed_m_s", "max_acceleration_m_s2"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ConfigError(f"workspace.{name}={v!r} must be a positive number")
            object.__setattr__(self, name, float(v))
        if self.reference_rotvec is not None:
            object.__setattr__(self, "reference_rotvec", _vec(self.reference_rotvec, 3, "workspace.reference_rotvec"))
        if self.max_rotation_rad is not None:
            if self.reference_rotvec is None:
                raise ConfigError("workspace.max_rotation_rad needs workspace.reference_rotvec")
            if not (0 <= float(self.max_rotation_rad) <= np.pi):
                raise ConfigError(f"workspace.max_rotation_rad={self.max_rotation_rad!r} must be within [0, π]")
            object.__setattr__(self, "max_rotation_rad", float(self.max_rotation_rad))

    @classmethod
    def from_dict(cls, d: dict, *, where: str = "workspace") -> "Workspace":
        """From a config mapping: ``min``, ``max`` (m), ``max_speed_m_s``,
        ``max_acceleration_m_s2``, ``reference_rotvec``, ``max_rotation_deg``."""
        if not isinstance(d, dict):
            raise ConfigError(f"{where} must be a mapping, got {type(d).__name__}")
        known = {"min", "max", "max_speed_m_s", "max_acceleration_m_s2", "reference_rotvec", "max_rotation_deg"}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(known)}")
        for k in ("min", "max"):
            if k not in d:
                raise ConfigError(f"{where}.{k} is required (3 numbers, metres in the base frame)")
        rot = d.get("max_rotation_deg")
        return cls(
            min_in_base=d["min"], max_in_base=d["max"],
            max_speed_m_s=d.get("max_speed_m_s", 0.25),
            max_acceleration_m_s2=d.get("max_acceleration_m_s2", 1.2),
            reference_rotvec=d.get("reference_rotvec"),
            max_rotation_rad=None if rot is None else float(np.radians(rot)),
        )

    def to_dict(self) -> dict:
        out = {
            "min": self.min_in_base.tolist(), "max": self.max_in_base.tolist(),
            "max_speed_m_s": self.max_speed_m_s, "max_acceleration_m_s2": self.max_acceleration_m_s2,
        }
        if self.reference_rotvec is not None:
            out["reference_rotvec"] = self.reference_rotvec.tolist()
        if self.max_rotation_rad is not None:
            out["max_rotation_deg"] = float(np.degrees(self.max_rotation_rad))
        return out

    # -- checks -------------------------------------------------------------------
    def check_position(self, p_in_base: np.ndarray, *, what: str = "target") -> np.ndarray:
        """Raise SafetyError unless the point (3,) lies inside the box; returns it."""
        p = np.asarray(p_in_base, np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise SafetyError(f"{what} position {np.asarray(p_in_base).tolist()} must be 3 finite numbers (metres)")
        for k, axis in enumerate("xyz"):
            if not (self.min_in_base[k] <= p[k] <= self.max_in_base[k]):
                raise SafetyError(
                    f"{what} {axis}={p[k]:.6g} m lies outside the workspace "
                    f"[{self.min_in_base[k]:.6g}, {self.max_in_base[k]:.6g}] m (full point {p.tolist()})"
                )
        return p

    def check_pose(self, pose: np.ndarray, *, what: str = "target") -> np.ndarray:
        """A UR pose ``[x, y, z, rx, ry, rz]``: box on the position, cone on the orientation."""
        q = np.asarray(pose, np.float64)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise SafetyError(f"{what} pose {np.asarray(pose).tolist()} must be 6 finite numbers [x, y, z, rx, ry, rz]")
        self.check_position(q[:3], what=what)
        if self.max_rotation_rad is not None:
            ang = rotation_angle_between(self.reference_rotvec, q[3:6])
            if ang > self.max_rotation_rad:
                raise SafetyError(
                    f"{what} orientation {q[3:6].tolist()} is {np.degrees(ang):.3g}° from the reference "
                    f"{self.reference_rotvec.tolist()}, more than the allowed {np.degrees(self.max_rotation_rad):.3g}°"
                )
        return q

    def check_motion(self, speed_m_s: float, acceleration_m_s2: float) -> None:
        """Raise SafetyError if a speed or acceleration is not positive or exceeds the limits."""
        for name, v, lim in (("speed", speed_m_s, self.max_speed_m_s),
                             ("acceleration", acceleration_m_s2, self.max_acceleration_m_s2)):
            if not (np.isfinite(v) and v > 0):
                raise SafetyError(f"{name} {v!r} must be a positive finite number")
            if v > lim:
                unit = "m/s" if name == "speed" else "m/s²"
                raise SafetyError(f"{name} {v:.6g} {unit} exceeds the workspace limit {lim:.6g} {unit}")


def settings_with_workspace(cls, d: dict, *, where: str, required: tuple[str, ...]):
    """A driver's settings dataclass ``cls`` from a config mapping holding a nested
    ``workspace`` mapping: unknown keys and missing ``required`` keys are refused by
    name, and the workspace becomes a :class:`Workspace`."""
    from dataclasses import fields

    if not isinstance(d, dict):
        raise ConfigError(f"{where} must be a mapping")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(known)}")
    need = tuple(required) + ("workspace",)
    if any(k not in d for k in need):
        raise ConfigError(f"{where} needs {' and '.join(repr(k) for k in need)}")
    values = dict(d)
    values["workspace"] = Workspace.from_dict(d["workspace"], where=f"{where}.workspace")
    return cls(**values)
