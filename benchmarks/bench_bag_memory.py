#!/usr/bin/env python3
"""Peak memory of `record` and `estimate` against the bag's length (prints figures).

    .venv/bin/python benchmarks/bench_bag_memory.py                   # 1 and 10 min bags
    .venv/bin/python benchmarks/bench_bag_memory.py --minutes 1,10,30 --no-estimate

For each length, in a fresh process each (peak RSS = the child's ru_maxrss):

* ``record`` streamed (terra_ros.commands.record.make_bag(stream=True): two passes, one
  simulated second at a time into bagio.BagWriter) and in memory (stream=False, the
  implementation before issue 13: the whole run as one SampleBlock, then write_bag);
* ``terra-ros estimate BAG --json`` on the streamed bag: streamed (bagio.BagStream chunk by
  chunk into estimator.ArrayFeed, the default) and ``--no-stream`` (the whole bag read
  first, the implementation before the streaming reader), in the same run.

The bags are written under /tmp (``--dir``) and removed afterwards unless ``--keep``.
The figure that matters is how peak RSS grows from the shortest to the longest bag.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

_RECORD = r"""
import json, resource, sys, time
from terra_ros.commands.record import make_bag
from terra_ros.core.config import load_config
cfg = load_config(sys.argv[1])
t0 = time.perf_counter()
s = make_bag(cfg, sys.argv[2], duration_s=float(sys.argv[3]), seed=1, stream=sys.argv[4] == "1",
             overwrite=True)
print(json.dumps({"samples": s["samples"], "size_MB": s["size_bytes"] / 1e6,
                  "wall_s": time.perf_counter() - t0,
                  "peak_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def _child(cmd: list[str], env=None) -> tuple[dict | None, float, float]:
    """Run cmd; (its JSON line or None, wall s, peak RSS MB of that child)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t0 = time.perf_counter()
    out = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise SystemExit(f"{' '.join(cmd[:4])}... failed: {out.stderr.strip()[-400:]}")
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    # ru_maxrss of the children is the largest so far: run the smallest case first
    res = None
    for line in reversed(out.stdout.strip().splitlines()):
        try:
            res = json.loads(line)
            break
        except ValueError:
            continue
    return res, wall, max(peak, before) / 1024


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", default="1,10", help="bag lengths [min], comma-separated")
    ap.add_argument("--preset", default="config/smooth_wheel.yaml")
    ap.add_argument("--dir", help="where the bags go (default: a new directory under /tmp)")
    ap.add_argument("--no-estimate", action="store_true")
    ap.add_argument("--no-in-memory", action="store_true", help="skip the in-memory record")
    ap.add_argument("--keep", action="store_true", help="keep the bags")
    args = ap.parse_args(argv)
    root = Path(args.dir) if args.dir else Path(tempfile.mkdtemp(prefix="terra_bag_memory_"))
    minutes = sorted(float(m) for m in args.minutes.split(","))
    print(f"peak RSS against bag length ({args.preset}, 1 kHz); {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.2f}")
    print("(each figure from a fresh process; peak RSS is the process' ru_maxrss)")
    rows = []
    try:
        modes = [("record streamed", "1")] + ([] if args.no_in_memory else [("record in memory", "0")])
        for label, flag in modes:
            for m in minutes:
                bag = root / f"{label.split()[-1]}_{m:g}min"
                res, wall, _ = _child([sys.executable, "-c", _RECORD, args.preset, str(bag),
                                       str(60 * m), flag])
                rows.append((label, m, res["peak_MB"], wall, f"{res['size_MB']:.1f} MB bag"))
                print(f"  {label:<18} {m:5g} min: peak RSS {res['peak_MB']:7.1f} MB, "
                      f"wall {wall:6.1f} s, {res['size_MB']:.1f} MB bag "
                      f"(load {os.getloadavg()[0]:.1f})", flush=True)
        if not args.no_estimate:
            est = (r"import resource, runpy, sys; sys.argv = ['terra-ros', 'estimate', sys.argv[1], "
                   r"'--json', '--no-progress'] + sys.argv[2:];"
                   r"from terra_ros.cli import main; rc = main(sys.argv[1:]);"
                   r"print('{\"peak_MB\": %f}' % (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024))")
            for label, extra in (("estimate streamed", []), ("estimate --no-stream", ["--no-stream"])):
                for m in minutes:
                    bag = root / f"streamed_{m:g}min"
                    res, wall, _ = _child([sys.executable, "-c", est, str(bag)] + extra)
                    rows.append((label, m, res["peak_MB"], wall, ""))
                    print(f"  {label:<20} {m:5g} min: peak RSS {res['peak_MB']:7.1f} MB, "
                          f"wall {wall:6.1f} s (load {os.getloadavg()[0]:.1f})", flush=True)
    finally:
        if not args.keep and not args.dir:
            shutil.rmtree(root, ignore_errors=True)
    print("growth from the shortest to the longest bag:")
    for label in dict.fromkeys(r[0] for r in rows):
        r = [x for x in rows if x[0] == label]
        print(f"  {label:<18} {r[0][2]:7.1f} MB -> {r[-1][2]:7.1f} MB "
              f"({r[-1][2] / r[0][2]:.2f}x for {r[-1][1] / r[0][1]:g}x the length)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
