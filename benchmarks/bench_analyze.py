#!/usr/bin/env python3
"""Wall and CPU time of `terra-ros analyze` on effect bags: this implementation against the
reference paths, in the same run (prints figures; not a test).

    .venv/bin/python benchmarks/bench_analyze.py                       # 40 s runout bag
    .venv/bin/python benchmarks/bench_analyze.py --bags runout,undeclared_oscillation \\
        --duration 40 --repeat 3 --dir /tmp/effect_bags

Bags are made with scripts/make_effect_bags.py into ``--dir`` (default: a directory under
/tmp; never in the repository) when missing.  Each bag is analysed in a fresh process
(``terra-ros analyze BAG --json --quiet``) with

* ``current``:   the compiled RK4 loop, the per-process table memo, simulations in threads;
* ``reference``: TERRA_ROS_TESTBED_KERNEL=python, TERRA_ROS_TESTBED_CACHE=0,
  TERRA_ROS_ANALYSIS_THREADS=1 (the Python loop, tables rebuilt per simulation, one by
  one: the implementation before issue 13);

and the figures are median (min-max) wall time and CPU time (user + system of the child),
the ratio reference/current of the medians, and whether both found the same effects with
the same parameters.  The load average is printed with every line.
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

VARIANTS = {
    "current": {},
    "reference": {"TERRA_ROS_TESTBED_KERNEL": "python", "TERRA_ROS_TESTBED_CACHE": "0",
                  "TERRA_ROS_ANALYSIS_THREADS": "1"},
}


def _child_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def analyze_once(bag: Path, variant: str) -> dict:
    env = dict(os.environ, **VARIANTS[variant])
    c0, t0 = _child_cpu(), time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "terra_ros.cli", "analyze", str(bag), "--json",
                          "--quiet"], capture_output=True, text=True, env=env, cwd=REPO)
    wall, cpu = time.perf_counter() - t0, _child_cpu() - c0
    if out.returncode != 0:
        raise SystemExit(f"analyze {bag} ({variant}) failed: {out.stderr.strip()[-400:]}")
    res = json.loads(out.stdout)
    found = [(e["name"], {k: round(v, 12) if isinstance(v, float) else v
                          for k, v in e["parameters"].items()}) for e in res["effects"]]
    return {"wall_s": wall, "cpu_s": cpu, "effects": found, "conclusion": res["conclusion"],
            "load": os.getloadavg()[0]}


def _mm(xs, unit="s") -> str:
    return f"{statistics.median(xs):6.1f}{unit} ({min(xs):.1f}-{max(xs):.1f})"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bags", default="runout", help="comma-separated effect bag names "
                    "(terra_ros.core.analysis.effect_bags.SPECS)")
    ap.add_argument("--duration", type=float, default=40.0, help="bag length [s] (default 40)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--dir", help="where the bags are / are made (default: under /tmp)")
    ap.add_argument("--variants", default="current,reference")
    args = ap.parse_args(argv)
    root = Path(args.dir) if args.dir else Path(tempfile.gettempdir()) / f"terra_effect_bags_{args.duration:g}s"
    names = args.bags.split(",")
    missing = [n for n in names if not (root / n).exists()]
    if missing:
        subprocess.run([sys.executable, str(REPO / "scripts" / "make_effect_bags.py"), str(root),
                        "--only", ",".join(missing), "--duration", f"{args.duration:g}"],
                       check=True, cwd=REPO)
    variants = args.variants.split(",")
    print(f"terra-ros analyze, {args.duration:g} s 1 kHz effect bags, {args.repeat} runs each, "
          f"{os.cpu_count()} cores; load average {os.getloadavg()[0]:.2f} at the start")
    print(f"{'bag':<24} {'variant':<10} {'wall median (min-max)':>24} "
          f"{'CPU median (min-max)':>24}  load  found")
    for n in names:
        runs = {v: [] for v in variants}
        for _ in range(args.repeat):
            for v in variants:        # interleaved: both see the same load
                runs[v].append(analyze_once(root / n, v))
        for v in variants:
            r = runs[v]
            loads = [x["load"] for x in r]
            eff = ", ".join(name for name, _ in r[0]["effects"]) or "none"
            print(f"{n:<24} {v:<10} {_mm([x['wall_s'] for x in r]):>24} "
                  f"{_mm([x['cpu_s'] for x in r]):>24} {min(loads):4.1f}-{max(loads):.1f}  {eff}")
        if "current" in runs and "reference" in runs:
            c, ref = runs["current"], runs["reference"]
            ratio_w = (statistics.median(x["wall_s"] for x in ref)
                       / statistics.median(x["wall_s"] for x in c))
            ratio_c = (statistics.median(x["cpu_s"] for x in ref)
                       / statistics.median(x["cpu_s"] for x in c))
            same = all(x["effects"] == ref[0]["effects"] for x in c + ref)
            print(f"{'':<24} reference/current: wall {ratio_w:.1f}x, CPU {ratio_c:.1f}x; "
                  f"same effects and parameters in every run: {'yes' if same else 'NO'}")
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
