"""Benchmark (not a test): does the estimator node keep up with 1 kHz contract input, and
at what CPU cost?

Starts wheel_sim (real time, wall-clock stamps, one sample per ``--tick`` of publishing: its
default 1 ms, or 0.02 for 20-sample bursts) and the estimator as separate processes over
DDS on loopback, listens to /terra/estimate/kphi_prime and /diagnostics, and prints

* the CPU share of the estimator (and of the simulator) over the measurement window,
  median (min-max) of ``--repeat`` runs,
* the same for the reference implementation in the same run (``--reference COMMIT``, default
  3a16558 = before the polled raw input; its terra_ros/ is unpacked with ``git archive`` and
  the node started from there), and the ratio,
* the latency from a sample's stamp to the estimate that includes it (median, p99), and
  the samples the node accepted against those published.

    .venv/bin/python benchmarks/bench_estimator_node.py [--seconds 15] [--repeat 2] [--tick 0.001]
    .venv/bin/python benchmarks/bench_estimator_node.py --reference none     # current only
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from geometry_msgs.msg import Vector3Stamped  # noqa: E402

from terra_ros.core.estimator import EstimatorParams  # noqa: E402
from terra_ros.nodes import domains, msgs, resolve_config  # noqa: E402
from terra_ros.nodes.childproc import die_with_parent  # noqa: E402
from terra_ros.nodes.monitor import Rig, node_command  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

TICK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK      # utime + stime


def pct(values, q):
    v = sorted(values)
    return v[min(len(v) - 1, int(q * (len(v) - 1) + 0.5))]


def reference_tree(commit: str, root: Path) -> Path:
    """terra_ros/ and config/ of ``commit`` unpacked under ``root`` (the node runs from there)."""
    repo = Path(__file__).resolve().parents[1]
    out = root / f"ref_{commit}"
    out.mkdir(parents=True, exist_ok=True)
    arch = subprocess.run(["git", "-C", str(repo), "archive", commit, "terra_ros", "config"],
                          check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(out)], input=arch, check=True)
    return out


def run_once(domain_id: int, args, tree: Path | None) -> dict:
    """One simulator + one estimator (from ``tree``, default this checkout) on a domain."""
    sim = {"config": "smooth_wheel.yaml", "load_N": 15.0, "slip": 0.5, "sensor_noise": True,
           "publish_period_s": args.tick, "batch_period_s": max(args.tick, 0.02)}
    rows = []
    with Rig(domain_id, sim, start_estimator=False) as rig:
        m = rig.monitor
        m.node.create_subscription(
            Vector3Stamped, msgs.estimate_topic("kphi_prime"),
            lambda msg: rows.append((msgs.stamp_to_ns(msg.header.stamp) * 1e-9, time.time())), 100)
        cmd = node_command("estimator", {"publish_rate_Hz": args.publish_rate})
        rig.est = subprocess.Popen(cmd, env=rig.env, cwd=str(tree or REPO),
                                   stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
                                   start_new_session=True, preexec_fn=die_with_parent)
        if not m.wait_for(lambda: rows, timeout=90):
            raise SystemExit("no estimate within 90 s")
        time.sleep(args.warmup)
        n0 = len(rows)
        d0 = m.diagnostics[-1]["values"]
        c_est0, c_sim0, w0 = cpu_seconds(rig.est.pid), cpu_seconds(rig.sim.pid), time.monotonic()
        time.sleep(args.seconds)
        wall = time.monotonic() - w0
        c_est, c_sim = cpu_seconds(rig.est.pid) - c_est0, cpu_seconds(rig.sim.pid) - c_sim0
        d1 = m.diagnostics[-1]
        lagged = m.truth.get("lagged_samples", 0)
    lat = [(r - s) * 1e3 for s, r in rows[n0:]] or [float("nan")]
    accepted = int(d1["values"]["samples_accepted"]) - int(d0["samples_accepted"])
    return {"est": c_est / wall, "sim": c_sim / wall, "wall": wall, "lat": lat,
            "accepted_per_s": accepted / wall, "diag": d1, "lagged": lagged}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=15.0, help="measurement window [s]")
    ap.add_argument("--warmup", type=float, default=4.0, help="seconds before measuring")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--tick", type=float, default=0.001,
                    help="wheel_sim publish_period_s (0.001: one sample a tick, its default)")
    ap.add_argument("--publish-rate", type=float, default=20.0, help="estimator publish_rate_Hz")
    ap.add_argument("--reference", default="3a16558",
                    help="git commit of the reference node ('none': current only)")
    args = ap.parse_args()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    params = EstimatorParams.from_yaml(resolve_config("estimator.yaml"))
    print(f"estimator node at 1 kHz x 4 topics, wheel_sim tick {args.tick * 1e3:g} ms, "
          f"{args.seconds:g} s measured x {args.repeat}, publish_rate {args.publish_rate:g} Hz, "
          f"filter update {params.update_rate_Hz:g} Hz; {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.1f} at start")
    trees = [("current", None)]
    with tempfile.TemporaryDirectory(prefix="terra_bench_node_") as tmp:
        if args.reference != "none":
            trees.append((f"reference {args.reference}", reference_tree(args.reference, Path(tmp))))
        res = {name: [] for name, _ in trees}
        with domains.acquire() as lease:
            for _ in range(args.repeat):
                for name, tree in trees:
                    res[name].append(run_once(lease.domain_id, args, tree))
    med = {}
    for name, runs in res.items():
        est = [100 * r["est"] for r in runs]
        med[name] = statistics.median(est)
        lat = [x for r in runs for x in r["lat"]]
        r = runs[-1]
        print(f"  {name:<18} estimator CPU {med[name]:5.1f} % of one core ({min(est):.1f}-{max(est):.1f}); "
              f"wheel_sim {100 * statistics.median(x['sim'] for x in runs):.1f} %; accepted "
              f"{statistics.median(x['accepted_per_s'] for x in runs):.0f} samples/s; latency stamp -> "
              f"estimate median {statistics.median(lat):.0f} ms, p99 {pct(lat, 0.99):.0f} ms; "
              f"sim skipped {r['lagged']}")
        print(f"  {'':<18} {r['diag']['level']}: {r['diag']['message'][:160]}")
    if len(med) == 2:
        cur, ref = med.values()
        print(f"  current/reference CPU: {cur / ref:.2f}")
    print(f"  load average at end {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
