"""Physics checks of terra_ros.core.model against the thesis equations.

The reference here is written independently from the thesis text: Eq. 4.2 with the
Wong-Reece rear-region form of ERRATA 2, Eqs. 4.3-4.7 and the force integrals 4.9-4.11,
integrated by adaptive quadrature (scipy.integrate.quad) one angle at a time.  Nothing in
this file calls the model to produce its own expected values.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import integrate

from terra_ros.core import model
from terra_ros.core.config import load_config

SMOOTH = load_config("config/smooth_wheel.yaml")
GROUSER = load_config("config/grouser_16x10.yaml")


# --------------------------------------------------------------------------------------
# independent reference (thesis Eqs. 4.2-4.11, ERRATA 2 and 9)
# --------------------------------------------------------------------------------------
def _angles(z, slip, wheel, contact):
    r = wheel.radius_m
    tf = math.acos(1.0 - z / r)                        # Eq. 4.3
    tr = -math.acos(1.0 - contact.eta * z / r)         # Eq. 4.4
    tm = (contact.b0 + contact.b1 * slip) * tf         # Eq. 4.5
    return tf, tr, tm


def ref_sigma(theta, z, slip, wheel, soil, contact, dp=0.0, clip=False):
    """Normal stress of Eq. 4.17 (Eq. 4.2 + dp); rear region via the equivalent angle."""
    tf, tr, tm = _angles(z, slip, wheel, contact)
    if not tr <= theta <= tf:
        return 0.0
    k_eq = soil.c_Pa * soil.kc_prime + soil.gamma_N_per_m3 * wheel.width_m * soil.kphi_prime
    if theta >= tm:
        th_star = theta
    else:  # ERRATA 2: theta* = theta_f - (theta - theta_r)/(theta_m - theta_r) (theta_f - theta_m)
        th_star = tf - (theta - tr) / (tm - tr) * (tf - tm)
    base = max(math.cos(th_star) - math.cos(tf), 0.0)
    sigma = wheel.radius_m ** soil.n * k_eq * (base / wheel.width_m) ** soil.n + dp
    return max(sigma, 0.0) if clip else sigma


def ref_tau(theta, sigma, z, slip, wheel, soil, contact):
    """Janosi-Hanamoto shear stress, Eqs. 4.6/4.7."""
    tf, _, _ = _angles(z, slip, wheel, contact)
    r = wheel.radius_m
    j = r * ((tf - theta) - (1.0 - slip) * (math.sin(tf) - math.sin(theta)))
    return (soil.c_Pa + sigma * math.tan(math.radians(soil.phi_deg))) * (1.0 - math.exp(-j / soil.K_m))


def ref_forces(z, slip, wheel, soil, contact, dp=0.0, clip=False):
    """(Fz, DP, T) by Eqs. 4.9, 4.10, 4.11 with adaptive quadrature."""
    tf, tr, tm = _angles(z, slip, wheel, contact)
    r, b = wheel.radius_m, wheel.width_m

    def st(t):
        s = ref_sigma(t, z, slip, wheel, soil, contact, dp, clip)
        return s, ref_tau(t, s, z, slip, wheel, soil, contact)

    def quad(f):
        return integrate.quad(f, tr, tf, points=[tm, 0.0], epsabs=0.0, epsrel=1e-11, limit=400)[0]

    fz = r * b * quad(lambda t: st(t)[1] * math.sin(t) + st(t)[0] * math.cos(t))
    fx = r * b * quad(lambda t: st(t)[1] * math.cos(t) - st(t)[0] * math.sin(t))
    tq = r * r * b * quad(lambda t: st(t)[1])
    return np.array([fz, fx, tq])


# states: (soil overrides, z [m], slip, eta)
STATES = [
    ({}, 3.0e-4, 0.25, 0.85),
    ({}, 2.0e-3, 0.50, 0.50),
    ({}, 5.0e-3, 0.90, 1.15),
    ({"n": 0.7}, 1.0e-3, 0.25, 0.60),
    ({"n": 1.3, "c_Pa": 300.0, "kc_prime": 20.0}, 4.0e-3, 0.75, 0.85),
    ({"phi_deg": 35.0, "K_m": 0.01}, 1.5e-3, 0.05, 1.0),
]


def _setup(soil_over, eta):
    return SMOOTH.wheel, replace(SMOOTH.soil, **soil_over), replace(SMOOTH.contact, eta=eta)


@pytest.mark.parametrize("soil_over,z,slip,eta", STATES)
def test_static_forces_match_quadrature(soil_over, z, slip, eta):
    wheel, soil, contact = _setup(soil_over, eta)
    ref = ref_forces(z, slip, wheel, soil, contact)
    fp = model.force_parts(z, slip, wheel, soil, contact)
    got = np.array([fp.normal_force_N[0], fp.drawbar_pull_N[0], fp.torque_Nm[0]])
    # n = 1 integrands are smooth on each sub-interval (Gauss-Legendre is exact to rounding);
    # n != 1 has an integrable (cos - cos)^n endpoint singularity: a looser bound.
    rtol = 1e-9 if soil.n == 1.0 else 1e-4
    np.testing.assert_allclose(got, ref, rtol=rtol, atol=1e-12)


@pytest.mark.parametrize("soil_over,z,slip,eta", STATES)
@pytest.mark.parametrize("dp", [-800.0, 1500.0])
def test_dynamic_pressure_forces_match_quadrature(soil_over, z, slip, eta, dp):
    """Eq. 4.17: a uniform A sin() added to sigma; without clipping F = F0 + dp G exactly."""
    wheel, soil, contact = _setup(soil_over, eta)
    ref = ref_forces(z, slip, wheel, soil, contact, dp=dp)
    rtol = 1e-9 if soil.n == 1.0 else 1e-4
    got = np.array([v[0] for v in model.wheel_forces(z, slip, wheel, soil, contact, dp)])
    np.testing.assert_allclose(got, ref, rtol=rtol, atol=1e-9)
    fp = model.force_parts(z, slip, wheel, soil, contact)
    np.testing.assert_allclose([v[0] for v in fp.with_pressure(dp)], got, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("soil_over,z,slip,eta", STATES[:3] + STATES[4:])
def test_clipped_stress_option_matches_quadrature(soil_over, z, slip, eta):
    """ERRATA 9: clipping at sigma >= 0 is an explicit option and integrates max(sigma, 0)."""
    wheel, soil, contact = _setup(soil_over, eta)
    sigma_peak = ref_sigma(_angles(z, slip, wheel, contact)[2], z, slip, wheel, soil, contact)
    dp = -0.4 * sigma_peak            # negative enough to clip a large part of the contact
    ref = ref_forces(z, slip, wheel, soil, contact, dp=dp, clip=True)
    got = np.array([v[0] for v in model.wheel_forces(z, slip, wheel, soil, contact, dp,
                                                     clip_negative_stress=True)])
    scale = np.max(np.abs(ref_forces(z, slip, wheel, soil, contact)))
    # the clipped integrand has kinks where sigma crosses zero: quadrature to ~0.5 %
    np.testing.assert_allclose(got, ref, rtol=1e-2, atol=2e-3 * scale)
    linear = np.array([v[0] for v in model.wheel_forces(z, slip, wheel, soil, contact, dp)])
    assert np.max(np.abs(linear - ref)) > 10 * np.max(np.abs(got - ref))


def test_clipping_is_off_by_default():
    import inspect
    assert inspect.signature(model.wheel_forces).parameters["clip_negative_stress"].default is False
    assert SMOOTH.dynamic.clip_negative_stress is False
    assert GROUSER.dynamic.clip_negative_stress is False


def test_clipping_changes_nothing_for_positive_pressure():
    w, s, c = SMOOTH.wheel, SMOOTH.soil, SMOOTH.contact
    a = model.wheel_forces(2e-3, 0.5, w, s, c, 900.0, clip_negative_stress=True)
    b = model.wheel_forces(2e-3, 0.5, w, s, c, 900.0)
    np.testing.assert_allclose(np.ravel(a), np.ravel(b), rtol=1e-12)


def test_stress_shape_follows_wong_reece():
    """sigma is 0 at both contact edges, peaks at theta_m, and the rear mirrors the front."""
    w, s, c = SMOOTH.wheel, SMOOTH.soil, replace(SMOOTH.contact, eta=0.85)
    z, slip = 2e-3, 0.5
    tf, tr, tm = _angles(z, slip, w, c)
    th = np.linspace(tr, tf, 2001)
    got = model.normal_stress_static(th, tf, tr, tm, s, w)
    ref = np.array([ref_sigma(t, z, slip, w, s, c) for t in th])
    np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-9)
    assert got[0] == pytest.approx(0.0, abs=1e-9) and got[-1] == pytest.approx(0.0, abs=1e-9)
    assert th[np.argmax(got)] == pytest.approx(tm, abs=2 * (th[1] - th[0]))
    # the equivalent angle maps theta_r -> theta_f and theta_m -> theta_m
    assert model.equivalent_angle(tr, tf, tr, tm) == pytest.approx(tf)
    assert model.equivalent_angle(tm, tf, tr, tm) == pytest.approx(tm)


def test_geometry_and_slip_definitions():
    r = 0.1
    z = 0.004
    assert model.entry_angle(z, r) == pytest.approx(math.acos(0.96))
    assert model.exit_angle(z, r, 0.5) == pytest.approx(-math.acos(0.98))
    # Eq. 4.19: l_c = (theta_f - theta_r) r
    lc = model.contact_length(model.entry_angle(z, r), model.exit_angle(z, r, 0.5), r)
    assert lc == pytest.approx((math.acos(0.96) + math.acos(0.98)) * r)
    # Eq. 4.8: V = (1 - i) omega r  <=>  i
    assert model.slip_ratio(0.91, (1 - 0.35) * 0.91 * r, r) == pytest.approx(0.35)
    # shear displacement is zero at the entry angle and grows towards the rear
    tf = model.entry_angle(z, r)
    assert model.shear_displacement(tf, tf, 0.3, r) == pytest.approx(0.0, abs=1e-15)
    assert model.shear_displacement(-0.1, tf, 0.3, r) > model.shear_displacement(0.0, tf, 0.3, r) > 0


def test_sinkage_outside_domain_is_a_model_error():
    w, s, c = SMOOTH.wheel, SMOOTH.soil, replace(SMOOTH.contact, eta=1.15)
    with pytest.raises(model.ModelError, match="eta"):
        model.force_parts(0.095, 0.25, w, s, c)     # eta z = 0.109 m > r
    with pytest.raises(model.ModelError):
        model.force_parts(-1e-4, 0.25, w, s, c)
    with pytest.raises(model.ModelError):
        model.force_parts(float("nan"), 0.25, w, s, c)


# --------------------------------------------------------------------------------------
# dynamic term: means over a period, frequency laws, amplitude (Eqs. 4.16-4.22, 5.2-5.8)
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("z,slip,eta", [(3e-4, 0.25, 0.85), (2e-3, 0.75, 0.5)])
def test_mean_forces_unchanged_by_dynamic_term_over_a_period(z, slip, eta):
    """At fixed sinkage, A sin(omega t + Phi) averages out of every force (linear, ERRATA 9)."""
    cfg = SMOOTH.with_overrides(slip=slip, eta=eta)
    w, s, c = cfg.wheel, cfg.soil, cfg.contact
    A = float(model.dynamic_amplitude(z, 0.0, cfg))
    omega = model.oscillation_frequency(cfg)
    assert A > 0 and omega > 0
    t = np.arange(400) / 400 * (2 * math.pi / omega)          # one period, uniform
    dp = A * np.sin(omega * t + 0.7)
    fz, fx, tq = model.wheel_forces(np.full(t.size, z), slip, w, s, c, dp)
    static = ref_forces(z, slip, w, s, c)
    np.testing.assert_allclose([fz.mean(), fx.mean(), tq.mean()], static, rtol=1e-9, atol=1e-12)
    # ... and the term does oscillate the forces
    assert np.ptp(fz) > 1e-3 * static[0]


def test_grouser_density_term_averages_out_over_a_grouser_period():
    """Eq. 5.8 alone (k'g = 0): A does not depend on the phase, so means are unchanged."""
    cfg = replace(GROUSER, dynamic=replace(GROUSER.dynamic, kg_prime=0.0))
    w, s, c = cfg.wheel, cfg.soil, cfg.contact
    z = 0.012
    ang = np.arange(256) / 256 * (2 * math.pi / w.grouser_count)
    A = model.dynamic_amplitude(z, ang, cfg)
    assert np.ptp(A) == 0.0 and A[0] > 0
    dp = A * np.sin(w.grouser_count * ang + cfg.dynamic.phase_rad)
    fz, fx, tq = model.wheel_forces(np.full(ang.size, z), cfg.run.slip, w, s, c, dp)
    np.testing.assert_allclose([fz.mean(), fx.mean(), tq.mean()],
                               ref_forces(z, cfg.run.slip, w, s, c), rtol=1e-9)


def test_smooth_amplitude_is_ka_lc_dgamma():
    """Eq. 4.21: A = k'a l_c dgamma, with dgamma = ratio * gamma."""
    cfg = SMOOTH.with_overrides(eta=0.6)
    z = 1.2e-3
    lc = (math.acos(1 - z / 0.1) + math.acos(1 - 0.6 * z / 0.1)) * 0.1
    expected = cfg.dynamic.ka_prime * lc * cfg.dynamic.dgamma_ratio * cfg.soil.gamma_N_per_m3
    assert float(model.dynamic_amplitude(z, 0.3, cfg)) == pytest.approx(expected, rel=1e-12)
    off = replace(cfg, dynamic=replace(cfg.dynamic, ka_prime=0.0))
    assert float(model.dynamic_amplitude(z, 0.3, off)) == 0.0


@pytest.mark.parametrize("slip", [0.0, 0.25, 0.5, 0.75, 0.95])
def test_smooth_frequency_laws(slip):
    thesis = SMOOTH.with_overrides(slip=slip)
    # Eq. 4.22 (rad/s), as fitted
    assert model.oscillation_frequency(thesis) == pytest.approx(-36.9 * slip + 36.5)
    # it does not depend on the wheel speed
    assert model.oscillation_frequency(thesis, wheel_speed_rad_s=1.82) == pytest.approx(
        -36.9 * slip + 36.5)
    # speed-based form (ERRATA 4): omega = kappa V with V = (1 - i) omega_w r
    speed = replace(thesis, dynamic=replace(thesis.dynamic, frequency_law="speed"))
    V = (1 - slip) * thesis.run.wheel_speed_rad_s * thesis.wheel.radius_m
    kappa = speed.dynamic.ripple_wavenumber_rad_per_m
    assert model.oscillation_frequency(speed) == pytest.approx(kappa * V)
    assert model.oscillation_frequency(speed, wheel_speed_rad_s=1.82) == pytest.approx(2 * kappa * V)
    # at the wheel speed of the fit the two forms agree (ERRATA 4: 36.7 (1 - i))
    assert abs(model.oscillation_frequency(speed) - model.oscillation_frequency(thesis)) < 0.5


def test_grouser_frequency_is_passing_frequency():
    """Eq. 5.2 with ERRATA 1: omega = n_g omega_w (16 x 0.91 rad/s -> 2.3 Hz)."""
    assert model.oscillation_frequency(GROUSER) == pytest.approx(16 * 0.91)
    assert model.oscillation_frequency(GROUSER) / (2 * math.pi) == pytest.approx(2.32, abs=0.01)
    g32 = replace(GROUSER, wheel=replace(GROUSER.wheel, grouser_count=32))
    assert model.oscillation_frequency(g32) == pytest.approx(2 * model.oscillation_frequency(GROUSER))
    # independent of slip (thesis Fig. 5.6 D)
    assert model.oscillation_frequency(GROUSER, slip=0.6) == model.oscillation_frequency(GROUSER)


# --------------------------------------------------------------------------------------
# passive stress pieces (Eqs. 5.4-5.7)
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("phi_deg", [20.0, 28.0, 35.0])
def test_flow_value_and_surcharge_length(phi_deg):
    phi = math.radians(phi_deg)
    # Rankine: tan^2(45 + phi/2) = (1 + sin phi)/(1 - sin phi) = 1/tan^2(45 - phi/2)
    nphi = (1 + math.sin(phi)) / (1 - math.sin(phi))
    assert model.flow_value(phi) == pytest.approx(nphi, rel=1e-12)
    assert model.surcharge_length(0.01, phi) == pytest.approx(0.01 * nphi, rel=1e-12)


def test_passive_pieces_hand_computed_for_the_test_sand():
    """phi = 28 deg: tan(59 deg) = 1.6643 -> N_phi = 2.770; l_qp = 10 mm * 2.770 = 27.7 mm."""
    phi = math.radians(28.0)
    assert model.flow_value(phi) == pytest.approx(2.770, abs=5e-4)
    assert model.surcharge_length(0.010, phi) == pytest.approx(0.0277, abs=5e-5)
    # sigma_p = gamma z N + q N + 2 c sqrt(N): 13734 * 0.01 * 2.770 + 500 * 2.770 + 2 * 100 * 1.6643
    soil = replace(SMOOTH.soil, c_Pa=100.0)
    assert float(model.passive_stress(0.01, 500.0, soil)) == pytest.approx(
        380.4 + 1385.0 + 332.9, rel=1e-3)


def _ref_mean_passive(z, wheel_angle, slip, wheel, soil, contact):
    """Eqs. 5.4-5.7 as read in docs/grouser.md: grouser k at theta_k = 2 pi k / n_g - wheel
    angle; surcharge = mean static sigma over the arc just ahead of the grouser,
    [theta_k, theta_k + min(l_qp/r, 2 pi/n_g)] clipped to the contact; passive stress at the
    tip, h_b below the rim."""
    tf, tr, tm = _angles(z, slip, wheel, contact)
    nphi = math.tan(math.pi / 4 + math.radians(soil.phi_deg) / 2) ** 2
    lqp = wheel.grouser_height_m / math.tan(math.pi / 4 - math.radians(soil.phi_deg) / 2) ** 2
    arc = min(lqp / wheel.radius_m, 2 * math.pi / wheel.grouser_count)
    vals = []
    for k in range(wheel.grouser_count):
        th = math.remainder(2 * math.pi * k / wheel.grouser_count - wheel_angle, 2 * math.pi)
        if not tr <= th <= tf:
            continue
        lo, hi = th, min(th + arc, tf)
        if hi - lo < 1e-12:
            q = 0.0        # the front-most grouser exactly at theta_f: sigma(theta_f) = 0
        else:
            q = integrate.quad(lambda t: ref_sigma(t, z, slip, wheel, soil, contact), lo, hi,
                               points=[tm] if lo < tm < hi else None, epsrel=1e-10)[0] / (hi - lo)
        vals.append(soil.gamma_N_per_m3 * wheel.grouser_height_m * nphi + q * nphi
                    + 2 * soil.c_Pa * math.sqrt(nphi))
    return sum(vals) / len(vals) if vals else 0.0


def test_surcharge_arc_is_cut_at_the_next_grouser():
    """16 x 23 mm: l_qp/r = 0.64 rad exceeds the spacing 0.39 rad, so the arc ends at the
    next grouser ahead: the value equals the one computed with that shorter arc."""
    w = replace(GROUSER.wheel, grouser_height_m=0.023)
    s, c = GROUSER.soil, GROUSER.contact
    z, thk = 0.012, -0.05
    got = float(model.grouser_passive_stress(z, thk, 0.25, w, s, c))
    uncut = float(model.grouser_passive_stress(
        z, thk, 0.25, w, s, c, reading=model.GrouserReading(cut_at_next_grouser=False)))
    tf, tr, tm = _angles(z, 0.25, w, c)
    hi = min(thk + 2 * math.pi / 16, tf)
    q = integrate.quad(lambda t: ref_sigma(t, z, 0.25, w, s, c), thk, hi,
                       points=[tm] if thk < tm < hi else None)[0] / (hi - thk)
    nphi = math.tan(math.pi / 4 + math.radians(s.phi_deg) / 2) ** 2
    assert got == pytest.approx(s.gamma_N_per_m3 * 0.023 * nphi + q * nphi, rel=5e-3)
    assert abs(uncut / got - 1) > 0.02


def test_grouser_readings_differ_where_the_text_is_ambiguous():
    """The alternatives of docs/grouser.md give different numbers (so the choice matters)."""
    w, s, c = GROUSER.wheel, GROUSER.soil, GROUSER.contact
    z, thk = 0.012, 0.1
    vals = {rd: float(model.grouser_passive_stress(z, thk, 0.25, w, s, c, reading=rd))
            for rd in (model.GrouserReading(), model.GrouserReading(surcharge_side="behind"),
                       model.GrouserReading(surcharge_length="rankine"),
                       model.GrouserReading(depth="tip"))}
    assert len({round(v, 6) for v in vals.values()}) == 4


@pytest.mark.parametrize("z,angle", [(0.004, 0.0), (0.004, 0.13), (0.009, 0.31), (0.0015, 0.05)])
def test_mean_passive_stress_matches_reference(z, angle):
    w, s, c = GROUSER.wheel, GROUSER.soil, GROUSER.contact
    ref = _ref_mean_passive(z, angle, 0.25, w, s, c)
    got = float(model.mean_passive_stress(z, angle, 0.25, w, s, c))
    assert ref > 0
    # 8-point Gauss-Legendre on an arc with a kink at theta_m: ~1e-3
    assert got == pytest.approx(ref, rel=5e-3)


def test_grouser_amplitude_adds_passive_and_density_parts():
    """Eq. 5.3: A = k'g sigma_p_bar + k'a l_c dgamma."""
    cfg = GROUSER
    z, ang = 0.005, 0.11
    w, s, c, d = cfg.wheel, cfg.soil, cfg.contact, cfg.dynamic
    lc = (math.acos(1 - z / 0.1) + math.acos(1 - c.eta * z / 0.1)) * 0.1
    expected = (d.kg_prime * _ref_mean_passive(z, ang, cfg.run.slip, w, s, c)
                + d.ka_prime * lc * d.dgamma_ratio * s.gamma_N_per_m3)
    assert float(model.dynamic_amplitude(z, ang, cfg)) == pytest.approx(expected, rel=5e-3)


def test_no_grouser_in_contact_gives_zero_passive_stress():
    w = replace(GROUSER.wheel, grouser_count=2)
    # grousers at theta = -angle and pi - angle; the contact at 1 mm spans only ~ +-0.14 rad
    got = model.mean_passive_stress(0.001, 0.5, 0.25, w, GROUSER.soil, GROUSER.contact)
    assert float(got) == 0.0
