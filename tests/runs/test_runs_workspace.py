"""Safety limits: the workspace box, the orientation cone, speed/acceleration limits."""

import numpy as np
import pytest

from reflectance6d.errors import ConfigError, SafetyError
from rig.drivers.gantry import GantrySettings
from rig.drivers.ur import URSettings, motion_time_s
from rig.workspace import Workspace, pose_from_rotvec, rotation_angle_between

WS = Workspace([-0.5, -0.2, 0.1], [0.5, 0.4, 0.6], max_speed_m_s=0.25, max_acceleration_m_s2=1.0,
               reference_rotvec=[0.0, np.pi, 0.0], max_rotation_rad=np.radians(15))


def test_box_accepts_inside_and_names_the_axis_outside():
    assert np.allclose(WS.check_position([0.0, 0.1, 0.3]), [0.0, 0.1, 0.3])
    WS.check_position([0.5, 0.4, 0.6])  # the faces belong to the box
    with pytest.raises(SafetyError, match=r"y=0\.41 m lies outside the workspace \[-0\.2, 0\.4\]"):
        WS.check_position([0.0, 0.41, 0.3])
    with pytest.raises(SafetyError, match="z=0.0999"):
        WS.check_position([0.0, 0.0, 0.0999])
    for bad in ([np.nan, 0, 0.3], [0, 0, 0.3, 1], "abc"):
        with pytest.raises((SafetyError, ValueError)):
            WS.check_position(bad)


def test_orientation_is_compared_as_a_rotation_not_as_a_vector():
    # [0, π, 0] and [0, -π, 0] are the same orientation although the vectors differ by 2π
    assert rotation_angle_between([0, np.pi, 0], [0, -np.pi, 0]) < 1e-9
    assert rotation_angle_between([0, 0, 0], [0, 0, 0.3]) == pytest.approx(0.3, abs=1e-12)
    tilt = lambda deg: (np.radians(deg) * np.array([1.0, 0, 0]))  # noqa: E731
    ok = pose_from_rotvec(np.r_[0, 0, 0.3, 0, np.pi, 0])[:3, :3]
    from scipy.spatial.transform import Rotation

    for deg, allowed in ((10.0, True), (14.9, True), (15.1, False), (40.0, False)):
        r = (Rotation.from_matrix(ok) * Rotation.from_rotvec(tilt(deg))).as_rotvec()
        pose = np.r_[0.0, 0.0, 0.3, r]
        if allowed:
            WS.check_pose(pose)
        else:
            with pytest.raises(SafetyError, match=r"more than the allowed 15°"):
                WS.check_pose(pose)
    WS.check_pose([0.0, 0.0, 0.3, 0.0, -np.pi, 0.0])


def test_speed_and_acceleration_limits():
    WS.check_motion(0.25, 1.0)
    with pytest.raises(SafetyError, match="speed 0.3 m/s exceeds the workspace limit 0.25"):
        WS.check_motion(0.3, 0.5)
    with pytest.raises(SafetyError, match="acceleration 1.5"):
        WS.check_motion(0.1, 1.5)
    with pytest.raises(SafetyError):
        WS.check_motion(0.0, 0.5)
    with pytest.raises(ConfigError, match="speed"):
        URSettings("127.0.0.1", WS, speed_m_s=0.5)
    with pytest.raises(ConfigError, match="feed_m_s"):
        GantrySettings("/dev/null", WS, feed_m_s=0.3)


def test_config_mapping_validation():
    ws = Workspace.from_dict({"min": [0, 0, 0], "max": [1, 1, 1], "max_rotation_deg": 30, "reference_rotvec": [0, 0, 0]})
    assert ws.max_rotation_rad == pytest.approx(np.radians(30))
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['maxx'\]"):
        Workspace.from_dict({"min": [0, 0, 0], "maxx": [1, 1, 1]})
    with pytest.raises(ConfigError, match="must exceed workspace.min"):
        Workspace.from_dict({"min": [0, 0, 0], "max": [1, 0, 1]})
    with pytest.raises(ConfigError, match="needs workspace.reference_rotvec"):
        Workspace([0, 0, 0], [1, 1, 1], max_rotation_rad=0.1)
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['sped'\]"):
        URSettings.from_dict({"host": "h", "workspace": {"min": [0, 0, 0], "max": [1, 1, 1]}, "sped": 1})


def test_motion_time_trapezoid_and_triangle():
    # long move: cruise d/v plus v/a for the two ramps
    assert motion_time_s(0.1, 0.1, 0.5) == pytest.approx(0.1 / 0.1 + 0.1 / 0.5)
    # short move never reaches v: 2·sqrt(d/a)
    assert motion_time_s(0.01, 0.1, 0.5) == pytest.approx(2 * np.sqrt(0.01 / 0.5))
    assert motion_time_s(0.0, 0.1, 0.5) == 0.0
