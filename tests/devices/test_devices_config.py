"""Rig configuration files: validation, relative paths, example configs, lazy imports, CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from reflectance6d.errors import ConfigError
from rig.devices.config import load_rig_config, open_rig, parse_rig_config
from rig.devices.fakes import LaggedCamera
from rig.devices.radiometry import ResponseCurve

ROOT = Path(__file__).resolve().parents[2]
RIGS = sorted((ROOT / "datasets" / "rigs").glob("*.yaml"))


def _minimal(**over):
    d = {"projector": {"backend": "display"}, "cameras": [{"backend": "screen-grab"}]}
    d.update(over)
    return d


@pytest.mark.parametrize("path", RIGS, ids=[p.stem for p in RIGS])
def test_example_rig_configs_are_valid(path):
    cfg = load_rig_config(path)
    assert cfg.name == path.stem and cfg.cameras and cfg.exposures_s == tuple(sorted(cfg.exposures_s))


def test_unknown_keys_and_bad_values_are_named():
    with pytest.raises(ConfigError, match=r"unknown top-level key\(s\) \['camera'\]"):
        parse_rig_config({**_minimal(), "camera": {}})
    with pytest.raises(ConfigError, match=r"cameras\[0\]: unknown key\(s\) \['exposure'\]"):
        parse_rig_config(_minimal(cameras=[{"backend": "genicam", "exposure": 0.1}]))
    with pytest.raises(ConfigError, match=r"backend='firewire'"):
        parse_rig_config(_minimal(cameras=[{"backend": "firewire"}]))
    with pytest.raises(ConfigError, match=r"exposures_s=\[0.1, -1\]"):
        parse_rig_config(_minimal(exposures_s=[0.1, -1]))
    with pytest.raises(ConfigError, match=r"sync.latency_s='soon'"):
        parse_rig_config(_minimal(sync={"latency_s": "soon"}))
    with pytest.raises(ConfigError, match=r"sync.measure has unknown key\(s\) \['rounds'\]"):
        parse_rig_config(_minimal(sync={"latency_s": "auto", "measure": {"rounds": 3}}))
    with pytest.raises(ConfigError, match=r"pixel_format='Mono9'"):
        parse_rig_config(_minimal(cameras=[{"backend": "genicam", "pixel_format": "Mono9"}]))
    with pytest.raises(ConfigError, match="region"):
        parse_rig_config(_minimal(projector={"backend": "display", "region": [0, 0, 0, 4]}))


def test_relative_paths_resolve_against_the_config_file(tmp_path):
    (tmp_path / "calib").mkdir()
    ResponseCurve.linear().save(tmp_path / "calib" / "cam.npz")
    data = _minimal(cameras=[{"backend": "opencv", "source": "seq/f_%03d.png", "response": "calib/cam.npz"}])
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(data))
    cfg = load_rig_config(path)
    assert cfg.cameras[0]["response"] == str(tmp_path / "calib" / "cam.npz")
    assert cfg.cameras[0]["source"] == str(tmp_path / "seq" / "f_%03d.png")
    data["cameras"][0]["response"] = "calib/missing.npz"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="missing.npz.*does not exist"):
        load_rig_config(path)
    path.write_text("projector: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_rig_config(path)


def test_device_modules_import_without_their_sdks():
    code = (
        "import sys\n"
        "import rig.devices.config, rig.devices.display, rig.devices.screen_grab, rig.devices.opencv_camera\n"
        "import rig.devices.genicam_camera, rig.devices.gphoto2_camera, rig.devices.sync, rig.devices.radiometry\n"
        "import rig.devices.cli, reflectance6d.cli\n"
        "reflectance6d.cli.build_parser()\n"
        "bad = [m for m in ('pygame', 'mss', 'harvesters', 'genicam', 'gphoto2', 'rawpy') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_open_rig_measures_latency_when_asked(xvfb):
    data = yaml.safe_load((ROOT / "datasets" / "rigs" / "virtual-screen.yaml").read_text())
    data["sync"] = {"latency_s": "auto", "measure": {"flashes": 4, "settle_s": 0.3}}
    cfg = parse_rig_config(data, path=ROOT / "datasets" / "rigs" / "virtual-screen.yaml")
    with open_rig(cfg, camera_hook=lambda k, cam: LaggedCamera(cam, 0.08)) as rig:
        assert rig.latency is not None and len(rig.latency.samples_s) == 4
        assert 0.08 - 0.035 <= rig.latency.latency_s <= 0.08 + 0.06
        assert rig.sync.settings.latency_s == pytest.approx(rig.latency.latency_s + rig.latency.capture_period_s)
        img = rig.acquire(np.ones(rig.projector_shape))[0]
        assert np.all(img == 1.0)
        json.dumps(rig.metadata())  # plain data


def test_devices_check_command_reports_the_virtual_rig(xvfb, capsys):
    from reflectance6d.cli import main

    assert main(["devices", "check", str(ROOT / "datasets" / "rigs" / "virtual-screen.yaml"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["projector"]["shape"] == [24, 32]
    assert report["cameras"][0]["controls"]["exposure"]["state"] == "unsupported"
    assert report["levels"]["white"] == [1.0] and report["levels"]["black"] == [0.0]
    assert main(["devices", "displays"]) == 0
    assert "display 0: 32×24" in capsys.readouterr().out
