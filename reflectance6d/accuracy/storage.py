"""Stored size of a captured field: the CSR size and the field store's measured size."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Sequence

from reflectance6d.transport import Transport

__all__ = ["csr_bytes", "measured_store_bytes", "INDEX_BYTES", "VALUE_BYTES", "INDPTR_BYTES"]

INDEX_BYTES = 4  # int32 column index per entry
VALUE_BYTES = 4  # float32 per channel per entry
INDPTR_BYTES = 8  # int64 row pointer per camera row (+1) per level


def csr_bytes(transports: Sequence[Transport]) -> int:
    """In-memory CSR size of every level of every view: ``nnz·(4 + 4·C) + (rows + 1)·8``
    per level (float32 values, int32 indices, int64 row pointers)."""
    total = 0
    for t in transports:
        for lv in t.levels:
            m = lv.matrix
            total += m.nnz * (INDEX_BYTES + VALUE_BYTES * m.channels) + (m.shape[0] + 1) * INDPTR_BYTES
    return int(total)


def measured_store_bytes(positions: Sequence[Sequence[Transport]], *, capture_meta: dict | None = None) -> int:
    """Bytes on disk of the field written to a temporary Zarr field store with its
    defaults (float16 values, pcodec), one store position per camera position."""
    from reflectance6d.store import FieldStore

    first = positions[0][0]
    with tempfile.TemporaryDirectory(prefix="r6d-bench-") as tmp:
        store = FieldStore.create(
            Path(tmp) / "field.r6d", projector_shape=first.projector_shape, channels=first.channels, durable=False,
        )
        for k, views in enumerate(positions):
            store.write_position(k, list(views), capture=capture_meta or {})
        return int(store.nbytes())
