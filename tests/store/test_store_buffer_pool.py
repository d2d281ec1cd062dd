"""Spare light buffers: reused between duals, never shared by two at once, never stale."""

import pickle
import threading

import numpy as np
import pytest

from reflectance6d import relight
from reflectance6d.buffer_pool import BufferPool
from reflectance6d.errors import ShapeError
from reflectance6d.relight_packed import PackedColumns
from reflectance6d.relight_tasks import MemorySource
from reflectance6d.store import FieldStore

PROJECTOR = (24, 40)


def test_pool_hands_back_what_was_given_up_to_its_limit_per_kind():
    pool = BufferPool(per_kind=2)
    made = []

    def make(shape=(5, 4), dtype=np.float32):
        made.append(np.empty(shape, dtype))
        return made[-1]

    a, b, c = (pool.take((5, 4), np.float32, make) for _ in range(3))
    assert len(made) == 3 and pool.nbytes == 0
    pool.give([a, b, c, a])  # the third is beyond the limit; a given twice is kept once
    assert pool.nbytes == 2 * a.nbytes
    got = {id(pool.take((5, 4), np.float32, make)) for _ in range(2)}
    assert got == {id(a), id(b)} and len(made) == 3
    # another shape or dtype is another kind
    pool.give([a])
    assert pool.take((5, 4), np.float64, lambda: make((5, 4), np.float64)).dtype == np.float64
    assert pool.take((6, 4), np.float32, lambda: make((6, 4))).shape == (6, 4)
    assert pool.take((5, 4), np.float32, make) is a
    # a copy sent to another process brings no spares
    pool.give([a, b])
    copy = pickle.loads(pickle.dumps(pool))
    assert copy.per_kind == 2 and copy.nbytes == 0 and pool.nbytes == 2 * a.nbytes
    with pytest.raises(ValueError):
        BufferPool(per_kind=-1)


def test_pool_never_hands_one_array_to_two_takers():
    pool = BufferPool(per_kind=4)
    pool.give([np.empty((3, 4)) for _ in range(4)])
    held, lock = [], threading.Lock()

    def worker():
        for _ in range(500):
            a = pool.take((3, 4), np.float64, lambda: np.empty((3, 4)))
            with lock:
                assert all(h is not a for h in held)
                held.append(a)
            with lock:
                held.remove(a)
            pool.give([a])

    ts = [threading.Thread(target=worker) for _ in range(4)]
    [t.start() for t in ts]
    [t.join() for t in ts]
    assert pool.nbytes <= 4 * np.empty((3, 4)).nbytes


def test_repeated_and_concurrent_duals_reuse_lights_without_mixing_them(tmp_path, views):
    """The second dual fills the first's light arrays again (no new ones); different
    lights then give their own image, not the last one's; two duals at once on one
    source each get their own buffers and images."""
    s = FieldStore.create(tmp_path / "b.r6d", projector_shape=PROJECTOR, channels=3, row_block=4)
    s.write_position(0, views[:2])
    s.write_position(1, views[2:4])
    mem = MemorySource.from_store(s, transposed=True)
    keys = mem.keys()
    rng = np.random.default_rng(3)
    light_sets = [{k: rng.uniform(0, 1, views[0].camera_shape + (3,)) for k in keys} for _ in range(4)]
    refs = [relight.dual(s, lights) for lights in light_sets]  # rows from the store: no pool

    def close(img, ref):
        return np.abs(img - ref).max() <= 1e-6 * np.abs(ref).max()

    first = relight.dual(mem, light_sets[0], product="columns", executor="threads:2")
    spare_ids = {id(a) for spares in mem._light_buffers._spares.values() for a in spares}
    n_spare = mem._light_buffers.nbytes
    n_camera = views[0].camera_shape[0] * views[0].camera_shape[1]
    assert len(spare_ids) == len(keys) and n_spare == len(keys) * n_camera * 16  # (n, 4) float32 each
    second = relight.dual(mem, light_sets[1], product="columns", executor="threads:2")
    assert {id(a) for spares in mem._light_buffers._spares.values() for a in spares} == spare_ids
    assert mem._light_buffers.nbytes == n_spare
    assert close(first, refs[0]) and close(second, refs[1]) and not close(second, refs[0])
    np.testing.assert_array_equal(relight.dual(mem, light_sets[0], product="columns"), first)

    results = {}

    def relight_in_thread(i):
        for _ in range(5):
            results.setdefault(i, []).append(relight.dual(mem, light_sets[i], product="columns", executor="threads:2"))

    ts = [threading.Thread(target=relight_in_thread, args=(i,)) for i in (2, 3)]
    [t.start() for t in ts]
    [t.join() for t in ts]
    assert all(close(img, refs[i]) for i in (2, 3) for img in results[i])
    assert mem._light_buffers.nbytes == n_spare  # two duals at once took 8 arrays; 4 (one per view) are kept
    held = mem.nbytes
    mem.drop_spare_lights()
    assert mem.nbytes == held - n_spare and mem._light_buffers.nbytes == 0
    assert close(relight.dual(mem, light_sets[3], product="columns"), refs[3])


def test_light_buffers_of_the_wrong_kind_are_refused():
    y = np.ones((6, 3))
    with pytest.raises(ShapeError, match="light buffer"):
        PackedColumns.light(y, out=np.zeros((6, 4)))  # float64, not float32
    with pytest.raises(ShapeError, match="light buffer"):
        PackedColumns.light(y, out=np.zeros((5, 4), np.float32))
    with pytest.raises(ShapeError, match="light buffer"):
        PackedColumns.light(y, out=np.zeros((4, 6), np.float32).T)
    buf = np.full((6, 4), 7.0, np.float32)
    x, factor = PackedColumns.light(y, out=buf)
    assert x is buf and factor == 1.0 and np.array_equal(buf, np.tile([1, 1, 1, 0], (6, 1)))
