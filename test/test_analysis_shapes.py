"""The analysis on effects shaped unlike its catalogue (issue 15, item 5).

The full table over seeds is `scripts/analysis_shapes.py` (docs/analysis.md); here, one
shape per law the catalogue does not have, kept short for the suite's budget.
"""
from __future__ import annotations

import numpy as np

from terra_ros.core import bagio
from terra_ros.core.analysis import RunData, analyze
from terra_ros.core.analysis.shaped_runs import EXPECTED, drift_wheel_speed, shaped_run
from terra_ros.core.config import load_config
from terra_ros.core.testbed import simulate


def _analyse(tmp_path, shape, seed, duration_s):
    block, declared, truth = shaped_run(shape, seed, duration_s)
    bagio.write_bag(tmp_path / "bag", block, declared, truth=truth, truth_samples=False)
    return analyze(RunData.from_bag(bagio.read_bag(tmp_path / "bag", sim=False))), truth


def test_stick_slip_friction_is_found_as_friction_and_nothing_else(tmp_path):
    """Break-away level twice the Coulomb level and another regularisation velocity, where
    the catalogue fits F_c tanh(v / 2e-4)."""
    res, truth = _analyse(tmp_path, "stick_slip", 1, 12.0)
    assert sorted(e["kind"] for e in res["effects"]) == list(EXPECTED["stick_slip"]), \
        (res["conclusion"], truth["effects"])


def test_a_drifting_wheel_speed_keeps_runout_locked_to_the_wheel_angle():
    cfg = load_config("config/smooth_wheel.yaml").with_overrides(slip=0.3)
    blk = simulate(cfg, duration_s=4.0, seed=2)
    out = drift_wheel_speed(blk, 0.05)
    T = blk.t_s[-1] - blk.t_s[0]
    u = out.t_s - out.t_s[0]
    np.testing.assert_allclose(out.wheel_speed_rad_s, cfg.run.wheel_speed_rad_s * (1 + 0.05 * u / T))
    # the angle is the integral of the drifting speed, and the slip (speed ratio) is unchanged
    np.testing.assert_allclose(out.wheel_angle_rad - out.wheel_angle_rad[0],
                               cfg.run.wheel_speed_rad_s * (u + 0.025 * u * u / T), atol=1e-9)
    np.testing.assert_allclose(out.carriage_speed_m_s / out.wheel_speed_rad_s,
                               blk.carriage_speed_m_s[0] / blk.wheel_speed_rad_s[0], rtol=1e-12)
    assert np.all(np.diff(out.t_s) > 0) and len(out) < len(blk)
