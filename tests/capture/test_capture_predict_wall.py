"""The frame bound of issue #3 on the ray-traced direct-only ``wall`` scene.

The seed counts 4·log4(pq) + 1 frames for a scene without conflicts (Fig. 9); a camera
pixel straddling block edges makes conflicts at every level. With ``predict_children``
the adaptive capture stays at the formula (within 1.5× of it) and equals the truth to
the threshold; the seed's rule needs ≥ 16 frames per level.
"""

import math

import numpy as np
import pytest

from capture.adaptive import AdaptivePlan, AdaptiveSettings
from capture.scoring import energy_ratio, primal_error
from rig.sim.build import build_rig
from rig.sim.scene import load_scene


def _capture(rig, threshold, predict):
    plan = AdaptivePlan(rig.projector_shape, rig.camera_shapes, rig.channels,
                        AdaptiveSettings(threshold=threshold, predict_children=predict), hierarchical=True)
    while (p := plan.next_pattern()) is not None:
        plan.observe(rig.acquire(p))
    return plan


@pytest.mark.parametrize("proj", [(64, 64), (128, 128)])
def test_wall_meets_the_frame_bound_and_the_truth(proj):
    scene = load_scene("wall", projector=proj, camera=(2 * proj[0], 2 * proj[1]))
    rig = build_rig(scene, ideal=True)
    truth = rig.ground_truth()[0]
    threshold = 1e-3 * float(truth.levels[0].matrix.data.max())
    formula = 4 * math.log(proj[0] * proj[1], 4) + 1
    predicted = _capture(rig, threshold, True)
    seed = _capture(rig, threshold, False)
    assert predicted.frames_observed <= 1.5 * formula
    assert predicted.frames_observed == round(formula)  # no repair needed here
    assert seed.frames_observed > 1.5 * formula  # the seed's rule pays for the straddling pixels
    est = predicted.result()[0]
    # entries below the threshold are stored at coarser levels, never lost
    np.testing.assert_allclose(energy_ratio(est, truth), 1.0, atol=1e-3)
    assert primal_error(est, truth) < 1e-3
    assert primal_error(est, truth) < 2 * primal_error(seed.result()[0], truth) + 1e-4
