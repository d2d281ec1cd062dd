"""Fixtures for the field-store tests: small synthetic hierarchical views."""

import numpy as np
import pytest

from reflectance6d.store_synthetic import synthetic_views

PROJECTOR = (24, 40)
CAMERA = (12, 20)


@pytest.fixture(scope="session")
def views():
    """Six two-level RGB views (coarse level + pixel level), float32."""
    return synthetic_views(6, CAMERA, PROJECTOR, nnz_per_pixel=20, coarse_fraction=0.3, coarse_level=2, rng=7)


def assert_transport_equal(a, b, *, dtype=None):
    """Bit-identical levels; with ``dtype`` (the field's value dtype) ``a``'s values are
    first encoded as the store encodes them (float16 with a power-of-two scale)."""
    from reflectance6d.store_layout import decode_values, encode_values

    assert a.camera_shape == b.camera_shape and a.projector_shape == b.projector_shape
    assert len(a.levels) == len(b.levels)
    for la, lb in zip(a.levels, b.levels):
        np.testing.assert_array_equal(la.grid.y_edges, lb.grid.y_edges)
        np.testing.assert_array_equal(la.grid.x_edges, lb.grid.x_edges)
        np.testing.assert_array_equal(la.matrix.indptr, lb.matrix.indptr)
        np.testing.assert_array_equal(la.matrix.indices, lb.matrix.indices)
        da = la.matrix.data if dtype is None else decode_values(*encode_values(la.matrix.data, dtype))
        np.testing.assert_array_equal(da, lb.matrix.data.astype(da.dtype))


@pytest.fixture
def same_transport():
    return assert_transport_equal
