"""Capture runs in-process: ground truth, interruption and resume, positioner faults, bounds."""

from __future__ import annotations

import numpy as np
import pytest
from runs_helpers import assert_fields_equal, field_arrays, synthetic_transports, write_transport_run

from capture.run import run_capture
from capture.run_config import load_run_config, parse_run_config
from capture.run_session import RunSession
from reflectance6d.commands.capture import open_field_sink
from reflectance6d.errors import ConfigError, DeviceStoppedError, JournalError
from reflectance6d.store import FieldStore


def _run(cfg, **kw):
    return run_capture(cfg, open_field_sink(cfg), progress=False, **kw)


class _FailingRig:
    """Wraps a rig; raises after ``budget[0]`` acquisitions (shared over positions)."""

    def __init__(self, rig, budget):
        self._rig, self._budget = rig, budget

    def __getattr__(self, name):
        return getattr(self._rig, name)

    def acquire(self, pattern):
        if self._budget[0] <= 0:
            raise RuntimeError("injected camera failure")
        self._budget[0] -= 1
        return self._rig.acquire(pattern)


class _FailingSession(RunSession):
    def __init__(self, cfg, budget):
        super().__init__(cfg)
        self.budget = budget

    def prepare(self, pos):
        p = super().prepare(pos)
        p.rig = _FailingRig(p.rig, self.budget)
        return p


def test_transport_run_equals_the_truth_and_cleans_its_journal(tmp_path):
    ts = synthetic_transports(3, camera=(5, 6), projector=(4, 4))
    cfg = load_run_config(write_transport_run(tmp_path, ts))
    report = _run(cfg)
    assert report.complete and [p.position for p in report.captured] == [0, 1, 2]
    assert report.frames_acquired == 3 * 16 and report.frames_replayed == 0
    store = FieldStore.open(cfg.output.field)
    for k, t in enumerate(ts):
        (got,) = store.read_position(k)
        np.testing.assert_array_equal(got.to_full().to_dense(), t.to_full().to_dense())
    assert not cfg.output.journal.exists()
    assert store.capture_meta(1)["frames"] == 16 and store.meta["run_digest"] == cfg.digest()
    # a re-run of a complete field captures nothing and rewrites nothing
    ids = {p: store.marker(p)["write_id"] for p in store.positions()}
    again = _run(cfg)
    assert again.captured == [] and again.skipped == [0, 1, 2]
    assert {p: FieldStore.open(cfg.output.field).marker(p)["write_id"] for p in ids} == ids


@pytest.mark.parametrize("fail_after", [0, 7, 16, 23, 40])
def test_interrupted_run_resumes_to_the_uninterrupted_field(tmp_path, fail_after):
    ts = synthetic_transports(3, camera=(5, 6), projector=(4, 4), seed=5)
    ref_cfg = load_run_config(write_transport_run(tmp_path / "ref", ts))
    _run(ref_cfg)
    cfg = load_run_config(write_transport_run(tmp_path / "cut", ts))
    with pytest.raises(RuntimeError, match="injected camera failure"):
        _run(cfg, session=_FailingSession(cfg, [fail_after]))
    committed = FieldStore.open(cfg.output.field).positions()
    assert committed == list(range(fail_after // 16))
    journaled = fail_after % 16
    report = _run(cfg)
    # the journaled frames are replayed, not acquired again
    assert report.frames_replayed == journaled
    assert report.frames_acquired == 48 - fail_after
    assert report.skipped == committed
    assert_fields_equal(field_arrays(cfg.output.field), field_arrays(ref_cfg.output.field))
    assert not cfg.output.journal.exists()


def test_journal_disk_use_is_bounded_by_one_position(tmp_path):
    ts = synthetic_transports(4, camera=(6, 8), projector=(4, 6), seed=2)
    cfg = load_run_config(write_transport_run(tmp_path, ts))
    report = _run(cfg)
    j = report.journal
    per_position = j["bytes_written"] / 4
    # the journal never held more than one position (plus run.json), although all four went through it
    assert j["peak_bytes"] <= 1.2 * per_position + 1024
    assert j["bytes_written"] > 3 * j["peak_bytes"] - 4096
    assert j["bytes_now"] == 0 or not cfg.output.journal.exists()


def test_journal_limit_stops_the_run_and_a_larger_limit_resumes_it(tmp_path):
    ts = synthetic_transports(2, camera=(5, 6), projector=(4, 4), seed=3)
    path = write_transport_run(tmp_path, ts, extra={"journal": {"max_bytes": 2500, "compress_level": 0}})
    cfg = load_run_config(path)
    with pytest.raises(JournalError, match="beyond journal.max_bytes=2500"):
        _run(cfg)
    assert cfg.output.journal.exists()
    text = path.read_text().replace("max_bytes: 2500", "max_bytes: 100000")
    path.write_text(text)
    cfg2 = load_run_config(path)
    assert cfg2.digest() == cfg.digest()  # journal limits do not change what is captured
    report = _run(cfg2)
    assert report.complete and report.frames_replayed > 0


def test_another_configuration_is_refused(tmp_path):
    ts = synthetic_transports(2, seed=4)
    path = write_transport_run(tmp_path, ts)
    cfg = load_run_config(path)
    with pytest.raises(RuntimeError):
        _run(cfg, session=_FailingSession(cfg, [20]))
    other = path.read_text().replace("threshold: 0.0", "threshold: 0.05")
    path.write_text(other)
    cfg2 = load_run_config(path)
    assert cfg2.digest() != cfg.digest()
    with pytest.raises(ConfigError, match="written by another run configuration"):
        _run(cfg2)


# --------------------------------------------------------------------------- scenes


def _scene_cfg(tmp_path, scene, **rig):
    data = {
        "name": f"{scene}-test",
        "rig": {"kind": "scene", "scene": scene, "ideal": True, **rig},
        "method": {"name": "brute-force", "settings": {"threshold": 0.0}},
        "output": {"field": str(tmp_path / f"{scene}.r6d"), "value_dtype": "float32"},
    }
    return data


def _assert_matches_truth(store, position, truth, rtol=1e-6):
    got = store.read_position(position)
    assert len(got) == len(truth)
    for g, t in zip(got, truth):
        a, b = g.to_full().to_dense(), t.to_full().to_dense()
        assert np.abs(a - b).max() <= rtol * np.abs(b).max()


def test_mirror_array_is_one_position_with_sixteen_views_acquired_together(tmp_path):
    from rig.sim.build import build_rig
    from rig.sim.scene import load_scene

    data = _scene_cfg(tmp_path, "mirror-array", projector=[6, 6], camera=[6, 6])
    cfg = parse_run_config(data)
    report = _run(cfg)
    store = FieldStore.open(cfg.output.field)
    assert store.positions() == [0] and len(store.views(0)) == 16
    assert report.captured[0].frames == 36  # one frame per projector pixel, shared by all 16 views
    truth = build_rig(load_scene("mirror-array", projector=(6, 6), camera=(6, 6)), ideal=True).ground_truth()
    _assert_matches_truth(store, 0, truth)
    assert sum(t.nnz for t in truth) > 0
    assert "mirror_array" in store.calibration(0)


class _StoppingGantry:
    """A simulated gantry that raises a stop at one station (a fault that later clears)."""

    def __init__(self, inner, fail_at):
        self.inner, self.fail_at, self.commands = inner, fail_at, []

    def move_to(self, target):
        self.commands.append(np.asarray(target).copy())
        if len(self.commands) - 1 == self.fail_at:
            raise DeviceStoppedError("injected: gantry ALARM:1 (hard limit triggered)")
        return self.inner.move_to(target)

    def reading(self):
        return self.inner.reading()

    def base_from_tcp(self, r):
        return self.inner.base_from_tcp(r)

    def close(self):
        pass


def test_gantry_positioner_fault_stops_the_run_and_resume_completes_it(tmp_path):
    from rig.sim.build import build_rig
    from rig.sim.positioners import positioner_for
    from rig.sim.scene import load_scene

    data = _scene_cfg(tmp_path, "gantry", projector=[4, 4], camera=[6, 8])
    cfg = parse_run_config(data)
    session = RunSession(cfg)
    session.positioner = _StoppingGantry(positioner_for(session.scene.moving), fail_at=4)
    with pytest.raises(DeviceStoppedError, match="ALARM:1"):
        _run(cfg, session=session)
    assert len(session.positioner.commands) == 5  # nothing was sent after the failing move
    assert FieldStore.open(cfg.output.field).positions() == [0, 1, 2, 3]
    report = _run(cfg)  # the fault is cleared: a fresh simulated gantry
    assert report.skipped == [0, 1, 2, 3] and [p.position for p in report.captured] == [4, 5, 6, 7, 8]
    store = FieldStore.open(cfg.output.field)
    scene = load_scene("gantry", projector=(4, 4), camera=(6, 8))
    for k in range(9):
        _assert_matches_truth(store, k, build_rig(scene, position=k, ideal=True).ground_truth())
        cal = store.calibration(k)
        np.testing.assert_allclose(cal["positioner"]["reading"], scene.moving.stations[k])


def test_journal_from_before_a_new_setting_replays_with_its_legacy_value():
    """A start record written before ``predict_children`` existed replays with the seed's
    rule (the plan it was captured with), not with today's default."""
    import dataclasses

    from capture.adaptive import AdaptiveSettings
    from capture.plan import get_method
    from capture.run import _settings_from_journal

    method = get_method("adaptive-hierarchical")
    old = dataclasses.asdict(AdaptiveSettings(threshold=0.01))
    del old["predict_children"]
    assert AdaptiveSettings().predict_children is True
    assert _settings_from_journal(method, old).predict_children is False
    assert _settings_from_journal(method, {**old, "predict_children": True}).predict_children is True
    assert _settings_from_journal(method, old).threshold == 0.01
    with pytest.raises(ConfigError, match="unknown setting"):
        _settings_from_journal(method, {**old, "predict_childern": True})
