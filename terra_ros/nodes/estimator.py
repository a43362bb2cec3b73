"""`estimator`: the online estimator (:mod:`terra_ros.core.estimator`) as a ROS 2 node.

Names are relative (``wheel/wrench`` in, ``terra/estimate/...`` out): at the root namespace
they are the contract's, under ``-r __ns:=/fl`` the wheel's own; ``/diagnostics`` stays global
and the status name carries the namespace (``terra_ros/fl/estimator``).

Subscribes to the contract measurement topics and ``testbed/config`` (transient local),
pairs the four messages of a sample by identical header stamp (bounded buffer; unpaired
messages are dropped and reported) or, for topics on their own clocks and rates, interpolates
the other topics at each wrench stamp as ``read_bag`` does
(:class:`~terra_ros.core.own_stamps.OwnStampAligner`, :meth:`EstimatorNode._start_own_stamps`),
feeds :meth:`OnlineEstimator.update` and publishes at
``publish_rate_Hz`` (on the wall clock from the input thread; with ``use_sim_time`` on a
node-clock timer, so a replay's /clock paces it):

* ``/terra/estimate/<name>`` geometry_msgs/Vector3Stamped, x = value, y = 1-sigma std
  (names and units: ``ESTIMATE_UNITS``; the unit is in the name),
* ``/terra/predicted/wrench`` + ``/terra/predicted/sinkage`` and ``/terra/residual/wrench``
  + ``/terra/residual/sinkage`` (measured - predicted) at the estimate's stamp,
* ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, steady clock): OK / WARN / ERROR with
  the reason (no data, a silent topic, rejected samples, unpaired messages, resets,
  filter health, a declared sample rate the stamps contradict) and the counters and
  estimates as key/values.

``~/reset`` (std_srvs/Trigger) restarts the filter from the declared prior; a backwards
time jump (a bag restarting) resets it too (the core decides, ``reset_jump_s``).
The stamps of estimates are the estimator's time (the centre of its last averaging block).
The first samples' stamps are checked against the declared ``run.sample_rate_Hz`` before the
filter takes any (:meth:`EstimatorNode._check_rate`, the core's rule as offline).
"""
from __future__ import annotations

import math
import sys
import threading
import time
from collections import deque

from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, TwistStamped, Vector3Stamped, WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

import yaml

from ..core.bagio import declared_rate_checked
from ..core.own_stamps import OwnStampAligner
from ..core.config import config_from_contract_yaml
from ..core.samples import declared_channels
from ..core.estimator import ESTIMATE_UNITS, EstimatorParams, OnlineEstimator, Sample
from . import (declare_with_ranges, describe, msgs, never_called, node_main, polled_group,
               resolve_config, usage)
from .cdr_fields import (CdrError, JointReader, header_stamp_ns, joint_block,
                         stamped_doubles, stamped_doubles_block)
from .input_health import InputHealth, publishers_from_graph

# name: (default, description[, (lo, hi) shown by `ros2 param describe`])
PARAMS = {
    "estimator_params": ("estimator.yaml", "EstimatorParams YAML: a path or a name in "
                         "share/terra_ros/config ('' = built-in defaults)"),
    "publish_rate_Hz": (20.0, "rate of terra/estimate/*, predicted and residual [Hz]",
                        (1e-3, 1000.0)),
    "diagnostics_period_s": (0.5, "period of /diagnostics (steady clock) [s]", (1e-3, 3600.0)),
    "topic_timeout_s": (2.0, "a measurement topic silent this long is reported [s]",
                        (1e-3, 3600.0)),
    "event_hold_s": (5.0, "how long a reset / unpaired messages stay reported [s]",
                     (1e-3, 3600.0)),
    "max_pending": (3000, "incomplete sample stamps kept while pairing", (1, 10**7)),
    "pair_window_s": (2.0, "an incomplete stamp this far behind a complete one is dropped [s]",
                      (1e-3, 3600.0)),
    "early_buffer": (20000, "samples kept while testbed/config has not arrived yet", (1, 10**7)),
    "drain_budget": (2000, "queued measurement messages taken per poll (the rest: next poll)",
                     (1, 10**6)),
    "poll_period_s": (0.05, "period of taking the queued measurement messages (steady "
                      "clock); the executor never wakes per message [s]", (1e-4, 1.0)),
    "qos_depth": (2000, "history depth of the measurement subscriptions", (1, 100000)),
    "sinkage_absent_s": (2.0, "no wheel/sinkage while the wrench flows this long: sinkage is "
                         "not measured (CONTRACT), estimated as a state [s]", (1e-3, 3600.0)),
    "own_stamps_after": (500, "wrench messages without one exact stamp match on every topic "
                         "after which each message is used at its own stamp (the other topics "
                         "interpolated at the wrench stamps, as offline)", (1, 10**9)),
    "own_stamps_wait_s": (2.0, "own stamps: a wrench sample that a topic has no message at or "
                          "after yet is dropped (the topic named) once the wrench stamps are "
                          "this far past it and the topic has been silent this long [s]",
                          (1e-3, 3600.0)),
    "own_stamps_reorder_s": (0.0, "own stamps: messages may arrive this far out of stamp order "
                             "on their topic and are still sorted in (samples wait this much "
                             "longer) [s]", (0.0, 60.0)),
    "diagnostics_name": ("", "DiagnosticStatus.name ('' = terra_ros + the node's full name: "
                         "terra_ros/estimator, terra_ros/fl/estimator)"),
}
MSG_TYPES = (WrenchStamped, PointStamped, JointState, TwistStamped)
_RANK = {"OK": 0, "WARN": 1, "ERROR": 2}
_NO_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)
_ABSENT = object()                       # placeholder of a topic the source does not publish
_MAX_CARRY = 50                          # messages a topic may run ahead in the lockstep path
#: samples whose stamps are checked against the declared run.sample_rate_Hz before the
#: estimator takes any (fewer when the data pause for _RATE_PROBE_WAIT_S)
_RATE_PROBE_SAMPLES = 64
_RATE_PROBE_WAIT_S = 1.0
#: doubles after the header of WrenchStamped, PointStamped, TwistStamped (slots 0, 1, 3)
_DOUBLES = {0: (6, "geometry_msgs/WrenchStamped"), 1: (3, "geometry_msgs/PointStamped"),
            3: (6, "geometry_msgs/TwistStamped")}



_JOINT = JointReader(msgs.WHEEL_JOINT)


def decode_measurement(slot: int, raw: bytes, joint: JointReader = _JOINT):
    """(stamp [ns], values) of one serialized measurement message (CONTRACT field mapping):
    wrench (DP, Fz, T), sinkage (z,), joint states (angle, speed) of the joint 'wheel',
    carriage (v,).  A joint-state message without that joint gives a MessageError as its
    values (the sample is rejected with it); an unreadable message raises CdrError."""
    if slot == 2:
        try:
            t, angle, speed = joint(raw)
        except CdrError as exc:
            return header_stamp_ns(raw), msgs.MessageError(f"{msgs.JOINT_TOPIC}: {exc}")
        return t, (angle, speed)
    n, what = _DOUBLES[slot]
    t, d = stamped_doubles(raw, n, what)
    if slot == 0:
        return t, (d[0], d[2], d[4])          # force.x, force.z, torque.y
    return t, (d[2],) if slot == 1 else (d[0],)      # point.z / twist.linear.x


#: the fields decode_measurement keeps, as columns of the doubles after the header
_COLUMNS = {0: [0, 2, 4], 1: [2], 3: [0]}


def decode_block(slot: int, raws: list, joint: JointReader = _JOINT):
    """(stamps [ns] int64 array, values as rows) of many messages of one topic: what
    :func:`decode_measurement` gives for each, read at once when the messages share one
    layout (:mod:`.cdr_fields`), else one by one.  None when any of them is unreadable or
    (joint states) lacks the wheel joint: the caller then takes them message by message."""
    import numpy as np
    if slot == 2:
        got = joint_block(joint, raws)
        if got is not None:
            return got[0], np.column_stack(got[1:])
    else:
        got = stamped_doubles_block(raws, _DOUBLES[slot][0])
        if got is not None:
            return got[0], got[1][:, _COLUMNS[slot]]
    try:
        dec = [decode_measurement(slot, raw, joint) for raw in raws]
    except CdrError:
        return None
    if any(isinstance(v, msgs.MessageError) for _, v in dec):
        return None
    return (np.array([t for t, _ in dec], np.int64),
            np.array([v for _, v in dec], float).reshape(len(dec), -1))


class EstimatorNode(Node):
    def __init__(self):
        super().__init__("estimator")
        for name, (default, descr, *_) in PARAMS.items():
            self.declare_parameter(name, default, describe(descr, default))
        p = {name: self.get_parameter(name).value for name in PARAMS}
        path = str(p["estimator_params"] or "")
        self.params = EstimatorParams.from_yaml(resolve_config(path)) if path else EstimatorParams()
        self.params_path = path
        self.topic_timeout = float(p["topic_timeout_s"])
        self.event_hold = float(p["event_hold_s"])
        self.diag_name = str(p["diagnostics_name"]) or "terra_ros" + self.get_fully_qualified_name()
        self.config_topic = msgs.resolve(msgs.CONFIG_TOPIC, self.get_namespace())
        rate = float(p["publish_rate_Hz"])
        self.publish_period_data = 1.0 / rate if rate > 0 else math.inf
        self._last_pub_wall = -math.inf
        if not (rate > 0 and math.isfinite(rate)):
            raise ValueError(f"publish_rate_Hz must be > 0 (got {rate!r})")
        for key in ("diagnostics_period_s", "topic_timeout_s", "event_hold_s", "pair_window_s"):
            v = float(p[key])
            if not (v > 0 and math.isfinite(v)):
                raise ValueError(f"{key} must be > 0 (got {v!r})")
        if int(p["max_pending"]) < 1:
            raise ValueError(f"max_pending must be >= 1 (got {p['max_pending']!r})")

        self.est: OnlineEstimator | None = None
        self.config_error: str | None = None
        self._channels = None                      # the declared channels (None: not said)
        # the declared rate against the first samples' stamps (bagio.declared_rate_checked):
        # the samples wait in _rate_probe (None once checked) before the estimator takes any
        self._rate_probe: list | None = []
        self._rate_probe_since: float | None = None
        self._rate_stamps = None                   # the stamps the check used
        self.rate_note: str | None = None          # the declared rate the stamps contradict
        self.pairer = msgs.StampPairer(max_pending=int(p["max_pending"]),
                                       stale_ns=int(float(p["pair_window_s"]) * 1e9))
        self.origin_ns: int | None = None          # stamp of t_s = 0 for the core
        self.phase_origin_ns: int | None = None    # first sample since the last (re)start
        self._seen_resets = 0
        self.n_received = [0, 0, 0, 0]
        self.last_rx = [None, None, None, None]   # monotonic time of the last message per topic
        self.n_accepted = 0
        self.n_rejected = 0
        self.n_before_config = 0           # samples lost because no config came in time
        self.early: deque = deque(maxlen=max(1, int(p["early_buffer"])))
        self.rejected_reasons: dict[str, int] = {}
        self.last_reject: tuple[float, str] | None = None
        self.n_resets = 0
        self.last_reset: tuple[float, str] | None = None
        self.last_drop: tuple[float, int] | None = None
        self._dropped_seen = 0
        self.last_pub_t: float | None = None
        self.n_published = 0
        # CONTRACT "Channels not measured": an absent sinkage topic, topics on own stamps
        self.sinkage_absent = False
        self.own_stamps = False
        self.sinkage_absent_s = float(p["sinkage_absent_s"])
        self.own_stamps_after = int(p["own_stamps_after"])
        self._first_wrench_wall: float | None = None
        self.aligner: OwnStampAligner | None = None       # own-stamps mode (core.own_stamps)
        self.own_wait_s = float(p["own_stamps_wait_s"])
        self.own_reorder_s = float(p["own_stamps_reorder_s"])
        self._own_seen: tuple = ((0,), -math.inf)     # (drop counts, when they last moved)
        self._wrench_at_mode = 0

        depth = int(p["qos_depth"])
        self.drain_budget = int(p["drain_budget"])
        # raw (serialized) messages, taken by a timer: rclpy's per-message wake-up and
        # message construction at 4 x 1 kHz cost more than the estimator itself
        self._polled = polled_group()
        self.subs = [self.create_subscription(typ, topic, never_called, depth, raw=True,
                                              callback_group=self._polled)
                     for typ, topic in zip(MSG_TYPES, msgs.MEASUREMENT_TOPICS)]
        self.n_malformed = 0
        self._carry: list[list[bytes]] = [[], [], [], []]   # taken, not yet used (lockstep)
        self.create_subscription(String, msgs.CONFIG_TOPIC, self._locked(self._on_config),
                                 msgs.LATCHED)

        def publisher(typ, topic):
            # outputs need no QoS-event handlers: fewer entities in every executor wait
            return self.create_publisher(typ, topic, 10, event_callbacks=_NO_EVENTS)
        self.pub_est = {name: publisher(Vector3Stamped, msgs.estimate_topic(name))
                        for name in ESTIMATE_UNITS}
        self.pub_pred_w = publisher(WrenchStamped, msgs.PREDICTED_WRENCH_TOPIC)
        self.pub_pred_z = publisher(PointStamped, msgs.PREDICTED_SINKAGE_TOPIC)
        self.pub_res_w = publisher(WrenchStamped, msgs.RESIDUAL_WRENCH_TOPIC)
        self.pub_res_z = publisher(PointStamped, msgs.RESIDUAL_SINKAGE_TOPIC)
        self.pub_diag = publisher(DiagnosticArray, msgs.DIAGNOSTICS_TOPIC)
        self.topic_names = [sub.topic_name for sub in self.subs]     # resolved: /fl/wheel/wrench
        # one source, one clock: several publishers or two clocks are named, not reset on
        self._jump_ns = int(float(getattr(self.params, "reset_jump_s", 1.0)) * 1e9)
        self.input_health = InputHealth(jump_ns=self._jump_ns, hold_s=self.event_hold)
        # the input is taken by a thread of its own (see _poll_loop); every callback the
        # executor runs holds the same lock, so the node's state has one writer at a time
        self._lock = threading.RLock()
        self.create_service(Trigger, "~/reset", self._locked(self._on_reset))
        self.t_start = time.monotonic()
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        if self.sim_time:           # the node clock is /clock: the executor's timer follows it
            self.create_timer(1.0 / rate, self._locked(self._publish_estimate))
        self.create_timer(float(p["diagnostics_period_s"]), self._locked(self._publish_diagnostics),
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        poll = float(p["poll_period_s"])
        if not (poll > 0 and math.isfinite(poll)):
            raise ValueError(f"poll_period_s must be > 0 (got {poll!r})")
        self.poll_period = poll
        self.n_poll_failures = 0
        self.n_polls_by_message = 0        # polls the lockstep path could not take
        self._next_pub_wall = time.monotonic()
        self._stop = threading.Event()
        self._poller = threading.Thread(target=self._poll_loop, name="terra_poll", daemon=True)
        declare_with_ranges(self, PARAMS)
        self._poller.start()
        self.get_logger().info(f"estimator up: params {path or '(defaults)'}, publishing at {rate:g} Hz")

    def _locked(self, callback):
        """``callback`` run while holding the node's lock (the poll thread holds it too)."""
        def run(*args):
            with self._lock:
                return callback(*args)
        return run

    def _poll_loop(self) -> None:
        """The input thread: every ``poll_period_s`` (steady clock) take what is queued
        (:meth:`_drain`) and, on the wall clock (``use_sim_time`` off), publish the estimate
        at ``publish_rate_Hz``.  A thread sleeping between polls costs next to nothing, where
        each executor wake-up (its wait set rebuilt in Python) costs about as much as taking
        a poll's 200 messages.  A failing poll is counted and logged; the thread goes on."""
        period = self.poll_period
        next_t = time.monotonic()
        while True:
            next_t += period
            delay = next_t - time.monotonic()
            if delay < 0:                   # behind (a loaded machine): no burst of polls
                next_t, delay = time.monotonic(), 0.0
            if self._stop.wait(delay):
                return
            with self._lock:
                if self._stop.is_set():
                    return
                try:
                    self._drain()
                    if self._rate_probe and time.monotonic() - self._rate_probe_since \
                            > _RATE_PROBE_WAIT_S:
                        self._check_rate()      # the data paused: check on what came
                    if not self.sim_time and time.monotonic() >= self._next_pub_wall:
                        self._next_pub_wall = max(self._next_pub_wall + self.publish_period_data,
                                                  time.monotonic() - self.publish_period_data)
                        self._publish_estimate()
                except Exception as exc:    # the node keeps running: report it
                    self.n_poll_failures += 1
                    self._rejected(f"taking the input failed: {type(exc).__name__}: {exc}",
                                   "input failure")
                    self.get_logger().error(f"taking the input failed: {exc!r}")

    def destroy_node(self):
        """Stop the input thread before the subscriptions go."""
        self._stop.set()
        if self._poller.is_alive() and self._poller is not threading.current_thread():
            self._poller.join(timeout=5.0)
        return super().destroy_node()

    # -- input ----------------------------------------------------------------------------------
    def _on_config(self, msg: String) -> None:
        try:
            self._apply_config(msg.data)
        except Exception as exc:        # whatever a publisher sends, the node stays up
            self.config_error = f"bad {self.config_topic}: {exc}"
            self.get_logger().error(self.config_error)

    def _apply_config(self, text: str) -> None:
        cfg = config_from_contract_yaml(text)       # ConfigError names the key
        channels = declared_channels(yaml.safe_load(text))   # CONTRACT "Channels not measured"
        self.config_error = None
        self._channels = channels
        if self._rate_stamps is not None:           # checked already: a new config likewise
            cfg, self.rate_note = declared_rate_checked(cfg, self._rate_stamps, self.topic_names[0])
        if channels is not None and "sinkage_m" not in channels:
            self._set_sinkage_absent()
        if self.est is None:
            self.est = OnlineEstimator(cfg, self.params, channels=channels)
            self.get_logger().info(f"declared config received: W = {cfg.rig.normal_load_N:g} N, "
                                   f"slip = {cfg.run.slip:g}, grousers = {cfg.wheel.grouser_count}"
                                   + (f"; {len(self.early)} earlier samples" if self.early else ""))
            early, self.early = list(self.early), deque(maxlen=self.early.maxlen)
            for stamp_ns, parts in early:       # DDS may match the config topic last
                self._on_sample(stamp_ns, parts)
        else:
            wheel_changed = cfg.wheel != self.est.declared.wheel
            self.est.set_declared(cfg)
            self.get_logger().info(f"declared config changed: W = {cfg.rig.normal_load_N:g} N, "
                                   f"slip = {cfg.run.slip:g}")
            if wheel_changed:
                self._note_reset(f"declared wheel changed ({self.config_topic})")

    def _on_message(self, slot: int, raw: bytes) -> None:
        self.n_received[slot] += 1
        now = self.last_rx[slot] = time.monotonic()
        try:
            stamp_ns, msg = decode_measurement(slot, raw)
        except CdrError as exc:
            self.n_malformed += 1
            self._rejected(f"{msgs.MEASUREMENT_TOPICS[slot]}: undecodable message ({exc})",
                           "malformed message")
            return
        if slot == 0 and self._first_wrench_wall is None:
            self._first_wrench_wall = now
        if self.own_stamps:
            # each topic on its own clock/rate (CONTRACT "Channels not measured"): the
            # aligner interpolates the others at the wrench stamps; _emit_aligned takes them
            if isinstance(msg, msgs.MessageError):
                self._rejected(str(msg), "malformed message")
            else:
                self.aligner.add(slot, stamp_ns, msg)
            return
        if slot == 0 and not self.sinkage_absent and self.n_received[1] == 0 \
                and now - self._first_wrench_wall > self.sinkage_absent_s:
            self._set_sinkage_absent()
        if slot == 0 and self.pairer.first_complete_ns is None \
                and self.n_received[0] - self._wrench_at_mode > self.own_stamps_after \
                and all(self.n_received[k] for k in range(4) if not (k == 1 and self.sinkage_absent)):
            self._start_own_stamps()
            self.aligner.add(slot, stamp_ns, msg)
            return
        if slot == 0 and self.sinkage_absent:
            self.pairer.add(1, stamp_ns, _ABSENT)
        parts = self.pairer.add(slot, stamp_ns, msg)
        if parts is not None:
            self._on_sample(stamp_ns, parts)

    def _start_own_stamps(self) -> None:
        """Switch to own stamps: every message at its own stamp, the other topics interpolated
        at the wrench stamps (:class:`~terra_ros.core.own_stamps.OwnStampAligner`, the rule
        ``read_bag`` applies offline).  The messages the pairer holds (none of them paired)
        go into the aligner first, so the samples from the start are those offline gives."""
        self.own_stamps = True
        present = (2, 3) if self.sinkage_absent else (1, 2, 3)
        self.aligner = OwnStampAligner(
            4, present, wait_ns=int(self.own_wait_s * 1e9),
            reorder_ns=int(self.own_reorder_s * 1e9), max_pending=self.pairer.max_pending,
            max_buffer=self.pairer.max_pending,
            jump_ns=self._jump_ns)
        held = sorted(self.pairer.pending.items())
        self.pairer.pending.clear()
        for stamp, parts in held:
            for slot, m in enumerate(parts):
                if m is not None and m is not _ABSENT and not isinstance(m, msgs.MessageError):
                    self.aligner.add(slot, stamp, m)
        self.get_logger().warning("no exact stamp match across the measurement topics: "
                                  "using each message at its own stamp (the other topics "
                                  "interpolated at the wrench stamps)")

    def _emit_aligned(self) -> None:
        """The wrench samples the aligner has made final, into the estimator (the block path
        when it takes them, else one by one).  A topic silent for ``own_stamps_wait_s`` is
        quiet: the samples it cannot resolve are dropped once the wrench has moved on."""
        al = self.aligner
        if al is None or not al.pending():
            return
        now = time.monotonic()
        quiet = frozenset(k for k in range(4) if self.last_rx[k] is None
                          or now - self.last_rx[k] > self.own_wait_s)
        got = al.ready(quiet)
        if got is None:
            return
        stamps, cols = got
        w, j, c = cols[0], cols[2], cols[3]
        z = None if cols[1] is None else cols[1][:, 0]
        if self.est is not None and self._feed_block(stamps, w, z, j, c):
            return
        sink = [_ABSENT] * len(stamps) if z is None else [(v,) for v in z.tolist()]
        for st, wi, si, ji, ci in zip(stamps.tolist(), w.tolist(), sink, j.tolist(), c.tolist()):
            self._on_sample(st, (tuple(wi), si, tuple(ji), tuple(ci)))

    def _set_sinkage_absent(self) -> None:
        """No /wheel/sinkage: sinkage is not measured; pair the other three topics."""
        if self.sinkage_absent:
            return
        self.sinkage_absent = True
        self.pairer.n_slots = 4
        done = []
        for stamp, parts in list(self.pairer.pending.items()):
            parts[1] = _ABSENT
            if all(q is not None for q in parts):
                done.append(stamp)
        for stamp in done:
            parts = self.pairer.pending.pop(stamp)
            self._on_sample(stamp, tuple(parts))
        if done:
            if self.pairer.first_complete_ns is None:
                self.pairer.first_complete_ns = done[0]
            self.pairer.last_complete_ns = done[-1]
        self._wrench_at_mode = self.n_received[0]      # own-stamp detection starts again
        if self.aligner is not None:
            self.aligner.drop_topic(1)
        self.get_logger().info("no sinkage topic: sinkage is not measured, estimated as a state")

    def _drain(self) -> None:
        """Take what is queued on the four measurement topics, one per topic in turn.

        Called by the input thread every ``poll_period_s`` (:meth:`_poll_loop`): the
        executor never waits on the measurement subscriptions
        (:func:`~terra_ros.nodes.polled_group`), so 4 x 1 kHz messages cost one wake-up per
        poll, not one each (with a task around it), and the messages are read from their
        serialized bytes (:mod:`.cdr_fields`), a poll's messages of a topic at once, instead
        of being built as Python messages.
        ``drain_budget`` bounds one call (a quarter per topic) so the other timers and
        services still run (the rest waits in the subscription's queue, ``qos_depth``, for
        the next poll).

        The common case, the topics in lockstep (every topic brought the same stamps, nothing
        pending in the pairer, the sample stream established), goes to the samples directly
        (:meth:`_lockstep`); anything else is handled message by message, the topics
        interleaved one message each in turn, exactly as they would have been taken one by
        one (:meth:`_on_message`: pairing, dropped stamps, own stamps, absent sinkage).
        """
        per_topic = max(1, self.drain_budget // len(self.subs))
        taken: list[list[bytes]] = []
        for sub in self.subs:
            got: list[bytes] = []
            try:
                with sub.handle:
                    take, typ = sub.handle.take_message, sub.msg_type
                    while len(got) < per_topic:
                        info = take(typ, True)
                        if info is None:
                            break
                        got.append(info[0])
            except Exception:           # destroyed / shutting down: the executor will see it
                return
            taken.append(got)
        self._consume(taken)

    def _consume(self, taken: list[list[bytes]]) -> None:
        """One poll's serialized messages (a list per topic, in MEASUREMENT_TOPICS order):
        the lockstep path when it applies, else message by message (counted in
        ``polls_by_message``)."""
        carry, self._carry = self._carry, [[], [], [], []]
        taken = [c + t for c, t in zip(carry, taken)]
        if not any(taken):
            self._emit_aligned()           # own stamps: a topic gone quiet lets samples go
            return
        if self.own_stamps and self._own_stamps_blocks(taken):
            return
        if self.pairer.pending:
            self._settle_pending(taken)
        if self._lockstep(taken):
            return
        self.n_polls_by_message += 1
        n = max(len(t) for t in taken)
        for k in range(n):
            for slot, got in enumerate(taken):
                if k < len(got):
                    self._on_message(slot, got[k])
        self._emit_aligned()

    def _own_stamps_blocks(self, taken) -> bool:
        """Own stamps: each topic's messages of a poll read as one block into the aligner
        (the order between topics does not matter to it), then the samples made final go
        in.  False (nothing done) when a block is unreadable: message by message then."""
        decoded = []
        for slot, got in enumerate(taken):
            if got:
                dec = decode_block(slot, got)
                if dec is None:
                    return False
                decoded.append((slot, dec))
        now = time.monotonic()
        for slot, (stamps, rows) in decoded:
            self.n_received[slot] += len(stamps)
            self.last_rx[slot] = now
            self.aligner.add_many(slot, stamps, rows.tolist())
        self._emit_aligned()
        return True

    def _settle_pending(self, taken) -> None:
        """Back to the lockstep path after the message-by-message one: the messages at the
        head of each topic's list whose stamps the pairer holds incomplete (the samples the
        last poll left half taken) go through :meth:`_on_message` in stamp order and are
        removed from ``taken``; what follows them is in lockstep again (or not: then the
        message path takes it, as before)."""
        pr = self.pairer
        if self.own_stamps or self.est is None or pr.first_complete_ns is None:
            return
        want = pr.pending
        head = []
        for slot, got in enumerate(taken):
            i = 0
            for raw in got:
                try:
                    stamp = header_stamp_ns(raw)
                except CdrError:
                    break
                if stamp not in want:
                    break
                head.append((stamp, slot, raw))
                i += 1
            taken[slot] = got[i:]
        head.sort(key=lambda m: (m[0], m[1]))
        for _, slot, raw in head:
            self._on_message(slot, raw)

    def _lockstep(self, taken) -> bool:
        """Samples straight from lists of messages that carry the same stamps on every topic
        (see :meth:`_drain`): the common first ``n`` messages of every topic become samples,
        the few after them (a sample whose other messages were not queued yet) wait for the
        next poll in ``_carry``.  False (nothing done) when the lists are not in lockstep.
        The messages are read as blocks (:func:`.cdr_fields.stamped_doubles_block`)."""
        import numpy as np
        pr = self.pairer
        if self.own_stamps or self.est is None or pr.pending or pr.first_complete_ns is None:
            return False
        slots = (0, 2, 3) if self.sinkage_absent else (0, 1, 2, 3)
        if self.sinkage_absent and taken[1]:
            return False
        n = min(len(taken[k]) for k in slots)
        if max(len(taken[k]) for k in slots) - n > _MAX_CARRY:
            return False                # a topic lags or stopped: the pairer accounts for it
        if n == 0:
            self._carry = list(taken)
            return True
        dec = {k: decode_block(k, taken[k][:n]) for k in slots}
        if any(d is None for d in dec.values()):
            return False
        stamps = dec[0][0]
        if any(not np.array_equal(dec[k][0], stamps) for k in slots[1:]) \
                or np.any(np.diff(stamps) <= 0) \
                or (pr.last_complete_ns is not None
                    and int(stamps[0]) <= pr.last_complete_ns - pr.stale_ns):
            return False
        self._carry = [t[n:] for t in taken]
        now = time.monotonic()
        for k in slots:
            self.n_received[k] += n
            self.last_rx[k] = now
        pr.last_complete_ns = int(stamps[-1])          # as StampPairer.add after the last one
        w, j, c = dec[0][1], dec[2][1], dec[3][1]
        z = None if self.sinkage_absent else dec[1][1][:, 0]
        if not self._feed_block(stamps, w, z, j, c):
            on_sample = self._on_sample
            sink = [_ABSENT] * n if z is None else [(v,) for v in z.tolist()]
            for st, wi, si, ji, ci in zip(stamps.tolist(), w.tolist(), sink, j.tolist(),
                                          c.tolist()):
                on_sample(st, (tuple(wi), si, tuple(ji), tuple(ci)))
        return True

    def _feed_block(self, stamps, w, z, j, c) -> bool:
        """The samples of one poll through the estimator's vectorised path
        (:meth:`OnlineEstimator.feed_clean`, what ``estimate`` uses offline) when every one
        of them would be accepted as it stands and the inputs have one publisher and one
        clock; False (nothing done) otherwise, and :meth:`_on_sample` takes them one by one.
        ``stamps`` [ns] int64, ``w`` (DP, Fz, T), ``z`` sinkage (None: not measured), ``j``
        (angle, speed), ``c`` (v,) as arrays, one row per sample."""
        import numpy as np
        est, ih = self.est, self.input_health
        if self._rate_probe is not None:        # the rate not checked yet: one by one
            return False
        first, last = int(stamps[0]), int(stamps[-1])
        if ih.several() or ih.two_clocks_at is not None \
                or (ih.last_ns is not None and first <= ih.last_ns):
            return False
        origin = self.origin_ns if self.origin_ns is not None else first
        n = len(stamps)
        cols = [(stamps - origin) * 1e-9, np.full(n, math.nan) if z is None else z,
                w[:, 0], w[:, 1], w[:, 2], j[:, 0], j[:, 1], c[:, 0]]
        try:
            if not est.clean_span(cols):
                return False
            ih.last_ns = last
            self.origin_ns = origin
            resets = est.resets
            est.feed_clean(cols, self._published_if_due)
        except Exception as exc:        # a bug must not take the node down: report it
            self._rejected(f"estimator failed on these samples: {type(exc).__name__}: {exc}",
                           "estimator failure")
            self.get_logger().error(f"estimator failed on a block of samples: {exc!r}")
            return True
        if est.resets != resets:
            self._sync_resets()
        self.n_accepted += n
        if self.phase_origin_ns is None:
            self.phase_origin_ns = first
        return True

    def _published_if_due(self, _t=None) -> None:
        """After a new estimate: publish it when a publishing period of data and of wall time
        has passed (a poll takes 50 ms of data or, with a backlog, more: the estimate history
        does not thin out), or when it is the first since a (re)start (the prior-size
        uncertainty of a restarted filter is seen at once)."""
        est = self.est
        if time.monotonic() - self._last_pub_wall >= self.publish_period_data \
                and (self.last_pub_t is None
                     or est._last_block["t"] - self.last_pub_t >= self.publish_period_data):
            self._publish_estimate()

    def _on_sample(self, stamp_ns: int, parts) -> None:
        est = self.est
        if est is None:
            if len(self.early) == self.early.maxlen:
                self.n_before_config += 1
            self.early.append((stamp_ns, parts))
            return
        if self._rate_probe is not None:
            if not self._rate_probe:
                self._rate_probe_since = time.monotonic()
            self._rate_probe.append((stamp_ns, parts))
            if len(self._rate_probe) >= _RATE_PROBE_SAMPLES:
                self._check_rate()
            return
        w, s, j, c = parts
        if isinstance(j, msgs.MessageError):
            self._rejected(str(j), "malformed message")
            return
        z = math.nan if (s is None or s is _ABSENT) else s[0]      # sinkage not measured
        conflict = self.input_health.check(stamp_ns, time.monotonic())
        if conflict is not None:
            self._rejected(conflict, "input conflict")
            return
        if self.origin_ns is None:
            self.origin_ns = stamp_ns
        try:
            r = est.update(Sample((stamp_ns - self.origin_ns) * 1e-9, z, w[0], w[1], w[2],
                                  j[0], j[1], c[0]))
        except Exception as exc:        # a bug must not take the node down: report it
            self._rejected(f"estimator failed on this sample: {type(exc).__name__}: {exc}",
                           "estimator failure")
            self.get_logger().error(f"estimator failed on a sample: {exc!r}")
            return
        if r.reset or est.resets != self._seen_resets:
            self._sync_resets(f"time jumped backwards (to stamp {stamp_ns * 1e-9:.3f} s)"
                              if r.reset else None)
        if r.accepted:
            self.n_accepted += 1
            if self.phase_origin_ns is None:
                self.phase_origin_ns = stamp_ns
            if r.new_estimate:
                self._published_if_due()
        else:
            self._rejected(r.reason or "rejected", r.reason or "rejected")

    def _check_rate(self) -> None:
        """The declared ``run.sample_rate_Hz`` against the stamps of the first samples (the
        core decides: :func:`~terra_ros.core.bagio.declared_rate_checked`, as offline).  When
        they contradict it, the estimator, which has taken no sample yet, is made anew for
        the stamps' rate (its blocks and its model of the block averaging), and
        /diagnostics says so (WARN) for as long as the node runs.  Then the samples that
        waited go in."""
        import numpy as np
        probe, self._rate_probe = self._rate_probe or [], None
        try:
            stamps = np.array([st for st, _ in probe], np.int64)
            cfg, note = declared_rate_checked(self.est.declared, stamps, self.topic_names[0])
            self._rate_stamps = stamps
            if note:
                self.est = OnlineEstimator(cfg, self.params, channels=self._channels)
                self._seen_resets = self.est.resets
                self.rate_note = note
                self.get_logger().warning(note)
        except Exception as exc:        # the node keeps running, on the declared rate
            self.get_logger().error(f"checking the declared sample rate failed: {exc!r}")
        for stamp_ns, parts in probe:
            self._on_sample(stamp_ns, parts)

    def _rejected(self, reason: str, key: str) -> None:
        self.n_rejected += 1
        key = key.split(" (")[0]
        self.rejected_reasons[key] = self.rejected_reasons.get(key, 0) + 1
        self.last_reject = (time.monotonic(), reason)

    def _sync_resets(self, reason: str | None = None) -> None:
        """Follow the core's reset counter (a backwards jump, a numerical failure)."""
        est = self.est
        if est is not None and est.resets != self._seen_resets:
            self._seen_resets = est.resets
            self._note_reset(reason or est.filter_error or "estimator reset itself")

    def _note_reset(self, reason: str) -> None:
        self.n_resets += 1
        self.last_reset = (time.monotonic(), reason)
        self.phase_origin_ns = None
        self.last_pub_t = None
        self.get_logger().warning(f"estimator reset: {reason}")

    def _on_reset(self, request, response):
        if self.est is not None:
            self.est.reset()
            self._seen_resets = self.est.resets
        self._note_reset("reset by service ~/reset")
        response.success = True
        response.message = ("estimator reset to the declared prior" if self.est is not None
                            else "no /testbed/config yet: nothing to reset")
        return response

    # -- output ---------------------------------------------------------------------------------
    def stamp_of(self, t_s: float):
        return msgs.ns_to_stamp((self.origin_ns or 0) + int(round(t_s * 1e9)))

    def _publish_estimate(self) -> None:
        if self.est is None:
            return
        e = self.est.estimate()
        if e is None or e.t_s == self.last_pub_t:
            return
        self.last_pub_t = e.t_s
        self._last_pub_wall = time.monotonic()
        stamp = self.stamp_of(e.t_s)
        # a message nobody subscribes to is not built (volatile outputs: nobody could get it)
        for name, (value, std) in e.values.items():
            pub = self.pub_est.get(name)
            if pub is not None and pub.get_subscription_count():
                # z: observability, posterior std / prior std (docs/estimator.md)
                pub.publish(msgs.value_msg(stamp, value, std,
                                           observability=e.observability.get(name, math.nan)))
        for pub, make, values in ((self.pub_pred_w, msgs.channels_wrench, e.predicted),
                                  (self.pub_pred_z, msgs.channels_sinkage, e.predicted),
                                  (self.pub_res_w, msgs.channels_wrench, e.residual),
                                  (self.pub_res_z, msgs.channels_sinkage, e.residual)):
            if pub.get_subscription_count():
                pub.publish(make(stamp, values))
        self.n_published += 1

    def status(self, now: float | None = None) -> tuple[str, str, dict]:
        """(level, message, key/values) of the node and the filter."""
        now = time.monotonic() if now is None else now
        problems: list[tuple[str, str]] = []
        conflict = self.input_health.problem(now)
        if conflict:
            problems.append(("ERROR", conflict))
        if self.config_error:
            problems.append(("ERROR", self.config_error))
        elif self.est is None:
            problems.append(("ERROR" if self.n_before_config else "WARN",
                             f"waiting for {self.config_topic} ({len(self.early)} samples buffered"
                             + (f", {self.n_before_config} dropped)" if self.n_before_config else ")")))
        if self.rate_note:
            problems.append(("WARN", self.rate_note))
        silent = []
        for k, (topic, t) in enumerate(zip(self.topic_names, self.last_rx)):
            if k == 1 and self.sinkage_absent and t is None:
                continue                    # not measured (CONTRACT), not silent
            age = (now - (self.t_start if t is None else t))
            if age > self.topic_timeout:
                silent.append((topic, age, t is None))
        expected = len(msgs.MEASUREMENT_TOPICS) - (1 if self.sinkage_absent and self.last_rx[1] is None else 0)
        if len(silent) == expected:
            ever = any(not never for _, _, never in silent)
            age = min(a for _, a, _ in silent)
            problems.append(("WARN", f"no data for {age:.1f} s" if ever else "no data yet"))
        elif silent:
            for topic, age, never in silent:
                problems.append(("ERROR", f"no data on {topic} for {age:.1f} s"
                                 + (" (never received)" if never else "")
                                 + ": samples cannot be paired"))
        dropped = self.pairer.dropped
        if dropped != self._dropped_seen:
            self.last_drop = (now, dropped - self._dropped_seen)
            self._dropped_seen = dropped
        if self.last_drop and now - self.last_drop[0] < self.event_hold:
            miss = ", ".join(f"{t}: {n}" for t, n in self.pairer.missing.items() if n)
            problems.append(("WARN", f"unpaired messages dropped ({dropped} stamps; missing {miss})"))
        problems += self._own_stamp_problems(now)
        if self.last_reject and now - self.last_reject[0] < self.event_hold:
            counts = ", ".join(f"{k}: {v}" for k, v in sorted(self.rejected_reasons.items()))
            problems.append(("WARN", f"rejected samples ({counts}); last: {self.last_reject[1]}"))
        if self.last_reset and now - self.last_reset[0] < self.event_hold:
            problems.append(("WARN", f"reset: {self.last_reset[1]}"))
        if self.est is not None:
            level, reason = self.est.health(now)
            # the node reports silence and rejections itself (per topic, with the reason)
            if not (reason.startswith("no data") or reason.startswith("rejected samples")):
                problems.append((level, reason))
        if not problems:
            problems.append(("OK", "tracking"))
        level = max((lv for lv, _ in problems), key=lambda lv: _RANK[lv])
        order = sorted(problems, key=lambda pr: -_RANK[pr[0]])
        message = "; ".join(r for lv, r in order if lv != "OK" or level == "OK")
        values = {"own_stamps": self.own_stamps, "samples_accepted": self.n_accepted, "samples_rejected": self.n_rejected,
                  "unpaired_dropped": dropped, "unpaired_at_startup": self.pairer.startup_dropped,
                  "resets": self.n_resets, "polls_by_message": self.n_polls_by_message,
                  "estimates_published": self.n_published}
        for topic, n in zip(self.topic_names, self.n_received):
            values["received " + topic] = n
        if self.aligner is not None:
            values["own_stamps_pending"] = self.aligner.pending()
            for k, c in self.aligner.counts().items():
                values["own stamps " + self.topic_names[k]] = ", ".join(
                    f"{name} {v}" for name, v in c.items())
        if self.phase_origin_ns is not None:
            values["phase_origin_stamp_ns"] = self.phase_origin_ns
        e = self.est.estimate() if self.est is not None else None
        if e is not None:
            for name, (v, s) in e.values.items():
                values[f"{name} [{ESTIMATE_UNITS.get(name, '?')}]"] = f"{v:.6g} +- {s:.3g}"
                if name in e.observability:
                    values[f"observability {name}"] = f"{e.observability[name]:.3g}"
            if e.held:
                values["held at prior"] = ", ".join(e.held)
            if e.not_measured:
                values["not measured"] = ", ".join(e.not_measured)
            if self.est.faults:
                values["channel faults"] = ", ".join(f"{k}: {v}" for k, v in
                                                     sorted(self.est.faults.items()))
        return level, message, values

    def _own_stamp_problems(self, now: float) -> list:
        """Own stamps: wrench samples dropped because a topic had no message at or after them
        in time (named), messages further out of order than ``own_stamps_reorder_s``; held
        for ``event_hold_s`` after the count last moved."""
        al = self.aligner
        if al is None:
            return []
        counts = al.counts()
        key = (al.overflow,) + tuple((k, c.get("waited_out", 0), c.get("late", 0))
                                     for k, c in counts.items())
        if key != self._own_seen[0]:
            self._own_seen = (key, now)
        if now - self._own_seen[1] >= self.event_hold:
            return []
        out = []
        wrench = self.topic_names[0]
        for k, c in counts.items():
            if c.get("waited_out"):
                out.append(("WARN", f"own stamps: {c['waited_out']} {wrench} samples dropped "
                            f"waiting for {self.topic_names[k]} (no message at or after their "
                            f"stamps within own_stamps_wait_s = {self.own_wait_s:g} s)"))
            if c.get("late"):
                out.append(("WARN", f"own stamps: {c['late']} messages on {self.topic_names[k]} "
                            "later than own_stamps_reorder_s "
                            f"= {self.own_reorder_s:g} s behind their topic's newest stamp"))
        if al.overflow:
            out.append(("WARN", f"own stamps: {al.overflow} {wrench} samples dropped, more "
                        f"than {al.max_pending} waiting"))
        return out

    def _publish_diagnostics(self) -> None:
        # the estimate timer runs on the node clock; when a /clock source stops (a bag at its
        # end) this steady timer still gets the last estimate out
        self._publish_estimate()
        try:
            for topic in self.topic_names:         # who publishes each input (graph API)
                self.input_health.set_publishers(
                    topic, publishers_from_graph(self.get_publishers_info_by_topic(topic)))
            level, message, values = self.status()
        except Exception as exc:        # diagnostics must never take the node down
            level, message, values = "ERROR", f"diagnostics failed: {exc}", {}
        self.pub_diag.publish(msgs.diagnostic_array(self.get_clock().now().to_msg(), self.diag_name,
                                                    level, message, values))


HELP = usage("estimator", "Online estimation of the soil and the dynamic pressure term "
             "from the CONTRACT.md topics.",
             "config/estimator_node.yaml", PARAMS)


def main(argv: list[str] | None = None) -> int:
    return node_main(EstimatorNode, "estimator", HELP, argv)


if __name__ == "__main__":
    sys.exit(main())
