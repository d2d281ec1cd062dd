"""A weighted progress line for the benchmark: cases differ in cost by orders of
magnitude, so the ETA weighs each case by its estimated cost."""

from __future__ import annotations

import sys
import time

__all__ = ["WeightedProgress", "format_duration"]


def format_duration(seconds: float) -> str:
    """``75.2`` → ``1 min 15 s``; ``3725`` → ``1 h 02 min``."""
    if seconds != seconds or seconds == float("inf"):
        return "?"
    s = int(round(max(seconds, 0.0)))
    if s < 60:
        return f"{s} s"
    m, s = divmod(s, 60)
    if m < 60:
        return f"{m} min {s:02d} s"
    h, m = divmod(m, 60)
    return f"{h} h {m:02d} min"


class WeightedProgress:
    """``[done/total] note  elapsed  ETA`` on one stderr line.

    total_weight : estimated cost of all steps (any unit); ``step(weight)`` marks one
    step done; ``note(text)`` redraws with a note (e.g. the frame count of a capture).
    """

    def __init__(self, label: str, n_steps: int, total_weight: float, *, enabled: bool = True,
                 stream=None, interval_s: float = 0.5) -> None:
        self.label = label
        self.n_steps = int(n_steps)
        self.total_weight = float(max(total_weight, 1e-12))
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.interval_s = interval_s
        self.done_steps = 0
        self.done_weight = 0.0
        self._t0 = time.perf_counter()
        self._last = -1e9
        self._note = ""
        isatty = getattr(self.stream, "isatty", None)
        self.tty = bool(isatty()) if callable(isatty) else False

    @property
    def elapsed_s(self) -> float:
        return time.perf_counter() - self._t0

    def eta_s(self) -> float:
        if self.done_weight <= 0:
            return float("nan")
        return self.elapsed_s * max(self.total_weight - self.done_weight, 0.0) / self.done_weight

    def note(self, text: str, *, force: bool = False) -> None:
        self._note = text
        if self.tty:  # a log file gets one line per finished step only
            self._draw(force)

    def step(self, weight: float, text: str = "") -> None:
        self.done_steps += 1
        self.done_weight += float(weight)
        self._note = text
        self._draw(True)

    def _draw(self, force: bool) -> None:
        now = time.perf_counter()
        if not self.enabled or (not force and now - self._last < self.interval_s):
            return
        self._last = now
        msg = (f"\r{self.label} [{self.done_steps}/{self.n_steps}] {self._note}  "
               f"elapsed {format_duration(self.elapsed_s)}, ETA {format_duration(self.eta_s())}")
        if self.tty:
            self.stream.write(msg[:150].ljust(100))
        else:
            self.stream.write(msg[1:] + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write(f"\r{self.label}: {self.done_steps} done in {format_duration(self.elapsed_s)}".ljust(100) + "\n")
            self.stream.flush()
