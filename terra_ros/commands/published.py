"""`terra-ros published`: the thesis' measured RMS values against the thesis and augmented models.

    terra-ros published                       # residual table of every published cell
    terra-ros published --cell 4.4 0.5        # one operating point, both models
    terra-ros published --report              # fit, cross-validate, write docs/published_loop.md
    terra-ros published --report --fit-yaml   # ... and write the full-data fit to augmented.yaml
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from ..cli import CommandError
from ..core import provenance
from ..core import published as P
from ..core.augmented import PARAMS_YAML, SMOOTH_KA_PRIME, AugmentedParams, load_params

_UNIT = {"sinkage_m": (1e3, "mm"), "drawbar_pull_N": (1.0, "N"), "normal_force_N": (1.0, "N"),
         "torque_Nm": (1.0, "N m")}
_LABEL = {"sinkage_m": "sinkage", "drawbar_pull_N": "DP", "normal_force_N": "Fz",
          "torque_Nm": "T"}
DOC = P.REPO / "docs" / "published_loop.md"
FIG_DIR = P.REPO / "docs" / "published"


def add_parser(sub):
    p = sub.add_parser("published", help="close the loop on the thesis' published measurements")
    p.add_argument("--cell", nargs=2, metavar=("TABLE", "SLIP"),
                   help="one published operating point, e.g. --cell 4.4 0.5")
    p.add_argument("--report", action="store_true",
                   help="fit + cross-validate the augmentation and write the Markdown report")
    p.add_argument("--out", default=str(DOC), help="report path (default docs/published_loop.md)")
    p.add_argument("--fit-yaml", action="store_true",
                   help="with --report: write the all-cells fit to terra_ros/data/augmented.yaml")
    p.add_argument("--params", help="augmented parameter YAML (default: the packaged fit)")
    p.add_argument("--raw", action="store_true", help="RMS of the raw simulation (no 5 Hz filter)")
    p.add_argument("--no-cache", action="store_true", help="do not read/write build/published_cache")
    p.add_argument("--workers", type=int, default=2, help="simulation processes (default 2)")
    return p


def check_options(args) -> None:
    """Every option is honoured or refused: ``--report`` fits its own parameters on every
    cell's 5 Hz filtered RMS, so ``--cell``, ``--params`` and ``--raw`` cannot apply to it;
    ``--out`` and ``--fit-yaml`` only mean something with ``--report``."""
    if args.report:
        for opt, given in (("--cell", args.cell), ("--params", args.params), ("--raw", args.raw)):
            if given:
                raise CommandError(f"{opt} cannot be used with --report (the report fits its own "
                                   "parameters on the 5 Hz filtered RMS of every published cell)")
    else:
        if args.fit_yaml:
            raise CommandError("--fit-yaml needs --report")
        if Path(args.out) != DOC:
            raise CommandError("--out needs --report (the residual table goes to stdout)")


def run(args) -> int:
    check_options(args)
    params = load_params(args.params) if args.params else load_params()
    cache = P.SimCache(enabled=not args.no_cache)
    if args.report:
        text = build_report(cache, workers=args.workers, write_yaml=args.fit_yaml,
                            out=Path(args.out))
        print(f"wrote {args.out} ({len(text.splitlines())} lines)")
        return 0
    pts = P.operating_points()
    if args.cell:
        tid, slip = args.cell
        try:
            s = float(slip)
        except ValueError:
            raise CommandError(f"--cell: slip must be a number (got {slip!r})") from None
        pts = [p for p in pts if p.table == tid and abs(p.slip - s) < 1e-9]
        if not pts:
            known = ", ".join(sorted({p.key for p in P.operating_points()}))
            raise CommandError(f"--cell: no published operating point {tid}@{slip} "
                               f"(known: {known})")
    res = P.evaluate(pts, [None, params], cache, filtered=not args.raw, workers=args.workers)
    pk = P.params_key(params)
    print(f"{'cell':<10}{'ch':>8}{'measured':>11}{'thesis col':>11}{'thesis':>10}"
          f"{'augmented':>11}{'ln(meas/m) before':>19}{'after':>8}")
    for pt in pts:
        for ch in P.RMS_CHANNELS:
            f, u = _UNIT[ch]
            b = res[(pt.key, "thesis")]["rms"][ch]
            a = res[(pt.key, pk)]["rms"][ch]
            print(f"{pt.key:<10}{_LABEL[ch]:>8}{pt.meas(ch) * f:11.3f}{pt.thesis(ch) * f:11.3f}"
                  f"{b * f:10.3f}{a * f:11.3f}{-P.log_ratio(b, pt.meas(ch)):19.2f}"
                  f"{-P.log_ratio(a, pt.meas(ch)):8.2f}  {u}")
    print(f"mean |ln(model/measured)|: thesis {P.score(pts, res, 'thesis'):.3f}, "
          f"augmented {P.score(pts, res, pk):.3f}  "
          f"({'raw' if args.raw else '5 Hz filtered'} RMS, window 10-20 s of 20 s)")
    return 0


# ---------------------------------------------------------------------------------------
# the report
# ---------------------------------------------------------------------------------------
def _fmt_params(p: AugmentedParams) -> str:
    return (f"kappa {p.fluctuation_rms_over_gamma_lc:g}, ell {p.correlation_length_m * 1e3:g} mm, "
            f"F_c {p.coulomb_friction_N:g} N")


def _progress(n, total):
    print(f"  simulated {n}/{total}", file=sys.stderr, flush=True)


def build_report(cache: P.SimCache, workers: int = 2, write_yaml: bool = False,
                 out: Path = DOC) -> str:
    pts = P.operating_points()
    smooth = [p for p in pts if p.table in P.SMOOTH_TABLES]
    cands = P.grid_params()
    res = P.evaluate(pts, [None] + cands, cache, workers=workers, progress=_progress)
    raw = P.evaluate(pts, [None], cache, filtered=False, workers=workers)

    # -- full-data fit and cross-validation ---------------------------------------------
    best_all, s_all = P.fit(pts, res, cands)
    cv = {}
    for scheme in ("load", "table"):
        rows = []
        for label, train, held in P.folds(pts, scheme):
            bp, s_train = P.fit(train, res, cands)
            rows.append({"label": label, "params": bp, "train": s_train,
                         "before": P.score(held, res, "thesis"),
                         "after": P.score(held, res, P.params_key(bp)),
                         "before_ch": {ch: P.score(held, res, "thesis", (ch,))
                                       for ch in P.RMS_CHANNELS},
                         "after_ch": {ch: P.score(held, res, P.params_key(bp), (ch,))
                                      for ch in P.RMS_CHANNELS},
                         "rre_before": P.rms_relative_error(held, res, "thesis"),
                         "rre_after": P.rms_relative_error(held, res, P.params_key(bp)),
                         "mean_dev": P.mean_deviation(held, res, P.params_key(bp)),
                         "held": held})
        cv[scheme] = rows
    pk = P.params_key(best_all)

    # -- alternatives (evidence) ---------------------------------------------------------
    alt = {}
    no_fric = [c for c in cands if c.coulomb_friction_N == 0.0]
    alt["fluctuation only (F_c = 0)"] = (no_fric, "rim", P.MEAN_TOL)
    only_fric = [c for c in cands if c.fluctuation_rms_over_gamma_lc == 0.0]
    alt["guide friction only (kappa = 0)"] = (only_fric, "rim", P.MEAN_TOL)
    alt["chosen, without the mean constraint"] = (cands, "rim", None)
    fixed_fc = [c for c in cands if c.coulomb_friction_N == best_all.coulomb_friction_N
                and c.fluctuation_rms_over_gamma_lc > 0]
    merged = {"rim": res}
    for coord in ("terrain", "slip"):
        merged[coord] = dict(res)
        merged[coord].update(P.evaluate(pts, fixed_fc, cache, workers=workers, coordinate=coord,
                                        progress=_progress))
        alt[f"fluctuation fixed in the {coord}" + (" bed" if coord == "terrain" else
                                                   " (shear displacement)")] = (
            fixed_fc, coord, P.MEAN_TOL)
    alt["fluctuation carried by the rim (chosen), same F_c"] = (fixed_fc, "rim", P.MEAN_TOL)
    # nested: the carrier chosen inside each training fold (issue 15 item 7); the carriers
    # share the candidates with the chosen F_c (the coordinate runs exist for those)
    nested = P.nested_carrier_cv(pts, merged, {c: fixed_fc for c in ("rim", "terrain", "slip")})
    alt_rows = []
    for name, (cset, coord, tol) in alt.items():
        r = merged[coord]
        bp, s_in = P.fit(pts, r, cset, coord, mean_tol=tol)
        lo = []
        for label, train, held in P.folds(pts, "table"):
            b2, _ = P.fit(train, r, cset, coord, mean_tol=tol)
            lo.append(P.score(held, r, P.params_key(b2, coord)))
        alt_rows.append((name, bp, s_in, float(np.mean(lo)), lo,
                         P.mean_deviation(pts, r, P.params_key(bp, coord))))

    # -- seeds, runout alone, means ------------------------------------------------------
    seed_scores = []
    for seed in (1, 2):
        rs = P.evaluate(pts, [best_all], cache, seed=seed, workers=workers)
        seed_scores.append((seed, P.score(pts, rs, pk), P.score(smooth, rs, pk)))
    ro = _runout_alone(smooth, best_all.runout_m)
    means = _mean_deviation(pts, res, pk)

    if write_yaml:
        write_params_yaml(best_all, s_all, P.score(pts, res, "thesis"), len(pts))
    text = _render(pts, res, raw, best_all, s_all, cv, alt_rows, seed_scores, ro, means, cache.fp,
                   nested)
    fig_dir = out.parent / "published"      # the report links published/*.png beside it
    fig_dir.mkdir(parents=True, exist_ok=True)
    _plots(pts, res, best_all, cv, fig_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    provenance.write_stamped(out, text, "docs/published_loop.md")
    return text


def _runout_alone(points, eccentricity_m):
    """RMS made by the runout alone: thesis oscillation term off, runout on (filtered)."""
    from ..core.augmented import Runout
    from ..core.testbed import simulate
    out = {}
    for pt in points:
        cfg = pt.config().with_overrides(dynamic_enabled=False)
        out[pt.key] = P.window_stats(cfg, simulate(cfg, effects=[Runout(eccentricity_m)]))
    return out


def _mean_deviation(pts, res, pk):
    rows = []
    for pt in pts:
        mt, ma = res[(pt.key, "thesis")]["mean"], res[(pt.key, pk)]["mean"]
        rows.append((pt, {ch: ma[ch] / mt[ch] - 1.0 for ch in P.ALL_CHANNELS}))
    return rows


def write_params_yaml(p: AugmentedParams, s_after: float, s_before: float, n_points: int,
                      path: Path = PARAMS_YAML) -> None:
    text = f"""# Augmented model: the effects found in the thesis' published RMS measurements (issue 6).
# Written by `scripts/published_loop.py --fit-yaml` (grid fit on all {n_points} published operating
# points = {3 * n_points} RMS cells of Tables {"/".join(P.TABLES)}, 5 Hz-filtered RMS, window 10-20 s of a
# 20 s run).  Mean |ln(model/measured)| over those cells: thesis {s_before:.3f}, augmented {s_after:.3f}.
# Cross-validation and evidence: docs/published_loop.md.  Units are part of every entry.
effects:
  stress_fluctuation:
    # RMS of the random pressure, as a fraction of gamma * l_c (the scale of Eq. 4.21)
    rms_over_gamma_lc: {{value: {p.fluctuation_rms_over_gamma_lc:g}, unit: "1", fitted: true}}
    # Gaussian correlation length along the rim path (r * wheel angle)
    correlation_length: {{value: {p.correlation_length_m:g}, unit: m, fitted: true}}
    seed: {p.seed}
  guide_friction:
    # Coulomb friction of the vertical guide (linear bearings, counterbalance pulley)
    coulomb_force: {{value: {p.coulomb_friction_N:g}, unit: N, fitted: true}}
    # tanh regularisation velocity: fixed (smoothness / RK4 stability at 1 kHz), not fitted
    regularisation_velocity: {{value: {p.friction_velocity_m_s:g}, unit: m/s, fitted: false}}
  wheel_runout:
    # axle-to-rim-centre offset measured by CMM (thesis Section 2.3.4); not fitted
    eccentricity: {{value: {p.runout_m:g}, unit: m, fitted: false}}
"""
    path.write_text(text)


def _g(x, f=1.0, d=3):
    return f"{x * f:.{d}f}"


def _loto_cells(cv_rows, res) -> list[str]:
    """Per-cell |ln(model/measured)| of the leave-one-table-out folds (each held-out table
    scored with the parameters fitted on the other tables)."""
    out = ["| held-out table | cell | channel | measured | \\|ln(thesis/meas)\\| "
           "| \\|ln(augmented/meas)\\| | better |", "|---|---|---|---|---|---|---|"]
    for r in cv_rows:
        pk = P.params_key(r["params"])
        for pt in r["held"]:
            for ch in P.RMS_CHANNELS:
                f, _ = _UNIT[ch]
                eb = abs(P.log_ratio(res[(pt.key, "thesis")]["rms"][ch], pt.meas(ch)))
                ea = abs(P.log_ratio(res[(pt.key, pk)]["rms"][ch], pt.meas(ch)))
                out.append(f"| {pt.table} | {pt.key} | {_LABEL[ch]} | {_g(pt.meas(ch), f)} | "
                           f"{eb:.3f} | {ea:.3f} | {'yes' if ea < eb else ('same' if ea == eb else 'no')} |")
    return out


def _render(pts, res, raw, best, s_all, cv, alt_rows, seed_scores, ro, means, fp,
            nested=()) -> str:
    pk = P.params_key(best)
    smooth = [p for p in pts if p.table in P.SMOOTH_TABLES]
    L = []
    a = L.append
    a("# Closing the loop on the published measurements")
    a("")
    a("Generated by `.venv/bin/python scripts/published_loop.py` (same as `terra-ros published "
      "--report`); do not edit by hand. Simulation fingerprint `" + fp + "` (hash of the model, "
      "testbed, presets, effects and tables the numbers depend on).")
    a("")
    a("**Convention.** Every RMS is the mean-adjusted RMS over 10-20 s of a 20 s run of the "
      "virtual testbed from its settled start, each run with its eta (ERRATA 8), after the "
      "thesis' 5 Hz 2nd-order Butterworth (Eq. 2.4, ERRATA 3): the measured columns are filtered "
      "records, so the model is filtered the same way. Error measure: per table cell "
      "|ln(model/measured)| (0.69 = a factor of two), averaged over cells; also the RMS of the "
      "relative error. *Thesis* = this repository's thesis model (`--model thesis`); "
      "*augmented* = `--model augmented` with the parameters in `terra_ros/data/augmented.yaml`.")
    a("")
    # summary
    a("## Result")
    a("")
    a(f"Chosen effect: a random stress fluctuation carried by the rim plus Coulomb friction in the "
      f"rig's vertical guide (and the measured 42 um runout, not fitted) - **3 fitted "
      f"parameters** against {3 * len(pts)} RMS cells. Fit on all cells: {_fmt_params(best)}.")
    a("")
    a("| cells | thesis | augmented |")
    a("|---|---|---|")
    a(f"| all {3 * len(pts)} (in-sample) | {P.score(pts, res, 'thesis'):.3f} | {s_all:.3f} |")
    a(f"| smooth wheel, {3 * len(smooth)} (in-sample) | {P.score(smooth, res, 'thesis'):.3f} | "
      f"{P.score(smooth, res, pk):.3f} |")
    a("")
    for scheme, title in (("load", "Leave one load out (smooth wheel: fit on two loads, score "
                                   "the third)"),
                          ("table", "Leave one table out (all five tables, the grouser "
                                    "tables included)")):
        a(f"### {title}")
        a("")
        a("Parameters fitted on the training tables only (grid minimum among the candidates "
          f"whose means stay within {100 * P.MEAN_TOL:g} % of the thesis model on the training "
          "points), then scored on the held-out table, which the fit never saw.")
        a("")
        a("| held out | fitted on the others | train score | held-out before | held-out after "
          "| sinkage b/a | DP b/a | Fz b/a | RMS rel. err. b/a | held-out mean shift |")
        a("|---|---|---|---|---|---|---|---|---|---|")
        for r in cv[scheme]:
            bc, ac = r["before_ch"], r["after_ch"]
            a(f"| {r['label']} | {_fmt_params(r['params'])} | {r['train']:.3f} | "
              f"{r['before']:.3f} | **{r['after']:.3f}** | "
              f"{bc['sinkage_m']:.2f}/{ac['sinkage_m']:.2f} | "
              f"{bc['drawbar_pull_N']:.2f}/{ac['drawbar_pull_N']:.2f} | "
              f"{bc['normal_force_N']:.2f}/{ac['normal_force_N']:.2f} | "
              f"{r['rre_before']:.2f}/{r['rre_after']:.2f} | {100 * r['mean_dev']:.1f} % |")
        mb = np.mean([r["before"] for r in cv[scheme]])
        ma = np.mean([r["after"] for r in cv[scheme]])
        a(f"| mean over folds | | | {mb:.3f} | **{ma:.3f}** | | | | | |")
        a("")
    n_worse = sum(r["after"] > r["before"] for r in cv["table"])
    a("### Leave one table out, per cell")
    a("")
    a("Each held-out table's cells with the parameters fitted on the other four tables; "
      f"tables where the augmented mean is worse than the thesis model's: **{n_worse}** of "
      f"{len(cv['table'])}.")
    a("")
    L.extend(_loto_cells(cv["table"], res))
    a("")
    if nested:
        a("### Nested: the carrier chosen inside each training fold")
        a("")
        a("The fluctuation's carrier (rim, terrain or slip) is chosen by an inner "
          "leave-one-table-out over the training tables only, refitted on them, and scored on "
          "the held-out table (`published.nested_carrier_cv`). The carriers share the "
          "candidates with the F_c of the full fit.")
        a("")
        a("| held-out | inner score rim / terrain / slip | carrier chosen | params | thesis "
          "| nested augmented |")
        a("|---|---|---|---|---|---|")
        for r in nested:
            inner = " / ".join(f"{r['inner'][c]:.3f}" for c in ("rim", "terrain", "slip"))
            a(f"| {r['label']} | {inner} | {r['carrier']} | {_fmt_params(r['params'])} | "
              f"{r['before']:.3f} | **{r['after']:.3f}** |")
        a(f"| mean over folds | | | | {np.mean([r['before'] for r in nested]):.3f} | "
          f"**{np.mean([r['after'] for r in nested]):.3f}** |")
        a("")
    a("Seed check (the fluctuation is one realisation per seed; the fit used seed 0): "
      + "; ".join(f"seed {s}: all cells {x:.3f}, smooth {y:.3f}" for s, x, y in seed_scores)
      + f" (seed 0: {s_all:.3f}, {P.score(smooth, res, pk):.3f}).")
    a("")
    # parameters
    a("## The parameters")
    a("")
    gl = [best.fluctuation_rms_over_gamma_lc * pt.config().soil.gamma_N_per_m3
          * res[(pt.key, 'thesis')]["static"]["contact_length_m"] for pt in smooth]
    sig = [pt.load_N / (pt.config().wheel.width_m * res[(pt.key, 'thesis')]["static"]
                        ["contact_length_m"]) for pt in smooth]
    rel = [g / s for g, s in zip(gl, sig)]
    v_rim = pts[0].config().run.wheel_speed_rad_s * pts[0].config().wheel.radius_m
    ka = smooth[0].config().dynamic.ka_prime
    dg = smooth[0].config().dynamic.dgamma_ratio
    a("| parameter | value | unit | fitted | meaning |")
    a("|---|---|---|---|---|")
    a(f"| kappa = rms(dp) / (gamma l_c) | {best.fluctuation_rms_over_gamma_lc:g} | - | yes | "
      f"RMS of the random pressure: {min(gl) / 1e3:.2f}-{max(gl) / 1e3:.2f} kPa on the smooth "
      f"wheel, {100 * min(rel):.0f}-{100 * max(rel):.0f} % of the mean contact pressure W/(b l_c), "
      f"{best.fluctuation_rms_over_gamma_lc / (ka * dg / math.sqrt(2)):.1f} times the RMS of the "
      f"thesis' own ripple A = k'a l_c dgamma (Eq. 4.21). Read instead as a bed-density "
      f"change through the thesis' k'a = {ka:g} it would be dgamma/gamma = "
      f"{best.fluctuation_rms_over_gamma_lc / ka:.2f} RMS, more than the ~12 % between the void "
      f"ratios 0.65 and 0.85 the thesis quotes for loose sand (Section 4.3): one more reason to "
      f"read it as a shear-zone process, not a property of the prepared bed. On a grouser wheel "
      f"it is scaled by that wheel's own density coefficient, k'a/{SMOOTH_KA_PRIME:g} "
      f"(0.03/{SMOOTH_KA_PRIME:g} on 16 x 10 mm, Table 5.1): the fluctuation is a density "
      f"effect and the thesis tuned the grouser wheel's density term that much smaller "
      f"(`augmented.density_scale`) |")
    a(f"| ell | {best.correlation_length_m * 1e3:g} | mm | yes | Gaussian correlation length "
      f"along the rim path; correlation time ell/(omega_w r) = "
      f"{best.correlation_length_m / v_rim * 1e3:.0f} ms |")
    a(f"| F_c | {best.coulomb_friction_N:g} | N | yes | Coulomb friction of the vertical guide "
      f"(eight linear bearings, counterbalance pulley) |")
    a(f"| v_s | {best.friction_velocity_m_s * 1e3:g} | mm/s | no | tanh regularisation velocity "
      f"(smooth friction, RK4-stable at 1 kHz) |")
    a(f"| e | {best.runout_m * 1e6:g} | um | no | axle-to-rim offset measured by the thesis (CMM) |")
    a("")
    # evidence
    a("## Evidence: what explains the pattern, what is ruled out")
    a("")
    a(_evidence(pts, res, raw, ro, alt_rows))
    a("")
    a("### Alternatives fitted the same way")
    a("")
    a("In-sample score on all cells and leave-one-table-out mean (each fold refitted on the "
      "other three tables, same mean constraint unless stated). The coordinate rows share the "
      "chosen F_c and refit kappa and ell.")
    a("")
    a("| variant | best parameters | in-sample | leave-one-table-out mean | per fold ("
      + ", ".join(P.TABLES) + ") | largest mean shift |")
    a("|---|---|---|---|---|---|")
    a(f"| thesis model | - | {P.score(pts, res, 'thesis'):.3f} | "
      f"{np.mean([P.score([p for p in pts if p.table == t], res, 'thesis') for t in P.TABLES]):.3f}"
      f" | " + ", ".join(f"{P.score([p for p in pts if p.table == t], res, 'thesis'):.2f}"
                         for t in P.TABLES) + " | 0 |")
    for name, bp, s_in, lo_mean, lo, md in alt_rows:
        a(f"| {name} | {_fmt_params(bp)} | {s_in:.3f} | {lo_mean:.3f} | "
          + ", ".join(f"{x:.2f}" for x in lo) + f" | {100 * md:.1f} % |")
    a("")
    # means
    a("## Means stay those of the thesis model")
    a("")
    worst = {ch: max(means, key=lambda r: abs(r[1][ch])) for ch in P.ALL_CHANNELS}
    a("Largest relative deviation of the window mean, augmented vs thesis, over the "
      f"{len(pts)} operating points (test/test_augmented.py checks two cells to 3 %):")
    a("")
    a("| channel | largest deviation | at |")
    a("|---|---|---|")
    for ch in P.ALL_CHANNELS:
        pt, d = worst[ch]
        a(f"| {ch} | {100 * d[ch]:+.2f} % | {pt.key} |")
    a("")
    # Table 2.1
    a(_table21())
    a("")
    # residual table
    a("## Residual per cell")
    a("")
    a("measured - model in the table's units (sinkage mm, forces N) and ln(measured/model); "
      "*thesis col.* is the thesis' printed model column, *thesis raw* this repository's "
      "unfiltered thesis model (what that column is), *thesis* and *augmented* are filtered.")
    a("")
    a("| cell | W [N] | eta | channel | measured | thesis col. | thesis raw | thesis | augmented "
      "| meas - thesis | meas - augm. | ln(meas/thesis) | ln(meas/augm.) |")
    a("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for pt in pts:
        for ch in P.RMS_CHANNELS:
            f, _ = _UNIT[ch]
            m = pt.meas(ch)
            b = res[(pt.key, "thesis")]["rms"][ch]
            br = raw[(pt.key, "thesis")]["rms"][ch]
            af = res[(pt.key, pk)]["rms"][ch]
            a(f"| {pt.key} | {pt.load_N:g} | {pt.eta:g} | {_LABEL[ch]} | {_g(m, f)} | "
              f"{_g(pt.thesis(ch), f)} | {_g(br, f)} | {_g(b, f)} | {_g(af, f)} | "
              f"{_g(m - b, f)} | {_g(m - af, f)} | {-P.log_ratio(b, m):+.2f} | "
              f"{-P.log_ratio(af, m):+.2f} |")
    a("")
    a("## Figures")
    a("")
    a("![residual against load, slip, sinkage and contact length](published/residuals.png)")
    a("")
    a("![held-out error before and after](published/cross_validation.png)")
    a("")
    return "\n".join(L) + "\n"


def _evidence(pts, res, raw, ro, alt_rows=()) -> str:
    from ..core import model
    cmp = {r[0].split(" (")[0].replace(" bed", ""): r for r in alt_rows if "fluctuation" in r[0]}
    coord_note = ""
    if all(k in cmp for k in ("fluctuation fixed in the terrain", "fluctuation fixed in the slip",
                              "fluctuation carried by the rim")):
        te, sl, rim = (cmp[k] for k in ("fluctuation fixed in the terrain",
                                        "fluctuation fixed in the slip",
                                        "fluctuation carried by the rim"))
        coord_note = (f"Fitted the same way (table below), the terrain-fixed variant scores "
                      f"{te[2]:.3f} in-sample / {te[3]:.3f} held-out, against {rim[2]:.3f} / "
                      f"{rim[3]:.3f} carried by the rim and {sl[2]:.3f} / {sl[3]:.3f} carried by "
                      f"the slip (shear displacement, i*omega_w*r*t). Rim and slip are not "
                      f"separated by these data (one wheel speed; the ranking flips between "
                      f"in-sample and held-out); the rim is kept for its better held-out score.")
    smooth = [p for p in pts if p.table in P.SMOOTH_TABLES]
    L = []
    a = L.append
    # 1. noise floor
    floor = {ch: min(smooth, key=lambda p: p.meas(ch)) for ch in P.RMS_CHANNELS}
    deficit = [p.meas("normal_force_N") - res[(p.key, "thesis")]["rms"]["normal_force_N"]
               for p in smooth if p.load_N > 20]
    fl = ", ".join(f"{_LABEL[ch]} {floor[ch].meas(ch) * _UNIT[ch][0]:.3g} {_UNIT[ch][1]} "
                   f"({floor[ch].key})" for ch in P.RMS_CHANNELS)
    a("1. **Not load-cell or structure noise, not the 5 Hz filter.** The smallest measured cells "
      f"bound anything that does not depend on the operating point: {fl}. An additive sensor or "
      f"structure noise is therefore below {floor['normal_force_N'].meas('normal_force_N'):.2f} N "
      f"in Fz, while the deficit (measured - thesis) at 48 and 64 N is "
      f"{min(deficit):.1f}-{max(deficit):.1f} N. The filter cannot help either: it lowers the model "
      "(thesis raw vs filtered, smooth wheel, mean |ln| "
      f"{P.score(smooth, raw, 'thesis'):.3f} raw vs {P.score(smooth, res, 'thesis'):.3f} "
      "filtered), because the smooth-wheel ripple at slip 0.25 (4.3 Hz) sits near the 5 Hz cutoff.")
    # 2. load scaling
    lows = [p for p in smooth if p.slip < 0.9]
    W = np.array([p.load_N for p in lows])
    fz = np.array([p.meas("normal_force_N") for p in lows])
    lc = np.array([res[(p.key, "thesis")]["static"]["contact_length_m"] for p in lows])
    slope = np.polyfit(np.log(W), np.log(fz), 1)[0]
    slope_lc2 = np.polyfit(np.log(W), np.log(lc ** 2), 1)[0]
    fz_model = np.array([res[(p.key, "thesis")]["rms"]["normal_force_N"] for p in lows])
    gain = float(np.exp(np.mean(np.log(fz / fz_model))))
    a(f"2. **Scale: the thesis' density scale, not the mean stress.** Over slips 0.25-0.75 the "
      f"measured Fz RMS grows as W^{slope:.2f}. A fluctuation proportional to the mean contact "
      f"pressure would give W^1.00; one proportional to gamma*l_c (the scale of the thesis' "
      f"A = k'a l_c dgamma, Eq. 4.21) gives Fz ~ gamma l_c * b l_c ~ W^{slope_lc2:.2f}. The "
      f"measured/model Fz ratio is about constant over load at these slips (see the residual "
      f"figure), so the missing part has the thesis term's scale and is about "
      f"{gain:.1f} times it.")
    # 3. motion vs force
    rows = []
    parts = {}
    for p in smooth:
        cfg = p.config()
        z = res[(p.key, "thesis")]["static"]["sinkage_m"]
        fpz = model.force_parts(np.array([z, z * 1.001]), p.slip, cfg.wheel, cfg.soil, cfg.contact)
        parts[p.key] = fpz
        k = (fpz.normal_force_N[1] - fpz.normal_force_N[0]) / (0.001 * z)
        rows.append((p, k, p.meas("normal_force_N") / (k * p.meas("sinkage_m")),
                     p.meas("normal_force_N") / (cfg.rig.damping_Ns_per_m * p.meas("sinkage_m")),
                     (1 - p.slip) * cfg.run.wheel_speed_rad_s * cfg.wheel.radius_m))
    ratios = [r[2] for r in rows]
    oor = [r[0].meas("normal_force_N") / r[1] for r in rows]
    a(f"3. **Not the wheel's own vertical motion (rig resonance, runout).** A force made by the "
      f"wheel moving into the soil is k_soil * z: the measured Fz RMS is "
      f"{min(ratios):.1f}-{max(ratios):.0f} times k_soil times the measured sinkage RMS "
      f"(k_soil = dFz/dz at the static sinkage, {min(r[1] for r in rows):.0f}-"
      f"{max(r[1] for r in rows):.0f} N/m). The force originates in the soil at a nearly fixed "
      f"axle height. The rig itself cannot resonate: M = 15 kg, C = 800 N s/m and k_soil give a "
      f"damping ratio C/(2 sqrt(k M)) of "
      f"{min(800 / (2 * np.sqrt(r[1] * 15)) for r in rows):.1f}-"
      f"{max(800 / (2 * np.sqrt(r[1] * 15)) for r in rows):.1f} (overdamped). The runout (42 um, "
      f"simulated alone: sinkage RMS up to "
      f"{max(r['rms']['sinkage_m'] for r in ro.values()) * 1e6:.0f}"
      f" um, Fz up to {max(r['rms']['normal_force_N'] for r in ro.values()):.3f} N, with the "
      f"thesis term switched off) "
      f"is two orders too small in force; a rim-fixed geometric error large enough would need "
      f"Fz_rms/k_soil = {min(oor) * 1e3:.2f}-{max(oor) * 1e3:.2f} mm RMS of out-of-roundness, "
      f"against the CMM's 42 um.")
    # 4. frequency
    r48 = [r for r in rows if r[0].load_N > 20]
    a("4. **Not fixed in the terrain bed; not drift or excavation.** With the rig damper-"
      "dominated, Fz_rms / (C z_rms) is a lower bound on the fluctuation's angular frequency "
      "(friction or extra slow sinkage only raise it). At 48 and 64 N it is "
      + ", ".join(f"{r[3]:.0f}" for r in r48)
      + " rad/s (slips 0.25, 0.5, 0.75, 0.95 per load): it does not fall with the terrain speed "
      "V = (1-i) omega_w r, which drops 15-fold from slip 0.25 to 0.95. A density pattern fixed in "
      "the prepared bed would be seen at a frequency proportional to V and, at slip 0.95 "
      "(V = 4.6 mm/s), would be slow enough for the rig to follow, i.e. sinkage, not force. Drift "
      "and progressive excavation are slower still: quasi-static, they move the sinkage with Fz "
      "held at W - C v, so they cannot make force RMS (they may add sinkage RMS at high slip). "
      "The rim moves at a constant 0.091 m/s at every slip, so a fluctuation carried with the "
      "rim (the soil it drags through the contact) has slip-independent frequency content, as "
      "measured." + (f" {coord_note}" if coord_note else ""))
    # 5. stiction
    p15 = [r for r in rows if r[0].load_N < 20]
    f15 = [r[0].meas("normal_force_N") for r in p15]
    f48 = [r[0].meas("normal_force_N") for r in r48]
    a("5. **Guide friction at the lightest load.** At 15 N the same bound reads "
      + ", ".join(f"{r[3]:.0f}" for r in p15)
      + " rad/s, up to far above the 5 Hz filter (31 rad/s): the wheel hardly moves while the "
      "force varies, the thesis' own reading of Fig. 4.13 (stiction in the linear bearing and "
      "potentiometer). A Coulomb friction of a few newtons holds the 15 N wheel (measured Fz "
      f"RMS {min(f15):.2f}-{max(f15):.2f} N) but is broken through at 48 and 64 N "
      f"({min(f48):.2f}-{max(f48):.2f} N), which is what the sinkage cells show. It is made smooth "
      "(tanh) because the thesis saw no stick-slip jumps.")
    # 6. direction
    dr = []
    for p in smooth:
        fp = parts[p.key]
        dr.append((p.meas("drawbar_pull_N") / p.meas("normal_force_N"),
                   float(fp.gain_drawbar_m2[0] / fp.gain_normal_m2[0]),
                   float(np.tan(fp.theta_f[0] / 2))))
    a("6. **What the hook cannot express (left alone).** The measured DP/Fz RMS ratio is "
      f"{min(d[0] for d in dr):.2f}-{max(d[0] for d in dr):.2f}, nearly slip-independent and "
      f"close to tan(theta_f/2) ({min(d[2] for d in dr):.2f}-{max(d[2] for d in dr):.2f}), the "
      "direction of a normal-stress change on the front (loading) half of the contact, where "
      "the shear is not yet mobilised. A uniform pressure, the only shape "
      "`extra_pressure_Pa` offers (and the thesis' A sin() shape), points at Gx/Gz = "
      f"{min(d[1] for d in dr):.2f}-{max(d[1] for d in dr):.2f}, growing with slip. So the "
      "augmented model still under-predicts DP at low slip; a front-weighted pressure would need "
      "a new hook in the core testbed.")
    a("7. **Not fitted, not explained:** Table 4.3 at slip 0.95 (15 N) has every measured RMS "
      "several times below its neighbours (DP 0.062 N); the slip-independent fluctuation "
      "over-predicts it. The grouser table's Fz is already over-predicted by the thesis model "
      "(its k'g), so any added fluctuation makes that channel worse there.")
    return "\n".join(L)


def _table21() -> str:
    t = P.table21_shape()
    r918 = t["measured"]["grousers_9"] / t["measured"]["grousers_18"]
    lo, hi = float(np.min(r918)), float(np.max(r918))
    L = ["## Table 2.1 (Bauer et al.): shape of the mean drawbar pull", ""]
    L.append("Mean DP of the thesis model (quasi-static, smooth preset) at the slips of Table 2.1, "
             "after one free scale factor per curve (the Bauer wheel is unknown beyond its grouser "
             "count). The augmentation has zero mean, so these numbers are the same for both "
             "models: the table tests the mean DP(slip) shape (the Janosi-Hanamoto K), not the "
             "fluctuation. It cannot constrain RMS, load or wheel size, and the model (no "
             "grouser thrust in the mean) has no grouser-count dependence, while Bauer's 9-grouser "
             f"wheel pulls {100 * (lo - 1):.0f}-{100 * (hi - 1):.0f} % more than the 18-grouser one "
             "at the same slip. Slip -0.04 is outside the model's "
             "domain (slip >= 0).")
    sl = list(t["slips"])
    i25, i66 = sl.index(0.25), len(sl) - 1
    rat = "; ".join(f"Bauer {n.replace('grousers_', '')} grousers {m[i66] / m[i25]:.2f}"
                    for n, m in t["measured"].items())
    ratm = ", ".join(f"{W:g} N {dp[i66] / dp[i25]:.2f}" for W, dp in t["model"].items())
    L.append("")
    L.append(f"Shape: DP(slip {sl[i66]:g}) / DP(slip 0.25) is {rat}; the model's is {ratm}. The "
             "measured pull is already large at slip 0.12 and saturates by ~0.5, the model's "
             "starts near zero and keeps rising: the grousers' thrust at low slip (absent from "
             "the mean model) and an unknown K for Bauer's soil are the candidates; the data "
             "cannot separate them.")
    L.append("")
    L.append("| slip | " + " | ".join(f"{s:g}" for s in t["slips"]) + " | rms ln resid. |")
    L.append("|---|" + "---|" * (len(t["slips"]) + 1))
    for name, meas in t["measured"].items():
        L.append(f"| Bauer {name.replace('_', ' ')} [N] | " + " | ".join(f"{v:.2f}" for v in meas)
                 + " | |")
    for W, dp in t["model"].items():
        for name in t["measured"]:
            c = t["comparison"][(name, W)]
            L.append(f"| model {W:g} N x {c['scale']:.2f} vs {name.replace('_', ' ')} | "
                     + " | ".join(f"{v * c['scale']:.2f}" for v in dp) + f" | {c['rms_log']:.3f} |")
    return "\n".join(L)


def _plots(pts, res, best, cv, fig_dir: Path = FIG_DIR) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pk = P.params_key(best)
    xs = {"load W [N]": lambda p: p.load_N, "slip": lambda p: p.slip,
          "static sinkage [mm]": lambda p: res[(p.key, "thesis")]["static"]["sinkage_m"] * 1e3,
          "contact length l_c [mm]":
              lambda p: res[(p.key, "thesis")]["static"]["contact_length_m"] * 1e3}
    fig, axes = plt.subplots(3, 4, figsize=(11, 7), sharey=True)
    for i, ch in enumerate(P.RMS_CHANNELS):
        for j, (xl, fx) in enumerate(xs.items()):
            ax = axes[i, j]
            for grp, mk in (("smooth", "o"), ("grouser", "s")):
                sel = [p for p in pts if (p.table not in P.SMOOTH_TABLES) == (grp == "grouser")]
                x = [fx(p) for p in sel]
                ax.scatter(x, [-P.log_ratio(res[(p.key, "thesis")]["rms"][ch], p.meas(ch))
                               for p in sel], marker=mk, facecolors="none", edgecolors="C3",
                           label=f"thesis ({grp})" if i == j == 0 else None, s=28)
                ax.scatter(x, [-P.log_ratio(res[(p.key, pk)]["rms"][ch], p.meas(ch))
                               for p in sel], marker=mk, color="C0", s=16,
                           label=f"augmented ({grp})" if i == j == 0 else None)
            ax.axhline(0, color="k", lw=0.6)
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel(f"ln(meas/model) {_LABEL[ch]}")
            if i == 2:
                ax.set_xlabel(xl)
    axes[0, 0].legend(fontsize=7, loc="upper left")
    fig.suptitle("Residual of the published RMS cells: thesis model (open) and augmented (filled)")
    fig.tight_layout()
    fig.savefig(fig_dir / "residuals.png", dpi=72)
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.4))
    for ax, scheme, title in ((axes[0], "load", "leave one smooth load out"),
                              (axes[1], "table", "leave one table out")):
        rows = cv[scheme]
        x = np.arange(len(rows))
        ax.bar(x - 0.2, [r["before"] for r in rows], 0.4, label="thesis", color="C3")
        ax.bar(x + 0.2, [r["after"] for r in rows], 0.4, label="augmented (fit without it)",
               color="C0")
        ax.set_xticks(x, [r["label"].split(" (")[0] for r in rows])
        ax.set_ylabel("held-out mean |ln(model/meas)|")
        ax.set_title(title)
        ax.grid(alpha=0.3, axis="y")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(fig_dir / "cross_validation.png", dpi=72)
    plt.close(fig)
