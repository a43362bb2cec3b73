"""Test-wide settings: DDS stays on this machine, each test gets its own ROS domain."""
from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import pytest

# A suite started in the background of a non-interactive shell (`cmd &`) inherits SIGINT
# ignored, and so would every node and command it starts: the Ctrl-C tests need the default.
signal.signal(signal.SIGINT, signal.default_int_handler)

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

# Never talk DDS beyond loopback, in this process and every child it starts.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")


def _take_domain(probe_s: float = 0.6):
    """A domain no other process holds and no participant uses (terra_ros.nodes.domains)."""
    from terra_ros.nodes import domains
    return domains.acquire(probe_s=probe_s)


# The session's default domain (for code that reads ROS_DOMAIN_ID without the fixture): held
# for the whole run, released by the kernel when pytest exits.
try:
    _SESSION_DOMAIN = _take_domain()
    os.environ["ROS_DOMAIN_ID"] = str(_SESSION_DOMAIN.domain_id)
except ImportError:          # no rclpy (a core-only install): only the non-DDS tests run
    _SESSION_DOMAIN = None


@pytest.fixture
def ros_domain(monkeypatch) -> int:
    """A ROS_DOMAIN_ID of this test's own (set in os.environ for child processes).

    Host-wide lock per ID plus an empty-graph probe: another test run, a demo or anyone's
    nodes on this host never share it.  Released when the test ends.
    """
    lease = _take_domain()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(lease.domain_id))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    try:
        yield lease.domain_id
    finally:
        lease.release()


@pytest.fixture
def ros_env(ros_domain) -> dict:
    """Environment for a child process that speaks DDS on this test's domain only."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(ros_domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO
