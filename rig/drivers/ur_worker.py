"""The process that holds the ur-rtde clients for :class:`rig.drivers.ur.URRobot`.

ur-rtde's constructors block forever (holding the GIL) against a controller that
accepts but never answers, and a ``moveL`` can hang for minutes when the controller
goes away. So the clients live here, in a child process, and the parent bounds every
call with its own deadline and kills this process when one passes.

Protocol: one JSON object per line. The parent writes ``{"id": n, "op": ..., ...}`` to
stdin; this process answers ``{"id": n, "ok": true, "result": ...}`` or ``{"id": n,
"ok": false, "error": "..."}`` on its original stdout. The C++ library prints to
stdout, so that file descriptor is moved aside first and fd 1 is pointed at stderr.

Run as ``python -m rig.drivers.ur_worker``.
"""

from __future__ import annotations

import json
import os
import sys
import traceback

__all__ = ["main"]


class _Clients:
    def __init__(self):
        self.receive = None
        self.control = None

    # -- operations (one per request "op") -------------------------------------------
    def op_ping(self):
        return "pong"

    def op_connect(self, host: str, frequency: float, variables: list[str]):
        import rtde_control
        import rtde_receive

        self.receive = rtde_receive.RTDEReceiveInterface(host, float(frequency), list(variables))
        self.control = rtde_control.RTDEControlInterface(host, float(frequency))
        return {"receive": bool(self.receive.isConnected()), "control": bool(self.control.isConnected())}

    def op_status(self):
        r, c = self.receive, self.control
        if r is None or c is None:
            raise RuntimeError("not connected: call connect first")
        return {
            "receive_connected": bool(r.isConnected()),
            "control_connected": bool(c.isConnected()),
            "timestamp": float(r.getTimestamp()),
            "tcp": [float(v) for v in r.getActualTCPPose()],
            "q": [float(v) for v in r.getActualQ()],
            "robot_mode": int(r.getRobotMode()),
            "safety_mode": int(r.getSafetyMode()),
            "runtime_state": int(r.getRuntimeState()),
            "protective_stop": bool(r.isProtectiveStopped()),
            "emergency_stop": bool(r.isEmergencyStopped()),
        }

    def _require_connected(self, what: str):
        if self.control is None or self.receive is None:
            raise RuntimeError(f"{what}: not connected")
        if not self.control.isConnected() or not self.receive.isConnected():
            raise ConnectionError(
                f"{what} refused: control connected={self.control.isConnected()}, "
                f"receive connected={self.receive.isConnected()}"
            )

    def op_moveL(self, pose: list[float], speed: float, acceleration: float, asynchronous: bool):
        self._require_connected("moveL")
        return bool(self.control.moveL([float(v) for v in pose], float(speed), float(acceleration), bool(asynchronous)))

    def op_isSteady(self):
        self._require_connected("isSteady")
        return bool(self.control.isSteady())

    def op_stopL(self, acceleration: float):
        self._require_connected("stopL")
        self.control.stopL(float(acceleration))
        return True

    def op_close(self):
        if self.control is not None:
            try:
                if self.control.isConnected():
                    self.control.stopScript()
            finally:
                self.control.disconnect()
        if self.receive is not None:
            self.receive.disconnect()
        self.control = self.receive = None
        return True


def main() -> int:
    proto = os.fdopen(os.dup(1), "w", buffering=1, encoding="utf-8")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    clients = _Clients()
    for line in sys.stdin:
        if not line.strip():
            continue
        req = json.loads(line)
        rid = req.pop("id", None)
        op = req.pop("op", "")
        fn = getattr(clients, f"op_{op}", None)
        try:
            if fn is None:
                raise ValueError(f"unknown operation {op!r}")
            reply = {"id": rid, "ok": True, "result": fn(**req)}
        except Exception as exc:  # noqa: BLE001 - every failure is reported to the parent
            reply = {"id": rid, "ok": False, "error": f"{type(exc).__name__}: {exc}",
                     "kind": type(exc).__name__}
            print(traceback.format_exc(), file=sys.stderr, flush=True)
        proto.write(json.dumps(reply) + "\n")
        proto.flush()
        if op == "close":
            break
    return 0


if __name__ == "__main__":
    sys.exit(main())
