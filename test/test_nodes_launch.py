"""The YAML launch files (issue 10): the reader starts exactly what they declare, anything it
does not support is one line, and the four-wheel rover's nodes estimate every wheel over DDS."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from terra_ros.nodes import launch_yaml, msgs
from terra_ros.nodes.monitor import Monitor

REPO = Path(__file__).resolve().parents[1]
ROVER = REPO / "launch" / "rover4.launch.yaml"
RIG = REPO / "launch" / "rig.launch.yaml"
RATE = 0.5          # simulated seconds per wall second in the four-wheel test
SPAN_S = 6.0        # simulated seconds of estimates each wheel must have


def _span_s(m) -> float:
    rows = list(m.estimates["slip"])
    return rows[-1][0] - rows[0][0] if len(rows) > 1 else 0.0


def _params(spec) -> dict:
    return {p[1]: p[2] for p in spec.params if p[0] == "value"}


def test_rig_and_rover_declare_exactly_their_nodes():
    rig = launch_yaml.load(RIG, {"slip": "0.3", "namespace": "/w1"})
    assert [n.full_name for n in rig] == ["/w1/wheel_sim", "/w1/estimator"]
    assert _params(rig[0])["slip"] == 0.3 and isinstance(_params(rig[0])["load_N"], float)
    cmd = rig[0].command()
    assert Path(cmd[0]).name == "wheel_sim" and Path(cmd[0]).is_file()
    assert cmd[cmd.index("-r") + 1] == "__node:=wheel_sim" and "__ns:=/w1" in cmd
    assert [p[1].name for p in rig[0].params if p[0] == "file"] == ["wheel_sim.yaml"]

    rover = launch_yaml.load(ROVER, {"rr_slip": "0.6"})
    assert [n.full_name for n in rover] == [f"/{w}/{n}" for w in ("fl", "fr", "rl", "rr")
                                             for n in ("wheel_sim", "estimator")]
    sims = [_params(n) for n in rover if n.executable == "wheel_sim"]
    assert len({s["load_N"] for s in sims}) == 4 and len({s["slip"] for s in sims}) == 4
    assert sims[-1]["slip"] == 0.6


@pytest.mark.parametrize("text, needle", [
    ("launch:\n- include: {file: x.launch.yaml}\n", "unsupported launch entity 'include'"),
    ("launch:\n- node: {pkg: terra_ros, exec: wheel_sim, if: 'true'}\n", "unsupported key(s) if"),
    ("launch:\n- node: {pkg: terra_ros, exec: wheel_sim, name: $(command ls)}\n",
     "unsupported substitution $(command ls)"),
    ("launch:\n- node: {pkg: terra_ros, exec: wheel_sim, name: $(var x)}\n", "no argument x declared"),
    ("launch:\n- arg: {name: x}\n", "argument x has no default"),
    ("launch: [\n", "malformed YAML"),
    ("nodes: []\n", "one mapping 'launch: [...]'"),
    ("launch:\n- node: {pkg: terra_ros, exec: nope}\n", "executable nope of package terra_ros not found"),
    ("launch:\n- node: {pkg: terra_ros, exec: wheel_sim}\n- node: {pkg: terra_ros, exec: wheel_sim}\n",
     "same name /wheel_sim"),
])
def test_unsupported_or_broken_launch_file_is_one_line(tmp_path, text, needle):
    f = tmp_path / "x.launch.yaml"
    f.write_text(text)
    with pytest.raises(launch_yaml.LaunchError) as exc:
        [n.command() for n in launch_yaml.load(f)]
    msg = str(exc.value)
    assert "\n" not in msg and needle in msg and str(f) in msg or "executable" in msg, msg


def test_the_command_says_it_in_one_line(tmp_path):
    f = tmp_path / "x.launch.yaml"
    f.write_text("launch:\n- include: {file: x.launch.yaml}\n")
    r = subprocess.run([sys.executable, "-m", "terra_ros.cli", "launch", str(f), "--print"],
                       capture_output=True, text=True, timeout=60)
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "unsupported launch entity" in lines[0], r.stderr
    r = subprocess.run([sys.executable, "-m", "terra_ros.cli", "launch", "rig", "slip"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "NAME:=VALUE" in r.stderr


def test_print_lists_one_command_per_node():
    r = subprocess.run([sys.executable, "-m", "terra_ros.cli", "launch", "rover4", "fl_slip:=0.1",
                        "--print"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    cmds = [x for x in r.stdout.splitlines() if not x.startswith("#")]
    assert len(cmds) == 8 and "-p slip:=0.1" in cmds[0] and "__ns:=/fl" in cmds[0]


def test_four_wheel_launch_estimates_every_wheel(ros_domain, ros_env, tmp_path):
    """The launch file's nodes, started by the reader; each wheel's estimator tracks its own
    wheel's slip (the declared k'phi prior 30 % below the truth)."""
    wheels = ("fl", "fr", "rl", "rr")
    # half real time: eight 1 kHz nodes on a shared 2-core machine
    nodes = launch_yaml.load(ROVER, {"prior_kphi_prime": "56.0", "rate_factor": str(RATE)})
    procs = launch_yaml.start(nodes, env=ros_env, log_dir=tmp_path)
    monitors = []
    try:
        monitors = [Monitor(ros_domain, namespace="/" + w, name="monitor_" + w) for w in wheels]
        want = {w: _params(n)["slip"] for w, n in zip(wheels, [n for n in nodes
                                                               if n.executable == "wheel_sim"])}
        for w, m in zip(wheels, monitors):
            got = m.wait_for(lambda: _span_s(m) >= SPAN_S, timeout=60 + 8 * SPAN_S / RATE)
            diag = m.diagnostics[-1] if m.diagnostics else None
            assert got, f"/{w}: no estimates; diagnostics {diag}; logs in {tmp_path}"
        for w, m in zip(wheels, monitors):
            _, s, _, _ = m.latest("slip")
            assert abs(s - want[w]) <= 0.02, f"/{w}: slip {s:.4f}, declared {want[w]}"
            assert m.truth and m.truth["namespace"] == "/" + w and m.truth["slip"] == want[w]
            _, k, _, _ = m.latest("kphi_prime")
            assert abs(k - 80.0) <= 0.15 * 80.0, f"/{w}: k'phi {k:.1f} (truth 80)"
            d = m.diagnostics[-1]
            assert d["values"]["received " + msgs.resolve(msgs.WRENCH_TOPIC, "/" + w)] != "0"
        assert all(p.poll() is None for p in procs), [p.returncode for p in procs]
    finally:
        for m in monitors:
            m.close()
        launch_yaml.stop(procs)
