"""The capture journal: every acquired frame made durable before the planner sees it.

A run journals each position separately. Before a frame reaches ``plan.observe`` it is
appended to the position's journal file and (by default) fsynced, so a run killed at
any moment loses at most the frame being acquired. On resume the journal is replayed
into a fresh planner — plans are deterministic functions of their observations — and
the capture continues from where it stopped. Once a position is committed to the
field store its journal file is deleted, so the journal holds at most the positions
in progress (one for a sequential run): its disk use is bounded by the frames of one
position, checked against ``max_bytes`` before every append, and reported.

Layout of a journal directory::

    run.json                 {"format", "version", "run_digest", "created_utc"}
    position-000003.frames   append-only records (below)

A record is ``MAGIC (4 bytes) | header_len (u32) | payload_len (u64) | crc32 (u32) |
header (UTF-8 JSON) | payload``, big-endian, the CRC over header + payload. The first
record of a position file is its ``start`` record (the reading the positioner gave,
the resolved method settings, the rig's shapes); every later record is one ``frame``:
its index, the digest of the pattern it answers, the acquisition time, and one array
per camera, each zlib-compressed raw little-endian bytes. A torn tail (the record
being written when the process died) fails its length or CRC check and is cut off on
open; nothing after a bad record is trusted.

No pickle anywhere; arrays are rebuilt from (dtype, shape, bytes).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from reflectance6d.errors import ConfigError, JournalError

__all__ = ["Journal", "JournalSettings", "PositionJournal", "JournalEntry", "pattern_digest", "JOURNAL_FORMAT"]

log = logging.getLogger(__name__)

JOURNAL_FORMAT = "reflectance6d-capture-journal"
_VERSION = 1
_MAGIC = b"R6J1"
_HEAD = struct.Struct(">4sIQI")
_DTYPES = ("float32", "float16")


def pattern_digest(pattern: np.ndarray) -> str:
    """Short digest (hex) of a projector pattern's float32 values, to check replays."""
    p = np.ascontiguousarray(np.asarray(pattern, np.float32))
    h = hashlib.blake2b(p.tobytes(), digest_size=8)
    h.update(str(p.shape).encode())
    return h.hexdigest()


@dataclass(frozen=True)
class JournalSettings:
    """fsync : fsync every record before the planner sees its frame (False: flush only,
        survives a killed process but not a power cut)
    max_bytes : refuse (JournalError) an append that would grow the journal beyond this
    min_free_bytes : refuse an append when the disk would keep less free space than this
    frame_dtype : "float32" (exact) or "float16" (half the size; the planner observes
        the rounded frame, so a resumed run still equals an uninterrupted one)
    compress_level : zlib level 0–9 (1 = fast)
    """

    fsync: bool = True
    max_bytes: int = 8 * 2**30
    min_free_bytes: int = 256 * 2**20
    frame_dtype: str = "float32"
    compress_level: int = 1

    def __post_init__(self):
        if self.frame_dtype not in _DTYPES:
            raise ConfigError(f"journal.frame_dtype={self.frame_dtype!r}; expected one of {list(_DTYPES)}")
        if not (isinstance(self.max_bytes, int) and self.max_bytes > 0):
            raise ConfigError(f"journal.max_bytes={self.max_bytes!r} must be a positive integer (bytes)")
        if not (isinstance(self.min_free_bytes, int) and self.min_free_bytes >= 0):
            raise ConfigError(f"journal.min_free_bytes={self.min_free_bytes!r} must be a non-negative integer")
        if not (isinstance(self.compress_level, int) and 0 <= self.compress_level <= 9):
            raise ConfigError(f"journal.compress_level={self.compress_level!r} must be an integer 0..9")


@dataclass
class JournalEntry:
    """One replayed frame record."""

    index: int
    pattern_digest: str
    acquire_s: float
    frames: list[np.ndarray]


@dataclass
class JournalStats:
    bytes_written: int = 0
    peak_bytes: int = 0
    records_written: int = 0
    torn_bytes_cut: int = 0
    positions_discarded: list[int] = field(default_factory=list)


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _encode(header: dict, payload: bytes) -> bytes:
    h = json.dumps(header, separators=(",", ":"), sort_keys=True).encode()
    crc = zlib.crc32(h + payload) & 0xFFFFFFFF
    return _HEAD.pack(_MAGIC, len(h), len(payload), crc) + h + payload


def _iter_records(path: Path):
    """Yield (header, payload, end_offset) for each valid record, streaming; stops at the first bad one."""
    with open(path, "rb") as f:
        off = 0
        while True:
            head = f.read(_HEAD.size)
            if len(head) < _HEAD.size:
                return
            magic, hlen, plen, crc = _HEAD.unpack(head)
            if magic != _MAGIC:
                return
            body = f.read(hlen + plen)
            if len(body) < hlen + plen or zlib.crc32(body) & 0xFFFFFFFF != crc:
                return
            try:
                header = json.loads(body[:hlen].decode())
            except (UnicodeDecodeError, json.JSONDecodeError):
                return
            off += _HEAD.size + hlen + plen
            yield header, body[hlen:], off


def _decode_frames(header: dict, payload: bytes) -> list[np.ndarray]:
    frames, off = [], 0
    for a in header["arrays"]:
        raw = zlib.decompress(payload[off:off + a["nbytes"]])
        off += a["nbytes"]
        arr = np.frombuffer(raw, dtype=np.dtype(a["dtype"]).newbyteorder("<")).reshape(a["shape"])
        frames.append(arr.astype(np.float32))
    return frames


class PositionJournal:
    """The journal file of one position: replayed entries and appends."""

    def __init__(self, journal: "Journal", position: int):
        self.journal = journal
        self.position = int(position)
        self.path = journal.directory / f"position-{self.position:06d}.frames"
        self.start: dict | None = None
        self._n_frames = 0
        self._fh = None
        if self.path.exists():
            self._load()

    def _load(self) -> None:
        """Validate the file (streaming), cut a torn tail, read the start record."""
        good_end, n, size = 0, 0, self.path.stat().st_size
        for k, (h, _payload, end) in enumerate(_iter_records(self.path)):
            if k == 0:
                if h.get("kind") != "start" or h.get("position") != self.position:
                    raise JournalError(f"journal {str(self.path)!r} does not start with this position's start record: {h}")
                self.start = h
            elif h.get("kind") != "frame" or h.get("index") != k - 1:
                raise JournalError(f"journal {str(self.path)!r}: record {k} is {h}, expected frame {k - 1}")
            else:
                n += 1
            good_end = end
        if good_end < size:
            cut = size - good_end
            log.warning("journal %s: cutting a torn tail of %d bytes (a record being written when the run stopped)",
                        self.path.name, cut)
            with open(self.path, "r+b") as f:
                f.truncate(good_end)
                f.flush()
                os.fsync(f.fileno())
            self.journal.stats.torn_bytes_cut += cut
        if self.start is None:
            self.path.unlink()
            return
        self._n_frames = n

    def replay(self):
        """Yield every journaled frame as a :class:`JournalEntry`, in order (streaming)."""
        if not self.path.exists():
            return
        for k, (h, payload, _end) in enumerate(_iter_records(self.path)):
            if k == 0:
                continue
            if k > self._n_frames:
                return
            yield JournalEntry(h["index"], h["pattern_digest"], float(h.get("acquire_s", 0.0)), _decode_frames(h, payload))

    @property
    def n_frames(self) -> int:
        """Frames journaled so far (replayable plus appended)."""
        return self._n_frames

    def nbytes(self) -> int:
        return self.path.stat().st_size if self.path.exists() else 0

    def _append(self, header: dict, payload: bytes) -> int:
        rec = _encode(header, payload)
        j = self.journal
        current = j.nbytes()
        if current + len(rec) > j.settings.max_bytes:
            raise JournalError(
                f"journal {str(j.directory)!r} would grow to {current + len(rec)} bytes, beyond journal.max_bytes="
                f"{j.settings.max_bytes}; raise the limit (or use journal.frame_dtype: float16) and resume"
            )
        free = shutil.disk_usage(j.directory).free
        if free - len(rec) < j.settings.min_free_bytes:
            raise JournalError(
                f"only {free} bytes free on the journal's disk ({str(j.directory)!r}), less than "
                f"journal.min_free_bytes={j.settings.min_free_bytes} after this frame; free space and resume"
            )
        new_file = self._fh is None and not self.path.exists()
        if self._fh is None:
            self._fh = open(self.path, "ab")
        self._fh.write(rec)
        self._fh.flush()
        if j.settings.fsync:
            os.fsync(self._fh.fileno())
            if new_file:
                _fsync_dir(j.directory)
        j.stats.bytes_written += len(rec)
        j.stats.records_written += 1
        j.stats.peak_bytes = max(j.stats.peak_bytes, current + len(rec))
        return len(rec)

    def write_start(self, start: dict) -> None:
        """The position's first record: reading, resolved settings, shapes (plain data)."""
        if self.start is not None:
            raise JournalError(f"journal of position {self.position} already has a start record")
        header = {"kind": "start", "position": self.position, **start}
        self._append(header, b"")
        self.start = header

    def append_frames(self, index: int, digest: str, frames: list[np.ndarray], acquire_s: float) -> list[np.ndarray]:
        """Make one frame durable; returns the frames as the planner must observe them.

        With ``frame_dtype`` float16 those are the rounded values that were written, so
        a replay gives the planner exactly what the live run gave it.
        """
        if self.start is None:
            raise JournalError(f"journal of position {self.position}: write_start first")
        if index != self._n_frames:
            raise JournalError(f"journal of position {self.position}: frame {index} appended after {self._n_frames} frames")
        dt = np.dtype(self.journal.settings.frame_dtype).newbyteorder("<")
        arrays, chunks, observed = [], [], []
        for f in frames:
            a = np.ascontiguousarray(np.asarray(f).astype(dt))
            comp = zlib.compress(a.tobytes(), self.journal.settings.compress_level)
            arrays.append({"dtype": self.journal.settings.frame_dtype, "shape": list(a.shape), "nbytes": len(comp)})
            chunks.append(comp)
            observed.append(a.astype(np.float32))
        header = {"kind": "frame", "index": int(index), "pattern_digest": digest, "acquire_s": float(acquire_s),
                  "arrays": arrays}
        self._append(header, b"".join(chunks))
        self._n_frames += 1
        return observed

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def discard(self) -> None:
        """Delete this position's file (after the position is committed to the store)."""
        self.close()
        if self.path.exists():
            self.path.unlink()
            if self.journal.settings.fsync:
                _fsync_dir(self.journal.directory)
        self.journal.stats.positions_discarded.append(self.position)


class Journal:
    """A run's journal directory. ``Journal.open(dir, run_digest, settings)``.

    Refuses (JournalError) a directory written for another run configuration.
    """

    def __init__(self, directory: Path, run_digest: str, settings: JournalSettings):
        self.directory = Path(directory)
        self.run_digest = run_digest
        self.settings = settings
        self.stats = JournalStats()

    @classmethod
    def open(cls, directory, run_digest: str, settings: JournalSettings | None = None) -> "Journal":
        settings = settings or JournalSettings()
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        meta = d / "run.json"
        if meta.exists():
            try:
                info = json.loads(meta.read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise JournalError(f"journal {str(d)!r}: unreadable run.json ({exc})") from exc
            if info.get("format") != JOURNAL_FORMAT:
                raise JournalError(f"{str(d)!r} is not a capture journal (format {info.get('format')!r})")
            if info.get("run_digest") != run_digest:
                raise JournalError(
                    f"journal {str(d)!r} belongs to another run configuration (digest {info.get('run_digest')}, "
                    f"this run {run_digest}); restore the original RUN.yaml, or delete the journal and the "
                    "uncommitted positions will be captured again"
                )
        else:
            import datetime

            tmp = meta.with_name("run.json.partial")
            tmp.write_text(json.dumps({
                "format": JOURNAL_FORMAT, "version": _VERSION, "run_digest": run_digest,
                "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            }, indent=1))
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
            os.replace(tmp, meta)
            _fsync_dir(d)
        for stray in d.glob("*.partial"):
            stray.unlink()
        return cls(d, run_digest, settings)

    def position(self, position: int) -> PositionJournal:
        return PositionJournal(self, position)

    def journaled_positions(self) -> list[int]:
        out = []
        for p in self.directory.glob("position-*.frames"):
            try:
                out.append(int(p.stem.split("-", 1)[1]))
            except ValueError:
                continue
        return sorted(out)

    def nbytes(self) -> int:
        """Bytes on disk now (every file of the journal directory)."""
        return sum(p.stat().st_size for p in self.directory.iterdir() if p.is_file())

    def report(self) -> dict:
        """Disk use (plain data): now, peak, written, limit, torn bytes cut."""
        return {
            "directory": str(self.directory),
            "bytes_now": self.nbytes(),
            "peak_bytes": max(self.stats.peak_bytes, self.nbytes()),
            "bytes_written": self.stats.bytes_written,
            "records_written": self.stats.records_written,
            "max_bytes": self.settings.max_bytes,
            "torn_bytes_cut": self.stats.torn_bytes_cut,
        }

    def remove_if_empty(self) -> bool:
        """Delete the directory once no position file is left (the run is complete)."""
        if self.journaled_positions():
            return False
        for p in self.directory.iterdir():
            p.unlink()
        self.directory.rmdir()
        return True
