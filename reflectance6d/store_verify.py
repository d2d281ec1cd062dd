"""Verification of a field store: digests of committed positions, incomplete writes.

``verify_store`` reads every array of every committed position, recomputes its BLAKE2b
digest and compares it with the commit marker (a missing chunk reads as fill and so is
caught here too), checks the CSR invariants (indptr non-decreasing from 0 to nnz,
indices inside the level's block grid, finite values), and lists positions without a
marker and stray temporary files.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .progress import Progress
from .store_commit import digest, try_position_lock, _unlock
from .store_layout import ViewKey, position_name

__all__ = ["VerifyReport", "verify_store"]


@dataclass
class VerifyReport:
    """committed_ok : positions whose every digest matched
    corrupt : position → what was wrong
    incomplete : uncommitted positions (interrupted, or being written: see ``in_progress``)
    in_progress : the subset of ``incomplete`` whose write lock a live process holds
    stray_files : leftover temporary files (relative paths)
    """

    path: str
    committed_ok: list[int] = field(default_factory=list)
    corrupt: dict[int, str] = field(default_factory=dict)
    incomplete: list[int] = field(default_factory=list)
    in_progress: list[int] = field(default_factory=list)
    stray_files: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not (self.corrupt or self.incomplete or self.stray_files)

    def summary(self) -> str:
        lines = [f"field {self.path}: {len(self.committed_ok)} committed position(s) verified"]
        for p, why in sorted(self.corrupt.items()):
            lines.append(f"  CORRUPT position {p}: {why}")
        for p in self.incomplete:
            state = "being written by a live process" if p in self.in_progress else "interrupted write (no commit marker)"
            lines.append(f"  INCOMPLETE position {p}: {state}")
        for f in self.stray_files:
            lines.append(f"  stray temporary file {f}")
        lines.append("OK" if self.ok else "NOT OK: incomplete positions are rewritten by the next run; "
                     "`reflectance6d verify --repair` removes them")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {
            "path": self.path, "ok": self.ok, "committed_ok": self.committed_ok,
            "corrupt": {str(k): v for k, v in self.corrupt.items()}, "incomplete": self.incomplete,
            "in_progress": self.in_progress, "stray_files": self.stray_files,
        }


def verify_store(store, *, positions=None, progress: bool = False) -> VerifyReport:
    from .store import _stray_files

    report = VerifyReport(str(store.path))
    committed = store.positions()
    todo = committed if positions is None else [p for p in committed if p in set(int(q) for q in positions)]
    with Progress("verify", len(todo), enabled=progress) as bar:
        for p in todo:
            try:
                _verify_position(store, p)
                report.committed_ok.append(p)
            except Exception as exc:  # noqa: BLE001 - any failure is a finding, reported by position
                report.corrupt[p] = f"{type(exc).__name__}: {exc}"
            bar.update()
    for p in store.incomplete_positions():
        report.incomplete.append(p)
        if (store.path / ".locks" / f"{position_name(p)}.lock").is_file():
            fd = try_position_lock(store.path, p)
            if fd is None:
                report.in_progress.append(p)
            else:
                _unlock(fd)
    report.stray_files = [str(f.relative_to(store.path)) for f in _stray_files(store.path)]
    return report


def _verify_position(store, position: int) -> None:
    marker = store.marker(position)
    if int(marker.get("position", -1)) != position:
        raise ValueError(f"marker names position {marker.get('position')}")
    for vrec in marker["views"]:
        key = ViewKey(position, int(vrec["view"]))
        info = store.view_info(key)
        if list(info.camera_shape) != list(vrec["camera_shape"]):
            raise ValueError(f"view {key}: camera_shape {info.camera_shape} != marker {vrec['camera_shape']}")
        if len(info.levels) != len(vrec["levels"]):
            raise ValueError(f"view {key}: {len(info.levels)} levels, marker has {len(vrec['levels'])}")
        for li, (lv, lrec) in enumerate(zip(info.levels, vrec["levels"])):
            arrays = {name: np.asarray(store._array(key, li, name)[...]) for name in ("indptr", "indices", "data", "tiles")}
            for name, a in arrays.items():
                if digest(a) != lrec["digests"][name]:
                    raise ValueError(f"view {key} level {li}: {name} digest differs from the commit marker")
            ip, idx, dat = arrays["indptr"], arrays["indices"], arrays["data"]
            if ip.shape != (info.n_camera + 1,) or ip[0] != 0 or np.any(np.diff(ip) < 0) or ip[-1] != idx.shape[0]:
                raise ValueError(f"view {key} level {li}: indptr is not a valid row pointer for {idx.shape[0]} entries")
            if idx.shape[0] != int(lrec["nnz"]) or dat.shape != (idx.shape[0], store.channels):
                raise ValueError(f"view {key} level {li}: {idx.shape[0]} indices, data {dat.shape}, marker nnz {lrec['nnz']}")
            if idx.size and int(idx.max()) >= lv.grid.n_blocks:
                raise ValueError(f"view {key} level {li}: column {int(idx.max())} outside {lv.grid.n_blocks} blocks")
            if not np.all(np.isfinite(dat)):
                raise ValueError(f"view {key} level {li}: non-finite values")
