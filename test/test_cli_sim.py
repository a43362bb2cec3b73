"""`terra-ros sim` as a user runs it: a subprocess of the installed console script (the bad
input cases, which end before any work, run through the same ``cli.main`` in this process)."""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

from terra_ros.core.config import load_config
from terra_ros.core.testbed import CHANNELS, simulate, summarize

REPO = Path(__file__).resolve().parents[1]
EXE = REPO / ".venv" / "bin" / "terra-ros"
SMOOTH = str(REPO / "config" / "smooth_wheel.yaml")
GROUSER = str(REPO / "config" / "grouser_16x10.yaml")


def sim(*args, timeout=120):
    return subprocess.run([str(EXE), "sim", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)


def sim_json(*args) -> dict:
    res = sim(*args, "--json")
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def test_json_summary_is_the_simulation_of_the_given_operating_point():
    out = sim_json("--config", SMOOTH, "--load", 48, "--slip", 0.5, "--eta", 0.5,
                   "--duration", 4, "--seed", 3)
    assert set(out) == {"mean", "rms", "window_s", "realtime_factor", "realtime_factor_loop",
                        "startup_s"}
    assert out["realtime_factor_loop"] > out["realtime_factor"] > 0
    assert set(out["startup_s"]) == {"kernel_load", "tables"}
    for part in ("mean", "rms"):
        assert set(out[part]) == set(CHANNELS)
    # the same run in-process: the CLI adds nothing of its own
    cfg = load_config(SMOOTH).with_overrides(load_N=48, slip=0.5, eta=0.5, duration_s=4)
    ref = summarize(simulate(cfg, seed=3))
    for part in ("mean", "rms"):
        for ch in CHANNELS:
            assert out[part][ch] == pytest.approx(ref[part][ch], rel=1e-12, abs=1e-15)
    # default window: the second half; rms is mean-adjusted (a steady state near W = 48 N)
    assert out["window_s"] == pytest.approx([2.0, 4.0], abs=2e-3)
    assert out["mean"]["normal_force_N"] == pytest.approx(48.0, rel=5e-3)
    assert 0 < out["rms"]["normal_force_N"] < 0.2 * out["mean"]["normal_force_N"]
    assert out["realtime_factor"] > 0


def test_window_option_and_sensor_seed():
    a = sim_json("--config", GROUSER, "--duration", 3, "--window", 1, 2.5, "--sensor", "--seed", 5)
    b = sim_json("--config", GROUSER, "--duration", 3, "--window", 1, 2.5, "--sensor", "--seed", 5)
    c = sim_json("--config", GROUSER, "--duration", 3, "--window", 1, 2.5, "--sensor", "--seed", 6)
    assert a["window_s"] == [1.0, 2.5]
    assert a["mean"] == b["mean"] and a["rms"] == b["rms"]
    assert a["rms"] != c["rms"]
    cfg = load_config(GROUSER).with_overrides(duration_s=3)
    from dataclasses import replace
    cfg = replace(cfg, sensor=replace(cfg.sensor, enabled=True))
    ref = summarize(simulate(cfg, seed=5), (1.0, 2.5))
    assert a["rms"]["drawbar_pull_N"] == pytest.approx(ref["rms"]["drawbar_pull_N"], rel=1e-12)


def test_text_output_and_plot(tmp_path):
    png = tmp_path / "run.png"
    res = sim("--config", GROUSER, "--duration", 2, "--plot", png)
    assert res.returncode == 0, res.stderr
    for ch in CHANNELS:
        assert ch in res.stdout
    assert "real-time factor" in res.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import matplotlib.image as mpimg
    img = mpimg.imread(png)
    # four stacked time series: the plot is taller than wide
    assert img.shape[0] > 600 and img.shape[0] > 0.7 * img.shape[1]


def _bad_preset(tmp_path, key, value) -> Path:
    data = yaml.safe_load(Path(SMOOTH).read_text())
    section, leaf = key.split(".")
    data[section][leaf] = value
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def _malformed(tmp_path) -> Path:
    p = tmp_path / "malformed.yaml"
    p.write_text("wheel: {radius_m: 0.1\n  run: [\n")
    return p


BAD = [
    ("missing file", lambda t: ["--config", t / "nope.yaml"], "not found"),
    ("malformed yaml", lambda t: ["--config", _malformed(t)], "malformed"),
    ("negative radius", lambda t: ["--config", _bad_preset(t, "wheel.radius_m", -0.1)], "wheel.radius_m"),
    ("wrong type", lambda t: ["--config", _bad_preset(t, "run.slip", "quarter")], "run.slip"),
    ("slip >= 1", lambda t: ["--config", SMOOTH, "--slip", 1.0], "run.slip"),
    ("negative load", lambda t: ["--config", SMOOTH, "--load", -5], "rig.normal_load_N"),
    ("nan load", lambda t: ["--config", SMOOTH, "--load", "nan"], "rig.normal_load_N"),
    ("load beyond the soil", lambda t: ["--config", SMOOTH, "--load", 1e5], "cannot carry"),
    ("load below resolution", lambda t: ["--config", SMOOTH, "--load", 1e-12], "resolution"),
    ("zero duration", lambda t: ["--config", SMOOTH, "--duration", 0], "run.duration_s"),
    ("duration beyond memory", lambda t: ["--config", SMOOTH, "--duration", 1e9], "--duration"),
    ("window reversed", lambda t: ["--config", SMOOTH, "--duration", 2, "--window", 1.5, 0.5], "--window"),
    ("window past the end", lambda t: ["--config", SMOOTH, "--duration", 2, "--window", 1, 5], "--window"),
    ("plot dir missing", lambda t: ["--config", SMOOTH, "--duration", 1, "--plot", t / "no" / "x.png"], "--plot"),
    ("not a number", lambda t: ["--config", SMOOTH, "--load", "heavy"], "--load"),
    ("missing --config", lambda t: ["--slip", 0.3], "--config"),
]


@pytest.fixture(scope="module")
def bad_runs(tmp_path_factory):
    """All bad-input runs, in this process through terra_ros.cli.main (cli_inproc)."""
    from cli_inproc import run_cli
    return {name: run_cli(["sim", *argv(tmp_path_factory.mktemp("bad"))])
            for name, argv, _ in BAD}


@pytest.mark.parametrize("name,argv,needle", BAD, ids=[b[0] for b in BAD])
def test_bad_input_is_one_line_error(bad_runs, name, argv, needle):
    res = bad_runs[name]
    assert res.returncode != 0
    assert "Traceback" not in res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("terra-ros") and "error" in lines[0]
    assert needle in lines[0]
    assert res.stdout == ""
