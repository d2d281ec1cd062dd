"""The seed's published figures that the report puts next to its own measurements.

These are citations, not measurements: Sen et al., "Dual Photography" (SIGGRAPH 2005),
the table of its Section 3.3 and the text of Sections 3.1 and 4 (see
``../shared/notes/anchors.md``). Brute-force frame counts are derived from the table's
brute-force time at its stated rate of 25 HDR patterns per minute.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["SeedFigure", "SEED_FIGURES", "SEED_PATTERNS_PER_MIN", "VIDEO_S_PER_HDR", "CAMERA_RATES"]

#: the seed's assumed HDR rate for brute force: 25 HDR images per minute
SEED_PATTERNS_PER_MIN = 25.0
#: the seed's Basler video camera: one HDR image per 1.5 s
VIDEO_S_PER_HDR = 1.5

#: name → seconds per HDR frame, the two rates every capture time is reported at
CAMERA_RATES = {"seed 25/min": 60.0 / SEED_PATTERNS_PER_MIN, "video 1.5 s": VIDEO_S_PER_HDR}


@dataclass(frozen=True)
class SeedFigure:
    """scene : our reference scene; figure : the seed's figure; method : which of our
    methods corresponds; frames : patterns the seed projected; brute_force_frames :
    p·q of the seed's set-up where its table gives it (days × 1440 × 25); note : text."""

    scene: str
    figure: str
    method: str
    frames: int
    brute_force_frames: int | None
    note: str


def _bf(days: float) -> int:
    return int(round(days * 1440 * SEED_PATTERNS_PER_MIN))


SEED_FIGURES: dict[str, SeedFigure] = {
    "box": SeedFigure("box", "Fig. 14", "adaptive-hierarchical", 352, _bf(7.3), "adaptive, 14 min, 179 MB"),
    "bottle": SeedFigure("bottle", "Fig. 1", "adaptive-hierarchical", 3397, _bf(10.9), "adaptive, 136 min, 272 MB, 578×680 dual"),
    "card": SeedFigure("card", "Fig. 16", "brute-force", 5742, None, "3×3 pixel scan for a 66×87 dual image"),
    "mirror-array": SeedFigure("mirror-array", "Fig. 15", "fixed-block", 144, None, "fixed blocks, 16 views, 864×604 region, ~2 h, 876 MB"),
    "gantry": SeedFigure("gantry", "Fig. 11", "adaptive-hierarchical", 19140, _bf(362.0), "adaptive, 80 positions, 1761 min, 6675 MB"),
}
