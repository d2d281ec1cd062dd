"""SIGKILL at random moments, then resume: the field equals an uninterrupted run's, and
no committed position is ever lost or rewritten.

Each run is ``reflectance6d.cli.main(["capture", RUN.yaml, "--quiet"])`` in its own
process, forked from a server that imported everything once (see capture_zygote.py),
so a trial costs the capture work, not seconds of imports. The kill delay is uniform
over the duration of an uninterrupted run, so kills land while the store is being
created, while frames are journaled, while a position is being committed, and between
positions; the test checks that they did land in different phases.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from runs_helpers import HERE, assert_fields_equal, field_arrays, synthetic_transports, write_transport_run

# the issue asks for at least 20 trials; R6D_SIGKILL_TRIALS may raise it (never lower)
TRIALS = max(20, int(os.environ.get("R6D_SIGKILL_TRIALS", "20")))
N_POSITIONS = 3


class Zygote:
    def __init__(self, workdir: Path):
        self.workdir = workdir

    def __enter__(self):
        self.proc = subprocess.Popen([sys.executable, str(HERE / "capture_zygote.py")], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, bufsize=1)
        return self

    def __exit__(self, *exc):
        self.proc.stdin.close()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()

    def _read(self, timeout_s=60.0) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("capture zygote exited")
        msg = json.loads(line)
        if "error" in msg:
            raise RuntimeError(msg["error"])
        return msg

    def run(self, run_yaml: Path, *, kill_after_s: float | None = None) -> dict:
        log = run_yaml.parent / "child.log"
        req = {"argv": ["capture", str(run_yaml), "--quiet"], "cwd": str(run_yaml.parent), "log": str(log)}
        self.proc.stdin.write(json.dumps(req) + "\n")
        self.proc.stdin.flush()
        started = self._read()
        if kill_after_s is not None:
            time.sleep(kill_after_s)
            try:
                os.kill(started["pid"], signal.SIGKILL)
            except ProcessLookupError:
                pass
        return self._read()


def _snapshot(field: Path) -> dict:
    """{position: (write_id, digest of every file of the position)} of committed positions."""
    from reflectance6d.store import FieldStore
    from reflectance6d.store_layout import position_name

    if not (field / "zarr.json").exists():
        return {}
    try:
        store = FieldStore.open(field)
    except Exception:  # noqa: BLE001 - a store killed while being created has no positions
        return {}
    out = {}
    for p in store.positions():
        pdir = field / "positions" / position_name(p)
        h = hashlib.blake2b(digest_size=16)
        for f in sorted(x for x in pdir.rglob("*") if x.is_file()):
            h.update(str(f.relative_to(pdir)).encode())
            h.update(f.read_bytes())
        out[p] = (store.marker(p)["write_id"], h.hexdigest())
    return out


def _journal_frames(journal: Path) -> int:
    return sum(1 for _ in journal.glob("position-*.frames")) if journal.exists() else 0


def test_sigkill_at_random_moments_then_resume(tmp_path):
    from reflectance6d.store import FieldStore

    transports = synthetic_transports(N_POSITIONS, camera=(5, 6), projector=(2, 4), seed=11)
    rng = np.random.default_rng(20261213)
    with Zygote(tmp_path) as z:
        durations = []
        for name in ("ref", "ref2"):  # the shorter of two uninterrupted runs (the machine is shared)
            res = z.run(write_transport_run(tmp_path / name, transports))
            assert res["exit"] == 0, (tmp_path / name / "child.log").read_text()
            durations.append(res["elapsed_s"])
        t_run = min(durations)
        assert_fields_equal(field_arrays(tmp_path / "ref2" / "out" / "field.r6d"),
                            field_arrays(tmp_path / "ref" / "out" / "field.r6d"))
        ref = field_arrays(tmp_path / "ref" / "out" / "field.r6d")
        # the reference itself is the truth (brute force of an ideal rig, float32 field)
        store = FieldStore.open(tmp_path / "ref" / "out" / "field.r6d")
        for k, t in enumerate(transports):
            np.testing.assert_array_equal(store.read_position(k)[0].to_full().to_dense(), t.to_full().to_dense())

        phases = {"no field yet": 0, "field, nothing committed": 0, "some committed": 0, "all committed": 0,
                  "journal holds frames": 0, "finished before the kill": 0}
        kills = 0
        for trial in range(TRIALS):
            d = tmp_path / f"trial{trial:02d}"
            run_yaml = write_transport_run(d, transports)
            field, journal = d / "out" / "field.r6d", d / "out" / "field.r6d.journal"
            seen: dict = {}
            for _ in range(1 + trial % 2):  # one or two kills, each followed by a resume
                res = z.run(run_yaml, kill_after_s=float(rng.uniform(0.0, t_run)))
                kills += 1
                if res["signal"] is None:
                    assert res["exit"] == 0, (d / "child.log").read_text()
                    phases["finished before the kill"] += 1
                    t_run *= 0.8  # the machine got faster: aim the kills earlier
                else:
                    assert res["signal"] == signal.SIGKILL
                snap = _snapshot(field)
                if not field.exists():
                    phases["no field yet"] += 1
                elif not snap:
                    phases["field, nothing committed"] += 1
                elif len(snap) < N_POSITIONS:
                    phases["some committed"] += 1
                else:
                    phases["all committed"] += 1
                if _journal_frames(journal):
                    phases["journal holds frames"] += 1
                for p, ident in seen.items():  # nothing committed earlier was lost or rewritten
                    assert snap.get(p) == ident, f"trial {trial}: position {p} changed after a kill"
                seen.update(snap)
            res = z.run(run_yaml)
            assert res["exit"] == 0, (d / "child.log").read_text()
            final = _snapshot(field)
            for p, ident in seen.items():
                assert final[p] == ident, f"trial {trial}: committed position {p} was rewritten by the resume"
            assert sorted(final) == list(range(N_POSITIONS))
            assert_fields_equal(field_arrays(field), ref)
            assert not journal.exists(), f"trial {trial}: journal left behind"
            report = FieldStore.open(field).verify()
            assert report.ok, report
    print(f"\n{TRIALS} trials, {kills} SIGKILLs over a {min(durations):.2f} s run; state at the kills: {phases}")
    # the kills landed in different phases of the run
    landed = [k for k in ("no field yet", "field, nothing committed", "some committed", "all committed") if phases[k]]
    assert len(landed) >= 3, phases
    assert phases["journal holds frames"] >= 2, phases
