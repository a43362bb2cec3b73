#!/usr/bin/env python3
"""Benchmark of `terra-ros steady` on the CMU smooth-wheel trials (prints figures; not a test).

    .venv/bin/python benchmarks/bench_steady.py              # 3 runs of the whole command
    .venv/bin/python benchmarks/bench_steady.py --runs 1 --json

1. The whole command as a user runs it (a new process: imports, the loop with the nested
   leave-one-slip-level-out and the other geometry, report with figures and JSON): wall time
   median and min-max over ``--runs``, and the CPU time of the child.  Target: < 2 min on 2 cores.
2. The steady solve itself, tabulated and vectorised (one force_parts call per slip level on a
   contact-sinkage grid, inverted by interpolation) against a per-trial root search with
   brentq on the same model.force_parts (testbed.static_sinkage): time ratio and the largest
   difference in the solved sinkage, in the same run.
The load average is printed with the figures: the machine is shared.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from terra_ros.core import steady as st  # noqa: E402
from terra_ros.core import testbed  # noqa: E402
from terra_ros.core.testbed import static_sinkage  # noqa: E402

TRIALS = REPO / "terra_ros" / "data" / "cmu_single_wheel" / "smooth_wheel_trials.csv"
PRESET = REPO / "config" / "cmu_smooth_wheel.yaml"


def whole_command(runs: int) -> dict:
    walls, cpus = [], []
    for _ in range(runs):
        with tempfile.TemporaryDirectory() as d:
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "terra_ros.cli", "steady", str(TRIALS),
                                "--config", str(PRESET), "--report", d, "--json", "--quiet"],
                               capture_output=True, text=True, cwd=REPO)
            walls.append(time.perf_counter() - t0)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
            if r.returncode != 0:
                raise SystemExit(f"terra-ros steady failed: {r.stderr.strip()}")
    return {"runs": runs, "wall_median_s": statistics.median(walls), "wall_min_s": min(walls),
            "wall_max_s": max(walls), "cpu_median_s": statistics.median(cpus)}


def solve_ratio(repeat: int = 5) -> dict:
    pre = st.load_preset(PRESET)
    cfg, s = pre.cfg, pre.settings
    tr, _ = st.read_trials(TRIALS, cfg.wheel, s)
    mp = st.ModelPoint(cfg.soil, cfg.contact)
    t_tab, t_root = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        tab = st.steady_state(tr, cfg.wheel, mp, s.nodes, s.grid_points)["z_contact_m"]
        t_tab.append(time.perf_counter() - t0)
        if hasattr(testbed, "clear_cache"):
            testbed.clear_cache()          # the per-process memo would hand back old roots
        t0 = time.perf_counter()
        root = np.array([static_sinkage(replace(cfg, contact=mp.contact), slip=float(tr.level_slip[lv]),
                                        load_N=float(w))
                         for lv, w in zip(tr.level, tr.normal_force_N)])
        t_root.append(time.perf_counter() - t0)
    return {"trials": len(tr), "tabulated_s": min(t_tab), "root_search_s": min(t_root),
            "speed_ratio": min(t_root) / min(t_tab),
            "max_sinkage_difference_m": float(np.max(np.abs(tab - root)))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    load0 = os.getloadavg()
    out = {"load_average_start": load0, "solve": solve_ratio(), "command": whole_command(a.runs),
           "load_average_end": os.getloadavg(), "cpus": os.cpu_count()}
    if a.json:
        print(json.dumps(out, indent=1))
        return 0
    c, s = out["command"], out["solve"]
    print(f"terra-ros steady (15 CMU trials, report + JSON), {c['runs']} runs: wall median "
          f"{c['wall_median_s']:.1f} s (min {c['wall_min_s']:.1f}, max {c['wall_max_s']:.1f}), "
          f"CPU median {c['cpu_median_s']:.1f} s; target < 120 s")
    print(f"steady solve of {s['trials']} trials: tabulated {s['tabulated_s'] * 1e3:.1f} ms, "
          f"per-trial brentq {s['root_search_s'] * 1e3:.1f} ms: {s['speed_ratio']:.0f}x faster, "
          f"max sinkage difference {s['max_sinkage_difference_m'] * 1e6:.2f} um")
    print(f"load average {load0[0]:.1f} at start, {out['load_average_end'][0]:.1f} at end "
          f"({out['cpus']} cores)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
