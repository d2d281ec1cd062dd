"""The transport data model: sparse products, block grids, hierarchical levels."""

import numpy as np
import pytest

from reflectance6d.errors import ShapeError
from reflectance6d.transport import BlockGrid, SparseTransport, Transport, TransportLevel, as_pattern, block_hierarchy


def random_dense(rng, shape, density=0.2, channels=3):
    d = rng.random(shape + (channels,)) * (rng.random(shape) < density)[:, :, None]
    return d


def test_from_coo_sums_duplicates_and_drops_zeros():
    m = SparseTransport.from_coo([0, 0, 1, 1], [2, 2, 0, 1], [[1.0], [2.0], [0.0], [5.0]], (2, 3))
    assert m.nnz == 2
    np.testing.assert_array_equal(m.to_dense()[:, :, 0], [[0, 0, 3], [0, 5, 0]])


def test_products_match_dense():
    rng = np.random.default_rng(1)
    d = random_dense(rng, (30, 17))
    m = SparseTransport.from_dense(d, dtype=np.float64)
    x = rng.random((17, 3))
    y = rng.random((30, 3))
    np.testing.assert_allclose(m.matvec(x), np.einsum("ijc,jc->ic", d, x), rtol=1e-12)
    np.testing.assert_allclose(m.rmatvec(y), np.einsum("ijc,ic->jc", d, y), rtol=1e-12)
    # a single-channel input lights every channel alike
    np.testing.assert_allclose(m.matvec(x[:, 0]), np.einsum("ijc,j->ic", d, x[:, 0]), rtol=1e-12)


def test_products_reject_wrong_shapes():
    m = SparseTransport.empty((4, 5), 3)
    with pytest.raises(ShapeError, match=r"\(5,\)"):
        m.matvec(np.zeros(4))
    with pytest.raises(ShapeError, match="column index out of range"):
        SparseTransport.from_coo([0], [7], [1.0], (2, 3))


@pytest.mark.parametrize("shape", [(1, 1), (8, 8), (5, 7), (48, 64), (13, 1)])
def test_block_hierarchy_any_size(shape):
    grids = block_hierarchy(shape)
    assert grids[0].n_blocks == 1 and grids[-1].is_pixels
    for coarse, fine in zip(grids, grids[1:]):
        kids = coarse.children(np.arange(coarse.n_blocks), fine)
        # every fine block is the child of exactly one coarse block, at most 4 children each
        allk = np.concatenate(kids)
        assert sorted(allk.tolist()) == list(range(fine.n_blocks))
        assert max(len(k) for k in kids) <= 4
        np.testing.assert_array_equal(coarse.block_areas(), [fine.block_areas()[k].sum() for k in kids])
    # levels = 1 + ceil(log2(max side))
    assert len(grids) == 1 + int(np.ceil(np.log2(max(shape)))) if max(shape) > 1 else len(grids) == 1


def test_hierarchical_to_full_primal_and_dual():
    rng = np.random.default_rng(2)
    proj = (6, 5)
    cam = (4, 3)
    grids = block_hierarchy(proj)
    levels = []
    for g in (grids[1], grids[-1]):
        d = random_dense(rng, (12, g.n_blocks), 0.3, 2)
        levels.append(TransportLevel(g, SparseTransport.from_dense(d, dtype=np.float64)))
    t = Transport(cam, proj, levels)
    full = t.to_full(dtype=np.float64)
    flat = Transport.flat(full, cam, proj)
    # coarse energy spread over each block keeps the total energy
    np.testing.assert_allclose(full.to_dense().sum(axis=(0, 1)), t.energy(), rtol=1e-12)
    # a pattern constant over the coarse blocks: hierarchical primal == full primal
    coarse = levels[0].grid
    vals = rng.random((coarse.n_blocks, 2))
    p = coarse.expand(vals)
    np.testing.assert_allclose(t.primal(p), flat.primal(p), rtol=1e-12)
    # box-upsampled dual equals the dual of the expanded matrix for any camera light
    c = rng.random(cam + (2,))
    np.testing.assert_allclose(t.dual(c, upsample="box"), flat.dual(c, upsample="box"), rtol=1e-12)
    # bicubic keeps roughly the energy
    assert t.dual(c, upsample="bicubic").sum() == pytest.approx(t.dual(c, upsample="box").sum(), rel=0.1)


def test_as_pattern_rejects_nan_and_wrong_shape():
    with pytest.raises(ShapeError, match="NaN"):
        as_pattern(np.full((2, 2), np.nan), (2, 2))
    with pytest.raises(ShapeError, match=r"expected \(3, 2\)"):
        as_pattern(np.zeros((2, 3)), (3, 2))


def test_block_grid_validation():
    with pytest.raises(ShapeError):
        BlockGrid(np.array([0, 2, 2]), np.array([0, 1]))


def test_block_sums_on_the_pixel_grid_is_the_image_and_a_copy():
    rng = np.random.default_rng(2)
    img = rng.uniform(-1, 1, (6, 10, 3))
    pix, coarse = BlockGrid.pixels((6, 10)), BlockGrid.uniform((6, 10), 3)
    s = pix.block_sums(img)
    np.testing.assert_array_equal(s, img.reshape(60, 3))
    s[0, 0] = 99.0  # the caller's image is not aliased
    assert img[0, 0, 0] != 99.0
    np.testing.assert_array_equal(pix.block_sums(img[:, :, 0]), img[:, :, :1].reshape(60, 1))
    # the general path: sums over each block, the same total
    c = coarse.block_sums(img)
    assert c.shape == (coarse.n_blocks, 3)
    np.testing.assert_allclose(c.sum(0), img.reshape(-1, 3).sum(0), rtol=1e-12)
    np.testing.assert_allclose(c[0], img[:3, :3].reshape(-1, 3).sum(0), rtol=1e-12)
