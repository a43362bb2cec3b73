"""Where the records of an MCAP byte range start (used by :class:`terra_ros.core.bagio.BagStream`).

An MCAP record is ``opcode (1 byte) | length (uint64 LE) | body``; finding the records is a
walk from one to the next, one step per message (4 per sample at 1 kHz).  For long bags the
walk is compiled with numba (:func:`walk_records` with ``compiled=True``: importing numba
and loading the cached loop costs about a second, so short bags keep the Python loop); the
Python loop (:func:`walk_records_python`, or ``TERRA_ROS_MCAP_WALK=python``) gives the same
arrays.
"""
from __future__ import annotations

import os
import struct

import numpy as np

ENV = "TERRA_ROS_MCAP_WALK"
_HEAD = struct.Struct("<BQ")


def walk_records_python(a: np.ndarray, start: int, end: int):
    """(offsets, opcodes, body lengths) of the records in ``a[start:end]`` (uint8 array), and
    the position where the walk stopped (``end`` unless a record runs past it)."""
    buf = a.tobytes()
    offs, ops, lens = [], [], []
    pos = start
    unpack = _HEAD.unpack_from
    while pos + 9 <= end:
        op, ln = unpack(buf, pos)
        if ln > end - pos - 9:
            break
        offs.append(pos)
        ops.append(op)
        lens.append(ln)
        pos += 9 + ln
    return (np.array(offs, np.int64), np.array(ops, np.uint8), np.array(lens, np.int64), pos)


def _walk_loop(a, start, end):
    """The same walk as a loop numba compiles (byte by byte little-endian lengths)."""
    n_max = (end - start) // 9 + 1
    offs = np.empty(n_max, np.int64)
    ops = np.empty(n_max, np.uint8)
    lens = np.empty(n_max, np.int64)
    k = 0
    pos = start
    while pos + 9 <= end:
        ln = 0
        for j in range(8):
            ln |= np.int64(a[pos + 1 + j]) << np.int64(8 * j)
        if ln < 0 or ln > end - pos - 9:          # (a length past 2**63 wraps negative)
            break
        offs[k] = pos
        ops[k] = a[pos]
        lens[k] = ln
        k += 1
        pos += 9 + ln
    return offs[:k], ops[:k], lens[:k], pos


_compiled = None


def walk_records(a: np.ndarray, start: int, end: int, compiled: bool = False):
    """:func:`walk_records_python`, or with ``compiled`` the numba loop when numba imports."""
    global _compiled
    if compiled and os.environ.get(ENV, "auto").strip().lower() != "python":
        if _compiled is None:
            try:
                import numba
                _compiled = numba.njit(cache=True, nogil=True)(_walk_loop)
            except Exception:                        # no numba: the Python loop
                _compiled = False
        if _compiled:
            return _compiled(a, np.int64(start), np.int64(end))
    return walk_records_python(a, start, end)
