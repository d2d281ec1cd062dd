"""A fork server for the SIGKILL tests: imports once, forks one capture process per request.

Importing numpy, scipy, zarr and the project takes seconds on a loaded 2-core machine,
which would dominate a test that kills ≥ 20 runs at random moments. This process
imports everything once (without starting any thread), then for each request forks a
child that runs the real command line, ``reflectance6d.cli.main(argv)`` — the same
code path as ``reflectance6d capture RUN.yaml`` — in its own process, which the test
kills with SIGKILL.

Protocol on stdin/stdout, one JSON object per line:
    → {"argv": [...], "cwd": "...", "log": "path"}
    ← {"pid": N, "t_fork": monotonic}              as soon as the child exists
    ← {"pid": N, "exit": code | null, "signal": sig | null, "elapsed_s": s}
Stops at EOF on stdin.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time


def main() -> int:
    import capture.methods  # noqa: F401
    import capture.run  # noqa: F401
    import capture.run_config  # noqa: F401
    import reflectance6d.cli  # noqa: F401
    import reflectance6d.commands.capture  # noqa: F401
    import reflectance6d.store  # noqa: F401
    import rig.sim.transport_rig  # noqa: F401
    import zarr  # noqa: F401 - importing zarr starts no thread; using it does (after the fork)
    import zarr.codecs  # noqa: F401
    import zarr.storage  # noqa: F401

    out = sys.stdout
    for line in sys.stdin:
        if not line.strip():
            continue
        req = json.loads(line)
        if threading.active_count() != 1:
            out.write(json.dumps({"error": f"{threading.active_count()} threads; refusing to fork"}) + "\n")
            out.flush()
            continue
        t0 = time.monotonic()
        pid = os.fork()
        if pid == 0:  # the capture process
            try:
                os.chdir(req["cwd"])
                fd = os.open(req["log"], os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
                os.dup2(fd, 1)
                os.dup2(fd, 2)
                code = reflectance6d.cli.main(req["argv"])
            except BaseException as exc:  # noqa: BLE001
                print(f"child failed: {exc!r}", file=sys.stderr, flush=True)
                code = 99
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(int(code))
        out.write(json.dumps({"pid": pid, "t_fork": t0}) + "\n")
        out.flush()
        _, status = os.waitpid(pid, 0)
        res = {"pid": pid, "elapsed_s": time.monotonic() - t0,
               "exit": os.WEXITSTATUS(status) if os.WIFEXITED(status) else None,
               "signal": os.WTERMSIG(status) if os.WIFSIGNALED(status) else None}
        out.write(json.dumps(res) + "\n")
        out.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
