"""Bags of several wheels (CONTRACT "Several wheels", issue 10): record writes them, every
consumer (bag-info, estimate, analyze, read_bag) reads them one wheel at a time.

Real MCAP bags through the real CLI entry point; the per-wheel data must be exactly what a
one-wheel recording with the same settings holds, under the namespaced names.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from terra_ros.cli import main
from terra_ros.core import bagio

PRESET = "config/smooth_wheel.yaml"


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    d = tmp_path_factory.mktemp("wheels")
    rover = d / "two"
    assert main(["record", "--config", PRESET, "--out", str(rover), "--duration", "3",
                 "--wheel", "fl:load=20,slip=0.2", "--wheel", "fr:slip=0.5,seed=7"]) == 0
    alone = d / "alone_fr"
    assert main(["record", "--config", PRESET, "--out", str(alone), "--duration", "3",
                 "--slip", "0.5", "--seed", "7"]) == 0
    return rover, alone


def test_record_puts_each_wheel_under_its_namespace(bags):
    rover, _ = bags
    names = {t.name for t in bagio.bag_topics(rover)}
    for ns in ("/fl", "/fr"):
        for t in ("/wheel/wrench", "/wheel/sinkage", "/wheel/joint_states", "/testbed/carriage",
                  "/testbed/config", "/sim/truth"):
            assert ns + t in names
    assert not any(n.startswith("/wheel/") or n.startswith("/testbed/") for n in names)
    assert bagio.bag_wheels(rover) == ["/fl", "/fr"]


def test_each_wheel_reads_back_as_its_own_one_wheel_recording(bags):
    rover, alone = bags
    fr, ref = bagio.read_bag(rover, wheel="fr"), bagio.read_bag(alone)
    assert fr.config.run.slip == 0.5 and fr.config_yaml == ref.config_yaml
    for f in bagio.MEASUREMENT_FIELDS + ("stamp_ns",):
        np.testing.assert_array_equal(getattr(fr, f), getattr(ref, f), err_msg=f)
    fl = bagio.read_bag(rover, wheel="/fl/")
    assert fl.config.rig.normal_load_N == 20.0 and fl.config.run.slip == 0.2
    assert not np.array_equal(fl.drawbar_pull_N, fr.drawbar_pull_N)


def test_reading_a_several_wheel_bag_without_a_wheel_names_the_wheels(bags):
    rover, _ = bags
    with pytest.raises(bagio.BagError, match=r"several wheels \(/fl, /fr\).*--wheel"):
        bagio.read_bag(rover)
    with pytest.raises(bagio.BagError, match=r"no wheel /rr in this bag \(its wheels: /fl, /fr\)"):
        bagio.read_bag(rover, wheel="rr")


def test_estimate_runs_every_wheel_and_one_on_request(bags, capsys):
    rover, _ = bags
    assert main(["estimate", str(rover), "--json", "--no-progress"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["wheels"]) == {"/fl", "/fr"}
    slips = {ns: w["estimates"]["slip"]["value"] for ns, w in out["wheels"].items()}
    assert abs(slips["/fl"] - 0.2) < 0.01 and abs(slips["/fr"] - 0.5) < 0.01
    assert main(["estimate", str(rover), "--wheel", "fr", "--json"]) == 0
    one = json.loads(capsys.readouterr().out)
    assert one["estimates"]["slip"]["value"] == slips["/fr"]
    assert main(["estimate", str(rover), "--wheel", "rr"]) == 2
    assert "its wheels: /fl, /fr" in capsys.readouterr().err


def test_bag_info_lists_the_wheels(bags, capsys):
    rover, _ = bags
    assert main(["bag-info", str(rover), "--json", "--wheel", "fr"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["wheels"] == ["/fl", "/fr"] and info["wheel"] == "/fr"
    assert info["declared"]["slip"] == 0.5


def test_analyze_reports_each_wheel(bags, capsys):
    rover, _ = bags
    assert main(["analyze", str(rover), "--json", "--quiet", "--max-effects", "0"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert [r["source"] for r in res] == [f"{rover}[/fl]", f"{rover}[/fr]"]


def test_bad_wheel_specs_are_one_line_errors(tmp_path, capsys):
    out = str(tmp_path / "x")
    for argv, msg in ((["--wheel", "fl:mass=3"], "unknown setting"),
                      (["--wheel", "fl:load=abc"], "must be a number"),
                      (["--wheel", "fl", "--wheel", "/fl/"], "given twice"),
                      (["--wheel", "fl", "--namespace", "w1"], "--namespace is for one wheel")):
        assert main(["record", "--config", PRESET, "--out", out, "--duration", "1"] + argv) == 2
        err = capsys.readouterr().err
        assert msg in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()


def test_namespace_moves_a_one_wheel_recording(tmp_path):
    out = tmp_path / "w1"
    assert main(["record", "--config", PRESET, "--out", str(out), "--duration", "1",
                 "--namespace", "w1"]) == 0
    assert bagio.bag_wheels(out) == ["/w1"]
    assert len(bagio.read_bag(out)) == 1000          # one wheel: read whatever its namespace
