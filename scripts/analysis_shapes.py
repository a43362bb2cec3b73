#!/usr/bin/env python3
"""`terra-ros analyze`'s core on effects shaped unlike its catalogue (issue 15, item 5).

    .venv/bin/python scripts/analysis_shapes.py --seeds 1-3            # every shape, 20 s runs
    .venv/bin/python scripts/analysis_shapes.py --shapes runout_drift --seeds 1-5

The shapes (terra_ros/core/analysis/shaped_runs.py): stick-slip friction, arctan friction,
raised-cosine soil changes with 0-5 s ramps, runout whose frequency drifts, a density
variation with an exponential covariance, runout and a soil change at once, and no effect.
Each run is written as a contract bag that declares only the contract's keys (the filter
applied, not declared), read back and analysed.  A run passes when the kinds reported are
exactly the kinds injected (no extra, none missing).  For periodic effects the line the
diagnosis measured nearest the injected mean frequency is printed with its 1-sigma.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from analysis_sweep import seeds_of  # noqa: E402  (the same --seeds syntax)
from terra_ros.core.analysis.shaped_runs import EXPECTED  # noqa: E402


def one(job) -> dict:
    shape, seed, duration = job
    from terra_ros.core import bagio
    from terra_ros.core.analysis import RunData, analyze, to_json
    from terra_ros.core.analysis.shaped_runs import shaped_run

    t0 = time.perf_counter()
    block, declared, truth = shaped_run(shape, seed, duration)
    with tempfile.TemporaryDirectory() as d:
        bagio.write_bag(Path(d) / "bag", block, declared, truth=truth, truth_samples=False)
        j = to_json(analyze(RunData.from_bag(bagio.read_bag(Path(d) / "bag", sim=False))))
    kinds = sorted(e["kind"] for e in j["effects"])
    want = sorted(truth["expected"])
    line = None
    for f in truth["frequencies_rad_s"]:
        peaks = [p for p in (j.get("diagnosis_before") or {}).get("peaks", [])
                 if p.get("frequency_rad_s")]
        if peaks:
            p = min(peaks, key=lambda p: abs(p["frequency_rad_s"] - f))
            line = {"true_mean_rad_s": f, "measured_rad_s": p["frequency_rad_s"],
                    "sigma_rad_s": p.get("frequency_sigma_rad_s"), "channel": p.get("channel")}
    return {"shape": shape, "seed": seed, "ok": kinds == want, "kinds": kinds, "want": want,
            "missing": sorted(set(want) - set(kinds)), "extra": sorted(set(kinds) - set(want)),
            "effects": truth["effects"], "line": line, "conclusion": j["conclusion"],
            "wall_s": time.perf_counter() - t0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shapes", default=",".join(EXPECTED), help="comma-separated, from "
                    + ",".join(EXPECTED))
    ap.add_argument("--seeds", default="1-3")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per run")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", metavar="FILE", help="also write every run's record here")
    a = ap.parse_args(argv)
    shapes = [s for s in a.shapes.split(",") if s]
    for s in shapes:
        if s not in EXPECTED:
            print(f"analysis_shapes: error: unknown shape {s!r}", file=sys.stderr)
            return 2
    jobs = [(s, k, a.duration) for s in shapes for k in seeds_of(a.seeds)]
    t0 = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(max_workers=max(1, a.workers)) as pool:
        for r in pool.map(one, jobs):
            rows.append(r)
            ln = r["line"]
            fl = (f"  line {ln['measured_rad_s']:.4g} +- {ln['sigma_rad_s']:.2g} rad/s "
                  f"(injected mean {ln['true_mean_rad_s']:.4g})" if ln else "")
            print(f"{r['shape']:<16} seed {r['seed']:<3} {'ok  ' if r['ok'] else 'MISS'} "
                  f"found {r['kinds'] or '-'} want {r['want'] or '-'}{fl}  "
                  f"({r['wall_s']:.0f} s)", flush=True)
    print(f"\n{'shape':<16} right kinds, nothing extra   missing   extra")
    for s in shapes:
        rs = [r for r in rows if r["shape"] == s]
        print(f"{s:<16} {sum(r['ok'] for r in rs):>3}/{len(rs):<24} "
              f"{sum(bool(r['missing']) for r in rs):>3}      {sum(bool(r['extra']) for r in rs):>3}")
    print(f"{len(rows)} runs, {time.perf_counter() - t0:.0f} s wall")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
