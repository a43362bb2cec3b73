"""ROS domain IDs that cannot collide on one host (tests, the demo, benchmarks).

A ROS_DOMAIN_ID is taken only when both hold:

1. a host-wide lock: ``flock`` on ``<lock dir>/domain-<ID>.lock`` (``/tmp/terra_ros_domains``
   unless ``TERRA_ROS_DOMAIN_LOCK_DIR`` says otherwise), held for as long as the domain is in
   use -- every process of this package that takes an ID this way skips one that is taken,
   and the kernel frees the lock when the holder dies, however it dies;
2. an empty graph: a probe participant on that domain (loopback discovery) waits
   ``probe_s`` and sees no other node and no other topic -- so a participant that is not
   ours (someone's ``ros2 run`` on the same host) is not joined either.

IDs are 1..232 (0 is the default everyone meets on; above 232 the RTPS ports overflow) and
are tried in an order of their own per process, so two runs do not queue on the same ID.
"""
from __future__ import annotations

import fcntl
import os
import random
import time
from pathlib import Path

MIN_ID, MAX_ID = 1, 232
PROBE_NODE = "terra_domain_probe"
#: topics every rclpy participant brings along (its own, not someone else's)
_OWN_TOPICS = {"/rosout", "/parameter_events"}


class DomainError(RuntimeError):
    """No free domain ID could be taken."""


def lock_dir() -> Path:
    d = Path(os.environ.get("TERRA_ROS_DOMAIN_LOCK_DIR", "/tmp/terra_ros_domains"))
    d.mkdir(parents=True, exist_ok=True)
    try:
        os.chmod(d, 0o1777)      # shared by every user of the host, like /tmp
    except PermissionError:
        pass
    return d


class DomainLease:
    """A domain ID held by this process until :meth:`release` (or the process ends)."""

    def __init__(self, domain_id: int, fd: int, path: Path):
        self.domain_id = domain_id
        self._fd: int | None = fd
        self.path = path

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self) -> None:
        if self._fd is not None:
            try:
                fcntl.flock(self._fd, fcntl.LOCK_UN)
            finally:
                os.close(self._fd)
                self._fd = None

    def __enter__(self) -> "DomainLease":
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def __int__(self) -> int:
        return self.domain_id

    def __repr__(self) -> str:
        return f"DomainLease({self.domain_id}, held={self.held})"


def try_lock(domain_id: int) -> DomainLease | None:
    """The host-wide lock of ``domain_id``, or None if another process holds it."""
    if not MIN_ID <= domain_id <= MAX_ID:
        raise ValueError(f"ROS domain ID must be in {MIN_ID}..{MAX_ID} (got {domain_id})")
    path = lock_dir() / f"domain-{domain_id}.lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return DomainLease(domain_id, fd, path)


def graph_others(domain_id: int, probe_s: float = 0.6) -> list[str]:
    """Nodes and topics on ``domain_id`` that are not the probe's own (loopback discovery).

    Waits ``probe_s`` for discovery (Fast DDS announces a new participant at once and then
    every 100 ms a few times, so a live participant on this host shows up well within it).
    """
    import rclpy
    from rclpy.node import Node

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(domain_id))
    try:
        node = Node(PROBE_NODE, context=ctx, start_parameter_services=False,
                    enable_rosout=False)
        try:
            end = time.monotonic() + probe_s
            found: list[str] = []
            while time.monotonic() < end and not found:
                time.sleep(0.05)
                found = [f"node {ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces()
                         if n != PROBE_NODE]
                found += [f"topic {t}" for t, _ in node.get_topic_names_and_types()
                          if t not in _OWN_TOPICS]
            return found
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def acquire(probe_s: float = 0.6, attempts: int = 40, rng: random.Random | None = None,
            candidates=None) -> DomainLease:
    """Take a free domain ID: the host-wide lock, then an empty graph (see the module doc).

    ``candidates`` (IDs in the order to try) defaults to 1..232 shuffled.  Raises DomainError
    after ``attempts`` IDs (each locked by another process or busy).
    """
    if candidates is None:
        rng = rng or random.Random(os.getpid() ^ time.monotonic_ns())
        ids = list(range(MIN_ID, MAX_ID + 1))
        rng.shuffle(ids)
    else:
        ids = [int(c) for c in candidates]
    busy: list[str] = []
    for domain_id in ids[:attempts]:
        lease = try_lock(domain_id)
        if lease is None:
            continue
        others = graph_others(domain_id, probe_s) if probe_s > 0 else []
        if not others:
            return lease
        lease.release()
        busy.append(f"{domain_id} ({others[0]})")
    raise DomainError(f"no free ROS domain ID among {attempts} tried (locked by other "
                      f"processes, or in use: {', '.join(busy[:5]) or 'none probed'})")
