"""Start and stop the fake UR controller (tests/runs/fake_ur.py) in its own process.

The ports are fixed by ur-rtde (RTDE 30004, dashboard 29999, script 30003; the control
client accepts no other ports), so only one fake runs at a time: an ``fcntl`` lock file
serialises fakes across processes, and each start waits until the ports are free.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["FakeUR", "ports_free", "UR_PORTS"]

UR_PORTS = (30004, 29999, 30003)
_HERE = Path(__file__).resolve().parent
_LOCK = Path(tempfile.gettempdir()) / "reflectance6d-fake-ur.lock"


def ports_free(host: str = "127.0.0.1") -> bool:
    """True when nothing listens on any of the UR ports."""
    for p in UR_PORTS:
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex((host, p)) == 0:
                return False
    return True


class FakeUR:
    """``with FakeUR(tmp_path, fault="stall", after_moves=2) as ur: ...``

    ur.events() : the JSON events the controller logged (commands received, ...)
    ur.moves() : the moveL/moveJ commands received, in order
    ur.drop() : the controller vanishes at once (a dropped connection)
    ur.stop() : end the controller now (closes its stdin; killed if it lingers)
    """

    def __init__(self, workdir, *, fault: str | None = None, after_moves: int = 0, mute: bool = False,
                 time_scale: float = 20.0, start_pose=None, max_seconds: float = 60.0, halt_fraction=None):
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.events_path = self.workdir / f"fake-ur-events-{os.getpid()}-{time.monotonic_ns()}.jsonl"
        self.args = [sys.executable, str(_HERE / "fake_ur.py"), "--events", str(self.events_path),
                     "--time-scale", str(time_scale), "--max-seconds", str(max_seconds)]
        if fault:
            self.args += ["--fault", fault, "--after-moves", str(after_moves)]
        if halt_fraction is not None:
            self.args += ["--halt-fraction", str(halt_fraction)]
        if mute:
            self.args.append("--mute")
        if start_pose is not None:
            self.args += ["--start-pose", *[str(float(v)) for v in start_pose]]
        self.proc: subprocess.Popen | None = None
        self._lock_file = None

    def __enter__(self):
        self._lock_file = open(_LOCK, "w")
        fcntl.flock(self._lock_file, fcntl.LOCK_EX)
        deadline = time.monotonic() + 20.0
        while not ports_free():
            if time.monotonic() > deadline:
                self._release()
                raise RuntimeError(f"UR ports {UR_PORTS} stay busy on 127.0.0.1; another controller is running")
            time.sleep(0.1)
        self.proc = subprocess.Popen(self.args, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)
        line = self.proc.stdout.readline()
        if line.strip() != "READY":
            rest = self.proc.stdout.read() if self.proc.poll() is not None else ""
            self.stop()
            raise RuntimeError(f"fake UR controller did not start: {line}{rest}")
        return self

    def __exit__(self, *exc):
        self.stop()

    def stop(self):
        if self.proc is not None:
            with contextlib.suppress(OSError):
                self.proc.stdin.close()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
            self.proc.stdout.close()
            self.proc = None
        self._release()

    def _release(self):
        if self._lock_file is not None:
            fcntl.flock(self._lock_file, fcntl.LOCK_UN)
            self._lock_file.close()
            self._lock_file = None

    def drop(self, timeout_s: float = 5.0) -> None:
        """Make the controller vanish now (every socket closed, process gone)."""
        self.proc.stdin.write("drop\n")
        self.proc.stdin.flush()
        self.proc.wait(timeout=timeout_s)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def events(self) -> list[dict]:
        if not self.events_path.exists():
            return []
        out = []
        for line in self.events_path.read_text().splitlines():
            if line.strip():
                out.append(json.loads(line))
        return out

    def moves(self) -> list[dict]:
        return [e for e in self.events() if e.get("event") == "command" and e.get("cmd") in ("moveL", "moveJ")]
