"""Motion capture behind one seam: ``open_mocap(kind, **kw) -> MocapSource``.

Backends: ``natnet`` (OptiTrack Motive, drivers.mocap.natnet), ``mock``
(deterministic poses from a function, drivers.mocap.mock) and ``hil`` (the
lockstep HIL's virtual mocap, drivers.mocap.hil). Poses are in the
mission's tank frame; see drivers.mocap.pose for the axis convention.
"""

import importlib

from drivers.errors import FlotillaError

from .base import Frame, MocapSource, Pose

BACKENDS = {"natnet": ("drivers.mocap.natnet", "NatNetSource"),
            "mock": ("drivers.mocap.mock", "MockSource"),
            "hil": ("drivers.mocap.hil", "HilSource")}


class MocapBackendError(FlotillaError):
    exit_status = 2


def open_mocap(kind, **kw):
    """A MocapSource of backend ``kind`` (not yet connected)."""
    if kind not in BACKENDS:
        raise MocapBackendError(f"unknown mocap backend {kind!r}; known: {', '.join(sorted(BACKENDS))}")
    module, cls = BACKENDS[kind]
    return getattr(importlib.import_module(module), cls)(**kw)


__all__ = ["BACKENDS", "Frame", "MocapBackendError", "MocapSource", "Pose", "open_mocap"]
