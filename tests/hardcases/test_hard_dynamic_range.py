"""Hard case: a dynamic range of 10⁶ within one scene, and saturated highlights.

Each entry's error is bounded by the shot- and read-noise the sensor model predicts
at the longest exposure that does not saturate it, so the bounds mean "as good as the
bracket allows", and a bracket that cannot cover the range is shown to lose entries.
"""

import math

import numpy as np
import pytest

from capture.plan import capture
from reflectance6d.accuracy.scoring import score_field
from reflectance6d.accuracy.synthetic import diagonal_transport, dynamic_range_transport
from rig.hdr import saturation_margin
from rig.sim.sensor import SensorModel
from rig.sim.transport_rig import rig_from_transports

DR_SENSOR = SensorModel(gain_dn=1e5, electrons_per_dn=2.0, read_noise_dn=2.0, dark_dn=64.0, bit_depth=16)
DR_BRACKET = [0.5, 5.0, 50.0, 500.0, 5000.0]
SEED_SENSOR = SensorModel(gain_dn=4000.0, electrons_per_dn=2.0, read_noise_dn=2.0, dark_dn=64.0, bit_depth=12)


def predicted_sigma_rel(value: float, sensor: SensorModel, bracket) -> float:
    """Relative noise of an entry measured at the longest unsaturated exposure."""
    limit = saturation_margin * sensor.saturation_dn - sensor.dark_dn
    ok = [t for t in bracket if value * sensor.gain_dn * t < limit]
    if not ok:
        return math.inf
    dn = value * sensor.gain_dn * max(ok)
    return math.sqrt(dn / sensor.electrons_per_dn + sensor.read_noise_dn**2) / dn


def _diagonal(t):
    full = t.to_full(dtype=np.float64).channel(0)
    return np.array([full[i, i] for i in range(full.shape[0])]), full


@pytest.mark.parametrize("method", ["brute-force", "adaptive-hierarchical"])
def test_six_decades_are_measured_to_the_noise_the_bracket_allows(method):
    truth = dynamic_range_transport((8, 8), decades=6.0)
    true = truth.levels[0].matrix.data[:, 0].astype(np.float64)
    assert true.max() / true.min() == pytest.approx(1e6)
    rig = rig_from_transports([truth], sensor=DR_SENSOR, exposures_s=DR_BRACKET, seed=1)
    res = capture(rig, method)
    got, full = _diagonal(res.transports[0])
    assert np.all(np.isfinite(full.data))
    rel = np.abs(got - true) / true
    bound = np.array([5 * predicted_sigma_rel(v, DR_SENSOR, DR_BRACKET) + 2e-3 for v in true])
    assert np.all(rel <= bound), (rel / bound).max()
    assert rel[true < 1e-5].max() < 0.1  # the dimmest decade: a few percent, not lost
    off = full.sum() - got.sum()
    assert abs(off) < 1e-6 * true.sum()  # no noise stored as light elsewhere
    s = score_field(res.transports, [truth], test_patterns=4, rng=np.random.default_rng(0))
    # relit images are dominated by the brightest entries: their noise sets the bound
    sigma_bright = predicted_sigma_rel(true.max(), DR_SENSOR, DR_BRACKET)
    assert abs(s.energy - 1) < 3 * sigma_bright and s.primal < 3 * sigma_bright


def test_one_exposure_cannot_hold_six_decades():
    truth = dynamic_range_transport((8, 8), decades=6.0)
    true = truth.levels[0].matrix.data[:, 0].astype(np.float64)
    rig = rig_from_transports([truth], sensor=DR_SENSOR, exposures_s=[0.5], seed=1)
    got, full = _diagonal(capture(rig, "brute-force").transports[0])
    assert np.all(np.isfinite(full.data))
    good = np.abs(got - true) / true < 0.1
    # entries far below the read-noise floor of a 0.5 s exposure cannot be measured ...
    floor = 3 * DR_SENSOR.read_noise_dn / (DR_SENSOR.gain_dn * 0.5)
    assert not good[true < floor / 10].any()
    # ... while the bright ones are as good as with the bracket
    assert good[true > 100 * floor].all()


@pytest.mark.parametrize("method", ["brute-force", "adaptive-hierarchical", "fixed-block"])
def test_saturated_highlights_are_recovered_by_a_short_exposure(method):
    values = np.full(64, 0.5)
    hi = [9, 27, 45]
    values[hi] = 50.0  # 100× the rest: saturates every exposure of 0.05 s and longer
    truth = diagonal_transport(values, (8, 8))
    bracket = [0.005, 0.05, 0.4, 4.0]
    rig = rig_from_transports([truth], sensor=SEED_SENSOR, exposures_s=bracket, seed=3)
    got, full = _diagonal(capture(rig, method).transports[0])
    assert np.all(np.isfinite(full.data))
    for i in range(64):
        assert abs(got[i] - values[i]) / values[i] <= 5 * predicted_sigma_rel(values[i], SEED_SENSOR, bracket) + 2e-3, i


def test_highlights_saturated_at_every_exposure_are_a_lower_bound_and_scored_as_lost():
    values = np.full(64, 0.5)
    hi = [9, 27, 45]
    values[hi] = 50.0
    truth = diagonal_transport(values, (8, 8))
    rig = rig_from_transports([truth], sensor=SEED_SENSOR, exposures_s=[0.4], seed=3)
    res = capture(rig, "brute-force")
    got, full = _diagonal(res.transports[0])
    assert np.all(np.isfinite(full.data))
    clip = SEED_SENSOR.saturation_dn / (SEED_SENSOR.gain_dn * 0.4)  # the most a 0.4 s frame can read
    assert np.all(got[hi] <= clip) and np.all(got[hi] < values[hi])  # never above the truth
    others = np.setdiff1d(np.arange(64), hi)
    assert np.max(np.abs(got[others] - 0.5) / 0.5) < 5 * predicted_sigma_rel(0.5, SEED_SENSOR, [0.4]) + 2e-3
    s = score_field(res.transports, [truth], test_patterns=4, rng=np.random.default_rng(0))
    assert s.energy < 0.3 and s.primal > 0.5  # the scorer reports the clipped light as lost
