"""Relighting from the store equals relighting from memory (Transport.dual / primal)."""

import numpy as np
import pytest

from reflectance6d import relight
from reflectance6d.errors import ConfigError, ShapeError, StoreError
from reflectance6d.relight_tasks import MemorySource
from reflectance6d.store import FieldStore, ViewKey

PROJECTOR = (24, 40)


def _key(k):
    return ViewKey(k // 2, k % 2)


@pytest.fixture
def stored(tmp_path, views):
    s = FieldStore.create(tmp_path / "f.r6d", projector_shape=PROJECTOR, channels=3, row_block=4,
                          chunk_entries=700, value_dtype="float32", durable=False)
    for p in range(3):
        s.write_position(p, views[2 * p : 2 * p + 2])
    return s


def _rel(a, b):
    return float(np.abs(a - b).max() / np.abs(b).max())


@pytest.mark.parametrize("upsample", ["bicubic", "box"])
def test_dual_light_field_store_equals_memory(stored, views, upsample):
    rng = np.random.default_rng(1)
    lights = {_key(k): rng.uniform(0, 1, views[k].camera_shape + (3,)) for k in range(6)}
    reference = sum(views[k].dual(lights[_key(k)], upsample=upsample) for k in range(6))
    got = relight.dual(stored, lights, upsample=upsample)
    assert got.shape == PROJECTOR + (3,) and got.dtype == np.float64
    assert _rel(got, reference) < 1e-12
    mem = relight.dual({_key(k): views[k] for k in range(6)}, lights, upsample=upsample, executor="threads:2")
    assert _rel(mem, reference) < 1e-12
    loaded = relight.dual(MemorySource.from_store(stored), lights, upsample=upsample)
    assert _rel(loaded, reference) < 1e-12
    # the same light field as one array in keys() order
    arr = np.stack([lights[k] for k in stored.keys()])
    assert _rel(relight.dual(stored, arr, upsample=upsample), reference) < 1e-12


def test_float16_store_relights_like_its_values(tmp_path, views):
    s = FieldStore.create(tmp_path / "h.r6d", projector_shape=PROJECTOR, channels=3, row_block=4)
    s.write_position(0, views[:2])
    rng = np.random.default_rng(2)
    lights = {ViewKey(0, v): rng.uniform(0, 1, views[v].camera_shape) for v in range(2)}
    ref16 = 0
    for v in range(2):
        t = s.read_view((0, v))  # float16 values, widened exactly to float32
        ref16 = ref16 + t.dual(lights[ViewKey(0, v)])
    got = relight.dual(s, lights)
    assert _rel(got, ref16) < 1e-12
    ref32 = sum(views[v].dual(lights[ViewKey(0, v)]) for v in range(2))
    assert _rel(got, ref32) < 2e-3  # float16 keeps ~3 digits


def test_primal_store_equals_memory(stored, views):
    rng = np.random.default_rng(3)
    pattern = rng.uniform(0, 1, PROJECTOR + (3,))
    got = relight.primal(stored, pattern, executor="threads:2")
    assert sorted(got) == stored.keys()
    for k in range(6):
        ref = views[k].primal(pattern)
        assert _rel(got[_key(k)], ref) < 1e-12
    grey = relight.primal(stored, pattern[:, :, 0], keys=[(1, 0)])
    assert _rel(grey[ViewKey(1, 0)], views[2].primal(pattern[:, :, 0])) < 1e-12
    # in memory: one task per worker, so a task's array for a whole view becomes its
    # image; split rows are summed into a new one; the same sums, the same order
    mem = MemorySource.from_store(stored)
    images = [relight.primal(mem, pattern, executor=ex) for ex in ("serial", "threads:2", "threads:5")]
    for k in range(6):
        assert _rel(images[0][_key(k)], views[k].primal(pattern)) < 1e-12
        for other in images[1:]:
            np.testing.assert_array_equal(other[_key(k)], images[0][_key(k)])


@pytest.mark.parametrize("executor", ["processes:2", "dask-local:1"])
def test_process_and_dask_executors_give_the_same_image(stored, views, executor):
    rng = np.random.default_rng(4)
    lights = {_key(k): rng.uniform(0, 1, views[k].camera_shape + (3,)) for k in range(6)}
    serial = relight.dual(stored, lights)
    assert _rel(relight.dual(stored, lights, executor=executor), serial) < 1e-13
    # scalar weights travel as read-only broadcasts: their slices pickle to the workers
    weights = {_key(k): 0.5 + k for k in range(6)}
    assert _rel(relight.area_light(stored, weights, executor=executor), relight.area_light(stored, weights)) < 1e-13


def test_mirror_array_area_light_is_the_sum_of_its_16_point_lights(tmp_path):
    from rig.sim.build import build_rig
    from rig.sim.scene import load_scene

    scene = load_scene("mirror-array", projector=(32, 32), camera=(64, 64))
    truth = build_rig(scene, ideal=True).ground_truth(dtype=np.float32)
    assert len(truth) == 16
    s = FieldStore.create(tmp_path / "mirror.r6d", projector_shape=(32, 32), channels=1, value_dtype="float32",
                          row_block=4, meta={"scene": "mirror-array"})
    s.write_position(0, truth)
    assert s.keys() == [ViewKey(0, v) for v in range(16)]
    area = relight.area_light(s, executor="threads:2")
    singles = [relight.point_light(s, (0, v)) for v in range(16)]
    assert _rel(area, np.sum(singles, axis=0)) < 1e-12
    ref = sum(t.dual(np.ones(t.camera_shape)) for t in truth)
    assert _rel(area, ref) < 1e-12
    # each virtual light sees the scene from its own place: the single images differ
    assert min(_rel(singles[0], singles[v]) for v in range(1, 16)) > 0.05
    # weighted area light over a subset
    w = {(0, v): 0.25 * (v + 1) for v in range(0, 16, 3)}
    sub = relight.area_light(s, w)
    assert _rel(sub, sum(0.25 * (v + 1) * singles[v] for v in range(0, 16, 3))) < 1e-12


def test_point_light_spot_and_matte(stored, views):
    key = ViewKey(1, 1)
    t = views[3]
    spot = relight.spot_pattern(t.camera_shape, (6.0, 3.0), 2.5)
    assert spot[3, 6] == 1.0 and spot[3, 10] == 0.0 and 0 < spot.sum() < spot.size
    got = relight.point_light(stored, key, aim=(6.0, 3.0), radius_px=2.5, intensity=2.0)
    assert _rel(got, 2.0 * t.dual(spot)) < 1e-12  # row blocks without light are skipped, still exact
    image = np.random.default_rng(5).uniform(0, 1, t.camera_shape + (3,))
    assert _rel(relight.matte(stored, key, image), t.dual(image)) < 1e-12


def test_directional_point_light_uses_the_stored_calibration(tmp_path):
    import mrcal

    from rig.sim.build import build_rig
    from rig.sim.scene import load_scene

    scene = load_scene("array", projector=(32, 32), camera=(24, 32))
    truth = build_rig(scene, ideal=True).ground_truth(dtype=np.float32)
    s = FieldStore.create(tmp_path / "array.r6d", projector_shape=(32, 32), channels=scene.channels,
                          value_dtype="float32")
    s.write_position(0, truth, calibration={"cameras": list(scene.cameras)})  # ViewModel objects accepted
    cam = scene.cameras[2]
    target = np.array([-0.05, 0.05, 0.05])  # the ball
    d = target - cam.center_in_world
    got = relight.point_light(s, (0, 2), direction_in_world=d, half_angle_rad=np.radians(4))
    cal = s.calibration(0)["cameras"][2]
    cone = relight.cone_pattern(cal, cam.shape, d, np.radians(4))
    assert _rel(got, truth[2].dual(cone)) < 1e-12
    # the cone is centred where the direction projects
    q = mrcal.project(cam.cam_from_world[:3, :3] @ d, cam.lensmodel, cam.intrinsics)
    yy, xx = np.mgrid[0 : cam.shape[0], 0 : cam.shape[1]]
    centroid = np.array([(cone * xx).sum(), (cone * yy).sum()]) / cone.sum()
    assert np.hypot(*(centroid - q)) < 0.5
    assert 4 < cone.sum() < cone.size / 4


def test_bad_lights_are_rejected_before_any_work(stored, views):
    t = views[0]
    with pytest.raises(ShapeError, match="NaN or infinite"):
        bad = np.ones(t.camera_shape)
        bad[2, 3] = np.nan
        relight.matte(stored, (0, 0), bad)
    with pytest.raises(ShapeError, match=r"has shape \(5, 5\), expected \(12, 20\)"):
        relight.matte(stored, (0, 0), np.ones((5, 5)))
    with pytest.raises(ShapeError, match="2 channels"):
        relight.matte(stored, (0, 0), np.ones(t.camera_shape + (2,)))
    with pytest.raises(ShapeError, match="4 patterns, the field has 6 views"):
        relight.dual(stored, np.ones((4,) + t.camera_shape))
    with pytest.raises(StoreError, match="does not have"):
        relight.dual(stored, {(9, 0): 1.0})
    with pytest.raises(ShapeError, match="empty"):
        relight.dual(stored, {})
    with pytest.raises(ShapeError, match="not finite"):
        relight.area_light(stored, {(0, 0): float("inf")})
    with pytest.raises(ConfigError, match="upsample"):
        relight.dual(stored, {(0, 0): 1.0}, upsample="nearest")
    with pytest.raises(ConfigError, match="either aim"):
        relight.point_light(stored, (0, 0), aim=(1, 1), direction_in_world=(0, 0, 1))
    with pytest.raises(StoreError, match="no camera calibration"):
        relight.point_light(stored, (0, 0), direction_in_world=(0, 0, 1), half_angle_rad=0.1)
    with pytest.raises(ShapeError, match="projector pattern has shape"):
        relight.primal(stored, np.ones((3, 3)))
    with pytest.raises(ConfigError, match="executor"):
        relight.dual(stored, {(0, 0): 1.0}, executor="gpu")


def test_loading_and_transposing_on_threads_gives_the_same_arrays(stored, views):
    """from_store reads views on worker threads (and builds the transposes there): the
    arrays are those of a one-thread load, in the same order; bad worker counts and
    failures in a worker surface as errors."""
    one = MemorySource.from_store(stored, workers=1, transposed=True)
    many = MemorySource.from_store(stored, workers=3, transposed=True)
    assert many.keys() == one.keys() == stored.keys()
    for key in one.keys():
        for a_lv, b_lv in zip(one._views[key], many._views[key], strict=True):
            for a, b in zip(a_lv[1:4], b_lv[1:4], strict=True):
                np.testing.assert_array_equal(a, b)
            assert a_lv[4] == b_lv[4]
        for level in range(len(one._views[key])):
            assert many.has_transposed(key, level)
            ta, tb = one.columns(key, level), many.columns(key, level)
            np.testing.assert_array_equal(ta.indptr, tb.indptr)
            np.testing.assert_array_equal(ta.values, tb.values)
    with pytest.raises(ConfigError, match="workers=0"):
        MemorySource.from_store(stored, workers=0)
    with pytest.raises(StoreError, match="position 7"):
        MemorySource.from_store(stored, keys=[(0, 0), (7, 0), (1, 0)], workers=2)
