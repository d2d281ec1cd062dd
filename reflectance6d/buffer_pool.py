"""Spare arrays kept for reuse between calls, keyed by shape and dtype.

A fresh multi-megabyte NumPy array costs page faults and the kernel's zeroing of
every page the first time it is written (for the dual's 16 full-size lights ~10–20 ms
a call, as much as the pass that fills them). A :class:`BufferPool` hands back arrays
a previous call returned instead. Thread-safe; pickles empty (a copy of a source sent
to another process brings no spares and gets its own lock).
"""

from __future__ import annotations

import threading
from typing import Callable, Iterable

import numpy as np

__all__ = ["BufferPool"]


class BufferPool:
    """At most ``per_kind`` spare arrays per (shape, dtype).

    :meth:`take` pops a spare (contents undefined) or makes one; :meth:`give` returns
    arrays, dropping those beyond the limit. An array given back must no longer be
    read or written by its taker.
    """

    def __init__(self, per_kind: int) -> None:
        if per_kind < 0:
            raise ValueError(f"per_kind={per_kind} must be ≥ 0")
        self.per_kind = int(per_kind)
        self._spares: dict[tuple, list[np.ndarray]] = {}
        self._lock = threading.Lock()

    @staticmethod
    def _kind(shape, dtype) -> tuple:
        return tuple(int(n) for n in shape), np.dtype(dtype).str

    def take(self, shape, dtype, make: Callable[[], np.ndarray]) -> np.ndarray:
        """A spare (shape, dtype) array, or ``make()`` when there is none."""
        with self._lock:
            spares = self._spares.get(self._kind(shape, dtype))
            if spares:
                return spares.pop()
        return make()

    def give(self, arrays: Iterable[np.ndarray]) -> None:
        with self._lock:
            for a in arrays:
                spares = self._spares.setdefault(self._kind(a.shape, a.dtype), [])
                if len(spares) < self.per_kind and not any(s is a for s in spares):
                    spares.append(a)

    def clear(self) -> None:
        """Drop every spare (their memory goes once no one else holds them)."""
        with self._lock:
            self._spares.clear()

    @property
    def nbytes(self) -> int:
        """Bytes held in spares."""
        with self._lock:
            return sum(a.nbytes for spares in self._spares.values() for a in spares)

    def __getstate__(self):
        return {"per_kind": self.per_kind}

    def __setstate__(self, state) -> None:
        self.__init__(state["per_kind"])
