"""cs-romp and cs-precomputed through the plan/observe interface, executors, seeds, replay."""

import numpy as np
import pytest

from capture.cs.batched import SolverSpec, recover_rows
from capture.cs.multiline import initial_support, strip_responses
from capture.cs.patterns import BernoulliEnsemble, MultilineLayout
from capture.cs.synthetic import synthetic_transport
from capture.plan import capture, get_method, method_names
from capture.scoring import primal_error
from rig.sim.transport_rig import rig_from_transports


def _matrix_error(est, truth):
    a = est.levels[0].matrix.to_dense()
    b = truth.levels[0].matrix.to_dense()
    return np.linalg.norm(a - b) / np.linalg.norm(b)


@pytest.fixture(scope="module")
def direct():
    """A direct-only transport: camera pixels see 2×2 projector spots (≤ 4 non-zeros)."""
    return synthetic_transport((12, 16), (16, 16), footprint=2, zero_fraction=0.1, rng=1)


def test_methods_are_registered():
    assert {"cs-romp", "cs-precomputed"} <= set(method_names())
    assert get_method("cs-romp").Settings().b == 10
    s = get_method("cs-precomputed").Settings()
    assert (s.patterns, s.line_width, s.lines_at_once, s.b, s.max_initial) == (64, 2, 2, 5, 50)


def test_cs_romp_recovers_a_direct_transport(direct):
    rig = rig_from_transports([direct])
    res = capture(rig, "cs-romp", dict(patterns=64, b=3, iterations=3, seed=4))
    assert res.frames == 128 and res.method == "cs-romp"
    est = res.transports[0]
    assert est.levels[0].grid.is_pixels
    assert _matrix_error(est, direct) < 0.05
    assert primal_error(est, direct) < 0.02
    # the seed travels with the capture
    assert res.settings["seed"] == 4
    assert est.meta["bernoulli"]["seed"] == 4 and est.meta["bernoulli"]["count"] == 64


def test_cs_precomputed_recovers_a_direct_transport_from_few_patterns(direct):
    rig = rig_from_transports([direct])
    res = capture(rig, "cs-precomputed", dict(patterns=24, max_initial=16, b=2))
    lay = MultilineLayout((16, 16), width=2, lines=2)
    assert res.frames == lay.frames + 48
    est = res.transports[0]
    # 24 patterns for up to 4 non-zeros per row: the multiline support makes it exact
    assert _matrix_error(est, direct) < 1e-5
    assert est.meta["multiline"]["frames"] == lay.frames
    # conventional ROMP with as many frames is far from exact
    conv = capture(rig, "cs-romp", dict(patterns=(lay.frames + 48) // 2, b=3, iterations=3))
    assert _matrix_error(conv.transports[0], direct) > 10 * _matrix_error(est, direct)


@pytest.mark.parametrize("assign,max_pixels", [("kmeans", 16), ("ranked", 16), ("candidates", 64)])
def test_multiline_support_covers_the_direct_spots(direct, assign, max_pixels):
    # a 2×2 spot straddles at most 2×2 strip crossings (16 pixels); "candidates" keeps
    # every strip of an image, 2 × 2 times as many crossings
    rig = rig_from_transports([direct])
    lay = MultilineLayout((16, 16), width=2, lines=2)
    imgs = np.stack([rig.acquire(lay.image(f))[0].reshape(-1) for f in range(lay.frames)])
    nh = lay.n_images[0]
    h = strip_responses(imgs[:nh], lay, 0, (12, 16), assign=assign)
    v = strip_responses(imgs[nh:], lay, 1, (12, 16), assign=assign)
    init = initial_support(h, v, lay, max_pixels=max_pixels)
    m = direct.levels[0].matrix
    covered = total = 0.0
    for i in range(m.shape[0]):
        cols = m.indices[m.indptr[i] : m.indptr[i + 1]]
        vals = m.data[m.indptr[i] : m.indptr[i + 1], 0].astype(np.float64)
        inside = np.isin(cols, init[i])
        covered += float(np.sum(vals[inside] ** 2))
        total += float(np.sum(vals**2))
    assert covered / total > 0.99


@pytest.mark.parametrize("window,flip", [(((0, 16), (0, 16)), True), (((5, 14), (2, 11)), False)])
def test_kmeans_strips_survive_flips_and_strips_out_of_view(window, flip):
    # a flipped view reverses the strip order; a partial view leaves some images with
    # one visible strip of their two (a band k-means would cut in two)
    truth = synthetic_transport((16, 20), (16, 16), footprint=1, window=window, flip=flip, rng=3)
    rig = rig_from_transports([truth])
    lay = MultilineLayout((16, 16), width=2, lines=2)
    imgs = np.stack([rig.acquire(lay.image(f))[0].reshape(-1) for f in range(lay.frames)])
    nh = lay.n_images[0]
    h = strip_responses(imgs[:nh], lay, 0, (16, 20), assign="kmeans")
    v = strip_responses(imgs[nh:], lay, 1, (16, 20), assign="kmeans")
    init = initial_support(h, v, lay, max_pixels=16)
    m = truth.levels[0].matrix
    hits = [np.isin(m.indices[m.indptr[i] : m.indptr[i + 1]], init[i]).all() for i in range(m.shape[0])]
    assert np.mean(hits) > 0.98
    est = capture(rig, "cs-precomputed", dict(patterns=24, max_initial=16, b=2)).transports[0]
    assert _matrix_error(est, truth) < 0.02


def test_colour_channels_share_one_support():
    truth = synthetic_transport((8, 12), (16, 16), footprint=2, channels=3, rng=2)
    res = capture(rig_from_transports([truth]), "cs-romp", dict(patterns=64, b=3, iterations=3))
    est = res.transports[0]
    assert est.channels == 3
    assert _matrix_error(est, truth) < 0.05
    m = est.levels[0].matrix
    assert m.data.shape[1] == 3  # one index per entry, three values


def test_replaying_the_frames_gives_the_same_transport(direct):
    rig = rig_from_transports([direct])
    method = get_method("cs-precomputed")
    settings = method.settings_from_dict(dict(patterns=16, seed=9))
    plan = method.plan(rig.projector_shape, rig.camera_shapes, channels=1, settings=settings)
    journal = []
    while (p := plan.next_pattern()) is not None:
        frames = rig.acquire(p)
        journal.append((p, frames))
        plan.observe(frames)
    first = plan.result()[0].levels[0].matrix
    replay = method.plan(rig.projector_shape, rig.camera_shapes, channels=1, settings=settings)
    for p, frames in journal:
        assert np.array_equal(replay.next_pattern(), p)
        replay.observe(frames)
    again = replay.result()[0].levels[0].matrix
    assert np.array_equal(first.indptr, again.indptr)
    assert np.array_equal(first.indices, again.indices)
    assert np.array_equal(first.data, again.data)
    # another seed shows other Bernoulli patterns
    other = method.plan(rig.projector_shape, rig.camera_shapes, channels=1, settings=method.settings_from_dict(dict(patterns=16, seed=10)))
    for _ in range(plan.layout.frames):
        other.next_pattern()
        other.observe([np.zeros((12, 16, 1), np.float32)])
    assert not np.array_equal(other.next_pattern(), journal[plan.layout.frames][0])


def test_executors_give_identical_results(direct):
    e = BernoulliEnsemble(3, 40, (16, 16))
    y = direct.levels[0].matrix.channel(0) @ e.signs().T.astype(np.float64)
    spec = SolverSpec(b=3, iterations=3, batch_rows=16)
    ref = recover_rows(y, e, spec, executor="serial", block_rows=50)
    blocks = []
    for kind in ("processes:2", "dask-local:2"):
        got = recover_rows(
            y, e, spec, executor=kind, workers=2, block_rows=50,
            on_block=lambda s, t, m: blocks.append((s, t, m.nnz)),
        )
        assert np.array_equal(got.matrix.indptr, ref.matrix.indptr), kind
        assert np.array_equal(got.matrix.indices, ref.matrix.indices), kind
        np.testing.assert_allclose(got.matrix.data, ref.matrix.data, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(got.residual, ref.residual, rtol=1e-5, atol=1e-9)
    # blocks arrive in row order and cover every row once per run
    starts = [s for s, _, _ in blocks]
    assert starts == [0, 50, 100, 150] * 2
    assert sum(n for _, _, n in blocks[:4]) == ref.matrix.nnz
