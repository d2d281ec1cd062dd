"""A writer killed with SIGKILL at random moments never leaves a field that reads wrong.

Writers are forked from a pre-imported server process (tests/store/crash_writer.py), so
each trial costs milliseconds; ``R6D_CRASH_KILLS`` sets the number of kills.
"""

import importlib.util
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from reflectance6d.store import FieldStore
from reflectance6d.store_layout import decode_values, encode_values

HERE = Path(__file__).resolve().parent
N_POSITIONS = 6
KILLS = int(os.environ.get("R6D_CRASH_KILLS", "6"))

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")


def _writer_module():
    spec = importlib.util.spec_from_file_location("crash_writer", HERE / "crash_writer.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class ForkServer:
    def __init__(self):
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
        env["PYTHONPATH"] = os.pathsep.join([str(HERE.parents[1]), env.get("PYTHONPATH", "")])
        self.p = subprocess.Popen([sys.executable, str(HERE / "crash_writer.py"), "--server"], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, text=True, env=env)

    def ask(self, line: str) -> str:
        self.p.stdin.write(line + "\n")
        self.p.stdin.flush()
        answer = self.p.stdout.readline()
        assert answer, f"fork server died (exit {self.p.poll()})"
        return answer.split()[1]

    def close(self):
        try:
            self.p.stdin.write("quit\n")
            self.p.stdin.close()
        except BrokenPipeError:
            pass
        self.p.wait(timeout=30)


def _check_field(path, writer, seed, expected_cache):
    """Committed positions bit-identical; everything else reported by verify."""
    r = FieldStore.open(path)  # read-only: no cleanup
    committed = r.positions()
    for pos in committed:
        if pos not in expected_cache:
            expected_cache[pos] = writer.expected_views(pos, seed)
        back = r.read_position(pos)
        assert len(back) == 2
        for a, b in zip(expected_cache[pos], back):
            for la, lb in zip(a.levels, b.levels):
                np.testing.assert_array_equal(la.matrix.indptr, lb.matrix.indptr)
                np.testing.assert_array_equal(la.matrix.indices, lb.matrix.indices)
                np.testing.assert_array_equal(decode_values(*encode_values(la.matrix.data, np.float16)), lb.matrix.data)
        assert r.capture_meta(pos) == {"frames": pos, "seed": seed}
    rep = r.verify()
    assert not rep.corrupt, rep.summary()
    assert rep.committed_ok == committed
    on_disk = sorted(p for p in range(N_POSITIONS) if (Path(path) / "positions" / f"p{p:06d}").exists())
    assert sorted(committed + rep.incomplete) == on_disk
    assert rep.in_progress == []  # the killed writer holds no lock any more
    return committed, rep


def test_sigkill_at_random_moments(tmp_path):
    writer = _writer_module()
    rng = np.random.default_rng(int(os.environ.get("R6D_CRASH_SEED", "20250")))
    seed = 3
    server = ForkServer()
    try:
        # how long an uninterrupted run takes sets the range of kill moments
        # (timed on a second run: the first one pays cold caches and compilation)
        for attempt in range(2):
            ref = tmp_path / f"reference{attempt}.r6d"
            t0 = time.perf_counter()
            assert server.ask(f"wait {server.ask(f'run {ref} {N_POSITIONS} {seed}')}") == "0"
            full_s = time.perf_counter() - t0
        expected: dict = {}
        _check_field(ref, writer, seed, expected)

        path = tmp_path / "crash.r6d"
        kills = mid_write = 0
        need = max(1, KILLS // 4)
        prev: list[int] = []
        # KILLS kills at least; more (up to 6 × KILLS) while too few landed inside a
        # write, since on a loaded machine random moments can all fall between writes
        while kills < KILLS or (mid_write < need and kills < 6 * KILLS):
            pid = int(server.ask(f"run {path} {N_POSITIONS} {seed}"))
            # a moment within what is left to write (startup, writes, commits, cleanup)
            time.sleep(float(rng.uniform(0.0, 0.8 * full_s * (N_POSITIONS - len(prev)) / N_POSITIONS)))
            os.kill(pid, signal.SIGKILL)  # a child that already exited is a zombie: no error
            status = int(server.ask(f"wait {pid}"))
            if status == 0:  # it finished before the kill: start again on a fresh field
                committed, rep = _check_field(path, writer, seed, expected)
                assert committed == list(range(N_POSITIONS)) and rep.ok
                import shutil

                shutil.rmtree(path)
                prev = []
                continue
            assert status == -signal.SIGKILL, f"writer failed with status {status}"
            kills += 1
            if not path.exists():
                continue  # killed before it created the field
            committed, rep = _check_field(path, writer, seed, expected)
            assert set(prev) <= set(committed), "a committed position was lost"
            prev = committed
            mid_write += bool(rep.incomplete or rep.stray_files)
        # the next run cleans up and rewrites what was not committed
        assert server.ask(f"wait {server.ask(f'run {path} {N_POSITIONS} {seed}')}") == "0"
        committed, rep = _check_field(path, writer, seed, expected)
        assert committed == list(range(N_POSITIONS))
        assert rep.ok, rep.summary()
        assert mid_write >= need, f"only {mid_write} of {kills} kills landed inside a write"
        print(f"{kills} kills, {mid_write} inside a write; uninterrupted run {full_s:.2f} s")
    finally:
        server.close()
