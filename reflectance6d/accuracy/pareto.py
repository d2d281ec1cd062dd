"""Pareto fronts of (cost, error) points: lower is better in both."""

from __future__ import annotations

import math
from typing import Sequence

__all__ = ["pareto_front"]


def pareto_front(costs: Sequence[float], errors: Sequence[float]) -> list[int]:
    """Indices of the non-dominated points, in increasing cost.

    A point is dominated when another point has cost ≤ and error ≤ with at least
    one strict; non-finite points are never on the front; exact ties keep the first.
    """
    if len(costs) != len(errors):
        raise ValueError(f"{len(costs)} costs for {len(errors)} errors")
    idx = [i for i in range(len(costs)) if math.isfinite(costs[i]) and math.isfinite(errors[i])]
    idx.sort(key=lambda i: (costs[i], errors[i], i))
    front: list[int] = []
    best = math.inf
    for i in idx:
        if errors[i] < best:
            front.append(i)
            best = errors[i]
    return front
