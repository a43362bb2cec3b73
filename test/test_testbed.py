"""The virtual testbed against physics: equilibrium, spectra, an independent ODE solution,
the thesis' filter, determinism, explicit clipping, and the thesis' RMS tables."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import integrate, signal

from terra_ros.core import model, testbed
from terra_ros.core.config import load_config
from terra_ros.core.testbed import (CHANNELS, SimulationError, VirtualTestbed, butterworth,
                                    mean_adjusted_rms, simulate, static_sinkage, summarize)

SMOOTH = load_config("config/smooth_wheel.yaml")
GROUSER = load_config("config/grouser_16x10.yaml")


def _dyn(cfg, **kw):
    return replace(cfg, dynamic=replace(cfg.dynamic, **kw))


def _whole_periods(block, omega, t_start):
    """Mask of the samples in the largest whole number of periods after t_start."""
    period = 2 * math.pi / omega
    n_per = math.floor((block.t_s[-1] - t_start) / period)
    return (block.t_s >= t_start) & (block.t_s < t_start + n_per * period)


def _peak_frequency_Hz(x, fs):
    """Frequency of the largest spectral peak (Hann window, 8x zero padding, DC removed)."""
    x = np.asarray(x, float) - np.mean(x)
    nfft = 8 * len(x)
    spec = np.abs(np.fft.rfft(x * np.hanning(len(x)), nfft))
    f = np.fft.rfftfreq(nfft, 1.0 / fs)
    spec[f < 0.3] = 0.0
    return f[np.argmax(spec)]


# --------------------------------------------------------------------------------------
# equilibrium
# --------------------------------------------------------------------------------------
CASES = [
    ("smooth 15 N", SMOOTH.with_overrides(load_N=15, slip=0.25, eta=0.85)),
    ("smooth 64 N", SMOOTH.with_overrides(load_N=64, slip=0.75, eta=0.6)),
    ("grouser 66 N", GROUSER.with_overrides(slip=0.35)),
]


@pytest.mark.parametrize("name,cfg", CASES, ids=[c[0] for c in CASES])
def test_steady_state_normal_force_equals_load(name, cfg):
    """Averaged over whole periods, M z'' and C z' vanish: mean Fz = W."""
    blk = simulate(cfg, duration_s=12.0)
    m = _whole_periods(blk, model.oscillation_frequency(cfg), 4.0)
    W = cfg.rig.normal_load_N
    assert np.mean(blk.normal_force_N[m]) == pytest.approx(W, rel=2e-3)
    # the static sinkage carries the load statically: Fz0(z_eq) = W
    z_eq = static_sinkage(cfg)
    fp = model.force_parts(z_eq, cfg.run.slip, cfg.wheel, cfg.soil, cfg.contact)
    assert fp.normal_force_N[0] == pytest.approx(W, rel=1e-9)
    # and the simulated wheel oscillates about it
    assert np.mean(blk.sinkage_m[m]) == pytest.approx(z_eq, rel=1e-2)


@pytest.mark.parametrize("name,cfg", CASES, ids=[c[0] for c in CASES])
def test_no_oscillation_without_dynamic_coefficients(name, cfg):
    """k'a = k'g = 0: the classic model settles and stays constant."""
    cfg = _dyn(cfg, ka_prime=0.0, kg_prime=0.0)
    blk = simulate(cfg, duration_s=8.0)
    late = blk.t_s >= 5.0          # the overdamped settling from 2 mm is over
    for ch in CHANNELS:
        x = getattr(blk, ch)[late]
        assert np.ptp(x) <= 1e-9 * max(abs(np.mean(x)), 1e-12), ch
    assert np.all(blk.amplitude_Pa == 0.0)
    fp = model.force_parts(blk.sinkage_m[-1], cfg.run.slip, cfg.wheel, cfg.soil, cfg.contact)
    assert blk.drawbar_pull_N[-1] == pytest.approx(fp.drawbar_pull_N[0], rel=1e-6)
    assert blk.torque_Nm[-1] == pytest.approx(fp.torque_Nm[0], rel=1e-6)


def test_smooth_wheel_means_unchanged_by_dynamic_term():
    """The smooth-wheel term averages out of the forces (thesis Section 4.4): simulated means
    over whole periods match the classic model's to well under the oscillation amplitude."""
    cfg = SMOOTH.with_overrides(load_N=48, slip=0.5, eta=0.5)
    on = simulate(cfg, duration_s=12.0)
    off = simulate(_dyn(cfg, ka_prime=0.0), duration_s=12.0)
    m = _whole_periods(on, model.oscillation_frequency(cfg), 4.0)
    for ch in CHANNELS:
        x_on, x_off = getattr(on, ch)[m], getattr(off, ch)[m]
        assert abs(np.mean(x_on) - np.mean(x_off)) < 0.05 * mean_adjusted_rms(x_on), ch


def test_set_load_and_slip_track_the_new_operating_point():
    tb = VirtualTestbed(SMOOTH.with_overrides(load_N=15, slip=0.25), seed=0)
    tb.advance(3000)
    tb.set_load(48.0)
    tb.set_slip(0.5)
    blk = tb.advance(9000)
    m = _whole_periods(blk, model.oscillation_frequency(tb.cfg), blk.t_s[0] + 4.0)
    assert np.mean(blk.normal_force_N[m]) == pytest.approx(48.0, rel=2e-3)
    assert np.all(blk.slip == 0.5) and np.all(blk.normal_load_N == 48.0)
    assert np.mean(blk.sinkage_m[m]) == pytest.approx(
        static_sinkage(tb.cfg, slip=0.5, load_N=48.0), rel=1e-2)
    # carriage speed follows Eq. 4.8 and the time base continues
    assert blk.carriage_speed_m_s[0] == pytest.approx(0.5 * 0.91 * 0.1)
    assert blk.t_s[0] == pytest.approx(3.0)


def test_impossible_load_is_a_clear_error():
    with pytest.raises(SimulationError, match="cannot carry"):
        VirtualTestbed(SMOOTH.with_overrides(load_N=1e5))


# --------------------------------------------------------------------------------------
# against an independent integration of the rig ODE (no tables, adaptive RK45)
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("cfg", [SMOOTH.with_overrides(slip=0.5), GROUSER],
                         ids=["smooth", "grouser"])
def test_trajectory_matches_adaptive_integration_of_the_model(cfg):
    """M z'' = W - Fz(z, t) - C z' solved by solve_ivp on the model functions directly."""
    T = 1.2
    blk = simulate(cfg, duration_s=T)
    M, C, W = cfg.rig.moving_mass_kg, cfg.rig.damping_Ns_per_m, cfg.rig.normal_load_N
    ww, ng, phi0 = cfg.run.wheel_speed_rad_s, cfg.wheel.grouser_count, cfg.dynamic.phase_rad
    omega = model.oscillation_frequency(cfg)

    def rhs(t, y):
        z, v = y
        angle = ww * t
        arg = ng * angle + phi0 if cfg.wheel.has_grousers else omega * t + phi0
        dp = float(model.dynamic_amplitude(z, angle, cfg)) * math.sin(arg)
        fz = model.wheel_forces(z, cfg.run.slip, cfg.wheel, cfg.soil, cfg.contact, dp)[0][0]
        return [v, (W - fz - C * v) / M]

    sol = integrate.solve_ivp(rhs, (0.0, T), [cfg.rig.initial_sinkage_m, 0.0], method="RK45",
                              t_eval=blk.t_s[::10], rtol=1e-9, atol=1e-12, max_step=5e-4)
    assert sol.success
    z_sim = blk.sinkage_m[::10]
    scale = np.ptp(z_sim)
    assert np.max(np.abs(z_sim - sol.y[0])) < 2e-3 * scale


@pytest.mark.parametrize("cfg", [SMOOTH, GROUSER], ids=["smooth", "grouser"])
def test_outputs_are_the_model_forces_at_the_sample_states(cfg):
    """The published forces are Eqs. 4.9-4.11 at the sampled sinkage and dynamic pressure."""
    blk = simulate(cfg, duration_s=3.0)
    sl = slice(0, None, 5)
    z, ang = blk.sinkage_m[sl], blk.wheel_angle_rad[sl]
    amp = model.dynamic_amplitude(z, ang, cfg)
    # bilinear tables; the single-grouser stress has a kink where its surcharge arc reaches
    # theta_r, where the interpolation error is first order: ~1 % there, ~1e-4 elsewhere
    rel = np.abs(blk.amplitude_Pa[sl] - amp) / np.maximum(amp, 1e-6 * np.max(amp))
    assert np.max(rel) < 2e-2 and np.percentile(rel, 99) < 2e-3
    dp = amp * np.sin(blk.phase_arg_rad[sl])
    ref = model.wheel_forces(z, cfg.run.slip, cfg.wheel, cfg.soil, cfg.contact, dp)
    # claimed: 1e-6 of the std (smooth; measured 1.7e-7) and ~1e-3 (grousers; measured 1.4e-3)
    tol = 2e-3 if cfg.wheel.has_grousers else 2e-6
    for got, r in zip((blk.normal_force_N[sl], blk.drawbar_pull_N[sl], blk.torque_Nm[sl]), ref):
        assert np.max(np.abs(got - r)) < tol * np.std(r)


def test_table_band_does_not_change_results(monkeypatch):
    """A narrow force table forces re-tabulation mid-run; the samples stay the same."""
    ref = simulate(GROUSER, duration_s=3.0)
    monkeypatch.setattr(testbed, "Z_BAND", 1.01)
    retries = []
    orig = VirtualTestbed._retry_wider

    def spy(self, n, z_bad):
        retries.append(z_bad)
        return orig(self, n, z_bad)

    monkeypatch.setattr(VirtualTestbed, "_retry_wider", spy)
    narrow = simulate(GROUSER, duration_s=3.0)
    assert retries, "the narrow band should have been left"
    for ch in CHANNELS:
        a, b = getattr(ref, ch), getattr(narrow, ch)
        assert np.max(np.abs(a - b)) < 1e-3 * np.std(a), ch


@pytest.mark.parametrize("rate", [200.0, 50.0, 20.0])
def test_other_sample_rates_give_the_same_run(rate):
    """CONTRACT: other rates must work.  Coarse samples are integrated in sub-steps, so the
    samples are those of the 1 kHz run at the coarser times."""
    cfg = GROUSER.with_overrides(duration_s=6.0)
    slow = replace(cfg, run=replace(cfg.run, sample_rate_Hz=rate),
                   sensor=replace(cfg.sensor, filter_cutoff_Hz=min(5.0, rate / 4)))
    ref, blk = simulate(cfg), simulate(slow)
    assert len(blk) == int(6.0 * rate)
    np.testing.assert_allclose(np.diff(blk.t_s), 1.0 / rate, rtol=1e-9)
    stride = int(round(1000.0 / rate))
    for ch in CHANNELS:
        a, b = getattr(ref, ch)[::stride], getattr(blk, ch)
        assert np.max(np.abs(a - b)) < 2e-3 * np.std(a), ch


# --------------------------------------------------------------------------------------
# frequencies from spectra of simulated output
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("n_g,ww", [(16, 0.91), (32, 0.91), (16, 1.5)])
def test_grouser_frequency_in_the_spectrum(n_g, ww):
    """The dominant oscillation is the grouser passing frequency n_g omega_w (ERRATA 1)."""
    cfg = replace(GROUSER, wheel=replace(GROUSER.wheel, grouser_count=n_g),
                  run=replace(GROUSER.run, wheel_speed_rad_s=ww))
    blk = simulate(cfg, duration_s=12.0)
    late = blk.t_s >= 2.0
    expected = n_g * ww / (2 * math.pi)
    fs = cfg.run.sample_rate_Hz
    resolution = 1.0 / (blk.t_s[late][-1] - blk.t_s[late][0])
    for ch in ("drawbar_pull_N", "normal_force_N", "sinkage_m"):
        assert _peak_frequency_Hz(getattr(blk, ch)[late], fs) == pytest.approx(
            expected, abs=0.5 * resolution), ch


@pytest.mark.parametrize("law,slip,ww", [("thesis", 0.25, 0.91), ("thesis", 0.75, 0.91),
                                         ("speed", 0.5, 0.91), ("speed", 0.5, 1.6)])
def test_smooth_wheel_frequency_in_the_spectrum(law, slip, ww):
    cfg = _dyn(SMOOTH.with_overrides(slip=slip), frequency_law=law)
    cfg = replace(cfg, run=replace(cfg.run, wheel_speed_rad_s=ww))
    if law == "thesis":
        expected = (-36.9 * slip + 36.5) / (2 * math.pi)                      # Eq. 4.22
    else:
        expected = (cfg.dynamic.ripple_wavenumber_rad_per_m * (1 - slip) * ww * 0.1
                    / (2 * math.pi))                                          # ERRATA 4
    blk = simulate(cfg, duration_s=12.0)
    late = blk.t_s >= 2.0
    resolution = 1.0 / 10.0
    for ch in ("drawbar_pull_N", "normal_force_N", "torque_Nm"):
        assert _peak_frequency_Hz(getattr(blk, ch)[late], 1000.0) == pytest.approx(
            expected, abs=0.5 * resolution), ch


# --------------------------------------------------------------------------------------
# the thesis' data filter (Eq. 2.4, ERRATA 3) and the sensor model
# --------------------------------------------------------------------------------------
def test_butterworth_coefficients_and_dc_gain():
    b, a = butterworth(SMOOTH)
    assert np.sum(b) / np.sum(a) == pytest.approx(1.0, abs=1e-12)            # DC gain 1
    # ERRATA 3: b = 2.41e-4 [1, 2, 1], a = [1, -1.9556, 0.9565]
    np.testing.assert_allclose(b / b[0], [1, 2, 1], rtol=1e-9)
    assert b[0] == pytest.approx(2.41e-4, rel=2e-3)
    np.testing.assert_allclose(a, [1.0, -1.9556, 0.9565], atol=1e-4)
    # cut-off: -3 dB at 5 Hz
    w, h = signal.freqz(b, a, worN=[5.0], fs=1000.0)
    assert abs(h[0]) == pytest.approx(1 / math.sqrt(2), rel=1e-3)


def test_thesis_filter_check_two_hertz_sine():
    """Section 2.3: a unit 2 Hz sine (with noise) keeps an RMS of about 0.70 after filtering."""
    b, a = butterworth(SMOOTH)
    t = np.arange(0, 20.0, 1e-3)
    clean = np.sin(4 * np.pi * t)
    rng = np.random.default_rng(3)
    noisy = clean + rng.normal(0.0, 0.27, t.size)          # RMS ~0.756 as in the thesis
    assert np.sqrt(np.mean(noisy ** 2)) == pytest.approx(0.756, abs=0.01)
    for x in (clean, noisy):
        y = signal.lfilter(b, a, x)[2000:]                   # after the start-up transient
        assert np.sqrt(np.mean(y ** 2)) == pytest.approx(0.70, abs=0.01)


def test_sensor_model_is_the_filter_applied_to_the_noisefree_samples():
    raw = simulate(SMOOTH, duration_s=3.0)
    sensor = replace(SMOOTH.sensor, enabled=True, sinkage_noise_m=0.0, drawbar_pull_noise_N=0.0,
                     normal_force_noise_N=0.0, torque_noise_Nm=0.0)
    filt = simulate(replace(SMOOTH, sensor=sensor), duration_s=3.0)
    b, a = butterworth(SMOOTH)
    for ch in CHANNELS:
        x = getattr(raw, ch)
        y = signal.lfilter(b, a, x, zi=signal.lfilter_zi(b, a) * x[0])[0]
        np.testing.assert_allclose(getattr(filt, ch), y, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(filt.sinkage_m is raw.sinkage_m, False)


# --------------------------------------------------------------------------------------
# determinism and streaming
# --------------------------------------------------------------------------------------
NOISY = replace(GROUSER, sensor=replace(GROUSER.sensor, enabled=True))


def test_deterministic_given_a_seed():
    a, b = simulate(NOISY, 2.0, seed=7), simulate(NOISY, 2.0, seed=7)
    c = simulate(NOISY, 2.0, seed=8)
    for ch in CHANNELS:
        np.testing.assert_array_equal(getattr(a, ch), getattr(b, ch))
        assert not np.array_equal(getattr(a, ch), getattr(c, ch))


@pytest.mark.parametrize("cfg", [GROUSER, NOISY], ids=["raw", "sensor+noise"])
def test_streaming_in_blocks_equals_one_run(cfg):
    one = VirtualTestbed(cfg, seed=4).advance(3000)
    tb = VirtualTestbed(cfg, seed=4)
    parts = testbed.SampleBlock.concatenate([tb.advance(n) for n in (1000, 1, 499, 1500)])
    for name in ("t_s", "wheel_angle_rad", "phase_arg_rad", *CHANNELS):
        np.testing.assert_allclose(getattr(parts, name), getattr(one, name), rtol=1e-12,
                                   atol=1e-12 * np.max(np.abs(getattr(one, name))), err_msg=name)


# --------------------------------------------------------------------------------------
# explicit clipping (ERRATA 9)
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("cfg", [SMOOTH, GROUSER], ids=["smooth", "grouser"])
def test_clipping_option_gives_the_clipped_model_forces(cfg):
    clipped = _dyn(cfg, clip_negative_stress=True)
    blk = simulate(clipped, duration_s=3.0)
    sl = slice(0, None, 5)
    z = blk.sinkage_m[sl]
    dp = blk.amplitude_Pa[sl] * np.sin(blk.phase_arg_rad[sl])
    ref = model.wheel_forces(z, cfg.run.slip, cfg.wheel, cfg.soil, cfg.contact, dp,
                             clip_negative_stress=True)
    lin = model.wheel_forces(z, cfg.run.slip, cfg.wheel, cfg.soil, cfg.contact, dp)
    for got, r, l in zip((blk.normal_force_N[sl], blk.drawbar_pull_N[sl], blk.torque_Nm[sl]),
                         ref, lin):
        err = np.max(np.abs(got - r))
        assert err < 3e-3 * np.std(r)
        assert np.max(np.abs(l - r)) > 5 * err          # clipping does change the forces


def test_clipping_is_off_in_the_default_run():
    """Without the option the output stays linear in the dynamic term (the thesis)."""
    blk = simulate(GROUSER, duration_s=2.0)
    sl = slice(0, None, 5)
    z = blk.sinkage_m[sl]
    dp = blk.amplitude_Pa[sl] * np.sin(blk.phase_arg_rad[sl])
    lin = model.wheel_forces(z, GROUSER.run.slip, GROUSER.wheel, GROUSER.soil, GROUSER.contact, dp)
    assert np.max(np.abs(blk.drawbar_pull_N[sl] - lin[1])) < 2e-3 * np.std(lin[1])


# --------------------------------------------------------------------------------------
# the thesis' RMS tables (4.3, 4.4, 4.5, 5.2, 5.3): >= 90 % of the cells within +-25 %,
# median |difference| <= 10 %
# --------------------------------------------------------------------------------------
def test_thesis_rms_model_columns_reproduced():
    from scripts.reproduce_tables import TOLERANCE, fraction_within, reproduce

    rows = reproduce(workers=2)
    assert len(rows) == 57
    assert {r["table"] for r in rows} == {"4.3", "4.4", "4.5", "5.2", "5.3"}
    frac = fraction_within(rows)
    # the grouser tables on their own (66 N tuning load and the released 48 N table)
    for t in ("5.2", "5.3"):
        assert fraction_within([r for r in rows if r["table"] == t]) >= 0.90, t
    worst = sorted(rows, key=lambda r: -abs(r["rel_diff"]))[:5]
    assert frac >= 0.90, [(r["table"], r["slip"], r["channel"], round(r["rel_diff"], 3))
                          for r in worst]
    assert TOLERANCE == 0.25
    # the claim is a median |difference| of 5.8 % over 57 cells (docs/reproduction.md); held at < 2x.  With
    # k'a and k'g scaled by 0.85 the fraction still passes (41 of 45) but the median is 15.6 %
    median = float(np.median([abs(r["rel_diff"]) for r in rows]))
    assert median <= 0.10, f"median |model/thesis - 1| {median:.1%} (claimed 5.8 %)"
    # each run is a steady state at its operating point
    for r in rows:
        assert r["mean"]["normal_force_N"] == pytest.approx(r["normal_load_N"], rel=5e-3)
