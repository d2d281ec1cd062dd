"""Hard case for compressive sensing: glass edges, rows with many more non-zeros than
the patterns can identify, next to ordinary sparse rows.

Fewer patterns than a row's sparsity needs must give a clear SamplingWarning and a
bounded approximation (not garbage larger than the signal); the sparse rows around
the edge must still be recovered.
"""

import warnings

import numpy as np
import pytest

from capture.plan import capture, method_names
from reflectance6d.accuracy.grid import PROFILES
from reflectance6d.accuracy.scoring import relative_rms
from reflectance6d.accuracy.synthetic import glass_edge_transport
from reflectance6d.errors import SamplingWarning
from rig.sim.sensor import SensorModel
from rig.sim.transport_rig import rig_from_transports

SENSOR = SensorModel(**PROFILES["seed-hdr"].sensor)
BRACKET = list(PROFILES["seed-hdr"].exposures_s)
CS = [m for m in ("cs-romp", "cs-precomputed") if m in method_names()]
pytestmark = pytest.mark.skipif(not CS, reason="no compressive-sensing method is registered")
# measured when this suite was written: cs-precomputed with 64 patterns returned edge
# rows with about twice the error of an empty row (relative RMS 2.25, and 2.13 after
# later changes to the method); reported to the lead (issue 7 report). strict: this
# turns into a failure once the method is fixed, so the mark is removed then.
_KNOWN_BAD = {"cs-precomputed": "cs-precomputed edge rows: relative RMS ~2.1-2.3 > 1.25 with 64 patterns"}
CS_PARAMS = [pytest.param(m, marks=pytest.mark.xfail(strict=True, reason=_KNOWN_BAD[m])) if m in _KNOWN_BAD else m
             for m in CS]


@pytest.fixture(scope="module")
def glass():
    truth, edge = glass_edge_transport((12, 16), (16, 16), sparse_nnz=3, edge_nnz=60, rng=np.random.default_rng(0))
    dense = truth.levels[0].matrix.to_dense()[:, :, 0]
    sparse = np.setdiff1d(np.arange(dense.shape[0]), edge)
    return truth, dense, edge, sparse


def _run(truth, method, patterns):
    rig = rig_from_transports([truth], sensor=SENSOR, exposures_s=BRACKET, seed=6)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = capture(rig, method, {"patterns": patterns})
    est = res.transports[0].to_full(dtype=np.float64).to_dense()[:, :, 0]
    return est, [w for w in caught if issubclass(w.category, SamplingWarning)]


@pytest.mark.parametrize("method", CS_PARAMS)
def test_too_few_patterns_for_the_edge_warns_and_stays_bounded(glass, method):
    truth, dense, edge, sparse = glass
    est, warned = _run(truth, method, 64)  # 64 patterns cannot identify 60 non-zeros
    assert np.all(np.isfinite(est))
    assert warned, "fewer patterns than the edge rows' sparsity needs must warn"
    # bounded: the edge rows' error is at most a quarter more than their own norm
    # (an empty row has error exactly 1), so the approximation is not garbage
    assert relative_rms(est[edge], dense[edge]) < 1.25
    assert np.abs(est).sum() < 2 * np.abs(dense).sum()


def test_sparse_rows_next_to_the_edge_are_recovered(glass):
    if "cs-romp" not in CS:
        pytest.skip("cs-romp is not registered")
    truth, dense, edge, sparse = glass
    est, _ = _run(truth, "cs-romp", 128)  # 128 ±1 patterns: ample for 3 non-zeros per row
    assert relative_rms(est[sparse], dense[sparse]) < 0.05
    assert relative_rms(est[edge], dense[edge]) < 1.0
