"""Where the records of an MCAP byte range start (used by :class:`terra_ros.core.bagio.BagStream`).

An MCAP record is ``opcode (1 byte) | length (uint64 LE) | body``; finding the records is a
walk from one to the next, one step per message (4 per sample at 1 kHz).  Three ways, the
same arrays (:func:`walk_records_python` is the reference):

* **repeating stretches in NumPy** (:func:`walk_records`, always tried first): a source that
  logs one message set per sample writes records whose lengths repeat (the four contract
  topics: a period of 4; a configuration message every so many samples: a longer cycle).
  A few records are walked in Python; once their lengths repeat, the next records are
  predicted in one array operation and *checked*: the length read at every predicted offset
  must be the predicted one, so each predicted record starts where the one before ends,
  exactly where the walk would find it.  A record that breaks the repetition is walked on
  its own and the repetition tried again; when such records come at a fixed interval, the
  whole cycle between them is the pattern;
* the Python loop, for what does not repeat;
* for long bags (``compiled=True``) a stretch that does not repeat is walked by a loop
  numba compiles (importing numba and loading the cached loop costs about a second, so it
  is loaded only when such a stretch is met).  ``TERRA_ROS_MCAP_WALK=python``: the Python
  loop alone.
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
    offs, ops, lens, pos, _ = _walk_python(a.tobytes(), start, end, None)
    return (np.array(offs, np.int64), np.array(ops, np.uint8), np.array(lens, np.int64), pos)


def _walk_python(buf: bytes, start: int, end: int, limit: int | None):
    """The Python walk of at most ``limit`` records (None: all): (offsets, opcodes, lengths,
    stop, finished) as lists; ``finished`` when it stopped at the range's end or at a record
    running past it, not at the limit."""
    offs, ops, lens = [], [], []
    pos = start
    unpack = _HEAD.unpack_from
    while pos + 9 <= end:
        if limit is not None and len(offs) >= limit:
            return offs, ops, lens, pos, False
        op, ln = unpack(buf, pos)
        if ln > end - pos - 9:
            break
        offs.append(pos)
        ops.append(op)
        lens.append(ln)
        pos += 9 + ln
    return offs, ops, lens, pos, True


#: records walked in Python before a repetition is looked for; the longest short period
PROBE = 32
MAX_PERIOD = 8
#: records predicted at once: the first batch of a stretch (each batch that checks out
#: predicts four times as many next, up to the last)
FIRST_BATCH = 256
MAX_BATCH = 1 << 16
#: the longest cycle between two records that break a repetition, taken as a pattern
MAX_CYCLE = 1 << 14


def _period(lens) -> int | None:
    """The shortest period P <= MAX_PERIOD with which the last 3 P lengths repeat."""
    for p in range(1, MAX_PERIOD + 1):
        if 3 * p > len(lens):
            return None
        tail = lens[-3 * p:]
        if tail[:p] == tail[p:2 * p] == tail[2 * p:]:
            return p
    return None


class _Lengths:
    """Little-endian uint64 at any byte offset of a byte array, gathered in one operation:
    an (8, N) uint64 view whose element [r, q] is the number at byte 8 q + r."""

    def __init__(self, a: np.ndarray):
        self.n = max((len(a) - 15) // 8 + 1, 0)
        self.last = 8 * self.n - 8           # offsets up to here have all 8 bytes inside
        self.m = (np.ndarray((8, self.n), "<u8", buffer=a, strides=(1, 8)) if self.n
                  else None)

    def at(self, offs: np.ndarray) -> np.ndarray:
        return self.m[offs & 7, offs >> 3]


def _predicted(a, lengths: _Lengths, pos: int, end: int, pattern: np.ndarray, parts: list):
    """Records from ``pos`` on with the lengths ``pattern`` repeated, each checked against
    the length in ``a``; the checked ones are appended to ``parts``.  Returns (where the
    next record starts, how many were taken, the pattern's phase there): at the first record
    that differs, or (phase None) at the first period that does not fit before ``end``."""
    p = len(pattern)
    step = pattern + 9
    rel = np.concatenate([[0], np.cumsum(step)[:-1]])
    group = int(step.sum())
    want = pattern.astype(np.uint64)
    batch = FIRST_BATCH
    taken = 0
    while True:
        fit = (min(end, lengths.last + 9) - pos) // group       # whole periods inside
        groups = min(max(batch // p, 1), fit)
        if groups <= 0:
            return pos, taken, None
        offs = (pos + group * np.arange(groups, dtype=np.int64)[:, None] + rel).ravel()
        bad = np.flatnonzero(lengths.at(offs + 1) != np.tile(want, groups))
        k = int(bad[0]) if len(bad) else len(offs)
        if k:
            parts.append((offs[:k], a[offs[:k]], np.tile(pattern, groups)[:k]))
            taken += k
        if k < len(offs):
            return int(offs[k]), taken, k % p
        pos += group * groups
        batch = min(batch * 4, MAX_BATCH)


def _walk_mixed(a: np.ndarray, start: int, end: int, compiled: bool):
    """Repeating stretches in NumPy, the rest in Python (or numba): see the module docstring."""
    buf = a if a.flags.c_contiguous else a.tobytes()     # struct reads the array's buffer
    lengths = _Lengths(a)
    parts: list = []
    count = 0                                   # records found so far
    pos = start

    def python(limit):
        nonlocal pos, count
        offs, ops, lens, pos, finished = _walk_python(buf, pos, end, limit)
        if offs:
            parts.append((np.array(offs, np.int64), np.array(ops, np.uint8),
                          np.array(lens, np.int64)))
            count += len(offs)
        return lens, finished

    def last_lengths(n):
        out, k = [], len(parts) - 1
        while n > 0 and k >= 0:
            out.append(parts[k][2][-n:])
            n -= len(out[-1])
            k -= 1
        return np.concatenate(out[::-1]).astype(np.int64)

    while True:
        lens, finished = python(PROBE)
        if finished:
            break
        p = _period(lens)
        if p is None:
            jit = _compiled_loop() if compiled else None
            if jit:
                o, op, ln, pos = jit(a, np.int64(pos), np.int64(end))
                parts.append((o, op, ln))
                break
            continue
        pattern = np.array(lens[-p:], np.int64)
        odd = None                              # (record index, length) of the last odd one
        while True:
            pos, taken, phase = _predicted(a, lengths, pos, end, pattern, parts)
            count += taken
            if phase is None or not taken:
                break
            # the record that differs, alone; then the same repetition at the same phase,
            # or, when such records come at a fixed interval, the cycle between them
            here = count
            one, finished = python(1)
            if finished:
                break
            pattern = np.roll(pattern, -phase)
            if odd is not None and odd[1] == one[0] and 0 < here - odd[0] <= MAX_CYCLE:
                pattern = last_lengths(here - odd[0])
            odd = (here, one[0])
        if finished:
            break
    if not parts:
        return (np.zeros(0, np.int64), np.zeros(0, np.uint8), np.zeros(0, np.int64), int(pos))
    return (np.concatenate([x[0] for x in parts]).astype(np.int64, copy=False),
            np.concatenate([x[1] for x in parts]).astype(np.uint8, copy=False),
            np.concatenate([x[2] for x in parts]).astype(np.int64, copy=False), int(pos))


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


def _compiled_loop():
    """The numba-compiled :func:`_walk_loop`, or False without numba."""
    global _compiled
    if _compiled is None:
        try:
            import numba
            _compiled = numba.njit(cache=True, nogil=True)(_walk_loop)
        except Exception:                        # no numba: the Python loop
            _compiled = False
    return _compiled


def walk_records(a: np.ndarray, start: int, end: int, compiled: bool = False):
    """The records of ``a[start:end]`` as :func:`walk_records_python` finds them: repeating
    stretches predicted and checked with NumPy, the rest walked in Python, or with
    ``compiled`` by the numba loop (when numba imports)."""
    if os.environ.get(ENV, "auto").strip().lower() == "python":
        return walk_records_python(a, start, end)
    return _walk_mixed(np.asarray(a, np.uint8), start, end, compiled)
