"""rover_sim and rover_estimator over real DDS: accuracy, per-wheel outputs, bad input.

One run of ~20 s: a soil that is not the file's (k'phi 97, phi 31, K 21 mm), the declared prior
off it (k'phi -30 %, phi +4 deg, K +40 %), climbing at front slip 0.35 with the sinkage topic.
From 14 s on the simulator injects faults: the rr joint leaves joint_states, the fr effort is
NaN, one odometry message jumps by 0.5 m/s.  The estimator must diagnose each, go on with the
other wheels and keep running.
"""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time

import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import Vector3Stamped  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import String  # noqa: E402

TRUTH = {"kphi_prime": 97.0, "phi_deg": 31.0, "K_m": 0.021}
FAULT_AT_S = 14.0


def _start(cmd, env):
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)


def _stop(proc):
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)
    return proc.stdout.read() if proc.stdout else ""


def test_rover_over_dds(ros_env, repo_root):
    py = sys.executable
    sim = _start([py, "-m", "terra_ros.nodes.rover_sim", "--ros-args",
                  "--params-file", str(repo_root / "config" / "rover_sim.yaml"),
                  "-p", f"kphi_prime:={TRUTH['kphi_prime']}", "-p", f"phi_deg:={TRUTH['phi_deg']}",
                  "-p", f"K_m:={TRUTH['K_m']}", "-p", "slip:=0.35", "-p", "seed:=5",
                  "-p", f"fault_after_s:={FAULT_AT_S}", "-p", "mute_wheels:=rr",
                  "-p", "nan_effort_wheels:=fr", "-p", "odom_jump_m_s:=0.5"], ros_env)
    est = _start([py, "-m", "terra_ros.nodes.rover_estimator", "--ros-args",
                  "--params-file", str(repo_root / "config" / "rover_estimator.yaml"),
                  "-p", f"prior_kphi_prime:={TRUTH['kphi_prime'] * 0.7}",
                  "-p", f"prior_phi_deg:={TRUTH['phi_deg'] + 4}",
                  "-p", f"prior_K_m:={TRUTH['K_m'] * 1.4}"], ros_env)
    os.environ["ROS_DOMAIN_ID"] = ros_env["ROS_DOMAIN_ID"]
    rclpy.init()
    node = rclpy.create_node("rover_dds_test")
    got: dict = {"soil": [], "slip": {}, "margin": {}, "diag": [], "truth": None}
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(String, "/sim/truth", lambda m: got.__setitem__("truth", yaml.safe_load(m.data)),
                             latched)
    node.create_subscription(Vector3Stamped, "/terra/estimate/kphi_prime",
                             lambda m: got["soil"].append((time.monotonic(), m.vector.x, m.vector.y, m.vector.z)), 10)
    for w in ("fl", "fr", "rl", "rr"):
        node.create_subscription(Vector3Stamped, f"/{w}/terra/estimate/slip",
                                 lambda m, w=w: got["slip"].__setitem__(w, (time.monotonic(), m.vector.x)), 10)
        node.create_subscription(Vector3Stamped, f"/{w}/terra/estimate/traction_margin_N",
                                 lambda m, w=w: got["margin"].__setitem__(w, (m.vector.x, m.vector.y)), 10)
    node.create_subscription(DiagnosticArray, "/diagnostics",
                             lambda m: got["diag"].append((time.monotonic(), m)), 10)
    t0 = time.monotonic()
    checked_accuracy = False
    try:
        while time.monotonic() - t0 < 60:
            rclpy.spin_once(node, timeout_sec=0.1)
            assert sim.poll() is None and est.poll() is None, "a node exited"
            tr = got["truth"]
            if not checked_accuracy and tr and tr["t_s"] > FAULT_AT_S - 1.5 and got["soil"]:
                # before the faults: the soil and each wheel's slip
                _, v, sd, obs = got["soil"][-1]
                assert abs(v / TRUTH["kphi_prime"] - 1) < 0.15, v
                assert abs(v - TRUTH["kphi_prime"]) < 2 * sd, (v, sd)
                assert 0 < obs < 0.5, got["soil"][-12:]
                for w in ("fl", "fr", "rl", "rr"):
                    assert abs(got["slip"][w][1] - tr["slip"][w]) < 0.02, (w, got["slip"][w], tr["slip"][w])
                    assert got["margin"][w][0] > 0 and got["margin"][w][1] > 0
                assert tr["simulation"]["soil"]["kphi_prime"] == TRUTH["kphi_prime"]
                checked_accuracy = True
            if tr and tr["t_s"] > FAULT_AT_S + 4.0:
                break
        assert checked_accuracy, f"no estimate before the faults (truth {got['truth'] and got['truth']['t_s']})"
        # after the faults: each diagnosed, the other wheels still estimated
        late = [m for t, m in got["diag"] if t > time.monotonic() - 2.5]
        assert late, "no /diagnostics after the faults"
        status = {s.name.rsplit("/", 1)[-1]: s for s in late[-1].status}
        assert set(status) == {"fl", "fr", "rl", "rr", "soil"}
        assert status["rr"].level == b"\x03" and "no joint state" in status["rr"].message
        assert status["fr"].level == b"\x01" and "effort" in status["fr"].message
        assert status["fl"].level == b"\x00" and status["rl"].level == b"\x00"
        msgs_ = " ".join(s.message for _, m in got["diag"] for s in m.status)
        assert "odometry jump" in msgs_
        now = time.monotonic()
        assert now - got["slip"]["fl"][0] < 2.0 and now - got["slip"]["rl"][0] < 2.0
        assert now - got["soil"][-1][0] < 2.0 and math.isfinite(got["soil"][-1][1])
        assert sim.poll() is None and est.poll() is None
    finally:
        node.destroy_node()
        rclpy.shutdown()
        out_sim, out_est = _stop(sim), _stop(est)
        print("rover_sim:", out_sim[-3000:], "\nrover_estimator:", out_est[-3000:])
    assert "Traceback" not in out_sim + out_est, out_sim + out_est


@pytest.mark.parametrize("node, params, line", [
    ("rover_sim", ["mute_wheels:=xx"], "rover_sim: error: mute_wheels: unknown wheel(s) xx"),
    ("rover_sim", ["slip:=0.99"], "rover_sim: error: drive.initial_slip must be in [0, 0.95)"),
    ("rover_estimator", ["prior_phi_deg:=95.0"], "rover_estimator: error: soil.phi_deg must be in (0, 90)"),
    ("rover_estimator", ["config:=nope.yaml"], "rover_estimator: error: config file not found: nope.yaml"),
])
def test_impossible_rover_start_is_one_line(node, params, line, ros_env):
    cmd = [sys.executable, "-m", f"terra_ros.nodes.{node}", "--ros-args"]
    for p in params:
        cmd += ["-p", p]
    r = subprocess.run(cmd, env=ros_env, capture_output=True, text=True, timeout=60)
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith(line), r.stderr


def test_rover_launch_file_starts_both_nodes_with_their_params(ros_env, repo_root):
    """launch/rover.launch.yaml read by `terra-ros launch --print` (no DDS): both nodes, the
    params files it names exist, and with_sinkage reaches the simulator."""
    r = subprocess.run([sys.executable, "-m", "terra_ros.cli", "launch", str(repo_root / "launch" / "rover.launch.yaml"),
                        "with_sinkage:=false", "namespace:=r1", "--print"], env=ros_env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    lines = [x for x in r.stdout.splitlines() if x and not x.startswith("#")]
    assert len(lines) == 2
    sim, est = lines
    assert "rover_sim" in sim and "publish_sinkage:=false" in sim and "__ns:=/r1" in sim
    assert "rover_estimator" in est and "__ns:=/r1" in est
    for cmd in lines:
        params = cmd.split("--params-file ")[1].split()[0]
        assert os.path.isfile(params) and yaml.safe_load(open(params))["/**"]["ros__parameters"]
