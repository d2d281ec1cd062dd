"""Ground-truth transport contributions as linear operators.

Each simulated effect returns an operator that can both render (``apply``) and give its
exact matrix (``to_sparse``). Diffuse inter-reflection is low rank and dense, so it is
kept factored: rendering never forms the matrix, and only scoring (at small sizes)
materialises it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Sequence

import numpy as np

from reflectance6d.errors import ShapeError
from reflectance6d.transport import SparseTransport

__all__ = ["TransportOperator", "SparseOperator", "FactoredOperator", "SumOperator", "ScaledOperator"]


class TransportOperator(Protocol):
    shape: tuple[int, int]
    channels: int

    def apply(self, x: np.ndarray) -> np.ndarray:
        """x (n_proj, C) → (n_cam, C) float64."""

    def to_sparse(self) -> SparseTransport:
        """The exact matrix."""


@dataclass(frozen=True, eq=False)
class SparseOperator:
    matrix: SparseTransport

    @property
    def shape(self):
        return self.matrix.shape

    @property
    def channels(self):
        return self.matrix.channels

    def apply(self, x):
        return self.matrix.matvec(x)

    def to_sparse(self):
        return self.matrix


@dataclass(frozen=True, eq=False)
class FactoredOperator:
    """``left @ middle @ right`` per channel.

    left : SparseTransport (n_cam, k); middle : dense float64 (k, k) shared by the
    channels or (C, k, k) one per channel, a SparseTransport (k, k), or None for
    identity; right : SparseTransport (k, n_proj).
    """

    left: SparseTransport
    right: SparseTransport
    middle: np.ndarray | SparseTransport | None = None

    def __post_init__(self):
        if self.left.shape[1] != self.right.shape[0]:
            raise ShapeError(f"factor shapes {self.left.shape} and {self.right.shape} do not chain")
        if self.middle is not None and self.middle.shape[-2:] != (self.left.shape[1],) * 2:
            raise ShapeError(f"middle factor {self.middle.shape} does not match rank {self.left.shape[1]}")

    @property
    def shape(self):
        return (self.left.shape[0], self.right.shape[1])

    @property
    def channels(self):
        return max(self.left.channels, self.right.channels)

    def _middle(self, k: int):
        if self.middle is None:
            return None
        if isinstance(self.middle, SparseTransport):
            return self.middle.channel(min(k, self.middle.channels - 1))
        return self.middle if self.middle.ndim == 2 else self.middle[k]

    def apply(self, x):
        y = self.right.matvec(x)
        if self.middle is not None:
            y = np.stack([self._middle(k) @ y[:, k] for k in range(y.shape[1])], axis=1)
        return self.left.matvec(y)

    def to_sparse(self):
        out_rows, out_cols, out_vals = [], [], []
        C = self.channels
        for k in range(C):
            L = self.left.channel(min(k, self.left.channels - 1)).astype(np.float64)
            R = self.right.channel(min(k, self.right.channels - 1)).astype(np.float64)
            if isinstance(self.middle, SparseTransport):
                M = (L @ (self._middle(k) @ R)).toarray()
            elif self.middle is not None:
                R = self._middle(k) @ R.toarray()
                M = L @ R
            else:
                M = (L @ R).toarray()
            M = np.asarray(M)
            r, c = np.nonzero(M)
            v = np.zeros((r.size, C))
            v[:, k] = M[r, c]
            out_rows.append(r)
            out_cols.append(c)
            out_vals.append(v)
        return SparseTransport.from_coo(
            np.concatenate(out_rows), np.concatenate(out_cols), np.concatenate(out_vals), self.shape
        )


@dataclass(frozen=True, eq=False)
class ScaledOperator:
    base: TransportOperator
    scale: float

    @property
    def shape(self):
        return self.base.shape

    @property
    def channels(self):
        return self.base.channels

    def apply(self, x):
        return self.scale * self.base.apply(x)

    def to_sparse(self):
        m = self.base.to_sparse()
        return SparseTransport(m.shape, m.indptr, m.indices, (m.data.astype(np.float64) * self.scale).astype(m.data.dtype))


@dataclass(frozen=True, eq=False)
class SumOperator:
    terms: Sequence[TransportOperator]
    shape: tuple[int, int]
    channels: int

    def apply(self, x):
        out = np.zeros((self.shape[0], self.channels))
        for t in self.terms:
            out += t.apply(x)
        return out

    def to_sparse(self):
        total = SparseTransport.empty(self.shape, self.channels, np.float64)
        for t in self.terms:
            m = t.to_sparse()
            if m.channels != self.channels:
                m = SparseTransport(m.shape, m.indptr, m.indices, np.repeat(m.data, self.channels, axis=1))
            total = total + m.astype(np.float64)
        return total
