"""Speed of the online estimator (prints figures; never a timed unit test).

Against the pre-issue-9 implementation (benchmarks/_estimator_v0.py, a deliberate
duplicate kept for this comparison) in the same run, on the same data: contract-only
sources (terra_ros.core.synth: undeclared eta/filter, soil_prior off the truth), a smooth
wheel at 15 N and a 16x10 grouser wheel at 48 N, 1 kHz, ``--duration`` s.

* offline real-time factor of :func:`estimate_arrays` (CPU time, median and min-max of
  ``--repeat`` runs);
* live cost: CPU share of one core at 1 kHz input of the per-sample path
  ``OnlineEstimator.update(Sample)`` (what the node calls), median per-sample cost.

With ``--accuracy`` it also prints accuracy/consistency for the target cases (priors off
the truth) and the observability of (phi, K); ``--bundled`` estimates every bundled bag.

``--bag BAG [BAG ...]``: ``terra-ros estimate BAG --json`` itself, in this process, streamed
(the default) and ``--no-stream`` (the whole bag read first, then estimate_arrays with its
10 Hz history: the command before streaming) in the same run: the command's own real-time
factor (estimation only, the bag's reading apart), the streamed one with reading, and the
wall time of the whole call (median, min-max of ``--repeat``).  Make 1 kHz bags with e.g.
``terra-ros record --config config/smooth_wheel.yaml --slip 0.5 --duration 30 --out B``.

Run: .venv/bin/python benchmarks/bench_estimator.py [--duration 20] [--repeat 3] [--accuracy]
     .venv/bin/python benchmarks/bench_estimator.py --bag B1 B2 --repeat 3
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _estimator_v0 as v0  # noqa: E402
from terra_ros.core import synth  # noqa: E402
from terra_ros.core.config import config_from_contract_yaml, contract_config_dict, load_config  # noqa: E402
from terra_ros.core.estimator import EstimatorParams, OnlineEstimator, Sample, estimate_arrays  # noqa: E402
from terra_ros.core.testbed import simulate  # noqa: E402

CASES = (("smooth 15 N, slip 0.5", "config/smooth_wheel.yaml", 15.0, 0.5, None),
         ("grouser 16x10 48 N, slip 0.5", "config/grouser_16x10.yaml", 48.0, 0.5, 1.15))
SOURCES = (("smooth 15 N", synth.SourceDraw("smooth", 70.0, 30.0, 0.025, 0.6, True, (1, -1, 1),
                                             0.5, 15.0, 1)),
           ("grouser 16x10 48 N", synth.SourceDraw("grouser", 90.0, 27.0, 0.02, 1.1, True,
                                                    (-1, 1, -1), 0.5, 48.0, 2)))


def _cpu(fn):
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--accuracy", action="store_true", help="also print accuracy/consistency")
    ap.add_argument("--bundled", action="store_true",
                    help="also estimate every bundled bag (bags/) and compare with its /sim/truth")
    ap.add_argument("--bag", nargs="+", metavar="BAG", help="time `terra-ros estimate BAG` only")
    ap.add_argument("--params", metavar="FILE", help="estimator parameters YAML for --bag")
    args = ap.parse_args()
    if args.bag:
        return cli_bags(args.bag, args.repeat, args.params)
    if args.accuracy:
        accuracy()
    if args.bundled:
        bundled()
    params = EstimatorParams()
    print(f"estimator: filterpy UKF, {params.update_rate_Hz:g} Hz filter updates, 1 kHz input, "
          f"{args.duration:g} s per source; load average {os.getloadavg()[0]:.1f} "
          f"(CPU times, so the load matters less than for wall times)")
    for label, d in SOURCES:
        cfg, blk = synth.simulate_source(d, duration_s=args.duration)
        decl = synth.declared_config(synth.contract_document(cfg, d))
        arrays = synth.drop_channels(blk, "all")
        rtf = {}
        for name, fn in (("new", lambda: estimate_arrays(decl, arrays, params)),
                         ("old", lambda: v0.estimate_arrays(decl, arrays))):
            cpu = np.array([_cpu(fn) for _ in range(args.repeat)])
            rtf[name] = args.duration / cpu
        print(f"{label}: offline real-time factor new {np.median(rtf['new']):.0f}x "
              f"({rtf['new'].min():.0f}-{rtf['new'].max():.0f}), old {np.median(rtf['old']):.0f}x "
              f"({rtf['old'].min():.0f}-{rtf['old'].max():.0f}); new/old "
              f"{np.median(rtf['new']) / np.median(rtf['old']):.2f}")
        rows = [tuple(map(float, r)) for r in zip(*(getattr(blk, f) for f in Sample._fields))]
        share = {}
        for name, cls, S in (("new", OnlineEstimator, Sample), ("old", v0.OnlineEstimator, v0.Sample)):
            vals = []
            for _ in range(args.repeat):
                est = cls(decl)
                samples = [S(*r) for r in rows]
                vals.append(_cpu(lambda: [est.update(x) for x in samples]) / args.duration)
            share[name] = np.array(vals) * 100
        print(f"  live per-sample path at 1 kHz: new {np.median(share['new']):.1f} % of one core "
              f"({share['new'].min():.1f}-{share['new'].max():.1f}), old "
              f"{np.median(share['old']):.1f} % ({share['old'].min():.1f}-{share['old'].max():.1f}); "
              f"new/old {np.median(share['new']) / np.median(share['old']):.2f}")


def cli_bags(paths, repeat: int, params=None) -> None:
    """`terra-ros estimate BAG --json` streamed and --no-stream, in this process."""
    import contextlib
    import io
    import json

    from terra_ros.cli import main as cli
    extra = ["--params", params] if params else []
    print(f"terra-ros estimate BAG --json{' --params ' + params if params else ''}: "
          f"{repeat} runs each; load average {os.getloadavg()[0]:.1f}")
    for path in paths:
        res = {}
        for mode, flag in (("streamed", []), ("--no-stream", ["--no-stream"])):
            rows = []
            for _ in range(repeat):
                buf = io.StringIO()
                t0, c0 = time.perf_counter(), time.process_time()
                with contextlib.redirect_stdout(buf):
                    rc = cli(["estimate", path, "--json", "--no-progress"] + flag + extra)
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                if rc != 0:
                    raise SystemExit(f"estimate {path} failed")
                out = json.loads(buf.getvalue())
                rows.append((out["realtime_factor"], out.get("realtime_factor_with_reading"),
                             out["duration_s"] / wall, out, out["duration_s"] / cpu))
            res[mode] = rows
            est = np.array([r[0] for r in rows])
            whole = np.array([r[2] for r in rows])
            read = [r[1] for r in rows if r[1] is not None]
            print(f"  {Path(path).name} {mode:<12} {rows[0][3]['duration_s']:.0f} s: estimation "
                  f"{np.median(est):.0f}x ({est.min():.0f}-{est.max():.0f})"
                  + (f", with reading {np.median(read):.0f}x" if read else "")
                  + f", whole call {np.median(whole):.0f}x ({whole.min():.0f}-{whole.max():.0f}); "
                  f"whole call by CPU time {np.median([r[4] for r in rows]):.0f}x")
        a, b = res["streamed"][0][3], res["--no-stream"][0][3]
        same = {k: v for k, v in a.items() if not k.startswith("realtime")} == \
            {k: v for k, v in b.items() if not k.startswith("realtime")}
        ratio = np.median([r[0] for r in res["streamed"]]) / np.median([r[0] for r in res["--no-stream"]])
        wratio = np.median([r[2] for r in res["streamed"]]) / np.median([r[2] for r in res["--no-stream"]])
        cratio = np.median([r[4] for r in res["streamed"]]) / np.median([r[4] for r in res["--no-stream"]])
        print(f"    streamed/--no-stream: estimation {ratio:.2f}, whole call {wratio:.2f} "
              f"(by CPU {cratio:.2f}); "
              f"same result: {same}")


def _truth(cfg, blk, t, phase):
    i = min(int(np.searchsorted(blk.t_s, t)), len(blk) - 1)
    m = (blk.t_s > t - 2.0) & (blk.t_s <= t)
    out = {"kphi_prime": cfg.soil.kphi_prime, "phi_deg": cfg.soil.phi_deg, "K_m": cfg.soil.K_m,
           "amplitude_Pa": float(blk.amplitude_Pa[m].mean()), "omega_rad_s": float(blk.omega_rad_s[i])}
    if phase:
        ref = (cfg.wheel.grouser_count * blk.wheel_angle_rad[i] if cfg.wheel.has_grousers
               else blk.omega_rad_s[i] * blk.t_s[i])
        out["phase_rad"] = float(blk.phase_arg_rad[i] - ref)
    return out


def _report(label, cfg, blk, hist, t_acc, t_ss, phase=True):
    e = next((h for h in hist if h.t_s >= t_acc), hist[-1])
    tr = _truth(cfg, blk, e.t_s, phase)
    cells = []
    for n, tv in tr.items():
        v, s = e.values[n]
        err = (v - tv) if n in ("phi_deg", "phase_rad") else (v / tv - 1) * 100
        unit = " deg" if n == "phi_deg" else (" rad" if n == "phase_rad" else " %")
        if n == "phase_rad":
            err = (err + np.pi) % (2 * np.pi) - np.pi
        hits = []
        for h in hist:
            if h.t_s < t_ss:
                continue
            d = h.values[n][0] - _truth(cfg, blk, h.t_s, phase)[n]
            if n == "phase_rad":
                d = (d + np.pi) % (2 * np.pi) - np.pi
            hits.append(abs(d) <= 2 * h.values[n][1])
        cells.append(f"{n} {v:.4g}+-{s:.2g} (err {err:+.2f}{unit}, in 2sd {np.mean(hits) * 100:.0f} %)")
    print(f"{label} @ {e.t_s:.1f} s:\n    " + "\n    ".join(cells))


def accuracy() -> None:
    from terra_ros.core.estimator import observability, simulate_slip_sweep

    def declared(cfg):
        """The run's document with its soil_prior off the truth (k'phi -30 %, phi +4, K +40 %)."""
        doc = contract_config_dict(cfg)
        doc["soil_prior"].update(kphi_prime=0.7 * cfg.soil.kphi_prime, phi_deg=cfg.soil.phi_deg + 4.0,
                                 K_m=1.4 * cfg.soil.K_m)
        return config_from_contract_yaml(yaml.safe_dump(doc))

    for label, preset, load, slip, eta in CASES:
        cfg = load_config(preset).with_overrides(load_N=load, slip=slip, eta=eta)
        cfg = replace(cfg, sensor=replace(cfg.sensor, enabled=True))
        blk = simulate(cfg, duration_s=14, seed=3)
        _, hist = estimate_arrays(declared(cfg), blk)
        _report(label + " (prior off the preset soil)", cfg, blk, hist, 10.0, 4.0)
    rng = np.random.default_rng(20261212)
    for k in range(3):
        soil = {"kphi_prime": float(rng.uniform(45.0, 120.0)), "phi_deg": float(rng.uniform(24.0, 34.0)),
                "K_m": float(np.exp(rng.uniform(np.log(0.015), np.log(0.045))))}
        base = load_config(CASES[0][1]).with_overrides(slip=0.1)
        base = replace(base, sensor=replace(base.sensor, enabled=True))
        cfg = replace(base, soil=replace(base.soil, **soil))
        blk = simulate_slip_sweep(cfg, (0.1, 0.4, 0.7, 0.9), 5.0, seed=7)
        _, hist = estimate_arrays(declared(cfg), blk)        # prior off the truth
        s = ", ".join(f"{a}={b:.4g}" for a, b in soil.items())
        _report(f"random soil {k} ({s}), smooth 15 N, slip 0.1/0.4/0.7/0.9 x 5 s", cfg, blk, hist,
                20.0, 17.0, phase=False)
    cfg = load_config(CASES[0][1])
    for slips in ([0.5], [0.2, 0.5, 0.8], [0.1, 0.4, 0.7, 0.9]):
        o = observability(cfg, slips)
        print(f"observability at slips {slips}: condition number {o['condition_number']:.3g}, "
              f"corr(phi, K) {o['corr_phi_K']:.5f}, std per filter update: phi {o['std_phi_deg']:.3g} deg, "
              f"ln K {o['std_ln_K']:.3g}, ln k'phi {o['std_ln_kphi']:.3g}")


def bundled() -> None:
    """Final estimates of every bundled bag against its /sim/truth (fixed slip each)."""
    from pathlib import Path

    from terra_ros.commands.estimate import _truth
    from terra_ros.core.bagio import read_bag

    names = ("kphi_prime", "phi_deg", "K_m", "amplitude_Pa", "omega_rad_s")
    inside = {n: [] for n in names}
    print("bundled bags (final estimate; err in % or deg; * = truth outside 2 sigma; "
          "h = held near prior):")
    for path in sorted(p for p in Path("bags").iterdir() if (p / "metadata.yaml").is_file()):
        bag = read_bag(path)
        final, _ = estimate_arrays(bag.config, bag)
        truth = _truth(bag)
        doc = bag.truth or {}
        for n in ("amplitude_Pa", "omega_rad_s"):
            if isinstance(doc.get(n), (int, float)):
                truth[n] = float(doc[n])
        cells = []
        for n in names:
            if not isinstance(truth.get(n), float):
                cells.append(f"{n} ?")
                continue
            v, s = final.values[n]
            err = v - truth[n] if n == "phi_deg" else (v / truth[n] - 1) * 100
            ok = abs(v - truth[n]) <= 2 * s
            inside[n].append(ok)
            mark = ("" if ok else "*") + ("h" if n in final.held else "")
            cells.append(f"{n} {err:+.2f}{mark}")
        print(f"  {path.name:<16} " + "  ".join(cells))
    print("  truth inside 2 sigma: " + ", ".join(
        f"{n} {sum(v)}/{len(v)}" for n, v in inside.items()))


if __name__ == "__main__":
    main()
