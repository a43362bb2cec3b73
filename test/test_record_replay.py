"""`terra-ros record` (testbed -> bag) and `terra-ros replay` (bag -> real DDS on localhost)."""
from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from terra_ros.core import bagio, model
from terra_ros.core.config import config_to_dict, contract_config_dict, load_config
from terra_ros.core.testbed import simulate

REPO = Path(__file__).resolve().parents[1]
TERRA = [sys.executable, "-m", "terra_ros.cli"]
SMOOTH = str(REPO / "config" / "smooth_wheel.yaml")


def terra(args, env=None, timeout=120):
    return subprocess.run(TERRA + [str(a) for a in args], capture_output=True, text=True,
                          cwd=REPO, env=env, timeout=timeout)


# -- record ---------------------------------------------------------------------------------------
def test_record_writes_what_the_testbed_was_given(tmp_path):
    out = tmp_path / "rec"
    r = terra(["record", "--config", SMOOTH, "--load", 48, "--slip", 0.5, "--eta", 0.5,
               "--duration", 1.5, "--seed", 11, "--out", out])
    assert r.returncode == 0, r.stderr
    assert "simulated" in r.stderr                       # progress on stderr
    data = bagio.read_bag(out)
    cfg = load_config(SMOOTH).with_overrides(load_N=48, slip=0.5, eta=0.5, duration_s=1.5)
    cfg = replace(cfg, sensor=replace(cfg.sensor, enabled=True))
    assert data.truth["simulation"] == yaml.safe_load(yaml.safe_dump(config_to_dict(cfg)))
    assert data.truth["seed"] == 11
    assert yaml.safe_load(data.config_yaml) == yaml.safe_load(bagio.dump_yaml(contract_config_dict(cfg)))
    ref = simulate(cfg, duration_s=1.5, seed=11)
    assert len(data) == len(ref)
    for f in bagio.MEASUREMENT_FIELDS:   # record streams 1 s blocks: angle sums round differently
        np.testing.assert_allclose(getattr(data, f), getattr(ref, f), rtol=1e-12, atol=1e-12, err_msg=f)
    steady = ref.t_s >= 0.75
    assert data.truth["amplitude_Pa"] == pytest.approx(float(np.mean(ref.amplitude_Pa[steady])))
    assert data.truth["omega_rad_s"] == pytest.approx(model.oscillation_frequency(cfg, 0.5))
    np.testing.assert_allclose(data.truth_samples["amplitude_Pa"], ref.amplitude_Pa, rtol=1e-12)


def test_record_refuses_to_overwrite_without_force(tmp_path):
    out = tmp_path / "rec"
    assert terra(["record", "--config", SMOOTH, "--duration", 0.5, "--out", out]).returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    r = terra(["record", "--config", SMOOTH, "--duration", 0.3, "--out", out])
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "exists already" in r.stderr
    assert "Traceback" not in r.stderr
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    r = terra(["record", "--config", SMOOTH, "--duration", 0.3, "--out", out, "--force"])
    assert r.returncode == 0, r.stderr
    assert len(bagio.read_bag(out)) == 300


def test_record_slip_steps_soil_override_and_log_rate(tmp_path):
    out = tmp_path / "steps"
    r = terra(["record", "--config", SMOOTH, "--slip-steps", "0.3,0.6", "--step-every", 1.0,
               "--settle", 0.5, "--soil", "kphi_prime=55,phi_deg=33,K_m=0.02",
               "--log-rate", 250, "--undeclared-dynamic", "--no-sensor", "--out", out])
    assert r.returncode == 0, r.stderr
    data = bagio.read_bag(out)
    declared = yaml.safe_load(data.config_yaml)
    assert declared["dynamic"]["enabled"] is False and declared["sensor"]["filtered"] is False
    assert data.truth["simulation"]["dynamic"]["enabled"] is True          # simulated anyway
    assert data.truth["simulation"]["sensor"]["enabled"] is False
    preset = load_config(SMOOTH)
    sim_soil = data.truth["simulation"]["soil"]
    assert (sim_soil["kphi_prime"], sim_soil["phi_deg"], sim_soil["K_m"]) == (55.0, 33.0, 0.02)
    assert data.config.soil == preset.soil                       # declared prior: the preset's
    assert data.config.run.sample_rate_Hz == 250.0
    assert data.sample_rate_Hz == pytest.approx(250.0)
    assert data.t_s[0] == pytest.approx(0.5)                      # settle dropped
    assert data.t_s[-1] == pytest.approx(2.5 - 0.004)
    r_w = data.wheel_speed_rad_s * preset.wheel.radius_m
    slip = 1.0 - data.carriage_speed_m_s / r_w
    assert np.allclose(slip[data.t_s < 1.5], 0.3) and np.allclose(slip[data.t_s >= 1.5], 0.6)
    means = data.truth["steady_state"]
    assert [m["slip"] for m in means] == [0.3, 0.6]
    sim_cfg = preset.with_overrides(slip=0.6)
    assert means[1]["omega_rad_s"] == pytest.approx(model.oscillation_frequency(sim_cfg, 0.6))
    assert declared["run"]["slip_schedule"] == [[0.0, 0.3], [1.5, 0.6]]


@pytest.mark.parametrize("args,needle", [
    (["--soil", "nonsense=3"], "unknown soil parameter 'nonsense'"),
    (["--slip-steps", "0.3,1.2", "--step-every", 1], "slip 1.2"),
    (["--log-rate", 300], "--log-rate 300"),
    (["--slip", 1.5], "run.slip"),
])
def test_record_bad_arguments_one_line(tmp_path, args, needle):
    from cli_inproc import run_cli      # ends before any work: no process of its own needed
    out = tmp_path / "x"
    r = run_cli(["record", "--config", SMOOTH, "--duration", 0.2, "--out", out, *args])
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert needle in r.stderr and r.stderr.strip().count("\n") == 0, r.stderr
    assert not out.exists()


# -- replay over DDS -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def short_bag(tmp_path_factory):
    cfg = load_config(SMOOTH).with_overrides(load_N=15.0, slip=0.5)
    cfg = replace(cfg, sensor=replace(cfg.sensor, enabled=True))
    block = simulate(cfg, duration_s=2.0, seed=5)
    out = tmp_path_factory.mktemp("replay") / "b2s"
    bagio.write_bag(out, block, contract_config_dict(cfg), truth={"note": "test"},
                    start_ns=1_700_000_000_000_000_000)
    return out


class Listener:
    """rclpy subscriber (own context) for the contract topics; /testbed/config subscribed late."""

    def __init__(self, late_config=True):
        import rclpy
        from geometry_msgs.msg import PointStamped, TwistStamped, WrenchStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String

        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("replay_listener", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.lock = threading.Lock()
        self.got = {t: [] for t in bagio.MEASUREMENT_TOPICS}
        self.arrivals = []
        self.config = []
        self.clock = []
        qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
        self._latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                   durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._String = String
        self.config_sub = None
        self.late_config = late_config

        def stamp(m):
            return m.header.stamp.sec * 10**9 + m.header.stamp.nanosec

        def on(topic, value):
            def cb(m, info):
                with self.lock:
                    self.got[topic].append((stamp(m), value(m)))
                    if topic == bagio.WRENCH:
                        # when the replayer published it (writer's timestamp, this host's clock):
                        # independent of how fast this Python listener drains its queue
                        self.arrivals.append(info["source_timestamp"] * 1e-9)
                        if self.config_sub is None:
                            self._subscribe_config()   # late joiner: transient-local must deliver
            return cb

        self.node.create_subscription(WrenchStamped, bagio.WRENCH, on(bagio.WRENCH, lambda m: (
            m.wrench.force.x, m.wrench.force.z, m.wrench.torque.y)), qos)
        self.node.create_subscription(PointStamped, bagio.SINKAGE, on(bagio.SINKAGE, lambda m: m.point.z), qos)
        self.node.create_subscription(JointState, bagio.JOINTS, on(bagio.JOINTS, lambda m: (
            m.position[0], m.velocity[0])), qos)
        self.node.create_subscription(TwistStamped, bagio.CARRIAGE, on(bagio.CARRIAGE,
                                                                       lambda m: m.twist.linear.x), qos)
        self.node.create_subscription(Clock, "/clock", lambda m: self.clock.append(
            m.clock.sec * 10**9 + m.clock.nanosec), 100)
        if not late_config:
            self._subscribe_config()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _subscribe_config(self):
        self.config_sub = self.node.create_subscription(
            self._String, bagio.CONFIG, lambda m: self.config.append(m.data), self._latched)

    def _spin(self):
        while not self.stop.is_set():
            self.ex.spin_once(timeout_sec=0.05)

    def wait(self, cond, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            time.sleep(0.05)
        return cond()

    def close(self):
        self.stop.set()
        self.thread.join(timeout=5)
        self.ex.shutdown()
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.ctx)


@pytest.fixture
def listener(ros_domain):
    lst = Listener()
    yield lst
    lst.close()


def test_replay_delivers_every_message_with_timing_and_clock(short_bag, listener, ros_env):
    data = bagio.read_bag(short_bag)
    n = len(data)
    proc = subprocess.Popen(TERRA + ["replay", str(short_bag), "--clock", "--wait-for-subscribers", "1"],
                            cwd=REPO, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    assert listener.wait(lambda: all(len(v) >= n for v in listener.got.values()) and listener.config, 10)
    with listener.lock:
        got = {t: list(v) for t, v in listener.got.items()}
        arrivals = list(listener.arrivals)
    for t, rows in got.items():
        assert len(rows) == n, t
        assert np.array_equal(np.array([s for s, _ in rows]), data.stamp_ns), t   # stamps preserved
    w = np.array([v for _, v in got[bagio.WRENCH]])
    assert np.array_equal(w[:, 0], data.drawbar_pull_N) and np.array_equal(w[:, 1], data.normal_force_N)
    assert np.array_equal(np.array([v for _, v in got[bagio.SINKAGE]]), data.sinkage_m)
    # /testbed/config reached a subscriber created after the data started (transient-local)
    assert listener.config[0] == data.config_yaml
    span = arrivals[-1] - arrivals[0]
    bag_span = (data.stamp_ns[-1] - data.stamp_ns[0]) * 1e-9
    assert 0.75 * bag_span <= span <= 2.0 * bag_span, span
    # arrivals follow the bag time (no burst at the end): halfway in bag time ~ halfway in wall time
    mid = arrivals[n // 2] - arrivals[0]
    assert abs(mid - 0.5 * bag_span) < 0.5, mid
    clock = np.array(listener.clock)
    assert len(clock) >= 20                                       # ~100 Hz while playing
    assert np.all(np.diff(clock) >= 0)
    assert clock[0] >= data.stamp_ns[0] and clock[-1] == data.stamp_ns[-1]


def test_replay_rate_scales_timing(short_bag, listener, ros_env):
    n = len(bagio.read_bag(short_bag))
    r = subprocess.run(TERRA + ["replay", str(short_bag), "--rate", "4", "--wait-for-subscribers", "1",
                                "--no-sim", "--quiet"],
                       cwd=REPO, env=ros_env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    # a Python listener may fall behind 16 000 messages/s: timing is read from the publish
    # (source) timestamps of what arrived, which must cover the bag from start to end
    listener.wait(lambda: len(listener.got[bagio.WRENCH]) >= n, 10)
    with listener.lock:
        stamps = [s for s, _ in listener.got[bagio.WRENCH]]
        pub = list(listener.arrivals)
    assert len(stamps) >= n // 2
    bag_span = (stamps[-1] - stamps[0]) * 1e-9
    assert bag_span > 1.8
    span = pub[-1] - pub[0]
    assert 0.5 * bag_span / 4 < span < 2.0 * bag_span / 4, span      # rate 4


def test_replay_ctrl_c_exits_cleanly(short_bag, ros_env, listener):
    proc = subprocess.Popen(TERRA + ["replay", str(short_bag), "--loop", "--wait-for-subscribers", "1"],
                            cwd=REPO, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert listener.wait(lambda: len(listener.got[bagio.WRENCH]) > 100, 30)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode in (0, 130), err
    assert "Traceback" not in err
    assert "interrupted" in err


def test_replay_bad_bag_one_line(tmp_path, ros_env):
    r = subprocess.run(TERRA + ["replay", str(tmp_path / "nothing")], cwd=REPO, env=ros_env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip() == f"terra-ros: error: bag not found: {tmp_path / 'nothing'}"


def test_replay_unknown_topic_one_line(short_bag, ros_env):
    r = subprocess.run(TERRA + ["replay", str(short_bag), "--topics", "/nope"], cwd=REPO, env=ros_env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip() == f"terra-ros: error: {short_bag}: no topic /nope in the bag"
