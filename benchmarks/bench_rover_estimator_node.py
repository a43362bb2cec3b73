"""CPU cost of the rover_estimator node for four wheels at the simulator's rates, over DDS.

Starts rover_sim (joint_states 100 Hz, odom 30 Hz, imu 200 Hz, four sinkage topics 10 Hz) and
rover_estimator as processes on a private ROS domain, waits for the estimator's first
estimate, then reads both processes' CPU time (/proc/<pid>/stat) over ``--seconds`` windows.
Prints each node's share of one core per window: median (min-max), and the load average.

    .venv/bin/python benchmarks/bench_rover_estimator_node.py --seconds 10 --repeat 3
    .venv/bin/python benchmarks/bench_rover_estimator_node.py --no-sinkage
    .venv/bin/python benchmarks/bench_rover_estimator_node.py --accuracy --no-sinkage   # + k'phi, slips
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

REPO = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, REPO)

from terra_ros.nodes import domains, launch_yaml  # noqa: E402
from terra_ros.nodes.childproc import die_with_parent  # noqa: E402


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
    ap.add_argument("--accuracy", action="store_true",
                    help="also listen: k'phi and the slips at the end against /sim/truth (soil k'phi "
                         "from --kphi-prime, the estimator's prior 30 %% below it, phi +4 deg, K +40 %%)")
    ap.add_argument("--kphi-prime", type=float, default=97.0)
    a = ap.parse_args(argv)
    lease = domains.acquire()            # held until this process ends
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_DOMAIN_ID=str(lease.domain_id), PYTHONUNBUFFERED="1",
               PYTHONPATH=REPO + os.pathsep + os.environ.get("PYTHONPATH", ""))
    py = sys.executable
    sink = "false" if a.no_sinkage else "true"
    soil = ["-p", f"kphi_prime:={a.kphi_prime}", "-p", "phi_deg:=31.0", "-p", "K_m:=0.021"] if a.accuracy else []
    prior = (["-p", f"prior_kphi_prime:={0.7 * a.kphi_prime}", "-p", "prior_phi_deg:=35.0",
              "-p", "prior_K_m:=0.0294"] if a.accuracy else [])
    procs = {
        "rover_sim": subprocess.Popen([py, "-m", "terra_ros.nodes.rover_sim", "--ros-args", "--params-file",
                                       os.path.join(REPO, "config", "rover_sim.yaml"),
                                       "-p", f"publish_sinkage:={sink}", *soil], env=env,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                      start_new_session=True, preexec_fn=die_with_parent),
        "rover_estimator": subprocess.Popen([py, "-m", "terra_ros.nodes.rover_estimator", "--ros-args",
                                             "--params-file", os.path.join(REPO, "config", "rover_estimator.yaml"),
                                             *prior],
                                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                            start_new_session=True, preexec_fn=die_with_parent),
    }
    shares = {k: [] for k in procs}
    listener = Listener(env["ROS_DOMAIN_ID"]) if a.accuracy else None
    try:
        _wait(a.warmup, listener)
        for _ in range(a.repeat):
            c0 = {k: cpu_s(p.pid) for k, p in procs.items()}
            t0 = time.monotonic()
            _wait(a.seconds, listener)
            dt = time.monotonic() - t0
            for k, p in procs.items():
                if p.poll() is not None:
                    raise SystemExit(f"{k} exited with {p.returncode}")
                shares[k].append(100.0 * (cpu_s(p.pid) - c0[k]) / dt)
    finally:
        if listener is not None:
            listener.close()
        launch_yaml.stop(list(procs.values()), timeout=10)
    load = os.getloadavg()
    print(f"sinkage topic {'absent' if a.no_sinkage else 'present'}, {a.repeat} x {a.seconds:g} s windows, "
          f"load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f} on {os.cpu_count()} CPUs")
    for k, v in shares.items():
        print(f"  {k:16s} {statistics.median(v):5.1f} % of one core (min {min(v):.1f}, max {max(v):.1f})")
    if listener is not None:
        listener.report(a.kphi_prime)
    return 0


def _wait(seconds: float, listener) -> None:
    if listener is None:
        time.sleep(seconds)
        return
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        listener.spin(min(0.1, end - time.monotonic()))


class Listener:
    """The estimator's outputs and /sim/truth, for --accuracy (in this process, over DDS)."""

    def __init__(self, domain: str):
        os.environ["ROS_DOMAIN_ID"] = domain
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        import rclpy
        import yaml
        from geometry_msgs.msg import Vector3Stamped
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import String
        self.rclpy = rclpy
        rclpy.init()
        self.node = rclpy.create_node("bench_rover_listener")
        self.soil, self.slip, self.truth = None, {}, None
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.node.create_subscription(String, "/sim/truth",
                                      lambda m: setattr(self, "truth", yaml.safe_load(m.data)), latched)
        self.node.create_subscription(Vector3Stamped, "/terra/estimate/kphi_prime",
                                      lambda m: setattr(self, "soil", (m.vector.x, m.vector.y, m.vector.z)), 10)
        for w in ("fl", "fr", "rl", "rr"):
            self.node.create_subscription(Vector3Stamped, f"/{w}/terra/estimate/slip",
                                          lambda m, w=w: self.slip.__setitem__(w, m.vector.x), 10)

    def spin(self, timeout: float) -> None:
        self.rclpy.spin_once(self.node, timeout_sec=max(timeout, 0.0))

    def report(self, kphi_true: float) -> None:
        if self.soil is None or self.truth is None:
            print("  accuracy: no estimate or no /sim/truth received")
            return
        v, sd, obs = self.soil
        err = max(abs(self.slip.get(w, float("nan")) - self.truth["slip"][w]) for w in self.truth["slip"])
        print(f"  accuracy at t = {self.truth['t_s']:.1f} s: k'phi {v:.1f} +- {sd:.1f} (truth {kphi_true:g}, "
              f"{100 * (v / kphi_true - 1):+.1f} %, {abs(v - kphi_true) / sd:.2f} sigma; posterior/prior "
              f"sigma {obs:.2f}), largest per-wheel slip error {err:.4f}")

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
