"""The UR driver with the real ur-rtde clients against a loopback fake controller.

The fake (fake_ur.py) runs in its own process on 127.0.0.1 at the ports ur-rtde
insists on (30004, 29999, 30003) and logs every command it receives, so these tests
check what actually reached the "robot". Runs are hardware in the loop: the real
driver moves, the simulated robot scene renders from the pose the driver measured.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from runs_helpers import assert_fields_equal, field_arrays
from ur_harness import FakeUR

from capture.run import run_capture
from capture.run_config import parse_run_config
from capture.run_session import RunSession
from reflectance6d.commands.capture import open_field_sink
from reflectance6d.errors import (
    DeviceConnectionError,
    DeviceError,
    DeviceStoppedError,
    DeviceTimeoutError,
    SafetyError,
)
from reflectance6d.store import FieldStore
from rig.drivers.ur import URRobot, URSettings
from rig.workspace import Workspace

# three stations of datasets/scenes/robot.yaml and its workspace
STATIONS = [
    [-0.430693, 0.134907, 0.385227, -1.851547, 0.583791, -0.408775],
    [-0.091511, 0.004707, 0.385227, -1.917136, 0.117257, -0.082104],
    [0.269095, 0.048983, 0.385227, -1.89531, -0.351275, 0.245965],
]
WORKSPACE = {"min": [-0.6, -0.2, 0.0], "max": [0.6, 1.2, 0.8], "max_speed_m_s": 0.25, "max_acceleration_m_s2": 1.2}


def _settings(**kw):
    base = dict(speed_m_s=0.25, acceleration_m_s2=1.2, command_timeout_s=2.0, connect_timeout_s=10.0,
                probe_timeout_s=1.0)
    base.update(kw)
    return URSettings("127.0.0.1", Workspace.from_dict(WORKSPACE), **base)


def _run_cfg(tmp_path, positioner: dict, stations=STATIONS):
    return parse_run_config({
        "name": "robot-hil",
        "rig": {"kind": "scene", "scene": "robot", "projector": [4, 4], "camera": [6, 8], "ideal": True},
        "positioner": positioner,
        "positions": {"stations": stations},
        "method": {"name": "brute-force", "settings": {"threshold": 0.0}},
        "output": {"field": str(tmp_path / "robot.r6d"), "value_dtype": "float32"},
    })


def _ur(**kw):
    d = {"kind": "ur", "host": "127.0.0.1", "workspace": WORKSPACE, "speed_m_s": 0.25, "command_timeout_s": 2.0,
         "probe_timeout_s": 1.0}
    d.update(kw)
    return d


def _run(cfg):
    return run_capture(cfg, open_field_sink(cfg), progress=False)


@pytest.fixture(scope="module")
def reference_field(tmp_path_factory):
    """The same three stations with the scene's simulated robot."""
    d = tmp_path_factory.mktemp("ref")
    cfg = _run_cfg(d, {"kind": "simulated"})
    _run(cfg)
    return field_arrays(cfg.output.field)


def test_moves_report_measured_poses_and_the_controller_got_exactly_them(tmp_path):
    with FakeUR(tmp_path) as fake:
        robot = URRobot(_settings())
        try:
            readings = [robot.move_to(np.array(s)) for s in STATIONS]
        finally:
            robot.close()
        moves = fake.moves()
    assert len(moves) == 3
    for m, s, r in zip(moves, STATIONS, readings):
        np.testing.assert_allclose(m["pose"], s, atol=1e-12)
        assert m["speed"] == pytest.approx(0.25) and m["acceleration"] == pytest.approx(1.2)
        assert m["asynchronous"] == 1  # moves run asynchronously under the driver's watchdog
        np.testing.assert_allclose(r, s, atol=1e-9)
    np.testing.assert_allclose(robot.base_from_tcp(readings[0])[:3, 3], STATIONS[0][:3])


def test_no_target_outside_the_workspace_is_ever_sent(tmp_path):
    inside = np.array(STATIONS[1])
    outside = [inside + [0.0, 0.0, 0.5, 0, 0, 0],      # z = 0.885 > 0.8
               inside + [-0.2, 0.0, 0.0, 0, 0, 0],     # x = -0.29 fine, then:
               np.r_[0.7, 0.0, 0.4, inside[3:]],       # x = 0.7 > 0.6
               np.r_[0.0, -0.25, 0.4, inside[3:]]]     # y = -0.25 < -0.2
    with FakeUR(tmp_path) as fake:
        robot = URRobot(_settings())
        try:
            robot.move_to(inside)
            refused = 0
            for t in outside:
                try:
                    robot.move_to(t)
                except SafetyError:
                    refused += 1
            # a run whose station list holds one unreachable station fails before any motion
            cfg = _run_cfg(tmp_path / "run", _ur(), stations=STATIONS[:2] + [[0.0, 0.0, 0.9, *STATIONS[0][3:]]])
            with pytest.raises(SafetyError, match="station 2 z=0.9 m lies outside the workspace"):
                _run(cfg)
        finally:
            robot.close()
        sent = [m["pose"] for m in fake.moves()]
    assert refused == 3
    lo, hi = np.array(WORKSPACE["min"]), np.array(WORKSPACE["max"])
    assert len(sent) == 2  # the inside target and the one legal shifted target
    for p in sent:
        assert np.all(np.array(p[:3]) >= lo) and np.all(np.array(p[:3]) <= hi), p


def test_a_controller_that_accepts_but_never_answers_fails_fast(tmp_path):
    with FakeUR(tmp_path, mute=True):
        t0 = time.monotonic()
        with pytest.raises(DeviceTimeoutError, match="accepted the connection but did not answer"):
            URRobot(_settings())
        assert time.monotonic() - t0 < 3.0


def test_a_controller_whose_program_never_starts_cannot_hang_the_constructor(tmp_path):
    with FakeUR(tmp_path, fault="no_program") as fake:
        t0 = time.monotonic()
        with pytest.raises(DeviceConnectionError, match="could not connect ur-rtde"):
            URRobot(_settings(connect_timeout_s=3.0))
        assert time.monotonic() - t0 < 3.0 + 2.0
        assert fake.moves() == []


def test_nothing_listening_is_reported_at_once(tmp_path):
    from ur_harness import ports_free

    assert ports_free()
    t0 = time.monotonic()
    with pytest.raises(DeviceConnectionError, match="nothing listens on 127.0.0.1:29999"):
        URRobot(_settings())
    assert time.monotonic() - t0 < 1.0


def test_the_watchdog_bounds_a_motion_and_stops_the_arm(tmp_path):
    with FakeUR(tmp_path, time_scale=0.02) as fake:  # the arm crawls at 2 % of the commanded speed
        robot = URRobot(_settings(motion_timeout_factor=1.0, motion_timeout_margin_s=0.5))
        t0 = time.monotonic()
        try:
            with pytest.raises(DeviceTimeoutError, match="watchdog"):
                robot.move_to(np.array([0.3, 0.1, 0.4, 0.0, 3.14159, 0.0]))  # 0.1 m from the start pose
            elapsed = time.monotonic() - t0
            with pytest.raises(DeviceStoppedError, match="refusing"):
                robot.move_to(np.array(STATIONS[1]))
        finally:
            robot.close()
        cmds = [e["cmd"] for e in fake.events() if e.get("event") == "command"]
    # the 0.1 m move at 0.25 m/s, 1.2 m/s² takes 0.61 s: the watchdog fires after 1 × that + 0.5 s = 1.11 s
    assert 1.0 < elapsed < 3.0
    assert cmds[:2] == ["moveL", "stopL"] and cmds.count("moveL") == 1


FAULTS = {
    # fault: (fake options, error type, message, moves the fake received, committed before the resume)
    "connection dropped mid-move": ({"fault": "drop", "after_moves": 1}, DeviceConnectionError, "controller is gone", 2, [0]),
    "connection dropped during a capture": ({}, DeviceConnectionError, "connection to the controller dropped", 2, [0]),
    "connection dropped between moves": ({"fault": "drop_idle", "after_moves": 1}, DeviceConnectionError,
                                         "connection to the controller dropped", 1, []),
    "stalled stream": ({"fault": "stall", "after_moves": 1}, DeviceTimeoutError, "stalled", 2, [0]),
    "protective stop": ({"fault": "protective_stop", "after_moves": 2}, DeviceStoppedError, "protective-stopped", 3, [0, 1]),
    "emergency stop": ({"fault": "estop", "after_moves": 1}, DeviceStoppedError, "emergency-stopped", 2, [0]),
}


class _DropDuringCapture(RunSession):
    """Makes the controller vanish while frame ``frame`` of ``position`` is acquired."""

    def __init__(self, cfg, fake, *, position, frame):
        super().__init__(cfg)
        self.fake, self.position, self.frame = fake, position, frame

    def prepare(self, pos):
        p = super().prepare(pos)
        if pos.index == self.position:
            rig, session = p.rig, self

            class _Rig:
                n = 0

                def __getattr__(self, name):
                    return getattr(rig, name)

                def acquire(self, pattern):
                    if _Rig.n == session.frame:
                        session.fake.drop()
                    _Rig.n += 1
                    return rig.acquire(pattern)

            p.rig = _Rig()
        return p


@pytest.mark.parametrize("fault", list(FAULTS))
def test_robot_fault_stops_the_run_safely_and_resume_completes_it(tmp_path, fault, reference_field):
    opts, err, msg, n_moves, committed = FAULTS[fault]
    cfg = _run_cfg(tmp_path, _ur())
    with FakeUR(tmp_path / "fake1", **opts) as fake:
        session = RunSession(cfg)
        if fault == "connection dropped during a capture":
            session = _DropDuringCapture(cfg, fake, position=1, frame=5)
        with pytest.raises(err, match=msg):
            run_capture(cfg, open_field_sink(cfg), progress=False, session=session)
        session.close()
        moves = fake.moves()
    assert len(moves) == n_moves, f"{fault}: motion was sent after the fault: {moves}"
    store = FieldStore.open(cfg.output.field)
    assert store.positions() == committed
    ids = {p: store.marker(p)["write_id"] for p in committed}
    journaled = sorted(p.name for p in cfg.output.journal.glob("position-*.frames"))
    if fault == "connection dropped during a capture":
        # the drop came while position 1 was being captured: its frames wait in the journal
        assert journaled == ["position-000001.frames"]
    with FakeUR(tmp_path / "fake2") as fake:  # the fault is cleared: a healthy controller
        report = _run(cfg)
        moves2 = fake.moves()
    assert report.complete and report.skipped == committed
    assert len(moves2) == 3 - len(committed)
    if journaled:
        assert report.frames_replayed == 16  # all of position 1's frames came from the journal
    assert_fields_equal(field_arrays(cfg.output.field), reference_field)
    assert {p: FieldStore.open(cfg.output.field).marker(p)["write_id"] for p in committed} == ids
    assert not cfg.output.journal.exists()


def test_driver_refuses_every_motion_after_a_fault(tmp_path):
    with FakeUR(tmp_path, fault="protective_stop", after_moves=1) as fake:
        robot = URRobot(_settings())
        try:
            robot.move_to(np.array(STATIONS[0]))
            with pytest.raises(DeviceStoppedError):
                robot.move_to(np.array(STATIONS[1]))
            assert robot.fault and "protective" in robot.fault
            with pytest.raises(DeviceError, match="stopped earlier"):
                robot.move_to(np.array(STATIONS[2]))
        finally:
            robot.close()
        assert len(fake.moves()) == 2
