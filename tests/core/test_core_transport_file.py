"""The transport .npz file and the rig built from it."""

import numpy as np
import pytest
import scipy.sparse as sp

from capture.plan import capture
from reflectance6d.errors import TransportFileError
from reflectance6d.transport import SparseTransport, Transport
from reflectance6d.transport_file import load_transport_npz, save_transport_npz
from rig.sim.transport_rig import rig_from_transport_files


def make_transport(seed=0, cam=(5, 6), proj=(4, 3), channels=3):
    rng = np.random.default_rng(seed)
    n_cam, n_proj = cam[0] * cam[1], proj[0] * proj[1]
    d = rng.random((n_cam, n_proj, channels)) * (rng.random((n_cam, n_proj)) < 0.3)[:, :, None]
    return Transport.flat(SparseTransport.from_dense(d), cam, proj), d


def test_round_trip_and_recapture(tmp_path):
    t, d = make_transport()
    path = save_transport_npz(tmp_path / "t.npz", t)
    back = load_transport_npz(path)
    assert back.camera_shape == (5, 6) and back.projector_shape == (4, 3)
    np.testing.assert_array_equal(back.to_full().to_dense(), t.to_full().to_dense())
    # the transport-file rig: brute force re-captures it exactly
    rig = rig_from_transport_files([path])
    res = capture(rig, "brute-force", {"threshold": 0.0})
    np.testing.assert_allclose(res.transports[0].to_full().to_dense(), d.astype(np.float32), rtol=1e-6, atol=1e-7)
    assert res.frames == 12


def test_plain_scipy_file_needs_shapes(tmp_path):
    m = sp.random(6, 4, density=0.5, random_state=0, format="csr")
    sp.save_npz(tmp_path / "plain.npz", m)
    with pytest.raises(TransportFileError, match="camera_shape and projector_shape"):
        load_transport_npz(tmp_path / "plain.npz")
    t = load_transport_npz(tmp_path / "plain.npz", camera_shape=(2, 3), projector_shape=(2, 2))
    np.testing.assert_allclose(t.to_full().to_dense()[:, :, 0], m.toarray(), rtol=1e-6)


def test_shapes_that_disagree_are_refused(tmp_path):
    t, _ = make_transport()
    path = save_transport_npz(tmp_path / "t.npz", t)
    with np.load(path) as z:
        arrays = dict(z)
    arrays["camera_shape"] = np.array([4, 6])
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(TransportFileError, match=r"camera_shape \(4, 6\) needs 25"):
        load_transport_npz(tmp_path / "bad.npz")
    arrays["camera_shape"] = np.array([5, 6])
    arrays["projector_shape"] = np.array([2, 3])
    np.savez(tmp_path / "bad2.npz", **arrays)
    with pytest.raises(TransportFileError, match="outside projector_shape"):
        load_transport_npz(tmp_path / "bad2.npz")
    with pytest.raises(TransportFileError, match="does not exist"):
        load_transport_npz(tmp_path / "missing.npz")


def test_failed_save_leaves_no_file(tmp_path, monkeypatch):
    t, _ = make_transport()

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(OSError):
        save_transport_npz(tmp_path / "t.npz", t)
    assert not (tmp_path / "t.npz").exists()
