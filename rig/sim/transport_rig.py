"""A rig built from a given transport matrix (rendered or measured elsewhere)."""

from __future__ import annotations

import os
from typing import Sequence

from reflectance6d.transport import Transport
from reflectance6d.transport_file import load_transport_npz

from .operators import SparseOperator
from .sensor import SensorModel
from .simulated_rig import SimulatedRig

__all__ = ["rig_from_transports", "rig_from_transport_files"]


def rig_from_transports(transports: Sequence[Transport], **rig_options) -> SimulatedRig:
    """One camera per transport; all must share the projector shape and channels.

    rig_options go to :class:`SimulatedRig` (sensor, exposures_s, projector_black, seed).
    """
    from reflectance6d.errors import ConfigError

    if not transports:
        raise ConfigError("rig_from_transports needs at least one transport")
    proj = transports[0].projector_shape
    chans = transports[0].channels
    for k, t in enumerate(transports):
        if t.projector_shape != proj or t.channels != chans:
            raise ConfigError(f"transport {k} has projector {t.projector_shape}×{t.channels}, transport 0 has {proj}×{chans}")
    ops = [SparseOperator(t.to_full(dtype=t.levels[0].matrix.data.dtype)) for t in transports]
    rig_options.setdefault("name", "transport-file")
    return SimulatedRig(ops, [t.camera_shape for t in transports], proj, chans, **rig_options)


def rig_from_transport_files(
    paths: Sequence[str | os.PathLike], *, sensor: SensorModel | None = None, **rig_options
) -> SimulatedRig:
    """Load one transport ``.npz`` per camera (see :mod:`reflectance6d.transport_file`)."""
    return rig_from_transports([load_transport_npz(p) for p in paths], sensor=sensor, **rig_options)
