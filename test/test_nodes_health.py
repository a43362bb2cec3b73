"""Input health (issue 10): several publishers on one input, or stamps from two clocks, are
an ERROR naming the publishing nodes, and the estimator does not reset in a loop."""
from __future__ import annotations

import time

from terra_ros.nodes import msgs
from terra_ros.nodes.input_health import InputHealth, Publisher, describe_publishers
from terra_ros.nodes.monitor import Monitor, local_env, start_node, stop_process

SIM = {"config": "smooth_wheel.yaml", "load_N": 15.0, "slip": 0.5, "sensor_noise": True,
       "prior_kphi_prime": 56.0}


def test_two_clocks_reject_without_resetting_and_a_restart_passes_once():
    h = InputHealth(jump_ns=1_000_000_000, window_s=10.0, hold_s=5.0)
    s = 1_000_000_000
    assert h.check(100 * s, 0.0) is None and h.check(101 * s, 0.1) is None
    assert h.check(2 * s, 0.2) is None                 # one jump back: a restart, goes through
    assert h.check(102 * s, 0.3) is None               # forward again (the other clock)
    reason = h.check(3 * s, 0.4)                       # back again within 10 s: two clocks
    assert reason and "two clocks" in reason
    assert h.check(4 * s, 0.5) and h.check(103 * s, 0.6) is None   # behind: rejected; ahead: fed
    assert "two clocks" in h.problem(1.0) and h.problem(10.0) is None
    h.set_publishers("/wheel/wrench", [Publisher("/a/wheel_sim", b"\x01" * 16),
                                       Publisher("/a/wheel_sim", b"\x02" * 16)])
    reason = h.check(104 * s, 11.0)
    assert "several publishers on /wheel/wrench" in reason and "participant 0101" in reason \
        and "participant 0202" in reason
    assert describe_publishers([Publisher("/x"), Publisher("/y")]) == "/x, /y"


def test_two_simulators_into_one_estimator_is_an_error_naming_both(ros_domain, tmp_path):
    env = local_env(ros_domain)
    logs = [open(tmp_path / f"{n}.log", "w") for n in ("estimator", "sim_a", "sim_b")]
    est = sim_a = sim_b = None
    m = Monitor(ros_domain)
    try:
        est = start_node("estimator", {}, env, log=logs[0])
        # a params file keyed /** applies under another node name (-r __node:=sim_a)
        pfile = tmp_path / "sim.yaml"
        pfile.write_text("/**:\n  ros__parameters:\n    slip: 0.35\n    load_N: 17.0\n")
        sim_a = start_node("wheel_sim", {k: v for k, v in SIM.items() if k not in ("slip", "load_N")}
                           | {"seed": 1}, env, log=logs[1], name="sim_a", params_file=pfile)
        def accepted():
            d = m.diagnostics[-1] if m.diagnostics else None
            return int(d["values"]["samples_accepted"]) if d else 0
        assert m.wait_for(lambda: accepted() > 500, timeout=120), \
            f"the estimator took no samples from one simulator; logs in {tmp_path}"
        resets_before = int(m.diagnostics[-1]["values"]["resets"])
        assert m.wait_for(lambda: m.truth, timeout=30)
        assert m.truth["slip"] == 0.35 and m.truth["load_N"] == 17.0 and m.truth["node"] == "/sim_a"

        sim_b = start_node("wheel_sim", {**SIM, "seed": 2, "slip": 0.3}, env, log=logs[2],
                           name="sim_b")
        topic = msgs.resolve(msgs.WRENCH_TOPIC)
        assert m.wait_for(lambda: m.node.count_publishers(topic) >= 2, timeout=120), \
            "the second simulator never appeared"
        t_seen = time.monotonic()
        # "fed from two simulators" starts when the estimator receives the second one's
        # samples: its received count then grows at twice the rate.  That is this test's own
        # discovery of sim_b or later (each participant discovers the other on its own; DDS
        # may take an announcement period), and the ERROR must follow within 3 s of it.
        key = "received " + topic

        def rates(since):
            ds = [d for d in m.diagnostics_since(since) if key in d["values"]]
            return [(b["wall"], (int(b["values"][key]) - int(a["values"][key]))
                     / max(b["wall"] - a["wall"], 1e-3)) for a, b in zip(ds, ds[1:])]
        one = [r for _, r in rates(t_seen - 3.0)][:2] or [0.0]
        single = min(one)

        def fed_from_two():
            return next((w for w, r in rates(t_seen - 1.0) if r > 1.5 * single), None)
        t_fed = m.wait_for(fed_from_two, timeout=30)
        error = lambda d: (d["level"] == "ERROR" and "/sim_a" in d["message"]  # noqa: E731
                           and "/sim_b" in d["message"])
        t_two = min(t_seen, t_fed) if t_fed else t_seen
        d = m.wait_for(lambda: next((d for d in m.diagnostics_since(t_two) if error(d)), None),
                       timeout=max(0.0, (t_fed or t_seen) + 3.0 - time.monotonic()))
        recent = [x["message"] for x in m.diagnostics_since(t_two)][-2:]
        assert d, (f"no ERROR naming /sim_a and /sim_b within 3 s of the estimator being fed "
                   f"by both (t_fed {t_fed}); recent: {recent}")
        assert d["wall"] <= (t_fed or t_seen) + 3.0 + 0.6, (d["wall"], t_fed, t_seen)
        assert "several publishers on /wheel/wrench" in d["message"]

        time.sleep(3.0)              # both keep publishing: no reset loop
        last = m.diagnostics[-1]
        assert last["level"] == "ERROR" and "several publishers" in last["message"]
        assert int(last["values"]["resets"]) - resets_before <= 1, last["values"]

        stop_process(sim_b)          # one source again: the ERROR goes, estimates go on
        t_one = time.monotonic()
        ok = m.wait_for(lambda: next((x for x in m.diagnostics_since(t_one)
                                      if "several publishers" not in x["message"]), None),
                        timeout=30)
        assert ok, "the ERROR stayed after the second simulator stopped"
        n = accepted()
        assert m.wait_for(lambda: accepted() > n + 500, timeout=60), "no samples taken after"
        assert est.poll() is None and sim_a.poll() is None
    finally:
        for p in (sim_b, sim_a, est):
            stop_process(p)
        m.close()
        for f in logs:
            f.close()
