"""Effect classes through the testbed's effects hook: each does the physics it claims."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from terra_ros.core import effects as fx
from terra_ros.core.config import load_config
from terra_ros.core.testbed import VirtualTestbed, simulate, static_sinkage

CFG = load_config("config/smooth_wheel.yaml")


def _static(cfg):
    return replace(cfg, dynamic=replace(cfg.dynamic, enabled=False))


def _sine_fit(t, x, om):
    A = np.column_stack([np.sin(om * t), np.cos(om * t), np.ones_like(t), t])
    c, *_ = np.linalg.lstsq(A, x, rcond=None)
    return math.hypot(c[0], c[1]), math.atan2(c[1], c[0])


def test_base_effect_is_neutral():
    cfg = CFG.with_overrides(duration_s=3)
    a = simulate(cfg)
    b = simulate(cfg, effects=[fx.Effect()])
    for ch in ("sinkage_m", "normal_force_N", "drawbar_pull_N", "torque_Nm"):
        np.testing.assert_allclose(getattr(a, ch), getattr(b, ch), rtol=1e-12, atol=1e-15)


def test_runout_moves_the_rig_by_the_offset_at_wheel_rotation():
    cfg = _static(CFG).with_overrides(duration_s=16)
    e = fx.WheelRunout(60e-6, 0.4, 1, cfg.run.wheel_speed_rad_s)
    blk = simulate(cfg, effects=[e])
    m = blk.t_s > 2
    amp, _ = _sine_fit(blk.t_s[m], blk.sinkage_m[m], cfg.run.wheel_speed_rad_s)
    # the soil sees the rim e deeper; at 0.9 rad/s the rig follows quasi-statically
    assert amp == pytest.approx(e.offset_m, rel=0.05)
    assert e.frequency_rad_s == cfg.run.wheel_speed_rad_s
    # the rig position plus the offset is the static equilibrium sinkage (up to the rig's
    # lag C/k ~ 0.2 s behind the runout)
    zr = blk.sinkage_m[m] + e.sinkage_offset_m(blk.t_s[m], 0, blk.wheel_angle_rad[m])
    assert np.std(zr) < 0.25 * e.offset_m
    assert np.mean(zr) == pytest.approx(static_sinkage(cfg), abs=0.1 * e.offset_m)


def test_progressive_sinkage_rate():
    cfg = _static(CFG).with_overrides(duration_s=10)
    e = fx.ProgressiveSinkage(3e-5, onset_s=2.0)
    blk = simulate(cfg, effects=[e])
    m = blk.t_s > 4
    slope = np.polyfit(blk.t_s[m], blk.sinkage_m[m], 1)[0]
    assert slope == pytest.approx(e.rate_m_s, rel=0.02)
    ref = simulate(cfg)
    early = blk.t_s <= 2.0
    np.testing.assert_allclose(blk.sinkage_m[early], ref.sinkage_m[early], rtol=1e-12)


def test_soil_change_is_a_kphi_change():
    cfg = _static(CFG).with_overrides(duration_s=8)
    e = fx.SoilChange(3.0, 1.2, ramp_s=0.2)
    blk = simulate(cfg, effects=[e])
    # c = 0: the static stress is gamma b k'phi (z/b)^n, so scaling it is scaling k'phi
    stiff = replace(cfg, soil=replace(cfg.soil, kphi_prime=cfg.soil.kphi_prime * 1.2))
    assert blk.sinkage_m[-1] == pytest.approx(static_sinkage(stiff), rel=1e-3)
    assert blk.sinkage_m[2500] == pytest.approx(static_sinkage(cfg), rel=1e-3)


def test_guide_friction_law_and_stiction_holds_the_rig():
    f = fx.GuideFriction(1.0, 2.0, velocity_scale_m_s=2e-4).guide_friction
    assert f(0.0, 5.0) == 0.0
    assert f(1e-3, 0.0) == pytest.approx(-f(-1e-3, 0.0))
    assert f(1.0, 0.0) == pytest.approx(1.0, rel=1e-6)          # Coulomb at speed
    assert max(abs(f(v, 0.0)) for v in np.linspace(-0.01, 0.01, 2001)) <= 2.0
    cfg = CFG.with_overrides(duration_s=8)
    free = simulate(cfg)
    held = simulate(cfg, effects=[fx.GuideFriction(1.5, 2.5)])
    m = free.t_s > 3
    om = float(free.omega_rad_s[0])
    t = free.t_s[m]
    rz_free, rz_held = (_sine_fit(t, b.sinkage_m[m], om)[0] for b in (free, held))
    rf_free, rf_held = (_sine_fit(t, b.normal_force_N[m], om)[0] for b in (free, held))
    # the thesis' Fig. 4.13 reading: the wheel barely moves while the normal force varies
    assert rz_held < 0.3 * rz_free
    assert rf_held > 0.8 * rf_free


def test_density_field_statistics_and_repeatability():
    e = fx.TerrainDensityVariation(0.05, 0.04, seed=7, modes=256)
    x = np.linspace(0, 400.0, 40001)
    g = e.field(x)
    assert np.mean(g) == pytest.approx(0.0, abs=0.05)
    assert np.std(g) == pytest.approx(1.0, rel=0.1)
    lag = int(round(0.04 / (x[1] - x[0])))
    rho = np.mean(g[:-lag] * g[lag:]) / np.var(g)
    assert rho == pytest.approx(math.exp(-0.5), abs=0.1)       # Gaussian covariance at L
    e2 = fx.TerrainDensityVariation(0.05, 0.04, seed=7, modes=256)
    np.testing.assert_array_equal(e.stress_scale(0, x[:100], 0), e2.stress_scale(0, x[:100], 0))


def test_periodic_pressure_is_the_thesis_term_at_steady_state():
    """A time-clocked pressure with the thesis' amplitude reproduces the declared dynamic
    term (Eq. 4.17 with omega of Eq. 4.22) once the sinkage has settled."""
    cfg = CFG.with_overrides(duration_s=8)
    thesis = simulate(cfg)
    m = thesis.t_s > 3
    A = float(np.mean(thesis.amplitude_Pa[m]))
    om = float(thesis.omega_rad_s[0])
    e = fx.PeriodicPressure(A, cfg.dynamic.phase_rad, clock="time", omega_rad_s=om)
    mine = simulate(_static(cfg), effects=[e])
    for ch in ("sinkage_m", "normal_force_N", "drawbar_pull_N"):
        a, b = getattr(thesis, ch)[m], getattr(mine, ch)[m]
        assert np.std(a - b) < 0.03 * np.std(a), ch


def test_tabulated_scale_and_clock_validation():
    e = fx.TabulatedStressScale([0.0, 1.0, 2.0], [1.0, 1.1, 1.0])
    assert e.stress_scale(np.array([0.5, 1.0, 5.0]), 0, 0).tolist() == pytest.approx([1.05, 1.1, 1.0])
    with pytest.raises(ValueError):
        fx.PeriodicPressure(1.0, clock="angle")
    with pytest.raises(ValueError):
        fx.PeriodicPressure(1.0, clock="moon", omega_rad_s=1.0)
    assert {c.kind for c in (fx.WheelRunout(), fx.ProgressiveSinkage(1e-5), fx.GuideFriction(1.0),
                             fx.TerrainDensityVariation(0.01, 0.05), fx.SoilChange(1, 1.1))} == set(fx.KINDS)


def test_streaming_blocks_match_one_run_with_effects():
    cfg = CFG.with_overrides(duration_s=4)
    effs = [fx.WheelRunout(5e-5, 0.0, 1), fx.SoilChange(1.3, 1.1)]
    one = VirtualTestbed(cfg, seed=None, effects=effs).advance(4000)
    tb = VirtualTestbed(cfg, seed=None, effects=effs)
    two = [tb.advance(1500), tb.advance(2500)]
    z = np.concatenate([b.sinkage_m for b in two])
    np.testing.assert_allclose(z, one.sinkage_m, rtol=1e-9, atol=1e-12)
