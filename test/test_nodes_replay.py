"""A bag replayed over DDS (`terra-ros replay`) into the estimator node gives the same final
estimates as `terra-ros estimate` on that bag (the same core, fed without DDS)."""
from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from terra_ros.nodes.monitor import Monitor, estimate_error, start_node, stop_process

NAMES = ("kphi_prime", "phi_deg", "K_m", "amplitude_Pa", "omega_rad_s", "phase_rad", "wavenumber")


@pytest.mark.parametrize("bag", ["smooth_W15_i050", "g16x10_W48_i025"])
def test_replay_into_the_node_matches_terra_ros_estimate(bag, repo_root, ros_env, ros_domain, tmp_path):
    path = repo_root / "bags" / bag
    if not path.is_dir():
        pytest.skip(f"bundled bag {bag} not present")
    cli = subprocess.run([sys.executable, "-m", "terra_ros.cli", "estimate", str(path), "--json",
                          "--no-progress"], env=ros_env, capture_output=True, text=True, timeout=120)
    assert cli.returncode == 0, cli.stderr
    doc = json.loads(cli.stdout)
    offline = doc["estimates"]

    est = replay = m = None
    try:
        m = Monitor(ros_domain)
        est = start_node("estimator", {"use_sim_time": True}, ros_env,
                         log=open(tmp_path / "estimator.log", "w"))
        replay = subprocess.run(
            [sys.executable, "-m", "terra_ros.cli", "replay", str(path), "--rate", "4", "--clock",
             "--wait-for-subscribers", "1", "--wait-timeout", "30", "--quiet"],
            env=ros_env, capture_output=True, text=True, timeout=120)
        assert replay.returncode == 0, replay.stderr
        # the last estimate comes out on the estimator's steady diagnostics timer
        time.sleep(1.5)
        assert est.poll() is None
        d = m.diagnostics[-1]
        assert int(d["values"]["samples_rejected"]) == 0, d
        # every sample of the bag arrived, paired, and went into the filter
        assert int(d["values"]["samples_accepted"]) == doc["samples"], d["values"]
        for name in NAMES:
            _, v, s, _ = m.latest(name)
            ref = offline[name]
            # the same core fed the same samples: measured <= 3.1e-11 sigma (README: 1e-11 sigma)
            tol = 1e-9 * min(s, ref["std"])
            diff = abs(estimate_error(name, v, ref["value"]))
            print(f"{bag} {name}: |DDS - offline| = {diff / tol:.2g} sigma")
            assert diff <= tol, (f"{bag}: {name} over DDS {v:.6g} +- {s:.3g}, "
                                                  f"terra-ros estimate {ref['value']:.6g} +- {ref['std']:.3g}")
    finally:
        if m is not None:
            m.close()
        stop_process(est)
