"""Byte offsets of fields in this libmujoco's structs, for compiled code that reads MuJoCo's data by
address (:mod:`prb_swim.engine.native`): found once, by writing distinct values through the bindings
and reading them back from the struct's memory, so they follow the library actually loaded."""
from __future__ import annotations

import ctypes

import mujoco
import numpy as np

__all__ = ["time_offset", "flags_offset"]

_TIME_OFFSET = None


def time_offset() -> int:
    """Byte offset of ``mjData.time`` in this libmujoco's mjData (found once, by writing two
    distinct times and reading them back from the struct; the header's fields before ``time``
    are fixed-size, so it is the same for every mjData)."""
    global _TIME_OFFSET
    if _TIME_OFFSET is not None:
        return _TIME_OFFSET
    m = mujoco.MjModel.from_xml_string("<mujoco/>")
    d = mujoco.MjData(m)
    base = d._address
    chunk = 256                                        # doubles: a chunk stays inside the struct
    probes = (1.2345678901234567e-7, -7.654321098765432e5)
    for start in range(0, 1 << 20, chunk):
        d.time = probes[0]
        view = np.frombuffer((ctypes.c_double * chunk).from_address(base + 8 * start), np.float64)
        hits = np.flatnonzero(view == probes[0])
        for h in hits:
            d.time = probes[1]
            if view[h] == probes[1]:
                _TIME_OFFSET = int(8 * (start + h))
                return _TIME_OFFSET
            d.time = probes[0]
    raise RuntimeError("mjData.time not found in the struct")  # pragma: no cover


_FLAGS_OFFSET = None


def flags_offset() -> int:
    """Byte offset of ``mjModel.opt.disableflags`` in this libmujoco's mjModel (found once, as
    :func:`time_offset`, by writing two distinct values and reading them back)."""
    global _FLAGS_OFFSET
    if _FLAGS_OFFSET is not None:
        return _FLAGS_OFFSET
    m = mujoco.MjModel.from_xml_string("<mujoco/>")
    base = m._address
    chunk = 256                                        # int32: a chunk stays inside the struct
    probes = (0x2A5C3E71, 0x13A7F0C5)
    for start in range(0, 1 << 16, chunk):
        m.opt.disableflags = probes[0]
        view = np.frombuffer((ctypes.c_int32 * chunk).from_address(base + 4 * start), np.int32)
        for h in np.flatnonzero(view == probes[0]):
            m.opt.disableflags = probes[1]
            if view[h] == probes[1]:
                _FLAGS_OFFSET = int(4 * (start + h))
                return _FLAGS_OFFSET
            m.opt.disableflags = probes[0]
    raise RuntimeError("mjModel.opt.disableflags not found in the struct")  # pragma: no cover
