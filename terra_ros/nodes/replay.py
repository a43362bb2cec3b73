"""Replay a contract bag over DDS with its original timing (what ``ros2 bag play`` does).

The raw CDR bytes of every message are published unchanged (``Publisher.publish(bytes)``),
so header stamps and values arrive bit for bit.  Each topic gets the QoS its bag metadata
offered: /testbed/config (and /sim/truth) transient-local, so a late subscriber still gets the
declared configuration; the 1 kHz streams reliable with a deep history.  With ``clock`` the
bag time is published on /clock (rosgraph_msgs/Clock) for ``use_sim_time`` nodes.

Timing: messages are published when the wall clock reaches ``t0 + (log_time - bag_t0)/rate``;
the loop sleeps only when it is at least ``slack_s`` ahead, so at 1 kHz x 4 topics it sleeps
once per batch of due messages, never once per message.
"""
from __future__ import annotations

import importlib
import queue
import os
import sys
import threading
import time
from dataclasses import dataclass

from ..core import bagio

DEFAULT_STREAM_DEPTH = 10000      # ~10 s of a 1 kHz topic: room for a slow reliable reader


@dataclass
class ReplayStats:
    messages: int = 0
    loops: int = 0
    wall_s: float = 0.0
    bag_span_s: float = 0.0
    max_late_s: float = 0.0          # worst lateness of a publish behind its due time
    late_5ms: int = 0                # publishes more than 5 ms behind their due time
    interrupted: bool = False


def message_class(msgtype: str):
    """The rclpy message class of ``pkg/msg/Name`` (raises BagError if not installed)."""
    try:
        pkg, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError):
        raise bagio.BagError(f"message type {msgtype} is not available to rclpy") from None


def _qos_for(info: bagio.TopicInfo):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    if info.transient_local or info.name == bagio.CONFIG:    # the contract latches the config
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEFAULT_STREAM_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


#: names that stay global under --namespace (one clock, one diagnostics for the robot)
GLOBAL_TOPICS = ("/clock", "/diagnostics", "/rosout", "/parameter_events", "/tf", "/tf_static")


def namespaced_names(names, namespace: str | None, path="bag") -> dict:
    """Bag topic -> published name.  Without a namespace the recorded names (a bag of several
    wheels keeps its /fl/wheel/wrench ...).  With one, a one-wheel bag's root-namespace names
    move under it (/wheel/wrench -> /w1/wheel/wrench); refused for a bag that has no
    root-namespace wheel topics (already namespaced: it would be nested twice)."""
    ns = "/" + (namespace or "").strip().strip("/")
    if ns == "/":
        return {n: n for n in names}
    if not any(n in bagio.MEASUREMENT_TOPICS for n in names):
        raise bagio.BagError(f"{path}: --namespace puts a one-wheel bag under a namespace, but "
                             f"this bag has no root-namespace wheel topics (it keeps its names: "
                             f"replay it without --namespace)")
    return {n: n if n in GLOBAL_TOPICS else ns + n for n in names}


class BagReplayer:
    """Publishes one bag on ``node``; :meth:`play` blocks until done (or Ctrl-C)."""

    def __init__(self, node, path, *, rate: float = 1.0, loop: bool = False, clock: bool = False,
                 clock_hz: float = 100.0, topics=None, slack_s: float = 0.002, log=None,
                 namespace: str | None = None):
        if not rate > 0:
            raise bagio.BagError(f"--rate must be > 0 (got {rate!r})")
        self.node, self.path, self.rate, self.loop = node, path, float(rate), bool(loop)
        self.slack_s = float(slack_s)
        self.log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
        infos = bagio.bag_topics(path)
        if topics is not None:
            missing = sorted(set(topics) - {i.name for i in infos})
            if missing:
                raise bagio.BagError(f"{path}: no topic {', '.join(missing)} in the bag")
            infos = [i for i in infos if i.name in topics]
        self.names = namespaced_names([i.name for i in infos], namespace, path)
        self.publishers = {}
        for i in infos:
            try:
                cls = message_class(i.msgtype)
            except bagio.BagError as exc:
                if i.name in bagio.CONTRACT_TOPICS:
                    raise
                self.log(f"replay: skipping {i.name}: {exc}")
                continue
            self.publishers[i.name] = node.create_publisher(cls, self.names[i.name], _qos_for(i))
        self.topics = list(self.publishers)
        self.clock_pub = None
        self.clock_period = 1.0 / clock_hz if clock_hz > 0 else 0.01
        if clock:
            from rclpy.qos import QoSProfile
            from rosgraph_msgs.msg import Clock
            self._Clock = Clock
            self.clock_pub = node.create_publisher(Clock, "/clock", QoSProfile(depth=10))
        self.stats = ReplayStats()

    # -- helpers ----------------------------------------------------------------------------
    def wait_for_subscribers(self, count: int, timeout_s: float, topics=None) -> bool:
        """Wait until every (given) topic has ``count`` matched subscriptions."""
        names = [t for t in (topics or self.topics) if t in self.publishers]
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if all(self.publishers[t].get_subscription_count() >= count for t in names):
                return True
            time.sleep(0.02)
        return False

    def _publish_clock(self, bag_ns: int) -> None:
        msg = self._Clock()
        msg.clock.sec = int(bag_ns // 1_000_000_000)
        msg.clock.nanosec = int(bag_ns % 1_000_000_000)
        self.clock_pub.publish(msg)

    def wait_for_acks(self, timeout_s: float) -> bool:
        """Wait (at most ``timeout_s`` in all) until reliable subscribers acknowledged everything."""
        from rclpy.duration import Duration
        deadline = time.monotonic() + timeout_s
        ok = True
        for pub in self.publishers.values():
            left = max(deadline - time.monotonic(), 0.0)
            ok &= bool(pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))))
        return ok

    # -- playback ---------------------------------------------------------------------------
    def play(self) -> ReplayStats:
        st = self.stats
        t_start = time.monotonic()
        try:
            while True:
                self._play_once()
                st.loops += 1
                if not self.loop:
                    break
        except KeyboardInterrupt:
            st.interrupted = True
        st.wall_s = time.monotonic() - t_start
        return st

    def _sleep_until(self, target: float, wall0: float, bag0: int, next_ns: int) -> None:
        """Sleep until ``target`` (monotonic), publishing /clock on the way if enabled.

        The clock never passes ``next_ns``, the log time of the message about to be
        published, so it stays monotonic and ends exactly at the bag's last message.
        """
        while True:
            now = time.monotonic()
            if self.clock_pub is not None and now >= self._next_clock:
                self._publish_clock(min(bag0 + int((now - wall0) * self.rate * 1e9), next_ns))
                self._next_clock = now + self.clock_period
            left = target - now
            if left <= 0:
                return
            step = left if self.clock_pub is None else min(left, max(self._next_clock - now, 0.0))
            time.sleep(max(step, 0.0))

    def _messages(self):
        """The bag's messages, read ahead by a thread so chunk decoding never stalls playback."""
        q: queue.Queue = queue.Queue(maxsize=50_000)
        stop = threading.Event()
        end = object()

        def reader():
            try:
                for item in bagio.iter_bag_messages(self.path, topics=self.topics):
                    while not stop.is_set():
                        try:
                            q.put(item, timeout=0.1)
                            break
                        except queue.Full:
                            continue
                    if stop.is_set():
                        return
                q.put(end)
            except BaseException as exc:      # handed to the playing thread
                q.put(exc)

        th = threading.Thread(target=reader, name="bag-reader", daemon=True)
        th.start()
        old = sys.getswitchinterval()
        sys.setswitchinterval(0.0005)            # the reader yields the GIL often
        try:
            while True:
                item = q.get()
                if item is end:
                    return
                if isinstance(item, BaseException):
                    raise item
                yield item
        finally:
            stop.set()
            sys.setswitchinterval(old)

    def _play_once(self) -> None:
        st = self.stats
        pubs = self.publishers
        rate, slack = self.rate, self.slack_s
        wall0 = bag0 = None
        last = None
        self._next_clock = 0.0
        for topic, _msgtype, log_ns, raw in self._messages():
            if wall0 is None:
                wall0, bag0 = time.monotonic(), log_ns
                if self.clock_pub is not None:
                    self._publish_clock(bag0)
                    self._next_clock = wall0 + self.clock_period
            due = wall0 + (log_ns - bag0) * 1e-9 / rate
            now = time.monotonic()
            if due - now > slack:
                self._sleep_until(due, wall0, bag0, log_ns)
                now = time.monotonic()
            elif self.clock_pub is not None and now >= self._next_clock:
                self._publish_clock(min(bag0 + int((now - wall0) * rate * 1e9), log_ns))
                self._next_clock = now + self.clock_period
            pubs[topic].publish(raw)
            st.messages += 1
            late = now - due
            if late > st.max_late_s:
                st.max_late_s = late
            if late > 0.005:
                st.late_5ms += 1
            last = log_ns
        if last is not None:
            st.bag_span_s = (last - bag0) * 1e-9
            if self.clock_pub is not None:
                self._publish_clock(last)


def run_replay(path, *, rate: float = 1.0, loop: bool = False, clock: bool = False,
               topics=None, wait_for_subscribers: int = 0, wait_timeout_s: float = 10.0,
               delay_s: float = 0.0, linger_s: float = 0.5, quiet: bool = False,
               namespace: str | None = None) -> ReplayStats:
    """Create a node, replay ``path`` and shut down; Ctrl-C stops cleanly."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    bagio.bag_topics(path)                 # validate the path before starting DDS
    log = (lambda msg: None) if quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    # testbed data stays on this machine unless the user chose a discovery range explicitly
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = rclpy.create_node("terra_replay")
        rep = BagReplayer(node, path, rate=rate, loop=loop, clock=clock, topics=topics, log=log,
                          namespace=namespace)
        try:
            if wait_for_subscribers > 0:
                log(f"replay: waiting for {wait_for_subscribers} subscriber(s) on the "
                    f"measurement topics (up to {wait_timeout_s:g} s)")
                wanted = [t for t in bagio.MEASUREMENT_TOPICS if t in rep.publishers]
                if not rep.wait_for_subscribers(wait_for_subscribers, wait_timeout_s, wanted):
                    log("replay: subscribers did not appear in time, playing anyway")
            if delay_s > 0:
                time.sleep(delay_s)
            log(f"replay: {path} at rate {rate:g}{' (loop)' if loop else ''}"
                f"{', /clock' if clock else ''}"
                + (f", under {namespace}" if namespace and namespace.strip('/') else ""))
            stats = rep.play()
            if not stats.interrupted and linger_s > 0:
                # let reliable writers deliver the tail before the publishers go away
                if not rep.wait_for_acks(linger_s):
                    log(f"replay: not every subscriber acknowledged within {linger_s:g} s")
        except KeyboardInterrupt:
            rep.stats.interrupted = True
            stats = rep.stats
        log(f"replay: {stats.messages} messages, bag span {stats.bag_span_s:.3f} s, wall "
            f"{stats.wall_s:.3f} s, worst lateness {stats.max_late_s * 1e3:.1f} ms, "
            f"{stats.late_5ms} messages > 5 ms late"
            f"{' (interrupted)' if stats.interrupted else ''}")
        return stats
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def main(argv=None) -> int:
    """Console entry point (``ros2 run terra_ros replay BAG``): same as ``terra-ros replay``."""
    from rclpy.utilities import remove_ros_args

    from ..cli import main as cli_main
    args = remove_ros_args(sys.argv if argv is None else ["replay", *argv])[1:]
    return cli_main(["replay", *args])


if __name__ == "__main__":
    sys.exit(main())
