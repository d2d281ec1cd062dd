"""Progress reporting for long operations (stderr, one updating line)."""

from __future__ import annotations

import sys
import time

__all__ = ["Progress"]


class Progress:
    """A minimal progress line: ``label  done/total  rate  ETA``.

    Writes to stderr at most every ``interval_s`` seconds; silent when
    ``enabled`` is False. Use as a context manager or call ``close()``.
    """

    def __init__(self, label: str, total: int | None = None, *, enabled: bool = True, interval_s: float = 0.25, stream=None):
        self.label = label
        self.total = total
        self.enabled = enabled
        self.interval_s = interval_s
        self.stream = stream or sys.stderr
        self.done = 0
        self._t0 = time.perf_counter()
        self._last = 0.0

    def update(self, done: int | None = None, *, total: int | None = None, note: str = "") -> None:
        self.done = self.done + 1 if done is None else done
        if total is not None:
            self.total = total
        now = time.perf_counter()
        if not self.enabled or (now - self._last < self.interval_s and self.done != self.total):
            return
        self._last = now
        el = now - self._t0
        rate = self.done / el if el > 0 else 0.0
        if self.total:
            eta = (self.total - self.done) / rate if rate > 0 else float("nan")
            msg = f"\r{self.label}  {self.done}/{self.total}  {rate:6.1f}/s  ETA {eta:5.1f} s {note}"
        else:
            msg = f"\r{self.label}  {self.done}  {rate:6.1f}/s  {el:5.1f} s {note}"
        self.stream.write(msg.ljust(79))
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            el = time.perf_counter() - self._t0
            self.stream.write(f"\r{self.label}  {self.done} done in {el:.1f} s".ljust(79) + "\n")
            self.stream.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
