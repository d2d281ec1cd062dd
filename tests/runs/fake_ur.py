"""A loopback fake Universal Robots controller for tests (run it as a separate process).

It speaks enough of the real protocols for the real ``rtde_control`` / ``rtde_receive``
clients (ur-rtde 1.6.5) to connect, stream and move:

- RTDE on TCP 30004: protocol version, controller version, output/input recipes,
  start/pause, a ``U`` data stream at the requested frequency (capped), and the
  register protocol of ur-rtde's control script (command in ``input_int_register_0``,
  parameters in ``input_double_register_0..``, state in ``output_int_register_0``).
- The dashboard on 29999 (line protocol).
- The script port on 30003: a received ``def rtde_control(): ... end`` starts the
  "program" (``runtime_state`` = 2, program-running status bit).

The TCP moves along a straight line at the commanded speed (times ``--time-scale``).
Every motion command received is appended as one JSON line to ``--events``, so a test
can check exactly what reached the controller.

Fault injection (``--fault KIND --after-moves N``): when the (N+1)-th moveL arrives,

- ``drop``: every socket is closed and the process exits (controller gone);
- ``drop_idle``: the same, but as soon as the N-th move has arrived (between moves);
- ``stall``: the data stream stops (sockets stay open, nothing more is sent);
- ``protective_stop``: the arm halts part-way and the protective-stop bit is set;
  the dashboard command ``unlock protective stop`` clears it;
- ``estop``: as protective_stop with the emergency-stop bit.

``--fault no_program``: uploaded scripts never start (ur-rtde's constructor waits
forever for the program, although every port answers).
``--mute`` accepts connections on every port and never answers (a hung controller).
A line ``drop`` on stdin closes every socket and ends the process at that moment.
The process stops by itself after ``--max-seconds`` or when its stdin closes.
Only 127.0.0.1 is ever bound.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import struct
import sys
import threading
import time

RTDE_PORT, DASHBOARD_PORT, SCRIPT_PORT = 30004, 29999, 30003

# RTDE package types
V_REQUEST_PROTOCOL_VERSION = 86
V_GET_URCONTROL_VERSION = 118
V_TEXT_MESSAGE = 77
V_DATA_PACKAGE = 85
V_SETUP_OUTPUTS = 79
V_SETUP_INPUTS = 73
V_START = 83
V_PAUSE = 80

# ur-rtde control-script command ids and states
CMD_NONE, CMD_MOVEJ, CMD_MOVEL, CMD_STOPL, CMD_STOPJ, CMD_IS_STEADY, CMD_STOP_SCRIPT = 0, 1, 3, 33, 34, 47, 255
STATE_BUSY, STATE_READY, STATE_DONE = 0, 1, 2

# safety_status_bits
SAFETY_NORMAL, SAFETY_PROTECTIVE, SAFETY_EMERGENCY = 0, 2, 7

_FMT = {
    "DOUBLE": ">d", "VECTOR6D": ">6d", "VECTOR3D": ">3d", "INT32": ">i", "UINT32": ">I",
    "UINT64": ">Q", "VECTOR6INT32": ">6i", "VECTOR6UINT32": ">6I", "BOOL": ">?", "UINT8": ">B",
}

_VEC6 = {
    "target_q", "target_qd", "target_qdd", "target_current", "target_moment", "actual_q", "actual_qd",
    "actual_current", "joint_control_output", "actual_TCP_pose", "actual_TCP_speed", "actual_TCP_force",
    "target_TCP_pose", "target_TCP_speed", "joint_temperatures", "actual_joint_voltage", "ft_raw_wrench",
    "payload_inertia", "actual_current_as_torque",
}
_VEC3 = {"actual_tool_accelerometer", "payload_cog", "elbow_position", "elbow_velocity"}
_UINT32 = {"runtime_state", "robot_status_bits", "safety_status_bits", "input_bit_registers0_to_31",
           "input_bit_registers32_to_63", "output_bit_registers0_to_31", "output_bit_registers32_to_63",
           "analog_io_types", "tool_mode", "tool_analog_input_types", "script_control_line"}
_INT32 = {"robot_mode", "safety_mode", "safety_status", "tool_output_voltage"}
_UINT64 = {"actual_digital_input_bits", "actual_digital_output_bits"}


def rtde_type(name: str) -> str:
    """RTDE type name of a variable, or NOT_FOUND."""
    if name in _VEC6:
        return "VECTOR6D"
    if name in _VEC3:
        return "VECTOR3D"
    if name in _UINT32:
        return "UINT32"
    if name in _INT32:
        return "INT32"
    if name in _UINT64:
        return "UINT64"
    if name == "joint_mode":
        return "VECTOR6INT32"
    if name.startswith(("output_int_register_", "input_int_register_")):
        return "INT32"
    if name.startswith(("output_double_register_", "input_double_register_")):
        return "DOUBLE"
    if name.startswith(("output_bit_register_", "input_bit_register_")):
        return "BOOL"
    if name in {"timestamp", "actual_execution_time", "speed_scaling", "target_speed_fraction", "actual_momentum",
                "actual_main_voltage", "actual_robot_voltage", "actual_robot_current", "standard_analog_input0",
                "standard_analog_input1", "standard_analog_output0", "standard_analog_output1", "payload",
                "tcp_force_scalar", "io_current", "tool_analog_input0", "tool_analog_input1",
                "tool_output_current", "tool_temperature"}:
        return "DOUBLE"
    return "NOT_FOUND"


class Controller:
    """The simulated robot, its program and the fault schedule. Thread-safe via ``lock``."""

    def __init__(self, args):
        self.args = args
        self.lock = threading.RLock()
        self.t0 = time.monotonic()
        self.pose = [float(v) for v in args.start_pose]
        self.start = list(self.pose)
        self.target = list(self.pose)
        self.speed = 0.0
        self.move_t0 = 0.0
        self.move_len = 0.0
        self.moving = False
        self.safety_bits = 1 << SAFETY_NORMAL
        self.program_running = False
        self.int_out = {k: 0 for k in range(48)}
        self.double_out = {k: 0.0 for k in range(48)}
        self.int_out[0] = STATE_READY
        self.current_cmd = CMD_NONE
        self.moves_received = 0
        self.stalled = False
        self.sockets: list[socket.socket] = []
        self.events = open(args.events, "a", buffering=1) if args.events else None

    # -- bookkeeping ----------------------------------------------------------------
    def log(self, **event):
        event["t"] = round(time.monotonic() - self.t0, 4)
        if self.events is not None:
            self.events.write(json.dumps(event) + "\n")
            self.events.flush()

    def register(self, sock):
        with self.lock:
            self.sockets.append(sock)

    def die(self, why: str):
        self.log(event="drop", why=why)
        for s in list(self.sockets):
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            try:
                s.close()
            except OSError:
                pass
        os._exit(0)

    # -- kinematics -----------------------------------------------------------------
    def update(self):
        """Advance the TCP along its straight line (call with the lock held)."""
        if not self.moving:
            return
        elapsed = (time.monotonic() - self.move_t0) * self.args.time_scale
        s = 1.0 if self.move_len <= 0 else min(1.0, elapsed * self.speed / self.move_len)
        self.pose = [a + s * (b - a) for a, b in zip(self.start, self.target)]
        if s >= 1.0:
            self.moving = False
            self.int_out[2] = -1
            self.moves_completed += 1
            if self.args.fault == "drop_idle" and self.moves_completed >= self.args.after_moves:
                self.die("fault drop_idle")
        if self.args.halt_fraction is not None and self.halt_pending and s >= self.args.halt_fraction:
            self.halt_pending = False
            self.moving = False
            self.safety_bits = 1 << (SAFETY_EMERGENCY if self.args.fault == "estop" else SAFETY_PROTECTIVE)
            self.log(event="stopped", kind=self.args.fault, pose=self.pose)

    halt_pending = False
    move_async = False
    moves_completed = 0

    def protective_stopped(self):
        return bool(self.safety_bits & ((1 << SAFETY_PROTECTIVE) | (1 << SAFETY_EMERGENCY)))

    # -- the control script ---------------------------------------------------------
    def on_inputs(self, values: dict):
        """A U packet from a client carrying input registers."""
        with self.lock:
            self.update()
            cmd = int(values.get("input_int_register_0", self.current_cmd))
            if cmd == CMD_NONE:
                if self.int_out[0] == STATE_DONE:
                    self.int_out[0] = STATE_READY
                self.current_cmd = CMD_NONE
                return
            if not self.program_running or self.current_cmd == cmd:
                return
            if self.int_out[0] != STATE_READY:
                return
            self.current_cmd = cmd
            d = [float(values.get(f"input_double_register_{k}", 0.0)) for k in range(8)]
            if cmd in (CMD_MOVEL, CMD_MOVEJ):
                name = "moveL" if cmd == CMD_MOVEL else "moveJ"
                self.log(event="command", cmd=name, pose=d[:6], speed=d[6], acceleration=d[7],
                         asynchronous=int(values.get("input_int_register_1", 0)))
                self.moves_received += 1
                if self.args.fault and self.args.fault != "drop_idle" and self.moves_received > self.args.after_moves:
                    if self.args.fault == "drop":
                        self.die("fault drop")
                    elif self.args.fault == "stall":
                        self.stalled = True
                        self.log(event="stall")
                    elif self.args.fault in ("protective_stop", "estop"):
                        self.halt_pending = True
                if self.protective_stopped():
                    self.int_out[0] = STATE_BUSY  # the real script never finishes a command while stopped
                    return
                self.start = list(self.pose)
                self.target = d[:6] if cmd == CMD_MOVEL else list(self.pose)
                self.speed = max(d[6], 1e-6)
                self.move_len = math.dist(self.start[:3], self.target[:3])
                self.move_t0 = time.monotonic()
                self.moving = True
                self.move_async = bool(int(values.get("input_int_register_1", 0)))
                # an asynchronous move is acknowledged at once and runs on; a blocking one
                # reports done when the arm arrives (see tick)
                self.int_out[0] = STATE_DONE if self.move_async else STATE_BUSY
                self.int_out[2] = 0
            elif cmd == CMD_IS_STEADY:
                self.int_out[1] = 0 if self.moving else 1
                self.int_out[0] = STATE_DONE
            elif cmd in (CMD_STOPL, CMD_STOPJ):
                self.log(event="command", cmd="stopL" if cmd == CMD_STOPL else "stopJ")
                self.moving = False
                self.int_out[0] = STATE_DONE
            elif cmd == CMD_STOP_SCRIPT:
                self.log(event="command", cmd="stopScript")
                self.moving = False
                self.program_running = False
                self.int_out[0] = STATE_DONE
            else:
                self.log(event="command", cmd=f"id{cmd}")
                self.int_out[0] = STATE_DONE

    def tick(self):
        """Finish a motion command once the arm arrived (call periodically)."""
        with self.lock:
            self.update()
            if self.current_cmd in (CMD_MOVEL, CMD_MOVEJ) and self.int_out[0] == STATE_BUSY:
                if not self.moving and not self.protective_stopped():
                    self.int_out[0] = STATE_DONE

    def value(self, name: str):
        now = time.monotonic() - self.t0
        if name == "timestamp":
            return now
        if name == "actual_TCP_pose" or name == "target_TCP_pose":
            return tuple(self.pose) if name == "actual_TCP_pose" else tuple(self.target)
        if name in ("actual_TCP_speed",):
            return (0.0,) * 6
        if name == "robot_mode":
            return 7
        if name == "safety_mode":
            if self.safety_bits & (1 << SAFETY_EMERGENCY):
                return 7
            return 3 if self.safety_bits & (1 << SAFETY_PROTECTIVE) else 1
        if name == "runtime_state":
            return 2 if self.program_running else 1
        if name == "robot_status_bits":
            return 0b1 | (0b10 if self.program_running else 0)
        if name == "safety_status_bits":
            return self.safety_bits
        if name.startswith("output_int_register_"):
            return self.int_out.get(int(name.rsplit("_", 1)[1]), 0)
        if name.startswith("output_double_register_"):
            return self.double_out.get(int(name.rsplit("_", 1)[1]), 0.0)
        t = rtde_type(name)
        return {"DOUBLE": 0.0, "VECTOR6D": (0.0,) * 6, "VECTOR3D": (0.0,) * 3, "VECTOR6INT32": (0,) * 6,
                "VECTOR6UINT32": (0,) * 6, "BOOL": False}.get(t, 0)


# --------------------------------------------------------------------------- servers


def _recv_exact(sock, n):
    buf = b""
    while len(buf) < n:
        chunk = sock.recv(n - len(buf))
        if not chunk:
            raise ConnectionError("peer closed")
        buf += chunk
    return buf


def _pack(ptype: int, payload: bytes) -> bytes:
    return struct.pack(">HB", len(payload) + 3, ptype) + payload


class RTDESession:
    def __init__(self, ctl: Controller, sock: socket.socket):
        self.ctl = ctl
        self.sock = sock
        self.out_names: list[str] = []
        self.out_types: list[str] = []
        self.frequency = 125.0
        self.inputs: dict[int, tuple[list[str], list[str]]] = {}
        self.streaming = False
        self.send_lock = threading.Lock()

    def send(self, ptype, payload=b""):
        with self.send_lock:
            self.sock.sendall(_pack(ptype, payload))

    def run(self):
        try:
            while True:
                size, ptype = struct.unpack(">HB", _recv_exact(self.sock, 3))
                payload = _recv_exact(self.sock, size - 3) if size > 3 else b""
                self.handle(ptype, payload)
        except (ConnectionError, OSError, struct.error):
            self.streaming = False

    def handle(self, ptype, payload):
        if ptype == V_REQUEST_PROTOCOL_VERSION:
            self.send(ptype, struct.pack(">B", 1))
        elif ptype == V_GET_URCONTROL_VERSION:
            self.send(ptype, struct.pack(">IIII", 5, 9, 0, 0))
        elif ptype == V_SETUP_OUTPUTS:
            (self.frequency,) = struct.unpack(">d", payload[:8])
            self.out_names = [n for n in payload[8:].decode().split(",") if n]
            self.out_types = [rtde_type(n) for n in self.out_names]
            self.ctl.log(event="rtde_outputs", n=len(self.out_names), frequency=self.frequency)
            self.send(ptype, struct.pack(">B", 1) + ",".join(self.out_types).encode())
        elif ptype == V_SETUP_INPUTS:
            names = [n for n in payload.decode().split(",") if n]
            rid = len(self.inputs) + 1
            types = [rtde_type(n) for n in names]
            self.inputs[rid] = (names, types)
            self.send(ptype, struct.pack(">B", rid) + ",".join(types).encode())
        elif ptype == V_START:
            self.send(ptype, struct.pack(">B", 1))
            if not self.streaming:
                self.streaming = True
                threading.Thread(target=self.stream, daemon=True).start()
        elif ptype == V_PAUSE:
            self.streaming = False
            self.send(ptype, struct.pack(">B", 1))
        elif ptype == V_DATA_PACKAGE:
            rid = payload[0]
            if rid not in self.inputs:
                return
            names, types = self.inputs[rid]
            fmt = ">" + "".join(_FMT[t][1:] for t in types)
            flat = struct.unpack(fmt, payload[1:1 + struct.calcsize(fmt)])
            values, k = {}, 0
            for n, t in zip(names, types):
                width = len(struct.unpack(_FMT[t], b"\0" * struct.calcsize(_FMT[t])))
                values[n] = flat[k] if width == 1 else flat[k:k + width]
                k += width
            self.ctl.on_inputs(values)
        # other packet types (text messages) are ignored

    def stream(self):
        period = 1.0 / min(max(self.frequency, 1.0), self.ctl.args.max_rate)
        fmt = ">B" + "".join(_FMT[t][1:] for t in self.out_types)
        nxt = time.monotonic()
        while self.streaming:
            self.ctl.tick()
            if not self.ctl.stalled:
                with self.ctl.lock:
                    vals = []
                    for n in self.out_names:
                        v = self.ctl.value(n)
                        vals.extend(v if isinstance(v, tuple) else (v,))
                try:
                    self.send(V_DATA_PACKAGE, struct.pack(fmt, 1, *vals))
                except OSError:
                    return
            nxt += period
            time.sleep(max(0.0, nxt - time.monotonic()))


def dashboard_session(ctl: Controller, sock: socket.socket):
    f = sock.makefile("rb")
    sock.sendall(b"Connected: Universal Robots Dashboard Server\n")
    for raw in f:
        line = raw.decode(errors="replace").strip()
        low = line.lower()
        ctl.log(event="dashboard", line=line)
        with ctl.lock:
            if low == "polyscopeversion":
                ans = "URSoftware 5.9.0.1000000 (Mar 01 2021)"
            elif low == "get serial number":
                ans = "20215500000"
            elif low == "running":
                ans = f"Program running: {'true' if ctl.program_running else 'false'}"
            elif low == "robotmode":
                ans = "Robotmode: RUNNING"
            elif low == "safetystatus" or low == "safetymode":
                ans = "Safetystatus: " + ("PROTECTIVE_STOP" if ctl.protective_stopped() else "NORMAL")
            elif low == "is in remote control":
                ans = "true"
            elif low == "programstate":
                ans = "PLAYING rtde_control" if ctl.program_running else "STOPPED"
            elif low == "stop":
                ctl.moving = False
                ctl.program_running = False
                ans = "Stopped"
            elif low == "pause":
                ctl.moving = False
                ans = "Pausing program"
            elif low == "unlock protective stop":
                ctl.safety_bits = 1 << SAFETY_NORMAL
                ctl.int_out[0] = STATE_READY
                ctl.current_cmd = CMD_NONE
                ans = "Protective stop releasing"
            elif low == "close safety popup":
                ans = "closing safety popup"
            elif low == "quit":
                sock.sendall(b"Disconnected\n")
                return
            else:
                ans = f"could not understand: '{line}'"
        sock.sendall((ans + "\n").encode())


def script_session(ctl: Controller, sock: socket.socket):
    buf = b""
    while True:
        chunk = sock.recv(65536)
        if not chunk:
            return
        buf += chunk
        if b"def " in buf and b"\nend" in buf and ctl.args.fault != "no_program":
            with ctl.lock:
                ctl.program_running = True
                ctl.int_out[0] = STATE_READY
                ctl.current_cmd = CMD_NONE
            ctl.log(event="script", bytes=len(buf))
            buf = b""


def mute_session(ctl: Controller, sock: socket.socket):
    ctl.log(event="mute_accept")
    while True:  # read and discard, never answer
        try:
            if not sock.recv(4096):
                return
        except OSError:
            return


def serve(ctl: Controller, port: int, session):
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind(("127.0.0.1", port))
    srv.listen(8)
    ctl.register(srv)

    def accept_loop():
        while True:
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            ctl.register(conn)
            target = (lambda c=conn: RTDESession(ctl, c).run()) if session is None else (lambda c=conn: session(ctl, c))
            threading.Thread(target=target, daemon=True).start()

    threading.Thread(target=accept_loop, daemon=True).start()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--events", default=None, help="JSON-lines file of received commands")
    ap.add_argument("--start-pose", type=float, nargs=6, default=[0.3, 0.0, 0.4, 0.0, 3.14159, 0.0])
    ap.add_argument("--time-scale", type=float, default=20.0, help="motion runs this many times faster")
    ap.add_argument("--max-rate", type=float, default=125.0, help="cap on the data stream rate (Hz)")
    ap.add_argument("--fault", choices=["drop", "drop_idle", "stall", "protective_stop", "estop", "no_program"], default=None)
    ap.add_argument("--after-moves", type=int, default=0)
    ap.add_argument("--halt-fraction", type=float, default=None, help="protective stop at this part of the move")
    ap.add_argument("--mute", action="store_true")
    ap.add_argument("--max-seconds", type=float, default=60.0)
    args = ap.parse_args(argv)
    if args.fault in ("protective_stop", "estop") and args.halt_fraction is None:
        args.halt_fraction = 0.5
    ctl = Controller(args)
    if args.mute:
        for p in (RTDE_PORT, DASHBOARD_PORT, SCRIPT_PORT):
            serve(ctl, p, mute_session)
    else:
        serve(ctl, RTDE_PORT, None)
        serve(ctl, DASHBOARD_PORT, dashboard_session)
        serve(ctl, SCRIPT_PORT, script_session)
    ctl.log(event="ready")
    print("READY", flush=True)

    def watch_stdin():
        try:
            for line in sys.stdin:  # "drop": the controller goes away now
                if line.strip() == "drop":
                    ctl.die("dropped on request")
        finally:
            os._exit(0)

    threading.Thread(target=watch_stdin, daemon=True).start()
    deadline = time.monotonic() + args.max_seconds
    while time.monotonic() < deadline:
        time.sleep(0.05)
    os._exit(0)


if __name__ == "__main__":
    main()
