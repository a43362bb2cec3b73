"""Rover-mode terrain estimation from what a rover has (no ROS).

Inputs: per wheel the joint's speed and effort (motor torque), the body's forward speed
(odometry), the IMU's specific force and, when present, each wheel's sinkage (a camera at a
few Hz).  One soil is shared by the four wheels; what differs per wheel (slip, load, sinkage)
is computed per wheel:

* slip i_k = (omega_k r - V) / (omega_k r) from window means of the joint speed and the
  odometry (Eq. 3.17);
* loads from the IMU: M a_z = sum N (= M g cos grade) split statically plus the pitch moment
  h sum DP / L (:func:`~terra_ros.core.rover_config.static_loads_N`);
* drawbar pull only through its sum: an accelerometer measures the specific force, so
  M a_x = sum DP whatever the grade (gravity is not in it);
* sinkage: the quasi-static sinkage of the model, F0z(z; soil, i_k) = N_k (Eq. 4.9), unless a
  sinkage topic is present, where it is a measurement of that same z.

A filterpy :class:`UnscentedKalmanFilter` over x = (ln k'phi, phi_deg, ln K) is updated every
``update_period_s`` with the window means z = (T_1..T_4, sum DP, [z_1..z_4]) and R from the
window's sample variance plus a model-error floor (the ripple of Eq. 4.17 and the sinkage
dynamics are not in h).  The forces of each sigma point come from
:func:`terra_ros.core.model.force_parts` on a geometric sinkage grid (Eqs. 4.9-4.11).

Outputs per update: the soil with sigma and observability (posterior sigma / prior sigma),
the best-determined combination k'phi^a tan(phi)^b K^c, and per wheel slip, sinkage,
predicted DP and the traction margin (DP the soil allows at the wheel's load, the maximum over
``margin_slips``, minus the DP it delivers now), each with sigma from the unscented transform.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from . import model
from .config import ContactParams, SoilParams, WheelParams
from .rover_config import WHEEL_NAMES, RoverConfig, static_loads_N

STATE_NAMES = ("kphi_prime", "phi_deg", "K_m")
#: state bounds: ln k'phi, phi [deg], ln K
_LO = np.array([math.log(5.0), 10.0, math.log(0.002)])
_HI = np.array([math.log(1000.0), 50.0, math.log(0.2)])


@dataclass(frozen=True)
class RoverEstimatorOptions:
    update_period_s: float = 0.5
    prior_sigma_rel_kphi: float = 0.45       # sigma of ln k'phi (about 45 %)
    prior_sigma_phi_deg: float = 5.0
    prior_sigma_rel_K: float = 0.6           # sigma of ln K
    process_rel_kphi_per_sqrt_s: float = 0.005
    process_phi_deg_per_sqrt_s: float = 0.05
    process_rel_K_per_sqrt_s: float = 0.005
    torque_error_rel: float = 0.04           # model-error floor of a wheel's mean torque
    torque_error_Nm: float = 0.004
    sum_dp_error_rel: float = 0.05           # of sum |DP|
    sum_dp_error_N: float = 0.12
    sinkage_error_rel: float = 0.05
    sinkage_error_m: float = 3.0e-4
    window_inflation: float = 4.0            # window variance / n is multiplied by this
    joint_timeout_s: float = 0.5
    sinkage_timeout_s: float = 1.0
    odom_timeout_s: float = 0.5
    imu_timeout_s: float = 0.5
    odom_jump_m_s: float = 0.05
    odom_jump_samples: int = 5               # more in a row than this: a real speed change
    #: soil change: the mean NIS per channel above the threshold in that many updates in a row
    #: (a sharp misfit, or a milder one that lasts: without the sinkage topic the filter
    #: absorbs part of a change and the misfit stays near 2-3; in steady state it is below 0.5)
    change_tests: tuple = ((4.0, 2), (1.5, 4))
    change_inflation: float = 0.5            # P += this x prior covariance on a soil change
    margin_slips: tuple = (0.5, 0.7, 0.9)
    grid_points: int = 28
    relinearize_iterations: int = 5          # posterior-linearized update: at most this many
    relinearize_tol: float = 0.5             # ... while one pass moves the mean > this x sigma


@dataclass
class WheelEstimate:
    name: str
    slip: float = math.nan
    slip_sigma: float = math.nan
    load_N: float = math.nan
    sinkage_m: float = math.nan
    sinkage_sigma_m: float = math.nan
    drawbar_pull_N: float = math.nan
    drawbar_pull_sigma_N: float = math.nan
    max_drawbar_pull_N: float = math.nan
    traction_margin_N: float = math.nan
    traction_margin_sigma_N: float = math.nan
    torque_measured_Nm: float = math.nan
    torque_predicted_Nm: float = math.nan
    sinkage_measured_m: float = math.nan
    level: str = "OK"
    message: str = "ok"


@dataclass
class RoverEstimate:
    t_s: float
    soil: dict                       # name -> (value, sigma, observability)
    combination: dict                # exponents and relative sigma of the best-determined one
    wheels: list
    level: str = "OK"
    message: str = "ok"
    nis: float = math.nan
    channels: tuple = ()
    updates: int = 0


# ---------------------------------------------------------------------------------------
# the wheel model at quasi-static sinkage
# ---------------------------------------------------------------------------------------
class QuasiStaticWheel:
    """Forces of one wheel at the sinkage where F0z(z) equals its load (Eq. 4.9-4.11)."""

    def __init__(self, wheel: WheelParams, contact: ContactParams, n_points: int = 28):
        self.wheel, self.contact = wheel, contact
        z_top = 0.7 * wheel.radius_m / max(contact.eta, 1.0)
        self.z = np.geomspace(2e-4, z_top, n_points)
        self.lnz = np.log(self.z)

    def at_loads(self, soil: SoilParams, slip: float, loads_N):
        """(z, DP, T) arrays for each load at one slip.

        z from log-log interpolation of F0z on the grid (a near power law, Eq. 3.12), then the
        forces evaluated at that z directly (linear interpolation of T between grid points
        would be off by ~2 %).
        """
        fp = model.force_parts(self.z, float(slip), self.wheel, soil, self.contact)
        fz = np.maximum.accumulate(np.maximum(fp.normal_force_N, 1e-9))
        u = np.interp(np.log(np.maximum(loads_N, 1e-6)), np.log(fz), self.lnz)
        z = np.exp(u)
        at = model.force_parts(z, float(slip), self.wheel, soil, self.contact)
        return z, at.drawbar_pull_N, at.torque_Nm


def soil_from_state(base: SoilParams, x) -> SoilParams:
    return replace(base, kphi_prime=float(math.exp(x[0])), phi_deg=float(x[1]), K_m=float(math.exp(x[2])))


def state_from_soil(soil: SoilParams) -> np.ndarray:
    return np.array([math.log(soil.kphi_prime), soil.phi_deg, math.log(soil.K_m)])


# ---------------------------------------------------------------------------------------
# input windows
# ---------------------------------------------------------------------------------------
class _Acc:
    """Running sums of one scalar channel over a window."""

    __slots__ = ("n", "s", "ss", "last_t")

    def __init__(self):
        self.n, self.s, self.ss, self.last_t = 0, 0.0, 0.0, -math.inf

    def add(self, t, v):
        self.n += 1
        self.s += v
        self.ss += v * v
        self.last_t = t

    def mean(self):
        return self.s / self.n if self.n else math.nan

    def var_of_mean(self):
        if self.n < 2:
            return math.nan
        m = self.s / self.n
        return max(self.ss / self.n - m * m, 0.0) / self.n

    def clear(self):
        self.n, self.s, self.ss = 0, 0.0, 0.0


@dataclass
class _WheelInputs:
    vel: _Acc = field(default_factory=_Acc)
    eff: _Acc = field(default_factory=_Acc)
    sink: _Acc = field(default_factory=_Acc)
    held_vel: tuple | None = None
    joint_t: float = -math.inf
    sink_t: float = -math.inf
    nan_effort: int = 0
    nan_velocity: int = 0
    out_of_order: int = 0


def posterior_linearized_update(ukf: UnscentedKalmanFilter, z, R, hx, iterations: int = 5,
                                tol: float = 0.05) -> int:
    """The UKF update, re-linearized about its own posterior while the mean still moves.

    filterpy's update linearizes h statistically about the prediction (x-, P-).  When one
    update moves the state far across a curved valley of h (the first updates from a prior off
    the truth, a soil change), that linearization no longer holds where the posterior ends up,
    and the covariance claims information h does not have there.  Iterated posterior
    linearization (Garcia-Fernandez, Svensson, Morelande, Sarkka, IEEE Trans. Signal Process.
    63(20), 2015): the sigma points of the current posterior (x_j, P_j) give the regression
    h(x) ~ z_j + A (x - x_j) with residual covariance Omega = P_zz - A P_j A^T, and the
    prediction is updated again with it and R + Omega.  Stops when the mean moved less than
    ``tol`` x the prediction's sigma (in steady state after the first pass).  ``ukf.y`` and
    ``ukf.S`` stay those of the first pass: the innovation of the prediction, which is what a
    consistency (NIS) test asks about.  Returns the number of passes.
    """
    x0, P0 = ukf.x.copy(), ukf.P.copy()
    sd0 = np.sqrt(np.maximum(np.diag(P0), 1e-30))
    ukf.update(z, R=R, hx=hx)
    x_prev, passes = x0, 1
    while passes < iterations and not np.all(np.abs(ukf.x - x_prev) < tol * sd0):
        xj, Pj = ukf.x.copy(), 0.5 * (ukf.P + ukf.P.T)
        sig = ukf.points_fn.sigma_points(xj, Pj)
        Z = np.array([hx(s) for s in sig])
        zm = ukf.Wm @ Z
        dX, dZ = sig - xj, Z - zm
        Pxz = (ukf.Wc[:, None] * dX).T @ dZ
        Pzz = (ukf.Wc[:, None] * dZ).T @ dZ
        A = np.linalg.solve(Pj, Pxz).T
        omega = Pzz - A @ Pj @ A.T
        S = A @ P0 @ A.T + R + 0.5 * (omega + omega.T)
        K = np.linalg.solve(S, A @ P0).T
        y = z - (A @ (x0 - xj) + zm)
        x_prev = ukf.x.copy()
        ukf.x = x0 + K @ y
        ukf.P = P0 - K @ S @ K.T
        passes += 1
    return passes


class RoverEstimator:
    """One shared soil, four wheels; feed samples with ``add_*`` and call :meth:`step`."""

    def __init__(self, cfg: RoverConfig, prior: SoilParams, options: RoverEstimatorOptions | None = None,
                 wheel_names=WHEEL_NAMES):
        self.cfg, self.prior, self.opt = cfg, prior, options or RoverEstimatorOptions()
        o = self.opt
        self.names = tuple(wheel_names)
        self.qs = QuasiStaticWheel(cfg.wheel, cfg.contact, o.grid_points)
        self.P0 = np.diag([o.prior_sigma_rel_kphi, o.prior_sigma_phi_deg, o.prior_sigma_rel_K]) ** 2
        pts = MerweScaledSigmaPoints(3, alpha=0.3, beta=2.0, kappa=0.0)
        self.ukf = UnscentedKalmanFilter(dim_x=3, dim_z=5, dt=o.update_period_s,
                                         hx=lambda x: np.zeros(5), fx=lambda x, dt: x, points=pts)
        self.ukf.x = state_from_soil(prior)
        self.ukf.P = self.P0.copy()
        self.ukf.Q = np.diag([o.process_rel_kphi_per_sqrt_s, o.process_phi_deg_per_sqrt_s,
                              o.process_rel_K_per_sqrt_s]) ** 2 * o.update_period_s
        self.wheels = [_WheelInputs() for _ in self.names]
        self.odom, self.imu_x, self.imu_z = _Acc(), _Acc(), _Acc()
        self.odom_t = self.imu_t = -math.inf
        self.odom_last = math.nan
        self._held_odom = self._held_imu = None
        self.odom_jumps = 0
        self._odom_rejected_run = 0
        self.odom_nan = 0
        self.imu_nan = 0
        self.t_next: float | None = None
        self.updates = 0
        self.updates_since_reset = 0
        self.nis_hist: list[float] = []
        self.changes = 0
        self.passes: list[int] = []          # linearization passes of each update
        self.last: RoverEstimate | None = None
        self.slip_smooth = np.full(len(self.names), math.nan)

    # -- inputs ------------------------------------------------------------------------------
    def add_joint(self, t: float, k: int, velocity: float, effort: float) -> None:
        w = self.wheels[k]
        if t < w.joint_t:
            w.out_of_order += 1
            return
        w.joint_t = t
        if math.isfinite(velocity):
            w.vel.add(t, velocity)
        else:
            w.nan_velocity += 1
        if math.isfinite(effort):
            w.eff.add(t, effort)
        else:
            w.nan_effort += 1

    def add_odom(self, t: float, speed: float) -> None:
        if t < self.odom_t:
            return
        if not math.isfinite(speed):
            self.odom_nan += 1
            return
        ref = self.odom.mean() if self.odom.n else self.odom_last
        if math.isfinite(ref) and abs(speed - ref) > self.opt.odom_jump_m_s:
            self._odom_rejected_run += 1
            if self._odom_rejected_run <= self.opt.odom_jump_samples:
                self.odom_jumps += 1          # a jump: rejected (and reported)
                return
            self.odom.clear()                 # the speed really changed: follow it
        self._odom_rejected_run = 0
        self.odom_t = t
        self.odom_last = speed
        self.odom.add(t, speed)

    def add_imu(self, t: float, accel_x: float, accel_z: float) -> None:
        if t < self.imu_t:
            return
        if not (math.isfinite(accel_x) and math.isfinite(accel_z)):
            self.imu_nan += 1
            return
        self.imu_t = t
        self.imu_x.add(t, accel_x)
        self.imu_z.add(t, accel_z)

    def add_sinkage(self, t: float, k: int, z: float) -> None:
        w = self.wheels[k]
        if t < w.sink_t or not math.isfinite(z):
            return
        w.sink_t = t
        w.sink.add(t, z)

    # -- the update ---------------------------------------------------------------------------
    def step(self, t: float) -> RoverEstimate | None:
        """Run one update if ``update_period_s`` has passed since the last; else None."""
        if self.t_next is None:
            self.t_next = t + self.opt.update_period_s
            return None
        if t < self.t_next:
            return None
        self.t_next = t + self.opt.update_period_s
        try:
            est = self._update(t)
        finally:
            for w in self.wheels:
                w.vel.clear(), w.eff.clear(), w.sink.clear()
            self.odom.clear(), self.imu_x.clear(), self.imu_z.clear()
        self.last = est
        return est

    def _soil_of(self, x) -> SoilParams:
        return soil_from_state(self.prior, np.clip(x, _LO, _HI))

    def _wheel_states(self, x, slips, loads):
        """(z, DP, T) per wheel for state x; wheels at (nearly) one slip share one curve."""
        soil = self._soil_of(x)
        z, dp, tq = (np.full(len(slips), math.nan) for _ in range(3))
        todo = [k for k in range(len(slips)) if math.isfinite(slips[k])]
        while todo:
            k0 = todo[0]
            grp = [k for k in todo if abs(slips[k] - slips[k0]) < 0.004]
            s = float(np.mean([slips[k] for k in grp]))
            zz, dd, tt = self.qs.at_loads(soil, s, np.array([loads[k] for k in grp]))
            z[grp], dp[grp], tq[grp] = zz, dd, tt
            todo = [k for k in todo if k not in grp]
        return z, dp, tq

    def _update(self, t: float) -> RoverEstimate:
        o, cfg = self.opt, self.cfg
        r, M = cfg.wheel.radius_m, cfg.body.mass_kg
        n = len(self.names)
        wheels = [WheelEstimate(name) for name in self.names]
        # a window without odometry or IMU samples keeps the last window's means while the
        # source is within its timeout (samples arrive in bursts on a busy machine)
        odom_ok = t - self.odom_t <= o.odom_timeout_s and (self.odom.n > 0 or self._held_odom is not None)
        imu_ok = t - self.imu_t <= o.imu_timeout_s and (self.imu_x.n > 0 or self._held_imu is not None)
        if self.odom.n:
            self._held_odom = (self.odom.mean(), self.odom.var_of_mean() if self.odom.n >= 2 else 0.0)
        if self.imu_x.n >= 2:
            self._held_imu = (self.imu_x.mean(), self.imu_z.mean(), self.imu_x.var_of_mean())
        V, V_var = self._held_odom if odom_ok else (math.nan, math.nan)
        slips = np.full(n, math.nan)
        joint_ok = np.zeros(n, bool)
        for k, (w, we) in enumerate(zip(self.wheels, wheels)):
            msgs_ = []
            if t - w.joint_t > o.joint_timeout_s:
                we.level, msgs_ = "STALE", [f"no joint state for {t - w.joint_t:.2g} s"
                                             if math.isfinite(w.joint_t) else "no joint state yet"]
            elif w.vel.n == 0 and (w.nan_velocity or w.held_vel is None):
                we.level, msgs_ = "ERROR", ["no finite joint velocity: slip unknown"]
            else:
                joint_ok[k] = True
                if w.vel.n:                      # else the last window's (a burst in transit)
                    w.held_vel = (w.vel.mean(), w.vel.var_of_mean() if w.vel.n >= 2 else 0.0)
                om, om_var = w.held_vel
                if odom_ok and abs(om) * r > 1e-4:
                    slips[k] = 1.0 - V / (om * r)
                    s_var = (V_var / (om * r) ** 2
                             + (V / (om * om * r)) ** 2 * om_var)
                    we.slip_sigma = math.sqrt(max(s_var, 0.0) * o.window_inflation + 1e-6)
            if w.nan_effort:
                we.level = "WARN" if we.level == "OK" else we.level
                msgs_.append(f"{w.nan_effort} non-finite effort sample(s): torque not used")
                w.nan_effort = 0
            if w.nan_velocity:
                we.level = "WARN" if we.level == "OK" else we.level
                msgs_.append(f"{w.nan_velocity} non-finite velocity sample(s)")
                w.nan_velocity = 0
            if w.out_of_order:
                we.level = "WARN" if we.level == "OK" else we.level
                msgs_.append(f"{w.out_of_order} out-of-order joint sample(s) dropped")
                w.out_of_order = 0
            we.message = "; ".join(msgs_) if msgs_ else "ok"
        # smoothed slip for the outputs (a first-order filter of ~1 s)
        a = min(1.0, o.update_period_s / 1.0)
        for k in range(n):
            if math.isfinite(slips[k]):
                prev = self.slip_smooth[k]
                self.slip_smooth[k] = slips[k] if not math.isfinite(prev) else prev + a * (slips[k] - prev)
            wheels[k].slip = float(self.slip_smooth[k]) if joint_ok[k] else math.nan
        # loads from the IMU (specific force), else static on the level
        g = 9.81
        ax, az, ax_var = self._held_imu if imu_ok else (0.0, g, math.nan)
        total_N, sum_dp = M * az, M * ax
        loads = np.array(static_loads_N(cfg.body, total_N, sum_dp))
        for k in range(n):
            wheels[k].load_N = float(loads[k])
        # measurement vector.  The model-error floors are the same error in every update (a
        # model that does not fit does not fit better next time): the k-th update since the
        # last reset carries them with variance x k, so their information grows like ln k
        # instead of k and sigma does not shrink below what the model can tell
        corr = 1.0 + self.updates_since_reset
        rows, zs, noise, floor = [], [], [], []
        for k, w in enumerate(self.wheels):
            if joint_ok[k] and math.isfinite(slips[k]) and w.eff.n >= 2:
                rows.append(("T", k))
                m = w.eff.mean()
                zs.append(m)
                wheels[k].torque_measured_Nm = m
                noise.append(o.window_inflation * w.eff.var_of_mean())
                floor.append((o.torque_error_rel * abs(m)) ** 2 + o.torque_error_Nm ** 2)
        all_slips = bool(np.all(np.isfinite(slips)))
        if imu_ok and all_slips:
            rows.append(("S", -1))
            zs.append(sum_dp)
            noise.append(o.window_inflation * M * M * ax_var)
            floor.append(o.sum_dp_error_N ** 2)
        for k, w in enumerate(self.wheels):
            if (math.isfinite(slips[k]) and w.sink.n > 0 and t - w.sink_t <= o.sinkage_timeout_s):
                rows.append(("Z", k))
                m = w.sink.mean()
                zs.append(m)
                wheels[k].sinkage_measured_m = m
                v = w.sink.var_of_mean() if w.sink.n >= 2 else cfg.sensors.sinkage_noise_m ** 2
                noise.append(o.window_inflation * v)
                floor.append((o.sinkage_error_rel * m) ** 2 + o.sinkage_error_m ** 2)
        level, message, nis = "OK", "ok", math.nan
        eval_slips = np.where(np.isfinite(slips), slips, np.nan)

        def measured(x, slips_):
            zq, dq, tq = self._wheel_states(x, slips_, loads)
            out = []
            for kind, k in rows:
                if kind == "T":
                    out.append(tq[k])
                elif kind == "S":
                    out.append(float(np.sum(dq)))
                else:
                    out.append(zq[k])
            return np.array(out)

        def hx(x):
            return measured(x, eval_slips)

        ukf = self.ukf
        ukf.predict()
        channels = tuple(sorted({kind for kind, _ in rows}))
        if rows and "T" in channels:
            zv = np.array(zs)
            noise_v, floor_v = np.array(noise), np.array(floor)
            R = np.diag(noise_v + corr * floor_v) + self._slip_noise_cov(measured, eval_slips, wheels)
            self.passes.append(posterior_linearized_update(ukf, zv, R, hx, o.relinearize_iterations,
                                                           o.relinearize_tol))
            y = ukf.y
            # the change test uses one update's worth of model error (not the widened floor):
            # a soil change is a misfit larger than the model's own
            S1 = ukf.S - R + np.diag(noise_v + floor_v)
            nis = float(y @ np.linalg.solve(S1, y)) / len(y)
            ukf.x = np.clip(ukf.x, _LO, _HI)
            self.nis_hist.append(nis)
            self.updates += 1
            self.updates_since_reset += 1
            if any(len(self.nis_hist) >= run and min(self.nis_hist[-run:]) > level
                   for level, run in o.change_tests):
                ukf.P = ukf.P + o.change_inflation * self.P0
                self.updates_since_reset = 0
                self.changes += 1
                self.nis_hist.clear()
                level, message = "WARN", "model mismatch: the soil changed (covariance widened)"
        else:
            level, message = "WARN", "no usable torque: soil held (prediction only)"
        missing = []
        if not odom_ok:
            missing.append("odometry")
        if not imu_ok:
            missing.append("IMU")
        if missing:
            level = "WARN" if level == "OK" else level
            message = (message if message != "ok" else "") + ("; " if message != "ok" else "") + \
                " and ".join(missing) + " missing: " + ("no slip, " if not odom_ok else "") + \
                ("sum DP and loads not measured" if not imu_ok else "")
        if self.odom_jumps:
            level = "WARN" if level == "OK" else level
            message = (message + "; " if message != "ok" else "") + \
                f"{self.odom_jumps} odometry jump(s) rejected"
            self.odom_jumps = 0
        soil, comb = self._soil_report()
        self._wheel_outputs(wheels, eval_slips, loads)
        for we in wheels:
            if we.level == "OK" and level == "WARN" and message.startswith("model mismatch"):
                pass
        est = RoverEstimate(t_s=t, soil=soil, combination=comb, wheels=wheels, level=level,
                            message=message, nis=nis, channels=channels, updates=self.updates)
        return est

    def _slip_noise_cov(self, measured, slips, wheels, step: float = 0.01):
        """R's part from the slips' own noise: J diag(sigma_i^2) J^T, J = d h / d i_k at the mean.

        The slips are inputs of h (window means of noisy speeds); their errors move the
        torques, the sum of the pulls and the sinkages together, hence a full matrix.
        """
        base = measured(self.ukf.x, slips)
        cov = np.zeros((len(base), len(base)))
        for k, we in enumerate(wheels):
            sd = we.slip_sigma
            if not (math.isfinite(slips[k]) and math.isfinite(sd)):
                continue
            s2 = slips.copy()
            s2[k] += step
            col = (measured(self.ukf.x, s2) - base) / step
            cov += np.outer(col, col) * sd * sd
        return cov

    # -- outputs ------------------------------------------------------------------------------
    def _soil_report(self):
        x, P = self.ukf.x, self.ukf.P
        sd = np.sqrt(np.maximum(np.diag(P), 0.0))
        sd0 = np.sqrt(np.diag(self.P0))
        kphi, K = math.exp(x[0]), math.exp(x[2])
        soil = {"kphi_prime": (kphi, kphi * sd[0], sd[0] / sd0[0]),
                "phi_deg": (float(x[1]), float(sd[1]), sd[1] / sd0[1]),
                "K_m": (K, K * sd[2], sd[2] / sd0[2])}
        # best-determined combination: information gained, in (ln k'phi, ln tan phi, ln K)
        phi = math.radians(x[1])
        J = np.diag([1.0, 1.0 / (math.degrees(1.0) * math.sin(phi) * math.cos(phi)), 1.0])
        Pl = J @ P @ J.T
        P0l = J @ self.P0 @ J.T
        try:
            gain = np.linalg.inv(Pl) - np.linalg.inv(P0l)
            wv, vv = np.linalg.eigh(0.5 * (gain + gain.T))
            v = vv[:, -1]
            v = v / v[np.argmax(np.abs(v))]
            rel = math.sqrt(float(v @ Pl @ v))
            comb = {"kphi_exponent": float(v[0]), "tanphi_exponent": float(v[1]),
                    "K_exponent": float(v[2]), "relative_sigma": rel,
                    "value": float(kphi ** v[0] * math.tan(phi) ** v[1] * K ** v[2])}
        except np.linalg.LinAlgError:
            comb = {}
        return soil, comb

    def _sigma_points(self):
        return self.ukf.points_fn.sigma_points(self.ukf.x, self.ukf.P)

    def _wheel_outputs(self, wheels, slips, loads) -> None:
        """Sinkage, DP and the traction margin per wheel by the unscented transform."""
        sig = self._sigma_points()
        Wm, Wc = self.ukf.Wm, self.ukf.Wc
        n = len(wheels)
        zs, dps, mx = [], [], []
        ms = np.array(self.opt.margin_slips, float)
        for x in sig:
            zq, dq, _ = self._wheel_states(x, slips, loads)
            soil = self._soil_of(x)
            best = np.full(n, -math.inf)
            for s in ms:
                _, dmax, _ = self.qs.at_loads(soil, float(s), loads)
                best = np.maximum(best, dmax)
            zs.append(zq), dps.append(dq), mx.append(best)
        zs, dps, mx = np.array(zs), np.array(dps), np.array(mx)
        marg = mx - dps

        def ut(a):
            m = Wm @ a
            return m, np.sqrt(np.maximum(Wc @ (a - m) ** 2, 0.0))

        (zm, zsd), (dm, dsd), (mm, _), (gm, gsd) = ut(zs), ut(dps), ut(mx), ut(marg)
        for k, we in enumerate(wheels):
            if not math.isfinite(slips[k]):
                continue
            we.sinkage_m, we.sinkage_sigma_m = float(zm[k]), float(zsd[k])
            we.drawbar_pull_N, we.drawbar_pull_sigma_N = float(dm[k]), float(dsd[k])
            we.max_drawbar_pull_N = float(mm[k])
            we.traction_margin_N, we.traction_margin_sigma_N = float(gm[k]), float(gsd[k])
            _, _, tq = self.qs.at_loads(self._soil_of(self.ukf.x), float(slips[k]), loads[k:k + 1])
            we.torque_predicted_Nm = float(tq[0])

    # -- predictions for callers --------------------------------------------------------------
    def predict_wheel(self, slip: float, load_N: float):
        """(z, DP, T) of a wheel at (slip, load) on the current soil estimate, with the DP sigma."""
        sig = self._sigma_points()
        dps = np.array([self.qs.at_loads(self._soil_of(x), slip, np.array([load_N]))[1][0] for x in sig])
        m = float(self.ukf.Wm @ dps)
        sd = math.sqrt(max(float(self.ukf.Wc @ (dps - m) ** 2), 0.0))
        z, dp, tq = self.qs.at_loads(self._soil_of(self.ukf.x), slip, np.array([load_N]))
        return float(z[0]), float(dp[0]), float(tq[0]), sd


def feed_streams(est: RoverEstimator, streams, with_sinkage: bool = True, t_end: float | None = None):
    """Feed :class:`~terra_ros.core.rover.SensorStreams` in time order; the estimates made."""
    ev = []
    for i, t in enumerate(streams.joint_t_s):
        ev.append((t, 0, i))
    for i, t in enumerate(streams.odom_t_s):
        ev.append((t, 1, i))
    for i, t in enumerate(streams.imu_t_s):
        ev.append((t, 2, i))
    if with_sinkage:
        for i, t in enumerate(streams.sinkage_t_s):
            ev.append((t, 3, i))
    ev.sort()
    out = []
    for t, kind, i in ev:
        if t_end is not None and t > t_end:
            break
        e = est.step(float(t))
        if e is not None:
            out.append(e)
        if kind == 0:
            for k in range(4):
                est.add_joint(float(t), k, float(streams.joint_velocity_rad_s[i, k]),
                              float(streams.joint_effort_Nm[i, k]))
        elif kind == 1:
            est.add_odom(float(t), float(streams.odom_speed_m_s[i]))
        elif kind == 2:
            est.add_imu(float(t), float(streams.imu_accel_x_m_s2[i]), float(streams.imu_accel_z_m_s2[i]))
        else:
            for k in range(4):
                est.add_sinkage(float(t), k, float(streams.sinkage_m[i, k]))
    return out
