"""A simulated four-wheel rover on deformable soil (no ROS).

A rigid body on flat, homogeneous soil (optionally on a grade) with four speed-controlled
wheels of the thesis' wheel model (:func:`terra_ros.core.model.force_parts` and the dynamic
term of Eqs. 4.16-4.22 / 5.2-5.8).  Per step of ``cfg.sim_step_s``:

* slip of wheel k: i_k = (omega_k r - V) / (omega_k r)                       (Eq. 3.17)
* forces: (Fz, DP, T)_k = F0(z_k, i_k) + dp_k G(z_k, i_k), dp_k = A_k sin(psi_k)  (Eq. 4.17)
  with A = k'a l_c dgamma (Eq. 4.21; plus k'g sigma_p for grousers, Eq. 5.7) and
  psi' = omega(i) (Eq. 4.22, or n_g omega_w for grousers, Eq. 5.2/ERRATA 1)
* body: M V' = sum DP - M g sin(grade)
* loads: static split + pitch moment of the pulls, N_f = (W (L-a) - h sum DP) / L, ...
* corners: m_c z'' = N_k - Fz_k - c z' (m_c = M/4): sinkage and its oscillation
* the motor torque of wheel k is what the soil demands: T_k (speed control holds omega_k).

The static forces and unit-pressure gains are tabulated once per soil over (slip, sinkage)
and read by bilinear interpolation (exact model values at the nodes).  What a rover measures
(joint states, odometry, IMU, optional sinkage) is sampled from the state at the sensors'
rates with white noise by :func:`sensor_streams`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import model
from .config import SoilParams
from .rover_config import GRAVITY_M_S2, RoverConfig, static_loads_N
from .testbed import SimulationError

#: slip grid of the force tables
SLIP_MIN, SLIP_MAX, SLIP_STEP = -0.2, 0.96, 0.01
#: sinkage grid points of the force tables
Z_POINTS = 500


class RoverSimulationError(SimulationError):
    """The simulated rover left the model's domain (a wheel sank out of the tables)."""


class ForceTable:
    """F0 and G of Eqs. 4.9-4.11 on a (slip, sinkage) grid for one soil."""

    def __init__(self, cfg: RoverConfig, soil: SoilParams):
        w, c = cfg.wheel, cfg.contact
        self.soil = soil
        self.slips = np.arange(SLIP_MIN, SLIP_MAX + 1e-9, SLIP_STEP)
        self.z_top = 0.8 * w.radius_m / max(c.eta, 1.0)
        self.z = np.linspace(0.0, self.z_top, Z_POINTS)
        self.dz = self.z[1] - self.z[0]
        tab = np.empty((7, len(self.slips), Z_POINTS))
        for i, s in enumerate(self.slips):
            fp = model.force_parts(self.z, float(s), w, soil, c)
            tab[:6, i, :] = (fp.normal_force_N, fp.drawbar_pull_N, fp.torque_Nm,
                             fp.gain_normal_m2, fp.gain_drawbar_m2, fp.gain_torque_m3)
        # row 6: the density part of the ripple amplitude, A = k'a l_c dgamma (Eq. 4.21)
        tab[6] = _density_amplitude_Pa(cfg, soil, self.z)[None, :] if cfg.dynamic.enabled else 0.0
        self.tab = tab
        self._flat = tab.reshape(7, -1)

    def lookup(self, slip, z):
        """(7, n) array: F0z, F0x, T0, Gz, Gx, GT, A_density at each (slip_k, z_k), bilinear."""
        u = (np.clip(slip, SLIP_MIN, SLIP_MAX - 1e-9) - SLIP_MIN) / SLIP_STEP
        i = np.minimum(u.astype(int), len(self.slips) - 2)
        fu = u - i
        v = np.asarray(z) / self.dz
        if not (v.min() >= 0 and v.max() < Z_POINTS - 1):          # also catches NaN
            bad = float(np.asarray(z).flat[int(np.argmax(np.abs(v - Z_POINTS / 2)))])
            raise RoverSimulationError(f"a wheel's sinkage {bad:.4g} m left the force table "
                                       f"[0, {self.z_top:.4g}) m (it dug in)")
        j = v.astype(int)
        fv = v - j
        f, k = self._flat, i * Z_POINTS + j
        w00, w01, w10, w11 = (1 - fu) * (1 - fv), (1 - fu) * fv, fu * (1 - fv), fu * fv
        return (w00 * f[:, k] + w01 * f[:, k + 1] + w10 * f[:, k + Z_POINTS]
                + w11 * f[:, k + Z_POINTS + 1])

    def steady_wheel(self, slip: float, load_N: float):
        """Quasi-static wheel at (slip, load): z with F0z(z) = load, and (z, DP, T)."""
        s = np.array([slip])
        lo, hi = 0.0, self.z_top - 2 * self.dz
        if self.lookup(s, np.array([hi]))[0, 0] < load_N:
            raise RoverSimulationError(f"the soil cannot carry {load_N:.3g} N at slip {slip:.3g}")
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            if self.lookup(s, np.array([mid]))[0, 0] < load_N:
                lo = mid
            else:
                hi = mid
        z = 0.5 * (lo + hi)
        f = self.lookup(s, np.array([z]))[:, 0]
        return z, float(f[1]), float(f[2])


def _density_amplitude_Pa(cfg: RoverConfig, soil: SoilParams, z):
    """A_gamma = k'a l_c dgamma of the dynamic term (Eqs. 4.19, 4.21)."""
    w, c = cfg.wheel, cfg.contact
    lc = model.contact_length(model.entry_angle(z, w.radius_m),
                              model.exit_angle(z, w.radius_m, c.eta), w.radius_m)
    return model.density_amplitude(lc, cfg.dynamic, soil)


def _grouser_amplitude_Pa(cfg: RoverConfig, soil: SoilParams, z, wheel_angle, slip_mean):
    """The grouser part k'g sigma_p bar of the amplitude (Eqs. 5.4-5.7), zero for smooth wheels."""
    w, d = cfg.wheel, cfg.dynamic
    if not (d.enabled and w.has_grousers and d.kg_prime > 0):
        return 0.0
    return d.kg_prime * model.mean_passive_stress(z, wheel_angle, slip_mean, w, soil, cfg.contact)


def _ripple_frequency(cfg: RoverConfig, slip, wheel_speed):
    """omega of the dynamic term per wheel [rad/s] (Eq. 4.22 or n_g omega_w, Eq. 5.2)."""
    if cfg.wheel.has_grousers:
        return model.grouser_frequency(wheel_speed, cfg.wheel.grouser_count)
    return model.smooth_wheel_frequency(slip, cfg.dynamic, wheel_speed, cfg.wheel.radius_m)


@dataclass
class RoverBlock:
    """Consecutive simulation steps; per-wheel arrays are (n, 4) in the order fl, fr, rl, rr."""

    t_s: np.ndarray
    distance_m: np.ndarray
    body_speed_m_s: np.ndarray
    specific_force_x_m_s2: np.ndarray    # what an ideal IMU measures along x: sum DP / M
    specific_force_z_m_s2: np.ndarray    # g cos(grade)
    wheel_angle_rad: np.ndarray
    wheel_speed_rad_s: np.ndarray
    slip: np.ndarray
    sinkage_m: np.ndarray
    normal_force_N: np.ndarray
    drawbar_pull_N: np.ndarray
    torque_Nm: np.ndarray
    load_N: np.ndarray
    soil_index: np.ndarray               # 0: cfg.soil, 1: soil_change.soil

    def __len__(self) -> int:
        return len(self.t_s)


class RoverSim:
    """The four-wheel rover, stepped with semi-implicit Euler at ``cfg.sim_step_s``."""

    def __init__(self, cfg: RoverConfig, seed: int = 0):
        self.cfg = cfg
        self.rng = np.random.default_rng(seed)
        self.tables = [ForceTable(cfg, cfg.soil)]
        if cfg.soil_change.enabled:
            self.tables.append(ForceTable(cfg, cfg.soil_change.soil))
        r = cfg.wheel.radius_m
        self.omega = np.array([1.0, 1.0, cfg.drive.rear_speed_ratio, cfg.drive.rear_speed_ratio]) \
            * cfg.drive.wheel_speed_rad_s
        self.t = 0.0
        self.x = 0.0
        self.V = float((1.0 - cfg.drive.initial_slip) * self.omega[0] * r)
        self.angle = np.zeros(4)
        self.phase = self.rng.uniform(0, 2 * math.pi, 4)        # Phi of each wheel's ripple
        slip = 1.0 - self.V / (self.omega * r)
        g = GRAVITY_M_S2
        th = math.radians(cfg.drive.grade_deg)
        loads = np.array(static_loads_N(cfg.body, cfg.body.mass_kg * g * math.cos(th)))
        if cfg.corner.initial_sinkage_m > 0:
            self.z = np.full(4, cfg.corner.initial_sinkage_m)
        else:
            self.z = np.array([self.tables[0].steady_wheel(float(s), float(w))[0]
                               for s, w in zip(slip, loads)])
        self.vz = np.zeros(4)
        self.sum_dp = 0.0
        self.soil_index = 0

    # -- control ----------------------------------------------------------------------------
    def set_wheel_speeds(self, omega_rad_s) -> None:
        """Commanded wheel speeds (fl, fr, rl, rr) [rad/s], each > 0."""
        om = np.asarray(omega_rad_s, float)
        if om.shape != (4,) or not np.all(np.isfinite(om)) or np.any(om <= 0):
            raise ValueError(f"wheel speeds must be four finite values > 0 rad/s (got {omega_rad_s!r})")
        self.omega = om.copy()

    @property
    def table(self) -> ForceTable:
        return self.tables[self.soil_index]

    @property
    def soil(self) -> SoilParams:
        return self.table.soil

    # -- stepping ---------------------------------------------------------------------------
    def advance(self, n_steps: int) -> RoverBlock:
        cfg = self.cfg
        dt, r, M, g = cfg.sim_step_s, cfg.wheel.radius_m, cfg.body.mass_kg, GRAVITY_M_S2
        mc, cdamp = cfg.corner_mass_kg, cfg.corner.damping_Ns_per_m
        th = math.radians(cfg.drive.grade_deg)
        wn = M * g * math.cos(th)
        gsin = g * math.sin(th)
        grousers = cfg.dynamic.enabled and cfg.wheel.has_grousers and cfg.dynamic.kg_prime > 0
        out = {k: np.empty((n_steps, 4)) for k in ("angle", "om", "slip", "z", "fz", "dp", "tq", "load")}
        t_s, dist, vel, fx, soil_i = (np.empty(n_steps) for _ in range(5))
        for k in range(n_steps):
            if (cfg.soil_change.enabled and self.soil_index == 0
                    and self.x >= cfg.soil_change.at_distance_m):
                self.soil_index = 1
            slip = 1.0 - self.V / (self.omega * r)
            parts = self.table.lookup(slip, self.z)
            amp = parts[6]
            if grousers:
                amp = amp + _grouser_amplitude_Pa(cfg, self.soil, self.z, self.angle, float(slip.mean()))
            dp_press = amp * np.sin(self.phase)
            fz = parts[0] + dp_press * parts[3]
            dpull = parts[1] + dp_press * parts[4]
            tq = parts[2] + dp_press * parts[5]
            loads = np.array(static_loads_N(cfg.body, wn, self.sum_dp))
            out["angle"][k], out["om"][k], out["slip"][k], out["z"][k] = self.angle, self.omega, slip, self.z
            out["fz"][k], out["dp"][k], out["tq"][k], out["load"][k] = fz, dpull, tq, loads
            self.sum_dp = float(dpull.sum())
            t_s[k], dist[k], vel[k], fx[k], soil_i[k] = self.t, self.x, self.V, self.sum_dp / M, self.soil_index
            # integrate (semi-implicit Euler)
            self.vz = self.vz + dt * (loads - fz - cdamp * self.vz) / mc
            self.z = self.z + dt * self.vz
            self.V = self.V + dt * (self.sum_dp / M - gsin)
            self.x += dt * self.V
            self.phase = self.phase + dt * _ripple_frequency(cfg, slip, self.omega)
            self.angle = self.angle + dt * self.omega
            self.t += dt
        return RoverBlock(t_s, dist, vel, fx, np.full(n_steps, g * math.cos(th)), out["angle"],
                          out["om"], out["slip"], out["z"], out["fz"], out["dp"], out["tq"],
                          out["load"], soil_i)

    def run(self, duration_s: float) -> RoverBlock:
        return self.advance(int(round(duration_s / self.cfg.sim_step_s)))

    # -- truth --------------------------------------------------------------------------------
    def steady_wheel(self, slip: float, load_N: float, soil_index: int | None = None):
        """The simulator's quasi-static wheel at (slip, load): (z, DP, T)."""
        tab = self.tables[self.soil_index if soil_index is None else soil_index]
        return tab.steady_wheel(slip, load_N)


def grade_for_slip(cfg: RoverConfig, slip: float, table: ForceTable | None = None) -> float:
    """The grade [deg] on which the rover climbs steadily with its front wheels at ``slip``.

    Steady climbing: sum DP = M g sin(grade) with the loads of :func:`static_loads_N`; the rear
    slip follows from the rear speed ratio rho: 1 - i_r = (1 - i_f) / rho.  Fixed-point
    iteration on the grade.
    """
    tab = ForceTable(cfg, cfg.soil) if table is None else table
    M, g = cfg.body.mass_kg, GRAVITY_M_S2
    rho = cfg.drive.rear_speed_ratio
    slips = (slip, slip, 1 - (1 - slip) / rho, 1 - (1 - slip) / rho)
    th = 0.0
    for _ in range(40):
        sum_dp = M * g * math.sin(th)
        loads = static_loads_N(cfg.body, M * g * math.cos(th), sum_dp)
        total = sum(tab.steady_wheel(s, w)[1] for s, w in zip(slips, loads))
        ratio = total / (M * g)
        if not -0.9 < ratio < 0.9:
            raise RoverSimulationError(f"no steady grade for slip {slip:g} (sum DP / M g = {ratio:.3g})")
        th_new = math.asin(ratio)
        if abs(th_new - th) < 1e-7:
            th = th_new
            break
        th = th_new
    return math.degrees(th)


# ---------------------------------------------------------------------------------------
# sensors
# ---------------------------------------------------------------------------------------
@dataclass
class SensorStreams:
    """Noisy samples a rover has, each stream with its own stamps [s]."""

    joint_t_s: np.ndarray
    joint_position_rad: np.ndarray       # (n, 4)
    joint_velocity_rad_s: np.ndarray     # (n, 4)
    joint_effort_Nm: np.ndarray          # (n, 4) motor torque
    odom_t_s: np.ndarray
    odom_speed_m_s: np.ndarray
    imu_t_s: np.ndarray
    imu_accel_x_m_s2: np.ndarray
    imu_accel_z_m_s2: np.ndarray
    sinkage_t_s: np.ndarray
    sinkage_m: np.ndarray                # (n, 4)


def _due(t_s: np.ndarray, rate_Hz: float, dt: float, state: dict | None, key: str) -> np.ndarray:
    """Indices of the steps at which a sensor of ``rate_Hz`` samples (tick k at k / rate).

    ``state`` keeps the last tick of each sensor between blocks (a node samples block by
    block); None samples the block on its own.
    """
    tick = np.floor((t_s + 0.5 * dt) * rate_Hz + 1e-9)
    prev = (state or {}).get(key, -1.0)
    new = np.r_[tick[:1] > prev, np.diff(tick) > 0] if len(tick) else np.zeros(0, bool)
    if state is not None and len(tick):
        state[key] = float(tick[-1])
    return np.nonzero(new)[0]


def sensor_streams(cfg: RoverConfig, block: RoverBlock, rng: np.random.Generator,
                   state: dict | None = None) -> SensorStreams:
    """Sample the block at the sensors' rates and add white noise (RoverSensorParams)."""
    s, dt = cfg.sensors, cfg.sim_step_s
    j = _due(block.t_s, s.joint_rate_Hz, dt, state, "joint")
    o = _due(block.t_s, s.odom_rate_Hz, dt, state, "odom")
    m = _due(block.t_s, s.imu_rate_Hz, dt, state, "imu")
    z = _due(block.t_s, s.sinkage_rate_Hz, dt, state, "sinkage")
    n4 = lambda idx, sd: rng.normal(0.0, sd, (len(idx), 4)) if sd > 0 else np.zeros((len(idx), 4))  # noqa: E731
    n1 = lambda idx, sd: rng.normal(0.0, sd, len(idx)) if sd > 0 else np.zeros(len(idx))  # noqa: E731
    return SensorStreams(
        joint_t_s=block.t_s[j], joint_position_rad=block.wheel_angle_rad[j],
        joint_velocity_rad_s=block.wheel_speed_rad_s[j] + n4(j, s.wheel_speed_noise_rad_s),
        joint_effort_Nm=block.torque_Nm[j] + n4(j, s.torque_noise_Nm),
        odom_t_s=block.t_s[o], odom_speed_m_s=block.body_speed_m_s[o] + n1(o, s.odom_speed_noise_m_s),
        imu_t_s=block.t_s[m],
        imu_accel_x_m_s2=block.specific_force_x_m_s2[m] + n1(m, s.imu_accel_noise_m_s2),
        imu_accel_z_m_s2=block.specific_force_z_m_s2[m] + n1(m, s.imu_accel_noise_m_s2),
        sinkage_t_s=block.t_s[z], sinkage_m=block.sinkage_m[z] + n4(z, s.sinkage_noise_m))
