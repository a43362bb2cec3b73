#!/usr/bin/env python3
"""Speed of the published loop's simulations, this implementation against the reference in
the same run, and (``--full``) one cold run of scripts/published_loop.py (prints figures).

    .venv/bin/python benchmarks/bench_published.py                 # per-simulation figures
    .venv/bin/python benchmarks/bench_published.py --full          # + the cold loop (minutes)

Per simulation: ``terra_ros.core.published.simulate_point`` over every published operating
point for ``--params`` grid parameter sets, in a fresh process per variant and repeat:

* ``current``:   compiled RK4 loop, per-process memo of force tables / static sinkages /
  presets;
* ``reference``: TERRA_ROS_TESTBED_KERNEL=python, TERRA_ROS_TESTBED_CACHE=0 and the preset
  read from YAML for every simulation (the implementation before issue 13).

Figures: CPU and wall time per simulation, median (min-max) over ``--repeat`` processes,
and the reference/current ratio of the medians.  ``--full`` runs the whole loop cold
(``--no-cache``, report written under /tmp) with ``--workers`` processes and prints its
wall and CPU time.  The load average is printed with every figure.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

_SIMS = r"""
import json, os, sys, time
from terra_ros.core import published as P
from terra_ros.core.config import load_config
if sys.argv[1] == "reference":
    P._preset = lambda rel: load_config(P.REPO / rel)      # YAML read per simulation
pts = P.operating_points()
grid = P.grid_params()
sel = [grid[k] for k in range(0, len(grid), max(1, len(grid) // int(sys.argv[2])))][:int(sys.argv[2])]
P.simulate_point(pts[0], sel[0])          # imports and the compiled code loaded: not timed
c0, t0 = time.process_time(), time.perf_counter()
n = 0
for prm in sel:
    for pt in pts:
        P.simulate_point(pt, prm)
        n += 1
print(json.dumps({"n": n, "cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - t0}))
"""

VARIANTS = {"current": {},
            "reference": {"TERRA_ROS_TESTBED_KERNEL": "python", "TERRA_ROS_TESTBED_CACHE": "0"}}


def per_simulation(variant: str, n_params: int) -> dict:
    env = dict(os.environ, **VARIANTS[variant])
    out = subprocess.run([sys.executable, "-c", _SIMS, variant, str(n_params)], env=env, cwd=REPO,
                         capture_output=True, text=True, check=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    return {"cpu_ms": 1e3 * r["cpu_s"] / r["n"], "wall_ms": 1e3 * r["wall_s"] / r["n"],
            "n": r["n"], "load": os.getloadavg()[0]}


def full_loop(workers: int) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="terra_published_"))
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, str(REPO / "scripts" / "published_loop.py"), "--no-cache",
                    "--workers", str(workers), "--out", str(tmp / "published_loop.md")],
                   cwd=REPO, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "report": str(tmp / "published_loop.md"),
            "load": os.getloadavg()[0]}


def _mm(xs, fmt="{:.1f}") -> str:
    return f"{fmt.format(statistics.median(xs))} ({fmt.format(min(xs))}-{fmt.format(max(xs))})"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", type=int, default=2, help="grid parameter sets per process")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--full", action="store_true", help="also one cold run of the whole loop")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    print(f"published loop simulations (20 s, 1 kHz, augmented model), {os.cpu_count()} cores; "
          f"load average {os.getloadavg()[0]:.2f} at the start")
    runs = {v: [] for v in VARIANTS}
    for _ in range(args.repeat):
        for v in VARIANTS:               # interleaved: both see the same load
            runs[v].append(per_simulation(v, args.params))
    for v, r in runs.items():
        print(f"  {v:<10} per simulation: CPU {_mm([x['cpu_ms'] for x in r])} ms, wall "
              f"{_mm([x['wall_ms'] for x in r])} ms  ({r[0]['n']} simulations per process, "
              f"load {min(x['load'] for x in r):.1f}-{max(x['load'] for x in r):.1f})")
    med = {v: statistics.median(x["cpu_ms"] for x in r) for v, r in runs.items()}
    medw = {v: statistics.median(x["wall_ms"] for x in r) for v, r in runs.items()}
    print(f"  reference/current: CPU {med['reference'] / med['current']:.1f}x, "
          f"wall {medw['reference'] / medw['current']:.1f}x")
    if args.full:
        r = full_loop(args.workers)
        print(f"cold published loop (scripts/published_loop.py --no-cache, {args.workers} "
              f"workers): wall {r['wall_s'] / 60:.2f} min, CPU {r['cpu_s'] / 60:.2f} min, "
              f"load average {r['load']:.2f} at the end; report {r['report']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
