"""Compressive sensing of light transport (seed 002: Bernoulli patterns, ROMP, precomputed CS).

Modules, one job each:

- :mod:`.patterns` — Bernoulli ±1 ensembles (seeded, shown as ± image pairs) and multiline strips
- :mod:`.romp` — batched modified ROMP and precomputed ROMP over blocks of rows
- :mod:`.multiline` — pseudo-single-pixel projection: strip responses and initial supports
- :mod:`.batched` — row blocks over a ``concurrent.futures.Executor`` (processes, Dask)
- :mod:`.methods` — the capture methods ``cs-romp`` and ``cs-precomputed``
"""

from .batched import RecoveredRows, SolverSpec, executor_spec, recover_rows
from .methods import CSPrecomputed, CSPrecomputedSettings, CSRomp, CSRompSettings
from .patterns import BernoulliEnsemble, MultilineLayout, bernoulli_signs
from .romp import Sensing, precomputed_batch, romp_batch

__all__ = [
    "BernoulliEnsemble",
    "MultilineLayout",
    "bernoulli_signs",
    "Sensing",
    "romp_batch",
    "precomputed_batch",
    "SolverSpec",
    "RecoveredRows",
    "recover_rows",
    "executor_spec",
    "CSRomp",
    "CSRompSettings",
    "CSPrecomputed",
    "CSPrecomputedSettings",
]
