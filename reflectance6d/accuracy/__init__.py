"""Accuracy versus time: the side-by-side benchmark of every capture method.

Modules, one job each:

- :mod:`.grid` — what is measured (scenes, method settings, sensor profiles);
- :mod:`.rigs` — reference scenes and transport files as rigs with ground truth;
- :mod:`.scoring` — relative RMS errors of primal, floodlit dual and area-light images;
- :mod:`.storage` — CSR and measured field-store sizes;
- :mod:`.runner` — capture + score every case, with progress and failures recorded;
- :mod:`.sweep` — frames versus projector resolution (the seed's Fig. 9);
- :mod:`.pareto`, :mod:`.plots`, :mod:`.report` — Pareto fronts, PNG figures, Markdown/JSON;
- :mod:`.anchors` — the seed's published figures (citations).

The command is ``reflectance6d bench accuracy`` (:mod:`reflectance6d.commands.bench`).
"""

from .grid import Case, Grid, SceneSpec, SensorProfile, PROFILES, REFERENCE_SCENES, filter_registered, full_grid, quick_grid
from .runner import BenchResult, Record, run_case, run_grid
from .scoring import Scores, relative_rms, score_field

__all__ = [
    "Case",
    "Grid",
    "SceneSpec",
    "SensorProfile",
    "PROFILES",
    "REFERENCE_SCENES",
    "filter_registered",
    "full_grid",
    "quick_grid",
    "BenchResult",
    "Record",
    "run_case",
    "run_grid",
    "Scores",
    "relative_rms",
    "score_field",
]
