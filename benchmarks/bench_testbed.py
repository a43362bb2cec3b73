#!/usr/bin/env python3
"""Benchmark of the virtual testbed and the force model (prints figures; not a test).

    .venv/bin/python benchmarks/bench_testbed.py            # 10 s runs, best of 5
    .venv/bin/python benchmarks/bench_testbed.py --duration 20 --repeat 3 --json

For each preset: the real-time factor of a run at the preset's sample rate (1 kHz),
including the force-table set-up (constructing the VirtualTestbed: static sinkage + tables)
and excluding it (advance() only); then the time of one force evaluation with the model
(scalar call and per state in a vectorised batch).  One process, BLAS threads pinned to 1.
Best of ``--repeat`` (the least disturbed by other load on the machine), median in brackets.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from terra_ros.core import model  # noqa: E402
from terra_ros.core.config import load_config  # noqa: E402
from terra_ros.core.testbed import VirtualTestbed, static_sinkage  # noqa: E402


def _cases():
    smooth = load_config(REPO / "config" / "smooth_wheel.yaml")
    grouser = load_config(REPO / "config" / "grouser_16x10.yaml")
    clipped = replace(grouser, dynamic=replace(grouser.dynamic, clip_negative_stress=True),
                      name="grouser_16x10 + clip_negative_stress")
    return [smooth, grouser, clipped]


def bench_run(cfg, duration_s: float, repeat: int) -> dict:
    n = int(round(duration_s * cfg.run.sample_rate_Hz))
    setup, run = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        tb = VirtualTestbed(cfg, seed=0)
        t1 = time.perf_counter()
        tb.advance(n)
        t2 = time.perf_counter()
        setup.append(t1 - t0)
        run.append(t2 - t1)
    total = [a + b for a, b in zip(setup, run)]
    return {
        "preset": cfg.name, "duration_s": duration_s, "samples": n,
        "setup_s": min(setup), "run_s": min(run),
        "rtf_including_setup": duration_s / min(total),
        "rtf_excluding_setup": duration_s / min(run),
        "rtf_including_setup_median": duration_s / statistics.median(total),
        "rtf_excluding_setup_median": duration_s / statistics.median(run),
        "us_per_sample": 1e6 * min(run) / n,
    }


def bench_stream(cfg, duration_s: float, block: int, repeat: int) -> dict:
    """advance() in small blocks, as the wheel_sim node does (10 ms timer at 1 kHz: 10)."""
    n = int(round(duration_s * cfg.run.sample_rate_Hz)) // block * block
    best = float("inf")
    for _ in range(repeat):
        tb = VirtualTestbed(cfg, seed=0)
        t0 = time.perf_counter()
        for _ in range(n // block):
            tb.advance(block)
        best = min(best, time.perf_counter() - t0)
    return {"preset": cfg.name, "block": block, "rtf": n / cfg.run.sample_rate_Hz / best,
            "us_per_call": 1e6 * best / (n // block)}


def _best(fn, repeat: int, inner: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        best = min(best, (time.perf_counter() - t0) / inner)
    return best


def bench_forces(cfg, repeat: int, batch: int = 10000) -> dict:
    w, s, c = cfg.wheel, cfg.soil, cfg.contact
    slip = cfg.run.slip
    z_eq = static_sinkage(cfg)
    zs = np.linspace(0.5 * z_eq, 1.5 * z_eq, batch)
    angles = np.linspace(0.0, 2 * np.pi, batch)
    dp = 300.0 * np.sin(np.linspace(0.0, 50.0, batch))
    out = {
        "preset": cfg.name,
        "wheel_forces_scalar_us": 1e6 * _best(lambda: model.wheel_forces(z_eq, slip, w, s, c, 250.0),
                                             repeat, 200),
        "wheel_forces_batch_us_per_state": 1e6 * _best(
            lambda: model.wheel_forces(zs, slip, w, s, c, dp), repeat, 3) / batch,
        "dynamic_amplitude_scalar_us": 1e6 * _best(lambda: model.dynamic_amplitude(z_eq, 0.1, cfg),
                                                  repeat, 200),
        "dynamic_amplitude_batch_us_per_state": 1e6 * _best(
            lambda: model.dynamic_amplitude(zs, angles, cfg), repeat, 3) / batch,
        "batch": batch,
    }
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", action="store_true", help="print one JSON object instead")
    args = ap.parse_args(argv)
    cases = _cases()
    runs = [bench_run(cfg, args.duration, args.repeat) for cfg in cases]
    forces = [bench_forces(cfg, args.repeat) for cfg in cases[:2]]
    stream = [bench_stream(cfg, min(args.duration, 5.0), b, args.repeat)
              for cfg in cases[:2] for b in (10, 100)]
    if args.json:
        print(json.dumps({"runs": runs, "stream": stream, "forces": forces,
                          "load_average": os.getloadavg()[0]}, indent=1))
        return 0
    load = os.getloadavg()
    print(f"virtual testbed, {args.duration:g} s at 1 kHz, best of {args.repeat} "
          f"(median in brackets), one process; {os.cpu_count()} cores, load average "
          f"{load[0]:.2f} when done (other load slows every figure)")
    print(f"{'preset':<40} {'set-up':>9} {'run':>9} {'RTF incl. set-up':>20} {'RTF excl.':>16}")
    for r in runs:
        print(f"{r['preset']:<40} {r['setup_s'] * 1e3:7.1f}ms {r['run_s'] * 1e3:7.1f}ms "
              f"{r['rtf_including_setup']:9.0f}x ({r['rtf_including_setup_median']:4.0f}x) "
              f"{r['rtf_excluding_setup']:7.0f}x ({r['rtf_excluding_setup_median']:4.0f}x)")
    print()
    print("streaming: advance() in blocks (the wheel_sim node's 10 ms timer at 1 kHz = 10)")
    for r in stream:
        print(f"{r['preset']:<40} blocks of {r['block']:>3}: {r['us_per_call']:7.0f}us per call "
              f"{r['rtf']:7.0f}x")
    print()
    print("one force evaluation with the model (Eqs. 4.9-4.11, 48 Gauss-Legendre nodes)")
    print(f"{'preset':<40} {'wheel_forces scalar':>20} {'batch / state':>14} "
          f"{'amplitude scalar':>17} {'batch / state':>14}")
    for f in forces:
        print(f"{f['preset']:<40} {f['wheel_forces_scalar_us']:18.1f}us "
              f"{f['wheel_forces_batch_us_per_state']:12.2f}us "
              f"{f['dynamic_amplitude_scalar_us']:15.1f}us "
              f"{f['dynamic_amplitude_batch_us_per_state']:12.2f}us")
    print(f"(batch of {forces[0]['batch']} states)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
