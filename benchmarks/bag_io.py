#!/usr/bin/env python3
"""Bag I/O speed and size: write_bag / read_bag on a 1 kHz contract bag (prints figures).

    .venv/bin/python benchmarks/bag_io.py [--seconds 20] [--level 19]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from terra_ros.core import bagio  # noqa: E402
from terra_ros.core.config import contract_config_dict, load_config  # noqa: E402
from terra_ros.core.testbed import simulate  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--level", type=int, default=None, help="zstd level (default: rosbags')")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cfg = load_config(REPO / "config" / "grouser_16x10.yaml").with_overrides(load_N=48, slip=0.35)
    cfg = replace(cfg, sensor=replace(cfg.sensor, enabled=True))
    block = simulate(cfg, duration_s=args.seconds, seed=1)
    n_msgs = 4 * len(block)
    best_w = best_r = float("inf")
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeat):
            out = Path(tmp) / f"b{k}"
            t0 = time.perf_counter()
            bagio.write_bag(out, block, contract_config_dict(cfg), truth={"bench": True},
                            compression_level=args.level)
            best_w = min(best_w, time.perf_counter() - t0)
            t0 = time.perf_counter()
            data = bagio.read_bag(out)
            best_r = min(best_r, time.perf_counter() - t0)
            assert len(data) == len(block)
        size = bagio.bag_size_bytes(out)
    print(f"bag: {args.seconds:g} s at {cfg.run.sample_rate_Hz:g} Hz = {n_msgs} measurement messages "
          f"(+ /sim/samples), zstd level {args.level or 'default'}")
    print(f"write_bag: {best_w:.3f} s  ({n_msgs / best_w:,.0f} msg/s, {args.seconds / best_w:.0f}x real time)")
    print(f"read_bag:  {best_r:.3f} s  ({n_msgs / best_r:,.0f} msg/s, {args.seconds / best_r:.0f}x real time)")
    print(f"size: {size / 1e6:.2f} MB ({size / len(block):.0f} bytes per sample of 4 messages)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
