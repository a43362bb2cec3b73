"""`terra-ros analyze` on bags that do not measure every channel (CONTRACT "Channels not
measured"): a channel NaN in every message or an absent /wheel/sinkage topic is analysed
around, the JSON and the report say what could not be checked, and a bag with too little
left is refused in one line (exit 2).

Real MCAP bags written by terra_ros.core.analysis.effect_bags.make_effect_bag with channels
left out; truth is what the simulator was given.
"""
from __future__ import annotations

import json

import pytest

from terra_ros import cli
from terra_ros.core import bagio
from terra_ros.core.analysis.effect_bags import make_effect_bag
from terra_ros.core.samples import CHANNELS


def _analyze(capsys, bag, *extra):
    rc = cli.main(["analyze", str(bag), "--json", "--quiet", *extra])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    return json.loads(cap.out)


def _refused(capsys, bag):
    rc = cli.main(["analyze", str(bag), "--quiet"])
    cap = capsys.readouterr()
    err = cap.err.strip()
    assert rc == 2 and "\n" not in err and "Traceback" not in err, cap.err
    return err


def test_clean_bag_without_torque_runs_and_says_what_it_could_not_check(capsys, tmp_path):
    bag = tmp_path / "no_torque"
    make_effect_bag("none", bag, duration_s=8.0, seed=5, not_measured=("torque_Nm",))
    j = _analyze(capsys, bag, "--report", str(tmp_path / "rep"))
    assert j["conclusion"] == "no significant unexplained effect"
    assert j["effects"] == []
    ch = j["channels"]
    assert ch["not_measured"] == ["torque_Nm"]
    assert ch["measured"] == [c for c in CHANNELS if c != "torque_Nm"]
    assert any(t.startswith("torque_Nm not measured: effects acting only on torque cannot be seen")
               for t in ch["not_checked"])
    assert j["rms_before"]["torque_Nm"] is None and j["rms_after"]["torque_Nm"] is None
    assert all(j["rms_before"][c] > 0 for c in ch["measured"])
    # nothing of the channel enters the analysis: no diagnosis, no screened RMS, no weight
    assert "torque_Nm" not in j["diagnosis_before"]["trend_t"]
    assert "torque_Nm" not in j["split"]["independent_fraction"]
    assert all("torque_Nm" not in s["rms_held_out_linearised"] for s in j["screened"])
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "| torque_Nm | not measured |" in md
    assert "effects acting only on torque cannot be seen" in md
    assert (tmp_path / "rep" / "residuals.png").stat().st_size > 0


@pytest.mark.parametrize("gone,duration_s", [(("torque_Nm",), 12.0), (("sinkage_m",), 15.0)])
def test_a_soil_step_is_found_without_a_channel(capsys, tmp_path, gone, duration_s):
    """A change of soil at 5 s (SoilChange: gamma k'phi x 1.15) with torque NaN, or with
    no /wheel/sinkage topic (it needs the longer run: 10 s are not enough): found as a
    step, at the time and of the size injected."""
    bag = tmp_path / "step"
    truth = make_effect_bag("soil_change", bag, duration_s=duration_s, seed=5, not_measured=gone)
    if gone == ("sinkage_m",):
        assert bagio.SINKAGE not in {t.name for t in bagio.bag_topics(bag)}
    j = _analyze(capsys, bag)
    assert [e["kind"] for e in j["effects"]] == [truth["kind"]] == ["step"], j["conclusion"]
    assert j["channels"]["not_measured"] == list(gone)
    assert j["effects"][0]["delta_criterion"] < -10
    got, true = j["effects"][0]["parameters"], truth["parameters"][0]
    assert abs(got["at_s"] - true["at_s"]) < 0.5, got
    assert abs(got["ratio"] - true["ratio"]) < 0.05, got
    if gone == ("sinkage_m",):
        # effects that must show in the sinkage itself are not offered (docs/analysis.md)
        assert all(v == "sinkage_m" for v in j["channels"]["not_offered"].values())
        assert all(e["name"] not in ("progressive_sinkage", "guide_friction") for e in j["effects"])
        assert all(s["name"] not in ("progressive_sinkage", "guide_friction") for s in j["screened"])


def test_normal_force_alone_is_refused_in_one_line(capsys, tmp_path):
    bag = tmp_path / "fz_only"
    make_effect_bag("none", bag, duration_s=3.0, seed=5,
                    not_measured=("sinkage_m", "drawbar_pull_N", "torque_Nm"))
    err = _refused(capsys, bag)
    assert "too little measured" in err
    assert all(ch in err for ch in ("sinkage_m", "drawbar_pull_N", "torque_Nm")), err


def test_a_listed_channel_that_is_nan_is_refused(capsys, tmp_path):
    """`channels:` lists the torque but it arrives as NaN: a fault, not an absent channel."""
    bag = tmp_path / "listed"
    make_effect_bag("none", bag, duration_s=3.0, seed=5, not_measured=("torque_Nm",),
                    channels=list(CHANNELS))
    err = _refused(capsys, bag)
    assert "torque_Nm is listed" in err and "NaN in every message" in err, err


def test_measured_channels_of_a_block():
    """RunData.measured: all four on a full block (the analysis then runs as before), a
    channel NaN throughout left out, an isolated NaN still refused."""
    from dataclasses import replace

    import numpy as np

    from terra_ros.core.analysis import AnalysisError, RunData
    from terra_ros.core.analysis.effect_bags import CONFIG_DIR
    from terra_ros.core.config import contract_config_dict, load_config
    from terra_ros.core.testbed import simulate

    cfg = load_config(CONFIG_DIR / "smooth_wheel.yaml").with_overrides(duration_s=1.0)
    blk = simulate(cfg)
    doc = contract_config_dict(cfg)
    assert RunData.from_block(blk, doc).measured == CHANNELS
    nan = blk.t_s * np.nan
    d = RunData.from_block(replace(blk, normal_force_N=nan), doc)
    assert d.measured == ("sinkage_m", "drawbar_pull_N", "torque_Nm")
    assert d.not_measured == ("normal_force_N",)
    z = blk.sinkage_m.copy()
    z[100] = np.nan
    with pytest.raises(AnalysisError, match="sinkage_m holds 1 non-finite values of"):
        RunData.from_block(replace(blk, sinkage_m=z), doc)
    with pytest.raises(AnalysisError, match="sinkage_m is listed"):
        RunData.from_block(replace(blk, sinkage_m=nan), {**doc, "channels": list(CHANNELS)})
