"""``reflectance6d capture RUN.yaml [--resume]`` end to end, in a subprocess."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import yaml


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "reflectance6d.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


def test_capture_command_runs_the_gantry_scene_and_relights_it(tmp_path):
    from reflectance6d.images import read_exr
    from reflectance6d.store import FieldStore
    from rig.sim.build import build_rig
    from rig.sim.scene import load_scene

    run = {
        "name": "gantry-cli",
        "rig": {"kind": "scene", "scene": "gantry", "projector": [4, 4], "camera": [6, 8], "ideal": True},
        "method": {"name": "brute-force", "settings": {"threshold": 0.0}},
        "output": {"field": "out/gantry.r6d"},
        "relight": [{"kind": "area-light", "positions": "all", "output": "out/area.png", "upsample": "box"},
                    {"kind": "area-light", "positions": [0, 8], "weights": [1.0, 0.5], "output": "out/two.exr",
                     "upsample": "box"}],
    }
    (tmp_path / "run.yaml").write_text(yaml.safe_dump(run))
    r = _cli("capture", "run.yaml", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "9 position(s) captured" in r.stdout and "144 frames acquired" in r.stdout
    assert "position 9/9" in r.stderr  # the progress line
    log = (tmp_path / "out" / "gantry.r6d.log").read_text()
    assert "position 8 committed" in log and "journal peak" in log
    store = FieldStore.open(tmp_path / "out" / "gantry.r6d")
    assert store.positions() == list(range(9))
    assert not (tmp_path / "out" / "gantry.r6d.journal").exists()
    # the relit images equal the area lights of the ground-truth transports (float16 field)
    scene = load_scene("gantry", projector=(4, 4), camera=(6, 8))
    truth = [build_rig(scene, position=k, ideal=True).ground_truth()[0] for k in range(9)]
    expect_all = sum(t.dual(np.ones(t.camera_shape), upsample="box") for t in truth)
    expect_two = truth[0].dual(np.ones(truth[0].camera_shape), upsample="box") + \
        0.5 * truth[8].dual(np.ones(truth[8].camera_shape), upsample="box")
    for name, expect in (("area.exr", expect_all), ("two.exr", expect_two)):
        got = read_exr(tmp_path / "out" / name)
        assert np.abs(got - expect).max() <= 2e-3 * np.abs(expect).max(), name
        assert np.abs(expect).max() > 0
    assert (tmp_path / "out" / "area.png").stat().st_size > 0
    # a second run finds the field complete
    r = _cli("capture", "run.yaml", "--resume", "--quiet", "--no-relight", cwd=tmp_path)
    assert r.returncode == 0 and "0 position(s) captured, 9 already in the field" in r.stdout


def test_errors_exit_2_and_say_why(tmp_path, capsys, monkeypatch):
    from reflectance6d.cli import main

    monkeypatch.chdir(tmp_path)
    run = {"name": "x", "rig": {"kind": "scene", "scene": "gantry", "projector": [4, 4], "camera": [6, 8]},
           "method": {"name": "brute-force"}, "output": {"field": "out/f.r6d"}}
    (tmp_path / "run.yaml").write_text(yaml.safe_dump(run))
    assert main(["capture", "run.yaml", "--resume"]) == 2
    assert "nothing to resume" in capsys.readouterr().err
    run["method"]["settings"] = {"sqare": 2}
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(run))
    assert main(["capture", "bad.yaml"]) == 2
    assert "unknown setting(s) ['sqare']" in capsys.readouterr().err
    run["method"] = {"name": "brute-force"}
    run["positions"] = {"stations": [[0.0, 0.0, 0.5]]}
    (tmp_path / "far.yaml").write_text(yaml.safe_dump(run))
    assert main(["capture", "far.yaml", "--quiet"]) == 2
    assert "station 0 z=0.5 m lies outside the workspace" in capsys.readouterr().err
    # an invalid run creates no field and no journal; its log says why
    assert not (tmp_path / "out" / "f.r6d").exists() and not (tmp_path / "out" / "f.r6d.journal").exists()
    assert "lies outside the workspace" in (tmp_path / "out" / "f.r6d.log").read_text()
