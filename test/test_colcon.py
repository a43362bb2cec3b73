"""`colcon build` installs the node executables where `ros2 run terra_ros <exe>` looks.

There is no `ros2` CLI on PyPI, so the lookup is done the way ros2run does it:
``ament_index_python.get_package_prefix('terra_ros')`` + ``lib/terra_ros/<exe>``, with the
environment a sourced ``install/setup.bash`` gives (AMENT_PREFIX_PATH, PYTHONPATH).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from terra_ros.nodes.monitor import Monitor, stop_process

COLCON = Path(sys.executable).with_name("colcon")
SKIP = shutil.ignore_patterns(".venv", ".git", "bags", "build", "install", "log", "docs", "reports",
                              "*.egg-info", "__pycache__", ".pytest_cache")


@pytest.fixture(scope="module")
def workspace(repo_root, tmp_path_factory):
    if not COLCON.exists():
        pytest.skip(f"colcon not installed next to {sys.executable}")
    ws = tmp_path_factory.mktemp("ws")
    shutil.copytree(repo_root, ws / "src" / "terra_ros", ignore=SKIP)
    r = subprocess.run([str(COLCON), "build", "--base-paths", "src"], cwd=ws, capture_output=True,
                       text=True, timeout=180)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return ws


def _installed_env(ws: Path, base: dict) -> dict:
    """What `source install/setup.bash` sets for this package."""
    prefix = ws / "install" / "terra_ros"
    site = prefix / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    env = dict(base)
    env["AMENT_PREFIX_PATH"] = str(prefix)
    # the installed copy, not the checkout, must be what the executables import
    env["PYTHONPATH"] = str(site)
    return env


def _ros2_run_path(env: dict, exe: str) -> Path:
    code = ("from ament_index_python.packages import get_package_prefix; "
            "print(get_package_prefix('terra_ros'))")
    prefix = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                            timeout=60, check=True).stdout.strip()
    return Path(prefix) / "lib" / "terra_ros" / exe


def test_colcon_installs_executables_where_ros2_run_looks(workspace, ros_env):
    env = _installed_env(workspace, ros_env)
    for exe in ("wheel_sim", "estimator"):
        path = _ros2_run_path(env, exe)
        assert path.parent == workspace / "install" / "terra_ros" / "lib" / "terra_ros"
        assert path.is_file() and os.access(path, os.X_OK), path
        r = subprocess.run([str(path), "--help"], env=env, capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        assert r.stdout.startswith(f"usage: {exe}")
    share = workspace / "install" / "terra_ros" / "share" / "terra_ros" / "config"
    for name in ("smooth_wheel.yaml", "wheel_sim.yaml", "estimator_node.yaml", "estimator.yaml"):
        assert (share / name).is_file(), name


def test_installed_wheel_sim_runs_over_dds_with_the_installed_preset(workspace, ros_env, ros_domain):
    env = _installed_env(workspace, ros_env)
    exe = _ros2_run_path(env, "wheel_sim")
    params = workspace / "install" / "terra_ros" / "share" / "terra_ros" / "config" / "wheel_sim.yaml"
    proc = subprocess.Popen([str(exe), "--ros-args", "--params-file", str(params)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    m = None
    try:
        m = Monitor(ros_domain)
        truth = m.wait_for(lambda: m.truth if m.truth and m.truth["t_s"] > 0.5 else None, timeout=30)
        assert truth, "no /sim/truth from the installed wheel_sim"
        assert m.config and "soil_prior" in m.config
        # the preset came from the install's share/ through the ament index
        assert truth["preset"] == str(params.parent / "smooth_wheel.yaml")
        assert truth["slip"] == 0.5 and truth["load_N"] == 15.0     # from wheel_sim.yaml
        time.sleep(0.5)
        assert proc.poll() is None
    finally:
        if m is not None:
            m.close()
        stop_process(proc)
    out = proc.stdout.read()
    assert "Traceback" not in out, out
