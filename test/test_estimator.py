"""Accuracy, consistency and tracking of the online estimator on simulated testbed data.

Truth is what the simulator was given (its config and the SampleBlock truth arrays); the
estimator only sees the measurement arrays and the /testbed/config document.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import yaml

from terra_ros.core import model
from terra_ros.core.config import config_from_contract_yaml, contract_config_dict, load_config
from terra_ros.core.estimator import (EstimatorParams, OnlineEstimator, Sample, estimate_arrays,
                                      observability, simulate_slip_sweep)
from terra_ros.core.testbed import SampleBlock, VirtualTestbed, simulate

SOIL = ("kphi_prime", "phi_deg", "K_m")
SWEEP = (0.1, 0.4, 0.7, 0.9)       # identification run: slip steps of 5 s


def sim_cfg(preset, load=None, slip=None, eta=None, soil=None, sensor=True):
    cfg = load_config(preset).with_overrides(load_N=load, slip=slip, eta=eta)
    cfg = replace(cfg, sensor=replace(cfg.sensor, enabled=sensor))
    if soil:
        cfg = replace(cfg, soil=replace(cfg.soil, **soil))
    return cfg


def declared(cfg, **doc_overrides):
    """What the estimator gets: the /testbed/config document round-tripped through YAML,
    its soil_prior off the truth (k'phi -30 %, phi +4 deg, K +40 %) unless overridden."""
    doc = contract_config_dict(cfg)
    doc["soil_prior"].update(kphi_prime=0.7 * cfg.soil.kphi_prime, phi_deg=cfg.soil.phi_deg + 4.0,
                             K_m=1.4 * cfg.soil.K_m)
    for section, values in doc_overrides.items():
        doc[section].update(values)
    return config_from_contract_yaml(yaml.safe_dump(doc))


def truth_at(cfg, blk, t, window_s=2.0, phase=True):
    i = min(int(np.searchsorted(blk.t_s, t)), len(blk) - 1)
    m = (blk.t_s > t - window_s) & (blk.t_s <= t)
    out = {"kphi_prime": cfg.soil.kphi_prime, "phi_deg": cfg.soil.phi_deg, "K_m": cfg.soil.K_m,
           "omega_rad_s": float(blk.omega_rad_s[i]), "amplitude_Pa": float(blk.amplitude_Pa[m].mean()),
           "slip": float(blk.slip[i])}
    if phase:   # only meaningful for runs at one operating point from t = 0
        if cfg.wheel.has_grousers:
            ph = blk.phase_arg_rad[i] - cfg.wheel.grouser_count * blk.wheel_angle_rad[i]
        else:
            ph = blk.phase_arg_rad[i] - blk.omega_rad_s[i] * blk.t_s[i]
        out["phase_rad"] = float((ph + np.pi) % (2 * np.pi) - np.pi)
    return out


def at_time(history, t):
    return next(e for e in history if e.t_s >= t)


def coverage(cfg, blk, history, t0, t1=np.inf, phase=True):
    """Fraction of published estimates in [t0, t1] whose +-2 sigma band holds the truth."""
    hits: dict[str, list[bool]] = {}
    for e in history:
        if not t0 <= e.t_s <= t1:
            continue
        for name, tv in truth_at(cfg, blk, e.t_s, phase=phase).items():
            v, s = e.values[name]
            d = v - tv
            if name == "phase_rad":
                d = (d + np.pi) % (2 * np.pi) - np.pi
            hits.setdefault(name, []).append(abs(d) <= 2 * s)
    return {k: float(np.mean(v)) for k, v in hits.items()}


def check_accuracy(e, tr, omega_tol, a_tol=0.20, soil=True):
    v = {k: e.values[k][0] for k in e.values}
    if soil:
        assert abs(v["kphi_prime"] / tr["kphi_prime"] - 1) < 0.10, (v["kphi_prime"], tr)
        if "phi_deg" in e.held:
            # at one slip phi is not claimed (issue 15): held near its prior, honest std
            assert e.values["phi_deg"][1] > 0.5 * EstimatorParams().phi_prior_std_deg, e.values
        else:
            assert abs(v["phi_deg"] - tr["phi_deg"]) < 2.0, (v["phi_deg"], tr)
    assert abs(v["omega_rad_s"] / tr["omega_rad_s"] - 1) < omega_tol, (v["omega_rad_s"], tr)
    assert abs(v["amplitude_Pa"] / tr["amplitude_Pa"] - 1) < a_tol, (v["amplitude_Pa"], tr)


# ---------------------------------------------------------------------------------------
def test_smooth_preset_slip_05_accuracy_and_consistency():
    cfg = sim_cfg("config/smooth_wheel.yaml", slip=0.5)
    blk = simulate(cfg, duration_s=14, seed=3)
    final, hist = estimate_arrays(declared(cfg), blk)
    check_accuracy(at_time(hist, 10.0), truth_at(cfg, blk, 10.0), omega_tol=0.03)
    cov = coverage(cfg, blk, hist, t0=4.0)
    assert set(cov) == {"kphi_prime", "phi_deg", "K_m", "omega_rad_s", "amplitude_Pa", "phase_rad",
                        "slip"}
    assert min(cov.values()) >= 0.9, cov


def test_grouser_48N_frequency_and_amplitude():
    cfg = sim_cfg("config/grouser_16x10.yaml", load=48.0, slip=0.5, eta=1.15)
    blk = simulate(cfg, duration_s=14, seed=4)
    final, hist = estimate_arrays(declared(cfg), blk)
    e = at_time(hist, 10.0)
    tr = truth_at(cfg, blk, 10.0)
    ng_ww = cfg.wheel.grouser_count * float(np.mean(blk.wheel_speed_rad_s))
    assert abs(e.values["omega_rad_s"][0] / ng_ww - 1) < 0.02
    check_accuracy(e, tr, omega_tol=0.02, soil=False)
    cov = coverage(cfg, blk, hist, t0=4.0)
    assert min(cov.values()) >= 0.9, cov


def test_unfiltered_data_and_what_ignoring_the_filter_would_cost():
    """The estimator applies the declared 5 Hz Butterworth to its ripple prediction.

    On unfiltered data it recovers A; told (wrongly) that filtered data were raw, its A comes
    out low by about the filter's gain at the ripple frequency -- the bias it corrects.
    """
    cfg = sim_cfg("config/smooth_wheel.yaml", slip=0.25, sensor=False)
    blk = simulate(cfg, duration_s=8, seed=0)
    e, _ = estimate_arrays(declared(cfg), blk)
    tr = truth_at(cfg, blk, e.t_s)
    assert abs(e.values["amplitude_Pa"][0] / tr["amplitude_Pa"] - 1) < 0.05

    cfgf = sim_cfg("config/smooth_wheel.yaml", slip=0.25, sensor=True)
    blkf = simulate(cfgf, duration_s=8, seed=0)
    right, _ = estimate_arrays(declared(cfgf), blkf)
    wrong, _ = estimate_arrays(declared(cfgf, sensor={"filtered": False}), blkf)
    a_true = truth_at(cfgf, blkf, right.t_s)["amplitude_Pa"]
    from scipy import signal
    b, a = signal.butter(2, 5.0 / 500.0)
    w = tr["omega_rad_s"] / 1000.0
    gain = abs(signal.freqz(b, a, worN=[w])[1][0])
    assert 0.7 < gain < 0.9
    assert abs(right.values["amplitude_Pa"][0] / a_true - 1) < 0.06
    assert abs(wrong.values["amplitude_Pa"][0] / a_true - gain) < 0.06


def test_frequency_prior_off_is_corrected():
    """Declared ripple law 4 % off the simulated one: omega is estimated, not copied."""
    cfg = sim_cfg("config/smooth_wheel.yaml", slip=0.5)
    blk = simulate(cfg, duration_s=12, seed=5)
    omega_sim = float(blk.omega_rad_s[0])
    V = float(blk.carriage_speed_m_s[0])
    wrong_k = 1.04 * omega_sim / V
    decl = declared(cfg, dynamic={"frequency_law": "speed", "ripple_wavenumber_rad_per_m": wrong_k})
    assert abs(model.oscillation_frequency(decl, 0.5) / omega_sim - 1.04) < 1e-6
    _, hist = estimate_arrays(decl, blk)
    e = at_time(hist, 10.0)
    assert abs(e.values["omega_rad_s"][0] / omega_sim - 1) < 0.01
    assert abs(e.values["amplitude_Pa"][0] / truth_at(cfg, blk, 10.0)["amplitude_Pa"] - 1) < 0.2


# ---------------------------------------------------------------------------------------
def test_phi_and_K_not_separable_at_one_slip():
    """Observability: at one slip the phi-K pair is nearly degenerate; a slip sweep fixes it."""
    cfg = sim_cfg("config/smooth_wheel.yaml", slip=0.5)
    one = observability(cfg, [0.5])
    sweep = observability(cfg, [0.2, 0.5, 0.8])
    assert one["corr_phi_K"] > 0.999
    assert one["condition_number"] > 50 * sweep["condition_number"]
    assert sweep["std_phi_deg"] < 0.2 * one["std_phi_deg"]


def test_fixed_slip_keeps_phi_at_prior_with_honest_std():
    """Prior phi 4 deg off the truth, one slip: phi is not dragged, its std stays prior-sized,
    the truth stays inside 2 sigma of phi and K, and phi is reported as held."""
    cfg = sim_cfg("config/smooth_wheel.yaml", slip=0.5)
    blk = simulate(cfg, duration_s=12, seed=6)
    decl = declared(cfg, soil_prior={"phi_deg": cfg.soil.phi_deg + 4.0})
    params = EstimatorParams()
    final, hist = estimate_arrays(decl, blk, params)
    assert "phi_deg" in final.held
    assert final.values["phi_deg"][1] > 0.5 * params.phi_prior_std_deg
    drift = max(abs(e.values["phi_deg"][0] - decl.soil.phi_deg) for e in hist if e.t_s > 2)
    assert drift < 0.5 * params.phi_prior_std_deg
    cov = coverage(cfg, blk, hist, t0=4.0, phase=False)
    assert cov["phi_deg"] >= 0.9 and cov["K_m"] >= 0.9 and cov["kphi_prime"] >= 0.9, cov


@pytest.mark.parametrize("preset,load,eta", [("config/smooth_wheel.yaml", 15.0, 0.85),
                                             ("config/grouser_16x10.yaml", 48.0, 1.15)])
def test_random_soils_recovered_with_a_slip_sweep(preset, load, eta):
    """Soils unlike the presets' (declared prior left at the preset values), slip sweep
    0.1/0.4/0.7/0.9 x 5 s (phi and K separate only when the slip varies)."""
    rng = np.random.default_rng(20261212)
    for _ in range(2):
        soil = {"kphi_prime": float(rng.uniform(45.0, 120.0)),
                "phi_deg": float(rng.uniform(24.0, 34.0)),
                "K_m": float(np.exp(rng.uniform(np.log(0.015), np.log(0.045))))}
        base = sim_cfg(preset, load=load, slip=SWEEP[0], eta=eta)
        cfg = replace(base, soil=replace(base.soil, **soil))
        decl = declared(cfg)                        # soil_prior off the truth
        blk = simulate_slip_sweep(cfg, SWEEP, 5.0, seed=7)
        final, hist = estimate_arrays(decl, blk)
        tr = truth_at(cfg, blk, final.t_s, phase=False)
        check_accuracy(final, tr, omega_tol=0.03)
        assert final.values["phi_deg"][1] < 0.8 * EstimatorParams().phi_prior_std_deg
        cov = coverage(cfg, blk, hist, t0=17.0, phase=False)   # last segment, settled
        assert min(cov.values()) >= 0.9, (soil, cov)


def test_random_soil_at_fixed_slip_kphi_omega_amplitude():
    """Without a sweep the other targets still hold for a random soil; phi/K stay honest."""
    rng = np.random.default_rng(7)
    soil = {"kphi_prime": float(rng.uniform(45.0, 120.0)), "phi_deg": float(rng.uniform(24.0, 34.0)),
            "K_m": float(np.exp(rng.uniform(np.log(0.015), np.log(0.045))))}
    base = sim_cfg("config/smooth_wheel.yaml", slip=0.5)
    cfg = replace(base, soil=replace(base.soil, **soil))
    blk = simulate(cfg, duration_s=12, seed=8)
    _, hist = estimate_arrays(declared(cfg), blk)
    e = at_time(hist, 10.0)
    tr = truth_at(cfg, blk, 10.0)
    assert abs(e.values["kphi_prime"][0] / tr["kphi_prime"] - 1) < 0.10
    check_accuracy(e, tr, omega_tol=0.03, soil=False)
    cov = coverage(cfg, blk, hist, t0=4.0)
    assert min(cov.values()) >= 0.9, (soil, cov)


# ---------------------------------------------------------------------------------------
def test_slip_change_mid_run_is_tracked():
    cfg = sim_cfg("config/smooth_wheel.yaml", slip=0.25)
    blk = simulate_slip_sweep(cfg, [0.25, 0.6], 7.0, seed=9)
    _, hist = estimate_arrays(declared(cfg), blk)
    before, after = at_time(hist, 6.5), hist[-1]
    for e in (before, after):
        tr = truth_at(cfg, blk, e.t_s, phase=False)
        # two slips only partly separate phi and K (see the sweep test): k'phi, omega and A
        # must be on target, phi and K consistent (coverage below)
        check_accuracy(e, tr, omega_tol=0.03, soil=False)
        assert abs(e.values["kphi_prime"][0] / tr["kphi_prime"] - 1) < 0.10
        assert abs(e.values["slip"][0] - blk.slip[np.searchsorted(blk.t_s, e.t_s)]) < 0.01
    assert after.values["omega_rad_s"][0] < 0.7 * before.values["omega_rad_s"][0]
    cov = coverage(cfg, blk, hist, t0=10.0, phase=False)
    assert min(cov.values()) >= 0.9, cov


def test_load_change_mid_run_is_tracked():
    """New load mid-run, announced by a new /testbed/config (set_declared): soil is kept."""
    cfg = sim_cfg("config/smooth_wheel.yaml", load=15.0, slip=0.5)
    tb = VirtualTestbed(cfg, seed=10)
    first = tb.advance(6000)
    tb.set_load(30.0)
    second = tb.advance(6000)
    blk = SampleBlock.concatenate([first, second])
    est = OnlineEstimator(declared(cfg))
    for blk_part, load in ((first, 15.0), (second, 30.0)):
        if load != 15.0:
            est.set_declared(declared(cfg.with_overrides(load_N=load)))
            mid = est.estimate()
        for row in zip(*(getattr(blk_part, f) for f in Sample._fields)):
            est.update(Sample(*map(float, row)))
    end = est.estimate()
    tr = truth_at(replace(cfg, rig=replace(cfg.rig, normal_load_N=30.0)), blk, end.t_s)
    check_accuracy(end, tr, omega_tol=0.03)
    assert abs(mid.values["kphi_prime"][0] / cfg.soil.kphi_prime - 1) < 0.05   # kept
    assert est.health()[0] == "OK"


def test_undeclared_soil_change_is_followed_and_reported():
    """A 30 % stiffer patch from t = 6 s (an effect nothing declares): the filter does not go
    deaf (k'phi moves towards the new soil) and health says the model does not fit."""
    from terra_ros.core.effects import SoilChange

    cfg = sim_cfg("config/smooth_wheel.yaml", slip=0.5)
    blk = simulate(cfg, duration_s=12, seed=1, effects=[SoilChange(at_s=6.0, ratio=1.3)])
    est = OnlineEstimator(declared(cfg))
    for row in zip(*(getattr(blk, f) for f in Sample._fields)):
        est.update(Sample(*map(float, row)))
    kphi = est.estimate().values["kphi_prime"][0]
    assert kphi > 1.15 * cfg.soil.kphi_prime
    level, reason = est.health()
    assert level == "WARN" and "mismatch" in reason
