"""Speed of the online estimator (prints figures; never a timed unit test).

* offline real-time factor: :func:`estimate_arrays` over a 1 kHz, 20 s simulated data set
  (smooth wheel 15 N, slip 0.5, sensor model on; and the 16x10 grouser wheel at 48 N);
* live cost: wall time of each ``OnlineEstimator.update(Sample)`` call, median and p99,
  and the cost of the calls that run a filter step (every 1/update_rate_Hz of data).

Run: .venv/bin/python benchmarks/bench_estimator.py [--duration 20] [--repeat 3]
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
    args = ap.parse_args()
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


if __name__ == "__main__":
    main()
