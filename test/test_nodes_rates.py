"""Rates that standard tools see (issue 10 item 4): a best-effort, depth-5 subscriber (what
`ros2 topic hz` uses) receives at least 95 % of wheel_sim's 1 kHz wheel/wrench.

What the pacing costs in CPU is measured by benchmarks/bench_pacing.py, not here.  On a
machine loaded beyond 1.5 runnable processes per CPU no pacing lets a subscriber that gets
no CPU keep up: there the test reports the share it measured and the load, and skips.
"""
from __future__ import annotations

import os
import time

import pytest

from terra_ros.nodes import msgs
from terra_ros.nodes.monitor import RateCounter, local_env, share_received, start_node, stop_process

SECONDS = 4.0
MAX_LOAD_PER_CPU = 1.5


def test_depth5_best_effort_subscriber_gets_95_percent(ros_domain, tmp_path):
    c = RateCounter(ros_domain)
    sim = start_node("wheel_sim", {"sensor_noise": True}, local_env(ros_domain),
                     log=open(tmp_path / "wheel_sim.log", "w"))
    try:
        end = time.monotonic() + 90
        while not c.node.count_publishers(msgs.WRENCH_TOPIC) and time.monotonic() < end:
            time.sleep(0.1)
        assert c.node.count_publishers(msgs.WRENCH_TOPIC) == 1, "wheel_sim never came up"
        time.sleep(2.0)                                  # past the start-up (imports, matching)
        load0 = os.getloadavg()[0]
        c.counting = True
        time.sleep(SECONDS)
        c.counting = False
        load = max(load0, os.getloadavg()[0]) / os.cpu_count()
        share, got, published = share_received(c.stamps)
        print(f"depth-5 best-effort subscriber: {got} of {published} samples "
              f"({100 * share:.1f} %), load {load:.2f} per CPU")
        assert published >= 0.5 * 1000 * SECONDS, f"the simulator published only {published}"
        if share < 0.95 and load > MAX_LOAD_PER_CPU:
            pytest.skip(f"{100 * share:.1f} % received at load {load:.2f} per CPU "
                        f"(> {MAX_LOAD_PER_CPU}): the subscriber got no CPU")
        assert share >= 0.95, f"{got} of {published} samples ({100 * share:.1f} %)"
        assert sim.poll() is None
    finally:
        stop_process(sim)
        c.close()
