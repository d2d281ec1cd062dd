"""The transport file: one position's full-resolution transport as a ``.npz``.

Layout (all arrays, read with ``np.load(..., allow_pickle=False)``):

===================  ==========================  ==========================================
key                  shape / dtype               meaning
===================  ==========================  ==========================================
``format``           () str                      ``"reflectance6d-transport"``
``version``          () int                      1
``camera_shape``     (2,) int                    (Hc, Wc); rows are ``i = y * Wc + x``
``projector_shape``  (2,) int                    (Hp, Wp); columns are ``j = y * Wp + x``
``indptr``           (Hc*Wc + 1,) int64          CSR row pointers
``indices``          (nnz,) int32                CSR column indices
``data``             (nnz, C) float16/32/64      one value per colour channel
===================  ==========================  ==========================================

A plain ``scipy.sparse.save_npz`` file (one channel) is also accepted when the camera
and projector shapes are given by the caller.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from .errors import TransportFileError
from .transport import SparseTransport, Transport

__all__ = ["save_transport_npz", "load_transport_npz", "FORMAT"]

FORMAT = "reflectance6d-transport"


def save_transport_npz(path: str | os.PathLike, transport: Transport, *, dtype=np.float32) -> Path:
    """Write ``transport`` expanded to full resolution. Written atomically (temp + rename)."""
    path = Path(path)
    full = transport.to_full(dtype=dtype)
    tmp = path.with_name(path.name + ".partial.npz")
    np.savez_compressed(
        tmp,
        format=np.array(FORMAT),
        version=np.array(1),
        camera_shape=np.array(transport.camera_shape, np.int64),
        projector_shape=np.array(transport.projector_shape, np.int64),
        indptr=full.indptr,
        indices=full.indices,
        data=full.data,
    )
    os.replace(tmp, path)
    return path


def load_transport_npz(
    path: str | os.PathLike,
    *,
    camera_shape: tuple[int, int] | None = None,
    projector_shape: tuple[int, int] | None = None,
) -> Transport:
    """Read a transport file (this project's layout, or scipy's ``save_npz``)."""
    path = Path(path)
    if not path.is_file():
        raise TransportFileError(f"transport file {str(path)!r} does not exist")
    try:
        z = np.load(path, allow_pickle=False)
    except Exception as exc:  # noqa: BLE001 - re-raised with the file name
        raise TransportFileError(f"{str(path)!r} is not a readable .npz file: {exc}") from exc
    with z:
        keys = set(z.files)
        if "format" in keys and "shape" not in keys:
            if str(z["format"]) != FORMAT:
                raise TransportFileError(f"{str(path)!r} has format {str(z['format'])!r}, expected {FORMAT!r}")
            missing = {"camera_shape", "projector_shape", "indptr", "indices", "data"} - keys
            if missing:
                raise TransportFileError(f"{str(path)!r} lacks keys {sorted(missing)}")
            cam = tuple(int(v) for v in z["camera_shape"])
            proj = tuple(int(v) for v in z["projector_shape"])
            indptr, indices, data = z["indptr"], z["indices"], z["data"]
            if data.ndim == 1:
                data = data[:, None]
        elif {"indptr", "indices", "data", "shape"} <= keys:
            if camera_shape is None or projector_shape is None:
                raise TransportFileError(
                    f"{str(path)!r} is a plain scipy sparse file: pass camera_shape and projector_shape"
                )
            m = sp.load_npz(path).tocsr()
            m.sum_duplicates()
            m.sort_indices()
            cam, proj = tuple(camera_shape), tuple(projector_shape)
            indptr, indices, data = m.indptr, m.indices, m.data[:, None]
        else:
            raise TransportFileError(f"{str(path)!r} has keys {sorted(keys)}; not a transport file")
    n_cam, n_proj = cam[0] * cam[1], proj[0] * proj[1]
    if indptr.shape != (n_cam + 1,):
        raise TransportFileError(
            f"{str(path)!r}: indptr has {indptr.shape[0]} entries but camera_shape {cam} needs {n_cam + 1}"
        )
    if indices.size and (indices.min() < 0 or indices.max() >= n_proj):
        raise TransportFileError(
            f"{str(path)!r}: column index {int(indices.max())} outside projector_shape {proj} ({n_proj} pixels)"
        )
    if data.shape[0] != indices.shape[0] or indptr[-1] != indices.shape[0]:
        raise TransportFileError(
            f"{str(path)!r}: {indices.shape[0]} indices, {data.shape[0]} values, indptr ends at {int(indptr[-1])}"
        )
    if not np.all(np.isfinite(data)):
        raise TransportFileError(f"{str(path)!r}: data contains NaN or infinite values")
    if np.any(np.diff(indptr) < 0):
        raise TransportFileError(f"{str(path)!r}: indptr is not non-decreasing")
    rows = np.repeat(np.arange(n_cam), np.diff(indptr))
    # from_coo canonicalises (sorted, duplicates summed) whatever the writer did
    m = SparseTransport.from_coo(rows, indices, data, (n_cam, n_proj), dtype=data.dtype)
    return Transport.flat(m, cam, proj)
