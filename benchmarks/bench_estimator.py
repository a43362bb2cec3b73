"""Speed of the online estimator (prints figures; never a timed unit test).

* offline real-time factor: :func:`estimate_arrays` over a 1 kHz, 20 s simulated data set
  (smooth wheel 15 N, slip 0.5, sensor model on; and the 16x10 grouser wheel at 48 N);
* live cost: wall time of each ``OnlineEstimator.update(Sample)`` call, median and p99,
  and the cost of the calls that run a filter step (every 1/update_rate_Hz of data).

With ``--accuracy`` it also prints the accuracy (at t = 10 s) and the consistency (fraction
of published estimates whose +-2 sigma band holds the simulator's truth, t >= 4 s) for the
target cases, and the observability of (phi, K) at one slip and over a sweep.

Run: .venv/bin/python benchmarks/bench_estimator.py [--duration 20] [--repeat 3] [--accuracy]
"""
from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np
import yaml

from terra_ros.core.config import config_from_contract_yaml, contract_config_dict, load_config
from terra_ros.core.estimator import EstimatorParams, OnlineEstimator, Sample, estimate_arrays
from terra_ros.core.testbed import simulate

CASES = (("smooth 15 N, slip 0.5", "config/smooth_wheel.yaml", 15.0, 0.5, None),
         ("grouser 16x10 48 N, slip 0.5", "config/grouser_16x10.yaml", 48.0, 0.5, 1.15))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=3, help="best of N for the offline factor")
    ap.add_argument("--accuracy", action="store_true", help="also print accuracy/consistency")
    ap.add_argument("--bundled", action="store_true",
                    help="also estimate every bundled bag (bags/) and compare with its /sim/truth")
    args = ap.parse_args()
    if args.accuracy:
        accuracy()
    if args.bundled:
        bundled()
    params = EstimatorParams()
    print(f"estimator: filterpy UKF, {params.update_rate_Hz:g} Hz filter updates, 1 kHz input")
    for label, preset, load, slip, eta in CASES:
        cfg = load_config(preset).with_overrides(load_N=load, slip=slip, eta=eta)
        cfg = replace(cfg, sensor=replace(cfg.sensor, enabled=True))
        blk = simulate(cfg, duration_s=args.duration, seed=1)
        decl = config_from_contract_yaml(yaml.safe_dump(contract_config_dict(cfg)))
        walls = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            estimate_arrays(decl, blk, params)
            walls.append(time.perf_counter() - t0)
        wall = min(walls)
        print(f"{label}: offline {args.duration:g} s of 1 kHz data in {wall:.3f} s "
              f"-> real-time factor {args.duration / wall:.1f}x (best of {args.repeat}; "
              f"median {args.duration / float(np.median(walls)):.1f}x)")
        # live path: one Sample object per call, as the node does
        est = OnlineEstimator(decl, params)
        rows = [Sample(*map(float, r)) for r in zip(*(getattr(blk, f) for f in Sample._fields))]
        cost = np.empty(len(rows))
        step = np.zeros(len(rows), bool)
        for i, s in enumerate(rows):
            t0 = time.perf_counter()
            r = est.update(s)
            cost[i] = time.perf_counter() - t0
            step[i] = r.new_estimate
        us = cost * 1e6
        print(f"  live update(): median {np.median(us):.1f} us, p99 {np.percentile(us, 99):.1f} us, "
              f"max {us.max():.0f} us per sample; filter-step calls ({step.sum()}): median "
              f"{np.median(us[step]):.0f} us, p99 {np.percentile(us[step], 99):.0f} us; "
              f"mean load at 1 kHz {us.mean() / 1e3 * 100:.1f} % of one core")
        t0 = time.perf_counter()
        for _ in range(200):
            est._estimate_cache = None
            est.estimate()
        print(f"  estimate(): {(time.perf_counter() - t0) / 200 * 1e6:.0f} us per call")


def _truth(cfg, blk, t, phase):
    i = min(int(np.searchsorted(blk.t_s, t)), len(blk) - 1)
    m = (blk.t_s > t - 2.0) & (blk.t_s <= t)
    out = {"kphi_prime": cfg.soil.kphi_prime, "phi_deg": cfg.soil.phi_deg, "K_m": cfg.soil.K_m,
           "amplitude_Pa": float(blk.amplitude_Pa[m].mean()), "omega_rad_s": float(blk.omega_rad_s[i])}
    if phase:
        ref = (cfg.wheel.grouser_count * blk.wheel_angle_rad[i] if cfg.wheel.has_grousers
               else blk.omega_rad_s[i] * blk.t_s[i])
        out["phase_rad"] = float(blk.phase_arg_rad[i] - ref)
    return out


def _report(label, cfg, blk, hist, t_acc, t_ss, phase=True):
    e = next((h for h in hist if h.t_s >= t_acc), hist[-1])
    tr = _truth(cfg, blk, e.t_s, phase)
    cells = []
    for n, tv in tr.items():
        v, s = e.values[n]
        err = (v - tv) if n in ("phi_deg", "phase_rad") else (v / tv - 1) * 100
        unit = " deg" if n == "phi_deg" else (" rad" if n == "phase_rad" else " %")
        if n == "phase_rad":
            err = (err + np.pi) % (2 * np.pi) - np.pi
        hits = []
        for h in hist:
            if h.t_s < t_ss:
                continue
            d = h.values[n][0] - _truth(cfg, blk, h.t_s, phase)[n]
            if n == "phase_rad":
                d = (d + np.pi) % (2 * np.pi) - np.pi
            hits.append(abs(d) <= 2 * h.values[n][1])
        cells.append(f"{n} {v:.4g}+-{s:.2g} (err {err:+.2f}{unit}, in 2sd {np.mean(hits) * 100:.0f} %)")
    print(f"{label} @ {e.t_s:.1f} s:\n    " + "\n    ".join(cells))


def accuracy() -> None:
    from terra_ros.core.estimator import observability, simulate_slip_sweep

    def declared(cfg):
        return config_from_contract_yaml(yaml.safe_dump(contract_config_dict(cfg)))

    for label, preset, load, slip, eta in CASES:
        cfg = load_config(preset).with_overrides(load_N=load, slip=slip, eta=eta)
        cfg = replace(cfg, sensor=replace(cfg.sensor, enabled=True))
        blk = simulate(cfg, duration_s=14, seed=3)
        _, hist = estimate_arrays(declared(cfg), blk)
        _report(label + " (truth = preset soil)", cfg, blk, hist, 10.0, 4.0)
    rng = np.random.default_rng(20261212)
    for k in range(3):
        soil = {"kphi_prime": float(rng.uniform(45.0, 120.0)), "phi_deg": float(rng.uniform(24.0, 34.0)),
                "K_m": float(np.exp(rng.uniform(np.log(0.015), np.log(0.045))))}
        base = load_config(CASES[0][1]).with_overrides(slip=0.1)
        base = replace(base, sensor=replace(base.sensor, enabled=True))
        cfg = replace(base, soil=replace(base.soil, **soil))
        blk = simulate_slip_sweep(cfg, (0.1, 0.4, 0.7, 0.9), 5.0, seed=7)
        _, hist = estimate_arrays(declared(base), blk)       # prior = preset soil
        s = ", ".join(f"{a}={b:.4g}" for a, b in soil.items())
        _report(f"random soil {k} ({s}), smooth 15 N, slip 0.1/0.4/0.7/0.9 x 5 s", cfg, blk, hist,
                20.0, 17.0, phase=False)
    cfg = load_config(CASES[0][1])
    for slips in ([0.5], [0.2, 0.5, 0.8], [0.1, 0.4, 0.7, 0.9]):
        o = observability(cfg, slips)
        print(f"observability at slips {slips}: condition number {o['condition_number']:.3g}, "
              f"corr(phi, K) {o['corr_phi_K']:.5f}, std per filter update: phi {o['std_phi_deg']:.3g} deg, "
              f"ln K {o['std_ln_K']:.3g}, ln k'phi {o['std_ln_kphi']:.3g}")


def bundled() -> None:
    """Final estimates of every bundled bag against its /sim/truth (fixed slip each)."""
    from pathlib import Path

    from terra_ros.commands.estimate import _truth
    from terra_ros.core.bagio import read_bag

    names = ("kphi_prime", "phi_deg", "K_m", "amplitude_Pa", "omega_rad_s")
    inside = {n: [] for n in names}
    print("bundled bags (final estimate; err in % or deg; * = truth outside 2 sigma; "
          "h = held near prior):")
    for path in sorted(p for p in Path("bags").iterdir() if (p / "metadata.yaml").is_file()):
        bag = read_bag(path)
        final, _ = estimate_arrays(bag.config, bag)
        truth = _truth(bag)
        doc = bag.truth or {}
        for n in ("amplitude_Pa", "omega_rad_s"):
            if isinstance(doc.get(n), (int, float)):
                truth[n] = float(doc[n])
        cells = []
        for n in names:
            if not isinstance(truth.get(n), float):
                cells.append(f"{n} ?")
                continue
            v, s = final.values[n]
            err = v - truth[n] if n == "phi_deg" else (v / truth[n] - 1) * 100
            ok = abs(v - truth[n]) <= 2 * s
            inside[n].append(ok)
            mark = ("" if ok else "*") + ("h" if n in final.held else "")
            cells.append(f"{n} {err:+.2f}{mark}")
        print(f"  {path.name:<16} " + "  ".join(cells))
    print("  truth inside 2 sigma: " + ", ".join(
        f"{n} {sum(v)}/{len(v)}" for n, v in inside.items()))


if __name__ == "__main__":
    main()
