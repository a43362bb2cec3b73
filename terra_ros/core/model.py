"""Wheel-soil stresses and forces of the dynamic terramechanic model (Irani 2011).

Pure NumPy, vectorised over any batch of sinkages.  Angles are measured from the downward
vertical through the wheel centre, positive towards the direction of travel: the soil is
met at the entry angle theta_f > 0 and left at the exit angle theta_r <= 0.

The equations follow the thesis with the corrections of ``shared/ERRATA.md``:

* Eq. 3.12/4.14  Reece pressure-sinkage          p = (c k'c + gamma b k'phi) (z/b)^n
* Eq. 3.13/4.2   Wong-Reece normal stress (rear region with the equivalent angle theta*)
* Eq. 3.14-3.16  entry, exit and peak-stress angles
* Eq. 3.18/3.19  Janosi-Hanamoto shear stress and shear displacement
* Eq. 4.9-4.11   vertical force, drawbar pull and torque
* Eq. 4.16/4.17  dynamic term A sin(omega t + Phi) added to the normal stress
* Eq. 4.19/4.21  contact length and smooth-wheel amplitude A = k'a lc dgamma
* Eq. 4.22       smooth-wheel frequency (thesis fit and speed-based form, ERRATA 4)
* Eq. 5.2-5.8    grouser frequency n_g omega_w (ERRATA 1) and amplitude k'g sigma_p + k'a lc dgamma

Because the dynamic term enters sigma additively and tau linearly in sigma, every force is
``F(z, dp) = F0(z) + dp * G(z)`` when stresses are not clipped (ERRATA 9): the functions
here return both parts so callers can tabulate them once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import ContactParams, DynamicParams, SoilParams, TestbedConfig, WheelParams

#: Gauss-Legendre nodes per sub-interval ([theta_r, theta_m] and [theta_m, theta_f]).
DEFAULT_NODES = 24
_GL_CACHE: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def gauss_legendre_01(n: int) -> tuple[np.ndarray, np.ndarray]:
    if n not in _GL_CACHE:
        x, w = np.polynomial.legendre.leggauss(n)
        _GL_CACHE[n] = (0.5 * (x + 1.0), 0.5 * w)  # mapped to [0, 1]
    return _GL_CACHE[n]


class ModelError(ValueError):
    """The requested state lies outside the model's domain (e.g. eta*z beyond the wheel)."""


# ---------------------------------------------------------------------------------------
# geometry (Eqs. 3.14-3.17, 4.19)
# ---------------------------------------------------------------------------------------
def entry_angle(z, radius_m):
    """theta_f = acos(1 - z/r)  (Eq. 3.14 / 4.3)."""
    return np.arccos(np.clip(1.0 - np.asarray(z, float) / radius_m, -1.0, 1.0))


def exit_angle(z, radius_m, eta):
    """theta_r = -acos(1 - eta z / r)  (Eq. 3.15 / 4.4); negative behind the wheel."""
    return -np.arccos(np.clip(1.0 - eta * np.asarray(z, float) / radius_m, -1.0, 1.0))


def peak_stress_angle(theta_f, slip, b0, b1):
    """theta_m = (b0 + b1 i) theta_f  (Eq. 3.16 / 4.5)."""
    return (b0 + b1 * slip) * np.asarray(theta_f, float)


def contact_angles(z, slip, wheel: WheelParams, contact: ContactParams):
    """(theta_f, theta_r, theta_m) at sinkage z: Eqs. 3.14, 3.15 and 3.16 together."""
    tf = entry_angle(z, wheel.radius_m)
    tr = exit_angle(z, wheel.radius_m, contact.eta)
    return tf, tr, peak_stress_angle(tf, slip, contact.b0, contact.b1)


def slip_ratio(wheel_speed_rad_s, carriage_speed_m_s, radius_m):
    """i = (omega_w r - V) / (omega_w r)  (Eq. 3.17 / 4.8)."""
    wr = np.asarray(wheel_speed_rad_s, float) * radius_m
    return (wr - np.asarray(carriage_speed_m_s, float)) / wr


def contact_length(theta_f, theta_r, radius_m):
    """l_c = (theta_f - theta_r) r  (Eq. 4.19)."""
    return (np.asarray(theta_f, float) - np.asarray(theta_r, float)) * radius_m


def check_sinkage(z, wheel: WheelParams, contact: ContactParams) -> None:
    z = np.asarray(z, float)
    zmax = wheel.radius_m / max(contact.eta, 1.0)
    if not np.all(np.isfinite(z)):
        raise ModelError("sinkage is not finite")
    if np.any(z < 0) or np.any(z >= zmax):
        bad = float(z[(z < 0) | (z >= zmax)].flat[0])
        raise ModelError(f"sinkage {bad:.4g} m outside the model's domain [0, {zmax:.4g}) m "
                         f"(eta*z must stay within the wheel radius {wheel.radius_m} m)")


# ---------------------------------------------------------------------------------------
# stresses (Eqs. 3.12, 3.13/4.2, 3.18, 3.19)
# ---------------------------------------------------------------------------------------
def reece_pressure(z, soil: SoilParams, width_m):
    """p(z) = (c k'c + gamma b k'phi) (z/b)^n  (Eq. 3.12 / 4.14), static part."""
    keq = soil.c_Pa * soil.kc_prime + soil.gamma_N_per_m3 * width_m * soil.kphi_prime
    return keq * np.power(np.maximum(np.asarray(z, float), 0.0) / width_m, soil.n)


def equivalent_angle(theta, theta_f, theta_r, theta_m):
    """Wong-Reece equivalent front angle (ERRATA 2).

    theta* = theta for theta >= theta_m, else theta_f - (theta - theta_r)/(theta_m - theta_r)
    (theta_f - theta_m), which maps the rear region [theta_r, theta_m] onto [theta_f, theta_m].
    """
    theta = np.asarray(theta, float)
    denom = np.where(np.abs(theta_m - theta_r) > 0, theta_m - theta_r, 1.0)
    rear = theta_f - (theta - theta_r) / denom * (theta_f - theta_m)
    return np.where(theta >= theta_m, theta, rear)


def normal_stress_static(theta, theta_f, theta_r, theta_m, soil: SoilParams, wheel: WheelParams):
    """sigma(theta) = r^n (c k'c + gamma b k'phi) ((cos theta* - cos theta_f)/b)^n  (Eq. 4.2)."""
    b, r = wheel.width_m, wheel.radius_m
    keq = soil.c_Pa * soil.kc_prime + soil.gamma_N_per_m3 * b * soil.kphi_prime
    th_eq = equivalent_angle(theta, theta_f, theta_r, theta_m)
    base = np.maximum(np.cos(th_eq) - np.cos(theta_f), 0.0)
    inside = (np.asarray(theta) >= theta_r) & (np.asarray(theta) <= theta_f)
    return np.where(inside, keq * (r / b) ** soil.n * np.power(base, soil.n), 0.0)


def shear_displacement(theta, theta_f, slip, radius_m):
    """j(theta) = r [theta_f - theta - (1 - i)(sin theta_f - sin theta)]  (Eq. 3.19 / 4.7)."""
    return radius_m * (theta_f - theta - (1.0 - slip) * (np.sin(theta_f) - np.sin(theta)))


def shear_mobilisation(theta, theta_f, slip, radius_m, K_m):
    """1 - exp(-j/K): the Janosi-Hanamoto factor of Eq. 3.18."""
    return 1.0 - np.exp(-shear_displacement(theta, theta_f, slip, radius_m) / K_m)


def shear_stress(sigma, theta, theta_f, slip, soil: SoilParams, radius_m):
    """tau = (c + sigma tan phi)(1 - exp(-j/K))  (Eq. 3.18 / 4.6)."""
    return (soil.c_Pa + np.asarray(sigma) * math.tan(soil.phi_rad)) * shear_mobilisation(
        theta, theta_f, slip, radius_m, soil.K_m)


# ---------------------------------------------------------------------------------------
# forces (Eqs. 4.9-4.11) with the dynamic term split off
# ---------------------------------------------------------------------------------------
@dataclass
class ForceParts:
    """Forces at sinkage z: F = F0 + dp * G for a uniform dynamic pressure dp [Pa]."""

    z: np.ndarray
    theta_f: np.ndarray
    theta_r: np.ndarray
    theta_m: np.ndarray
    normal_force_N: np.ndarray      # F0z
    drawbar_pull_N: np.ndarray      # F0x
    torque_Nm: np.ndarray           # T0
    gain_normal_m2: np.ndarray      # Gz  [N/Pa]
    gain_drawbar_m2: np.ndarray     # Gx  [N/Pa]
    gain_torque_m3: np.ndarray      # GT  [N m/Pa]

    def with_pressure(self, dp):
        """(Fz, DP, T) with the dynamic pressure dp added (linear, ERRATA 9)."""
        return (self.normal_force_N + dp * self.gain_normal_m2,
                self.drawbar_pull_N + dp * self.gain_drawbar_m2,
                self.torque_Nm + dp * self.gain_torque_m3)


def quadrature_nodes(theta_f, theta_r, theta_m, n_nodes):
    """Quadrature nodes/weights on [theta_r, theta_m] U [theta_m, theta_f], shape (..., 2N)."""
    x, w = gauss_legendre_01(n_nodes)
    tf, tr, tm = (np.asarray(a, float)[..., None] for a in (theta_f, theta_r, theta_m))
    th = np.concatenate([tr + (tm - tr) * x, tm + (tf - tm) * x], axis=-1)
    wt = np.concatenate([(tm - tr) * w, (tf - tm) * w * np.ones_like(tm)], axis=-1)
    return th, wt


def force_parts(z, slip, wheel: WheelParams, soil: SoilParams, contact: ContactParams,
                n_nodes: int = DEFAULT_NODES) -> ForceParts:
    """Static forces and unit-pressure gains at sinkage(s) z (Eqs. 4.9-4.11), vectorised."""
    z = np.atleast_1d(np.asarray(z, float))
    check_sinkage(z, wheel, contact)
    keq = soil.c_Pa * soil.kc_prime + soil.gamma_N_per_m3 * wheel.width_m * soil.kphi_prime
    return ForceParts(*contact_force_integrals(
        z, slip, wheel, soil.n, keq, soil.c_Pa, math.tan(soil.phi_rad), soil.K_m, contact.eta,
        contact.b0, contact.b1, n_nodes))


def contact_force_integrals(z, slip, wheel: WheelParams, n_exp, keq, c_Pa, tanphi, K_m, eta,
                            b0, b1, n_nodes: int = DEFAULT_NODES):
    """The one kernel of Eqs. 4.9-4.11: (z, theta_f, theta_r, theta_m, F0z, F0x, T0, Gz, Gx, GT).

    ``z`` is a 1-D array of sinkages; ``keq`` = c k'c + gamma b k'phi (Eq. 4.2), ``tanphi``,
    ``K_m`` and ``eta`` are scalars or arrays of z's length (one soil / rear ratio per row:
    the estimator evaluates all its sigma points in one call).  No domain check here
    (:func:`force_parts` checks; the estimator clips its states).
    """
    r, b = wheel.radius_m, wheel.width_m
    tf = entry_angle(z, r)
    tr = exit_angle(z, r, eta)
    tm = peak_stress_angle(tf, slip, b0, b1)                  # Eqs. 3.14-3.16
    th, wt = quadrature_nodes(tf, tr, tm, n_nodes)
    tfb = tf[:, None]
    s, c = np.sin(th), np.cos(th)
    col = (lambda v: v) if np.ndim(keq) == 0 else (lambda v: np.asarray(v, float)[:, None])
    # Eq. 4.2 on the nodes.  Front nodes theta_m + x (theta_f - theta_m) give
    # cos(theta) - cos(theta_f) directly; a rear node theta_r + x (theta_m - theta_r) has the
    # equivalent angle theta* = theta_f - x (theta_f - theta_m) (ERRATA 2), the front node of
    # 1 - x: Gauss-Legendre nodes are symmetric, so the rear stresses are the front ones
    # reversed (the same values normal_stress_static gives, at half the cost).
    base = np.maximum(c[:, n_nodes:] - np.cos(tfb), 0.0)
    front = col(keq) * (r / b) ** n_exp * (base if n_exp == 1.0 else np.power(base, n_exp))
    sigma = np.concatenate([front[:, ::-1], front], axis=-1)
    # Janosi-Hanamoto factor with j of Eq. 4.7 (sin theta reused)
    j = r * (tfb - th - (1.0 - slip) * (np.sin(tfb) - s))
    mob = 1.0 - np.exp(-j / (K_m if np.ndim(K_m) == 0 else col(K_m)))
    tanphi = tanphi if np.ndim(tanphi) == 0 else col(tanphi)
    tau = (c_Pa + sigma * tanphi) * mob
    wtau = wt * tau
    fz = r * b * (np.einsum("ij,ij->i", wtau, s) + np.einsum("ij,ij->i", wt * sigma, c))
    fx = r * b * (np.einsum("ij,ij->i", wtau, c) - np.einsum("ij,ij->i", wt * sigma, s))
    tq = r * r * b * np.sum(wtau, axis=-1)
    wdtau = wt * (tanphi * mob)  # d tau / d sigma
    gz = r * b * (np.einsum("ij,ij->i", wdtau, s) + np.einsum("ij,ij->i", wt, c))
    gx = r * b * (np.einsum("ij,ij->i", wdtau, c) - np.einsum("ij,ij->i", wt, s))
    gt = r * r * b * np.sum(wdtau, axis=-1)
    return z, tf, tr, tm, fz, fx, tq, gz, gx, gt


def wheel_forces(z, slip, wheel: WheelParams, soil: SoilParams, contact: ContactParams,
                 dynamic_pressure_Pa=0.0, clip_negative_stress: bool = False,
                 n_nodes: int = DEFAULT_NODES):
    """(Fz, DP, T) at sinkage z with a uniform dynamic pressure added (Eqs. 4.9-4.11, 4.17).

    With ``clip_negative_stress`` the total normal stress is clipped at zero (an explicit
    option, ERRATA 9); otherwise the thesis' linear behaviour is kept.
    """
    z = np.atleast_1d(np.asarray(z, float))
    dp = np.broadcast_to(np.asarray(dynamic_pressure_Pa, float), z.shape)
    if not clip_negative_stress:
        return force_parts(z, slip, wheel, soil, contact, n_nodes).with_pressure(dp)
    check_sinkage(z, wheel, contact)
    r, b = wheel.radius_m, wheel.width_m
    tf, tr, tm = contact_angles(z, slip, wheel, contact)
    th, wt = quadrature_nodes(tf, tr, tm, n_nodes)
    sigma = np.maximum(normal_stress_static(th, tf[:, None], tr[:, None], tm[:, None], soil, wheel)
                       + dp[:, None], 0.0)
    tau = shear_stress(sigma, th, tf[:, None], slip, soil, r)
    s, c = np.sin(th), np.cos(th)
    return (r * b * np.sum(wt * (tau * s + sigma * c), axis=-1),
            r * b * np.sum(wt * (tau * c - sigma * s), axis=-1),
            r * r * b * np.sum(wt * tau, axis=-1))


# ---------------------------------------------------------------------------------------
# the dynamic term (Eqs. 4.18-4.22, 5.2-5.8)
# ---------------------------------------------------------------------------------------
def density_amplitude(lc_m, dyn: DynamicParams, soil: SoilParams):
    """A_gamma = k'a l_c dgamma with dgamma = ratio * gamma  (Eq. 4.21 / 5.8) [Pa]."""
    return dyn.ka_prime * np.asarray(lc_m, float) * dyn.dgamma_ratio * soil.gamma_N_per_m3


def smooth_wheel_frequency(slip, dyn: DynamicParams, wheel_speed_rad_s=0.91, radius_m=0.1):
    """omega of the smooth-wheel ripple [rad/s].

    ``thesis``: omega = -36.9 i + 36.5 (Eq. 4.22, fitted at omega_w = 0.91 rad/s, r = 0.1 m).
    ``speed`` : omega = kappa V with V = (1 - i) omega_w r: ripples at a fixed spacing
    2 pi / kappa in the terrain (ERRATA 4).
    """
    slip = np.asarray(slip, float)
    if dyn.frequency_law == "thesis":
        return -36.9 * slip + 36.5
    return dyn.ripple_wavenumber_rad_per_m * (1.0 - slip) * wheel_speed_rad_s * radius_m


def grouser_frequency(wheel_speed_rad_s, grouser_count):
    """omega = n_g omega_w, the grouser passing frequency (Eq. 5.2 corrected, ERRATA 1)."""
    return grouser_count * np.asarray(wheel_speed_rad_s, float)


def flow_value(phi_rad):
    """N_phi = tan^2(45 deg + phi/2)  (Eq. 5.5)."""
    return np.tan(np.pi / 4 + np.asarray(phi_rad) / 2) ** 2


def surcharge_length(grouser_height_m, phi_rad):
    """l_qp = h_b / tan^2(45 deg - phi/2) = h_b N_phi  (Eq. 5.6, as printed)."""
    return grouser_height_m / np.tan(np.pi / 4 - np.asarray(phi_rad) / 2) ** 2


def rankine_wedge_length(grouser_height_m, phi_rad):
    """h_b tan(45 deg + phi/2): the surface width of a Rankine passive wedge behind a blade of
    height h_b (Wong, Theory of Ground Vehicles).  Not the thesis' Eq. 5.6; kept so that
    ``scripts/reproduce_tables.py --readings`` can measure the alternative reading."""
    return grouser_height_m * np.tan(np.pi / 4 + np.asarray(phi_rad) / 2)


def passive_stress(depth_m, surcharge_Pa, soil: SoilParams):
    """sigma_p = gamma z N_phi + q N_phi + 2 c sqrt(N_phi)  (Eq. 5.4) [Pa]."""
    nphi = flow_value(soil.phi_rad)
    return (soil.gamma_N_per_m3 * np.asarray(depth_m) * nphi + np.asarray(surcharge_Pa) * nphi
            + 2.0 * soil.c_Pa * np.sqrt(nphi))


def grouser_angles(wheel_angle_rad, grouser_count):
    """Angular positions of all grousers, shape (..., n_g), wrapped to (-pi, pi].

    Grouser k sits at theta = 2 pi k / n_g - wheel_angle: a driven wheel's rim moves from the
    entry angle theta_f (front) towards the exit angle theta_r (rear).
    """
    a = np.asarray(wheel_angle_rad, float)[..., None]
    k = np.arange(grouser_count)
    th = 2 * np.pi * k / grouser_count - a
    return np.angle(np.exp(1j * th))


@dataclass(frozen=True)
class GrouserReading:
    """How the grouser term's loosely specified pieces are read (docs/grouser.md).

    ``surcharge_side``
        ``ahead`` (default): q is the mean static normal stress over the arc *ahead* of the
        grouser, [theta_k, theta_k + l_qp/r] towards theta_f.  Thesis Sec. 5.4: "the
        surcharge which is the normal stress acting just ahead of the grousers"; Sec. 5.1.2.1:
        the passive stresses act "on the front face of the grouser".  ``behind``: the arc
        [theta_k - l_qp/r, theta_k] (the soil a driven grouser pushes backwards).
    ``surcharge_length``
        ``printed`` (default): Eq. 5.6 as printed, h_b N_phi; ``rankine``: h_b tan(45 + phi/2).
    ``cut_at_next_grouser``
        True (default): the arc ends at the neighbouring grouser on that side.  Sec. 5.1.2.1:
        the surcharge "would come from the normal stress of the smooth wheel sections in
        between the grousers".  Matters when l_qp/r exceeds the spacing 2 pi / n_g
        (16 x 23 mm, 32 x 10 mm wheels).
    ``depth``
        ``height`` (default): Eq. 5.4's z is the grouser height h_b below the rim, the surface
        on which q acts (the maximum passive stress is at the tip).  ``tip``: h_b plus the
        rim's local depth below the undisturbed surface (overburden counted from the surface).
    """

    surcharge_side: str = "ahead"
    surcharge_length: str = "printed"
    cut_at_next_grouser: bool = True
    depth: str = "height"


#: the reading the model uses; ``scripts/reproduce_tables.py --readings`` swaps it per process
GROUSER_READING = GrouserReading()


def grouser_passive_stress(z, theta_k, slip, wheel: WheelParams, soil: SoilParams,
                           contact: ContactParams, n_arc: int = 8,
                           reading: GrouserReading | None = None):
    """Maximum passive stress sigma_p [Pa] of one grouser at rim angle theta_k (Eq. 5.4).

    Surcharge q (Eqs. 5.4-5.6 and the text of Sec. 5.1.2.1/5.4): the mean static normal stress
    (Eq. 4.2) over the arc of length l_qp just ahead of the grouser, [theta_k, theta_k + l_qp/r],
    cut at the next grouser ahead and clipped to the contact [theta_r, theta_f].  The stress
    acts at the grouser tip, h_b below the rim (see :class:`GrouserReading` for the measured
    alternatives).  Outside the contact the clipped arc shrinks to the contact edge, where the
    static stress is zero, so the value is continuous in (z, theta_k), which the testbed's
    tables rely on; callers pick the grousers in contact.  Broadcasts.
    """
    rd = GROUSER_READING if reading is None else reading
    z, thk = np.broadcast_arrays(np.asarray(z, float), np.asarray(theta_k, float))
    h, r = wheel.grouser_height_m, wheel.radius_m
    tf, tr, tm = contact_angles(z, slip, wheel, contact)
    length = (surcharge_length(h, soil.phi_rad) if rd.surcharge_length == "printed"
              else rankine_wedge_length(h, soil.phi_rad))
    arc = float(length) / r
    if rd.cut_at_next_grouser and wheel.grouser_count > 0:
        arc = min(arc, 2 * np.pi / wheel.grouser_count)
    if rd.surcharge_side == "ahead":
        lo = np.clip(thk, tr, tf)
        hi = np.maximum(np.minimum(thk + arc, tf), lo)
    else:
        hi = np.clip(thk, tr, tf)
        lo = np.minimum(np.maximum(thk - arc, tr), hi)
    x, w = gauss_legendre_01(n_arc)
    nodes = lo[..., None] + (hi - lo)[..., None] * x                 # (..., n_arc)
    sig = normal_stress_static(nodes, tf[..., None], tr[..., None], tm[..., None], soil, wheel)
    q = np.sum(sig * w, axis=-1)                                      # mean over the arc
    depth = h
    if rd.depth == "tip":
        depth = h + np.maximum(z - r * (1.0 - np.cos(thk)), 0.0)
    return passive_stress(depth, q, soil)


def mean_passive_stress(z, wheel_angle_rad, slip, wheel: WheelParams, soil: SoilParams,
                        contact: ContactParams, n_arc: int = 8):
    """sigma_p bar: mean over the grousers in contact of their maximum passive stress [Pa].

    Grousers in contact: theta_r <= theta_k <= theta_f (positions from
    :func:`grouser_angles`); each contributes :func:`grouser_passive_stress` (Eqs. 5.4-5.6).
    Zero when no grouser is in contact.  Broadcasts z with wheel_angle.
    """
    z, ang = np.broadcast_arrays(np.asarray(z, float), np.asarray(wheel_angle_rad, float))
    n_g, h, r = wheel.grouser_count, wheel.grouser_height_m, wheel.radius_m
    if n_g == 0 or h <= 0:
        return np.zeros(z.shape)
    thk = grouser_angles(ang, n_g)                                   # (..., n_g)
    zk = np.broadcast_to(z[..., None], thk.shape)
    inside = (thk >= exit_angle(zk, r, contact.eta)) & (thk <= entry_angle(zk, r))
    # only the grousers in contact (a few of n_g) are evaluated
    sp = np.zeros(thk.shape)
    sp[inside] = grouser_passive_stress(zk[inside], thk[inside], slip, wheel, soil, contact, n_arc)
    count = inside.sum(axis=-1)
    return np.where(count > 0, sp.sum(axis=-1) / np.maximum(count, 1), 0.0)


def dynamic_amplitude(z, wheel_angle_rad, cfg: TestbedConfig, slip=None):
    """A [Pa] of the dynamic term for the configured wheel (Eq. 4.21 or 5.3/5.7/5.8)."""
    slip = cfg.run.slip if slip is None else slip
    w, s, c, d = cfg.wheel, cfg.soil, cfg.contact, cfg.dynamic
    if not d.enabled:
        return np.zeros(np.broadcast(np.asarray(z), np.asarray(wheel_angle_rad)).shape)
    lc = contact_length(entry_angle(z, w.radius_m), exit_angle(z, w.radius_m, c.eta), w.radius_m)
    a = density_amplitude(lc, d, s)
    if w.has_grousers and d.kg_prime > 0:
        a = a + d.kg_prime * mean_passive_stress(z, wheel_angle_rad, slip, w, s, c)
    return np.broadcast_to(a, np.broadcast(np.asarray(z), np.asarray(wheel_angle_rad)).shape)


def oscillation_frequency(cfg: TestbedConfig, slip=None, wheel_speed_rad_s=None):
    """omega [rad/s] of the dynamic term for the configured wheel."""
    slip = cfg.run.slip if slip is None else slip
    ww = cfg.run.wheel_speed_rad_s if wheel_speed_rad_s is None else wheel_speed_rad_s
    if cfg.wheel.has_grousers:
        return float(grouser_frequency(ww, cfg.wheel.grouser_count))
    return float(smooth_wheel_frequency(slip, cfg.dynamic, ww, cfg.wheel.radius_m))
