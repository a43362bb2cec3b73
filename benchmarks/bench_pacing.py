#!/usr/bin/env python3
"""What a depth-5 best-effort subscriber (what `ros2 topic hz` uses) receives of wheel_sim's
1 kHz wheel/wrench, and what the pacing costs the simulator in CPU (issue 10 item 4).

For each publishing tick (``publish_period_s``; 0.02 = the old 20-sample bursts) a fresh
wheel_sim runs on its own domain for ``--seconds``; a best-effort, depth-5 subscriber in this
process counts what arrives, against the stamps published (1 per ms).  CPU is the simulator's
utime + stime from /proc over the same window.  Run on an idle machine for real figures; the
load average is printed with them.

  .venv/bin/python benchmarks/bench_pacing.py --seconds 6 --ticks 0.02 0.005 0.002 0.001
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from terra_ros.nodes import domains, msgs                       # noqa: E402
from terra_ros.nodes.monitor import (RateCounter, local_env, share_received,   # noqa: E402
                                     start_node, stop_process)


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure_share(domain_id: int, tick_s: float, seconds: float, warmup_s: float = 3.0,
                  log=None, estimator: bool = False) -> dict:
    """Run one wheel_sim with ``publish_period_s = tick_s``; count what a depth-5 BE
    subscriber gets over ``seconds`` (after ``warmup_s``); the simulator's CPU share (and,
    with ``estimator``, that of an estimator node fed by it: its cost of smaller bursts)."""
    env = local_env(domain_id)
    c = RateCounter(domain_id)
    est = start_node("estimator", {}, env, log=log) if estimator else None
    sim = start_node("wheel_sim", {"publish_period_s": tick_s, "batch_period_s": max(tick_s, 0.02),
                                   "sensor_noise": True}, env, log=log)
    try:
        end = time.monotonic() + 60
        while c.node.count_publishers(msgs.WRENCH_TOPIC) < 1 and time.monotonic() < end:
            time.sleep(0.1)
        time.sleep(warmup_s)
        c.counting = True
        t0, cpu0 = time.monotonic(), cpu_s(sim.pid)
        ecpu0 = cpu_s(est.pid) if est else 0.0
        time.sleep(seconds)
        c.counting = False
        wall, cpu = time.monotonic() - t0, cpu_s(sim.pid) - cpu0
        ecpu = (cpu_s(est.pid) - ecpu0) / wall if est else float("nan")
        share, got, published = share_received(c.stamps)
        return {"tick_s": tick_s, "share": share, "received": got, "published": published,
                "sim_cpu": cpu / wall, "est_cpu": ecpu}
    finally:
        stop_process(sim)
        stop_process(est)
        c.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--ticks", type=float, nargs="+", default=[0.02, 0.005, 0.002, 0.001])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--estimator", action="store_true",
                    help="also run an estimator node on the stream and report its CPU")
    args = ap.parse_args(argv)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    rows = []
    with domains.acquire() as lease:
        for tick in args.ticks:
            runs = [measure_share(lease.domain_id, tick, args.seconds, estimator=args.estimator)
                    for _ in range(args.repeat)]
            shares = [r["share"] for r in runs]
            cpus = [r["sim_cpu"] for r in runs]
            rows.append((tick, statistics.median(shares), min(shares), max(shares),
                         statistics.median(cpus), runs[-1],
                         statistics.median(r["est_cpu"] for r in runs)))
    base = next((r[4] for r in rows if r[0] == 0.02), None)
    ebase = next((r[6] for r in rows if r[0] == 0.02), None)
    print(f"{'tick':>8} {'received (median, min-max)':>28} {'':>13} {'sim CPU':>9} {'vs 20 ms':>9}"
          + (f" {'estimator CPU':>14} {'vs 20 ms':>9}" if args.estimator else ""))
    for tick, med, lo, hi, cpu, last, ecpu in rows:
        ratio = f"{cpu / base:.2f}x" if base else "-"
        line = (f"{tick * 1e3:6.1f}ms {100 * med:9.1f} % ({100 * lo:.1f}-{100 * hi:.1f}) "
                f"{last['received']:>6}/{last['published']:<6} {100 * cpu:7.1f} % {ratio:>9}")
        if args.estimator:
            eratio = f"{ecpu / ebase:.2f}x" if ebase else "-"
            line += f" {100 * ecpu:12.1f} % {eratio:>9}"
        print(line)
    print(f"load average at end: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
