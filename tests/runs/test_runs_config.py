"""Run configuration: strict validation with messages naming the field, and the run digest."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from capture.run_config import parse_run_config
from reflectance6d.errors import ConfigError

BASE = {
    "name": "t",
    "rig": {"kind": "scene", "scene": "gantry", "projector": [4, 4], "camera": [6, 8]},
    "method": {"name": "brute-force", "settings": {"threshold": 0.0}},
    "output": {"field": "out/f.r6d"},
}


def _with(**changes):
    d = copy.deepcopy(BASE)
    for path, value in changes.items():
        node = d
        keys = path.split("__")
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        if value is None:
            node.pop(keys[-1], None)
        else:
            node[keys[-1]] = value
    return d


@pytest.mark.parametrize("changes, message", [
    ({"rig__kind": "camera"}, r"run.rig.kind='camera'; expected one of \['scene', 'transports'\]"),
    ({"rig__projector": [4]}, r"run.rig.projector=\[4\] must be \[height, width\]"),
    ({"rig__colour": 1}, r"run.rig: unknown key\(s\) \['colour'\]"),
    ({"method__name": "magic"}, r"unknown capture method 'magic'"),
    ({"output__field": None}, r"run.output: missing required key\(s\) \['field'\]"),
    ({"output__value_dtype": "int8"}, r"run.output.value_dtype='int8'"),
    ({"positions": {"grid": {"x": [0, 1, 0], "y": [0, 0, 1], "z": [0, 0, 1]}}}, r"run.positions.grid.x"),
    ({"positions": {"stations": [[0, 0]]}}, r"3 \(gantry\) or 6 \(robot pose\) numbers"),
    ({"positioner": {"kind": "ur", "host": "127.0.0.1"}}, r"needs 'host' and 'workspace'"),
    ({"positioner": {"kind": "gantry", "port": "/dev/x", "workspace": {"min": [0, 0, 0], "max": [1, 1, 1]},
                     "feed_m_s": 1.0}}, r"feed_m_s: speed 1 m/s exceeds the workspace limit 0.25"),
    ({"journal": {"frame_dtype": "float64"}}, r"journal.frame_dtype='float64'"),
    ({"relight": [{"kind": "area-light", "positions": [-1], "output": "a.png"}]}, r"positions=\[-1\]"),
    ({"hdr": {"exposures_s": [0.1, -1]}}, r"run.hdr.exposures_s"),
])
def test_bad_configurations_name_the_offending_field(changes, message):
    with pytest.raises(ConfigError, match=message):
        parse_run_config(_with(**changes))


def test_grid_positions_and_defaults():
    cfg = parse_run_config(_with(positions={"grid": {"x": [0.0, 0.2, 3], "y": [0.0, 0.0, 1], "z": [0.0, 0.1, 2]}}))
    assert cfg.stations.shape == (6, 3)
    np.testing.assert_allclose(cfg.stations[::2, 0], [0.0, 0.1, 0.2])  # x outermost, z innermost (as scenes)
    np.testing.assert_allclose(cfg.stations[:2, 2], [0.0, 0.1])
    assert cfg.output.journal.name == "f.r6d.journal" and cfg.output.log.name == "f.r6d.log"
    assert cfg.positioner.kind == "simulated"


def test_digest_covers_what_decides_the_frames_only():
    d0 = parse_run_config(BASE).digest()
    assert parse_run_config(_with(output__field="elsewhere.r6d")).digest() == d0
    assert parse_run_config(_with(journal={"fsync": False, "max_bytes": 10**6})).digest() == d0
    assert parse_run_config(_with(method__settings={"threshold": 0.1})).digest() != d0
    assert parse_run_config(_with(rig__camera=[6, 9])).digest() != d0
    assert parse_run_config(_with(positions={"stations": [[0.0, 0.0, 0.0]]})).digest() != d0
    ws = {"min": [-0.01, -0.01, -0.01], "max": [0.31, 0.01, 0.21]}
    a = parse_run_config(_with(positioner={"kind": "gantry", "port": "/dev/ttyUSB0", "workspace": ws})).digest()
    b = parse_run_config(_with(positioner={"kind": "gantry", "port": "/dev/ttyUSB1", "workspace": ws})).digest()
    assert a == b != d0  # the port may change between a run and its resume; the positioner kind may not


def test_multi_run_files_and_the_demo(tmp_path):
    from capture.run_config import load_run_configs
    from capture.run_session import RunSession
    from runs_helpers import HERE

    demo = load_run_configs(HERE.parents[1] / "datasets" / "runs" / "demo.yaml")
    assert [c.name for c in demo] == ["gantry", "mirror-array"]
    assert all(c.method.name == "adaptive-hierarchical" for c in demo)  # from the defaults
    sessions = [RunSession(c) for c in demo]
    assert len(sessions[0].positions) == 9 and sessions[0].moving  # the gantry's 3 × 3 stations
    assert len(sessions[1].positions) == 1 and not sessions[1].moving  # 16 mirror views at one position
    assert demo[1].relight[1].views == (0, 1, 4, 5)
    text = "runs:\n  - {name: a, rig: {kind: scene, scene: gantry}, method: {name: brute-force}, output: {field: f}}\n" \
           "  - {name: a, rig: {kind: scene, scene: gantry}, method: {name: brute-force}, output: {field: g}}\n"
    (tmp_path / "two.yaml").write_text(text)
    with pytest.raises(ConfigError, match="distinct names"):
        load_run_configs(tmp_path / "two.yaml")
    (tmp_path / "bad.yaml").write_text("runs:\n  - {name: b, rig: {kind: scene, scene: gantry}, output: {field: f}}\n")
    with pytest.raises(ConfigError, match=r"runs\[0\] \(b\): run: missing required key\(s\) \['method'\]"):
        load_run_configs(tmp_path / "bad.yaml")
