#!/usr/bin/env python3
"""Benchmark of the virtual testbed and the force model (prints figures; not a test).

    .venv/bin/python benchmarks/bench_testbed.py            # 10 s runs, 5 repeats
    .venv/bin/python benchmarks/bench_testbed.py --duration 20 --repeat 3 --json

For each preset and each RK4 loop (``compiled``: terra_ros.core.testbed_kernel, numba;
``python``: the reference loop; selected with TERRA_ROS_TESTBED_KERNEL), the real-time
factor of a run at the preset's sample rate (1 kHz), excluding the force-table set-up
(advance() only) and including it (constructing the VirtualTestbed: static sinkage +
tables), as median (min-max) over ``--repeat`` runs, and the compiled/python ratio of the
medians from the same run; then a cold run: a fresh process doing one run including the
set-up (numba's compiled code loaded from its disk cache first, timed apart); then
streaming in small blocks, and one force evaluation with the model.  One process per
figure set, BLAS threads pinned to 1, one core.  The load average is printed: other load
on the machine slows every figure, the ratios less so.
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

import subprocess  # noqa: E402

from terra_ros.core import model, testbed_kernel  # noqa: E402
from terra_ros.core.config import load_config  # noqa: E402
from terra_ros.core.testbed import CACHE_ENV, VirtualTestbed, static_sinkage  # noqa: E402

LOOPS = ("compiled", "python")


def _loop(name: str) -> None:
    os.environ[testbed_kernel.ENV] = name


def _mm(xs) -> str:
    """median (min-max) of real-time factors."""
    return f"{statistics.median(xs):6.0f}x ({min(xs):.0f}-{max(xs):.0f})"


def _cases():
    smooth = load_config(REPO / "config" / "smooth_wheel.yaml")
    grouser = load_config(REPO / "config" / "grouser_16x10.yaml")
    clipped = replace(grouser, dynamic=replace(grouser.dynamic, clip_negative_stress=True),
                      name="grouser_16x10 + clip_negative_stress")
    return [smooth, grouser, clipped]


def bench_run(cfg, duration_s: float, repeat: int, loop: str) -> dict:
    _loop(loop)
    n = int(round(duration_s * cfg.run.sample_rate_Hz))
    VirtualTestbed(cfg, seed=0).advance(10)          # numba's code loaded before timing
    setup, run, run_cpu, setup_cpu, memo = [], [], [], [], []
    for _ in range(repeat):
        # the set-up as a first run at this operating point pays it: tables memo off
        os.environ[CACHE_ENV] = "0"
        c0, t0 = time.process_time(), time.perf_counter()
        tb = VirtualTestbed(cfg, seed=0)
        c1, t1 = time.process_time(), time.perf_counter()
        os.environ.pop(CACHE_ENV)
        tb.advance(n)
        c2, t2 = time.process_time(), time.perf_counter()
        setup.append(t1 - t0)
        setup_cpu.append(c1 - c0)
        run.append(t2 - t1)
        run_cpu.append(c2 - c1)
        t3 = time.perf_counter()
        VirtualTestbed(cfg, seed=0)                 # again: the memo's tables
        memo.append(time.perf_counter() - t3)
    total = [a + b for a, b in zip(setup, run)]
    total_cpu = [a + b for a, b in zip(setup_cpu, run_cpu)]
    return {
        "preset": cfg.name, "loop": loop, "duration_s": duration_s, "samples": n,
        "rtf_excl": [duration_s / x for x in run], "rtf_incl": [duration_s / x for x in total],
        "rtf_excl_cpu": [duration_s / x for x in run_cpu],
        "rtf_incl_cpu": [duration_s / x for x in total_cpu],
        "setup_ms": [1e3 * x for x in setup], "setup_memo_ms": [1e3 * x for x in memo],
        "setup_s": min(setup), "run_s": min(run),
        "rtf_including_setup": duration_s / min(total),
        "rtf_excluding_setup": duration_s / min(run),
        "rtf_including_setup_median": duration_s / statistics.median(total),
        "rtf_excluding_setup_median": duration_s / statistics.median(run),
        "us_per_sample": 1e6 * min(run) / n,
    }


_COLD = r"""
import json, os, sys, time
t0 = time.perf_counter()
from terra_ros.core import testbed, testbed_kernel
from terra_ros.core.config import load_config
cfg = load_config(sys.argv[1])
t1 = time.perf_counter()
if testbed_kernel.use_compiled():         # numba's compiled code loaded from its cache
    testbed.VirtualTestbed(cfg.with_overrides(load_N=cfg.rig.normal_load_N * 1.01)).advance(2)
t2 = time.perf_counter()
c2 = time.process_time()
tb = testbed.VirtualTestbed(cfg, seed=0)
t3 = time.perf_counter()
tb.advance(int(round(float(sys.argv[2]) * cfg.run.sample_rate_Hz)))
t4 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "kernel_load_s": t2 - t1, "setup_s": t3 - t2,
                  "run_s": t4 - t3, "cpu_s": time.process_time() - c2}))
"""


def bench_cold(preset: str, duration_s: float, repeat: int, loop: str) -> dict:
    """A fresh process: import, kernel load, set-up and one run, each timed."""
    env = dict(os.environ, **{testbed_kernel.ENV: loop})
    res = []
    for _ in range(repeat):
        out = subprocess.run([sys.executable, "-c", _COLD, str(REPO / "config" / f"{preset}.yaml"),
                              str(duration_s)], capture_output=True, text=True, env=env,
                             cwd=REPO, check=True)
        res.append(json.loads(out.stdout.strip().splitlines()[-1]))
    incl = [duration_s / (r["setup_s"] + r["run_s"]) for r in res]
    return {"preset": preset, "loop": loop, "rtf_incl_setup": incl,
            "rtf_incl_setup_cpu": [duration_s / r["cpu_s"] for r in res],
            "setup_ms": [1e3 * r["setup_s"] for r in res],
            "kernel_load_s": [r["kernel_load_s"] for r in res],
            "import_s": [r["import_s"] for r in res]}


def bench_stream(cfg, duration_s: float, block: int, repeat: int) -> dict:
    """advance() in small blocks, as the wheel_sim node does (10 ms timer at 1 kHz: 10)."""
    n = int(round(duration_s * cfg.run.sample_rate_Hz)) // block * block
    VirtualTestbed(cfg, seed=0).advance(block)
    best = float("inf")
    for _ in range(repeat):
        tb = VirtualTestbed(cfg, seed=0)
        t0 = time.perf_counter()
        for _ in range(n // block):
            tb.advance(block)
        best = min(best, time.perf_counter() - t0)
    return {"preset": cfg.name, "loop": os.environ.get(testbed_kernel.ENV, "auto"),
            "block": block, "rtf": n / cfg.run.sample_rate_Hz / best,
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
    load0 = os.getloadavg()
    loops = [lp for lp in LOOPS if lp == "python" or testbed_kernel.use_compiled()]
    runs = [bench_run(cfg, args.duration, args.repeat, lp) for cfg in cases for lp in loops]
    cold = [bench_cold(p, args.duration, max(1, min(args.repeat, 3)), lp)
            for p in ("smooth_wheel", "grouser_16x10") for lp in loops]
    forces = [bench_forces(cfg, args.repeat) for cfg in cases[:2]]
    stream = []
    for lp in loops:
        _loop(lp)
        stream += [bench_stream(cfg, min(args.duration, 5.0), b, args.repeat)
                   for cfg in cases[:2] for b in (10, 100)]
    load = os.getloadavg()
    if args.json:
        print(json.dumps({"runs": runs, "cold": cold, "stream": stream, "forces": forces,
                          "load_average": [load0[0], load[0]]}, indent=1))
        return 0
    print(f"virtual testbed, {args.duration:g} s at 1 kHz, median (min-max) of {args.repeat} "
          f"runs, one process, one core; {os.cpu_count()} cores, load average "
          f"{load0[0]:.2f} at the start, {load[0]:.2f} at the end")
    print("real-time factor = simulated s / wall s (and / CPU s of this process: less "
          "sensitive to other load); set-up = static sinkage + force tables, built (memo "
          "off) and found in the memo")
    print(f"{'preset':<38} {'loop':<9} {'set-up':>8} {'memo':>7} {'RTF excl. set-up':>22} "
          f"{'(by CPU)':>22} {'RTF incl. set-up':>22} {'(by CPU)':>22}")
    by = {(r["preset"], r["loop"]): r for r in runs}
    for r in runs:
        print(f"{r['preset']:<38} {r['loop']:<9} {statistics.median(r['setup_ms']):6.1f}ms "
              f"{statistics.median(r['setup_memo_ms']):5.2f}ms "
              f"{_mm(r['rtf_excl']):>22} {_mm(r['rtf_excl_cpu']):>22} "
              f"{_mm(r['rtf_incl']):>22} {_mm(r['rtf_incl_cpu']):>22}")
    if "compiled" in loops:
        print("compiled / python, ratio of the medians (same run):")
        for cfg in cases:
            c, p = by[(cfg.name, "compiled")], by[(cfg.name, "python")]
            print(f"  {cfg.name:<36} excl. set-up "
                  f"{statistics.median(c['rtf_excl']) / statistics.median(p['rtf_excl']):5.1f}x"
                  f" (CPU {statistics.median(c['rtf_excl_cpu']) / statistics.median(p['rtf_excl_cpu']):4.1f}x)"
                  f"   incl. set-up "
                  f"{statistics.median(c['rtf_incl']) / statistics.median(p['rtf_incl']):5.1f}x"
                  f" (CPU {statistics.median(c['rtf_incl_cpu']) / statistics.median(p['rtf_incl_cpu']):4.1f}x)")
    print()
    print(f"cold: a fresh process, one {args.duration:g} s run including the set-up "
          "(import and kernel load timed apart); RTF by wall and by CPU")
    for r in cold:
        print(f"{r['preset']:<38} {r['loop']:<9} {statistics.median(r['setup_ms']):6.1f}ms "
              f"{_mm(r['rtf_incl_setup']):>22} {_mm(r['rtf_incl_setup_cpu']):>22}   kernel load "
              f"{statistics.median(r['kernel_load_s']):.2f}s, import "
              f"{statistics.median(r['import_s']):.2f}s")
    print()
    print("streaming: advance() in blocks (the wheel_sim node's 10 ms timer at 1 kHz = 10)")
    for r in stream:
        print(f"{r['preset']:<38} {r['loop']:<9} blocks of {r['block']:>3}: "
              f"{r['us_per_call']:7.0f}us per call {r['rtf']:7.0f}x")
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
