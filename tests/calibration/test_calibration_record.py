"""The per-position calibration record: round trip through plain data, validation."""

import json

import numpy as np
import pytest

from calibration.models import matrix_from_rt
from calibration.record import CalibrationRecord, ViewCalibration, read_record, view_from_model, write_record
from reflectance6d.errors import SchemaError


def test_record_round_trip_is_plain_data_and_projects_like_the_model(sim):
    T = matrix_from_rt(np.array([0.1, -0.2, 0.05, 0.3, -0.1, 1.2]))
    cam = view_from_model(sim.make_camera(cam_from_world=T))
    proj = ViewCalibration("LENSMODEL_PINHOLE", [900.0, 900.0, 399.5, 560.0], (800, 600), matrix_from_rt(np.array([0, 0.2, 0, -0.15, 0, 0.02])) @ T)
    rec = CalibrationRecord((cam,), proj, "board", {"method": "test", "n": np.int64(3)})
    d = rec.to_dict()
    text = json.dumps(d)  # plain types only
    back = CalibrationRecord.from_dict(json.loads(text))
    assert back.world == "board" and back.source == {"method": "test", "n": 3}
    assert np.array_equal(back.cameras[0].cam_from_world, cam.cam_from_world)
    assert np.array_equal(back.projector.intrinsics, proj.intrinsics)
    p = np.array([[0.02, 0.01, 0.1], [-0.05, 0.03, 0.2]])
    q_model = back.cameras[0].to_model()
    import mrcal

    pc = p @ T[:3, :3].T + T[:3, 3]
    assert np.allclose(back.cameras[0].project(p), mrcal.project(pc, *q_model.intrinsics()))


@pytest.mark.parametrize(
    "mutate, word",
    [
        (lambda d: d.update(version=99), "version"),
        (lambda d: d["cameras"][0].update(lensmodel="LENSMODEL_NOPE"), "lens model"),
        (lambda d: d["cameras"][0].update(intrinsics=[1.0, 2.0]), "intrinsics"),
        (lambda d: d["cameras"][0].update(cam_from_world=np.diag([1.0, 1, -1, 1]).tolist()), "rigid"),
        (lambda d: d["cameras"][0].pop("imagersize"), "imagersize"),
    ],
)
def test_malformed_records_are_refused(sim, mutate, word):
    d = CalibrationRecord((view_from_model(sim.camera),)).to_dict()
    mutate(d)
    with pytest.raises(SchemaError, match=word):
        CalibrationRecord.from_dict(d)


def test_record_file_round_trip(sim, tmp_path):
    rec = CalibrationRecord((view_from_model(sim.camera_file),), None, "cam0")
    back = read_record(write_record(tmp_path / "calibration.json", rec))
    assert back.world == "cam0" and np.array_equal(back.cameras[0].intrinsics, sim.camera.intrinsics()[1])
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(SchemaError, match="not JSON"):
        read_record(tmp_path / "bad.json")
