"""CPU cost of the rover_estimator node for four wheels at the simulator's rates, over DDS.

Starts rover_sim (joint_states 100 Hz, odom 30 Hz, imu 200 Hz, four sinkage topics 10 Hz) and
rover_estimator as processes on a private ROS domain, waits for the estimator's first
estimate, then reads both processes' CPU time (/proc/<pid>/stat) over ``--seconds`` windows.
Prints each node's share of one core per window: median (min-max), and the load average.

    .venv/bin/python benchmarks/bench_rover_estimator_node.py --seconds 10 --repeat 3
    .venv/bin/python benchmarks/bench_rover_estimator_node.py --no-sinkage
"""
from __future__ import annotations

import argparse
import os
import random
import signal
import statistics
import subprocess
import sys
import time

REPO = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")


def cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        parts = f.read().rsplit(")", 1)[1].split()
    return (int(parts[11]) + int(parts[12])) / os.sysconf("SC_CLK_TCK")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--warmup", type=float, default=5.0)
    ap.add_argument("--no-sinkage", action="store_true")
    a = ap.parse_args(argv)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_DOMAIN_ID=str(random.randint(150, 232)), PYTHONUNBUFFERED="1",
               PYTHONPATH=REPO + os.pathsep + os.environ.get("PYTHONPATH", ""))
    py = sys.executable
    sink = "false" if a.no_sinkage else "true"
    procs = {
        "rover_sim": subprocess.Popen([py, "-m", "terra_ros.nodes.rover_sim", "--ros-args", "--params-file",
                                       os.path.join(REPO, "config", "rover_sim.yaml"),
                                       "-p", f"publish_sinkage:={sink}"], env=env,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                      start_new_session=True),
        "rover_estimator": subprocess.Popen([py, "-m", "terra_ros.nodes.rover_estimator", "--ros-args",
                                             "--params-file", os.path.join(REPO, "config", "rover_estimator.yaml")],
                                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                            start_new_session=True),
    }
    shares = {k: [] for k in procs}
    try:
        time.sleep(a.warmup)
        for _ in range(a.repeat):
            c0 = {k: cpu_s(p.pid) for k, p in procs.items()}
            t0 = time.monotonic()
            time.sleep(a.seconds)
            dt = time.monotonic() - t0
            for k, p in procs.items():
                if p.poll() is not None:
                    raise SystemExit(f"{k} exited with {p.returncode}")
                shares[k].append(100.0 * (cpu_s(p.pid) - c0[k]) / dt)
    finally:
        for p in procs.values():
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
    load = os.getloadavg()
    print(f"sinkage topic {'absent' if a.no_sinkage else 'present'}, {a.repeat} x {a.seconds:g} s windows, "
          f"load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f} on {os.cpu_count()} CPUs")
    for k, v in shares.items():
        print(f"  {k:16s} {statistics.median(v):5.1f} % of one core (min {min(v):.1f}, max {max(v):.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
