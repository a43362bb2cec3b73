#!/usr/bin/env python3
"""Run `terra-ros analyze`'s core on generated grouser bags over many noise seeds and count.

    .venv/bin/python scripts/analysis_sweep.py --seeds 1-20                  # no effect
    .venv/bin/python scripts/analysis_sweep.py --seeds 1-5 --effect friction # a real effect

Each run: terra_ros.core.analysis.effect_bags.generated_run (the soil off the preset, random
eta and slip, sensor noise, the 5 Hz filter applied but not declared, the grouser term
declared), written as a contract bag in a temporary directory, read back (never /sim/), and
analysed.  With ``--effect none`` a run passes when the conclusion is "no significant
unexplained effect"; with an effect it passes when exactly one effect is reported and it is
of the injected kind.  Prints one line per run and the counts.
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

from terra_ros.core.analysis.effect_bags import GENERATOR_PRESETS, INJECTED_KINDS  # noqa: E402


def seeds_of(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out += list(range(int(a), int(b) + 1))
        else:
            out.append(int(part))
    return out


def one(args) -> dict:
    preset, seed, effect, duration = args
    from terra_ros.core import bagio
    from terra_ros.core.analysis import RunData, analyze
    from terra_ros.core.analysis.effect_bags import write_generated_bag

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        truth = write_generated_bag(Path(d) / "bag", preset, seed, effect, duration)
        data = RunData.from_bag(bagio.read_bag(Path(d) / "bag", sim=False))
        res = analyze(data)
    kinds = [e["kind"] for e in res["effects"]]
    want = INJECTED_KINDS[effect]
    ok = (not kinds) if want is None else (kinds == [want])
    post = res["declared_model"].get("soil_posterior") or {}
    return {"preset": preset, "seed": seed, "effect": effect, "ok": ok,
            "conclusion": res["conclusion"], "kinds": kinds,
            "model_form_lines": len(res["model_form_residuals"]),
            "n_eff_held_out": res["split"]["n_eff_held_out"],
            "held_out_samples": int(res["_internal"]["ev"].test.sum()),
            "phi_K_ridge": post.get("phi_K_ridge"),
            "truth": {k: truth[k] for k in ("soil", "eta", "slip", "effects")},
            "fitted": res["declared_model"]["fitted"], "wall_s": time.perf_counter() - t0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1-20", help="e.g. 1-20 or 1,4,9 (default 1-20)")
    ap.add_argument("--presets", default="16x10,16x23,32x10",
                    help=f"comma-separated, from {','.join(GENERATOR_PRESETS)}")
    ap.add_argument("--effect", default="none", choices=list(INJECTED_KINDS))
    ap.add_argument("--duration", type=float, default=15.0, help="simulated seconds per run")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", metavar="FILE", help="also write every run's record here")
    a = ap.parse_args(argv)
    presets = a.presets.split(",")
    for p in presets:
        if p not in GENERATOR_PRESETS:
            print(f"analysis_sweep: error: unknown preset {p!r}", file=sys.stderr)
            return 2
    jobs = [(p, s, a.effect, a.duration) for s in seeds_of(a.seeds) for p in presets]
    t0 = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(max_workers=max(1, a.workers)) as pool:
        for r in pool.map(one, jobs):
            rows.append(r)
            print(f"{r['preset']:>6} seed {r['seed']:3d} {'PASS' if r['ok'] else 'FAIL'}: "
                  f"{r['conclusion']} (model-form lines {r['model_form_lines']}, "
                  f"n_eff held-out {r['n_eff_held_out']:.0f} of {r['held_out_samples']}, "
                  f"ridge {r['phi_K_ridge']}, {r['wall_s']:.0f} s)", flush=True)
    n_ok = sum(r["ok"] for r in rows)
    want = ("no significant unexplained effect" if a.effect == "none"
            else f"exactly one effect, of kind {INJECTED_KINDS[a.effect]}")
    print(f"\n{a.effect}: {want}: {n_ok} of {len(rows)} runs ({n_ok / len(rows):.0%}); "
          + "; ".join(f"{p}: {sum(r['ok'] for r in rows if r['preset'] == p)}/"
                      f"{sum(r['preset'] == p for r in rows)}" for p in presets)
          + f"; {time.perf_counter() - t0:.0f} s wall")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
