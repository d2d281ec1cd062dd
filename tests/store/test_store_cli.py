"""The relight / info / export / verify subcommands on a small field."""

import json
import shutil

import numpy as np
import pytest

from reflectance6d import relight
from reflectance6d.cli import main
from reflectance6d.images import read_exr, write_exr
from reflectance6d.store import FieldStore, ViewKey
from reflectance6d.store_layout import camera_model

PROJECTOR = (24, 40)


@pytest.fixture
def field(tmp_path, views):
    s = FieldStore.create(tmp_path / "f.r6d", projector_shape=PROJECTOR, channels=3, row_block=4,
                          value_dtype="float32", durable=False, meta={"scene": "synthetic"})
    cam_from_world = np.eye(4)
    cams = [camera_model("LENSMODEL_PINHOLE", [20.0, 20.0, 9.5, 5.5], cam_from_world, views[k].camera_shape)
            for k in range(2)]
    s.write_position(0, views[:2], calibration={"cameras": cams}, capture={"method": "brute-force", "frames": 960})
    s.write_position(1, views[2], capture={"method": "adaptive-hierarchical", "frames": 120})
    return s


def _outputs(tmp_path):
    return sorted(p.name for p in tmp_path.iterdir() if p.suffix in (".exr", ".png"))


def test_info_lists_positions_levels_and_sizes(field, capsys):
    assert main(["info", str(field.path)]) == 0
    out = capsys.readouterr().out
    assert "position 0: 2 view(s)" in out and "position 1: 1 view(s)" in out
    assert "method=adaptive-hierarchical" in out and "LENSMODEL_PINHOLE" in out
    assert "B/entry" in out
    assert main(["info", str(field.path), "--json", "--position", "0"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert [p["position"] for p in info["positions"]] == [0]
    v = info["positions"][0]["views"][1]
    assert v["nnz"] == field.view_info((0, 1)).nnz and len(v["levels"]) == 2
    assert info["projector_shape"] == list(PROJECTOR) and info["meta"] == {"scene": "synthetic"}


def test_verify_reports_and_repairs(field, capsys):
    assert main(["verify", str(field.path), "--quiet"]) == 0
    assert "OK" in capsys.readouterr().out
    (field.path / "positions" / "p000001" / "COMMIT.json").unlink()
    assert main(["verify", str(field.path), "--quiet"]) == 1
    out = capsys.readouterr().out
    assert "INCOMPLETE position 1" in out
    assert main(["verify", str(field.path), "--json"]) == 1
    assert json.loads(capsys.readouterr().out)["incomplete"] == [1]
    assert main(["verify", str(field.path), "--repair", "--quiet"]) == 0
    assert "removed positions/p000001" in capsys.readouterr().out
    assert FieldStore.open(field.path).positions() == [0]


def test_export_is_a_transport_file_the_rig_reads(field, views, tmp_path):
    from rig.sim.transport_rig import rig_from_transport_files
    from reflectance6d.transport_file import load_transport_npz

    out = tmp_path / "v1.npz"
    assert main(["export", str(field.path), "--position", "0", "--view", "1", "--format", "npz", "--out", str(out)]) == 0
    t = load_transport_npz(out)
    full = views[1].to_full(dtype=np.float32)
    np.testing.assert_array_equal(t.levels[0].matrix.indices, full.indices)
    np.testing.assert_array_equal(t.levels[0].matrix.data, full.data)
    rig = rig_from_transport_files([out])
    assert rig.camera_shapes == (views[1].camera_shape,) and rig.projector_shape == PROJECTOR
    p = np.random.default_rng(0).uniform(0, 1, PROJECTOR + (3,)).astype(np.float32)
    np.testing.assert_allclose(rig.acquire(p)[0], views[1].primal(p), rtol=1e-5, atol=1e-6)


def test_relight_area_point_and_matte(field, views, tmp_path):
    out = tmp_path / "area.exr"
    assert main(["relight", str(field.path), "--area", "--out", str(out), "--quiet"]) == 0
    np.testing.assert_allclose(read_exr(out), relight.area_light(field), rtol=1e-6, atol=1e-7)
    assert (tmp_path / "area.png").is_file()
    out = tmp_path / "some.exr"
    assert main(["relight", str(field.path), "--area", "0:1", "1", "--weights", "0.5", "2", "--out", str(out), "--quiet"]) == 0
    np.testing.assert_allclose(read_exr(out), relight.area_light(field, {(0, 1): 0.5, (1, 0): 2.0}), rtol=1e-6, atol=1e-7)
    out = tmp_path / "spot.exr"
    assert main(["relight", str(field.path), "--point", "1", "--aim", "5,4", "--radius", "3", "--out", str(out), "--quiet"]) == 0
    ref = views[2].dual(relight.spot_pattern(views[2].camera_shape, (5, 4), 3))
    np.testing.assert_allclose(read_exr(out), ref, rtol=1e-6, atol=1e-7)
    out = tmp_path / "cone.exr"
    assert main(["relight", str(field.path), "--point", "0:1", "--direction", "0,0,1", "--cone", "10",
                 "--out", str(out), "--quiet"]) == 0
    cone = relight.cone_pattern(field.calibration(0)["cameras"][1], views[1].camera_shape, (0, 0, 1), np.radians(10))
    assert 0 < cone.sum() < cone.size
    np.testing.assert_allclose(read_exr(out), views[1].dual(cone), rtol=1e-6, atol=1e-7)
    m = np.random.default_rng(1).uniform(0, 1, views[0].camera_shape + (3,)).astype(np.float32)
    write_exr(tmp_path / "matte_in.exr", m)
    out = tmp_path / "matte.exr"
    assert main(["relight", str(field.path), "--matte", f"0:0={tmp_path / 'matte_in.exr'}", "--out", str(out),
                 "--quiet", "--executor", "serial"]) == 0
    np.testing.assert_allclose(read_exr(out), views[0].dual(m), rtol=1e-6, atol=1e-7)


def test_relight_light_field_folder_and_zarr(field, views, tmp_path):
    import zarr

    rng = np.random.default_rng(2)
    keys = field.keys()
    pats = {k: rng.uniform(0, 1, views[0].camera_shape + (3,)).astype(np.float32) for k in keys}
    ref = sum(views[k.position * 2 + k.view].dual(pats[k]) for k in keys)
    folder = tmp_path / "lf"
    folder.mkdir()
    for k in keys:
        write_exr(folder / f"{k.position}_{k.view}.exr", pats[k])
    out = tmp_path / "lf.exr"
    assert main(["relight", str(field.path), "--light-field", str(folder), "--out", str(out), "--quiet"]) == 0
    np.testing.assert_allclose(read_exr(out), ref, rtol=1e-6, atol=1e-7)
    arr = zarr.create_array(str(tmp_path / "lf.zarr"), data=np.stack([pats[k] for k in keys]))
    assert arr.shape[0] == 3
    out = tmp_path / "lfz.exr"
    assert main(["relight", str(field.path), "--light-field", str(tmp_path / "lf.zarr"), "--out", str(out), "--quiet"]) == 0
    np.testing.assert_allclose(read_exr(out), ref, rtol=1e-6, atol=1e-7)
    # primal: one camera image per view
    pattern = rng.uniform(0, 1, PROJECTOR + (3,)).astype(np.float32)
    write_exr(tmp_path / "pattern.exr", pattern)
    out = tmp_path / "cams.exr"
    assert main(["relight", str(field.path), "--primal", str(tmp_path / "pattern.exr"), "--out", str(out), "--quiet"]) == 0
    np.testing.assert_allclose(read_exr(tmp_path / "cams_p0_v1.exr"), views[1].primal(pattern), rtol=1e-6, atol=1e-7)
    assert (tmp_path / "cams_p1_v0.png").is_file()


def test_bad_light_input_writes_nothing(field, views, tmp_path, capsys):
    import re

    import zarr

    shape = views[0].camera_shape
    nan = np.ones(shape + (3,), np.float32)
    nan[1, 2, 0] = np.nan
    write_exr(tmp_path / "nan.exr", nan)
    lf = tmp_path / "lf_bad"
    lf.mkdir()
    write_exr(lf / "0_0.exr", np.ones(shape + (3,), np.float32))
    zarr.create_array(str(tmp_path / "two.zarr"), data=np.ones((2,) + shape, np.float32))
    before = _outputs(tmp_path)
    out = str(tmp_path / "x.exr")

    def fails(extra, message):
        assert main(["relight", str(field.path), "--out", out, "--quiet"] + extra) == 2, extra
        err = capsys.readouterr().err
        assert "error:" in err and re.search(message, err), (extra, err)
        assert _outputs(tmp_path) == before, extra

    fails(["--matte", f"0:0={tmp_path / 'nan.exr'}"], "NaN or infinite")
    fails(["--matte", f"0:0={tmp_path / 'missing.exr'}"], "does not exist")
    fails(["--matte", f"7:0={tmp_path / 'nan.exr'}"], "does not have")
    fails(["--area", "0:5"], "does not have")
    fails(["--area", "0", "1", "--weights", "1"], "1 values for 2 views")
    fails(["--point", "0", "--direction", "0,0,1"], "needs --cone")
    fails(["--light-field", str(lf)], "1 patterns for 3 views")
    fails(["--light-field", str(tmp_path / "two.zarr")], "2 patterns|the field has 3 views")
    write_exr(lf / "0_1.exr", np.ones((5, 5, 3), np.float32))
    write_exr(lf / "1_0.exr", np.ones(shape + (3,), np.float32))
    fails(["--light-field", str(lf)], r"has shape \(5, 5, 3\)")
    write_exr(lf / "9_0.exr", np.ones(shape + (3,), np.float32))
    fails(["--light-field", str(lf)], "view 9:0, which the field does not have")


def test_missing_foreign_and_newer_stores_are_errors(field, tmp_path, capsys):
    import zarr

    assert main(["info", str(tmp_path / "none.r6d")]) == 2
    assert "does not exist" in capsys.readouterr().err
    zarr.open_group(str(tmp_path / "other.zarr"), mode="w")
    assert main(["verify", str(tmp_path / "other.zarr")]) == 2
    assert "not a reflectance6d field" in capsys.readouterr().err
    newer = tmp_path / "newer.r6d"
    shutil.copytree(field.path, newer)
    meta = json.loads((newer / "zarr.json").read_text())
    meta["attributes"]["reflectance6d"]["schema_version"] = 2
    (newer / "zarr.json").write_text(json.dumps(meta))
    assert main(["relight", str(newer), "--area", "--out", str(tmp_path / "n.exr")]) == 2
    assert "schema_version 2" in capsys.readouterr().err
    assert not (tmp_path / "n.exr").exists()
    assert main(["export", str(field.path), "--position", "9", "--out", str(tmp_path / "e.npz")]) == 2
    assert "not in field" in capsys.readouterr().err and not (tmp_path / "e.npz").exists()
