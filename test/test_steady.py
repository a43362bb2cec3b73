"""terra-ros steady: trial reader, pressing fits, the steady solve and the command (issue 11)."""
from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from terra_ros.core import steady as st

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "terra_ros" / "data" / "cmu_single_wheel"
PRESET = REPO / "config" / "cmu_smooth_wheel.yaml"
TRIALS = DATA / "smooth_wheel_trials.csv"


def _cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "terra_ros.cli", "steady", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, cwd=REPO)


def _rows():
    with TRIALS.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _write(path, rows, fields=None):
    fields = fields or list(rows[0].keys())
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    return path


def test_reader_domain_split_counts_every_trial():
    pre = st.load_preset(PRESET)
    tr, rep = st.read_trials(TRIALS, pre.cfg.wheel, pre.settings)
    assert rep.total == 189 and rep.used == len(tr) == 15
    assert rep.used + rep.out_of_domain == rep.total
    assert sum(rep.reasons.values()) == rep.out_of_domain
    assert any("slip angle" in k for k in rep.reasons) and any("skid" in k for k in rep.reasons)
    assert [n for _, n in rep.levels] == [3] * 5
    assert np.all(tr.slip >= 0) and np.all(tr.sinkage_m < 0.05)


@pytest.mark.parametrize("case", ["missing", "nan", "mm_as_m", "empty_domain", "header_only"])
def test_reader_bad_input_is_one_line_exit_2(tmp_path, case):
    rows = _rows()
    fields = list(rows[0].keys())
    if case == "missing":
        fields.remove("Fz_N")
        expect = "missing column 'Fz_N'"
    elif case == "nan":
        rows[30]["DP_N"] = "nan"
        expect = "line 32: column DP_N is nan"
    elif case == "mm_as_m":
        fields = [("sinkage_m" if f == "sinkage_mm" else "std_sinkage_m" if f == "std_sinkage_mm"
                   else f) for f in fields]
        rows = [{("sinkage_m" if k == "sinkage_mm" else "std_sinkage_m" if k == "std_sinkage_mm"
                  else k): v for k, v in r.items()} for r in rows]
        expect = "millimetres given as metres"
    elif case == "empty_domain":
        rows = [r for r in rows if float(r["beta_deg_cmd"]) > 0]
        expect = "no trial inside the model's domain"
    else:
        rows = []
    path = tmp_path / "t.csv"
    if rows:
        _write(path, rows, fields)
    else:
        path.write_text(",".join(fields) + "\n")
        expect = "no trials"
    r = _cli(path, "--config", PRESET)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("terra-ros: error:"), r.stderr
    assert expect in lines[0]
