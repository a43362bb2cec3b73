"""Estimator accuracy and consistency on contract-only sources, over random draws (issue 9).

Each draw (terra_ros.core.synth): soil k'phi 40-120, phi 24-36 deg, K 10-50 mm, eta 0.5-1.35,
smooth or grouser wheel, the thesis filter applied or not -- none of it declared; soil_prior
off the truth (k'phi +-30 %, phi +-4 deg, K +-40 %).  Prints per mode the share of draws with
k'phi within the tolerance (10 % all channels, 15 % with a channel missing), the truth inside
+-2 sigma, omega within 3 %, and for phi/K at one slip the share reported "held near prior".

    .venv/bin/python benchmarks/bench_estimator_draws.py --draws 20 --mode all
    .venv/bin/python benchmarks/bench_estimator_draws.py --draws 20 --mode no_sinkage --old
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from terra_ros.core import synth  # noqa: E402
from terra_ros.core.estimator import EstimatorParams, estimate_arrays  # noqa: E402


def run_draw(d, mode, duration_s, params=None, old=False):
    cfg, blk = synth.simulate_source(d, duration_s=duration_s)
    decl = synth.declared_config(synth.contract_document(cfg, d))
    arrays = synth.drop_channels(blk, mode)
    t0 = time.perf_counter()
    if old:
        import _estimator_v0 as v0
        try:
            final, _ = v0.estimate_arrays(decl, arrays)
        except Exception as exc:       # noqa: BLE001 - report what the old one did
            return {"refused": f"{type(exc).__name__}: {exc}"}
        if final is None:
            return {"refused": "no sample was usable"}
    else:
        final, _ = estimate_arrays(decl, arrays, params)
    wall = time.perf_counter() - t0
    v = final.values
    k, sk = v["kphi_prime"]
    om, som = v["omega_rad_s"]
    om_true = float(np.mean(blk.omega_rad_s[-200:]))
    out = {"wheel": d.wheel, "filtered": d.filtered, "eta": d.eta, "kphi_true": cfg.soil.kphi_prime,
           "kphi": k, "kphi_std": sk, "kphi_err": k / cfg.soil.kphi_prime - 1,
           "kphi_z": (k - cfg.soil.kphi_prime) / sk, "omega_err": om / om_true - 1,
           "phi_z": (v["phi_deg"][0] - cfg.soil.phi_deg) / v["phi_deg"][1],
           "K_z": (v["K_m"][0] - cfg.soil.K_m) / v["K_m"][1], "held": list(final.held),
           "wall_s": wall}
    if "eta" in v:
        out["eta_est"] = v["eta"][0]
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=20)
    ap.add_argument("--mode", choices=synth.MODES, default="all")
    ap.add_argument("--duration", type=float, default=12.0)
    ap.add_argument("--seed", type=int, default=20261218)
    ap.add_argument("--old", action="store_true", help="also run the pre-issue-9 estimator")
    ap.add_argument("--no-eta", action="store_true", help="eta not a state (carried at 0.85)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="an estimator option (flat key), e.g. --set no_sinkage_kphi_floor_rel=0")
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--params", metavar="FILE", help="estimator parameters YAML (default: built-in)")
    args = ap.parse_args(argv)
    params = EstimatorParams.from_yaml(args.params) if args.params else EstimatorParams()
    if args.no_eta:
        params = replace(params, estimate_eta=False)
    if args.set:                      # --set KEY=VALUE on top (flat keys, YAML values)
        import yaml
        opts = {k: yaml.safe_load(v) for k, v in (kv.split("=", 1) for kv in args.set)}
        parsed = EstimatorParams.from_dict(opts)          # coerced and checked
        params = replace(params, **{k: getattr(parsed, k) for k in opts})
    rng = np.random.default_rng(args.seed)
    draws = [synth.draw_source(rng) for _ in range(args.draws)]
    tol = 0.10 if args.mode == "all" else 0.15
    rows = {"new": [], "old": []}
    for i, d in enumerate(draws):
        r = run_draw(d, args.mode, args.duration, params)
        rows["new"].append(r)
        line = (f"draw {i:2d} {d.wheel:7s} filt={int(d.filtered)} eta={d.eta:.2f} "
                f"k'phi {r['kphi_true']:6.1f} -> {r['kphi']:6.1f} +- {r['kphi_std']:5.1f} "
                f"({100 * r['kphi_err']:+5.1f} %, {r['kphi_z']:+5.2f} sigma) "
                f"omega {100 * r['omega_err']:+5.2f} %  held {','.join(r['held']) or '-'}")
        if args.old:
            ro = run_draw(d, args.mode, args.duration, old=True)
            rows["old"].append(ro)
            line += ("  | old: refused" if "refused" in ro else
                     f"  | old {100 * ro['kphi_err']:+5.1f} % {ro['kphi_z']:+5.1f} sigma")
        print(line, flush=True)
    print(f"\nmode {args.mode}, {args.draws} draws, {args.duration:g} s each "
          f"(load {os.getloadavg()[0]:.1f})")
    print("| estimator | k'phi within {:.0f} % | truth inside +-2 sigma | omega within 3 % | "
          "phi held near prior | refused |".format(100 * tol))
    print("|---|---|---|---|---|---|")
    for name, rs in rows.items():
        if not rs:
            continue
        ok = [r for r in rs if "refused" not in r]
        n = len(rs)
        if ok:
            within = sum(abs(r["kphi_err"]) <= tol for r in ok) / n
            inside = sum(abs(r["kphi_z"]) <= 2 for r in ok) / n
            omega = sum(abs(r["omega_err"]) <= 0.03 for r in ok) / n
            held = sum("phi_deg" in r["held"] for r in ok) / n
            worst = max(abs(r["kphi_z"]) for r in ok)
            print(f"| {name} | {100 * within:.0f} % | {100 * inside:.0f} % (worst {worst:.1f} sigma) "
                  f"| {100 * omega:.0f} % | {100 * held:.0f} % | {n - len(ok)} |")
        else:
            print(f"| {name} | - | - | - | - | {n} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
