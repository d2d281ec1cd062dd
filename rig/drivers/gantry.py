"""A G-code gantry (GRBL-style controller on a serial port) as a :class:`~rig.interfaces.Positioner`.

Readings and targets are axis positions ``[x, y, z]`` in metres in the controller's
work coordinates (G-code works in millimetres; this module converts). The gantry
only translates, so ``base_from_tcp(reading)`` is a pure translation; the actual axis
directions and scale come from calibration (``C(p) = C0 + A p``).

Protocol (GRBL 1.1): every line is answered ``ok`` or ``error:N``; an alarm arrives as
``ALARM:N`` at any time and locks the controller; ``?`` (real-time, no newline) answers
``<State|MPos:x,y,z|...>``; ``!`` is feed hold, ``0x18`` soft reset. A move is

    G1 X.. Y.. Z.. F..      (wait for ok)
    G4 P0                   (wait for ok: the planner has drained)
    ?  ... until <Idle|...> (the axes have stopped)

Safety: targets are checked against the workspace box and the feed rate against its
speed limit before a byte is sent; the controller state is checked before every
command (no motion while in Alarm, Door or Hold); every motion runs under a
watchdog; a watchdog expiry sends feed hold and soft reset. After an alarm, an error
or a timeout the driver refuses further motion.
"""

from __future__ import annotations

import logging
import math
import re
import time
from dataclasses import dataclass, fields

import numpy as np

from reflectance6d.errors import (
    ConfigError,
    DeviceConnectionError,
    DeviceError,
    DeviceStoppedError,
    DeviceTimeoutError,
    SafetyError,
)

from ..interfaces import Positioner
from ..workspace import Workspace, settings_with_workspace

__all__ = ["GantrySettings", "GantryGcode", "parse_status", "GRBL_ALARMS", "GRBL_ERRORS"]

log = logging.getLogger(__name__)

GRBL_ALARMS = {
    1: "hard limit triggered", 2: "soft limit: target beyond machine travel", 3: "reset while in motion",
    4: "probe fail", 5: "probe fail", 6: "homing fail: reset during cycle", 7: "homing fail: door opened",
    8: "homing fail: could not clear limit switch", 9: "homing fail: limit switch not found",
}
GRBL_ERRORS = {
    1: "expected command letter", 2: "bad number format", 3: "invalid $ statement", 9: "G-code locked out (alarm or jog)",
    15: "travel exceeded (soft limits)", 20: "unsupported command", 22: "undefined feed rate", 33: "invalid target",
}

_STATUS_RE = re.compile(r"<([^|>]+)\|(.*)>")


def parse_status(line: str) -> dict:
    """``<Idle|MPos:1.000,2.000,0.000|FS:0,0|WCO:...>`` → {"state", "mpos", "wpos", "wco", ...} (mm)."""
    m = _STATUS_RE.fullmatch(line.strip())
    if not m:
        raise DeviceError(f"not a GRBL status report: {line!r}")
    out: dict = {"state": m.group(1)}
    for part in m.group(2).split("|"):
        key, _, val = part.partition(":")
        if key in ("MPos", "WPos", "WCO"):
            try:
                out[key.lower()] = np.array([float(v) for v in val.split(",")])
            except ValueError as exc:
                raise DeviceError(f"bad {key} field in GRBL status {line!r}") from exc
        else:
            out[key.lower()] = val
    return out


@dataclass(frozen=True)
class GantrySettings:
    """port : serial device (``/dev/ttyUSB0``, a pty, ...); baudrate : bits/s
    workspace : box of axis positions (m) and the speed limit (m/s) for the feed
    feed_m_s : G1 feed rate (m/s; sent as mm/min)
    home_on_connect : run ``$H`` when the controller starts in Alarm (homing required)
    startup_timeout_s : for the greeting / first status
    command_timeout_s : for ``ok`` after a non-motion line and for a status reply
    homing_timeout_s : for ``$H``
    motion_timeout_factor, motion_timeout_margin_s : watchdog = factor × distance / feed + margin
    poll_interval_s : status polling period while waiting for Idle
    position_tolerance_m : arrival tolerance of the reported position (steps quantise it)
    """

    port: str
    workspace: Workspace
    feed_m_s: float = 0.02
    baudrate: int = 115200
    home_on_connect: bool = False
    startup_timeout_s: float = 3.0
    command_timeout_s: float = 2.0
    homing_timeout_s: float = 60.0
    motion_timeout_factor: float = 3.0
    motion_timeout_margin_s: float = 5.0
    poll_interval_s: float = 0.02
    position_tolerance_m: float = 50e-6

    def __post_init__(self):
        if not isinstance(self.port, str) or not self.port:
            raise ConfigError(f"gantry.port={self.port!r} must name a serial device")
        if not isinstance(self.workspace, Workspace):
            raise ConfigError("gantry.workspace must be a rig.workspace.Workspace")
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name.endswith(("_s", "_factor", "_m", "_m_s")) and not (
                isinstance(v, (int, float)) and math.isfinite(v) and v > 0
            ):
                raise ConfigError(f"gantry.{f.name}={v!r} must be a positive number")
        try:
            self.workspace.check_motion(self.feed_m_s, self.workspace.max_acceleration_m_s2)
        except SafetyError as exc:
            raise ConfigError(f"gantry.feed_m_s: {exc}") from exc

    @classmethod
    def from_dict(cls, d: dict, *, where: str = "positioner") -> "GantrySettings":
        """From a run-config mapping with a nested ``workspace`` mapping."""
        return settings_with_workspace(cls, d, where=where, required=("port",))


class GantryGcode(Positioner):
    """A GRBL-style gantry on a serial port. See the module docstring.

    sent_lines : every line written to the controller, in order (for logs and tests)
    fault : None, or why the driver stopped (then every motion is refused)
    """

    def __init__(self, settings: GantrySettings, *, serial_factory=None):
        import serial

        self.settings = settings
        self.sent_lines: list[str] = []
        self.fault: str | None = None
        self._buf = b""
        self._wco = np.zeros(3)
        factory = serial_factory or serial.Serial
        try:
            self._ser = factory(settings.port, settings.baudrate, timeout=settings.poll_interval_s, write_timeout=settings.command_timeout_s)
        except (serial.SerialException, OSError) as exc:
            raise DeviceConnectionError(f"cannot open gantry serial port {settings.port!r}: {exc}") from exc
        try:
            self._startup()
        except BaseException:
            self._ser.close()
            raise

    # -- serial I/O -----------------------------------------------------------------
    def _write(self, data: bytes) -> None:
        import serial

        try:
            self._ser.write(data)
            self._ser.flush()
        except (serial.SerialException, OSError) as exc:
            self.fault = self.fault or f"serial write failed: {exc}"
            raise DeviceConnectionError(f"gantry serial port {self.settings.port!r} failed on write: {exc}") from exc

    def _readline(self, deadline: float) -> str | None:
        """The next non-empty line, or None at the deadline."""
        import serial

        while True:
            if b"\n" in self._buf:
                raw, _, self._buf = self._buf.partition(b"\n")
                line = raw.decode("ascii", errors="replace").strip()
                if line:
                    return line
                continue
            if time.monotonic() > deadline:
                return None
            try:
                chunk = self._ser.read(256)
            except (serial.SerialException, OSError) as exc:
                self.fault = self.fault or f"serial read failed: {exc}"
                raise DeviceConnectionError(f"gantry serial port {self.settings.port!r} failed on read: {exc}") from exc
            self._buf += chunk

    def _alarm(self, line: str, context: str) -> DeviceStoppedError:
        code = int(line.split(":", 1)[1]) if line.split(":", 1)[1].strip().isdigit() else -1
        why = f"gantry {line} ({GRBL_ALARMS.get(code, 'unknown alarm')}) {context}"
        self.fault = self.fault or why
        return DeviceStoppedError(f"{why}; the controller is locked: clear the cause, home ($H) or unlock ($X), then resume")

    def _send_line(self, line: str, timeout_s: float) -> None:
        """Send one G-code line and wait for its ``ok`` (status reports in between are kept)."""
        self.sent_lines.append(line)
        log.debug("gantry > %s", line)
        self._write((line + "\n").encode("ascii"))
        deadline = time.monotonic() + timeout_s
        while True:
            resp = self._readline(deadline)
            if resp is None:
                raise DeviceTimeoutError(f"gantry did not answer {line!r} within {timeout_s:g} s")
            log.debug("gantry < %s", resp)
            if resp == "ok":
                return
            if resp.startswith("error:"):
                code = resp.split(":", 1)[1]
                meaning = GRBL_ERRORS.get(int(code), "see the GRBL error table") if code.isdigit() else "?"
                self.fault = self.fault or f"{line!r} answered {resp}"
                raise DeviceError(f"gantry rejected {line!r}: {resp} ({meaning})")
            if resp.startswith("ALARM:"):
                raise self._alarm(resp, f"while sending {line!r}")
            # greetings, [MSG:...], status reports: informational

    def _status(self, timeout_s: float | None = None) -> dict:
        """Ask ``?`` and parse the answer; an ALARM line on the way raises."""
        timeout_s = self.settings.command_timeout_s if timeout_s is None else timeout_s
        self._write(b"?")
        deadline = time.monotonic() + timeout_s
        while True:
            resp = self._readline(deadline)
            if resp is None:
                raise DeviceTimeoutError(f"gantry did not answer a status request within {timeout_s:g} s")
            if resp.startswith("<"):
                st = parse_status(resp)
                if "wco" in st:
                    self._wco = st["wco"]
                if "wpos" not in st and "mpos" in st:
                    st["wpos"] = st["mpos"] - self._wco
                return st
            if resp.startswith("ALARM:"):
                raise self._alarm(resp, "reported")
            if resp.startswith("error:"):
                log.warning("gantry: unexpected %s", resp)

    def _startup(self) -> None:
        s = self.settings
        self._write(b"\r\n\r\n")
        deadline = time.monotonic() + s.startup_timeout_s
        greeting = None
        while time.monotonic() < deadline:
            line = self._readline(min(deadline, time.monotonic() + 0.3))
            if line is None:
                break
            if line.lower().startswith("grbl"):
                greeting = line
        self._buf = b""
        self._ser.reset_input_buffer()
        st = self._status(s.startup_timeout_s)  # a controller that never answers fails here
        log.info("gantry on %s: %s, state %s", s.port, greeting or "(no greeting)", st["state"])
        if st["state"].startswith("Alarm"):
            if not s.home_on_connect:
                raise DeviceStoppedError(
                    f"gantry on {s.port} is in Alarm (homing required or a limit was hit); home it ($H) "
                    "or set home_on_connect: true"
                )
            self._send_line("$H", s.homing_timeout_s)
            st = self._status()
        self._check_ready(st, "setup")
        self._send_line("G21 G90", s.command_timeout_s)  # millimetres, absolute

    def _check_ready(self, st: dict, before: str) -> None:
        state = st["state"]
        if state.startswith("Alarm"):
            why = f"gantry is in Alarm before {before}"
            self.fault = self.fault or why
            raise DeviceStoppedError(f"{why}; clear the cause, home ($H) or unlock ($X), then resume")
        if not state.startswith("Idle"):
            why = f"gantry state is {state!r}, not Idle, before {before}"
            self.fault = self.fault or why
            raise DeviceStoppedError(why)

    def _halt(self, why: str) -> None:
        """Feed hold, then soft reset; never raises."""
        self.fault = self.fault or why
        log.error("gantry halt: %s", why)
        for data in (b"!", b"\x18"):
            try:
                self._write(data)
            except DeviceError as exc:
                log.error("gantry halt: %s", exc)
            time.sleep(0.05)

    # -- Positioner -----------------------------------------------------------------
    def reading(self) -> np.ndarray:
        return self._status()["wpos"][:3] / 1000.0

    def base_from_tcp(self, reading: np.ndarray) -> np.ndarray:
        T = np.eye(4)
        T[:3, 3] = np.asarray(reading, np.float64)[:3]
        return T

    def move_to(self, target: np.ndarray) -> np.ndarray:
        """G1 to ``target`` (3,) metres, wait until Idle, return the reported position (3,) m."""
        s = self.settings
        target = s.workspace.check_position(np.asarray(target, np.float64))
        s.workspace.check_motion(s.feed_m_s, s.workspace.max_acceleration_m_s2)
        if self.fault is not None:
            raise DeviceStoppedError(f"gantry driver stopped earlier ({self.fault}); refusing to move")
        what = f"move to {np.round(target, 6).tolist()} m"
        st = self._status()
        self._check_ready(st, what)
        start = st["wpos"][:3] / 1000.0
        try:
            s.workspace.check_position(start, what="current gantry position")
        except SafetyError as exc:
            raise SafetyError(f"{exc}; move the gantry inside the workspace by hand first") from exc
        dist = float(np.linalg.norm(target - start))
        limit_s = s.motion_timeout_factor * dist / s.feed_m_s + s.motion_timeout_margin_s
        mm = target * 1000.0
        feed_mm_min = s.feed_m_s * 60000.0
        t0 = time.monotonic()
        deadline = t0 + limit_s
        try:
            self._send_line(f"G1 X{mm[0]:.4f} Y{mm[1]:.4f} Z{mm[2]:.4f} F{feed_mm_min:.1f}", s.command_timeout_s)
            try:
                self._send_line("G4 P0", max(0.1, deadline - time.monotonic()))
            except DeviceTimeoutError as exc:
                raise DeviceTimeoutError(
                    f"watchdog: {what} not finished after {limit_s:.1f} s (G4 P0 unanswered)"
                ) from exc
            while True:
                st = self._status()
                if st["state"].startswith("Idle"):
                    break
                if st["state"].startswith(("Alarm", "Door", "Hold", "Sleep")):
                    why = f"gantry state became {st['state']!r} during {what}"
                    self.fault = self.fault or why
                    raise DeviceStoppedError(why)
                if time.monotonic() > deadline:
                    raise DeviceTimeoutError(f"watchdog: {what} not finished after {limit_s:.1f} s (state {st['state']})")
                time.sleep(s.poll_interval_s)
        except DeviceTimeoutError as exc:
            self._halt(str(exc))
            raise DeviceTimeoutError(f"{exc}; feed hold and soft reset sent") from exc
        except DeviceError:
            self._halt(f"fault during {what}")
            raise
        reading = st["wpos"][:3] / 1000.0
        if np.max(np.abs(reading - target)) > s.position_tolerance_m:
            why = f"after {what} the gantry reports {reading.tolist()} m"
            self.fault = why
            raise DeviceError(why)
        log.info("gantry arrived in %.2f s at %s m", time.monotonic() - t0, reading.tolist())
        return reading

    def close(self) -> None:
        ser, self._ser = getattr(self, "_ser", None), None
        if ser is not None:
            ser.close()
