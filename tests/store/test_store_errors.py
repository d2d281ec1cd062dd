"""Bad input to the store: clear errors naming the problem, and nothing written."""

import json

import numpy as np
import pytest
import zarr

from reflectance6d.errors import ConfigError, SchemaError, ShapeError, StoreError
from reflectance6d.store import FieldStore
from reflectance6d.store_commit import try_position_lock, _unlock
from reflectance6d.store_synthetic import synthetic_transport
from reflectance6d.transport import SparseTransport, Transport

PROJECTOR = (24, 40)


@pytest.fixture
def store(tmp_path):
    return FieldStore.create(tmp_path / "f.r6d", projector_shape=PROJECTOR, channels=3, row_block=4)


def _no_position_written(store, position):
    assert not (store.path / "positions" / f"p{position:06d}").exists()
    assert store.positions() == [] or position not in store.positions()


def test_missing_store(tmp_path):
    with pytest.raises(StoreError, match="does not exist"):
        FieldStore.open(tmp_path / "nope.r6d")


def test_foreign_zarr_store(tmp_path):
    zarr.open_group(str(tmp_path / "other.zarr"), mode="w", attributes={"title": "someone else's"})
    with pytest.raises(StoreError, match="not a reflectance6d field"):
        FieldStore.open(tmp_path / "other.zarr")
    (tmp_path / "plain").mkdir()
    with pytest.raises(StoreError, match="no zarr.json"):
        FieldStore.open(tmp_path / "plain")
    zarr.create_array(str(tmp_path / "arr.zarr"), shape=(3,), dtype="f4")
    with pytest.raises(StoreError, match="'array'"):
        FieldStore.open(tmp_path / "arr.zarr")


def test_newer_schema(store):
    meta_path = store.path / "zarr.json"
    meta = json.loads(meta_path.read_text())
    meta["attributes"]["reflectance6d"]["schema_version"] = 99
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(SchemaError, match="schema_version 99.*upgrade"):
        FieldStore.open(store.path)


def test_create_refuses_to_overwrite(store):
    with pytest.raises(StoreError, match="already exists"):
        FieldStore.create(store.path, projector_shape=PROJECTOR)


def test_an_interrupted_create_leaves_no_field_and_the_next_create_succeeds(tmp_path, monkeypatch):
    """A field is built in a hidden sibling and renamed into place: a creation that dies
    half-way (here: the positions group fails) leaves nothing at the path, so a rerun's
    open_or_create creates it; a sibling left by a killed writer is removed once stale,
    a fresh one (another writer's, in progress) is left alone."""
    import os
    import time

    import reflectance6d.store as store_mod

    path = tmp_path / "runs" / "f.r6d"
    real = zarr.open_group

    def dies_on_positions(*args, **kwargs):
        if kwargs.get("path") == "positions":
            raise KeyboardInterrupt("killed")
        return real(*args, **kwargs)

    monkeypatch.setattr(zarr, "open_group", dies_on_positions)
    with pytest.raises(KeyboardInterrupt):
        FieldStore.create(path, projector_shape=PROJECTOR)
    monkeypatch.setattr(zarr, "open_group", real)
    assert not path.exists() and list(path.parent.iterdir()) == []
    stale = path.parent / ".f.r6d.creating-old"
    fresh = path.parent / ".f.r6d.creating-new"
    for d in (stale, fresh):
        d.mkdir()
        (d / "zarr.json").write_text("{}")
    old = time.time() - 2 * store_mod._STALE_CREATE_S
    os.utime(stale, (old, old))
    s = FieldStore.open_or_create(path, projector_shape=PROJECTOR, channels=3)
    assert s.positions() == [] and FieldStore.open(path).projector_shape == PROJECTOR
    assert sorted(p.name for p in path.parent.iterdir()) == [".f.r6d.creating-new", "f.r6d"]
    # overwrite replaces a field in one rename too
    FieldStore.create(path, projector_shape=(6, 8), overwrite=True)
    assert FieldStore.open(path).projector_shape == (6, 8)


@pytest.mark.parametrize(
    "make, exc, message",
    [
        (lambda: synthetic_transport((6, 8), (12, 40), nnz_per_pixel=5, rng=0), ShapeError, "projector_shape"),
        (lambda: synthetic_transport((6, 8), PROJECTOR, nnz_per_pixel=5, channels=1, rng=0), ShapeError, "1 channels"),
        (lambda: "not a transport", ShapeError, "expected a Transport"),
    ],
)
def test_wrong_transports_write_nothing(store, make, exc, message):
    with pytest.raises(exc, match=message):
        store.write_position(1, make())
    _no_position_written(store, 1)


def test_nan_and_inf_write_nothing(store):
    good = synthetic_transport((6, 8), PROJECTOR, nnz_per_pixel=5, rng=0)
    m = good.levels[0].matrix
    for bad_value, message in [(np.nan, "NaN or infinite"), (np.inf, "NaN or infinite")]:
        data = m.data.copy()
        data[3, 1] = bad_value
        bad = Transport.flat(SparseTransport(m.shape, m.indptr, m.indices, data), (6, 8), PROJECTOR)
        with pytest.raises(ShapeError, match=message):
            store.write_position(2, [good, bad])  # the good first view is not written either
        _no_position_written(store, 2)


def test_column_out_of_range_writes_nothing(store):
    good = synthetic_transport((6, 8), PROJECTOR, nnz_per_pixel=5, rng=0)
    m = good.levels[0].matrix
    idx = m.indices.copy()
    idx[0] = PROJECTOR[0] * PROJECTOR[1] + 5
    bad = Transport.flat(SparseTransport(m.shape, m.indptr, idx, m.data), (6, 8), PROJECTOR)
    with pytest.raises(ShapeError, match="column index range"):
        store.write_position(0, bad)
    _no_position_written(store, 0)


@pytest.mark.parametrize(
    "calibration, message",
    [
        ({"cameras": [{"lensmodel": "LENSMODEL_PINHOLE", "intrinsics": [1, 1, 1, 1]}] * 2}, "2 camera models for 1 views"),
        ({"camera": {"lensmodel": "PINHOLE", "intrinsics": [1, 1, 1, 1]}}, "not an mrcal lens model"),
        ({"camera": {"lensmodel": "LENSMODEL_OPENCV8", "intrinsics": [1, 1, 1, 1]}}, "needs 12"),
        ({"camera": {"lensmodel": "LENSMODEL_PINHOLE", "intrinsics": [1, 1, 1, 1], "cam_from_world": np.ones((4, 4))}},
         "not a rigid transform"),
        ({"camera": {"lensmodel": "LENSMODEL_PINHOLE", "intrinsics": [1, 1, 1, 1], "imagersize": [10, 10]}},
         "disagrees with the transport's camera shape"),
        ({"camera": {"lensmodel": "LENSMODEL_PINHOLE", "intrinsics": [1, 1, 1, 1]}, "note": object()}, "only plain data"),
    ],
)
def test_bad_calibration_writes_nothing(store, calibration, message):
    t = synthetic_transport((6, 8), PROJECTOR, nnz_per_pixel=5, rng=0)
    with pytest.raises(ConfigError, match=message):
        store.write_position(0, t, calibration=calibration)
    _no_position_written(store, 0)


def test_read_only_store_refuses_writes(store):
    r = FieldStore.open(store.path)
    with pytest.raises(StoreError, match="read-only"):
        r.write_position(0, synthetic_transport((6, 8), PROJECTOR, nnz_per_pixel=5, rng=0))


def test_unknown_positions_and_views(store):
    store.write_position(0, synthetic_transport((6, 8), PROJECTOR, nnz_per_pixel=5, rng=0))
    with pytest.raises(StoreError, match=r"position 7 is not in field .* it has \[0\]"):
        store.read_view(7)
    with pytest.raises(StoreError, match="has views \\[0\\], not 3"):
        store.read_view((0, 3))
    with pytest.raises(ShapeError, match="outside"):
        store.reflectance_function((8, 0))
    with pytest.raises(ConfigError, match="view key"):
        store.read_view("0:x")


def test_damage_is_found_by_verify(store):
    t = synthetic_transport((12, 16), PROJECTOR, nnz_per_pixel=10, rng=0)
    store.write_position(0, t)
    store.write_position(1, t)
    chunk = next((store.path / "positions" / "p000001" / "v000" / "l00" / "data" / "c").rglob("*"))
    while chunk.is_dir():
        chunk = next(chunk.iterdir())
    chunk.unlink()  # a missing chunk would read as zeros
    rep = FieldStore.open(store.path).verify()
    assert rep.committed_ok == [0]
    assert 1 in rep.corrupt and "digest" in rep.corrupt[1]
    assert not rep.ok


def test_uncommitted_leftover_is_reported_and_cleaned(store):
    t = synthetic_transport((6, 8), PROJECTOR, nnz_per_pixel=5, rng=0)
    store.write_position(0, t)
    store.write_position(1, t)
    (store.path / "positions" / "p000001" / "COMMIT.json").unlink()  # as if killed before the marker
    (store.path / "positions" / "p000000" / "stray.1234.partial").write_bytes(b"x")
    r = FieldStore.open(store.path)
    assert r.positions() == [0] and r.incomplete_positions() == [1]
    with pytest.raises(StoreError, match="not committed"):
        r.read_view(1)
    rep = r.verify()
    assert rep.incomplete == [1] and rep.in_progress == [] and rep.stray_files == ["positions/p000000/stray.1234.partial"]
    # a position another live writer holds is left alone by cleanup
    fd = try_position_lock(store.path, 1)
    try:
        w = FieldStore.open(store.path, "a")
        assert w.incomplete_positions() == [1]
        assert FieldStore.open(store.path).verify().in_progress == [1]
    finally:
        _unlock(fd)
    w = FieldStore.open(store.path, "a")  # lock free now: cleaned up
    assert w.incomplete_positions() == [] and w.verify().ok
    w.write_position(1, t)
    assert w.positions() == [0, 1]
