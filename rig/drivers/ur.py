"""A Universal Robots arm as a :class:`~rig.interfaces.Positioner`, through ur-rtde.

Readings and targets are TCP poses ``[x, y, z, rx, ry, rz]`` in the robot base frame
(metres, axis-angle radians), exactly as ``getActualTCPPose()`` reports them, so
``base_from_tcp(reading)`` is the (4, 4) of that pose.

Safety, in the order it happens:

1. Settings are validated: the configured speed and acceleration must lie within the
   workspace limits (:class:`rig.workspace.Workspace`).
2. Before any client exists, each controller port (RTDE 30004, dashboard 29999, script
   30003) is probed with a socket timeout, and the dashboard and RTDE ports must
   *answer* (greeting, protocol-version reply): a controller that accepts but never
   answers would block ur-rtde's constructor forever, holding the GIL.
3. The ur-rtde clients are built and used in a child process
   (:mod:`rig.drivers.ur_worker`); every call to it has a deadline, and a process that
   misses one is killed, so nothing in this process can hang.
4. Every target is checked against the workspace box (and orientation cone) and the
   speed limits before it is sent; the current TCP must also be inside the box, so
   the straight ``moveL`` line stays inside.
5. Before every command the driver checks that both clients are connected, the RTDE
   stream is alive (its controller timestamp advances), and the robot is neither
   protective- nor emergency-stopped and in mode RUNNING.
6. Every motion runs under a watchdog (expected trapezoidal-profile time × factor +
   margin); while it runs the stream is polled, and on a stop, a drop, a stall or the
   deadline the arm is halted (``stopL``, else the dashboard's ``stop``) and an error
   says why. After a fault the driver refuses every further motion.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import queue
import socket
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass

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
from ..workspace import Workspace, pose_from_rotvec, rotation_angle_between, settings_with_workspace

__all__ = ["URSettings", "URRobot", "probe_controller", "dashboard_command", "motion_time_s", "UR_PORTS"]

log = logging.getLogger(__name__)

#: ports ur-rtde 1.6.5 uses (none can be changed for the control client)
UR_PORTS = {"rtde": 30004, "dashboard": 29999, "script": 30003}
_ROBOT_MODE_RUNNING = 7
#: two consecutive stream samples this close count as the arm at rest: a tenth of what
#: a resumed or confirmed position must match (``capture.run.RESUME_TOLERANCE``)
REST_TOLERANCE = {"position_m": 1e-5, "rotation_rad": 1e-4}
_RECEIVE_VARIABLES = [
    "timestamp", "actual_TCP_pose", "actual_q", "robot_mode", "safety_mode", "runtime_state",
    "safety_status_bits",
]


@dataclass(frozen=True)
class URSettings:
    """host : controller address
    workspace : the box, orientation cone and speed limits every target must satisfy
    speed_m_s, acceleration_m_s2 : moveL tool speed and acceleration (within the limits)
    frequency_hz : RTDE stream rate asked for (ur-rtde's -1 = the controller's 125/500 Hz)
    probe_timeout_s : socket timeout for each port probe
    connect_timeout_s : deadline for building the ur-rtde clients
    command_timeout_s : deadline of every non-motion call (status, isSteady, stopL, ...)
    motion_timeout_factor, motion_timeout_margin_s : watchdog = factor × expected time + margin
    settle_timeout_s : after arriving, how long the arm may take to become steady
    stall_timeout_s : the stream counts as stalled when its timestamp stops for this long
    position_tolerance_m, rotation_tolerance_rad : arrival tolerance on the measured TCP
    poll_interval_s : how often the stream is read during a motion
    """

    host: str
    workspace: Workspace
    speed_m_s: float = 0.1
    acceleration_m_s2: float = 0.5
    frequency_hz: float = 125.0
    probe_timeout_s: float = 2.0
    connect_timeout_s: float = 15.0
    command_timeout_s: float = 5.0
    motion_timeout_factor: float = 3.0
    motion_timeout_margin_s: float = 5.0
    settle_timeout_s: float = 5.0
    stall_timeout_s: float = 1.0
    position_tolerance_m: float = 0.5e-3
    rotation_tolerance_rad: float = 2e-3
    poll_interval_s: float = 0.01

    def __post_init__(self):
        if not isinstance(self.host, str) or not self.host:
            raise ConfigError(f"ur.host={self.host!r} must be a host name or address")
        if not isinstance(self.workspace, Workspace):
            raise ConfigError("ur.workspace must be a rig.workspace.Workspace")
        for name in ("probe_timeout_s", "connect_timeout_s", "command_timeout_s", "motion_timeout_factor",
                     "motion_timeout_margin_s", "settle_timeout_s", "stall_timeout_s", "position_tolerance_m",
                     "rotation_tolerance_rad", "poll_interval_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"ur.{name}={v!r} must be a positive number")
        try:
            self.workspace.check_motion(self.speed_m_s, self.acceleration_m_s2)
        except SafetyError as exc:
            raise ConfigError(f"ur speed/acceleration: {exc}") from exc

    @classmethod
    def from_dict(cls, d: dict, *, where: str = "positioner") -> "URSettings":
        """From a run-config mapping with a nested ``workspace`` mapping."""
        return settings_with_workspace(cls, d, where=where, required=("host",))


def motion_time_s(distance_m: float, speed_m_s: float, acceleration_m_s2: float) -> float:
    """Duration (s) of a straight move with a trapezoidal speed profile (triangular if short)."""
    d, v, a = float(distance_m), float(speed_m_s), float(acceleration_m_s2)
    if d <= 0:
        return 0.0
    if d >= v * v / a:
        return d / v + v / a
    return 2.0 * math.sqrt(d / a)


# --------------------------------------------------------------------------- sockets


def _connect(host: str, port: int, timeout_s: float, what: str) -> socket.socket:
    try:
        return socket.create_connection((host, port), timeout=timeout_s)
    except ConnectionRefusedError as exc:
        raise DeviceConnectionError(
            f"nothing listens on {host}:{port} ({what}); is the controller on and reachable?"
        ) from exc
    except (socket.timeout, TimeoutError) as exc:
        raise DeviceTimeoutError(f"connecting to {host}:{port} ({what}) timed out after {timeout_s:g} s") from exc
    except OSError as exc:
        raise DeviceConnectionError(f"cannot connect to {host}:{port} ({what}): {exc}") from exc


def _read_line(sock: socket.socket, timeout_s: float, what: str) -> str:
    sock.settimeout(timeout_s)
    buf = b""
    deadline = time.monotonic() + timeout_s
    while not buf.endswith(b"\n"):
        if time.monotonic() > deadline:
            raise DeviceTimeoutError(f"{what}: no complete line within {timeout_s:g} s (got {buf!r})")
        try:
            chunk = sock.recv(1024)
        except (socket.timeout, TimeoutError) as exc:
            raise DeviceTimeoutError(f"{what} accepted the connection but did not answer within {timeout_s:g} s") from exc
        if not chunk:
            raise DeviceConnectionError(f"{what} closed the connection (got {buf!r})")
        buf += chunk
    return buf.decode(errors="replace").strip()


def dashboard_command(host: str, command: str, *, timeout_s: float = 2.0, port: int = UR_PORTS["dashboard"]) -> str:
    """Send one dashboard-server command (e.g. ``stop``) and return its answer line.

    A plain socket with a timeout, independent of ur-rtde, so it can stop the arm even
    when the ur-rtde worker has hung.
    """
    with contextlib.closing(_connect(host, port, timeout_s, "dashboard")) as s:
        greeting = _read_line(s, timeout_s, f"dashboard {host}:{port}")
        if "Dashboard" not in greeting:
            raise DeviceConnectionError(f"{host}:{port} greeted {greeting!r}, not like a UR dashboard server")
        s.sendall((command + "\n").encode())
        return _read_line(s, timeout_s, f"dashboard command {command!r}")


def probe_controller(host: str, *, timeout_s: float = 2.0) -> dict:
    """Check that a UR controller listens *and answers* before building ur-rtde clients.

    Dashboard: the greeting must arrive. RTDE: a protocol-version request (v2) must
    be answered. Script port: the TCP connection must open. Raises
    DeviceConnectionError / DeviceTimeoutError naming the port; returns what was seen.
    """
    seen = {}
    with contextlib.closing(_connect(host, UR_PORTS["dashboard"], timeout_s, "dashboard")) as s:
        seen["dashboard"] = _read_line(s, timeout_s, f"dashboard {host}:{UR_PORTS['dashboard']}")
        if "Dashboard" not in seen["dashboard"]:
            raise DeviceConnectionError(f"{host}:{UR_PORTS['dashboard']} greeted {seen['dashboard']!r}, not like a UR dashboard")
    with contextlib.closing(_connect(host, UR_PORTS["rtde"], timeout_s, "RTDE")) as s:
        s.sendall(struct.pack(">HBH", 5, 86, 2))
        s.settimeout(timeout_s)
        head = b""
        try:
            while len(head) < 4:
                chunk = s.recv(4 - len(head))
                if not chunk:
                    raise DeviceConnectionError(f"RTDE {host}:{UR_PORTS['rtde']} closed the connection during the probe")
                head += chunk
        except (socket.timeout, TimeoutError) as exc:
            raise DeviceTimeoutError(
                f"RTDE {host}:{UR_PORTS['rtde']} accepted the connection but did not answer a protocol-version "
                f"request within {timeout_s:g} s; the controller is hung (ur-rtde would block forever)"
            ) from exc
        size, ptype, accepted = struct.unpack(">HBB", head)
        if ptype != 86 or not accepted:
            raise DeviceConnectionError(f"RTDE {host}:{UR_PORTS['rtde']} refused protocol version 2 (type {ptype}, accepted {accepted})")
        seen["rtde"] = "protocol v2 accepted"
    with contextlib.closing(_connect(host, UR_PORTS["script"], timeout_s, "script")):
        seen["script"] = "open"
    return seen


# --------------------------------------------------------------------------- worker


class _Worker:
    """The child process holding the ur-rtde clients; every call has a deadline."""

    def __init__(self, host: str):
        self.host = host
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "rig.drivers.ur_worker"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1,
        )
        self._replies: queue.Queue = queue.Queue()
        self._next_id = 0
        threading.Thread(target=self._read_replies, daemon=True).start()
        threading.Thread(target=self._drain_stderr, daemon=True).start()

    def _read_replies(self):
        for line in self.proc.stdout:
            try:
                self._replies.put(json.loads(line))
            except json.JSONDecodeError:
                log.warning("ur worker wrote a non-JSON line: %r", line)
        self._replies.put(None)

    def _drain_stderr(self):
        for line in self.proc.stderr:
            line = line.rstrip()
            if line:
                log.info("ur-rtde: %s", line)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def call(self, op: str, timeout_s: float, **args):
        """Run one operation in the worker; raise DeviceTimeoutError after ``timeout_s``."""
        if not self.alive():
            raise DeviceConnectionError(f"the ur-rtde worker has exited (code {self.proc.returncode}); reconnect to continue")
        self._next_id += 1
        rid = self._next_id
        try:
            self.proc.stdin.write(json.dumps({"id": rid, "op": op, **args}) + "\n")
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError) as exc:
            raise DeviceConnectionError(f"the ur-rtde worker is gone ({exc})") from exc
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise DeviceTimeoutError(f"ur-rtde {op} did not return within {timeout_s:g} s")
            try:
                reply = self._replies.get(timeout=left)
            except queue.Empty:
                continue
            if reply is None:
                self._replies.put(None)
                raise DeviceConnectionError(f"the ur-rtde worker exited during {op} (code {self.proc.poll()})")
            if reply.get("id") != rid:
                continue  # a late answer to a call that already timed out
            log.debug("ur-rtde %s took %.3f s", op, time.monotonic() - (deadline - timeout_s))
            if not reply["ok"]:
                if reply.get("kind") == "ConnectionError":
                    raise DeviceConnectionError(f"ur-rtde {op}: {reply['error']}")
                raise DeviceError(f"ur-rtde {op} failed: {reply['error']}")
            return reply["result"]

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=5)
        for f in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            with contextlib.suppress(OSError):
                f.close()


# --------------------------------------------------------------------------- driver


class _Stream:
    """Liveness of the RTDE stream: how far the controller's clock lags the wall clock.

    The stream carries the controller's ``timestamp`` (s). Between two samples the
    controller clock must advance as much as the local monotonic clock; the lag
    ``(now - mono_ref) - (timestamp - ts_ref)`` grows while the stream is stalled
    (the client keeps returning the last sample). A jump of the controller clock
    (reconnect, restart) re-references.
    """

    def __init__(self):
        self.ts_ref = None
        self.mono_ref = 0.0

    def update(self, ts: float) -> float:
        """Lag (s) of the latest sample behind real time."""
        now = time.monotonic()
        if self.ts_ref is None:
            self.ts_ref, self.mono_ref = ts, now
            return 0.0
        lag = (now - self.mono_ref) - (ts - self.ts_ref)
        if lag < 0:
            self.ts_ref, self.mono_ref = ts, now
            return 0.0
        return lag


def _poses_within(a: np.ndarray, b: np.ndarray, position_m: float, rotation_rad: float) -> bool:
    """Two (6,) poses (position, rotation vector) within these distances of each other."""
    return bool(np.linalg.norm(a[:3] - b[:3]) <= position_m and rotation_angle_between(a[3:6], b[3:6]) <= rotation_rad)


class URRobot(Positioner):
    """A UR arm through ur-rtde. See the module docstring for the safety sequence.

    Attributes
    ----------
    sent_targets : list of (6,) poses handed to moveL, in order (for logs and tests)
    fault : None, or why the driver stopped (then every motion is refused)
    """

    def __init__(self, settings: URSettings):
        self.settings = settings
        self.sent_targets: list[np.ndarray] = []
        self.fault: str | None = None
        self._stream = _Stream()
        self._worker: _Worker | None = None
        ws = settings.workspace
        ws.check_motion(settings.speed_m_s, settings.acceleration_m_s2)
        seen = probe_controller(settings.host, timeout_s=settings.probe_timeout_s)
        log.info("UR controller %s answers: %s", settings.host, seen)
        self._worker = _Worker(settings.host)
        try:
            self._worker.call("connect", settings.connect_timeout_s, host=settings.host,
                              frequency=settings.frequency_hz, variables=_RECEIVE_VARIABLES)
        except DeviceError as exc:
            self._worker.kill()
            raise DeviceConnectionError(f"could not connect ur-rtde to {settings.host}: {exc}") from exc
        st = self._healthy_status("connect")
        log.info("UR connected: TCP %s, robot mode %d, safety mode %d", st["tcp"], st["robot_mode"], st["safety_mode"])

    # -- status ---------------------------------------------------------------------
    def _status(self) -> dict:
        st = self._worker.call("status", self.settings.command_timeout_s)
        st["stalled_s"] = self._stream.update(st["timestamp"])
        return st

    def _problem(self, st: dict) -> tuple[type, str] | None:
        """Why the robot may not move, or None."""
        if st["stalled_s"] > self.settings.stall_timeout_s:
            return DeviceTimeoutError, (
                f"the RTDE stream stalled: the last sample (controller time {st['timestamp']:.3f} s) "
                f"is {st['stalled_s']:.2f} s old"
            )
        if not st["receive_connected"] or not st["control_connected"]:
            return DeviceConnectionError, (
                f"connection to the controller dropped (receive connected={st['receive_connected']}, "
                f"control connected={st['control_connected']})"
            )
        if st["emergency_stop"]:
            return DeviceStoppedError, "the robot is emergency-stopped"
        if st["protective_stop"]:
            return DeviceStoppedError, "the robot is protective-stopped (clear it on the pendant, then resume)"
        if st["robot_mode"] != _ROBOT_MODE_RUNNING:
            return DeviceStoppedError, f"robot mode is {st['robot_mode']}, not 7 (RUNNING)"
        return None

    def _healthy_status(self, before: str) -> dict:
        """Status, raising (and halting) if the robot may not move."""
        if self.fault is not None:
            raise DeviceStoppedError(f"UR driver stopped earlier ({self.fault}); refusing {before}")
        try:
            st = self._status()
        except DeviceError as exc:
            self._halt(f"status unavailable before {before}: {exc}", worker_hung=isinstance(exc, DeviceTimeoutError))
            raise type(exc)(f"{exc}; robot halted, no further motion sent") from exc
        bad = self._problem(st)
        if bad is not None:
            err, why = bad
            self._halt(why)
            raise err(f"{why}; refusing {before}, no motion sent")
        return st

    # -- safety stop ----------------------------------------------------------------
    def _halt(self, why: str, *, worker_hung: bool = False) -> None:
        """Stop the arm as gently as still possible, mark the driver faulted, never raise.

        stopL through the worker when it still answers; otherwise (or when that fails)
        the worker is killed and the dashboard's ``stop`` halts the program.
        """
        if self.fault is None:
            self.fault = why
        log.error("UR halt: %s", why)
        stopped = False
        if worker_hung and self._worker is not None:
            self._worker.kill()
        if self._worker is not None and self._worker.alive():
            try:
                self._worker.call("stopL", self.settings.command_timeout_s, acceleration=self.settings.workspace.max_acceleration_m_s2)
                stopped = True
            except DeviceError as exc:
                log.error("UR stopL failed (%s); killing the ur-rtde worker", exc)
                self._worker.kill()
        if not stopped:
            try:
                ans = dashboard_command(self.settings.host, "stop", timeout_s=self.settings.probe_timeout_s)
                log.error("UR dashboard stop: %s", ans)
            except DeviceError as exc:
                log.error("UR dashboard stop failed: %s", exc)

    # -- Positioner -----------------------------------------------------------------
    def reading(self) -> np.ndarray:
        return self._fresh_tcp("reading")

    def _fresh_tcp(self, before: str) -> np.ndarray:
        """The TCP pose (6,) from a stream sample newer than the first one this call sees:
        a controller that vanished sends none, so its last pose is never taken for a
        live one (the stall check then fails the call within ``stall_timeout_s``)."""
        first = self._healthy_status(before)
        while True:
            time.sleep(self.settings.poll_interval_s)
            st = self._healthy_status(before)
            if st["timestamp"] > first["timestamp"]:
                return np.asarray(st["tcp"], np.float64)

    def base_from_tcp(self, reading: np.ndarray) -> np.ndarray:
        return pose_from_rotvec(reading)

    def move_to(self, target: np.ndarray) -> np.ndarray:
        """moveL to ``target`` (6,), wait until steady, return the measured TCP pose (6,)."""
        s = self.settings
        ws = s.workspace
        target = ws.check_pose(target)
        ws.check_motion(s.speed_m_s, s.acceleration_m_s2)
        what = f"moveL to {np.round(target, 6).tolist()}"
        st = self._healthy_status(what)
        start = np.asarray(st["tcp"], np.float64)
        try:
            ws.check_pose(start, what="current TCP")
        except SafetyError as exc:
            raise SafetyError(f"{exc}; a straight move from there could leave the workspace: jog the arm inside first") from exc
        dist = float(np.linalg.norm(target[:3] - start[:3]))
        limit_s = s.motion_timeout_factor * motion_time_s(dist, s.speed_m_s, s.acceleration_m_s2) + s.motion_timeout_margin_s
        self.sent_targets.append(target.copy())
        log.info("UR %s (%.4f m, watchdog %.1f s)", what, dist, limit_s)
        t0 = time.monotonic()
        try:
            accepted = self._worker.call("moveL", s.command_timeout_s, pose=target.tolist(), speed=s.speed_m_s,
                                         acceleration=s.acceleration_m_s2, asynchronous=True)
        except DeviceError as exc:
            reason = f"{what}: {exc}"
            self._halt(reason, worker_hung=isinstance(exc, DeviceTimeoutError))
            raise self._classify(exc, reason) from exc
        if not accepted:
            st = self._safe_status()
            err, why = (self._problem(st) if st else None) or (DeviceStoppedError, "the controller rejected the command")
            self._halt(f"{what} rejected: {why}")
            raise err(f"{what} rejected: {why}; robot halted, no further motion sent")
        # watchdog loop: poll the stream until arrival, a fault, or the deadline
        while True:
            time.sleep(s.poll_interval_s)
            try:
                st = self._status()
            except DeviceError as exc:
                reason = f"during {what}: {exc}"
                self._halt(reason, worker_hung=isinstance(exc, DeviceTimeoutError))
                raise self._classify(exc, reason) from exc
            bad = self._problem(st)
            if bad is not None:
                err, why = bad
                self._halt(f"during {what}: {why}")
                raise err(f"{why} during {what}; robot halted, no further motion sent")
            tcp = np.asarray(st["tcp"], np.float64)
            if self._arrived(tcp, target):
                break
            if time.monotonic() - t0 > limit_s:
                why = f"watchdog: {what} not finished after {limit_s:.1f} s (TCP at {np.round(tcp, 6).tolist()})"
                self._halt(why)
                raise DeviceTimeoutError(f"{why}; robot halted")
        # settle: isSteady() within settle_timeout_s
        t1 = time.monotonic()
        while True:
            try:
                steady = self._worker.call("isSteady", s.command_timeout_s)
            except DeviceError as exc:
                self._halt(f"isSteady after {what}: {exc}", worker_hung=isinstance(exc, DeviceTimeoutError))
                raise self._classify(exc, f"isSteady after {what}") from exc
            if steady:
                break
            if time.monotonic() - t1 > s.settle_timeout_s:
                why = f"the arm did not become steady within {s.settle_timeout_s:g} s after {what}"
                self._halt(why)
                raise DeviceTimeoutError(why)
            time.sleep(s.poll_interval_s)
        reading = self._reading_at_rest(what)
        if not self._arrived(reading, target):
            why = f"after {what} the TCP reads {reading.tolist()}, outside the arrival tolerance"
            self._halt(why)
            raise DeviceError(why)
        log.info("UR arrived in %.2f s at %s", time.monotonic() - t0, np.round(reading, 6).tolist())
        return reading

    def _reading_at_rest(self, what: str) -> np.ndarray:
        """A fresh TCP pose (6,) that agrees with the fresh one read before it within
        :data:`REST_TOLERANCE`. isSteady answers from the controller at once, while the
        stream's latest sample can predate the end of the motion: the pose read right
        after it may be a few milliseconds old."""
        s = self.settings
        t0 = time.monotonic()
        prev = self._fresh_tcp(f"reading after {what}")
        while True:
            tcp = self._fresh_tcp(f"reading after {what}")
            if _poses_within(prev, tcp, REST_TOLERANCE["position_m"], REST_TOLERANCE["rotation_rad"]):
                return tcp
            if time.monotonic() - t0 > s.settle_timeout_s:
                why = f"the TCP readings did not come to rest within {s.settle_timeout_s:g} s after {what}"
                self._halt(why)
                raise DeviceTimeoutError(why)
            prev = tcp

    def _arrived(self, tcp: np.ndarray, target: np.ndarray) -> bool:
        s = self.settings
        return _poses_within(tcp, target, s.position_tolerance_m, s.rotation_tolerance_rad)

    def _safe_status(self) -> dict | None:
        try:
            return self._status()
        except DeviceError:
            return None

    def _classify(self, exc: DeviceError, reason: str) -> DeviceError:
        """A worker failure as the error a user should read: dropped vs. hung controller."""
        if isinstance(exc, DeviceTimeoutError):
            try:
                probe_controller(self.settings.host, timeout_s=self.settings.probe_timeout_s)
            except DeviceConnectionError as probe_exc:
                return DeviceConnectionError(f"{reason}; the controller is gone ({probe_exc}); robot halted")
            except DeviceTimeoutError as probe_exc:
                return DeviceTimeoutError(f"{reason}; the controller no longer answers ({probe_exc}); robot halted")
            return DeviceTimeoutError(f"{reason}; the controller still accepts connections, so its RTDE stream "
                                      "stalled or its control script hung; robot halted")
        return type(exc)(f"{reason}; robot halted")

    def close(self) -> None:
        """Stop the control script and disconnect (bounded); idempotent."""
        w, self._worker = self._worker, None
        if w is None:
            return
        if w.alive():
            try:
                w.call("close", self.settings.command_timeout_s + 2.0)
            except DeviceError as exc:
                log.warning("UR close: %s", exc)
        w.kill()
