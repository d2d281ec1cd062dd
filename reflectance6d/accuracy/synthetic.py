"""Synthetic transports for the hard cases: each isolates one way a capture can fail.

Every function returns a :class:`~reflectance6d.transport.Transport` (float64 data)
that :func:`rig.sim.transport_rig.rig_from_transports` turns into a rig, so every
method can be run on it and scored against it exactly.
"""

from __future__ import annotations

import numpy as np

from reflectance6d.errors import ShapeError
from reflectance6d.transport import SparseTransport, Transport

__all__ = [
    "diagonal_transport",
    "dynamic_range_transport",
    "dense_diffuse_transport",
    "caustic_transport",
    "glass_edge_transport",
    "random_float32_transports",
]


def diagonal_transport(values: np.ndarray, shape: tuple[int, int]) -> Transport:
    """Camera pixel ``i`` sees only projector pixel ``i`` with weight ``values[i]``
    (camera and projector both ``shape``). values : (H·W,) or (H·W, C)."""
    v = np.asarray(values, np.float64)
    n = shape[0] * shape[1]
    if v.shape[0] != n:
        raise ShapeError(f"{v.shape[0]} values for a {shape} diagonal transport ({n} pixels)")
    idx = np.arange(n)
    return Transport.flat(SparseTransport.from_coo(idx, idx, v, (n, n), dtype=np.float64), shape, shape)


def dynamic_range_transport(shape: tuple[int, int] = (8, 8), *, decades: float = 6.0) -> Transport:
    """A diagonal transport whose entries fall log-uniformly from 1 to ``10**-decades``
    in pixel order: a dynamic range of ``10**decades`` within one scene."""
    n = shape[0] * shape[1]
    return diagonal_transport(10.0 ** (-decades * np.arange(n) / (n - 1)), shape)


def dense_diffuse_transport(camera: tuple[int, int], projector: tuple[int, int], *, total: float = 1.0,
                            rng: np.random.Generator) -> Transport:
    """Every camera pixel receives light from every projector pixel (a diffusely lit
    scene, rank one ``u vᵀ`` with positive factors): every pair of blocks conflicts.
    Entries sum to ``total`` per camera pixel on average."""
    nc, npj = camera[0] * camera[1], projector[0] * projector[1]
    u = rng.uniform(0.5, 1.5, nc)
    v = rng.uniform(0.5, 1.5, npj)
    v *= total / v.sum()
    dense = np.outer(u, v)
    return Transport.flat(SparseTransport.from_dense(dense, dtype=np.float64), camera, projector)


def caustic_transport(shape: tuple[int, int] = (16, 16), *, focus_pixel: int | None = None, caustic_energy: float = 2.0,
                      rng: np.random.Generator) -> Transport:
    """A direct-light diagonal (weights 0.5..1) plus one camera pixel on which every
    projector pixel focuses (a caustic: many projector pixels → one camera pixel),
    receiving ``caustic_energy`` in total spread unevenly over the projector."""
    n = shape[0] * shape[1]
    f = n // 2 + shape[1] // 2 if focus_pixel is None else int(focus_pixel)
    rows = [np.arange(n)]
    cols = [np.arange(n)]
    vals = [rng.uniform(0.5, 1.0, n)]
    w = rng.uniform(0.2, 1.0, n)
    rows.append(np.full(n, f))
    cols.append(np.arange(n))
    vals.append(caustic_energy * w / w.sum())
    m = SparseTransport.from_coo(np.concatenate(rows), np.concatenate(cols), np.concatenate(vals), (n, n), dtype=np.float64)
    return Transport.flat(m, shape, shape)


def glass_edge_transport(camera: tuple[int, int], projector: tuple[int, int], *, sparse_nnz: int = 3,
                         edge_nnz: int = 60, edge_rows: np.ndarray | None = None,
                         rng: np.random.Generator) -> tuple[Transport, np.ndarray]:
    """Rows with ``sparse_nnz`` non-zeros (ordinary surfaces) and, on a band of
    "glass edge" rows, ``edge_nnz`` non-zeros (light refracted from many places).
    Returns (transport, edge_rows)."""
    nc, npj = camera[0] * camera[1], projector[0] * projector[1]
    if edge_nnz > npj or sparse_nnz > npj:
        raise ShapeError(f"cannot place {edge_nnz} non-zeros in a row of {npj} projector pixels")
    if edge_rows is None:
        edge_rows = np.arange(camera[1] * (camera[0] // 2), camera[1] * (camera[0] // 2 + 1))
    edge = np.zeros(nc, bool)
    edge[edge_rows] = True
    rows, cols, vals = [], [], []
    for i in range(nc):
        k = edge_nnz if edge[i] else sparse_nnz
        c = rng.choice(npj, k, replace=False)
        v = rng.uniform(0.2, 1.0, k)
        rows.append(np.full(k, i))
        cols.append(c)
        vals.append(v / v.sum())
    m = SparseTransport.from_coo(np.concatenate(rows), np.concatenate(cols), np.concatenate(vals), (nc, npj), dtype=np.float64)
    return Transport.flat(m, camera, projector), np.flatnonzero(edge)


def random_float32_transports(n: int, camera: tuple[int, int], projector: tuple[int, int], *, channels: int = 3,
                              density: float = 0.3, rng: np.random.Generator) -> list[Transport]:
    """``n`` positions of float32 transport whose values span six decades (1e-3 .. 1e3),
    the input of the 80-position accumulation hard case."""
    out = []
    nc, npj = camera[0] * camera[1], projector[0] * projector[1]
    for _ in range(n):
        mask = rng.uniform(size=(nc, npj)) < density
        r, c = np.nonzero(mask)
        v = 10.0 ** rng.uniform(-3, 3, (r.size, channels))
        out.append(Transport.flat(SparseTransport.from_coo(r, c, v, (nc, npj), dtype=np.float32), camera, projector))
    return out
