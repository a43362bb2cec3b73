"""Closing the loop on the published data (issue 6): cells, residuals, folds, generated report."""
from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pytest

from terra_ros.cli import main
from terra_ros.core import published as P
from terra_ros.core.augmented import AugmentedParams, load_params
from terra_ros.core.testbed import simulate, summarize
from terra_ros.data import rms_cells

from conftest import REPO

DOC = REPO / "docs" / "published_loop.md"


def test_operating_points_carry_the_published_columns():
    pts = P.operating_points()
    cells = rms_cells("experimental", P.TABLES)
    assert len(pts) * 3 == len(cells) == 57
    by = {(c["table"], c["slip"], c["channel"]): c for c in cells}
    for pt in pts:
        for ch in P.RMS_CHANNELS:
            c = by[(pt.table, pt.slip, ch)]
            assert pt.meas(ch) == pytest.approx(c["value"])
            assert pt.eta == c["eta"] and pt.load_N == c["normal_load_N"]


def test_cell_rms_matches_the_testbed_sensor_filter():
    """simulate_point's filtered RMS = the testbed's own sensor filter with zero noise."""
    pt = next(p for p in P.operating_points() if p.table == "4.4" and p.slip == 0.5)
    mine = P.simulate_point(pt, None, duration_s=12.0)
    cfg = pt.config(12.0)
    sn = replace(cfg.sensor, enabled=True, sinkage_noise_m=0.0, drawbar_pull_noise_N=0.0,
                 normal_force_noise_N=0.0, torque_noise_Nm=0.0)
    ref = summarize(simulate(replace(cfg, sensor=sn)), (6.0, 12.0))
    raw = summarize(simulate(cfg), (6.0, 12.0))
    for ch in P.RMS_CHANNELS:
        assert mine["rms"][ch] == pytest.approx(ref["rms"][ch], rel=0.02), ch
        assert mine["mean"][ch] == pytest.approx(raw["mean"][ch], rel=1e-3), ch
    # the filter only removes: the filtered RMS is not above the raw one
    assert mine["rms"]["normal_force_N"] <= raw["rms"]["normal_force_N"] * 1.001


def test_folds_never_score_what_they_fit():
    pts = P.operating_points()
    for scheme, n in (("load", 3), ("table", 5)):
        fs = P.folds(pts, scheme)
        assert len(fs) == n
        for _, train, held in fs:
            assert {p.key for p in train}.isdisjoint({p.key for p in held})
            assert len({p.load_N for p in held}) == 1
        if scheme == "load":
            assert all(p.table not in ("5.2", "5.3") for _, tr, he in fs for p in tr + he)


def test_fit_picks_the_lowest_training_score():
    pts = [p for p in P.operating_points() if p.table == "4.3"][:2]
    cands = [AugmentedParams(fluctuation_rms_over_gamma_lc=k, coulomb_friction_N=0.0)
             for k in (0.0, 0.3)]
    res = P.evaluate(pts, [None] + cands, P.SimCache(enabled=False), duration_s=8.0, workers=1)
    best, s = P.fit(pts, res, cands, mean_tol=None)
    scores = [P.score(pts, res, P.params_key(c)) for c in cands]
    assert s == min(scores) and best == cands[int(np.argmin(scores))]
    assert scores[0] != scores[1]
    # the mean constraint only admits candidates whose means stay near the thesis model's
    tight = min(P.mean_deviation(pts, res, P.params_key(c)) for c in cands)
    best_t, _ = P.fit(pts, res, cands, mean_tol=tight)
    assert P.mean_deviation(pts, res, P.params_key(best_t)) <= tight
    with pytest.raises(ValueError):
        P.fit(pts, res, cands, mean_tol=-1.0)


def _doc_rows():
    text = DOC.read_text()
    pat = re.compile(r"^\| (Table [0-9.]+) \(([0-9.]+) N, [^)]*\) \| kappa ([0-9.]+), ell ([0-9.]+) mm, "
                     r"F_c ([0-9.]+) N \| ([0-9.]+) \| ([0-9.]+) \| \*\*([0-9.]+)\*\* \|", re.M)
    sections = re.split(r"^### ", text, flags=re.M)
    out = {}
    for sec in sections:
        key = "load" if sec.startswith("Leave one load out (") else (
            "table" if sec.startswith("Leave one table out (") else None)
        if key:
            out[key] = [m.groups() for m in pat.finditer(sec)]
    return text, out


def test_report_exists_and_every_held_out_smooth_load_improves():
    text, rows = _doc_rows()
    assert len(rows["load"]) == 3 and len(rows["table"]) == 5
    for _, _, _, _, _, _, before, after in rows["load"]:
        assert float(after) < float(before)
    # issue 12: leave one table out over all five tables, no table worse than the thesis model
    for _, _, _, _, _, _, before, after in rows["table"]:
        assert float(after) <= float(before)
    assert "3 fitted parameters" in text


def test_report_fold_is_reproduced_from_its_parameters():
    """Recompute one held-out fold (64 N) from the parameters the report says were fitted."""
    _, rows = _doc_rows()
    label, load, k, ell, fc, _, before, after = next(r for r in rows["load"] if r[0] == "Table 4.5")
    held = [p for p in P.operating_points() if p.table == "4.5"]
    p = load_params().with_values(fluctuation_rms_over_gamma_lc=float(k),
                                  correlation_length_m=float(ell) * 1e-3,
                                  coulomb_friction_N=float(fc))
    res = P.evaluate(held, [None, p], P.SimCache(enabled=False), workers=2)
    assert P.score(held, res, "thesis") == pytest.approx(float(before), abs=2e-3)
    assert P.score(held, res, P.params_key(p)) == pytest.approx(float(after), abs=2e-3)


def test_report_states_the_packaged_fit():
    text = DOC.read_text()
    p = load_params()
    m = re.search(r"Fit on all cells: kappa ([0-9.]+), ell ([0-9.]+) mm, F_c ([0-9.]+) N", text)
    assert m, "full-data fit line missing"
    assert float(m.group(1)) == pytest.approx(p.fluctuation_rms_over_gamma_lc)
    assert float(m.group(2)) * 1e-3 == pytest.approx(p.correlation_length_m)
    assert float(m.group(3)) == pytest.approx(p.coulomb_friction_N)
    assert (REPO / "docs/published/residuals.png").stat().st_size < 400_000
    assert (REPO / "docs/published/cross_validation.png").stat().st_size < 200_000


def test_table21_shape_is_a_rising_saturating_pull():
    t = P.table21_shape(loads=(48.0,))
    dp = t["model"][48.0]
    assert np.all(np.diff(dp) > 0)                         # pull grows with slip ...
    assert np.diff(dp)[-1] < np.diff(dp)[0]                # ... and saturates, like Bauer's
    for (name, W), c in t["comparison"].items():
        assert c["scale"] > 0 and np.isfinite(c["rms_log"])
        assert abs(float(np.mean(c["resid"]))) < 1e-9       # the scale factor is the LS one


def test_cli_cell_and_bad_cell(capsys):
    assert main(["published", "--cell", "4.3", "0.25", "--no-cache", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "4.3@0.25" in out and "mean |ln(model/measured)|" in out
    assert main(["published", "--cell", "4.3", "0.3", "--no-cache"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no published operating point" in err[0]


def test_nested_carrier_choice_never_sees_the_held_out_table():
    """issue 15 item 7: the carrier is chosen by an inner leave-one-table-out on the training
    tables; changing the held-out table's results cannot change the choice for that fold."""
    pts = [p for p in P.operating_points() if p.table in ("4.3", "4.4", "4.5")]
    pts = [p for p in pts if p.slip in (0.25, 0.5)]
    cands = [AugmentedParams(fluctuation_rms_over_gamma_lc=k, coulomb_friction_N=0.0)
             for k in (0.0, 0.3)]
    rng = np.random.default_rng(3)
    by = {}
    for c in ("rim", "terrain"):
        res = {}
        for pt in pts:
            for key in ["thesis"] + [P.params_key(x, c) for x in cands]:
                res[(pt.key, key)] = {"rms": {ch: float(rng.uniform(0.5, 2.0)) * pt.meas(ch)
                                              for ch in P.RMS_CHANNELS},
                                      "mean": {ch: 1.0 for ch in P.ALL_CHANNELS}}
        by[c] = res
    rows = P.nested_carrier_cv(pts, by, {"rim": cands, "terrain": cands})
    assert len(rows) == 3
    # spoil the held-out table of fold 0 for the carrier it chose: the choice stays
    for pt in rows[0]["held"]:
        for key in list(by[rows[0]["carrier"]]):
            if key[0] == pt.key:
                by[rows[0]["carrier"]][key]["rms"] = {ch: 100.0 for ch in P.RMS_CHANNELS}
    again = P.nested_carrier_cv(pts, by, {"rim": cands, "terrain": cands})
    assert again[0]["carrier"] == rows[0]["carrier"]
    assert again[0]["inner"] == rows[0]["inner"]
    assert again[0]["after"] != rows[0]["after"]
