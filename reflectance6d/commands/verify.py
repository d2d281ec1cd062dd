"""``reflectance6d verify FIELD``: check commit markers and digests, list incomplete positions.

    reflectance6d verify scene.r6d            # exit 0 when every position is committed and intact
    reflectance6d verify scene.r6d --repair   # first remove what interrupted writes left
    reflectance6d verify scene.r6d --json

Reads every array of every committed position and compares its BLAKE2b digest with the
commit marker; lists positions without a marker (interrupted writes, which the next
capture run rewrites) and stray temporary files. ``--repair`` removes those leftovers
(never a position another process is writing right now); committed data is never
touched. Exit codes: 0 OK, 1 problems found, 2 not a readable field.
"""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["register", "run_verify"]


def register(sub) -> None:
    p = sub.add_parser("verify", help="check a field store's commit markers and checksums",
                       description="Verify every committed position of a field store (digests, CSR invariants) "
                       "and list incomplete positions and stray temporary files.")
    p.add_argument("field", type=Path, help="the field store (a .r6d directory)")
    p.add_argument("--repair", action="store_true",
                   help="remove uncommitted positions and temporary files left by interrupted writes first")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(handler=run_verify)


def run_verify(args) -> int:
    from reflectance6d.store import FieldStore

    removed: list[str] = []
    if args.repair:
        store = FieldStore.open(args.field, "a", cleanup=False)
        removed = store.cleanup()
    else:
        store = FieldStore.open(args.field, "r")
    report = store.verify(progress=not (args.quiet or args.json))
    if args.json:
        d = report.to_dict()
        d["removed"] = removed
        print(json.dumps(d, indent=1))
    else:
        for r in removed:
            print(f"removed {r}")
        print(report.summary())
    return 0 if report.ok else 1
