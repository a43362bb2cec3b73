#!/usr/bin/env python3
"""Reproduce the "RMS Proposed Model" columns of thesis Tables 4.3, 4.4, 4.5, 5.2 and 5.3.

Each run is one operating point of the published tables (terra_ros/data/thesis_tables.yaml):
the preset of the table, its normal load and slip, and the eta that goes with the run
(ERRATA 8).  The virtual testbed runs for ``--duration`` seconds (default 20 s) from the
settled start; the mean-adjusted RMS of each channel is taken over the second half (the
thesis' windows are the spans of its figures, after the transient).  The sensor model is off:
the thesis' model column is the raw simulation.

    .venv/bin/python scripts/reproduce_tables.py            # writes docs/reproduction.md
    .venv/bin/python scripts/reproduce_tables.py --stdout   # prints it instead
    .venv/bin/python scripts/reproduce_tables.py --readings # grouser cells under each reading
                                                            # of docs/grouser.md (Markdown)

The rig's moving mass is not published (ERRATA 7); the presets use 15 kg and the generated
document also shows every cell at 5 kg to show how little the choice matters.
"""
from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from terra_ros.core import provenance  # noqa: E402
from terra_ros.core.config import load_config  # noqa: E402
from terra_ros.core.testbed import simulate, summarize  # noqa: E402
from terra_ros.data import rms_cells  # noqa: E402

TABLES = ("4.3", "4.4", "4.5", "5.2", "5.3")
GROUSER_TABLES = ("5.2", "5.3")
TOLERANCE = 0.25
DEFAULT_DURATION_S = 20.0
MASSES_KG = (15.0, 5.0)
_UNITS = {"sinkage_m": (1e3, "mm"), "drawbar_pull_N": (1.0, "N"), "normal_force_N": (1.0, "N")}
_LABEL = {"sinkage_m": "sinkage", "drawbar_pull_N": "drawbar pull", "normal_force_N": "normal force"}


def runs_of(cells):
    """Group the table cells into simulation runs: (preset, load, slip, eta) -> cells."""
    runs: dict[tuple, list[dict]] = {}
    for c in cells:
        runs.setdefault((c["preset"], c["normal_load_N"], c["slip"], c["eta"]), []).append(c)
    return runs


def simulate_run(key, duration_s=DEFAULT_DURATION_S, mass_kg=None, seed=0, reading=None):
    """Mean-adjusted RMS (second half of the run) of one published operating point.

    ``reading``: a :class:`terra_ros.core.model.GrouserReading` to use in this process
    (default: the model's own)."""
    if reading is not None:
        from terra_ros.core import model
        model.GROUSER_READING = reading
    preset, load, slip, eta = key
    cfg = load_config(REPO / preset).with_overrides(load_N=load, slip=slip, eta=eta,
                                                     duration_s=duration_s)
    if mass_kg is not None:
        cfg = replace(cfg, rig=replace(cfg.rig, moving_mass_kg=float(mass_kg)))
    summary = summarize(simulate(cfg, seed=seed))
    summary["moving_mass_kg"] = cfg.rig.moving_mass_kg
    return summary


def _job(args):
    return simulate_run(*args)


def reproduce(tables=TABLES, duration_s=DEFAULT_DURATION_S, mass_kg=None, workers=2,
              reading=None):
    """One row per published model cell: the thesis value, ours, the relative difference."""
    cells = rms_cells("model", tables)
    runs = runs_of(cells)
    keys = list(runs)
    jobs = [(k, duration_s, mass_kg, 0, reading) for k in keys]
    if workers and workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            results = list(pool.map(_job, jobs))
    else:
        results = [_job(j) for j in jobs]
    rows = []
    for key, res in zip(keys, results):
        for c in runs[key]:
            ours = res["rms"][c["channel"]]
            rows.append({**c, "ours": ours, "rel_diff": ours / c["value"] - 1.0,
                         "mean": res["mean"], "window_s": res["window_s"]})
    return rows


def fraction_within(rows, tol=TOLERANCE) -> float:
    return sum(abs(r["rel_diff"]) <= tol for r in rows) / len(rows)


def _omega_range(rows):
    """Smallest and largest oscillation frequency [rad/s] of the runs in ``rows``."""
    from terra_ros.core.model import oscillation_frequency
    w = [oscillation_frequency(load_config(REPO / k[0]).with_overrides(slip=k[2], eta=k[3]))
         for k in runs_of(rows)]
    return min(w), max(w)


def render(rows, rows_alt, experimental, duration_s) -> str:
    exp = {(e["table"], e["slip"], e["channel"]): e["value"] for e in experimental}
    alt = {(r["table"], r["slip"], r["channel"]): r["ours"] for r in rows_alt}
    n_in = sum(abs(r["rel_diff"]) <= TOLERANCE for r in rows)
    n_in_alt = sum(abs(r["rel_diff"]) <= TOLERANCE for r in rows_alt)
    absd = sorted(abs(r["rel_diff"]) for r in rows)
    median = absd[len(absd) // 2]
    out = [
        "# Reproduction of the thesis' RMS model columns",
        "",
        "Generated by `.venv/bin/python scripts/reproduce_tables.py` (do not edit by hand).",
        "",
        "Ours: the virtual testbed (`terra_ros.core.testbed.simulate`) at each published",
        "operating point, with the table's preset (`config/smooth_wheel.yaml` for Tables",
        "4.3-4.5, `config/grouser_16x10.yaml` for Tables 5.2 and 5.3), its normal load and slip,",
        "and the eta of the run (ERRATA 8: 15 N: 0.85; 48 N: 0.5, and 0.85 at slip 0.95; 64 N: 0.6;",
        f"grouser 66 N and 48 N: 1.15).  The grouser term's reading: docs/grouser.md.  {duration_s:g} s simulated at 1 kHz from the settled start, RMS",
        "about the mean (mean-adjusted, as in the thesis) over the second half of the run.",
        "No sensor noise or filter.  Thesis: the \"RMS Proposed Model\" column as printed",
        "(`terra_ros/data/thesis_tables.yaml`); the \"RMS Experimental\" column is shown for",
        "context only.  Relative difference = ours / thesis - 1.",
        "",
        "Rig masses: the thesis does not publish them (ERRATA 7).  The moving mass (rig side +",
        "counterbalance + pulley, as one lumped mass) is **15 kg** in the presets, with the",
        "800 N s/m damper; the last columns repeat every cell with a 5 kg moving mass.",
        "",
        "## Summary",
        "",
        f"* cells within +-{TOLERANCE:.0%} of the thesis model column: **{n_in} of {len(rows)}** "
        f"({n_in / len(rows):.0%}) with 15 kg; {n_in_alt} of {len(rows_alt)} with 5 kg",
        f"* median |relative difference|: {median:.1%}",
        "* per table (within +-25% / cells; median relative difference): " + "; ".join(
            f"{t}: {sum(abs(r['rel_diff']) <= TOLERANCE for r in rows if r['table'] == t)}/"
            f"{sum(r['table'] == t for r in rows)}, "
            f"{sorted(r['rel_diff'] for r in rows if r['table'] == t)[sum(r['table'] == t for r in rows) // 2]:+.1%}"
            for t in dict.fromkeys(r["table"] for r in rows)),
        "* cells outside +-25%: " + (", ".join(
            f"Table {r['table']} {r['normal_load_N']:g} N slip {r['slip']:.2f} "
            f"{_LABEL[r['channel']]} ({r['rel_diff']:+.0%})"
            for r in rows if abs(r["rel_diff"]) > TOLERANCE) or "none"),
        "",
        "## Every cell",
        "",
        "| table | load [N] | slip | eta | quantity | thesis exp. | thesis model | ours (15 kg) "
        "| rel. diff | ours (5 kg) | 5 vs 15 kg |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        f, unit = _UNITS[r["channel"]]
        k = (r["table"], r["slip"], r["channel"])
        flag = "" if abs(r["rel_diff"]) <= TOLERANCE else " **!**"
        out.append(
            f"| {r['table']} | {r['normal_load_N']:g} | {r['slip']:.2f} | {r['eta']:g} "
            f"| {_LABEL[r['channel']]} [{unit}] | {exp[k] * f:.3f} | {r['value'] * f:.3f} "
            f"| {r['ours'] * f:.3f} | {r['rel_diff']:+.1%}{flag} | {alt[k] * f:.3f} "
            f"| {alt[k] / r['ours'] - 1:+.1%} |")
    mass_change = [abs(alt[(r["table"], r["slip"], r["channel"])] / r["ours"] - 1) for r in rows]
    rig = load_config(REPO / rows[0]["preset"]).rig
    w_lo, w_hi = _omega_range(rows)
    out += [
        "",
        "## Sensitivity to the moving mass",
        "",
        f"Largest change of any RMS cell between 5 kg and 15 kg: {max(mass_change):.1%}; "
        f"median {sorted(mass_change)[len(mass_change) // 2]:.1%}.  The rig is damper-dominated: "
        f"C/M = {rig.damping_Ns_per_m / MASSES_KG[0]:.0f}/s at {MASSES_KG[0]:g} kg "
        f"({rig.damping_Ns_per_m / MASSES_KG[1]:.0f}/s at {MASSES_KG[1]:g} kg) against "
        f"oscillation frequencies of {w_lo:.1f}-{w_hi:.1f} rad/s in these runs, so the "
        "choice changes the RMS values by a few per cent (ERRATA 7).",
        "",
        "## Notes",
        "",
        "* Table 5.2's printed drawbar-pull |Delta| column repeats the sinkage column (ERRATA 6);",
        "  only the model and experimental columns are used here.",
        "* The thesis' RMS windows are the spans of its figures, which are not given as numbers;",
        "  a slow ripple (slip 0.95: omega = 1.45 rad/s, period 4.3 s) covers only a few periods",
        "  in any window, so part of the difference in those rows is the window.",
        "",
    ]
    return "\n".join(out)


READINGS = {
    "model (ahead, printed l_qp, cut, h_b)": {},
    "surcharge behind the grouser": {"surcharge_side": "behind"},
    "l_qp = h_b tan(45+phi/2) (Rankine)": {"surcharge_length": "rankine"},
    "arc not cut at the next grouser": {"cut_at_next_grouser": False},
    "depth = tip below the undisturbed surface": {"depth": "tip"},
    "behind + Rankine (previous session)": {"surcharge_side": "behind", "surcharge_length": "rankine"},
}


def render_readings(duration_s, workers) -> str:
    """Markdown table: Tables 5.2/5.3 cells under each reading of the grouser term."""
    from terra_ros.core.model import GrouserReading
    out = ["| reading | 5.2 within +-25% | 5.2 range | 5.3 within +-25% | 5.3 range | "
           "48 N / 66 N ratio, ours vs thesis |", "|---|---|---|---|---|---|"]
    for name, kw in READINGS.items():
        rows = reproduce(GROUSER_TABLES, duration_s, workers=workers, reading=GrouserReading(**kw))
        cells = []
        for t in GROUSER_TABLES:
            d = [r["rel_diff"] for r in rows if r["table"] == t]
            cells += [f"{sum(abs(x) <= TOLERANCE for x in d)}/{len(d)}", f"{min(d):+.0%} ... {max(d):+.0%}"]
        ours = {(r["table"], r["slip"], r["channel"]): r for r in rows}
        ratios = [ours[("5.3", s, ch)]["ours"] / ours[("5.2", s, ch)]["ours"]
                  / (ours[("5.3", s, ch)]["value"] / ours[("5.2", s, ch)]["value"])
                  for (t, s, ch) in ours if t == "5.2" and ("5.3", s, ch) in ours]
        cells.append(f"{sum(ratios) / len(ratios):.3f}")
        out.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=DEFAULT_DURATION_S, help="simulated s per run")
    ap.add_argument("--out", default=str(REPO / "docs" / "reproduction.md"))
    ap.add_argument("--stdout", action="store_true", help="print instead of writing --out")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--readings", action="store_true",
                    help="print the grouser cells under each reading of docs/grouser.md")
    args = ap.parse_args(argv)
    if args.readings:
        print(render_readings(args.duration, args.workers))
        return 0
    rows = reproduce(duration_s=args.duration, workers=args.workers)
    rows_alt = reproduce(duration_s=args.duration, mass_kg=MASSES_KG[1], workers=args.workers)
    text = render(rows, rows_alt, rms_cells("experimental", TABLES), args.duration)
    text = provenance.stamp_text(text, "docs/reproduction.md")
    if args.stdout:
        print(text)
    else:
        Path(args.out).write_text(text)
        print(f"wrote {args.out}: {fraction_within(rows):.0%} of {len(rows)} cells within "
              f"+-{TOLERANCE:.0%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
