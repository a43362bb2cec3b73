"""A node that cannot start says why in one line (exit 2), never a traceback."""
from __future__ import annotations

import subprocess
import sys

import pytest


def _run(node, params, env):
    cmd = [sys.executable, "-m", f"terra_ros.nodes.{node}", "--ros-args"]
    for p in params:
        cmd += ["-p", p]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("node, params, line", [
    ("wheel_sim", ["config:=nope.yaml"], "wheel_sim: error: config file not found: nope.yaml"),
    ("wheel_sim", ["slip:=1.5"], "wheel_sim: error: run.slip must be in [0, 1) (got 1.5)"),
    ("wheel_sim", ["load_N:=-3.0"], "wheel_sim: error: rig.normal_load_N must be > 0 (got -3.0)"),
    ("wheel_sim", ["mute:=/wheel/sinkag"], "wheel_sim: error: mute: unknown topic(s) /wheel/sinkag"),
    ("wheel_sim", ["model:=bogus"], "wheel_sim: error: model must be 'thesis' or 'augmented'"),
    ("estimator", ["publish_rate_Hz:=0.0"], "estimator: error: publish_rate_Hz must be > 0"),
    ("estimator", ["estimator_params:={bad}"], "estimator: error: {bad}: malformed YAML"),
])
def test_impossible_start_is_one_line(node, params, line, ros_env, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("estimator: {update_rate_Hz: [\n")
    params = [p.format(bad=bad) for p in params]
    r = _run(node, params, ros_env)
    assert r.returncode == 2, r.stderr
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith(line.format(bad=bad)), r.stderr


def test_help_lists_the_parameters(ros_env):
    for node, names in (("wheel_sim", ("slip", "load_N", "publish_clock", "mute")),
                        ("estimator", ("estimator_params", "publish_rate_Hz", "topic_timeout_s"))):
        r = subprocess.run([sys.executable, "-m", f"terra_ros.nodes.{node}", "--help"], env=ros_env,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0 and r.stdout.startswith(f"usage: {node}")
        for n in names:
            assert f"  {n} " in r.stdout, n
