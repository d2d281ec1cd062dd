"""A fake GRBL 1.1 controller on a pseudo-terminal, for testing the gantry driver.

``with FakeGrbl(...) as g:`` opens a pty pair; ``g.port`` is the slave device path
that the driver opens with pyserial. A thread answers on the master side:

- lines: ``G21``/``G90``/``G91``/``G0``/``G1 X Y Z F``/``G4 P0``/``$H``/``$X``; ``ok`` or
  ``error:N``; ``G4``'s ``ok`` comes only when the motion has finished (as GRBL
  synchronises the planner for a dwell);
- real-time bytes: ``?`` status ``<State|MPos:...|FS:...>``, ``!`` feed hold,
  ``~`` resume, ``0x18`` soft reset (``ALARM:3`` if it was moving);
- motion runs in a straight line at the feed rate times ``time_scale``.

Faults: ``alarm_on_move=N`` (a hard limit ``ALARM:1`` half-way through move N, 1-based),
``stall_on_move=N`` (move N never finishes: the state stays ``Run``), ``start_in_alarm``,
``silent`` (never answers anything). Every received line is kept in ``g.lines``, the
feed-hold / resume / reset bytes in ``g.realtime``.
The thread stops when the context exits or after ``max_seconds``.
"""

from __future__ import annotations

import os
import re
import threading
import time
import tty

__all__ = ["FakeGrbl"]

_WORD = re.compile(r"([A-Z])(-?\d+(?:\.\d*)?)")


class FakeGrbl:
    def __init__(self, *, time_scale: float = 50.0, alarm_on_move: int | None = None,
                 stall_on_move: int | None = None, start_in_alarm: bool = False, silent: bool = False,
                 start_mm=(0.0, 0.0, 0.0), wco_mm=(0.0, 0.0, 0.0), max_seconds: float = 60.0):
        self.time_scale = time_scale
        self.alarm_on_move = alarm_on_move
        self.stall_on_move = stall_on_move
        self.silent = silent
        self.max_seconds = max_seconds
        self.pos = [float(v) for v in start_mm]  # machine position (mm)
        self.wco = [float(v) for v in wco_mm]
        self.state = "Alarm" if start_in_alarm else "Idle"
        self.lines: list[str] = []
        self.realtime: list[bytes] = []  # feed hold, resume, soft reset bytes received
        self.moves = 0
        self.feed = 0.0
        self._motion = None  # (start, end, t0, duration, stall, alarm_at)
        self._pending_dwell = False
        self._held = False
        self._stop = threading.Event()
        self._lock = threading.Lock()

    # -- lifecycle ------------------------------------------------------------------
    def __enter__(self):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(timeout=5)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def moves_sent(self) -> list[list[float]]:
        """Targets (mm, work coordinates) of every G0/G1 line received."""
        out = []
        for line in self.lines:
            if line.startswith(("G1", "G0")):
                w = dict((k, float(v)) for k, v in _WORD.findall(line))
                out.append([w.get("X", float("nan")), w.get("Y", float("nan")), w.get("Z", float("nan"))])
        return out

    # -- I/O ------------------------------------------------------------------------
    def _send(self, text: str):
        if not self.silent:
            os.write(self.master, (text + "\r\n").encode())

    def _run(self):
        import select

        buf = b""
        t_end = time.monotonic() + self.max_seconds
        self._send("")
        self._send("Grbl 1.1h ['$' for help]")
        while not self._stop.is_set() and time.monotonic() < t_end:
            r, _, _ = select.select([self.master], [], [], 0.01)
            self._advance()
            if not r:
                continue
            try:
                data = os.read(self.master, 1024)
            except OSError:
                return
            for b in data:
                ch = bytes([b])
                if ch == b"?":
                    self._send(self._report())
                elif ch == b"!":
                    self.realtime.append(ch)
                    self._held = True
                    if self._motion:
                        self.state = "Hold:0"
                elif ch == b"~":
                    self.realtime.append(ch)
                    self._held = False
                elif ch == b"\x18":
                    self.realtime.append(ch)
                    if self._motion is not None:
                        self._motion = None
                        self.state = "Alarm"
                        self._send("ALARM:3")
                    self._pending_dwell = False
                    buf = b""
                    self._send("Grbl 1.1h ['$' for help]")
                elif ch in (b"\n", b"\r"):
                    line = buf.decode(errors="replace").strip()
                    buf = b""
                    if line:
                        self.lines.append(line)
                        self._line(line)
                else:
                    buf += ch

    def _report(self) -> str:
        mpos = ",".join(f"{v:.3f}" for v in self.pos)
        wco = ",".join(f"{v:.3f}" for v in self.wco)
        return f"<{self.state}|MPos:{mpos}|FS:{self.feed:.0f},0|WCO:{wco}>"

    def _advance(self):
        m = self._motion
        if m is None or self._held:
            return
        start, end, t0, dur, stall, alarm_at = m
        frac = 1.0 if dur <= 0 else min(1.0, (time.monotonic() - t0) / dur)
        if stall:
            frac = min(frac, 0.5)
        self.pos = [a + frac * (b - a) for a, b in zip(start, end)]
        if alarm_at is not None and frac >= alarm_at:
            self._motion = None
            self.state = "Alarm"
            self._pending_dwell = False
            self._send("ALARM:1")
            return
        if frac >= 1.0 and not stall:
            self._motion = None
            self.state = "Idle"
            if self._pending_dwell:
                self._pending_dwell = False
                self._send("ok")

    def _line(self, line: str):
        up = line.upper()
        if self.state == "Alarm" and up not in ("$H", "$X") and not up.startswith("$"):
            self._send("error:9")
            return
        if up == "$H":
            self.pos = [0.0, 0.0, 0.0]
            self.state = "Idle"
            self._send("ok")
            return
        if up == "$X":
            self.state = "Idle"
            self._send("[MSG:Caution: Unlocked]")
            self._send("ok")
            return
        words = _WORD.findall(up)
        if not words or words[0][0] != "G":
            self._send("error:20")
            return
        codes = [float(v) for k, v in words if k == "G"]
        vals = {k: float(v) for k, v in words if k != "G"}
        if any(c in (0.0, 1.0) for c in codes):
            if "F" in vals:
                self.feed = vals["F"]
            if self.feed <= 0:
                self._send("error:22")
                return
            self.moves += 1
            start = list(self.pos)
            end = [vals.get(a, p - w) + w for a, p, w in zip("XYZ", self.pos, self.wco)]
            dist = sum((b - a) ** 2 for a, b in zip(start, end)) ** 0.5
            dur = dist / (self.feed / 60.0) / self.time_scale
            stall = self.stall_on_move == self.moves
            alarm_at = 0.5 if self.alarm_on_move == self.moves else None
            self._motion = (start, end, time.monotonic(), dur, stall, alarm_at)
            self.state = "Run"
            self._send("ok")
        elif 4.0 in codes:
            if self._motion is None:
                self._send("ok")
            else:
                self._pending_dwell = True
        elif all(c in (21.0, 90.0, 91.0, 17.0, 94.0) for c in codes):
            self._send("ok")
        else:
            self._send("error:20")
