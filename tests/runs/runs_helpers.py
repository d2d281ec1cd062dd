"""Shared helpers of the capture-run tests (imported by name; conftest.py puts this folder
on ``sys.path``): synthetic transports, run files, field comparison."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from reflectance6d.transport import SparseTransport, Transport
from reflectance6d.transport_file import save_transport_npz

HERE = Path(__file__).resolve().parent


def synthetic_transports(n: int, camera=(5, 6), projector=(4, 4), *, per_column: int = 3, seed: int = 1) -> list[Transport]:
    """n random flat transports: ``per_column`` entries in [0.1, 1] per projector pixel."""
    rng = np.random.default_rng(seed)
    out = []
    n_cam, n_proj = camera[0] * camera[1], projector[0] * projector[1]
    for _ in range(n):
        rows = rng.integers(0, n_cam, per_column * n_proj)
        cols = np.repeat(np.arange(n_proj), per_column)
        vals = rng.uniform(0.1, 1.0, rows.size)
        out.append(Transport.flat(SparseTransport.from_coo(rows, cols, vals, (n_cam, n_proj)), camera, projector))
    return out


def write_transport_run(folder: Path, transports, *, name="synthetic", layout="stations", extra=None) -> Path:
    """Transport files + a run YAML capturing them by brute force into folder/out/field.r6d."""
    folder.mkdir(parents=True, exist_ok=True)
    files = []
    for k, t in enumerate(transports):
        save_transport_npz(folder / f"t{k}.npz", t)
        files.append(f"t{k}.npz")
    cfg = {
        "name": name,
        "rig": {"kind": "transports", "files": files, "layout": layout},
        "method": {"name": "brute-force", "settings": {"threshold": 0.0}},
        "output": {"field": str(folder / "out" / "field.r6d"), "value_dtype": "float32"},
    }
    for k, v in (extra or {}).items():
        cfg[k] = v
    path = folder / "run.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


def field_arrays(path) -> dict:
    """{position: [(indptr, indices, data) per level per view]} of a committed field."""
    from reflectance6d.store import FieldStore

    store = FieldStore.open(path)
    out = {}
    for p in store.positions():
        views = []
        for t in store.read_position(p):
            views.append([(lv.matrix.indptr.copy(), lv.matrix.indices.copy(), lv.matrix.data.copy()) for lv in t.levels])
        out[p] = views
    return out


def assert_fields_equal(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b), f"positions differ: {sorted(a)} vs {sorted(b)}"
    for p in a:
        assert len(a[p]) == len(b[p])
        for va, vb in zip(a[p], b[p]):
            assert len(va) == len(vb)
            for (ia, xa, da), (ib, xb, db) in zip(va, vb):
                np.testing.assert_array_equal(ia, ib)
                np.testing.assert_array_equal(xa, xb)
                np.testing.assert_array_equal(da, db)
