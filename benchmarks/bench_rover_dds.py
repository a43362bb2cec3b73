"""Accuracy of rover_sim + rover_estimator as real nodes over DDS, soils and slips at random.

Each draw: a soil at random (k'phi 40-120, phi 24-36 deg, K 10-50 mm), a commanded front slip
in 0.1-0.6, a declared prior off the truth (k'phi x(1 +- 0.3), phi +- 4 deg, K x(1 +- 0.4),
signs at random) -- the same draws as ``bench_rover_estimator.py`` with the same ``--seed``.
The nodes are the ones ``launch/rover.launch.yaml`` declares (its executables and params files,
read by ``terra_ros.nodes.launch_yaml``), with the draw's soil, slip and prior added as
``-p`` overrides, on a ROS domain of their own (``terra_ros.nodes.domains``, loopback
discovery), each process dying with this one (PR_SET_PDEATHSIG).  Two estimators listen to the
same simulated rover: one with the ``<w>/wheel/sinkage`` topics, one (namespace ``/nosink``,
inputs remapped onto the rover's) without them, so "with" and "without sinkage" see the same
data.  A subscriber in this process reads both estimators' outputs and ``/sim/truth``.

Printed per draw and mode: k'phi, phi, K against the truth (in sigmas), the largest per-wheel
slip error against ``/sim/truth``, the drawbar pull at slip 0.3 that the published soil
predicts (the estimator's own quasi-static wheel, at the simulator's loads) against the
simulator's steady DP at slip 0.3; then the summary and one soil-change run (k'phi 80 -> 50
at 10 s, slip 0.3): the time from the change until k'phi is within 15 % of the new soil and
stays there, in simulated and in wall seconds.

    .venv/bin/python benchmarks/bench_rover_dds.py --draws 20 --duration 20
    .venv/bin/python benchmarks/bench_rover_dds.py --draws 0          # only the soil change
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from bench_rover_estimator import draw_case  # noqa: E402
from terra_ros.core.rover_config import WHEEL_NAMES, load_rover_config  # noqa: E402
from terra_ros.core.rover_estimator import QuasiStaticWheel  # noqa: E402
from terra_ros.nodes import domains, launch_yaml  # noqa: E402

LAUNCH = REPO / "launch" / "rover.launch.yaml"
MODES = {"with sinkage": "", "without sinkage": "/nosink"}
SOIL = ("kphi_prime", "phi_deg", "K_m")
WHEEL_OUT = ("slip", "sinkage_m")


def node_specs(sim_params: dict, prior: dict, seed: int):
    """The launch file's two nodes plus a second estimator without the sinkage topics."""
    sim, est = launch_yaml.load(LAUNCH, {"with_sinkage": "true"})
    sim.params += [("value", k, v) for k, v in sim_params.items()]
    sim.params += [("value", "seed", int(seed)), ("value", "truth_period_s", 0.25)]
    est.params += [("value", f"prior_{k}", float(v)) for k, v in prior.items()]
    nosink = replace(est, namespace=MODES["without sinkage"], params=list(est.params),
                     remaps=[(t, "/" + t) for t in ("joint_states", "odom", "imu")])
    nosink.params.append(("value", "diagnostics_name", "terra_ros/rover_estimator_nosink"))
    return [sim, est, nosink]


class Listener:
    """Both estimators' outputs and /sim/truth, with their receive times (monotonic)."""

    def __init__(self, rclpy, context):
        import yaml
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Vector3Stamped
        from rclpy.node import Node
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import String
        self.node = Node("bench_rover_dds", context=context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.truth: list = []
        self.changes = {m: 0 for m in MODES}          # "the soil changed" on /diagnostics
        self.nis = {m: [] for m in MODES}             # (receive time, mean NIS per channel)
        self.out = {m: {"soil": {n: [] for n in SOIL}, **{o: {w: [] for w in WHEEL_NAMES} for o in WHEEL_OUT}}
                    for m in MODES}
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.node.create_subscription(
            String, "/sim/truth", lambda m: self.truth.append((time.monotonic(), yaml.safe_load(m.data))), latched)

        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)

        def keep(lst):
            return lambda m: lst.append((time.monotonic(), m.vector.x, m.vector.y, m.vector.z))
        for mode, ns in MODES.items():
            for n in SOIL:
                self.node.create_subscription(Vector3Stamped, f"{ns}/terra/estimate/{n}",
                                              keep(self.out[mode]["soil"][n]), 10)
            for o in WHEEL_OUT:
                for w in WHEEL_NAMES:
                    self.node.create_subscription(Vector3Stamped, f"{ns}/{w}/terra/estimate/{o}",
                                                  keep(self.out[mode][o][w]), 10)

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            if not st.name.endswith("/soil"):
                continue
            mode = "without sinkage" if "_nosink/" in st.name else "with sinkage"
            if "soil changed" in st.message:
                self.changes[mode] += 1
            nis = [kv.value for kv in st.values if kv.key == "nis"]
            if nis:
                self.nis[mode].append((time.monotonic(), float(nis[0])))

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.1, max(end - time.monotonic(), 0.0)))

    def sim_t(self) -> float:
        return self.truth[-1][1]["t_s"] if self.truth else -math.inf

    def sim_time_at(self, wall: float) -> float:
        """Simulated time at a receive time, interpolated between /sim/truth messages."""
        w = np.array([t for t, _ in self.truth])
        s = np.array([d["t_s"] for _, d in self.truth])
        return float(np.interp(wall, w, s))

    def close(self) -> None:
        self.executor.remove_node(self.node)
        self.node.destroy_node()


def run_nodes(rclpy, context, env, specs, until_sim_s: float, wall_limit_s: float, log_dir: Path):
    """Start ``specs``, listen until /sim/truth reaches ``until_sim_s``; the listener's data."""
    lis = Listener(rclpy, context)
    procs = launch_yaml.start(specs, env=env, log_dir=log_dir)
    t0 = time.monotonic()
    try:
        while lis.sim_t() < until_sim_s:
            lis.spin(0.5)
            dead = [s.full_name for s, p in zip(specs, procs) if p.poll() is not None]
            if dead:
                raise RuntimeError(f"node(s) exited: {', '.join(dead)} (logs in {log_dir})")
            if time.monotonic() - t0 > wall_limit_s:
                raise RuntimeError(f"/sim/truth at t = {lis.sim_t():.1f} s after {wall_limit_s:.0f} s "
                                   f"of wall time (logs in {log_dir})")
        lis.spin(0.7)                      # the estimates of the last data
    finally:
        launch_yaml.stop(procs)
        lis.close()
    return lis, time.monotonic() - t0


def score(lis: Listener, mode: str, truth_soil: dict, qs: QuasiStaticWheel, base_soil, tail_s: float):
    """One mode's figures at the end of a run."""
    out = lis.out[mode]
    if not out["soil"]["kphi_prime"]:
        raise RuntimeError(f"{mode}: no soil estimate received")
    res = {"updates": len(out["soil"]["kphi_prime"]), "changes": lis.changes[mode]}
    for n in SOIL:
        _, v, sd, obs = out["soil"][n][-1]
        res[n] = (v, sd, obs, truth_soil[n])
    t_end = lis.truth[-1][0]
    tail = [d for t, d in lis.truth if t >= t_end - tail_s and "slip" in d]
    true_slip = {w: np.mean([d["slip"][w] for d in tail]) for w in WHEEL_NAMES}
    loads = np.array([np.mean([d["load_N"][w] for d in tail]) for w in WHEEL_NAMES])
    dp_sim = np.array([np.mean([d["steady_drawbar_pull_at_slip_0.3_N"][w] for d in tail]) for w in WHEEL_NAMES])
    true_sink = {w: np.mean([d["sinkage_m"][w] for d in tail]) for w in WHEEL_NAMES}
    res["slip_err"] = max(abs(out["slip"][w][-1][1] - true_slip[w]) for w in WHEEL_NAMES)
    soil_est = replace(base_soil, **{n: res[n][0] for n in SOIL})
    _, dp_est, _ = qs.at_loads(soil_est, 0.3, loads)
    res["dp03_err"] = float(np.max(np.abs(dp_est - dp_sim) / np.abs(dp_sim)))
    res["sink_err_mm"] = 1000 * max(abs(out["sinkage_m"][w][-1][1] - true_sink[w]) for w in WHEEL_NAMES)
    res["sink_sigma_mm"] = 1000 * float(np.mean([out["sinkage_m"][w][-1][2] for w in WHEEL_NAMES]))
    return res


def _row(d, mode, r):
    parts = []
    for n, scale, unit in (("kphi_prime", 1, ""), ("phi_deg", 1, ""), ("K_m", 1000, " mm")):
        v, sd, obs, tv = r[n]
        parts.append(f"{n} {v * scale:.4g}+-{sd * scale:.2g}{unit} ({(v - tv) / sd:+.1f} sigma)")
    kerr = 100 * (r["kphi_prime"][0] / r["kphi_prime"][3] - 1)
    return (f"  {mode:15s} k'phi {kerr:+5.1f} %  " + "  ".join(parts)
            + f"  slip err {r['slip_err']:.4f}  DP(0.3) err {100 * r['dp03_err']:.1f} %"
            f"  sinkage err {r['sink_err_mm']:.2f} mm (sigma {r['sink_sigma_mm']:.2f})  updates {r['updates']}"
            f"  soil changes detected {r['changes']}")


def summarize(rows, mode):
    n = len(rows)
    rs = [r[mode] for r in rows]
    k15 = sum(abs(r["kphi_prime"][0] / r["kphi_prime"][3] - 1) <= 0.15 for r in rs)
    cov = {m: sum(abs(r[m][0] - r[m][3]) <= 2 * r[m][1] for r in rs) for m in SOIL}
    dp = sum(r["dp03_err"] <= 0.15 for r in rs)
    rel = np.median([r["kphi_prime"][1] / r["kphi_prime"][0] for r in rs])
    obs = {m: np.median([r[m][2] for r in rs]) for m in SOIL}
    print(f"{mode:16s} k'phi within 15 %: {k15}/{n}   truth inside +-2 sigma: k'phi {cov['kphi_prime']}/{n}, "
          f"phi {cov['phi_deg']}/{n}, K {cov['K_m']}/{n}   max per-wheel slip error "
          f"{max(r['slip_err'] for r in rs):.4f}   DP(0.3) within 15 %: {dp}/{n} (max "
          f"{100 * max(r['dp03_err'] for r in rs):.1f} %)")
    print(f"{'':16s} median sigma(k'phi) {100 * rel:.1f} %, posterior/prior sigma: k'phi {obs['kphi_prime']:.2f}, "
          f"phi {obs['phi_deg']:.2f}, K {obs['K_m']:.2f}; median sinkage sigma "
          f"{np.median([r['sink_sigma_mm'] for r in rs]):.2f} mm, max sinkage error "
          f"{max(r['sink_err_mm'] for r in rs):.2f} mm; a soil change detected (none happened) in "
          f"{sum(r['changes'] > 0 for r in rs)}/{n}")


def soil_change(rclpy, context, env, a, log_dir):
    """k'phi 80 -> 50 at 10 s simulated, slip 0.3; the time until each mode tracks it."""
    base = load_rover_config(REPO / "config" / "rover.yaml").soil
    soil = replace(base, kphi_prime=80.0)
    prior = {"kphi_prime": 56.0, "phi_deg": soil.phi_deg + 4, "K_m": soil.K_m * 0.6}
    specs = node_specs({"kphi_prime": 80.0, "phi_deg": soil.phi_deg, "K_m": soil.K_m, "slip": 0.3,
                        "soil_change_at_s": 10.0, "soil_change_kphi_prime": 50.0}, prior, a.seed)
    lis, wall = run_nodes(rclpy, context, env, specs, a.change_duration, 6 * a.change_duration + 60, log_dir)
    changed = [(t, d) for t, d in lis.truth if d["simulation"]["soil"]["kphi_prime"] == 50.0]
    if not changed:
        print("soil change: /sim/truth never showed the new soil")
        return
    i = lis.truth.index(changed[0])
    # the change happened between the last truth with the old soil and the first with the new
    t_change_sim = lis.truth[i - 1][1]["t_s"] if i > 0 else changed[0][1]["t_s"]
    wall_change = lis.truth[i - 1][0] if i > 0 else changed[0][0]
    for mode in MODES:
        est = lis.out[mode]["soil"]["kphi_prime"]
        within = None
        for t, v, sd, _ in est:
            if t <= wall_change:
                continue
            if abs(v / 50.0 - 1) <= 0.15:
                within = t if within is None else within
            else:
                within = None
        before = [e for e in est if e[0] <= wall_change]
        b = f"{before[-1][1]:.1f} +- {before[-1][2]:.1f}" if before else "-"
        if within is None:
            took = "never"
        else:
            took = (f"{lis.sim_time_at(within) - t_change_sim:.1f} s simulated "
                    f"({within - wall_change:.1f} s wall) after the change")
        print(f"soil change 80 -> 50 at t = {t_change_sim:.2f} s ({mode}): k'phi before {b}, end "
              f"{est[-1][1]:.1f} +- {est[-1][2]:.1f}; within 15 % of 50 (and staying) {took}; "
              f"{lis.changes[mode]} change(s) detected")
        nis = [f"{v:.1f}" for t, v in lis.nis[mode] if wall_change < t < wall_change + 6]
        print(f"  mean NIS per channel in the 6 s after the change: {' '.join(nis)}")
    print(f"  ({a.change_duration:g} s simulated in {wall:.0f} s wall)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=20)
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per draw")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--first", type=int, default=0, help="start at this draw (the earlier ones are drawn, not run)")
    ap.add_argument("--tail", type=float, default=3.0, help="truth averaged over the last seconds")
    ap.add_argument("--change-duration", type=float, default=25.0)
    ap.add_argument("--no-soil-change", action="store_true")
    a = ap.parse_args(argv)
    import rclpy
    import rclpy.executors
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    lease = domains.acquire()
    env = dict(os.environ, ROS_DOMAIN_ID=str(lease.domain_id), PYTHONUNBUFFERED="1")
    env.pop("ROS_STATIC_PEERS", None)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=lease.domain_id)
    cfg = load_rover_config(REPO / "config" / "rover.yaml")
    qs = QuasiStaticWheel(cfg.wheel, cfg.contact)
    load0 = os.getloadavg()
    t_start = time.perf_counter()
    log_root = Path(tempfile.mkdtemp(prefix="bench_rover_dds_"))
    print(f"domain {lease.domain_id}, executables {', '.join(s.command()[0] for s in node_specs({}, {}, 0)[:2])}, "
          f"logs {log_root}; load average {load0[0]:.1f} {load0[1]:.1f} {load0[2]:.1f} on {os.cpu_count()} CPUs",
          flush=True)
    rows = []
    try:
        rng = np.random.default_rng(a.seed)
        for d in range(a.draws):
            soil, prior, slip = draw_case(rng, cfg)
            if d < a.first:
                continue
            truth = {n: getattr(soil, n) for n in SOIL}
            log_dir = log_root / f"draw{d:02d}"
            log_dir.mkdir()
            specs = node_specs({**truth, "slip": slip}, {n: getattr(prior, n) for n in SOIL}, a.seed * 1000 + d)
            lis, wall = run_nodes(rclpy, context, env, specs, a.duration, 6 * a.duration + 60, log_dir)
            res = {m: score(lis, m, truth, qs, cfg.soil, a.tail) for m in MODES}
            rows.append(res)
            print(f"draw {d:2d}: k'phi {soil.kphi_prime:.1f} phi {soil.phi_deg:.1f} K {1000 * soil.K_m:.1f} mm, "
                  f"slip {slip:.2f}, prior k'phi {prior.kphi_prime:.1f} phi {prior.phi_deg:.1f} "
                  f"K {1000 * prior.K_m:.1f} mm; {lis.sim_t():.1f} s simulated in {wall:.0f} s wall, "
                  f"load {os.getloadavg()[0]:.1f}", flush=True)
            for m in MODES:
                print(_row(d, m, res[m]), flush=True)
        if rows:
            load = os.getloadavg()
            print(f"\n{len(rows)} draws x {a.duration:g} s simulated over DDS, "
                  f"{time.perf_counter() - t_start:.0f} s wall, load average {load0[0]:.1f} at the start, "
                  f"{load[0]:.1f} {load[1]:.1f} {load[2]:.1f} at the end")
            for m in MODES:
                summarize(rows, m)
        if not a.no_soil_change:
            log_dir = log_root / "soil_change"
            log_dir.mkdir()
            soil_change(rclpy, context, env, a, log_dir)
    finally:
        rclpy.try_shutdown(context=context)
        lease.release()
    return 0


if __name__ == "__main__":
    sys.exit(main())
