"""Bernoulli ± patterns and multiline strips: reproducibility and layout invariants."""

import numpy as np
import pytest

from capture.cs.patterns import BernoulliEnsemble, MultilineLayout, bernoulli_signs
from reflectance6d.errors import ConfigError


def test_bernoulli_signs_are_a_fixed_function_of_the_seed():
    # golden values: a stored capture must rebuild exactly these patterns from its seed
    assert bernoulli_signs(0, 2, 16).tolist() == [
        [1, 1, 1, 1, 1, -1, 1, -1, -1, 1, -1, -1, -1, -1, -1, 1],
        [1, -1, -1, -1, -1, 1, -1, -1, 1, 1, 1, -1, 1, -1, 1, 1],
    ]
    assert bernoulli_signs(12345, 1, 70)[0, 60:].tolist() == [1, 1, -1, -1, -1, 1, 1, 1, 1, -1]
    a = bernoulli_signs(7, 32, 1000)
    assert np.array_equal(a, bernoulli_signs(7, 32, 1000))
    assert not np.array_equal(a, bernoulli_signs(8, 32, 1000))
    # fewer patterns are a prefix of more patterns (nested ensembles)
    assert np.array_equal(bernoulli_signs(7, 8, 1000), a[:8])


def test_bernoulli_signs_are_balanced_and_uncorrelated():
    s = bernoulli_signs(3, 256, 4096).astype(np.float64)
    assert set(np.unique(s)) == {-1.0, 1.0}
    # mean 0 with std 1/sqrt(N): 5 sigma bound
    assert abs(s.mean()) < 5 / np.sqrt(s.size)
    g = s @ s.T / s.shape[1]
    off = g[~np.eye(256, dtype=bool)]
    assert np.allclose(np.diag(g), 1.0)
    assert np.max(np.abs(off)) < 6 / np.sqrt(s.shape[1])


def test_positive_and_negative_images_subtract_to_the_signs():
    e = BernoulliEnsemble(seed=11, count=5, projector_shape=(6, 10))
    assert e.frames == 10
    for k in range(5):
        pos, neg = e.image(2 * k), e.image(2 * k + 1)
        assert pos.dtype == np.float32 and pos.shape == (6, 10)
        assert np.array_equal(pos + neg, np.ones((6, 10)))
        assert np.array_equal((pos - neg).ravel(), e.signs()[k])
    meta = e.metadata()
    assert meta["seed"] == 11 and meta["count"] == 5 and meta["projector_shape"] == [6, 10]
    with pytest.raises(ConfigError, match="frame 10"):
        e.image(10)
    with pytest.raises(ConfigError, match="seed"):
        BernoulliEnsemble(seed=-1, count=5, projector_shape=(6, 10))


def test_multiline_layout_matches_the_seed_count():
    lay = MultilineLayout((128, 128), width=2, lines=2)
    assert lay.frames == 64  # (p + q) / (z w)
    assert MultilineLayout((128, 128), width=2, lines=1).frames == 128
    assert MultilineLayout((128, 96), width=2, lines=3).frames == 22 + 16


@pytest.mark.parametrize("shape,width,lines", [((16, 16), 2, 2), ((15, 13), 2, 3), ((12, 20), 3, 1)])
def test_multiline_images_light_every_strip_once(shape, width, lines):
    lay = MultilineLayout(shape, width=width, lines=lines)
    nh, nv = lay.n_images
    imgs = np.stack([lay.image(f) for f in range(lay.frames)])
    assert set(np.unique(imgs)) <= {0.0, 1.0}
    # horizontal images: whole rows; each projector row lit in exactly one of them
    h = imgs[:nh]
    assert np.all(h.min(axis=2) == h.max(axis=2))
    assert np.array_equal(h[:, :, 0].sum(axis=0), np.ones(shape[0]))
    v = imgs[nh:]
    assert np.all(v.min(axis=1) == v.max(axis=1))
    assert np.array_equal(v[:, 0, :].sum(axis=0), np.ones(shape[1]))
    for k in range(nh):
        lit_rows = np.flatnonzero(h[k, :, 0])
        assert np.array_equal(np.unique(lay.strip_of_pixel(0)[lit_rows]), lay.strips_of_image(0, k))
        assert len(lay.strips_of_image(0, k)) <= lines
    # the strip crossings tile the projector exactly once
    pix = lay.block_pixels()
    flat = pix[pix >= 0]
    assert np.array_equal(np.sort(flat), np.arange(shape[0] * shape[1]))


def test_multiline_layout_rejects_impossible_settings():
    with pytest.raises(ConfigError, match="fewer than lines=5"):
        MultilineLayout((8, 8), width=2, lines=5)
    with pytest.raises(ConfigError, match="line width 0"):
        MultilineLayout((8, 8), width=0)
