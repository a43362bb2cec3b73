"""Benchmark (not a test): does the estimator node keep up with 1 kHz contract input?

Starts wheel_sim (real time, wall-clock stamps) and the estimator as separate processes over
DDS on loopback, listens to /terra/estimate/kphi_prime, and prints

* the CPU share of the estimator (and of the simulator) over the measurement window,
* the backlog, as the latency over the window (a queue that grows makes it grow),
* the latency from a sample's stamp to the estimate that includes it: receive time of the
  estimate minus its stamp (the centre of the newest averaging block), median and p99, and
  the same from the newest sample in that block (stamp + half a block).

    .venv/bin/python benchmarks/bench_estimator_node.py [--seconds 20] [--publish-rate 20]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from geometry_msgs.msg import Vector3Stamped  # noqa: E402

from terra_ros.core.estimator import EstimatorParams  # noqa: E402
from terra_ros.nodes import msgs, resolve_config  # noqa: E402
from terra_ros.nodes.monitor import Rig  # noqa: E402

TICK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK      # utime + stime


def pct(values, q):
    v = sorted(values)
    return v[min(len(v) - 1, int(q * (len(v) - 1) + 0.5))]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="measurement window [s]")
    ap.add_argument("--warmup", type=float, default=4.0, help="seconds before measuring")
    ap.add_argument("--publish-rate", type=float, default=20.0, help="estimator publish_rate_Hz")
    ap.add_argument("--domain-id", type=int, default=1 + os.getpid() % 100)
    args = ap.parse_args()

    params = EstimatorParams.from_yaml(resolve_config("estimator.yaml"))
    sim = {"config": "smooth_wheel.yaml", "load_N": 15.0, "slip": 0.5, "sensor_noise": True}
    rows = []
    with Rig(args.domain_id, sim, {"publish_rate_Hz": args.publish_rate}, rate_factor=1.0) as rig:
        m = rig.monitor
        m.node.create_subscription(
            Vector3Stamped, msgs.estimate_topic("kphi_prime"),
            lambda msg: rows.append((msgs.stamp_to_ns(msg.header.stamp) * 1e-9, time.time())), 100)
        if not m.wait_for(lambda: rows, timeout=60):
            print("no estimate within 60 s", file=sys.stderr)
            return 1
        time.sleep(args.warmup)
        n0 = len(rows)
        c_est0, c_sim0, w0 = cpu_seconds(rig.est.pid), cpu_seconds(rig.sim.pid), time.monotonic()
        time.sleep(args.seconds)
        wall = time.monotonic() - w0
        c_est, c_sim = cpu_seconds(rig.est.pid) - c_est0, cpu_seconds(rig.sim.pid) - c_sim0
        lagged = m.truth.get("lagged_samples", 0)
        diag = m.diagnostics[-1]
    lat = [(r - s) * 1e3 for s, r in rows[n0:]]
    half_block_ms = 0.5e3 / params.update_rate_Hz
    print(f"estimator node at 1 kHz x 4 topics, {wall:.1f} s measured, publish_rate {args.publish_rate:g} Hz, "
          f"filter update {params.update_rate_Hz:g} Hz")
    print(f"  CPU share: estimator {100 * c_est / wall:.1f} % of one core, wheel_sim {100 * c_sim / wall:.1f} %"
          f"  ({os.cpu_count()} cores; load average {os.getloadavg()[0]:.1f})")
    print(f"  latency stamp -> estimate received (n = {len(lat)}): median {statistics.median(lat):.1f} ms, "
          f"p99 {pct(lat, 0.99):.1f} ms, max {max(lat):.1f} ms")
    lat_new = [x - half_block_ms for x in lat]
    print(f"  from the newest sample in the estimate (stamp + {half_block_ms:g} ms): median "
          f"{statistics.median(lat_new):.1f} ms, p99 {pct(lat_new, 0.99):.1f} ms")
    k = len(lat) // 3
    if k:
        thirds = [statistics.median(lat[i * k:(i + 1) * k]) for i in range(3)]
        print("  backlog: latency median per third of the window " +
              " / ".join(f"{x:.1f}" for x in thirds) + " ms (a backlog would make it grow)")
    print(f"  estimator: {diag['level']}: {diag['message']}")
    print(f"  samples accepted {diag['values']['samples_accepted']}, unpaired "
          f"{diag['values']['unpaired_dropped']}; simulator skipped {lagged} samples when starved")
    return 0


if __name__ == "__main__":
    sys.exit(main())
