"""terra_ros.core.own_stamps: the one interpolation rule for topics on their own clocks and
rates (CONTRACT "Channels not measured"), whole arrays (read_bag) and message by message
(the estimator node's aligner).  The aligner must give the whole-array result whatever the
interleaving of the topics, the batching of its calls, a lower rate or a shifted clock; it
must not wait forever for a silent topic, and its memory must stay bounded."""
from __future__ import annotations

import numpy as np
import pytest

from terra_ros.core.own_stamps import OwnStampAligner, interp_at, resample_to_base

MS = 1_000_000


def _streams(rng, n=3000, base_ms=1.0, rates=(10, 20, 1), offsets_ns=(0, 2 * MS, 300_000),
             origin=0):
    """A 1 kHz base (3 channels) and three other topics: every ``rates[k]``-th base tick,
    their clock ahead by ``offsets_ns[k]``; values smooth plus noise."""
    t = origin + np.arange(n, dtype=np.int64) * int(base_ms * MS)
    base = (t, np.column_stack([np.sin(t * 1e-9 * w) + 0.01 * rng.standard_normal(n)
                                for w in (3.0, 5.0, 7.0)]))
    widths = (1, 2, 1)
    others = {}
    for k, (every, off, width) in enumerate(zip(rates, offsets_ns, widths), start=1):
        st = t[::every] + off
        others[k] = (st, np.column_stack([np.cos(st * 1e-9 * (k + c)) for c in range(width)]))
    return base, others


def _offline(base, others):
    keep, at, vals = resample_to_base(base[0], others)
    return at, [base[1][keep]] + [vals[k] for k in sorted(vals)]


def _messages(base, others):
    out = [(0, int(s), tuple(v)) for s, v in zip(*base)]
    for k, (st, v) in others.items():
        out += [(k, int(s), tuple(row)) for s, row in zip(st, v)]
    return out


def _run(al, msgs, rng=None, calls=0.02, quiet_at_end=True):
    """Feed ``msgs`` in the given order, asking for ready samples at random points."""
    got_t, got_v = [], []

    def take(quiet=frozenset()):
        r = al.ready(quiet)
        if r is not None:
            got_t.append(r[0])
            got_v.append(r[1])
    for m in msgs:
        al.add(*m)
        if rng is None or rng.random() < calls:
            take()
    take(frozenset(range(al.n)) if quiet_at_end else frozenset())
    if not got_t:
        return np.empty(0, np.int64), None
    return np.concatenate(got_t), [None if got_v[0][k] is None else
                                   np.concatenate([g[k] for g in got_v]) for k in range(al.n)]


def _interleaved_by_time(msgs, rng, jitter_ns=0):
    """Topics merged by (stamp + a per-message random delivery delay): DDS order."""
    delay = rng.integers(0, jitter_ns + 1, len(msgs)) if jitter_ns else np.zeros(len(msgs))
    order = np.argsort([m[1] + d for m, d in zip(msgs, delay)], kind="stable")
    return [msgs[i] for i in order]


def test_interp_at_is_linear_interpolation_independent_of_the_stamps_origin():
    rng = np.random.default_rng(1)
    st = np.cumsum(rng.integers(1, 5 * MS, 200)).astype(np.int64)
    v = rng.standard_normal((200, 2))
    at = np.sort(rng.integers(st[0], st[-1] + 1, 500)).astype(np.int64)
    at[:3] = st[:3]                                  # exactly on messages
    got = interp_at(at, st, v)
    for c in range(2):
        assert np.allclose(got[:, c], np.interp(at.astype(float), st.astype(float), v[:, c]),
                           rtol=0, atol=1e-12)
    assert np.array_equal(got[:3], v[:3])
    assert np.array_equal(interp_at(at[-1:], st, v), interp_at([st[-1]], st, v)) or at[-1] != st[-1]
    # a real clock's stamps (1.8e18 ns): the same bits, no float precision lost
    shift = np.int64(1_800_000_000_000_000_000)
    assert np.array_equal(interp_at(at + shift, st + shift, v), got)
    # a window around the stamps gives what the whole series gives
    lo, hi = np.searchsorted(st, at[100], "right") - 1, np.searchsorted(st, at[120]) + 1
    assert np.array_equal(interp_at(at[100:121], st[lo:hi], v[lo:hi]), got[100:121])
    with pytest.raises(ValueError, match="no extrapolation"):
        interp_at([st[-1] + 1], st, v)
    with pytest.raises(ValueError, match="no extrapolation"):
        interp_at([st[0] - 1], st, v)


def test_a_nan_neighbour_gives_nan_and_only_there():
    st = np.array([0, 10, 20, 30], np.int64)
    v = np.array([0.0, np.nan, 2.0, 3.0])
    got = interp_at(np.array([0, 5, 10, 15, 20, 25, 30]), st, v)
    assert got[0] == 0.0 and np.isnan(got[1:4]).all() and got[4] == 2.0 and got[5] == 2.5 \
        and got[6] == 3.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_any_interleaving_and_batching_gives_the_offline_samples(seed):
    """Topics at 1/10, 1/20 and the base rate, clocks 2 ms and 0.3 ms ahead, delivered in
    stamp order with up to 30 ms of per-message delivery jitter between topics (each topic
    stays in order), ready() asked at random points: bit for bit the whole-array result."""
    rng = np.random.default_rng(seed)
    base, others = _streams(rng)
    at, want = _offline(base, others)
    msgs = _messages(base, others)
    # a delivery jitter that keeps each topic in its own order (the DDS guarantee)
    delivered = _interleaved_by_time(msgs, rng, jitter_ns=30 * MS)
    per_topic = {k: [m for m in msgs if m[0] == k] for k in range(4)}
    slots = [m[0] for m in delivered]
    idx = {k: 0 for k in range(4)}
    ordered = []
    for k in slots:
        ordered.append(per_topic[k][idx[k]])
        idx[k] += 1
    al = OwnStampAligner(4)
    t, cols = _run(al, ordered, rng)
    assert np.array_equal(t, at)
    for k in range(4):
        assert np.array_equal(cols[k], want[k]), k
    # nothing late, duplicated or waited out; the base samples before a topic's first
    # message are dropped (offline: outside its span) and counted
    counts = al.counts()
    assert all(set(c) == {"before_span"} for c in counts.values()), counts
    assert sum(c["before_span"] for c in counts.values()) == int(np.sum(base[0] < at[0]))
    assert al.pending() == 0 or al.base.stamps[0] > at[-1]


def test_messages_out_of_stamp_order_within_reorder_are_sorted_in_beyond_it_counted():
    rng = np.random.default_rng(5)
    base, others = _streams(rng, n=2000)
    at, want = _offline(base, others)
    msgs = _interleaved_by_time(_messages(base, others), rng)
    # swap neighbours of every topic here and there: disorder of at most 2 base periods
    swapped = list(msgs)
    for i in range(10, len(swapped) - 10, 37):
        swapped[i], swapped[i + 5] = swapped[i + 5], swapped[i]
    al = OwnStampAligner(4, reorder_ns=25 * MS)
    t, cols = _run(al, swapped, rng)
    assert np.array_equal(t, at) and all(np.array_equal(c, w) for c, w in zip(cols, want))
    assert not any(c.get("late") for c in al.counts().values())
    # without the reorder margin the same stream is not the offline one, and says so
    al0 = OwnStampAligner(4, reorder_ns=0)
    t0, cols0 = _run(al0, swapped, rng, calls=1.0)
    counts = al0.counts()
    assert counts[0]["late"] > 0 and len(t0) <= len(at)
    assert sum(counts.get(k, {}).get("late", 0) for k in (1, 2, 3)) > 0, counts
    same = np.isin(at, t0)
    assert not np.array_equal(cols0[3], want[3][same])      # brackets used before they were


def test_a_gap_shorter_than_the_wait_is_interpolated_across_as_offline():
    rng = np.random.default_rng(7)
    base, others = _streams(rng, n=4000)
    st, v = others[3]
    gap = (st > 1500 * MS) & (st < 2100 * MS)              # 0.6 s without carriage messages
    others[3] = (st[~gap], v[~gap])
    at, want = _offline(base, others)
    al = OwnStampAligner(4, wait_ns=1000 * MS)
    t, cols = _run(al, _interleaved_by_time(_messages(base, others), rng), rng)
    assert np.array_equal(t, at) and all(np.array_equal(c, w) for c, w in zip(cols, want))


def test_a_silent_topic_does_not_stall_and_memory_stays_bounded():
    """The joint states stop at 1 s while the base runs to 8 s: the samples after 1 s wait
    (the topic not yet quiet), then, the topic quiet, are dropped and counted against it once
    the base is ``wait_ns`` past them; the pending list and every buffer stay bounded; when
    the topic comes back, samples flow again."""
    rng = np.random.default_rng(9)
    base, others = _streams(rng, n=8000)
    st, v = others[2]
    stop = st < 1000 * MS
    back = st >= 6000 * MS
    others[2] = (st[stop | back], v[stop | back])
    msgs = _interleaved_by_time(_messages(base, others), rng)
    al = OwnStampAligner(4, wait_ns=500 * MS, max_pending=3000, max_buffer=3000)
    out, outv, peak_pending, peak_buffer = [], [], 0, 0
    for i, m in enumerate(msgs):
        al.add(*m)
        if i % 50 == 0:
            # the caller's wall-clock view: joint states are quiet between 1 s and 6 s
            quiet = frozenset([2]) if 1100 * MS < m[1] < 6000 * MS else frozenset()
            r = al.ready(quiet)
            if r is not None:
                out.append(r[0])
                outv.append(r[1])
            peak_pending = max(peak_pending, al.pending())
            peak_buffer = max(peak_buffer, max(len(tp.stamps) for tp in al.topics.values()))
    t = np.concatenate(out)
    cols = [np.concatenate([o[k] for o in outv]) for k in range(4)]
    assert t[0] < 1000 * MS and t[-1] > 6500 * MS            # flowed before and after
    # what waited more than wait_ns with the topic quiet is gone, counted against it; the
    # last half second before it came back was still waiting and is interpolated across
    # the gap, as offline
    assert not np.any((t > 1000 * MS) & (t < 5400 * MS))
    waited = al.counts()[2]["waited_out"]
    assert 4000 <= waited <= 5000, al.counts()
    assert peak_pending <= 700, peak_pending                 # ~wait_ns of base samples
    assert peak_buffer <= 3000
    at, want = _offline(base, others)
    sel = np.isin(at, t)
    assert sel.sum() == len(t)
    assert all(np.array_equal(c, w[sel]) for c, w in zip(cols, want))


def test_a_topic_not_quiet_but_behind_is_waited_for_up_to_max_pending():
    """A topic whose clock is 3 s behind (its messages reach the stamps 3 s late) but that
    keeps delivering: never dropped for waiting (it is not quiet); the pending list is cut
    at max_pending (the oldest go, counted as overflow)."""
    rng = np.random.default_rng(11)
    base, others = _streams(rng, n=6000, offsets_ns=(0, 0, -3000 * MS), origin=4000 * MS)
    al = OwnStampAligner(4, wait_ns=500 * MS, max_pending=1000)
    t, _ = _run(al, _interleaved_by_time(_messages(base, others), rng), rng, quiet_at_end=False)
    assert al.overflow > 0 and al.pending() <= 1000
    assert not any(c.get("waited_out") for c in al.counts().values())


def test_an_absent_topic_and_a_restart():
    """Sinkage not measured (topic 1 not present): samples from the other three; then the
    whole stream played again from its start (stamps jump back): the aligner starts afresh
    and gives the second run's samples too."""
    rng = np.random.default_rng(13)
    base, others = _streams(rng, n=1500)
    del others[1]
    at, want = _offline(base, others)
    msgs = _interleaved_by_time(_messages(base, others), rng)
    al = OwnStampAligner(4, present=(2, 3))
    t, cols = _run(al, msgs + msgs, rng, calls=0.2)
    assert cols[1] is None
    assert al.restarts >= 1
    cut = int(np.argmax(np.diff(t) < 0)) + 1
    first, second = t[:cut], t[cut:]
    # each run: the offline samples, at most the few between two ready() calls lost at
    # the jump (the node asks every poll)
    assert np.array_equal(first, at[:len(first)]) and len(first) >= len(at) - 40
    assert np.array_equal(second, at[-len(second):]) and len(second) >= len(at) - 40
    assert np.array_equal(cols[2][:cut], want[1][:cut])     # want: base, topics 2, 3
