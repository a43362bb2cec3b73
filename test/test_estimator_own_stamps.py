"""The estimator node on topics with their own clocks and rates (CONTRACT "Channels not
measured"): it interpolates the other topics at each wrench stamp as ``read_bag`` does, so
its estimate is the offline one.

* in-process: a real rclpy node handed the bag's serialized messages in the order and the
  50 ms polls a replay delivers them (its input thread stopped): the same samples as
  ``read_bag`` and the same final estimate; a topic that goes silent is named, the node
  keeps running and takes the samples again when it comes back;
* over DDS (``terra-ros replay`` into the node): the final k'phi and amplitude are those of
  ``terra-ros estimate --json`` on the bag, and two replays agree with each other.
"""
from __future__ import annotations

import json
import subprocess
from dataclasses import replace
import sys
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from terra_ros.core import bagio, synth  # noqa: E402
from terra_ros.core.estimator.offline import estimate_arrays  # noqa: E402
from terra_ros.nodes.monitor import estimate_error, stop_process  # noqa: E402

#: F/T at the base rate, the carriage on a clock 0.3 ms ahead, joint states at 1/20 of the
#: rate on a clock 2 ms ahead, sinkage at 1/10
OFFSETS = {bagio.CARRIAGE: 300_000, bagio.JOINTS: 2_000_000}
EVERY = {bagio.JOINTS: 20, bagio.SINKAGE: 10}
NAMES = ("kphi_prime", "amplitude_Pa")


def _own_clock_bag(path, duration_s=6.0, mode="all", nan_carriage=()):
    d = synth.SourceDraw("smooth", 80.0, 30.0, 0.025, 0.9, True, (-1, 1, 1), 0.4, 15.0, 11)
    cfg, blk = synth.simulate_source(d, duration_s=duration_s)
    if nan_carriage:                      # a few carriage messages NaN (a sensor glitch)
        v = np.array(blk.carriage_speed_m_s, float)
        v[list(nan_carriage)] = np.nan
        blk = replace(blk, carriage_speed_m_s=v)
    # without sinkage the source says so (channels:); undeclared, the node takes the topic
    # as absent only after sinkage_absent_s of wall time (docs/estimator.md)
    doc = synth.contract_document(cfg, d, channels=None if mode == "all" else
                                  synth.measured_in(mode))
    return synth.write_contract_bag(path, blk, doc, mode=mode, topic_offset_ns=OFFSETS,
                                    topic_every=EVERY)


def _polls(path, poll_ns=50_000_000):
    """The bag's measurement messages as a replay delivers them (log-time order), cut
    into 50 ms polls, per topic in MEASUREMENT_TOPICS order."""
    order = {t: k for k, t in enumerate(bagio.MEASUREMENT_TOPICS)}
    items = [(order[t], lt, raw) for t, _, lt, raw in bagio.iter_bag_messages(path) if t in order]
    polls, i = [], 0
    while i < len(items):
        lim = items[i][1] + poll_ns
        poll = [[], [], [], []]
        while i < len(items) and items[i][1] < lim:
            poll[items[i][0]].append(items[i][2])
            i += 1
        polls.append(poll)
    return polls


def _node(args=()):
    from terra_ros.nodes.estimator import EstimatorNode
    rclpy.init(args=["estimator", "--ros-args", *args])
    node = EstimatorNode()
    node._stop.set()                       # the test hands the node its polls
    node._poller.join(timeout=5)
    return node


@pytest.mark.parametrize("mode, nan", [("all", ()), ("no_sinkage", ()), ("torque_nan", ()),
                                       ("all", (1500, 3001, 4444))])
def test_the_node_gives_the_offline_samples_and_estimate(ros_domain, tmp_path, mode, nan):
    """Lower rates, shifted clocks; sinkage absent (declared); torque NaN throughout; NaN
    in a few carriage messages (the wrench samples next to them are rejected, on both
    sides alike)."""
    path = _own_clock_bag(tmp_path / "own", mode=mode, nan_carriage=nan)
    bag = bagio.read_bag(path)
    rejected = int(np.count_nonzero(~np.isfinite(bag.carriage_speed_m_s)))
    assert (rejected > 0) == bool(nan)
    assert any("own stamps" in d for d in bag.diagnostics)
    final, _ = estimate_arrays(bag.config, bag)
    try:
        node = _node()
        node._apply_config(bag.config_yaml)
        for poll in _polls(path):
            node._consume(poll)
        node._consume([[], [], [], []])
        level, message, values = node.status()
        assert values["own_stamps"] is True
        assert values["samples_accepted"] == len(bag) - rejected, (values, len(bag))
        assert values["samples_rejected"] == rejected and values["unpaired_dropped"] == 0
        assert node.aligner.emitted == len(bag)
        assert "own stamps:" not in message, message
        e = node.est.estimate()
        for name in NAMES + ("omega_rad_s", "phi_deg"):
            (v, s), (ref, sref) = e.values[name], final.values[name]
            # the same samples into the same core (block path both): rounding only
            assert abs(estimate_error(name, v, ref)) <= 1e-9 * min(s, sref), (name, v, ref)
        node.destroy_node()
    finally:
        rclpy.try_shutdown()


def test_a_silent_topic_is_named_and_the_node_takes_samples_again_after_it(ros_domain, tmp_path):
    """The joint states stop for 2 s of a 6 s bag: the wrench samples that wait for them
    are dropped once the topic has been quiet own_stamps_wait_s (0.2 s here) and the wrench
    is that far past them; /diagnostics names the topic; after it comes back the samples
    flow again; memory stays bounded meanwhile."""
    path = _own_clock_bag(tmp_path / "own")
    bag = bagio.read_bag(path)
    polls = _polls(path)
    try:
        node = _node(["-p", "own_stamps_wait_s:=0.2"])
        node._apply_config(bag.config_yaml)
        peak = 0
        for k, poll in enumerate(polls):
            if 40 <= k < 80:                       # 2 s to 4 s of the bag: no joint states
                poll[2] = []
            node._consume(poll)
            if k >= 40:
                time.sleep(0.01)                   # the wall clock runs: the topic goes quiet
            peak = max(peak, node.aligner.pending() if node.aligner else 0)
            if k == 75:
                level, message, values = node.status()
                assert level != "OK" and "waiting for /wheel/joint_states" in message, message
                during = node.n_accepted
        node._consume([[], [], [], []])
        _, _, values = node.status()
        waited = int(values["own stamps /wheel/joint_states"].split("waited_out ")[1].split(",")[0])
        assert 1500 <= waited <= 2100, values
        assert node.n_accepted > during + 1500            # the last 2 s went in
        assert values["samples_rejected"] == 0
        assert peak <= 3000                                # max_pending
        node.destroy_node()
    finally:
        rclpy.try_shutdown()


def _replay_final(path, ros_env, tmp_path, name):
    """(final estimate {name: (value, std)}, samples accepted) of one replay into a node
    (test_estimator_dds_sources._replay: ``terra-ros replay --rate 1 --clock``; 1 kHz on
    two topics, where rate 2 makes DDS losses on a loaded machine likelier)."""
    from test_estimator_dds_sources import _replay
    m, est = _replay(path, ros_env, tmp_path, name, rate=1)
    try:
        vals = m.diagnostics[-1]["values"]
        assert vals["own_stamps"] == "True", vals
        assert int(vals["samples_rejected"]) == 0, vals
        out = {}
        for n in NAMES:
            _, v, s, _ = m.latest(n)
            out[n] = (v, s)
        received = {t: int(vals["received " + t]) for t in bagio.MEASUREMENT_TOPICS}
        # the node's own-stamp counters and health, for a failure's message
        print(f"{name}: {m.diagnostics[-1]['message']}; "
              + ", ".join(f"{k}: {v}" for k, v in vals.items() if k.startswith("own stamps")))
        return out, int(vals["samples_accepted"]), received
    finally:
        m.close()
        stop_process(est)


def test_replays_of_an_own_clock_bag_give_terra_ros_estimate(ros_env, tmp_path):
    """Tolerance: when the node received every message of the bag its samples are
    read_bag's, so the numbers agree to rounding: 1e-9 sigma (as the lockstep replay test;
    measured ~1e-12), and every sample must have gone in.  A machine too loaded for the
    node loses messages in DDS (KEEP_LAST queues; the received counts show it): the samples
    then differ by what was lost, and only 0.5 sigma is asserted (the test prints which
    case applied; the latest-message pairing this replaces differed by 0.8 sigma between two
    replays with every message received)."""
    path = _own_clock_bag(tmp_path / "own", duration_s=8.0)
    counts = {i.name: i.count for i in bagio.bag_topics(path)}
    cli = subprocess.run([sys.executable, "-m", "terra_ros.cli", "estimate", str(path), "--json",
                          "--no-progress"], env=ros_env, capture_output=True, text=True,
                         timeout=120)
    assert cli.returncode == 0, cli.stderr
    doc = json.loads(cli.stdout)
    runs = [_replay_final(path, ros_env, tmp_path, f"run{k}") for k in range(2)]
    complete = []
    for k, (got, accepted, received) in enumerate(runs):
        whole = all(received[t] == counts[t] for t in received)
        complete.append(whole)
        tol = 1e-9 if whole else 0.5
        print(f"replay {k}: received {received} of {counts}; {accepted} of {doc['samples']} "
              f"samples; tolerance {tol:g} sigma")
        if whole:
            assert accepted == doc["samples"]
        assert accepted >= 0.8 * doc["samples"]
        for name in NAMES:
            v, s = got[name]
            ref = doc["estimates"][name]
            sigma = min(s, ref["std"])
            diff = abs(estimate_error(name, v, ref["value"]))
            print(f"  {name}: node {v:.6g} +- {s:.3g}, offline {ref['value']:.6g}: "
                  f"{diff / sigma:.2g} sigma")
            assert diff <= tol * sigma, (k, name, v, ref)
    (a, _, _), (b, _, _) = runs
    tol = 1e-9 if all(complete) else 1.0
    for name in NAMES:
        assert abs(estimate_error(name, a[name][0], b[name][0])) <= tol * min(a[name][1], b[name][1])
