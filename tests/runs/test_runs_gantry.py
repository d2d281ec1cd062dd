"""The G-code gantry driver against a fake GRBL controller on a pseudo-terminal."""

from __future__ import annotations

import time

import numpy as np
import pytest
from runs_helpers import assert_fields_equal, field_arrays
from fake_grbl import FakeGrbl

from capture.run import run_capture
from capture.run_config import parse_run_config
from reflectance6d.commands.capture import open_field_sink
from reflectance6d.errors import DeviceStoppedError, DeviceTimeoutError, SafetyError
from reflectance6d.store import FieldStore
from rig.drivers.gantry import GantryGcode, GantrySettings, parse_status
from rig.workspace import Workspace

WS = {"min": [0.0, 0.0, 0.0], "max": [0.5, 0.5, 0.2], "max_speed_m_s": 0.1}


def _settings(port, **kw):
    base = dict(feed_m_s=0.05, startup_timeout_s=1.0, command_timeout_s=1.0, motion_timeout_margin_s=1.0)
    base.update(kw)
    return GantrySettings(port, Workspace.from_dict(WS), **base)


def test_status_parsing():
    st = parse_status("<Run|MPos:10.000,20.500,-1.250|FS:3000,0|WCO:1.000,2.000,0.000>")
    assert st["state"] == "Run"
    np.testing.assert_allclose(st["mpos"], [10.0, 20.5, -1.25])
    np.testing.assert_allclose(st["wco"], [1.0, 2.0, 0.0])


def test_moves_are_gcode_in_millimetres_and_readings_are_metres():
    targets = [[0.1, 0.1, 0.0], [0.2, 0.15, 0.05], [0.25, 0.3, 0.1]]
    with FakeGrbl() as g:
        gantry = GantryGcode(_settings(g.port))
        readings = [gantry.move_to(np.array(t)) for t in targets]
        gantry.close()
        lines = list(g.lines)
    assert lines[0] == "G21 G90"
    assert lines[1:] == [x for t in targets for x in (
        f"G1 X{t[0] * 1000:.4f} Y{t[1] * 1000:.4f} Z{t[2] * 1000:.4f} F3000.0", "G4 P0")]
    for r, t in zip(readings, targets):
        np.testing.assert_allclose(r, t, atol=1e-6)  # GRBL reports 3 decimals of a millimetre
    assert gantry.base_from_tcp(readings[1])[:3, 3].tolist() == pytest.approx(readings[1].tolist())


def test_work_coordinates_are_reported_not_machine_coordinates():
    with FakeGrbl(start_mm=(10.0, 20.0, 0.0), wco_mm=(10.0, 20.0, 0.0)) as g:
        gantry = GantryGcode(_settings(g.port))
        np.testing.assert_allclose(gantry.reading(), [0.0, 0.0, 0.0], atol=1e-9)
        r = gantry.move_to(np.array([0.1, 0.05, 0.02]))
        gantry.close()
        np.testing.assert_allclose(r, [0.1, 0.05, 0.02], atol=1e-6)
        np.testing.assert_allclose(g.pos, [110.0, 70.0, 20.0], atol=1e-6)  # machine position


def test_no_target_outside_the_workspace_is_sent():
    with FakeGrbl() as g:
        gantry = GantryGcode(_settings(g.port))
        gantry.move_to(np.array([0.1, 0.1, 0.1]))
        for bad in ([0.6, 0.1, 0.1], [0.1, -0.01, 0.1], [0.1, 0.1, 0.25]):
            with pytest.raises(SafetyError, match="outside the workspace"):
                gantry.move_to(np.array(bad))
        gantry.close()
        sent = np.asarray(g.moves_sent()) / 1000.0
    assert len(sent) == 1
    np.testing.assert_allclose(sent[0], [0.1, 0.1, 0.1])


def test_alarm_mid_move_stops_and_nothing_more_is_sent():
    with FakeGrbl(alarm_on_move=2) as g:
        gantry = GantryGcode(_settings(g.port))
        gantry.move_to(np.array([0.1, 0.1, 0.0]))
        with pytest.raises(DeviceStoppedError, match=r"ALARM:1 \(hard limit triggered\)"):
            gantry.move_to(np.array([0.3, 0.1, 0.0]))
        with pytest.raises(DeviceStoppedError, match="stopped earlier"):
            gantry.move_to(np.array([0.2, 0.2, 0.0]))
        gantry.close()
        assert len(g.moves_sent()) == 2
        assert b"!" in g.realtime and b"\x18" in g.realtime  # feed hold, then soft reset


def test_a_move_that_never_ends_is_stopped_by_the_watchdog():
    with FakeGrbl(stall_on_move=1) as g:
        gantry = GantryGcode(_settings(g.port, motion_timeout_factor=1.0, motion_timeout_margin_s=0.5))
        t0 = time.monotonic()
        with pytest.raises(DeviceTimeoutError, match="watchdog"):
            gantry.move_to(np.array([0.1, 0.0, 0.0]))  # 0.1 m at 0.05 m/s: 2 s + 0.5 s
        elapsed = time.monotonic() - t0
        gantry.close()
        assert g.realtime[:2] == [b"!", b"\x18"]
    assert 2.4 < elapsed < 4.0


def test_startup_in_alarm_is_refused_unless_homing_is_allowed():
    with FakeGrbl(start_in_alarm=True) as g:
        with pytest.raises(DeviceStoppedError, match=r"in Alarm .*home it \(\$H\)"):
            GantryGcode(_settings(g.port))
        assert g.moves_sent() == []
    with FakeGrbl(start_in_alarm=True, start_mm=(5.0, 5.0, 5.0)) as g:
        gantry = GantryGcode(_settings(g.port, home_on_connect=True))
        np.testing.assert_allclose(gantry.reading(), [0, 0, 0])
        gantry.close()
        assert g.lines[:2] == ["$H", "G21 G90"]


def test_a_silent_controller_fails_within_the_startup_timeout():
    with FakeGrbl(silent=True) as g:
        t0 = time.monotonic()
        with pytest.raises(DeviceTimeoutError, match="did not answer a status request"):
            GantryGcode(_settings(g.port, startup_timeout_s=0.5))
        assert time.monotonic() - t0 < 3.0


def _gantry_run(tmp_path, positioner):
    return parse_run_config({
        "name": "gantry-hil",
        "rig": {"kind": "scene", "scene": "gantry", "projector": [4, 4], "camera": [6, 8], "ideal": True},
        "positioner": positioner,
        "method": {"name": "brute-force", "settings": {"threshold": 0.0}},
        "output": {"field": str(tmp_path / "gantry.r6d"), "value_dtype": "float32"},
    })


def test_gantry_run_alarm_stops_it_and_resume_completes_it(tmp_path):
    ref = _gantry_run(tmp_path / "ref", {"kind": "simulated"})
    run_capture(ref, open_field_sink(ref), progress=False)
    ws = {"min": [-0.01, -0.01, -0.01], "max": [0.31, 0.01, 0.21], "max_speed_m_s": 0.25}
    with FakeGrbl(alarm_on_move=4) as g:
        cfg = _gantry_run(tmp_path / "hil", {"kind": "gantry", "port": g.port, "workspace": ws, "feed_m_s": 0.2,
                                             "startup_timeout_s": 1.0})
        with pytest.raises(DeviceStoppedError, match="ALARM:1"):
            run_capture(cfg, open_field_sink(cfg), progress=False)
        assert len(g.moves_sent()) == 4
    assert FieldStore.open(cfg.output.field).positions() == [0, 1, 2]
    with FakeGrbl() as g:  # alarm cleared (re-homed): a fresh controller on a new pty
        cfg = _gantry_run(tmp_path / "hil", {"kind": "gantry", "port": g.port, "workspace": ws, "feed_m_s": 0.2,
                                             "startup_timeout_s": 1.0})
        report = run_capture(cfg, open_field_sink(cfg), progress=False)
        assert len(g.moves_sent()) == 6
    assert report.complete and report.skipped == [0, 1, 2]
    assert_fields_equal(field_arrays(cfg.output.field), field_arrays(ref.output.field))
