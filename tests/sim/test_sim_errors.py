"""Bad input gets a clear error naming the field and what was expected."""

import numpy as np
import pytest
import yaml

from reflectance6d.errors import ConfigError, ShapeError
from rig.sim.build import build_rig
from rig.sim.scene import load_scene


def write_scene(tmp_path, mutate):
    data = yaml.safe_load(open(load_scene("cylinder").source))
    mutate(data)
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_unknown_effect(tmp_path):
    path = write_scene(tmp_path, lambda d: d.update(effects=["direct", "shadow"]))
    with pytest.raises(ConfigError, match=r"unknown effect 'shadow'.*did you mean 'shadows'"):
        load_scene(path)


def test_misspelled_key(tmp_path):
    path = write_scene(tmp_path, lambda d: d["camera"].update(fov_dge=20))
    with pytest.raises(ConfigError, match=r"unknown key 'fov_dge' in scene.camera.*did you mean 'fov_deg'"):
        load_scene(path)
    path = write_scene(tmp_path, lambda d: d["objects"][0]["material"].update(albedoo=0.5))
    with pytest.raises(ConfigError, match=r"albedoo.*scene.objects\[0\].material"):
        load_scene(path)


def test_material_needs_its_effect(tmp_path):
    path = write_scene(tmp_path, lambda d: d["objects"][0].update(material={"type": "glass"}))
    with pytest.raises(ConfigError, match="needs effect 'refraction'"):
        load_scene(path)


def test_bad_values(tmp_path):
    path = write_scene(tmp_path, lambda d: d["camera"].update(shape=[0, 10]))
    with pytest.raises(ConfigError, match=r"scene.camera.shape must be \[height, width\]"):
        load_scene(path)
    with pytest.raises(ConfigError, match="unknown scene 'nope'"):
        load_scene("nope")


def test_pattern_errors():
    rig = build_rig(load_scene("cylinder", projector=(8, 8), camera=(8, 8)))
    with pytest.raises(ShapeError, match=r"expected \(8, 8\)"):
        rig.acquire(np.zeros((8, 9)))
    bad = np.zeros((8, 8))
    bad[2, 2] = np.nan
    with pytest.raises(ShapeError, match="NaN"):
        rig.acquire(bad)
    with pytest.raises(ShapeError, match=r"expected \[0, 1\]"):
        rig.acquire(np.full((8, 8), 2.0))
