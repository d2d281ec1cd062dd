"""``reflectance6d export FIELD --position P [--view V] --format npz``: one view as a transport file.

    reflectance6d export scene.r6d --position 3 --view 1 --format npz --out cam1.npz

Writes the view's transport at full resolution (hierarchical levels expanded, each
coarse entry spread evenly over its block) in the ``.npz`` layout of
:mod:`reflectance6d.transport_file`, which ``rig.sim.transport_rig`` reads back as a
rig. Written to a temporary name and renamed.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["register", "run_export"]


def register(sub) -> None:
    p = sub.add_parser("export", help="export one view of a field as a full-resolution transport file",
                       description="Export one view of a field store as a full-resolution sparse transport "
                       "(.npz, the format the transport-file rig reads).")
    p.add_argument("field", type=Path, help="the field store (a .r6d directory)")
    p.add_argument("--position", type=int, required=True, metavar="P", help="position index")
    p.add_argument("--view", type=int, default=0, metavar="V", help="view index at that position (default 0)")
    p.add_argument("--format", choices=["npz"], default="npz", help="output format (npz)")
    p.add_argument("--dtype", choices=["float32", "float16", "float64"], default="float32",
                   help="value type in the file (default float32)")
    p.add_argument("--out", type=Path, default=None, help="output file (default FIELDNAME_pP_vV.npz)")
    p.set_defaults(handler=run_export)


def run_export(args) -> int:
    import numpy as np

    from reflectance6d.store import FieldStore
    from reflectance6d.transport_file import save_transport_npz

    store = FieldStore.open(args.field, "r")
    t = store.read_view((args.position, args.view))
    out = args.out or Path(f"{args.field.name.split('.')[0]}_p{args.position}_v{args.view}.npz")
    save_transport_npz(out, t, dtype=np.dtype(args.dtype))
    print(f"wrote {out}: camera {t.camera_shape[0]}x{t.camera_shape[1]}, projector "
          f"{t.projector_shape[0]}x{t.projector_shape[1]}, {len(t.levels)} level(s) expanded, "
          f"{out.stat().st_size:,} bytes")
    return 0
