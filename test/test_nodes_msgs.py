"""Message <-> core conversions and stamp pairing of the ROS shell (no DDS needed)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from terra_ros.core.config import load_config
from terra_ros.core.estimator import Sample
from terra_ros.core.testbed import VirtualTestbed
from terra_ros.nodes import msgs, resolve_config, wants_help


def test_stamp_round_trip():
    for ns in (0, 1, 999_999_999, 1_000_000_000, 1_797_061_292_477_656_055):
        assert msgs.stamp_to_ns(msgs.ns_to_stamp(ns)) == ns
    st = msgs.ns_to_stamp(2_500_000_001)
    assert (st.sec, st.nanosec) == (2, 500_000_001)


def test_block_messages_follow_the_contract(repo_root):
    cfg = load_config(repo_root / "config" / "smooth_wheel.yaml").with_overrides(slip=0.5)
    blk = VirtualTestbed(cfg, seed=0).advance(5)
    stamps = [1_000_000 * k for k in range(5)]
    out = msgs.block_msgs(blk, stamps)
    assert len(out) == 5
    for k, (w, s, j, c) in enumerate(out):
        # identical header stamps on the four topics, frames as CONTRACT.md says
        assert {msgs.stamp_to_ns(m.header.stamp) for m in (w, s, j, c)} == {stamps[k]}
        assert (w.header.frame_id, s.header.frame_id, c.header.frame_id) == ("wheel", "wheel", "testbed")
        assert list(j.name) == ["wheel"]
        v = msgs.sample_values(w, s, j, c)
        assert v["sinkage_m"] == blk.sinkage_m[k] and v["drawbar_pull_N"] == blk.drawbar_pull_N[k]
        assert v["normal_force_N"] == blk.normal_force_N[k] and v["torque_Nm"] == blk.torque_Nm[k]
        assert v["wheel_angle_rad"] == blk.wheel_angle_rad[k]
        assert v["wheel_speed_rad_s"] == blk.wheel_speed_rad_s[k]
        assert v["carriage_speed_m_s"] == blk.carriage_speed_m_s[k]
        # the fields are exactly the core's Sample fields after t_s
        Sample(0.0, **v)
    # the carriage moves at V = (1 - i) omega_w r (Eq. 3.17)
    assert out[0][3].twist.linear.x == pytest.approx(0.5 * 0.91 * 0.1)


def test_joint_state_read_by_name_and_malformed_is_an_error():
    w, s, j, c = msgs.measurement_msgs(5, 0.005, 1.0, 15.0, 0.5, 0.3, 0.91, 0.05)
    j.name = ["caster", "wheel"]
    j.position = [9.0, 0.3]
    j.velocity = [9.0, 0.91]
    assert msgs.joint_values(j) == (0.3, 0.91)
    j.name = ["caster"]
    with pytest.raises(msgs.MessageError, match="no joint named 'wheel'"):
        msgs.sample_values(w, s, j, c)
    j.name = ["wheel"]
    j.velocity = []
    with pytest.raises(msgs.MessageError, match="lacks position or velocity"):
        msgs.joint_values(j)


def test_pairer_pairs_by_identical_stamp_in_any_arrival_order():
    p = msgs.StampPairer(max_pending=10)
    rng = np.random.default_rng(3)
    complete = []
    for stamp in range(100, 110):
        order = rng.permutation(4)
        for slot in order:
            r = p.add(int(slot), stamp, (stamp, int(slot)))
            if r is not None:
                complete.append(r)
    assert [r[0][0] for r in complete] == list(range(100, 110))
    assert all([m[1] for m in r] == [0, 1, 2, 3] for r in complete)
    assert p.dropped == 0 and not p.pending


def test_pairer_is_bounded_and_reports_what_was_missing():
    p = msgs.StampPairer(max_pending=5, stale_ns=1000)
    for slot in range(4):
        p.add(slot, 0, "m")
    for stamp in range(1, 21):                   # then the sinkage topic stops
        for slot in (0, 2, 3):
            assert p.add(slot, stamp, "m") is None
    assert len(p.pending) == 5
    assert p.dropped == 15
    assert p.missing[msgs.SINKAGE_TOPIC] == 15 and p.missing[msgs.WRENCH_TOPIC] == 0


def test_pairer_counts_partial_stamps_before_the_first_complete_one_apart():
    p = msgs.StampPairer(max_pending=100, stale_ns=10)
    for stamp in range(5):                       # the wrench subscription matched first
        p.add(0, stamp, "early")
    for stamp in range(5, 30):
        for slot in range(4):
            p.add(slot, stamp, "m")
    assert p.startup_dropped == 5 and p.dropped == 0


def test_pairer_drops_stale_and_forgets_the_old_run_on_a_backwards_jump():
    p = msgs.StampPairer(max_pending=100, stale_ns=10)
    for slot in range(4):
        p.add(slot, 1, "first")
    p.add(0, 5, "lost")                          # only one part of stamp 5 ever arrives
    for slot in range(4):
        p.add(slot, 100, "x")
    assert 5 not in p.pending and p.dropped == 1
    p.add(1, 200, "old run")                     # incomplete, newer than what follows
    for slot in range(4):
        r = p.add(slot, 3, "restart")            # a bag restarting at an earlier stamp
    assert r is not None and 200 not in p.pending and p.dropped == 2


def test_estimate_and_diagnostic_messages():
    st = msgs.ns_to_stamp(42)
    v = msgs.value_msg(st, 80.5, 1.5)
    assert (v.vector.x, v.vector.y, v.vector.z) == (80.5, 1.5, 0.0)
    w = msgs.channels_wrench(st, {"drawbar_pull_N": 1.0, "normal_force_N": 15.0, "torque_Nm": 0.4})
    assert (w.wrench.force.x, w.wrench.force.z, w.wrench.torque.y) == (1.0, 15.0, 0.4)
    assert math.isnan(msgs.channels_wrench(st, {}).wrench.force.x)
    assert msgs.channels_sinkage(st, {"sinkage_m": 0.006}).point.z == 0.006
    arr = msgs.diagnostic_array(st, "terra_ros/estimator", "WARN", "no data for 2.1 s", {"resets": 1})
    (status,) = arr.status
    assert msgs.level_name(status.level) == "WARN" and status.message == "no data for 2.1 s"
    assert [(kv.key, kv.value) for kv in status.values] == [("resets", "1")]
    assert msgs.estimate_topic("kphi_prime") == "terra/estimate/kphi_prime"
    assert msgs.resolve(msgs.estimate_topic("kphi_prime"), "/fl") == "/fl/terra/estimate/kphi_prime"
    assert msgs.resolve(msgs.WRENCH_TOPIC, "/") == "/wheel/wrench"
    assert msgs.relative("/fl/wheel/sinkage", "/fl") == msgs.relative("/wheel/sinkage") == "wheel/sinkage"


def test_config_resolution_and_help_detection(repo_root, tmp_path):
    assert resolve_config("smooth_wheel.yaml").name == "smooth_wheel.yaml"
    assert resolve_config("grouser_16x10").name == "grouser_16x10.yaml"
    own = tmp_path / "mine.yaml"
    own.write_text("name: x\n")
    assert resolve_config(str(own)) == own
    with pytest.raises(FileNotFoundError, match="config file not found: nope.yaml"):
        resolve_config("nope.yaml")
    assert wants_help(["wheel_sim", "--help"])
    assert not wants_help(["wheel_sim", "--ros-args", "-p", "x:=1"])
    assert wants_help(["estimator", "--ros-args", "-p", "x:=1", "--", "-h"])
