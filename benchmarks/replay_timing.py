#!/usr/bin/env python3
"""Replay timing accuracy over real DDS (localhost): publish time vs. bag time per message.

    ROS_DOMAIN_ID=77 .venv/bin/python benchmarks/replay_timing.py [--seconds 10] [--rate 1]

A 1 kHz contract bag is replayed by `terra-ros replay` in a child process; this process
subscribes to all four measurement topics and reads each message's DDS source timestamp
(when the replayer published it), so a slow listener does not distort the figures.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", "77")

from terra_ros.core import bagio  # noqa: E402
from terra_ros.core.config import contract_config_dict, load_config  # noqa: E402
from terra_ros.core.testbed import simulate  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=1.0)
    args = ap.parse_args()
    import rclpy
    from geometry_msgs.msg import PointStamped, TwistStamped, WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    cfg = load_config(REPO / "config" / "smooth_wheel.yaml")
    cfg = replace(cfg, sensor=replace(cfg.sensor, enabled=True))
    block = simulate(cfg, duration_s=args.seconds, seed=2)
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "timing"
        bagio.write_bag(bag, block, contract_config_dict(cfg))
        stamps = bagio.read_bag(bag).stamp_ns
        rclpy.init()
        node = rclpy.create_node("replay_timing")
        rows = {t: [] for t in bagio.MEASUREMENT_TOPICS}
        qos = QoSProfile(depth=20000, reliability=ReliabilityPolicy.RELIABLE)
        for topic, typ in zip(bagio.MEASUREMENT_TOPICS, (WrenchStamped, PointStamped, JointState, TwistStamped)):
            node.create_subscription(typ, topic, lambda m, info, t=topic: rows[t].append(
                (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, info["source_timestamp"])), qos)
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        stop = threading.Event()
        th = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.05) for _ in iter(stop.is_set, True)],
                              daemon=True)
        th.start()
        r = subprocess.run([sys.executable, "-m", "terra_ros.cli", "replay", str(bag), "--rate", str(args.rate),
                            "--wait-for-subscribers", "1"], cwd=REPO, capture_output=True, text=True)
        end = time.monotonic() + 10
        while time.monotonic() < end and min(len(v) for v in rows.values()) < len(stamps):
            time.sleep(0.1)
        stop.set()
        th.join(timeout=5)
        node.destroy_node()
        rclpy.shutdown()
    print(r.stderr.strip().splitlines()[-1] if r.stderr.strip() else "(no replay output)")
    for topic, got in rows.items():
        print(f"{topic}: received {len(got)} of {len(stamps)}")
    got = np.array(rows[bagio.WRENCH], dtype=np.int64)
    if len(got) < 2:
        return 1
    bag_t = (got[:, 0] - got[0, 0]) * 1e-9 / args.rate
    pub_t = (got[:, 1] - got[0, 1]) * 1e-9
    err = pub_t - bag_t
    err -= np.median(err)
    span = pub_t[-1]
    print(f"bag span {bag_t[-1]:.3f} s at rate {args.rate:g}, publish span {span:.3f} s "
          f"({100 * (span / bag_t[-1] - 1):+.2f} %)")
    a = np.abs(err) * 1e3
    print(f"publish-time error vs bag time (median-centred): median {np.median(a):.2f} ms, "
          f"p99 {np.percentile(a, 99):.2f} ms, max {a.max():.2f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
