"""Two hosts (issue 10 item 7): the simulator and the estimator in two network namespaces that
this test creates, joined by one veth pair in 198.18.0.0/15 (the benchmarking range, never
routed).  Discovery is limited to that link (ROS_STATIC_PEERS = the other end, SUBNET range);
the namespaces have no other interface but their own loopback and no route out, so nothing
leaves them.  Both namespaces are deleted at the end, however the test ends.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from terra_ros.nodes import domains
from terra_ros.nodes.monitor import node_command, stop_process

REPO = Path(__file__).resolve().parents[1]

WATCH = textwrap.dedent("""
    import json, sys, time
    from terra_ros.nodes.monitor import Monitor
    m = Monitor(int(sys.argv[1]))
    try:
        got = m.wait_for(lambda: len(m.estimates["kphi_prime"]) >= 20 and m.truth is not None
                         and m.latest("slip"), timeout=float(sys.argv[2]))
        d = m.diagnostics[-1] if m.diagnostics else {}
        k, s = m.latest("kphi_prime"), m.latest("slip")
        print(json.dumps({"ok": bool(got), "kphi": k and k[1], "slip": s and s[1],
                          "n": len(m.estimates["kphi_prime"]),
                          "truth_slip": (m.truth or {}).get("slip"),
                          "diag": d.get("message")}), flush=True)
    finally:
        m.close()
""")


def _ip(*args, check=True):
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30, check=check)


@pytest.fixture
def two_hosts():
    """(ns_a, ip_a, ns_b, ip_b): two network namespaces joined by a veth pair."""
    tag = f"{os.getpid() % 100000}"
    ns_a, ns_b = f"terra_a{tag}", f"terra_b{tag}"
    sub = os.getpid() % 250 + 1                       # 198.18.<sub>.0/30
    ip_a, ip_b = f"198.18.{sub}.1", f"198.18.{sub}.2"
    made = []
    try:
        r = _ip("netns", "add", ns_a, check=False)
        if r.returncode != 0:
            pytest.skip(f"network namespaces cannot be created here: {r.stderr.strip()}")
        made.append(ns_a)
        _ip("netns", "add", ns_b)
        made.append(ns_b)
        va, vb = f"tva{tag}", f"tvb{tag}"
        _ip("link", "add", va, "type", "veth", "peer", "name", vb)
        _ip("link", "set", va, "netns", ns_a)
        _ip("link", "set", vb, "netns", ns_b)
        for ns, dev, addr in ((ns_a, va, ip_a), (ns_b, vb, ip_b)):
            _ip("-n", ns, "addr", "add", f"{addr}/30", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up", "multicast", "on")
            _ip("-n", ns, "link", "set", "lo", "up")
            # multicast discovery, if any, goes over the link (there is no other route)
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)
        yield ns_a, ip_a, ns_b, ip_b
    finally:
        for ns in made:
            _ip("netns", "del", ns, check=False)
        left = _ip("netns", "list", check=False).stdout
        assert not any(ns in left for ns in made), f"namespaces left behind: {left}"


def test_simulator_and_estimator_on_two_hosts(two_hosts, ros_domain, tmp_path):
    ns_a, ip_a, ns_b, ip_b = two_hosts
    # what each namespace can reach: its /30 link and the multicast route, nothing else
    for ns in (ns_a, ns_b):
        routes = _ip("-n", ns, "route", "show").stdout.strip().splitlines()
        assert routes and all("198.18." in r or r.startswith("224.0.0.0/4") for r in routes), routes
        devs = [line.split(":")[1].strip().split("@")[0]
                for line in _ip("-n", ns, "-o", "link", "show").stdout.splitlines()]
        assert len(devs) == 2 and "lo" in devs, devs

    def env_for(peer):
        env = dict(os.environ)
        env.update(ROS_DOMAIN_ID=str(ros_domain), ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET",
                   ROS_STATIC_PEERS=peer, PYTHONUNBUFFERED="1",
                   PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        return env

    def in_ns(ns, cmd):
        return ["ip", "netns", "exec", ns, *cmd]

    logs = [open(tmp_path / n, "w") for n in ("wheel_sim.log", "estimator.log")]
    sim = est = None
    try:
        sim = subprocess.Popen(in_ns(ns_a, node_command("wheel_sim", {
            "slip": 0.4, "sensor_noise": True, "seed": 3, "prior_kphi_prime": 56.0})),
            env=env_for(ip_b), stdout=logs[0], stderr=subprocess.STDOUT, start_new_session=True)
        est = subprocess.Popen(in_ns(ns_b, node_command("estimator")), env=env_for(ip_a),
                               stdout=logs[1], stderr=subprocess.STDOUT, start_new_session=True)
        # nothing of it reaches this (the root) namespace on the same domain
        assert domains.graph_others(ros_domain, probe_s=3.0) == []
        watch = subprocess.run(in_ns(ns_b, [sys.executable, "-c", WATCH, str(ros_domain), "150"]),
                               env=env_for(ip_a), capture_output=True, text=True, timeout=240)
        out = json.loads(watch.stdout.strip().splitlines()[-1]) if watch.stdout.strip() else {}
        assert out.get("ok"), f"no estimates across the link: {out} {watch.stderr[-500:]}; " \
                              f"logs in {tmp_path}"
        assert out["truth_slip"] == 0.4                     # sim/truth crossed the link too
        assert abs(out["slip"] - 0.4) <= 0.02, out
        assert abs(out["kphi"] - 80.0) <= 0.15 * 80.0, out
        assert sim.poll() is None and est.poll() is None
    finally:
        for p in (sim, est):
            stop_process(p)
        for f in logs:
            f.close()
