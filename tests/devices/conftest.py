"""Fixtures for the device tests: a private Xvfb server per screen size."""

from __future__ import annotations

import os
import shutil
import subprocess
import time

import pytest


class _Xvfb:
    def __init__(self, width: int, height: int):
        exe = shutil.which("Xvfb")
        if exe is None:
            pytest.skip("Xvfb is not installed (run .ci/install-xvfb, or apt-get install xvfb); "
                        "the real display path cannot be tested without an X server")
        r, w = os.pipe()
        self.proc = subprocess.Popen(
            [exe, "-displayfd", str(w), "-screen", "0", f"{width}x{height}x24", "-nolisten", "tcp", "-noreset"],
            pass_fds=(w,), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        )
        os.close(w)
        num = b""
        deadline = time.monotonic() + 15
        while not num.endswith(b"\n") and time.monotonic() < deadline:
            chunk = os.read(r, 16)
            if not chunk:
                break
            num += chunk
        os.close(r)
        if not num.strip():
            err = self.proc.stderr.read().decode(errors="replace") if self.proc.poll() is not None else ""
            self.proc.kill()
            pytest.skip(f"Xvfb did not start: {err.strip()[:300]}")
        self.display = f":{int(num)}"
        self.shape = (height, width)

    def stop(self):
        self.proc.terminate()
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.proc.kill()


@pytest.fixture(scope="session")
def xvfb_factory():
    """xvfb_factory(width, height) -> server with .display (":N") and .shape (H, W)."""
    pytest.importorskip("pygame", reason="pygame-ce (the 'display' extra / dev group) is not installed")
    pytest.importorskip("mss", reason="mss (the 'screengrab' extra / dev group) is not installed")
    servers: dict = {}

    def make(width: int, height: int) -> _Xvfb:
        if (width, height) not in servers:
            servers[(width, height)] = _Xvfb(width, height)
        return servers[(width, height)]

    yield make
    for s in servers.values():
        s.stop()


@pytest.fixture()
def xvfb(xvfb_factory, monkeypatch):
    """A 32×24 Xvfb screen, exported as $DISPLAY for the test."""
    server = xvfb_factory(32, 24)
    monkeypatch.setenv("DISPLAY", server.display)
    return server
