"""Accuracy of the rover-mode estimator over random soils and slips (offline core, no DDS).

Each draw: a soil at random (k'phi 40-120, phi 24-36 deg, K 10-50 mm), a commanded front slip
in 0.1-0.6 (the grade is chosen so that the rover climbs steadily at that slip), a declared
prior off the truth (k'phi x(1 +- 0.3), phi +- 4 deg, K x(1 +- 0.4), signs at random).  The
simulated rover (terra_ros.core.rover) is run, its sensor streams fed to the estimator once with
the sinkage topic and once without.  Printed per mode: k'phi within 15 %, truth inside +-2 sigma
(each parameter), per-wheel slip error, DP at slip 0.3 against the simulator's, the sigmas.

    .venv/bin/python benchmarks/bench_rover_estimator.py --draws 20 --duration 20
    .venv/bin/python benchmarks/bench_rover_estimator.py --soil-change        # 80 -> 50 at 10 s
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from terra_ros.core.rover import ForceTable, RoverSim, grade_for_slip, sensor_streams  # noqa: E402
from terra_ros.core.rover_config import load_rover_config  # noqa: E402
from terra_ros.core.rover_estimator import RoverEstimator, feed_streams  # noqa: E402

CONFIG = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "config", "rover.yaml")


def draw_case(rng, base, axle_split=0.0):
    soil = replace(base.soil, kphi_prime=float(rng.uniform(40, 120)), phi_deg=float(rng.uniform(24, 36)),
                   K_m=float(rng.uniform(0.010, 0.050)))
    sg = rng.choice([-1.0, 1.0], 3)
    prior = replace(soil, kphi_prime=soil.kphi_prime * (1 + 0.3 * sg[0]), phi_deg=soil.phi_deg + 4 * sg[1],
                    K_m=soil.K_m * (1 + 0.4 * sg[2]))
    slip = float(rng.uniform(0.1, 0.6))
    return soil, prior, slip


def run_case(base, soil, prior, slip, duration, seed, axle_split=0.0, soil_change=None):
    cfg = base.with_soil(soil)
    cfg = replace(cfg, drive=replace(cfg.drive, rear_speed_ratio=1.0 + axle_split, initial_slip=slip))
    tab = ForceTable(cfg, soil)
    cfg = replace(cfg, drive=replace(cfg.drive, grade_deg=grade_for_slip(cfg, slip, tab)))
    if soil_change is not None:
        cfg = replace(cfg, soil_change=soil_change)
    sim = RoverSim(cfg, seed=seed)
    block = sim.run(duration)
    streams = sensor_streams(cfg, block, np.random.default_rng(seed + 1))
    out = {}
    for mode, with_sink in (("with sinkage", True), ("without sinkage", False)):
        est = RoverEstimator(cfg, prior)
        estimates = feed_streams(est, streams, with_sinkage=with_sink)
        last = estimates[-1]
        tail = block.t_s > block.t_s[-1] - 2.0
        true_slip = block.slip[tail].mean(axis=0)
        true_load = block.load_N[tail].mean(axis=0)
        soil_now = sim.soil
        res = {"estimates": estimates, "est": est}
        for name in ("kphi_prime", "phi_deg", "K_m"):
            v, sd, obs = last.soil[name]
            tv = getattr(soil_now, name)
            res[name] = (v, sd, obs, tv)
        res["slip_err"] = max(abs(w.slip - s) for w, s in zip(last.wheels, true_slip))
        errs = []
        for k in range(4):
            _, dp_est, _, dp_sd = est.predict_wheel(0.3, float(true_load[k]))
            _, dp_sim, _ = sim.steady_wheel(0.3, float(true_load[k]))
            errs.append(abs(dp_est - dp_sim) / abs(dp_sim))
        res["dp03_err"] = max(errs)
        # traction margin: the simulator's largest quasi-static DP at the wheel's load (same
        # slips as the estimator's) minus the mean DP the wheel delivered
        true_dp = block.drawbar_pull_N[tail].mean(axis=0)
        marg = []
        for k, w in enumerate(last.wheels):
            best = max(sim.steady_wheel(float(s), float(true_load[k]))[1] for s in est.opt.margin_slips)
            marg.append(abs(w.traction_margin_N - (best - true_dp[k])) / w.traction_margin_sigma_N)
        res["margin_z"] = max(marg)
        res["comb"] = last.combination
        res["changes"] = est.changes
        res["sink_sigma"] = np.mean([w.sinkage_sigma_m for w in last.wheels])
        res["margin_sigma"] = np.mean([w.traction_margin_sigma_N for w in last.wheels])
        out[mode] = res
    return out, sim, block


def summarize(rows, mode):
    n = len(rows)
    k15 = sum(abs(r[mode]["kphi_prime"][0] / r[mode]["kphi_prime"][3] - 1) <= 0.15 for r in rows)
    cov = {name: sum(abs(r[mode][name][0] - r[mode][name][3]) <= 2 * r[mode][name][1] for r in rows)
           for name in ("kphi_prime", "phi_deg", "K_m")}
    slip = max(r[mode]["slip_err"] for r in rows)
    dp = sum(r[mode]["dp03_err"] <= 0.15 for r in rows)
    rel = np.median([r[mode]["kphi_prime"][1] / r[mode]["kphi_prime"][0] for r in rows])
    mcov = sum(r[mode]["margin_z"] <= 2 for r in rows)
    obs = np.median([r[mode]["kphi_prime"][2] for r in rows])
    print(f"{mode:16s} k'phi within 15 %: {k15}/{n}   inside +-2 sigma: k'phi {cov['kphi_prime']}/{n}, "
          f"phi {cov['phi_deg']}/{n}, K {cov['K_m']}/{n}   max slip error {slip:.4f}   "
          f"DP(0.3) within 15 %: {dp}/{n}   median sigma(k'phi) {100 * rel:.1f} % "
          f"(posterior/prior {obs:.2f})   median sinkage sigma "
          f"{1000 * np.median([r[mode]['sink_sigma'] for r in rows]):.2f} mm, margin sigma "
          f"{np.median([r[mode]['margin_sigma'] for r in rows]):.3f} N, all four margins inside +-2 sigma "
          f"{mcov}/{n}, soil changes detected (none happened) in {sum(r[mode]['changes'] > 0 for r in rows)}/{n}")
    return k15, cov


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=20)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--axle-split", type=float, default=0.0,
                    help="rear wheels commanded this much faster (two slips at once)")
    ap.add_argument("--soil-change", action="store_true",
                    help="one run: k'phi 80 -> 50 at 10 s; time until the estimate is within 15 %%")
    ap.add_argument("--grouser", action="store_true",
                    help="the thesis' 16 x 10 mm grouser wheel (eta 1.15, k'a 0.03, k'g 0.06; slow)")
    ap.add_argument("--verbose", action="store_true")
    a = ap.parse_args(argv)
    base = load_rover_config(CONFIG)
    if a.grouser:
        from terra_ros.core.config import WheelParams
        base = replace(base, wheel=WheelParams(base.wheel.radius_m, base.wheel.width_m, 16, 0.010),
                       contact=replace(base.contact, eta=1.15),
                       dynamic=replace(base.dynamic, ka_prime=0.03, kg_prime=0.06))
    t0 = time.perf_counter()
    if a.soil_change:
        return soil_change_run(base, a)
    rng = np.random.default_rng(a.seed)
    rows = []
    for d in range(a.draws):
        soil, prior, slip = draw_case(rng, base)
        res, _, _ = run_case(base, soil, prior, slip, a.duration, seed=a.seed * 1000 + d,
                             axle_split=a.axle_split)
        res["slip"] = slip
        rows.append(res)
        if a.verbose:
            for mode in res:
                if mode == "slip":
                    continue
                r = res[mode]
                print(f"draw {d:2d} slip {slip:.2f} {mode:16s} " + "  ".join(
                    f"{n} {r[n][0]:.4g}+-{r[n][1]:.2g} (truth {r[n][3]:.4g}, obs {r[n][2]:.2f})"
                    for n in ("kphi_prime", "phi_deg", "K_m")) + f"  slip err {r['slip_err']:.4f} "
                    f"DP(0.3) err {100 * r['dp03_err']:.1f} %  margin |z| {r['margin_z']:.2f}  comb {_fmt_comb(r['comb'])}", flush=True)
    print(f"{a.draws} draws x {a.duration:g} s, axle split {a.axle_split:g}, {'grouser' if a.grouser else 'smooth'}, "
          f"{time.perf_counter() - t0:.0f} s wall, load {os.getloadavg()[0]:.1f}")
    for mode in ("with sinkage", "without sinkage"):
        summarize(rows, mode)
    combs = [r["without sinkage"]["comb"] for r in rows if r["without sinkage"]["comb"]]
    if combs:
        ex = np.median([[c["kphi_exponent"], c["tanphi_exponent"], c["K_exponent"]] for c in combs], axis=0)
        rs = np.median([c["relative_sigma"] for c in combs])
        print(f"without sinkage, best-determined combination (median exponents): "
              f"k'phi^{ex[0]:.2f} tan(phi)^{ex[1]:.2f} K^{ex[2]:.2f}, relative sigma {100 * rs:.1f} %")
    return 0


def _fmt_comb(c):
    if not c:
        return "-"
    return (f"k'phi^{c['kphi_exponent']:.2f} tanphi^{c['tanphi_exponent']:.2f} K^{c['K_exponent']:.2f} "
            f"+-{100 * c['relative_sigma']:.1f} %")


def soil_change_run(base, a):
    from terra_ros.core.rover_config import SoilChangeParams
    soil = replace(base.soil, kphi_prime=80.0)
    prior = replace(soil, kphi_prime=56.0, phi_deg=soil.phi_deg + 4, K_m=soil.K_m * 0.6)
    slip = 0.3
    cfg = base.with_soil(soil)
    tab = ForceTable(cfg, soil)
    grade = grade_for_slip(replace(cfg, drive=replace(cfg.drive, initial_slip=slip)), slip, tab)
    V = (1 - slip) * cfg.drive.wheel_speed_rad_s * cfg.wheel.radius_m
    change = SoilChangeParams(enabled=True, at_distance_m=10.0 * V, soil=replace(soil, kphi_prime=50.0))
    for mode_sink in (True, False):
        c2 = replace(cfg, drive=replace(cfg.drive, initial_slip=slip, grade_deg=grade), soil_change=change)
        sim = RoverSim(c2, seed=a.seed)
        block = sim.run(a.duration)
        t_change = float(block.t_s[np.argmax(block.soil_index > 0)])
        streams = sensor_streams(c2, block, np.random.default_rng(a.seed + 1))
        est = RoverEstimator(c2, prior)
        ests = feed_streams(est, streams, with_sinkage=mode_sink)
        within = None
        for e in ests:
            if e.t_s > t_change and abs(e.soil["kphi_prime"][0] / 50.0 - 1) <= 0.15:
                if within is None:
                    within = e.t_s
            elif e.t_s > t_change:
                within = None
        before = [e for e in ests if e.t_s < t_change][-1].soil["kphi_prime"]
        after = ests[-1].soil["kphi_prime"]
        print(f"soil change 80 -> 50 at t = {t_change:.1f} s ({'with' if mode_sink else 'without'} sinkage): "
              f"k'phi before {before[0]:.1f} +- {before[1]:.1f}, end {after[0]:.1f} +- {after[1]:.1f}, "
              f"within 15 % (and staying) {'%.1f s after the change' % (within - t_change) if within else 'never'}; "
              f"{est.changes} change(s) detected")
    return 0


if __name__ == "__main__":
    sys.exit(main())
