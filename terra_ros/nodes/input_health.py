"""Input health of a node fed by one wheel's topics: one source, one clock (issue 10).

Two failures look alike from inside the filter -- time jumping backwards again and again --
but need naming, not resetting:

* **several publishers on one input topic** (two simulators on one domain, a bag replayed
  while the rig runs): found from the ROS graph (``get_publishers_info_by_topic``), which
  names the publishing nodes;
* **stamps from two clocks** on one publisher (a relay merging two sources): a second
  backwards jump within ``window_s`` of the first.

While either holds, samples are rejected instead of reaching the filter (so it does not reset
in a loop) and the status is ERROR naming the publishers.  One backwards jump alone (a bag
that restarts) still goes to the filter, which resets once.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Publisher:
    """A publishing endpoint as the graph reports it."""
    node: str              # fully qualified node name, /fl/wheel_sim
    gid: bytes = b""       # endpoint GID (the first 12 bytes are the participant's prefix)

    def label(self, ambiguous: bool) -> str:
        """The node name; with the participant prefix when another publisher has that name."""
        if not ambiguous or not self.gid:
            return self.node
        return f"{self.node} (participant {self.gid[:12].hex()})"


def node_name(namespace: str, name: str) -> str:
    ns = namespace.rstrip("/")
    return f"{ns}/{name}" if name else (ns or "/")


def publishers_from_graph(infos) -> list[Publisher]:
    """Publishers from rclpy's TopicEndpointInfo list (node_name, node_namespace, endpoint_gid)."""
    out = []
    for i in infos:
        gid = bytes(getattr(i, "endpoint_gid", b"") or b"")
        out.append(Publisher(node_name(i.node_namespace, i.node_name), gid))
    return out


def describe_publishers(pubs: list[Publisher]) -> str:
    names = [p.node for p in pubs]
    return ", ".join(p.label(names.count(p.node) > 1) for p in pubs)


class InputHealth:
    """Decides whether a sample may reach the filter, and says why not.

    ``set_publishers(topic, pubs)`` from the graph (periodically); ``check(stamp_ns, now)``
    per complete sample -> None (feed it) or the reason it is rejected; ``problem(now)`` ->
    the ERROR text for the status, or None.
    """

    def __init__(self, jump_ns: int = 500_000_000, window_s: float = 10.0, hold_s: float = 5.0):
        self.jump_ns = int(jump_ns)
        self.window_s = float(window_s)
        self.hold_s = float(hold_s)
        self.publishers: dict[str, list[Publisher]] = {}
        self.last_ns: int | None = None        # newest stamp let through
        self.last_jump: float | None = None    # monotonic time of the last backwards jump
        self.two_clocks_at: float | None = None
        self.rejected = 0

    def set_publishers(self, topic: str, pubs: list[Publisher]) -> None:
        self.publishers[topic] = list(pubs)

    def several(self) -> list[tuple[str, list[Publisher]]]:
        return [(t, p) for t, p in self.publishers.items() if len(p) > 1]

    def all_publishers(self) -> list[Publisher]:
        seen: dict[Publisher, None] = {}
        for pubs in self.publishers.values():
            for p in pubs:
                seen.setdefault(p, None)
        return list(seen)

    def check(self, stamp_ns: int, now: float) -> str | None:
        several = self.several()
        if several:
            topic, pubs = several[0]
            self.rejected += 1
            return f"several publishers on {topic}: {describe_publishers(pubs)}"
        if self.last_ns is not None and stamp_ns < self.last_ns - self.jump_ns:
            if self.last_jump is not None and now - self.last_jump < self.window_s:
                self.two_clocks_at = now            # jumping back and forth: two clocks
                self.last_jump = now
                self.rejected += 1
                return "stamps from two clocks (time jumped backwards twice within " \
                       f"{self.window_s:g} s)"
            self.last_jump = now                     # once: a source that restarted
            self.last_ns = stamp_ns
            return None
        if (self.two_clocks_at is not None and now - self.two_clocks_at < self.hold_s
                and self.last_ns is not None and stamp_ns < self.last_ns):
            self.rejected += 1
            return "stamps from two clocks"
        if self.last_ns is None or stamp_ns > self.last_ns:
            self.last_ns = stamp_ns
        return None

    def problem(self, now: float) -> str | None:
        several = self.several()
        if several:
            return "; ".join(f"several publishers on {t}: {describe_publishers(p)} "
                             f"(samples rejected until one is left)" for t, p in several)
        if self.two_clocks_at is not None and now - self.two_clocks_at < self.hold_s:
            pubs = describe_publishers(self.all_publishers()) or "unknown publishers"
            return f"stamps from two clocks on the inputs (publishers: {pubs}); samples " \
                   f"going backwards are rejected"
        return None
