"""Simulated rigs: linearity, exact ground truth per effect, rig kinds, reciprocity."""

import numpy as np
import pytest
from scipy.ndimage import binary_erosion

from capture.plan import capture
from rig.sim.build import build_rig, n_positions
from rig.sim.moving import MovingCameraRig
from rig.sim.positioners import positioner_for
from rig.sim.scene import load_scene, scene_names

SMALL = dict(projector=(12, 12), camera=(10, 12))


def rig_for(name, **kw):
    scene = load_scene(name, **{**SMALL, **kw})
    return build_rig(scene, position=0 if scene.moving is not None else None)


def test_reference_scenes_are_all_there():
    assert {"box", "bottle", "card", "cylinder", "mirror-array", "gantry"} <= set(scene_names())


@pytest.mark.parametrize("name", scene_names())
def test_superposition_and_truth(name):
    """image(p1 + p2) = image(p1) + image(p2), and image(p) = T_true p, noise off."""
    rig = rig_for(name)
    rng = np.random.default_rng(0)
    p1 = rng.random(rig.projector_shape) * 0.5
    p2 = rng.random(rig.projector_shape) * 0.5
    a, b, ab = rig.acquire(p1), rig.acquire(p2), rig.acquire(p1 + p2)
    truth = rig.ground_truth()
    for k in range(len(a)):
        scale = max(np.abs(ab[k]).max(), 1e-30)
        np.testing.assert_allclose(ab[k], a[k] + b[k], atol=1e-6 * scale)
        np.testing.assert_allclose(truth[k].primal(p1), a[k], rtol=1e-5, atol=1e-7 * scale)
    assert sum(float(np.abs(x).sum()) for x in ab) > 0, "the scene renders something"


EFFECT_SCENES = {
    # effect → (scene, overrides that isolate the effect)
    "direct": ("cylinder", {"effects": ["direct"]}),
    "shadows": ("array", {"effects": ["direct", "shadows"]}),
    "refraction": ("bottle", {"effects": ["direct", "refraction"]}),
    "caustics": ("bottle", {"effects": ["caustics", "refraction"]}),
    "interreflection": ("box", {"effects": ["interreflection"]}),
    "subsurface": ("wax", {"effects": ["subsurface"]}),
}


@pytest.mark.parametrize("effect", sorted(EFFECT_SCENES))
def test_each_effect_alone_matches_its_transport(effect):
    name, over = EFFECT_SCENES[effect]
    scene = load_scene(name, overrides=over, **SMALL)
    rig = build_rig(scene)
    t = rig.ground_truth()[0]
    assert t.nnz > 0, f"effect {effect} contributes nothing"
    rng = np.random.default_rng(3)
    p = rng.random(rig.projector_shape)
    np.testing.assert_allclose(rig.acquire(p)[0], t.primal(p), rtol=1e-5, atol=1e-9)


def test_mirror_effect_alone():
    scene = load_scene("box", overrides={"effects": ["direct", "shadows", "mirror"]}, **SMALL)
    objects = list(scene.raw["objects"]) + [{
        "name": "mirror", "shape": "rectangle", "center": [0.0, 0.59, 0.25], "normal": [0, -1, 0],
        "size": [0.3, 0.3], "material": {"type": "mirror", "reflectance": 0.9},
    }]
    with_mirror = build_rig(load_scene("box", overrides={"effects": ["direct", "shadows", "mirror"], "objects": objects}, **SMALL))
    without = build_rig(scene)
    p = np.ones(with_mirror.projector_shape)
    diff = with_mirror.acquire(p)[0] - without.acquire(p)[0]
    assert np.abs(diff).max() > 0.01, "the mirror changes what the camera sees"
    np.testing.assert_allclose(with_mirror.acquire(p)[0], with_mirror.ground_truth()[0].primal(p), rtol=1e-5, atol=1e-9)


@pytest.mark.parametrize("name", ["box", "bottle", "mirror-array", "card"])
def test_brute_force_recovers_truth_exactly(name):
    rig = rig_for(name)
    res = capture(rig, "brute-force", {"threshold": 0.0})
    assert res.frames == rig.projector_shape[0] * rig.projector_shape[1]
    for got, truth in zip(res.transports, rig.ground_truth()):
        g, t = got.to_full().to_dense(), truth.to_full().to_dense()
        # float32 storage: 1e-6 relative to the largest entry
        np.testing.assert_allclose(g, t, rtol=1e-5, atol=1e-6 * max(np.abs(t).max(), 1e-30))


def test_rig_kinds():
    array = rig_for("array")
    assert len(array.camera_shapes) == 4
    mirrors = rig_for("mirror-array")
    assert len(mirrors.camera_shapes) == 16
    imgs = mirrors.acquire(np.ones(mirrors.projector_shape))
    # the 16 virtual views see the scene from different places
    assert len({round(float(i.sum()), 6) for i in imgs}) > 8
    for name in ("gantry", "robot"):
        scene = load_scene(name, **SMALL)
        pos = positioner_for(scene.moving)
        moving = MovingCameraRig(scene, pos)
        sums = []
        for k in range(min(3, n_positions(scene))):
            pos.move_to(scene.moving.stations[k])
            img = moving.acquire(np.ones(scene.projector.shape))[0]
            ref = build_rig(scene, position=k).acquire(np.ones(scene.projector.shape))[0]
            np.testing.assert_array_equal(img, ref)
            sums.append(float(img.sum()))
        assert len(set(sums)) == len(sums), "each station sees the scene differently"


def test_cylinder_reciprocity_appendix_a():
    """Seed Appendix A: with camera and projector placed symmetrically, the dual image
    equals the horizontally mirrored primal image."""
    scene = load_scene("cylinder", projector=(48, 48), camera=(48, 48))
    rig = build_rig(scene)
    primal = rig.acquire(np.ones((48, 48)))[0][:, :, 0]
    dual = rig.ground_truth()[0].dual(np.ones((48, 48)), upsample="box")[:, :, 0]
    mirrored = primal[:, ::-1]
    lit = (mirrored > 0.02 * mirrored.max()) & (dual > 0.02 * dual.max())
    interior = binary_erosion(lit, iterations=2)  # silhouette pixels are partly covered
    assert interior.mean() > 0.25
    rel = np.linalg.norm((dual - mirrored)[interior]) / np.linalg.norm(mirrored[interior])
    assert rel < 0.05, f"dual vs mirrored primal: relative RMS {rel:.3f}"
    # total energy agrees within 2 %
    assert dual[lit].sum() == pytest.approx(mirrored[lit].sum(), rel=0.02)
    # the profile along the middle row agrees where the surface is not grazing
    row = 24
    # (the seed compares 10°–80° from the normal; > 0.3 of the peak keeps well inside 80°)
    m = interior[row] & (mirrored[row] > 0.3 * mirrored[row].max()) & (dual[row] > 0.3 * dual[row].max())
    np.testing.assert_allclose(dual[row, m], mirrored[row, m], rtol=0.1)


def test_unnamed_effects_never_run(monkeypatch):
    """A scene that does not name an effect never calls that effect's code."""
    from rig.sim.effects import caustics, direct, interreflection, subsurface

    def forbid(name):
        def f(*a, **k):
            raise AssertionError(f"effect {name} ran for a scene that does not name it")
        return f

    monkeypatch.setattr(subsurface, "operators", forbid("subsurface"))
    monkeypatch.setattr(caustics, "operators", forbid("caustics"))
    build_rig(load_scene("box", **SMALL))  # direct + shadows + interreflection
    monkeypatch.setattr(interreflection, "operators", forbid("interreflection"))
    build_rig(load_scene("cylinder", **SMALL))  # direct only
    monkeypatch.setattr(direct, "operator", forbid("direct"))
    with pytest.raises(AssertionError, match="effect direct ran"):
        build_rig(load_scene("cylinder", **SMALL))


def test_lens_distortion_is_modelled_with_mrcal():
    """A camera with OpenCV distortion (projected by mrcal) sees the scene differently,
    and its transport still matches its images."""
    base = load_scene("gantry", **SMALL)
    cam = dict(base.raw["gantry"]["camera"], distortion=[-0.3, 0.1, 0.002, -0.001, 0.0])
    distorted = load_scene("gantry", overrides={"gantry": dict(base.raw["gantry"], camera=cam)}, **SMALL)
    assert distorted.moving.intrinsics_view.lensmodel == "LENSMODEL_OPENCV8"
    a = build_rig(base, position=4)
    b = build_rig(distorted, position=4)
    p = np.ones(a.projector_shape)
    assert np.abs(a.acquire(p)[0] - b.acquire(p)[0]).max() > 0.02  # ~20 % of the image level
    rng = np.random.default_rng(5)
    q = rng.random(b.projector_shape)
    np.testing.assert_allclose(b.acquire(q)[0], b.ground_truth()[0].primal(q), rtol=1e-5, atol=1e-9)
    # mrcal's projection inverts its unprojection for the distorted model
    view = distorted.moving.view_at(distorted.moving.stations[4])
    dirs, origin = view.rays_in_world()
    q_back, front = view.project_world(origin + 0.5 * dirs)
    assert front.all()
    np.testing.assert_allclose(q_back, view.pixel_grid(), atol=1e-6)
