"""Synthetic ground-truth transports for the capture tests and benchmark.

Used until (and beside) the lead's reference scenes: a *direct* part (every camera pixel
sees a small Gaussian footprint of projector pixels around an affine correspondence,
with a shadowed region that receives nothing) and an optional *inter-reflection* part
(dense, smooth, low rank, weak per entry) kept factored so rendering stays cheap.
"""

from __future__ import annotations

import numpy as np

from reflectance6d.transport import SparseTransport
from rig.sim.operators import FactoredOperator, SparseOperator, SumOperator
from rig.sim.simulated_rig import SimulatedRig

__all__ = ["direct_matrix", "interreflection_operator", "synthetic_rig", "capture_and_replay"]


def direct_matrix(
    projector_shape, camera_shape, *, blur_sigma=0.6, radius=2, channels=1, shadow=True,
    rng=None, scale=1.0, offset=(0.0, 0.0),
) -> SparseTransport:
    """(Hc·Wc, Hp·Wp) direct transport: camera pixel centre → projector point by an affine
    map covering most of the projector, Gaussian footprint (sigma, radius in projector
    pixels), smooth albedo in [0.3, 1] per channel, optional shadow disc."""
    rng = np.random.default_rng(0) if rng is None else rng
    hp, wp = projector_shape
    hc, wc = camera_shape
    yc, xc = np.mgrid[0:hc, 0:wc]
    # affine correspondence with a slight rotation; margin of 3 % at the borders
    a = 0.03
    u = offset[1] + (0.03 * wp + (xc + 0.5) / wc * 0.94 * wp) + a * (yc - hc / 2) * wp / wc - 0.5
    v = offset[0] + (0.03 * hp + (yc + 0.5) / hc * 0.94 * hp) - a * (xc - wc / 2) * hp / hc - 0.5
    u, v = u.ravel(), v.ravel()
    dy, dx = np.mgrid[-radius:radius + 1, -radius:radius + 1]
    py = np.rint(v)[:, None] + dy.ravel()[None, :]
    px = np.rint(u)[:, None] + dx.ravel()[None, :]
    w = np.exp(-((py - v[:, None]) ** 2 + (px - u[:, None]) ** 2) / (2 * blur_sigma**2))
    w /= w.sum(axis=1, keepdims=True)
    ok = (py >= 0) & (py < hp) & (px >= 0) & (px < wp) & (w > 1e-3)
    rows = np.repeat(np.arange(hc * wc), w.shape[1]).reshape(w.shape)
    phase = rng.uniform(0, 2 * np.pi, (channels, 2))
    albedo = np.stack([
        0.65 + 0.35 * np.sin(2 * np.pi * xc / wc * 1.5 + phase[c, 0]) * np.cos(2 * np.pi * yc / hc + phase[c, 1])
        for c in range(channels)
    ], axis=-1).reshape(-1, channels)
    if shadow:
        lit = ((xc - 0.7 * wc) ** 2 + (yc - 0.3 * hc) ** 2 > (0.12 * min(hc, wc)) ** 2).ravel()
        ok &= lit[:, None]
    vals = (w * scale)[:, :, None] * albedo[:, None, :]
    return SparseTransport.from_coo(
        rows[ok], (py * wp + px)[ok].astype(np.int64), vals[ok], (hc * wc, hp * wp), dtype=np.float64
    )


def interreflection_operator(projector_shape, camera_shape, *, fraction=0.15, rank=3, channels=1, direct=None):
    """Dense smooth low-rank transport L @ R whose total is ``fraction`` of the direct
    transport's (or 1.0 without ``direct``). Entries are tiny: total / (n_cam · n_proj)
    on average."""
    hp, wp = projector_shape
    hc, wc = camera_shape
    yc, xc = np.mgrid[0:hc, 0:wc] / np.array([hc, wc])[:, None, None]
    yp, xp = np.mgrid[0:hp, 0:wp] / np.array([hp, wp])[:, None, None]
    left = np.stack([1.0 + 0 * xc, 1.0 + np.cos(np.pi * xc), 1.0 + np.cos(np.pi * yc)][:rank], -1).reshape(-1, rank)
    right = np.stack([1.0 + 0 * xp, 1.0 - np.cos(np.pi * xp), 1.0 + np.cos(np.pi * yp)][:rank], 0).reshape(rank, -1)
    total = left.sum(0) @ right.sum(1)
    target = fraction * (float(direct.data[:, 0].sum()) if direct is not None else 1.0)
    right = right * (target / total)
    tint = np.linspace(1.0, 0.7, channels)
    L = SparseTransport.from_dense(left[:, :, None] * tint[None, None, :])
    R = SparseTransport.from_dense(np.repeat(right[:, :, None], channels, axis=2))
    return FactoredOperator(L, R)


def synthetic_rig(projector_shape, camera_shapes, *, interreflection=0.0, channels=1, blur_sigma=0.6,
                  radius=2, sensor=None, exposures_s=(1.0,), seed=0, scale=1.0, **rig_options) -> SimulatedRig:
    """A rig with one camera per entry of camera_shapes (each its own direct map, offset a
    little), plus optional inter-reflection of the given energy fraction."""
    ops = []
    for k, cs in enumerate(camera_shapes):
        d = direct_matrix(projector_shape, cs, blur_sigma=blur_sigma, radius=radius, channels=channels,
                          rng=np.random.default_rng(seed + k), scale=scale, offset=(0.37 * k, 0.61 * k))
        terms = [SparseOperator(d)]
        if interreflection > 0:
            terms.append(interreflection_operator(projector_shape, cs, fraction=interreflection,
                                                  channels=channels, direct=d))
        ops.append(SumOperator(terms, d.shape, channels) if len(terms) > 1 else terms[0])
    return SimulatedRig(ops, camera_shapes, projector_shape, channels, sensor=sensor,
                        exposures_s=exposures_s, seed=seed, **rig_options)


def capture_and_replay(method, rig, settings):
    """Run ``method``'s plan on ``rig`` recording every (pattern, frames), replay the
    record into a fresh plan, and assert the replay asks for the same patterns and ends
    with bit-identical levels. Returns the first plan (for further checks)."""
    plan = method.plan(rig.projector_shape, rig.camera_shapes, settings=settings)
    journal = []
    while (p := plan.next_pattern()) is not None:
        frames = rig.acquire(p)
        journal.append((p, frames))
        plan.observe(frames)
    first = plan.result()[0]
    replay = method.plan(rig.projector_shape, rig.camera_shapes, settings=settings)
    for p, frames in journal:
        np.testing.assert_array_equal(replay.next_pattern(), p)
        replay.observe(frames)
    assert replay.next_pattern() is None
    second = replay.result()[0]
    assert len(first.levels) == len(second.levels)
    for a, b in zip(first.levels, second.levels):
        np.testing.assert_array_equal(a.matrix.indptr, b.matrix.indptr)
        np.testing.assert_array_equal(a.matrix.indices, b.matrix.indices)
        np.testing.assert_array_equal(a.matrix.data, b.matrix.data)
    return plan
