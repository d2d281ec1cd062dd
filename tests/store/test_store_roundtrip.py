"""Round trips through the field store: what is written reads back identically."""

import numpy as np
import pytest

from reflectance6d.store import FieldStore, ViewKey
from reflectance6d.store_layout import camera_model
from reflectance6d.transport import BlockGrid, SparseTransport, Transport, TransportLevel

PROJECTOR = (24, 40)


def _store(tmp_path, name="f.r6d", **kw):
    kw.setdefault("projector_shape", PROJECTOR)
    kw.setdefault("channels", 3)
    kw.setdefault("row_block", 4)
    kw.setdefault("chunk_entries", 700)  # many chunks per array, so slices cross chunk edges
    return FieldStore.create(tmp_path / name, **kw)


@pytest.mark.parametrize("value_dtype", ["float32", "float16"])
@pytest.mark.parametrize("compression", ["pcodec", "blosc"])
def test_position_round_trip_is_bit_identical(tmp_path, views, same_transport, value_dtype, compression):
    s = _store(tmp_path, value_dtype=value_dtype, compression=compression)
    s.write_position(0, views[:2])
    s.write_position(5, views[2])
    r = FieldStore.open(s.path)
    assert r.positions() == [0, 5]
    assert r.keys() == [ViewKey(0, 0), ViewKey(0, 1), ViewKey(5, 0)]
    back = r.read_position(0)
    assert len(back) == 2
    for a, b in zip(views[:2], back):
        same_transport(a, b, dtype=np.dtype(value_dtype))
        assert b.levels[0].matrix.data.dtype == np.float32
    same_transport(views[2], r.read_view(5), dtype=np.dtype(value_dtype))
    assert r.verify().ok


@pytest.mark.parametrize("magnitude", [1.0, 1e-7, 3e5])
def test_float16_values_keep_eleven_bits_at_any_scale(tmp_path, views, magnitude):
    """Transports in radiometric units are often ~1e-7: unscaled float16 would make them
    subnormal or zero. The per-level power-of-two scale keeps 11 significant bits."""
    t0 = views[0]
    levels = tuple(TransportLevel(lv.grid, SparseTransport(lv.matrix.shape, lv.matrix.indptr, lv.matrix.indices,
                                                           (lv.matrix.data * magnitude).astype(np.float32)))
                   for lv in t0.levels)
    t = Transport(t0.camera_shape, t0.projector_shape, levels)
    s = _store(tmp_path, value_dtype="float16")
    s.write_position(0, t)
    back = s.read_view(0)
    for la, lb in zip(t.levels, back.levels):
        a = la.matrix.data.astype(np.float64)
        b = lb.matrix.data.astype(np.float64)
        big = np.abs(a) >= np.abs(a).max() * 2.0**-28  # everything that matters
        assert big.mean() > 0.999
        rel = np.abs(a - b)[big] / np.abs(a)[big]
        assert rel.max() <= 2.0**-11 * 1.0001  # half an ulp of an 11-bit significand
        if magnitude < 1e-4:  # where plain float16 would have failed
            naive = la.matrix.data.astype(np.float16).astype(np.float64)
            assert (np.abs(naive - a)[big] / np.abs(a)[big]).max() > 0.05


def test_slices_read_alone_match_the_full_transport(tmp_path, views):
    s = _store(tmp_path, value_dtype="float32")
    s.write_position(0, views[:2])
    s.write_position(1, views[2:4])
    t = views[1]
    hc, wc = t.camera_shape
    # one level
    lv = s.read_level((0, 1), 1)
    np.testing.assert_array_equal(lv.matrix.indices, t.levels[1].matrix.indices)
    # a block of camera image rows of one level
    rows = s.read_rows((0, 1), 0, (3, 9))
    ref = t.levels[0].matrix.to_dense()[3 * wc : 9 * wc]
    np.testing.assert_array_equal(rows.to_dense(), ref)
    # one camera pixel across every view, coarse levels spread over their blocks
    rf = s.reflectance_function((7, 5))
    assert rf.keys == tuple(s.keys())
    i = 5 * wc + 7
    for k, key in enumerate(rf.keys):
        full = views[key.position * 2 + key.view].to_full(dtype=np.float64).to_dense()[i]
        np.testing.assert_allclose(rf.image(key).reshape(-1, 3), full, rtol=1e-6, atol=1e-9)
    # one projector pixel's image at one view (the transport's column)
    for xy in [(0, 0), (17, 11), (39, 23)]:
        img = s.projector_pixel_image((1, 0), xy)
        col = views[2].to_full(dtype=np.float64).to_dense()[:, xy[1] * PROJECTOR[1] + xy[0]]
        np.testing.assert_allclose(img.reshape(-1, 3), col, rtol=1e-6, atol=1e-9)
        assert img.shape == (hc, wc, 3)


def test_projector_pixel_image_reads_only_row_blocks_that_touch_it(tmp_path, monkeypatch):
    from reflectance6d.store_synthetic import synthetic_transport

    t = synthetic_transport((24, 20), PROJECTOR, nnz_per_pixel=15, indirect_radius=3, rng=2)
    s = _store(tmp_path, value_dtype="float32")
    s.write_position(0, t)
    reads = []
    orig = FieldStore.read_csr_raw

    def spy(self, key, level, pixel_rows=None):
        reads.append(pixel_rows)
        return orig(self, key, level, pixel_rows)

    monkeypatch.setattr(FieldStore, "read_csr_raw", spy)
    s.projector_pixel_image(0, (2, 1))  # top-left corner: only the first row blocks see it
    n_rows = sum(r1 - r0 for r0, r1 in reads)
    assert 0 < n_rows <= s.view_info(0).n_camera / 3
    col = t.to_full(dtype=np.float64).to_dense()[:, 1 * PROJECTOR[1] + 2]
    assert np.count_nonzero(col) > 0


def test_empty_level_and_single_channel(tmp_path):
    hp, wp = 6, 8
    grid = BlockGrid.uniform((hp, wp), 4)
    coarse = SparseTransport.empty((12, grid.n_blocks), channels=1)
    rng = np.random.default_rng(3)
    fine = SparseTransport.from_dense(rng.uniform(0, 1, (12, hp * wp)) * (rng.uniform(0, 1, (12, hp * wp)) < 0.2))
    t = Transport((3, 4), (hp, wp), (TransportLevel(grid, coarse), TransportLevel(BlockGrid.pixels((hp, wp)), fine)))
    s = FieldStore.create(tmp_path / "one.r6d", projector_shape=(hp, wp), channels=1, value_dtype="float32")
    s.write_position(2, t)
    back = s.read_view(2)
    assert back.levels[0].matrix.nnz == 0
    np.testing.assert_array_equal(back.levels[1].matrix.to_dense(), fine.to_dense())
    assert s.verify().ok


def test_calibration_and_metadata_are_stored_as_plain_data(tmp_path, views):
    s = _store(tmp_path, meta={"scene": "synthetic", "rig": {"kind": "mirror-array"}})
    cam_from_world = np.eye(4)
    cam_from_world[:3, 3] = [0.1, -0.2, 1.5]
    cams = [camera_model("LENSMODEL_PINHOLE", [30.0, 30.0, 9.5, 5.5], cam_from_world, views[k].camera_shape)
            for k in range(2)]
    proj = camera_model("LENSMODEL_OPENCV8", [800, 800, 20, 12] + [0.0] * 8, np.eye(4), PROJECTOR, frame="proj")
    capture = {"method": "adaptive-hierarchical", "settings": {"threshold": np.float64(0.01)},
               "frames": np.int64(293), "acquire_s": 1.5, "compute_s": 0.25, "noise": float("nan")}
    s.write_position(4, views[:2], calibration={"projector": proj, "cameras": cams, "board_rms_px": 0.21},
                     capture=capture)
    r = FieldStore.open(s.path)
    assert r.meta == {"scene": "synthetic", "rig": {"kind": "mirror-array"}}
    cal = r.calibration(4)
    assert cal["cameras"][1]["lensmodel"] == "LENSMODEL_PINHOLE"
    np.testing.assert_array_equal(np.asarray(cal["cameras"][0]["cam_from_world"]), cam_from_world)
    assert cal["cameras"][0]["imagersize"] == [views[0].camera_shape[1], views[0].camera_shape[0]]
    assert cal["projector"]["intrinsics"][:2] == [800.0, 800.0]
    assert cal["board_rms_px"] == 0.21
    cm = r.capture_meta(4)
    assert cm["frames"] == 293 and cm["settings"]["threshold"] == 0.01 and cm["noise"] == "NaN"
    assert r.position_info(4)["n_views"] == 2


def test_capture_store_read_back_identical(tmp_path, same_transport):
    """capture → store → read back → the captured transport, bit for bit (float32)."""
    from capture.plan import capture
    from rig.sim.transport_rig import rig_from_transports
    from reflectance6d.store_synthetic import synthetic_transport

    truth = [synthetic_transport((6, 8), (8, 8), nnz_per_pixel=6, channels=1, rng=k) for k in range(2)]
    rig = rig_from_transports(truth)
    result = capture(rig, "brute-force", {"threshold": 0.0})
    s = FieldStore.create(tmp_path / "cap.r6d", projector_shape=(8, 8), channels=1, value_dtype="float32")
    s.write_position(0, result.transports, capture=result.metadata())
    back = s.read_position(0)
    for t, b in zip(result.transports, back):
        same_transport(t, b, dtype=np.float32)
    # and the captured transport is the truth (brute force on a noise-free rig)
    np.testing.assert_allclose(back[0].to_full().to_dense(), truth[0].to_full().to_dense(), rtol=1e-5, atol=1e-7)
    assert s.capture_meta(0)["frames"] == 64


def test_replacing_a_position_needs_replace(tmp_path, views, same_transport):
    from reflectance6d.errors import StoreError

    s = _store(tmp_path, value_dtype="float32")
    s.write_position(0, views[0])
    with pytest.raises(StoreError, match="already committed"):
        s.write_position(0, views[1])
    same_transport(views[0], s.read_view(0))
    s.write_position(0, views[1], replace=True)
    same_transport(views[1], s.read_view(0))
    assert s.verify().ok


def test_open_or_create_checks_settings(tmp_path, views):
    from reflectance6d.errors import StoreError

    path = tmp_path / "run.r6d"
    s = FieldStore.open_or_create(path, projector_shape=PROJECTOR, channels=3)
    s.write_position(0, views[0])
    s2 = FieldStore.open_or_create(path, projector_shape=PROJECTOR, channels=3)
    assert s2.positions() == [0]
    with pytest.raises(StoreError, match="projector_shape"):
        FieldStore.open_or_create(path, projector_shape=(10, 10), channels=3)


def test_bytes_per_entry_beat_three_float32(tmp_path):
    """A realistic-size view stores well under 6 bytes per RGB entry (the seed: 12)."""
    from reflectance6d.store_synthetic import synthetic_transport

    t = synthetic_transport((60, 80), (96, 128), nnz_per_pixel=50, rng=5)
    s = FieldStore.create(tmp_path / "size.r6d", projector_shape=(96, 128), channels=3)
    s.write_position(0, t)
    data_bytes = s.nbytes(0)
    assert data_bytes / t.nnz < 6.0
