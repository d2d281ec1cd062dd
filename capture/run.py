"""Multi-position capture runs that never lose data and resume where they stopped.

For every position of a run (see :mod:`capture.run_session`):

1. positions already committed to the field are skipped (never rewritten);
2. the positioner moves to the station and returns its measured reading;
3. if the position's journal exists, its start record gives the method settings
   (with the noise threshold resolved when it was first started) and its frames are
   replayed into a fresh planner, each checked against the pattern the planner asks
   for; otherwise the settings are resolved now and the start record written;
4. every new frame is appended to the journal and made durable *before*
   ``plan.observe`` sees it;
5. the transports are committed to the field (the store writes a commit marker
   last), and only then is the position's journal deleted.

Killed at any point, a re-run (plain or ``--resume``) produces the same field as an
uninterrupted run, provided the rig's frames are a deterministic function of the
pattern (an ideal simulation; a real rig re-measures the frames after the resume
point, as it must). A positioner fault (protective stop, dropped connection, stalled
stream, G-code alarm, watchdog) stops the run at once, without further motion, with
the journal intact; a re-run after the fault is cleared completes the run.

``capture`` must not write storage formats: the field store is a *sink* handed in by
the caller (``reflectance6d capture`` passes a :class:`reflectance6d.store.FieldStore`).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field
from typing import Callable, Protocol, Sequence

import numpy as np

from reflectance6d.errors import ConfigError, JournalError
from reflectance6d.progress import Progress
from reflectance6d.transport import Transport

from .journal import Journal, PositionJournal, pattern_digest
from .plan import Method, check_frames, get_method, resolve_settings
from .run_config import RunConfig
from .run_session import PositionerMovedError, PositionSpec, RunSession

__all__ = ["FieldSink", "RunReport", "PositionReport", "run_capture", "RESUME_TOLERANCE"]

log = logging.getLogger(__name__)

#: a resumed position continues its journal only if the positioner reads within this
#: of the reading journaled when the position started (metres, radians); otherwise the
#: journal is discarded and the position captured again from its first frame
RESUME_TOLERANCE = {"position_m": 1e-4, "rotation_rad": 1e-3}


class FieldSink(Protocol):
    """Where committed positions go (a :class:`reflectance6d.store.FieldStore` is one)."""

    def positions(self) -> list[int]: ...

    def write_position(self, position: int, transports: Sequence[Transport], *, calibration: dict | None = None,
                       capture: dict | None = None) -> dict: ...


@dataclass
class PositionReport:
    position: int
    frames: int
    replayed: int
    acquire_s: float
    compute_s: float
    elapsed_s: float
    reading: list | None = None


@dataclass
class RunReport:
    """What a run did (plain data via :meth:`as_dict`)."""

    name: str
    run_digest: str
    positions_total: int
    skipped: list[int] = field(default_factory=list)
    captured: list[PositionReport] = field(default_factory=list)
    journal: dict = field(default_factory=dict)
    elapsed_s: float = 0.0
    complete: bool = False

    @property
    def frames_acquired(self) -> int:
        return sum(p.frames - p.replayed for p in self.captured)

    @property
    def frames_replayed(self) -> int:
        return sum(p.replayed for p in self.captured)

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["frames_acquired"] = self.frames_acquired
        d["frames_replayed"] = self.frames_replayed
        return d


def _settings_from_journal(method: Method, values: dict):
    """The settings a journal was recorded with: its start record's values; a setting
    added since takes its legacy value (:attr:`Method.journal_legacy_settings`), not
    today's default, so an old journal replays into the plan it was captured with."""
    known = {f.name: f for f in dataclasses.fields(method.Settings)}
    values = {**method.journal_legacy_settings, **values}
    fixed = {}
    for k, v in values.items():
        default = known[k].default if k in known else None
        fixed[k] = tuple(v) if isinstance(v, list) and isinstance(default, tuple) else v
    return method.settings_from_dict(fixed)


def _reading_matches(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.shape != b.shape:
        return False
    if np.linalg.norm(a[:3] - b[:3]) > RESUME_TOLERANCE["position_m"]:
        return False
    if a.size == 6:
        from rig.workspace import rotation_angle_between

        return rotation_angle_between(a[3:6], b[3:6]) <= RESUME_TOLERANCE["rotation_rad"]
    return True


class _Bar:
    """Progress over the whole run: frames done, estimated total, position note."""

    def __init__(self, name: str, n_positions: int, enabled: bool):
        self.p = Progress(f"capture {name}", None, enabled=enabled)
        self.n_positions = n_positions
        self.frames_done = 0
        self.per_position: list[int] = []

    def update(self, position_number: int, frames_here: int, note: str = ""):
        total = None
        if self.per_position:
            est = float(np.mean(self.per_position))
            remaining = self.n_positions - position_number
            total = int(self.frames_done + max(est, frames_here) + est * max(remaining - 1, 0))
        self.p.update(self.frames_done + frames_here, total=total,
                      note=f"position {position_number + 1}/{self.n_positions} frame {frames_here} {note}")

    def position_done(self, frames: int):
        self.frames_done += frames
        self.per_position.append(frames)

    def close(self):
        self.p.close()


def _capture_position(session: RunSession, pos: PositionSpec, number: int, method: Method, journal: Journal,
                      sink: FieldSink, bar: _Bar, cfg: RunConfig, digest: str) -> PositionReport:
    t_start = time.perf_counter()
    prepared = session.prepare(pos)
    rig = prepared.rig
    pj: PositionJournal = journal.position(pos.index)
    reading = None if prepared.reading is None else prepared.reading.tolist()
    if pj.start is not None and not _reading_matches(pj.start.get("reading"), reading):
        log.warning("position %d: positioner reads %s, the journal started at %s (beyond %s); capturing it again",
                    pos.index, reading, pj.start.get("reading"), RESUME_TOLERANCE)
        pj.discard()
        pj = journal.position(pos.index)
    if pj.start is not None:
        settings = _settings_from_journal(method, pj.start["settings"])
        shapes = [list(s) for s in rig.camera_shapes]
        if pj.start.get("camera_shapes") != shapes or pj.start.get("projector_shape") != list(rig.projector_shape):
            raise JournalError(f"journal of position {pos.index} was made for cameras {pj.start.get('camera_shapes')} "
                               f"and projector {pj.start.get('projector_shape')}; the rig now has {shapes}, "
                               f"{list(rig.projector_shape)}")
    else:
        settings = resolve_settings(method, cfg.method.settings, rig)
        pj.write_start({"reading": reading, "method": method.name, "settings": dataclasses.asdict(settings),
                        "camera_shapes": [list(s) for s in rig.camera_shapes],
                        "projector_shape": list(rig.projector_shape), "channels": int(rig.channels),
                        "run_digest": digest})
    plan = method.plan(rig.projector_shape, rig.camera_shapes, channels=rig.channels, settings=settings)
    acquire_s = 0.0
    replayed = 0
    try:
        for entry in pj.replay():
            t0 = time.perf_counter()
            pattern = plan.next_pattern()
            plan.compute_s += time.perf_counter() - t0
            if pattern is None:
                raise JournalError(f"journal of position {pos.index} holds more frames than its plan asks for "
                                   f"(plan done after {entry.index}); the method changed since it was written")
            if pattern_digest(pattern) != entry.pattern_digest:
                raise JournalError(f"journal of position {pos.index}, frame {entry.index}: the plan asks for another "
                                   "pattern than the journaled one (the method or its code changed); delete "
                                   f"{str(pj.path)!r} to capture this position again")
            t0 = time.perf_counter()
            plan.observe(entry.frames)
            plan.compute_s += time.perf_counter() - t0
            acquire_s += entry.acquire_s
            replayed += 1
            bar.update(number, replayed, "(replayed)")
        if replayed:
            log.info("position %d: replayed %d journaled frames", pos.index, replayed)
        while True:
            t0 = time.perf_counter()
            pattern = plan.next_pattern()
            plan.compute_s += time.perf_counter() - t0
            if pattern is None:
                break
            t0 = time.perf_counter()
            frames = check_frames(rig.acquire(pattern), rig.camera_shapes, rig.channels)
            dt = time.perf_counter() - t0
            acquire_s += dt
            observed = pj.append_frames(pj.n_frames, pattern_digest(pattern), frames, dt)  # durable first
            t0 = time.perf_counter()
            plan.observe(observed)
            plan.compute_s += time.perf_counter() - t0
            bar.update(number, pj.n_frames)
        t0 = time.perf_counter()
        transports = plan.result()
        plan.compute_s += time.perf_counter() - t0
    finally:
        pj.close()
    meta = {
        "method": method.name, "settings": dataclasses.asdict(settings), "frames": plan.frames_observed,
        "acquire_s": acquire_s, "compute_s": plan.compute_s, "replayed_frames": replayed,
        "run": cfg.name, "run_digest": digest, "reading": reading,
    }
    rig_meta = session.rig_metadata()
    if rig_meta is not None:  # a devices rig: devices, control reports, latency, sync counters
        meta["rig"] = rig_meta
    try:
        session.confirm(pos, prepared)
    except PositionerMovedError:
        pj.discard()  # frames taken while the positioner moved are not trusted
        raise
    sink.write_position(pos.index, transports, calibration=prepared.calibration, capture=meta)
    pj.discard()  # only after the commit
    elapsed = time.perf_counter() - t_start
    log.info("position %d committed: %d frames (%d replayed), acquire %.2f s, compute %.2f s, %.2f s in all",
             pos.index, plan.frames_observed, replayed, acquire_s, plan.compute_s, elapsed)
    return PositionReport(pos.index, plan.frames_observed, replayed, acquire_s, plan.compute_s, elapsed, reading)


def run_capture(
    cfg: RunConfig,
    open_sink: Callable[[tuple[int, int], int, dict], FieldSink],
    *,
    resume: bool = False,
    progress: bool = True,
    session: RunSession | None = None,
) -> RunReport:
    """Capture every position of the run that is not yet in the field.

    open_sink : called as ``open_sink(projector_shape, channels, meta)``; returns the
        field to commit positions to (existing positions are skipped). ``meta`` holds
        ``run`` and ``run_digest``; the sink must refuse a field of another run.
    resume : require something to resume (a journal or committed positions)
    session : a prepared :class:`RunSession` (default: built from ``cfg``, and closed
        at the end: positioner and devices, also on errors and KeyboardInterrupt; a
        session passed in is closed by the caller)
    """
    t0 = time.perf_counter()
    digest = cfg.digest()
    method = get_method(cfg.method.name)
    own_session = session is None
    session = session or RunSession(cfg)
    report = RunReport(cfg.name, digest, len(session.positions))
    try:
        if resume and not cfg.output.journal.exists() and not cfg.output.field.exists():
            raise ConfigError(f"--resume: nothing to resume for run {cfg.name!r}: neither the field "
                              f"{str(cfg.output.field)!r} nor the journal {str(cfg.output.journal)!r} exists")
        session.check_targets()  # before anything is created or moved
        session.open_devices()  # a devices rig: opened once per run (closed by session.close)
        meta = {"run": cfg.name, "run_digest": digest, "rig": session.describe(), "method": cfg.method.name}
        sink = open_sink(session.projector_shape, session.channels, meta)
        journal = Journal.open(cfg.output.journal, digest, cfg.journal)
        committed = set(sink.positions())
        for p in journal.journaled_positions():
            if p in committed:  # killed between commit and journal cleanup
                log.info("position %d is committed; removing its stale journal", p)
                journal.position(p).discard()
        todo = [p for p in session.positions if p.index not in committed]
        report.skipped = sorted(committed & {p.index for p in session.positions})
        log.info("run %s (%s): %d positions, %d committed, %d to capture; journal %s",
                 cfg.name, digest, len(session.positions), len(report.skipped), len(todo), journal.directory)
        bar = _Bar(cfg.name, len(session.positions), progress)
        try:
            for pos in todo:
                number = [p.index for p in session.positions].index(pos.index)
                report.captured.append(_capture_position(session, pos, number, method, journal, sink, bar, cfg, digest))
                bar.position_done(report.captured[-1].frames)
        except BaseException as exc:
            log.error("run %s stopped at position %s: %s: %s; the journal %s is intact, re-run to resume",
                      cfg.name, pos.index, type(exc).__name__, exc, journal.directory)
            raise
        finally:
            bar.close()
            report.journal = journal.report()
        report.complete = set(sink.positions()) >= {p.index for p in session.positions}
        if report.complete:
            journal.remove_if_empty()
        log.info("run %s %s: journal peak %d bytes on disk (limit %d), %d bytes written",
                 cfg.name, "complete" if report.complete else "incomplete", report.journal["peak_bytes"],
                 report.journal["max_bytes"], report.journal["bytes_written"])
    finally:
        if own_session:
            session.close()
        report.elapsed_s = time.perf_counter() - t0
    return report
