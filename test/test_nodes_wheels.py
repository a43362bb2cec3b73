"""Several wheels by namespace over real DDS (issue 10): relative names put one wheel's whole
set under its namespace, and two pairs on one domain do not see each other's data.

Truth comes from each simulator's own sim/truth; the declared k'phi prior is 30 % below the
truth (the simulator declares it on its testbed/config).
"""
from __future__ import annotations

import os

from terra_ros.nodes import msgs
from terra_ros.nodes.monitor import Rig, truth_values

RATE = float(os.environ.get("TERRA_ROS_TEST_RATE", "1.5"))
WALL_PER_SIM = 8.0 / RATE + 1.0
TRUE_KPHI = 80.0                       # smooth_wheel.yaml
PRIOR_KPHI = 0.7 * TRUE_KPHI           # declared prior off the truth (-30 %)


def _wheel(slip: float, seed: int) -> dict:
    return {"config": "smooth_wheel.yaml", "load_N": 15.0, "slip": slip, "eta": 0.85,
            "sensor_noise": True, "seed": seed, "prior_kphi_prime": PRIOR_KPHI}


def _wait_estimates(m, t_s: float, timeout: float):
    def ready():
        k, s = m.latest("kphi_prime"), m.latest("slip")
        return k and s and k[0] >= t_s and s[0] >= t_s
    return m.wait_for(ready, timeout=timeout)


def test_two_wheels_in_two_namespaces_each_estimate_their_own(ros_domain, tmp_path):
    (tmp_path / "w1").mkdir()
    (tmp_path / "w2").mkdir()
    with Rig(ros_domain, _wheel(0.25, 1), rate_factor=RATE, namespace="/w1",
             log_dir=tmp_path / "w1") as r1, \
         Rig(ros_domain, _wheel(0.75, 2), rate_factor=RATE, namespace="/w2",
             log_dir=tmp_path / "w2") as r2:
        t_goal = 8.0
        for rig in (r1, r2):
            got = _wait_estimates(rig.monitor, t_goal, 30 + WALL_PER_SIM * t_goal)
            d = rig.monitor.diagnostics[-1] if rig.monitor.diagnostics else None
            assert got, f"{rig.namespace}: no estimates by {t_goal} s; diagnostics: {d}"
        names = r1.monitor.node.get_topic_names_and_types()
        topics = {n for n, _ in names}
        for ns in ("/w1", "/w2"):
            for rel in (*msgs.MEASUREMENT_TOPICS, msgs.CONFIG_TOPIC, "terra/estimate/kphi_prime"):
                assert msgs.resolve(rel, ns) in topics, (ns, rel, sorted(topics))
        assert "/wheel/wrench" not in topics and "/terra/estimate/kphi_prime" not in topics
        for rig, slip in ((r1, 0.25), (r2, 0.75)):
            m = rig.monitor
            truth = truth_values(m.truth)
            assert truth["slip"] == slip and m.truth["namespace"] == rig.namespace
            _, s, _, _ = m.latest("slip")
            _, k, ks, _ = m.latest("kphi_prime")
            assert abs(s - slip) <= 0.02, f"{rig.namespace}: slip {s:.4f}, truth {slip}"
            assert abs(k - truth["kphi_prime"]) <= 0.10 * truth["kphi_prime"], \
                f"{rig.namespace}: k'phi {k:.2f} +- {ks:.2f}, truth {truth['kphi_prime']}"
            # each estimator's status is its own, named after its namespace
            d = m.diagnostics[-1]
            assert d["values"]["received " + msgs.resolve(msgs.WRENCH_TOPIC, rig.namespace)] != "0"
        # what `ros2 param describe /w1/wheel_sim slip` shows: the range and the description
        slip_d, seed_d = r1.monitor.describe_parameters("wheel_sim", ["slip", "seed"], timeout=60)
        (rng,) = slip_d.floating_point_range
        assert (rng.from_value, rng.to_value) == (0.0, 0.999) and "slip ratio" in slip_d.description
        assert seed_d.integer_range[0].from_value == 0 and seed_d.description
        (est_d,) = r2.monitor.describe_parameters("estimator", ["publish_rate_Hz"], timeout=60)
        assert est_d.floating_point_range[0].to_value == 1000.0
        (res,) = r1.monitor.set_parameters("wheel_sim", {"slip": 1.2}, timeout=60)
        assert not res.successful                       # refused against the range
        assert r1.alive() and r2.alive()
