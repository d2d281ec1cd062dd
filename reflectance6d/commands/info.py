"""``reflectance6d info FIELD``: positions, views, levels, sizes and metadata of a field.

    reflectance6d info scene.r6d
    reflectance6d info scene.r6d --position 3 --json

Reads only attributes and commit markers (no transport data).
"""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["register", "run_info", "field_info"]


def register(sub) -> None:
    p = sub.add_parser("info", help="describe a field store (positions, levels, sizes, metadata)",
                       description="Print a field store's settings, and per position its views, levels, entry "
                       "counts, bytes on disk, capture metadata and calibration summary.")
    p.add_argument("field", type=Path, help="the field store (a .r6d directory)")
    p.add_argument("--position", type=int, action="append", metavar="P", help="only these positions (repeatable)")
    p.add_argument("--json", action="store_true", help="print plain data as JSON (calibration included in full)")
    p.set_defaults(handler=run_info)


def field_info(store, positions=None) -> dict:
    """Plain-data description of a field (what ``info --json`` prints)."""
    out = {"path": str(store.path), **{k: v for k, v in store.attrs.items()}, "positions": [],
           "incomplete_positions": store.incomplete_positions()}
    committed = store.positions()
    for p in committed if positions is None else [q for q in committed if q in set(positions)]:
        m = store.marker(p)
        pi = store.position_info(p)
        views = []
        for v in store.views(p):
            vi = store.view_info((p, v))
            views.append({
                "view": v, "camera_shape": list(vi.camera_shape), "nnz": vi.nnz,
                "levels": [{"grid_shape": list(lv.grid.grid_shape), "nnz": lv.nnz} for lv in vi.levels],
            })
        nnz = sum(v["nnz"] for v in views)
        out["positions"].append({
            "position": p, "written_utc": m.get("written_utc"), "bytes": m.get("bytes"),
            "bytes_per_entry": (m.get("bytes") / nnz) if nnz and m.get("bytes") else None,
            "write_s": m.get("write_s"), "views": views, "capture": pi.get("capture", {}),
            "calibration": pi.get("calibration", {}),
        })
    return out


def run_info(args) -> int:
    from reflectance6d.store import FieldStore

    store = FieldStore.open(args.field, "r")
    info = field_info(store, args.position)
    if args.json:
        print(json.dumps(info, indent=1))
        return 0
    hp, wp = info["projector_shape"]
    print(f"field {info['path']}")
    print(f"  schema {info['schema_version']}, projector {hp}x{wp} (HxW), {info['channels']} channel(s), "
          f"values {info['value_dtype']}, compression {info['compression']}, row block {info['row_block']} rows")
    if info.get("meta"):
        print(f"  meta: {json.dumps(info['meta'])}")
    total_b = total_n = 0
    for pos in info["positions"]:
        cap = pos["capture"]
        capture = ", ".join(f"{k}={cap[k]:.4g}" if isinstance(cap.get(k), float) else f"{k}={cap[k]}"
                            for k in ("method", "frames", "acquire_s", "compute_s") if k in cap)
        bpe = f", {pos['bytes_per_entry']:.2f} B/entry" if pos["bytes_per_entry"] else ""
        print(f"  position {pos['position']}: {len(pos['views'])} view(s), {pos['bytes'] or 0:,} bytes{bpe}"
              + (f"; {capture}" if capture else ""))
        for v in pos["views"]:
            hc, wc = v["camera_shape"]
            levels = " + ".join(f"{lv['grid_shape'][0]}x{lv['grid_shape'][1]}:{lv['nnz']:,}" for lv in v["levels"])
            print(f"    view {v['view']}: camera {hc}x{wc}, {v['nnz']:,} entries (levels {levels})")
        cams = pos["calibration"].get("cameras") or []
        if cams:
            print(f"    calibration: {', '.join(c.get('lensmodel', '?') for c in cams)}"
                  + (f"; projector {pos['calibration']['projector'].get('lensmodel')}" if "projector" in pos["calibration"] else ""))
        total_b += pos["bytes"] or 0
        total_n += sum(v["nnz"] for v in pos["views"])
    print(f"  {len(info['positions'])} committed position(s), {total_n:,} entries, {total_b:,} bytes"
          + (f" ({total_b / total_n:.2f} B/entry)" if total_n else ""))
    if info["incomplete_positions"]:
        print(f"  INCOMPLETE (no commit marker): {info['incomplete_positions']} — see `reflectance6d verify`")
    return 0
