"""A second implementation of the smooth wheel's forces, written for the tests alone.

It shares no code with ``terra_ros/core/model.py``: every stress is a scalar function of one
angle, written from the thesis' equations (with ERRATA 2 and 9), and every force is an
adaptive ``scipy.integrate.quad`` over the contact, split at the peak-stress angle.  It reads
only the parameter dataclasses (plain numbers).  Used to check ``model.force_parts`` and to
make data that do not come from the estimator's own measurement model.

Angles from the downward vertical, positive towards travel: entry theta_f > 0, exit theta_r <= 0.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import quad
from scipy.optimize import brentq

QUAD = {"epsabs": 0.0, "epsrel": 1e-12, "limit": 200}


@dataclass(frozen=True)
class Contact:
    theta_f: float
    theta_r: float
    theta_m: float


def angles(z, slip, radius, eta, b0, b1) -> Contact:
    """Eq. 3.14 theta_f = acos(1 - z/r); Eq. 3.15 theta_r = -acos(1 - eta z/r);
    Eq. 3.16 theta_m = (b0 + b1 i) theta_f."""
    tf = math.acos(1.0 - z / radius)
    tr = -math.acos(1.0 - eta * z / radius)
    return Contact(tf, tr, (b0 + b1 * slip) * tf)


def sigma(theta, ct: Contact, soil, wheel) -> float:
    """Normal stress (Eq. 4.2, Wong-Reece with the equivalent front angle of ERRATA 2)."""
    if theta >= ct.theta_m:
        th = theta
    else:   # map [theta_r, theta_m) onto (theta_f, theta_m]
        th = ct.theta_f - (theta - ct.theta_r) / (ct.theta_m - ct.theta_r) * (ct.theta_f - ct.theta_m)
    depth = wheel.radius_m * (math.cos(th) - math.cos(ct.theta_f))     # local sinkage
    if depth <= 0.0:
        return 0.0
    k = soil.c_Pa * soil.kc_prime + soil.gamma_N_per_m3 * wheel.width_m * soil.kphi_prime
    return k * (depth / wheel.width_m) ** soil.n


def mobilised(theta, ct: Contact, slip, soil, wheel) -> float:
    """1 - exp(-j/K) with j = r[(theta_f - theta) - (1 - i)(sin theta_f - sin theta)] (Eq. 3.19)."""
    r = wheel.radius_m
    j = r * ((ct.theta_f - theta) - (1.0 - slip) * (math.sin(ct.theta_f) - math.sin(theta)))
    return 1.0 - math.exp(-j / soil.K_m)


def _integral(f, ct: Contact) -> float:
    a, _ = quad(f, ct.theta_r, ct.theta_m, **QUAD)
    b, _ = quad(f, ct.theta_m, ct.theta_f, **QUAD)
    return a + b


def forces(z, slip, wheel, soil, contact, dp=0.0) -> dict:
    """Fz, DP, T (Eqs. 4.9-4.11) with a uniform pressure ``dp`` added to sigma (Eq. 4.17,
    unclipped: ERRATA 9), and the gains dF/d(dp)."""
    ct = angles(z, slip, wheel.radius_m, contact.eta, contact.b0, contact.b1)
    r, b, tp = wheel.radius_m, wheel.width_m, math.tan(math.radians(soil.phi_deg))

    def s_tot(th):
        return sigma(th, ct, soil, wheel) + dp

    def tau(th):                                    # Eq. 3.18, Mohr-Coulomb x Janosi-Hanamoto
        return (soil.c_Pa + s_tot(th) * tp) * mobilised(th, ct, slip, soil, wheel)

    def dtau(th):
        return tp * mobilised(th, ct, slip, soil, wheel)

    return {
        "normal_force_N": r * b * _integral(lambda th: tau(th) * math.sin(th) + s_tot(th) * math.cos(th), ct),
        "drawbar_pull_N": r * b * _integral(lambda th: tau(th) * math.cos(th) - s_tot(th) * math.sin(th), ct),
        "torque_Nm": r * r * b * _integral(tau, ct),
        "gain_normal_m2": r * b * _integral(lambda th: dtau(th) * math.sin(th) + math.cos(th), ct),
        "gain_drawbar_m2": r * b * _integral(lambda th: dtau(th) * math.cos(th) - math.sin(th), ct),
        "gain_torque_m3": r * r * b * _integral(dtau, ct),
        "contact": ct,
    }


def equilibrium_sinkage(load_N, slip, wheel, soil, contact) -> float:
    """The sinkage at which Fz equals the load (static part), by bracketing."""
    zmax = 0.9 * wheel.radius_m / max(contact.eta, 1.0)
    return brentq(lambda z: forces(z, slip, wheel, soil, contact)["normal_force_N"] - load_N,
                  1e-6, zmax, xtol=1e-12)


def smooth_ripple(z, slip, cfg) -> tuple[float, float]:
    """(A [Pa], omega [rad/s]) of the smooth wheel's dynamic term: A = k'a l_c dgamma with
    l_c = (theta_f - theta_r) r (Eqs. 4.19, 4.21); omega = -36.9 i + 36.5 (Eq. 4.22) or, with
    the speed law of ERRATA 4, kappa (1 - i) omega_w r."""
    w, d = cfg.wheel, cfg.dynamic
    tf = math.acos(1.0 - z / w.radius_m)
    tr = -math.acos(1.0 - cfg.contact.eta * z / w.radius_m)
    A = d.ka_prime * (tf - tr) * w.radius_m * d.dgamma_ratio * cfg.soil.gamma_N_per_m3
    if d.frequency_law == "thesis":
        om = -36.9 * slip + 36.5
    else:
        om = d.ripple_wavenumber_rad_per_m * (1.0 - slip) * cfg.run.wheel_speed_rad_s * w.radius_m
    return A, om


def synthetic_run(cfg, slips, seconds_per_slip, rate_Hz=250.0, seed=0, noise=True) -> dict:
    """Testbed-like arrays made with this module only: at each slip the wheel sits at its
    static equilibrium sinkage; the dynamic pressure A sin(omega t) adds to every force
    linearly; white sensor noise (cfg.sensor levels), no filter.  Keys as Sample fields."""
    rng = np.random.default_rng(seed)
    w, s, c, sn = cfg.wheel, cfg.soil, cfg.contact, cfg.sensor
    ww = cfg.run.wheel_speed_rad_s
    n = int(round(seconds_per_slip * rate_Hz))
    cols = {k: [] for k in ("t_s", "sinkage_m", "drawbar_pull_N", "normal_force_N", "torque_Nm",
                            "wheel_angle_rad", "wheel_speed_rad_s", "carriage_speed_m_s")}
    t0, phase = 0.0, 0.0
    for slip in slips:
        z = equilibrium_sinkage(cfg.rig.normal_load_N, slip, w, s, c)
        f = forces(z, slip, w, s, c)
        A, om = smooth_ripple(z, slip, cfg) if cfg.dynamic.enabled else (0.0, 0.0)
        t = t0 + np.arange(n) / rate_Hz
        dp = A * np.sin(om * (t - t0) + phase)          # phase continuous across slips
        phase += om * n / rate_Hz
        cols["t_s"].append(t)
        cols["sinkage_m"].append(np.full(n, z))
        cols["drawbar_pull_N"].append(f["drawbar_pull_N"] + dp * f["gain_drawbar_m2"])
        cols["normal_force_N"].append(f["normal_force_N"] + dp * f["gain_normal_m2"])
        cols["torque_Nm"].append(f["torque_Nm"] + dp * f["gain_torque_m3"])
        cols["wheel_angle_rad"].append(ww * t)
        cols["wheel_speed_rad_s"].append(np.full(n, ww))
        cols["carriage_speed_m_s"].append(np.full(n, (1.0 - slip) * ww * w.radius_m))
        t0 = t[-1] + 1.0 / rate_Hz
    out = {k: np.concatenate(v) for k, v in cols.items()}
    if noise:
        for k, sd in (("sinkage_m", sn.sinkage_noise_m), ("drawbar_pull_N", sn.drawbar_pull_noise_N),
                      ("normal_force_N", sn.normal_force_noise_N), ("torque_Nm", sn.torque_noise_Nm)):
            out[k] = out[k] + rng.normal(0.0, sd, out[k].shape)
    return out


def agreement_table() -> list[tuple[str, float]]:
    """max |model.force_parts / this - 1| over a grid of sinkage and slip, per soil."""
    from pathlib import Path

    from terra_ros.core import model
    from terra_ros.core.config import load_config
    cfg = load_config(Path(__file__).resolve().parents[1] / "config" / "smooth_wheel.yaml")
    other = type(cfg.soil)(**{**cfg.soil.__dict__, "n": 1.3, "c_Pa": 200.0, "kc_prime": 5.0,
                               "phi_deg": 33.0, "K_m": 0.02, "kphi_prime": 60.0})
    parts = ("normal_force_N", "drawbar_pull_N", "torque_Nm",
             "gain_normal_m2", "gain_drawbar_m2", "gain_torque_m3")
    out = []
    for label, soil in (("n = 1 (preset)", cfg.soil), ("n = 1.3, c = 200 Pa", other)):
        worst = 0.0
        for z in (0.004, 0.012, 0.02):
            for slip in (0.1, 0.5, 0.9):
                ref = forces(z, slip, cfg.wheel, soil, cfg.contact)
                got = model.force_parts(z, slip, cfg.wheel, soil, cfg.contact)
                worst = max(worst, max(abs(getattr(got, k)[0] / ref[k] - 1) for k in parts))
        out.append((label, worst))
    return out


if __name__ == "__main__":      # .venv/bin/python test/independent_wheel.py
    for label, worst in agreement_table():
        print(f"{label}: max |model.force_parts / quad - 1| = {worst:.1e} (z 4-20 mm, slip 0.1-0.9)")
