"""The simulated rover and the rover-mode estimator (core, no DDS)."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from terra_ros.core.config import ConfigError
from terra_ros.core.rover import ForceTable, RoverSim, grade_for_slip, sensor_streams
from terra_ros.core.rover_config import (GRAVITY_M_S2, load_rover_config, rover_config_from_dict,
                                         rover_config_to_dict, static_loads_N)
from terra_ros.core.rover_estimator import RoverEstimator, feed_streams, posterior_linearized_update


@pytest.fixture(scope="module")
def base(repo_root):
    return load_rover_config(repo_root / "config" / "rover.yaml")


@pytest.fixture(scope="module")
def climb(base):
    """A random-looking soil (not the preset's), climbing steadily at front slip 0.35."""
    soil = replace(base.soil, kphi_prime=97.0, phi_deg=31.0, K_m=0.021)
    cfg = base.with_soil(soil)
    cfg = replace(cfg, drive=replace(cfg.drive, initial_slip=0.35))
    tab = ForceTable(cfg, soil)
    cfg = replace(cfg, drive=replace(cfg.drive, grade_deg=grade_for_slip(cfg, 0.35, tab)))
    sim = RoverSim(cfg, seed=3)
    block = sim.run(12.0)
    return cfg, sim, block, sensor_streams(cfg, block, np.random.default_rng(4))


def test_config_round_trip_and_errors(base):
    again = rover_config_from_dict(rover_config_to_dict(base))
    assert again == base
    d = rover_config_to_dict(base)
    d["body"]["cg_to_front_axle_m"] = 0.5          # behind the rear axle
    with pytest.raises(ConfigError, match="body.cg_to_front_axle_m"):
        rover_config_from_dict(d)
    d = rover_config_to_dict(base)
    d["soil"]["phi_deg"] = 95.0
    with pytest.raises(ConfigError, match="soil.phi_deg"):
        rover_config_from_dict(d)
    d = rover_config_to_dict(base)
    d["body"]["mass_kg"] = "heavy"
    with pytest.raises(ConfigError, match="body.mass_kg"):
        rover_config_from_dict(d)


def test_load_transfer_moves_weight_to_the_rear(base):
    W = base.body.mass_kg * GRAVITY_M_S2
    fl, fr, rl, rr = static_loads_N(base.body, W, 0.0)
    assert fl + fr + rl + rr == pytest.approx(W)
    f2, _, r2, _ = static_loads_N(base.body, W, 10.0)
    L, h = base.body.wheelbase_m, base.body.cg_height_m
    assert r2 - rl == pytest.approx(0.5 * h * 10.0 / L)
    assert fl - f2 == pytest.approx(0.5 * h * 10.0 / L)


def test_rover_climbs_steadily_at_the_commanded_slip(climb):
    cfg, sim, block, _ = climb
    tail = block.t_s > 8.0
    slip = block.slip[tail].mean(axis=0)
    assert np.allclose(slip, 0.35, atol=0.01), slip
    # M a = sum DP - M g sin(grade): the body speed is steady, so sum DP = M g sin(grade)
    sum_dp = block.drawbar_pull_N[tail].sum(axis=1).mean()
    M = cfg.body.mass_kg
    assert sum_dp == pytest.approx(M * GRAVITY_M_S2 * math.sin(math.radians(cfg.drive.grade_deg)), rel=0.02)
    # the rear carries more: the pitch moment of the pulls
    loads = block.load_N[tail].mean(axis=0)
    assert loads[2] > loads[0] + 0.5 * cfg.body.cg_height_m * sum_dp / cfg.body.wheelbase_m * 0.9
    # the ripple of Eq. 4.17 makes the sinkage oscillate at every corner
    z = block.sinkage_m[tail]
    assert np.all(z.std(axis=0) > 1e-6)
    # the motor torque is what the soil demands: the quasi-static wheel at that slip and load
    _, _, t_qs = sim.steady_wheel(float(slip[0]), float(loads[0]))
    assert block.torque_Nm[tail, 0].mean() == pytest.approx(t_qs, rel=0.01)


def test_estimator_with_and_without_sinkage(climb):
    cfg, sim, block, streams = climb
    prior = replace(cfg.soil, kphi_prime=cfg.soil.kphi_prime * 0.7, phi_deg=cfg.soil.phi_deg + 4,
                    K_m=cfg.soil.K_m * 1.4)
    tail = block.t_s > block.t_s[-1] - 2.0
    true_slip = block.slip[tail].mean(axis=0)
    sigmas = {}
    for with_sink in (True, False):
        est = RoverEstimator(cfg, prior)
        last = feed_streams(est, streams, with_sinkage=with_sink)[-1]
        v, sd, obs = last.soil["kphi_prime"]
        assert abs(v / cfg.soil.kphi_prime - 1) < 0.15, (with_sink, v)
        assert abs(v - cfg.soil.kphi_prime) < 2 * sd, (with_sink, v, sd)
        assert 0 < obs < 1
        for w, s in zip(last.wheels, true_slip):
            assert abs(w.slip - s) < 0.02
            assert w.traction_margin_N > 0 and w.traction_margin_sigma_N > 0
        assert ("Z" in last.channels) == with_sink
        sigmas[with_sink] = sd
    assert sigmas[True] < 0.8 * sigmas[False]      # the sinkage measurement adds information


def test_bad_wheel_is_diagnosed_and_the_others_go_on(climb):
    cfg, _, _, streams = climb
    s = replace(streams, joint_effort_Nm=streams.joint_effort_Nm.copy())
    s.joint_effort_Nm[:, 1] = np.nan                     # fr: NaN effort throughout
    quiet = s.joint_t_s > 6.0
    s.joint_velocity_rad_s = s.joint_velocity_rad_s.copy()
    s.joint_velocity_rad_s[quiet, 3] = np.nan            # rr: no usable joint state after 6 s
    odom = s.odom_speed_m_s.copy()
    odom[len(odom) // 2] += 1.0                           # one odometry jump
    s = replace(s, odom_speed_m_s=odom)
    est = RoverEstimator(cfg, replace(cfg.soil, kphi_prime=70.0))
    out = feed_streams(est, s, with_sinkage=False)
    assert any("odometry jump" in e.message for e in out)
    last = out[-1]
    fr, rl = last.wheels[1], last.wheels[2]
    assert fr.level == "WARN" and "effort" in fr.message
    assert math.isfinite(rl.slip) and rl.level == "OK"
    assert math.isfinite(last.soil["kphi_prime"][0])
    assert last.updates > 10


def test_soil_change_is_tracked_within_5_s(base):
    """k'phi 80 -> 50 under all wheels at 8 s (sinkage topic present): the change is
    diagnosed and k'phi is within 15 % of the new soil, and stays, within 5 s."""
    from terra_ros.core.rover_config import SoilChangeParams
    soil = replace(base.soil, kphi_prime=80.0)
    cfg = replace(base.with_soil(soil), drive=replace(base.drive, initial_slip=0.3))
    cfg = replace(cfg, drive=replace(cfg.drive, grade_deg=grade_for_slip(cfg, 0.3, ForceTable(cfg, soil))))
    V = 0.7 * cfg.drive.wheel_speed_rad_s * cfg.wheel.radius_m
    cfg = replace(cfg, soil_change=SoilChangeParams(enabled=True, at_distance_m=8.0 * V,
                                                    soil=replace(soil, kphi_prime=50.0)))
    sim = RoverSim(cfg, seed=2)
    block = sim.run(14.0)
    t_change = float(block.t_s[np.argmax(block.soil_index > 0)])
    assert 7.5 < t_change < 8.5
    est = RoverEstimator(cfg, replace(soil, kphi_prime=56.0, phi_deg=32.0, K_m=0.022))
    out = feed_streams(est, sensor_streams(cfg, block, np.random.default_rng(3)))
    before = [e for e in out if e.t_s < t_change][-1].soil["kphi_prime"][0]
    assert abs(before / 80.0 - 1) < 0.15
    after = [e for e in out if e.t_s >= t_change + 5.0]
    assert after and all(abs(e.soil["kphi_prime"][0] / 50.0 - 1) < 0.15 for e in after)
    assert any("soil changed" in e.message for e in out if e.t_s > t_change)
    assert not any("soil changed" in e.message for e in out if e.t_s < t_change)


def test_random_draws_as_in_the_benchmark(base, repo_root):
    """Three draws of benchmarks/bench_rover_estimator.py (random soil, slip 0.1-0.6, prior off
    the truth), 10 s each, with and without sinkage."""
    import sys
    sys.path.insert(0, str(repo_root / "benchmarks"))
    from bench_rover_estimator import draw_case, run_case
    rng = np.random.default_rng(11)
    for d in range(3):
        soil, prior, slip = draw_case(rng, base)
        res, _, _ = run_case(base, soil, prior, slip, 10.0, seed=100 + d)
        for mode, r in res.items():
            v, sd, _, truth = r["kphi_prime"]
            assert abs(v / truth - 1) < 0.15 and abs(v - truth) < 2 * sd, (d, mode, v, sd, truth)
            assert r["slip_err"] < 0.02 and r["dp03_err"] < 0.15, (d, mode, r["slip_err"], r["dp03_err"])
        assert res["with sinkage"]["kphi_prime"][1] < res["without sinkage"]["kphi_prime"][1]


def test_a_lasting_odometry_step_is_followed_not_rejected(climb):
    """One odometry sample far off is a jump (rejected); a speed that stays there is real."""
    cfg, _, block, streams = climb
    odom = streams.odom_speed_m_s.copy()
    late = streams.odom_t_s > 6.0
    odom[late] -= 0.055                                   # the body nearly stops: slip ~0.95
    est = RoverEstimator(cfg, replace(cfg.soil, kphi_prime=70.0))
    out = feed_streams(est, replace(streams, odom_speed_m_s=odom), with_sinkage=False)
    v_late = odom[late].mean()
    expect = 1.0 - v_late / (cfg.drive.wheel_speed_rad_s * cfg.wheel.radius_m)
    assert abs(out[-1].wheels[0].slip - expect) < 0.02, (out[-1].wheels[0].slip, expect)
    assert math.isfinite(out[-1].soil["kphi_prime"][0])


def _ukf_1d(h, prior_mean, prior_sd):
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
    ukf = UnscentedKalmanFilter(dim_x=1, dim_z=1, dt=1.0, hx=h, fx=lambda x, dt: x,
                                points=MerweScaledSigmaPoints(1, alpha=0.3, beta=2.0, kappa=0.0))
    ukf.x, ukf.P, ukf.Q = np.array([prior_mean]), np.array([[prior_sd ** 2]]), np.zeros((1, 1))
    ukf.predict()                     # the sigma points of the prediction (Q = 0: the prior)
    return ukf


def test_posterior_linearized_update_is_the_kalman_update_for_linear_h_and_closer_otherwise():
    """Linear h: the Kalman update.  Curved h (z = exp(2 x), the prior N(0, 1) far from the
    measured value): one UKF pass is far off the exact posterior (on a grid), the iterated one
    matches its mean and sigma."""
    lin = _ukf_1d(lambda x: 3.0 * x, 0.0, 1.0)
    posterior_linearized_update(lin, np.array([1.5]), np.array([[0.25]]), lambda x: 3.0 * x)
    k = 3.0 / (9.0 + 0.25)
    assert lin.x[0] == pytest.approx(k * 1.5) and lin.P[0, 0] == pytest.approx(1 - 3.0 * k)
    h = lambda x: np.exp(2.0 * x)  # noqa: E731
    z, r = 4.0, 0.3 ** 2
    grid = np.linspace(-4, 4, 20001)
    w = np.exp(-0.5 * grid ** 2 - 0.5 * (z - np.exp(2 * grid)) ** 2 / r)
    mean = float(np.sum(w * grid) / w.sum())
    sd = math.sqrt(float(np.sum(w * (grid - mean) ** 2) / w.sum()))
    one = _ukf_1d(h, 0.0, 1.0)
    one.update(np.array([z]), R=np.array([[r]]), hx=h)
    it = _ukf_1d(h, 0.0, 1.0)
    passes = posterior_linearized_update(it, np.array([z]), np.array([[r]]), h, iterations=8)
    assert abs(one.x[0] - mean) > 0.4 and math.sqrt(one.P[0, 0]) > 10 * sd     # one pass is far off
    assert passes > 1
    assert abs(it.x[0] - mean) < 0.01 and abs(math.sqrt(it.P[0, 0]) / sd - 1) < 0.2
