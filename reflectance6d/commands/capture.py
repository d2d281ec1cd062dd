"""``reflectance6d capture RUN.yaml [--resume]``: a multi-position capture run.

Reads the run configuration (:mod:`capture.run_config`), captures every position
not yet committed to the field store, journaling each frame before the planner sees
it (:mod:`capture.journal`), shows a progress line (positions, frames, ETA) and logs
to ``output.log``. A plain re-run of the same file resumes an interrupted run;
``--resume`` does the same but fails when there is nothing to resume. Once every
position is committed, the ``relight`` entries are rendered (area lights). A file
with a ``runs:`` list runs each of them in order (see
:func:`capture.run_config.load_run_configs`). A run whose rig is ``kind: devices``
captures with the real projector and cameras of its rig config
(:mod:`rig.devices.config`), opened once per run and closed at its end, also on an
error or Ctrl-C.

Exit codes: 0 done; 2 a configuration, device, safety or journal error (the message
says why; the journal is intact and a re-run resumes); 130 interrupted.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

__all__ = ["register", "run_command", "open_field_sink", "relight_run"]

log = logging.getLogger("reflectance6d.capture")


def register(sub) -> None:
    p = sub.add_parser(
        "capture",
        help="run a multi-position capture from a run YAML file (resumable)",
        description="Capture every position of a run into a Zarr field store. Every frame is journaled "
        "before the planner observes it; a re-run (or --resume) continues an interrupted run and gives "
        "the same field. Robot/gantry faults stop the run safely and say why. The rig is simulated, "
        "transport files, or real devices named by a rig config (rig: {kind: devices, config: RIG.yaml}).",
    )
    p.add_argument("run", type=Path, help="the run configuration (YAML)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run (error if there is none)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--no-relight", action="store_true", help="skip the relight entries of the run")
    p.set_defaults(handler=run_command)


def _setup_logging(path: Path) -> logging.Handler:
    path.parent.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(path, encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    handler.setLevel(logging.INFO)
    for name in ("capture", "rig", "reflectance6d"):
        lg = logging.getLogger(name)
        lg.setLevel(logging.INFO)
        lg.addHandler(handler)
    return handler


def open_field_sink(cfg):
    """``open_sink`` for :func:`capture.run.run_capture`: the run's FieldStore, created or
    reopened; a field written by another run configuration is refused."""
    from reflectance6d.errors import ConfigError
    from reflectance6d.store import FieldStore

    def open_sink(projector_shape, channels, meta):
        store = FieldStore.open_or_create(
            cfg.output.field, projector_shape=tuple(projector_shape), channels=int(channels),
            value_dtype=cfg.output.value_dtype, compression=cfg.output.compression, meta=meta,
        )
        have = store.meta.get("run_digest")
        if have != meta["run_digest"]:
            raise ConfigError(
                f"field {str(cfg.output.field)!r} was written by another run configuration (digest {have}, this "
                f"run {meta['run_digest']}); choose another output.field or restore the original RUN.yaml"
            )
        return store

    return open_sink


def relight_run(cfg, *, progress: bool = True) -> list[Path]:
    """Render the run's ``relight`` entries from its field; returns the files written."""
    import numpy as np

    from reflectance6d.errors import ConfigError
    from reflectance6d.images import write_exr, write_png_preview
    from reflectance6d.relight import area_light
    from reflectance6d.store import FieldStore

    store = FieldStore.open(cfg.output.field)
    written = []
    for k, r in enumerate(cfg.relight):
        positions = list(r.positions) if r.positions is not None else store.positions()
        missing = sorted(set(positions) - set(store.positions()))
        if missing:
            raise ConfigError(f"run.relight[{k}] names positions {missing} that the field does not have "
                              f"(it has {store.positions()})")
        weights = r.weights or (1.0,) * len(positions)
        if len(weights) != len(positions):
            raise ConfigError(f"run.relight[{k}]: {len(weights)} weights for {len(positions)} positions")
        lights = {}
        for p, w in zip(positions, weights):
            views = store.views(p)
            chosen = views if r.views is None else list(r.views)
            bad = sorted(set(chosen) - set(views))
            if bad:
                raise ConfigError(f"run.relight[{k}] names views {bad}; position {p} has views {views}")
            for v in chosen:
                lights[(p, v)] = float(w)
        image = area_light(store, lights, upsample=r.upsample, progress=progress)
        out = Path(r.output)
        out.parent.mkdir(parents=True, exist_ok=True)
        if out.suffix.lower() == ".exr":
            written.append(write_exr(out, image))
        else:
            written.append(write_png_preview(out, image))
            written.append(write_exr(out.with_suffix(".exr"), image))
        log.info("relight[%d]: area light over positions %s (%d views) -> %s; image total %s",
                 k, positions, len(lights), out, np.asarray(image, np.float64).sum(axis=(0, 1)).tolist())
    return written


def _run_one(cfg, args, resume: bool) -> None:
    from capture.run import run_capture

    handler = _setup_logging(cfg.output.log)
    try:
        log.info("reflectance6d capture %s (run %s)%s", args.run, cfg.name, " --resume" if args.resume else "")
        try:
            report = run_capture(cfg, open_field_sink(cfg), resume=resume, progress=not args.quiet)
        except Exception as exc:
            log.error("capture stopped: %s: %s", type(exc).__name__, exc)
            raise
        j = report.journal
        print(f"run {cfg.name}: {len(report.captured)} position(s) captured, {len(report.skipped)} already in the field, "
              f"{report.positions_total} in all; {report.frames_acquired} frames acquired, "
              f"{report.frames_replayed} replayed from the journal, {report.elapsed_s:.1f} s")
        print(f"  field {cfg.output.field}; journal peak {j.get('peak_bytes', 0) / 1e6:.2f} MB on disk "
              f"(limit {j.get('max_bytes', 0) / 1e6:.0f} MB), {j.get('bytes_written', 0) / 1e6:.2f} MB written; "
              f"log {cfg.output.log}")
        if report.complete and cfg.relight and not args.no_relight:
            for p in relight_run(cfg, progress=not args.quiet):
                print(f"  wrote {p}")
    finally:
        for name in ("capture", "rig", "reflectance6d"):
            logging.getLogger(name).removeHandler(handler)
        handler.close()


def run_command(args: argparse.Namespace) -> int:
    from capture.run_config import load_run_configs
    from reflectance6d.errors import ConfigError

    configs = load_run_configs(args.run)
    if args.resume and len(configs) > 1:
        if not any(c.output.field.exists() or c.output.journal.exists() for c in configs):
            raise ConfigError(f"--resume: nothing to resume in {str(args.run)!r}: none of its {len(configs)} runs "
                              "has a field or a journal yet")
        resume = False  # the runs not started yet simply start
    else:
        resume = args.resume
    for cfg in configs:
        _run_one(cfg, args, resume)
    return 0
