"""Writer processes for the SIGKILL test.

``python crash_writer.py --server``: a small fork server. It imports the store once,
never opens a store itself (so it has no I/O threads when it forks), and answers on
stdin/stdout:

- ``run FIELD N SEED`` → forks a writer child and answers ``pid P``. The child writes
  positions 0..N-1 that are not committed yet (``expected_views(p, seed)``) and exits 0.
- ``wait P`` → reaps child P and answers ``status S`` (the exit code, or −signal).

The test kills children with SIGKILL at random moments; a fork costs milliseconds, so
many kills fit in a short test. ``python crash_writer.py FIELD N SEED`` runs one writer
in the foreground.
"""

import os
import sys

from reflectance6d.store import FieldStore
from reflectance6d.store_synthetic import synthetic_views

PROJECTOR = (32, 48)
CAMERA = (16, 24)


def expected_views(position: int, seed: int):
    return synthetic_views(2, CAMERA, PROJECTOR, nnz_per_pixel=12, coarse_fraction=0.3, coarse_level=2,
                           rng=seed * 1000 + position)


def write_all(path: str, n: int, seed: int) -> None:
    # durable=False: fsync guards against power loss, not SIGKILL (the page cache survives
    # a killed process); skipping it keeps the many trials fast
    store = FieldStore.open_or_create(path, projector_shape=PROJECTOR, channels=3, row_block=4,
                                      chunk_entries=2000, durable=False)
    for p in range(n):
        if not store.is_committed(p):
            store.write_position(p, expected_views(p, seed), capture={"frames": p, "seed": seed})


def serve() -> None:
    for line in sys.stdin:
        cmd = line.split()
        if not cmd:
            continue
        if cmd[0] == "run":
            pid = os.fork()
            if pid == 0:
                code = 0
                try:
                    write_all(cmd[1], int(cmd[2]), int(cmd[3]))
                except BaseException as exc:  # noqa: BLE001 - reported through the exit code
                    print(f"writer failed: {exc!r}", file=sys.stderr, flush=True)
                    code = 1
                os._exit(code)
            print(f"pid {pid}", flush=True)
        elif cmd[0] == "wait":
            _, status = os.waitpid(int(cmd[1]), 0)
            code = os.waitstatus_to_exitcode(status)
            print(f"status {code}", flush=True)
        elif cmd[0] == "quit":
            return


if __name__ == "__main__":
    if sys.argv[1:] == ["--server"]:
        serve()
    else:
        write_all(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]))
