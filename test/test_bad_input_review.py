"""Bad input found in review: each case once crashed with a traceback or gave silent garbage.

Real files (presets, bags written by bagio), the real `terra-ros` command: in this process
through `terra_ros.cli.main` (what the console script calls; saves a Python start per case),
and as the installed entry point in a subprocess where a case needs its own process (replay
and demo start ROS, one record case relies on a timeout).
"""
from __future__ import annotations

import copy
import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from cli_inproc import run_cli

from terra_ros.core import bagio
from terra_ros.core.config import ConfigError, config_from_contract_yaml, contract_config_dict, load_config
from terra_ros.core.estimator import EstimatorParams, OnlineEstimator, Sample
from terra_ros.core.testbed import VirtualTestbed, simulate

REPO = Path(__file__).resolve().parents[1]
SMOOTH = REPO / "config" / "smooth_wheel.yaml"
CLI = [str(Path(sys.executable).with_name("terra-ros"))]   # the installed entry point


def cli_exe(*argv, timeout=120):
    """The installed entry point in its own process."""
    return subprocess.run(CLI + [str(a) for a in argv], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)


def cli(*argv):
    """`terra-ros ARGV` in this process (cli_inproc.run_cli)."""
    return run_cli(argv)


def assert_one_line_error(r, needle):
    assert r.returncode != 0, r.stdout
    assert "Traceback" not in r.stderr, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("terra-ros"), r.stderr
    assert needle in lines[0], lines[0]


def preset_with(tmp_path, section, key, value, name="bad.yaml"):
    doc = yaml.safe_load(SMOOTH.read_text())
    doc[section] = dict(doc[section], **{key: value})
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.fixture(scope="module")
def block():
    return simulate(load_config(SMOOTH), duration_s=1.0, seed=1)


def write(tmp_path, name, block, declared):
    return bagio.write_bag(tmp_path / name, block, declared)


# -- YAML presets ------------------------------------------------------------------------------
@pytest.mark.parametrize("key,value", [
    ("wheel.grousers.count", float("nan")), ("wheel.grousers.count", float("inf")),
    ("sensor.filter_order", float("-inf")), ("soil.K_m", 10 ** 400)])
def test_non_finite_or_huge_number_is_a_config_error(tmp_path, key, value):
    doc = yaml.safe_load(SMOOTH.read_text())
    *path, last = key.split(".")
    d = doc
    for k in path:
        d = d[k]
    d[last] = value
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(ConfigError, match=last):
        load_config(p)
    params = tmp_path / "est.yaml"
    params.write_text(yaml.safe_dump({"estimator": {"quadrature_nodes": value}}))
    with pytest.raises(ConfigError, match="quadrature_nodes"):
        EstimatorParams.from_yaml(params)


@pytest.mark.parametrize("order", [8, 30, 1000])
def test_unusable_filter_order_is_refused_not_nan(tmp_path, order):
    """A high-order (b, a) Butterworth at 5 Hz / 1 kHz turned every sample into NaN."""
    doc = yaml.safe_load(SMOOTH.read_text())
    doc["sensor"].update(enabled=True, filter_order=order)
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(ConfigError, match="sensor.filter_order"):
        load_config(p)
    r = cli("sim", "--config", p, "--duration", 1, "--json")
    assert_one_line_error(r, "sensor.filter_order")


def test_usable_filter_orders_still_filter(tmp_path):
    doc = yaml.safe_load(SMOOTH.read_text())
    doc["sensor"].update(enabled=True, filter_order=4)
    p = tmp_path / "ok.yaml"
    p.write_text(yaml.safe_dump(doc))
    cfg = load_config(p)
    blk = simulate(cfg, duration_s=0.5, seed=1)
    assert np.all(np.isfinite(blk.normal_force_N))


def test_huge_wheel_is_refused_before_the_static_sinkage(tmp_path):
    """A huge wheel made brentq raise RuntimeError (a traceback from `sim`).  Since session 7
    such a wheel (over 5 m: a unit slip) is refused by the configuration check, in the
    reader and in the testbed alike, before any root search."""
    p = preset_with(tmp_path, "wheel", "radius_m", 1e30)
    cfg = load_config(SMOOTH)
    with pytest.raises(ConfigError, match="wheel.radius_m is over 5 m"):
        VirtualTestbed(replace(cfg, wheel=replace(cfg.wheel, radius_m=1e30)))
    assert_one_line_error(cli("sim", "--config", p, "--duration", 1), "wheel.radius_m is over 5 m")


# -- /testbed/config inside a bag ---------------------------------------------------------------
def test_declared_filtered_must_be_a_boolean(block, tmp_path):
    """`filtered: "no"` used to read as True (bool of a non-empty string)."""
    cfg = load_config(SMOOTH)
    doc = contract_config_dict(cfg)
    doc["sensor"]["filtered"] = "no"
    with pytest.raises(ConfigError, match="sensor.filtered"):
        config_from_contract_yaml(yaml.safe_dump(doc))
    path = write(tmp_path, "filtered_str", block, doc)
    assert_one_line_error(cli("bag-info", path), "sensor.filtered")


def test_declared_nan_grouser_count_in_a_bag(block, tmp_path):
    doc = contract_config_dict(load_config(SMOOTH))
    doc["wheel"]["grousers"]["count"] = float("nan")
    path = write(tmp_path, "count_nan", block, doc)
    for cmd in ("bag-info", "estimate"):
        assert_one_line_error(cli(cmd, path), "wheel.grousers.count")


# -- bags ------------------------------------------------------------------------------------------
def test_bag_info_json_is_strict_with_non_finite_data(block, tmp_path):
    """bag-info --json printed NaN (not JSON) for an all-NaN channel and a 1-sample bag."""
    doc = contract_config_dict(load_config(SMOOTH))
    nan_bag = write(tmp_path, "nan_sinkage", replace(block, sinkage_m=np.full(len(block), np.nan)), doc)
    one = write(tmp_path, "one", block.slice(slice(0, 1)), doc)
    for path in (nan_bag, one):
        r = cli("bag-info", path, "--json")
        assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
        info = json.loads(r.stdout, parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
        assert all(v is None or math.isfinite(v) for v in info["means"].values())
    assert json.loads(cli("bag-info", nan_bag, "--json").stdout)["means"]["sinkage_m"] is None
    assert json.loads(cli("bag-info", one, "--json").stdout)["sample_rate_Hz"] is None


def test_analyze_refuses_sinkage_in_the_wrong_unit(tmp_path):
    """Sinkage in mm (6 m for a 0.1 m wheel) was analysed: 'no significant effect'."""
    cfg = load_config(SMOOTH)
    blk = simulate(cfg, duration_s=3.0, seed=1)
    path = write(tmp_path, "mm", replace(blk, sinkage_m=blk.sinkage_m * 1e3),
                 contract_config_dict(cfg))
    assert_one_line_error(cli("analyze", path, "--quiet"), "sinkage")


def test_estimate_on_fewer_samples_than_one_update(block, tmp_path):
    path = write(tmp_path, "ten", block.slice(slice(0, 10)), contract_config_dict(load_config(SMOOTH)))
    assert_one_line_error(cli("estimate", path), "fewer than one filter update")


# -- estimator parameters ----------------------------------------------------------------------
@pytest.mark.parametrize("key,value", [("q_K_rel", 1e300), ("kphi_prior_rel_std", 1e300),
                                       ("alpha", 1e-300), ("kappa", -9.0)])
def test_estimator_parameters_that_overflow_are_refused(tmp_path, key, value):
    p = tmp_path / "est.yaml"
    p.write_text(yaml.safe_dump({"estimator": {key: value}}))
    with pytest.raises(ConfigError, match=key):
        EstimatorParams.from_yaml(p)


def test_diverging_state_resets_instead_of_raising():
    """A huge random walk on ln K drove the state beyond exp()'s range: OverflowError in
    estimate() (a crash of the running node's timer)."""
    cfg = load_config(SMOOTH)
    blk = simulate(cfg, duration_s=2.0, seed=1)
    est = OnlineEstimator(cfg, EstimatorParams(q_K_rel=1e10))
    for k in range(len(blk)):
        est.update(Sample(*(float(getattr(blk, f)[k]) for f in Sample._fields)))
        est.estimate()          # never raises
    assert est.resets > 0 and "numerical failure" in (est.filter_error or "")


# -- output files ---------------------------------------------------------------------------------
def test_outputs_never_overwrite_without_force(tmp_path):
    cfg = load_config(SMOOTH)
    bag = write(tmp_path, "bag", simulate(cfg, duration_s=1.0, seed=1), contract_config_dict(cfg))
    keep = tmp_path / "mine.txt"
    keep.write_text("user data\n")
    for argv, opt in ((("estimate", bag, "--csv", keep), "--csv"),
                      (("estimate", bag, "--plot", keep), "--plot"),
                      (("sim", "--config", SMOOTH, "--duration", 1, "--plot", keep), "--plot")):
        assert_one_line_error(cli(*argv), f"{opt} {keep} exists already")
    assert keep.read_text() == "user data\n"
    # a directory or a path through a file: one line, before any work
    assert_one_line_error(cli("estimate", bag, "--csv", tmp_path), "is a directory")
    assert_one_line_error(cli("sim", "--config", SMOOTH, "--duration", 1, "--plot", tmp_path),
                          "is a directory")
    assert_one_line_error(cli("estimate", bag, "--csv", keep / "x.csv"), "not a directory")
    assert_one_line_error(cli("analyze", bag, "--quiet", "--report", keep), "not a directory")
    assert keep.read_text() == "user data\n"
    # --force replaces
    r = cli("estimate", bag, "--csv", keep, "--force")
    assert r.returncode == 0, r.stderr
    assert keep.read_text().startswith("t_s,")


# -- nodes: impossible parameters stop the start with one line ---------------------------------
@pytest.mark.parametrize("node, params, needle", [
    # a catch-up step of 1e9 x 1 kHz samples ran out of memory (traceback)
    ("wheel_sim", ["rate_factor:=1000000000.0"], "samples per second"),
    # the replaced sample rate was never validated: "Singular matrix"
    ("wheel_sim", ["sample_rate_Hz:=1000000000000.0"], "samples per second"),
    ("wheel_sim", ["batch_period_s:=0.0"], "batch_period_s must be > 0"),
    ("wheel_sim", ["prior_phi_deg:=95.0"], "soil.phi_deg"),
    # RCLError traceback from create_timer
    ("estimator", ["diagnostics_period_s:=-1.0"], "diagnostics_period_s must be > 0"),
    ("estimator", ["pair_window_s:=.nan"], "pair_window_s must be > 0"),
    ("estimator", ["max_pending:=-5"], "max_pending must be >= 1"),
])
def test_node_start_with_impossible_parameter(node, params, needle, ros_env):
    exe = Path(sys.executable).with_name(node)
    cmd = [str(exe), "--ros-args"] + [a for p in params for a in ("-p", p)]
    r = subprocess.run(cmd, env=ros_env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"{node}: error:") and needle in lines[0], r.stderr


# -- command-line numbers ---------------------------------------------------------------------------
def test_negative_seed_is_one_line(tmp_path):
    """numpy's 'expected non-negative integer' came out as a traceback from sim and record."""
    assert_one_line_error(cli("sim", "--config", SMOOTH, "--duration", 1, "--seed", -1), "seed")
    assert_one_line_error(cli("record", "--config", SMOOTH, "--out", tmp_path / "b", "--duration", 1,
                              "--seed", -1), "seed")
    assert not (tmp_path / "b").exists()


def test_record_refuses_a_run_that_cannot_fit_in_memory(tmp_path):
    """`record --duration 1e9` simulated until memory ran out (sim had the cap, record not)."""
    for extra in (("--duration", 1e9), ("--duration", 1, "--settle", 1e9)):
        r = cli_exe("record", "--config", SMOOTH, "--out", tmp_path / "b", *extra, timeout=30)
        assert_one_line_error(r, "samples, more than")
    assert not (tmp_path / "b").exists()


@pytest.mark.parametrize("opt,value", [("--delay", -1), ("--linger", "nan"),
                                       ("--wait-for-subscribers", -1)])
def test_replay_timing_options_must_be_non_negative(block, tmp_path, opt, value):
    path = write(tmp_path, "b", block, contract_config_dict(load_config(SMOOTH)))
    assert_one_line_error(cli_exe("replay", path, opt, value), opt)


@pytest.mark.parametrize("argv,needle", [(("--seed", -1), "--seed"), (("--rate", 1e9), "--rate"),
                                         (("--prior-kphi", "nan"), "--prior-kphi")])
def test_demo_refuses_what_wheel_sim_would_refuse(argv, needle):
    """The node's one-line reason went to its log: the demo said only 'a node exited'."""
    assert_one_line_error(cli_exe("demo", *argv), needle)


@pytest.mark.parametrize("duration", [1e-300, 0.0005, 0.002])
def test_sim_too_short_is_one_line(duration):
    """Under three samples: IndexError / ValueError tracebacks from the summary."""
    assert_one_line_error(cli("sim", "--config", SMOOTH, "--duration", duration), "--duration")


def test_estimate_reports_the_bags_diagnostics(tmp_path):
    """NaN samples were dropped by the filter without a word in the output."""
    cfg = load_config(SMOOTH)
    blk = simulate(cfg, duration_s=1.0, seed=1)
    bad = np.arange(len(blk)) % 7 == 0
    path = write(tmp_path, "nan", replace(blk, drawbar_pull_N=np.where(bad, np.nan, blk.drawbar_pull_N)),
                 contract_config_dict(cfg))
    needle = f"drawbar_pull_N: {int(bad.sum())} non-finite values"
    r = cli("estimate", path)
    assert r.returncode == 0 and f"diagnostic: {needle}" in r.stdout, r.stdout + r.stderr
    r = cli("estimate", path, "--json")
    out = json.loads(r.stdout, parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert out["diagnostics"] == [needle]


def test_binary_yaml_is_a_config_error(tmp_path):
    """A binary file given as YAML: UnicodeDecodeError traceback (presets, estimator and
    augmented parameter files)."""
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"\x89MCAP0\r\n\xff\xfe\x00\x01" * 10)
    with pytest.raises(ConfigError, match="not a text"):
        load_config(binary)
    with pytest.raises(ConfigError, match="not a text"):
        EstimatorParams.from_yaml(binary)
    assert_one_line_error(cli("sim", "--config", binary), "not a text")
    assert_one_line_error(cli("published", "--params", binary), "not a text")
