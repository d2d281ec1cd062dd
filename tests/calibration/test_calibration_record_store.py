"""The calibration record is what the field store keeps per position (issue 5, item 8)."""

import numpy as np

from calibration.models import matrix_from_rt
from calibration.record import CalibrationRecord, ViewCalibration
from reflectance6d.store import FieldStore
from reflectance6d.transport import SparseTransport, Transport


def test_record_written_with_a_position_reads_back_as_the_same_record(tmp_path):
    cam_from_world = matrix_from_rt(np.array([0.1, -0.2, 0.05, 0.3, -0.1, 1.2]))
    cam = ViewCalibration("LENSMODEL_OPENCV8", [500.0, 501.0, 3.5, 2.5, -0.1, 0.02, 1e-3, -2e-3, 0, 0, 0, 0], (8, 6), cam_from_world)
    proj = ViewCalibration("LENSMODEL_PINHOLE", [900.0, 900.0, 1.5, 1.5], (4, 4), matrix_from_rt(np.array([0, 0.2, 0, -0.15, 0, 0.02])))
    record = CalibrationRecord((cam,), proj, "board", {"method": "calibrate array"})
    rng = np.random.default_rng(0)
    dense = rng.random((48, 16, 1)) * (rng.random((48, 16)) < 0.3)[:, :, None]
    t = Transport.flat(SparseTransport.from_dense(dense), (6, 8), (4, 4))
    store = FieldStore.create(tmp_path / "f.r6d", projector_shape=(4, 4), channels=1)
    store.write_position(0, [t], calibration=record.to_dict())
    stored = FieldStore.open(tmp_path / "f.r6d").calibration(0)
    back = CalibrationRecord.from_dict(stored)
    assert back.world == "board" and back.source == {"method": "calibrate array"}
    np.testing.assert_array_equal(back.cameras[0].cam_from_world, cam_from_world)
    np.testing.assert_array_equal(back.cameras[0].intrinsics, cam.intrinsics)
    np.testing.assert_array_equal(back.projector.cam_from_world, proj.cam_from_world)
    assert back.cameras[0].imagersize == (8, 6)
