"""The model against a second implementation written for the tests (test/independent_wheel.py:
scipy quad over the stress integrals, no code shared with model.py), and the estimator fed
data that its own measurement model did not make.

Priors are off the truth (k'phi +30 %, phi -4 deg, K +40 %).  Rule for data from another
model (issue 15, item 4): either the estimates meet their targets with honest sigma (truth
inside 2 sigma), or the health says the model does not fit."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import independent_wheel as iw
from terra_ros.core import model
from terra_ros.core.config import load_config
from terra_ros.core.estimator import EstimatorParams, Sample
from terra_ros.core.testbed import static_sinkage

from scripts.independent_data_check import feed as _feed
from scripts.independent_data_check import misses, smooth_250Hz
from scripts.independent_data_check import offset_prior as _prior

PARTS = ("normal_force_N", "drawbar_pull_N", "torque_Nm",
         "gain_normal_m2", "gain_drawbar_m2", "gain_torque_m3")


@pytest.fixture(scope="module")
def smooth(repo_root):
    return load_config(repo_root / "config" / "smooth_wheel.yaml")


def _other_soil(cfg):
    """n != 1 and cohesion: the power law's edge behaviour tests the quadrature."""
    return replace(cfg.soil, n=1.3, c_Pa=200.0, kc_prime=5.0, phi_deg=33.0, K_m=0.02,
                   kphi_prime=60.0)


@pytest.mark.parametrize("z", [0.004, 0.012, 0.02])
@pytest.mark.parametrize("slip", [0.1, 0.5, 0.9])
def test_force_parts_agree_with_the_independent_quadrature(smooth, z, slip):
    """Gauss-Legendre (model.py) vs adaptive quad: 1e-14 measured for n = 1, 3e-7 for n = 1.3
    (the integrand's (cos - cos theta_f)^n edge); tolerances 1e-12 and 1e-6."""
    for soil, rtol in ((smooth.soil, 1e-12), (_other_soil(smooth), 1e-6)):
        ref = iw.forces(z, slip, smooth.wheel, soil, smooth.contact)
        got = model.force_parts(z, slip, smooth.wheel, soil, smooth.contact)
        for k in PARTS:
            np.testing.assert_allclose(getattr(got, k)[0], ref[k], rtol=rtol, err_msg=k)
        # the dynamic term enters linearly (ERRATA 9): F(dp) = F0 + dp G in both
        with_dp = iw.forces(z, slip, smooth.wheel, soil, smooth.contact, dp=150.0)
        fz, dp_, tq = got.with_pressure(150.0)
        np.testing.assert_allclose([fz[0], dp_[0], tq[0]],
                                   [with_dp["normal_force_N"], with_dp["drawbar_pull_N"],
                                    with_dp["torque_Nm"]], rtol=max(rtol, 1e-12))


@pytest.mark.parametrize("slip", [0.25, 0.75])
def test_static_sinkage_and_smooth_ripple_agree(smooth, slip):
    """The testbed's static sinkage and the model's A (Eq. 4.21) and omega (Eq. 4.22)."""
    cfg = smooth.with_overrides(slip=slip, load_N=48.0, eta=0.5)
    z_ref = iw.equilibrium_sinkage(48.0, slip, cfg.wheel, cfg.soil, cfg.contact)
    assert static_sinkage(cfg) == pytest.approx(z_ref, rel=1e-9)
    A_ref, om_ref = iw.smooth_ripple(z_ref, slip, cfg)
    assert float(np.ravel(model.dynamic_amplitude(z_ref, 0.0, cfg))[0]) == pytest.approx(A_ref, rel=1e-12)
    assert model.oscillation_frequency(cfg) == pytest.approx(om_ref, rel=1e-12)


# ------------------------------------------------------------------------------------------
# the estimator on data from the independent implementation
# ------------------------------------------------------------------------------------------
def _run_250Hz(smooth, slip):
    return smooth_250Hz(slip)


def _within(est, name, truth, rel=None, abs_=None):
    v, s = est.values[name]
    err = abs(v - truth)
    assert err <= 2.0 * s, f"{name} {v:.5g} +- {s:.3g}: truth {truth:.5g} outside 2 sigma"
    if rel is not None:
        assert err <= rel * abs(truth), f"{name} {v:.5g}: {err / truth:.1%} off (limit {rel:.0%})"
    if abs_ is not None:
        assert err <= abs_, f"{name} {v:.5g}: {err:.3g} off (limit {abs_:g})"


def test_estimator_on_independent_data_at_one_slip(smooth):
    """Measured (seed 1, 10 s, estimator of c48cdf0): k'phi -4.0 % (sigma 5.6 %), A -5 %
    (sigma 50 %), omega -0.01 %; phi held at 26.0 +- 4.5 deg.  Limits: k'phi 8 %, A 10 %,
    omega 0.5 %, all inside 2 sigma; phi is reported held, with a sigma near the prior's."""
    cfg = _run_250Hz(smooth, 0.5)
    data = iw.synthetic_run(cfg, [0.5], 10.0, rate_Hz=250.0, seed=1)
    est, (level, why) = _feed(replace(cfg, soil=_prior(cfg.soil)), data)
    z = iw.equilibrium_sinkage(cfg.rig.normal_load_N, 0.5, cfg.wheel, cfg.soil, cfg.contact)
    A, om = iw.smooth_ripple(z, 0.5, cfg)
    _within(est, "kphi_prime", cfg.soil.kphi_prime, rel=0.08)
    _within(est, "amplitude_Pa", A, rel=0.10)
    _within(est, "omega_rad_s", om, rel=0.005)
    assert level == "OK", why
    assert "phi_deg" in est.held and "held near prior" in why
    assert est.values["phi_deg"][1] >= 0.7 * EstimatorParams().phi_prior_std_deg
    _within(est, "phi_deg", cfg.soil.phi_deg)
    _within(est, "K_m", cfg.soil.K_m)


def test_estimator_on_independent_data_over_a_slip_sweep(smooth):
    """Slips 0.25/0.5/0.75, 5 s each.  Measured: k'phi -0.6 % (sigma 4.3 %), K -9 %
    (sigma 24 %), phi 27.2 +- 2.9 deg, A +0.4 % (sigma 50 %), omega +0.02 %."""
    cfg = _run_250Hz(smooth, 0.25)
    slips = [0.25, 0.5, 0.75]
    data = iw.synthetic_run(cfg, slips, 5.0, rate_Hz=250.0, seed=1)
    est, (level, why) = _feed(replace(cfg, soil=_prior(cfg.soil)), data)
    z = iw.equilibrium_sinkage(cfg.rig.normal_load_N, 0.75, cfg.wheel, cfg.soil, cfg.contact)
    A, om = iw.smooth_ripple(z, 0.75, cfg)
    assert level == "OK", why
    _within(est, "kphi_prime", cfg.soil.kphi_prime, rel=0.05)
    _within(est, "phi_deg", cfg.soil.phi_deg, abs_=4.0)
    _within(est, "K_m", cfg.soil.K_m, rel=0.4)
    _within(est, "amplitude_Pa", A, rel=0.10)
    _within(est, "omega_rad_s", om, rel=0.005)


def _meets_targets_or_says_mismatch(est, level, why, truth_soil):
    """Issue 15 item 4: targets with honest sigma, or a health that names the misfit."""
    bad = misses(est, truth_soil)
    if bad:
        assert level != "OK" and "mismatch" in why, (
            f"estimates off with a silent health ({level}: {why}): " + "; ".join(bad))
    return bad


def test_wrong_peak_stress_coefficient_over_a_sweep_is_named(smooth):
    """Data made with b1 = 0.6, declared b1 = 0.2 (theta_m of Eq. 3.16), slips
    0.25/0.5/0.75: the fit cannot absorb it; measured: the health WARNs with the drawbar-pull
    and torque offsets beyond the model-error allowance (estimator before c48cdf0), then
    "measurement noise inflated x30" (after)."""
    cfg = _run_250Hz(smooth, 0.25)
    truth_cfg = replace(cfg, contact=replace(cfg.contact, b1=0.6))
    data = iw.synthetic_run(truth_cfg, [0.25, 0.5, 0.75], 5.0, rate_Hz=250.0, seed=1)
    est, (level, why) = _feed(replace(cfg, soil=_prior(cfg.soil)), data)
    bad = _meets_targets_or_says_mismatch(est, level, why, cfg.soil)
    if bad:     # which part: a wrong theta_m biases the mean forces (innovations.py)
        assert "biased: the mean force model" in why, why
    print(f"b1 mismatch, sweep: {level}: {why}; off: {bad}")


def test_augmented_model_declared_as_the_thesis_model(smooth):
    """The augmented model (rim-carried stress fluctuation + guide friction + runout,
    terra_ros/data/augmented.yaml) simulated on the virtual testbed, declared as the thesis
    model, priors off: measured k'phi +29 % (17 sigma), omega +3.6 %, and the health WARNs
    "model mismatch: measurement noise inflated x30"."""
    from terra_ros.core.augmented import augmented_effects
    from terra_ros.core.estimator import estimate_arrays  # noqa: F401  (same core as the CLI)
    from terra_ros.core.testbed import simulate
    cfg = replace(smooth.with_overrides(slip=0.5, duration_s=10.0),
                  sensor=replace(smooth.sensor, enabled=True))
    blk = simulate(cfg, seed=3, effects=augmented_effects(cfg))
    data = {f: getattr(blk, f) for f in Sample._fields}
    est, (level, why) = _feed(replace(cfg, soil=_prior(cfg.soil)), data)
    bad = _meets_targets_or_says_mismatch(est, level, why, cfg.soil)
    if bad:     # which part: the added fluctuation is zero-mean, not a mean-force error
        named = {p.split(" innovations")[0]: p for p in why.split("; ") if " innovations " in p}
        assert "the fluctuating part" in named.get("normal force", ""), why
    om = model.oscillation_frequency(cfg)
    v, s = est.values["omega_rad_s"]
    if abs(v - om) > 2 * s:          # the thesis' omega is still in the data: same rule
        assert level != "OK" and "mismatch" in why, f"omega {v:.4g} +- {s:.2g} (thesis {om:.4g}), {why}"
    print(f"augmented as thesis: {level}: {why}; off: {bad}; omega {v:.4g} +- {s:.2g} vs {om:.4g}")
