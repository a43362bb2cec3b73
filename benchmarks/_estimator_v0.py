"""DELIBERATE DUPLICATE: the estimator as it was before issue 9 (commit 2f883a3,
terra_ros/core/estimator.py), kept only so that benchmarks/bench_estimator.py can print the
new implementation's cost as a ratio to the old one in the same run.  Not used by the
package; do not edit or import it from terra_ros.

Online estimation of the soil and the dynamic pressure term (pure core, no ROS imports).

An unscented Kalman filter (filterpy's :class:`UnscentedKalmanFilter`) over the dynamic
pressure-sinkage model of Irani (2011).  The measured forces are (Eqs. 4.9-4.11 with the
dynamic term of Eq. 4.17, split as in :func:`terra_ros.core.model.force_parts`)::

    F(z) = F0(z; k'phi, phi, K) + dp(t) * G(z; k'phi, phi, K),    dp = A sin(theta)

State (9)::

    x = [ln k'phi, phi [deg], ln K, p1, p2, k, b_DP, b_Fz, b_T]

``(p1, p2) = A (sin theta, cos theta)`` is an in-phase/quadrature pair that turns by
``k * ds`` between updates.  ``s`` is the coordinate the ripple is tied to:

* smooth wheel: the distance travelled over the terrain X = int V dt, so k is a wavenumber
  [rad/m] and omega = k V (ERRATA 4: the thesis' Eq. 4.22 is ~36.7 (1 - i), ripples at a
  fixed spacing in the terrain);
* grouser wheel: the wheel angle, so k is the number of ripples per wheel revolution
  (truth n_g, Eq. 5.2 with ERRATA 1) and omega = k omega_w.  The declared grouser model
  makes A depend on the wheel angle (Eqs. 5.3-5.8); its normalised modulation a(angle) is
  built into h(x) (:meth:`OnlineEstimator._update_shape`), so A is the mean amplitude.

``b`` are slowly varying offsets of the three forces: the systematic model error, carried
as correlated error (prior ``bias_rel`` x W) rather than as a large white noise floor.
The ripple gains G are taken at the state mean: the oscillation informs A, omega and Phi,
the soil comes from the mean forces.

Measured sinkage z is an input of h(x) (it is measured); the measurements are drawbar pull,
normal force and torque.  Slip is derived from joint velocity and carriage speed (Eq. 3.17).

Data processing.  When ``/testbed/config`` says ``sensor.filtered`` the published samples
passed the thesis' Butterworth low-pass (Eq. 2.4, ERRATA 3).  The filter is linear, so for
small sinkage oscillations Butter(F0(z)) ~= F0(Butter(z)) (z is filtered too), and the
ripple part becomes G(z) Im(H(omega) A e^{i theta}): h(x) applies the filter's complex
frequency response H at each sigma point's omega.  The 1 kHz samples are averaged over
blocks (``update_rate_Hz``), whose boxcar response sinc(omega T/2) is applied the same way.

Speed.  The contact geometry (quadrature nodes, the Wong-Reece stress shape, the shear
displacement j) depends on z and slip only, so it is computed once per update; the soil
enters per sigma point through k'phi (linear), tan(phi) and exp(-j/K): h is one small
NumPy expression over all sigma points (``_BatchUKF`` primes filterpy's per-point hx loop
from one batch call, and vectorises the process and cross-covariance loops).

Observability.  At one slip, drawbar pull and torque see phi and K only through the
product tan(phi) (1 - exp(-j/K)) averaged over the contact: the pair is nearly degenerate
(:func:`observability`: condition number ~3e4, corr(phi, K) = 0.9999 at slip 0.5 for the
smooth preset).  The tiny remaining phi information at one slip is of the size of the
model's own second-order errors (block means of a nonlinear F0(z), Butter(F0(z)) vs
F0(Butter(z)), the grouser's amplitude modulation), so the measurement noise carries a
model-error floor proportional to the load: at one slip phi then stays at its prior with a
prior-sized std (K follows along the ridge, with its honest std) instead of drifting, and
:meth:`OnlineEstimator.held` reports it.  When the slip varies (a sweep) the data separate
phi and K and the filter estimates both.

Robustness.  Non-finite samples, stamps not after the last, a stopped wheel and sinkage
outside the model's domain are rejected with a reason; a backwards jump beyond
``reset_jump_s`` resets the filter (a bag restarted); a forward gap re-opens the ripple's
phase; an innovation with NIS above ``nis_gate`` is down-weighted; a numerical failure
resets the filter and says so in :meth:`OnlineEstimator.health`.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, Callable, Mapping, NamedTuple

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
from scipy import signal

from terra_ros.core import model
from terra_ros.core.config import ConfigError, TestbedConfig, _coerce_value, read_yaml_file

#: units of the published estimates (every value has a 1-sigma std in the same unit)
ESTIMATE_UNITS = {
    "kphi_prime": "1",
    "phi_deg": "deg",
    "K_m": "m",
    "amplitude_Pa": "Pa",
    "omega_rad_s": "rad/s",
    "phase_rad": "rad",
    "wavenumber": "rad/m (smooth) or 1/rev (grousers)",
    "slip": "1",
}
ESTIMATE_NAMES = tuple(ESTIMATE_UNITS)
CHANNELS = ("sinkage_m", "drawbar_pull_N", "normal_force_N", "torque_Nm")
MEAS_CHANNELS = ("drawbar_pull_N", "normal_force_N", "torque_Nm")

# state indices
I_KPHI, I_PHI, I_K, I_P1, I_P2, I_WN = range(6)
I_BIAS = slice(6, 9)      # optional slowly varying model-error offsets of (DP, Fz, T)
DIM_X = 6


# ---------------------------------------------------------------------------------------
# parameters
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EstimatorParams:
    """Tuning of the estimator (``config/estimator.yaml``); SI units, stds are 1 sigma."""

    update_rate_Hz: float = 25.0           # filter updates (samples are block-averaged)
    # priors around the declared soil_prior / declared dynamic model
    kphi_prior_rel_std: float = 0.5        # std of ln k'phi
    phi_prior_std_deg: float = 5.0
    K_prior_rel_std: float = 0.6           # std of ln K
    amplitude_prior_Pa: float = 0.0        # 0: from the declared dynamic model (Eq. 4.21/5.8)
    amplitude_prior_rel_std: float = 1.0   # std of each of p1, p2 relative to the prior A
    amplitude_floor_Pa: float = 100.0      # minimum prior std of p1, p2
    wavenumber_prior_rel_std: float = 0.05
    # process noise (random walks), per sqrt(second)
    q_kphi_rel: float = 0.003
    q_phi_deg: float = 0.02
    q_K_rel: float = 0.005
    q_amplitude_rel: float = 0.03          # on p1, p2 relative to the prior A
    q_wavenumber_rel: float = 0.001
    # measurement noise: white sensor noise per sample at the declared rate ...
    drawbar_pull_noise_N: float = 0.2
    normal_force_noise_N: float = 0.5
    torque_noise_Nm: float = 0.02
    # ... plus a model-error floor per filter update
    # (absolute floors, and a part proportional to the declared normal load W: forces
    # W * model_error_rel, torque W * r * model_error_rel)
    drawbar_pull_floor_N: float = 0.05
    normal_force_floor_N: float = 0.05
    torque_floor_Nm: float = 0.005
    model_error_rel: float = 0.005
    # slowly varying offsets of (DP, Fz, T) as states: prior std bias_rel * (W, W, W r),
    # random walk q_bias_rel of that per sqrt(s); 0 disables the three states
    bias_rel: float = 0.02
    q_bias_rel: float = 0.2
    reopen_bias_on_slip_change: bool = False  # True: offsets belong to one slip
    # structural model error, added to the published stds (relative unless named _deg)
    kphi_std_floor_rel: float = 0.005
    phi_std_floor_deg: float = 1.0
    K_std_floor_rel: float = 0.1
    amplitude_std_floor_rel: float = 0.04
    omega_std_floor_rel: float = 0.003
    adaptive_noise: bool = True            # scale R by the running NIS when it exceeds 1
    nis_time_constant_s: float = 2.0
    # observability handling
    held_fraction: float = 0.5             # posterior/prior std above this: "held at prior"
    slip_change_threshold: float = 0.03    # re-open omega/A when slip moves this much
    nis_gate: float = 30.0                 # NIS above this down-weights the update
    # robustness / health
    reset_jump_s: float = 1.0              # a backwards stamp jump beyond this resets
    silence_s: float = 2.0                 # no samples for this long -> WARN "no data"
    rejected_warn_window_s: float = 5.0    # WARN for this much data after a rejection
    nis_warn: float = 25.0                 # running NIS per channel above this -> WARN
    noise_inflation_warn: float = 10.0     # adaptive R scale above this -> WARN
    max_noise_inflation: float = 30.0      # cap of the adaptive R scale
    reopen_nis: float = 4.0                # running NIS/channel above this widens the soil
    mismatch_sigma: float = 3.5            # a state this many prior stds away -> WARN
    # sigma points (Van der Merwe)
    alpha: float = 1.0
    beta: float = 2.0
    kappa: float = 0.0
    quadrature_nodes: int = 12
    ripple_gains_at_mean: bool = True      # the ripple does not inform the soil (see _hx_batch)
    grouser_shape_harmonics: int = 4       # Fourier terms of the grouser amplitude modulation

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> "EstimatorParams":
        if data is None:
            return cls()
        if not isinstance(data, Mapping):
            raise ConfigError(f"estimator parameters: expected a mapping, got {type(data).__name__}")
        if "estimator" in data and isinstance(data["estimator"], Mapping):
            data = data["estimator"]
        known = {f.name: f for f in fields(cls)}
        default = cls()
        kwargs = {}
        for key, value in data.items():
            if key not in known:
                raise ConfigError(f"estimator.{key}: unknown parameter")
            value = _coerce_value(f"estimator.{key}", getattr(default, key), value)
            kwargs[key] = value
        p = cls(**kwargs)
        p.validate()
        return p

    @classmethod
    def from_yaml(cls, path: str | Path) -> "EstimatorParams":
        return cls.from_dict(read_yaml_file(path, "estimator parameter file"))

    def validate(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ConfigError(f"estimator.{f.name} must be finite (got {v!r})")
            if isinstance(v, float) and abs(v) > 1e100:      # its square would overflow
                raise ConfigError(f"estimator.{f.name} is out of range (got {v!r})")
        positive = ("update_rate_Hz", "kphi_prior_rel_std", "phi_prior_std_deg", "K_prior_rel_std",
                    "amplitude_prior_rel_std", "amplitude_floor_Pa", "wavenumber_prior_rel_std",
                    "nis_time_constant_s", "reset_jump_s", "silence_s", "nis_warn", "alpha",
                    "held_fraction", "slip_change_threshold", "nis_gate", "rejected_warn_window_s",
                    "noise_inflation_warn", "mismatch_sigma", "max_noise_inflation", "reopen_nis")
        for key in positive:
            if not getattr(self, key) > 0:
                raise ConfigError(f"estimator.{key} must be > 0 (got {getattr(self, key)!r})")
        nonneg = ("amplitude_prior_Pa", "q_kphi_rel", "q_phi_deg", "q_K_rel", "q_amplitude_rel",
                  "q_wavenumber_rel", "drawbar_pull_noise_N", "normal_force_noise_N",
                  "torque_noise_Nm", "beta", "model_error_rel", "bias_rel", "q_bias_rel", "kphi_std_floor_rel", "phi_std_floor_deg",
                  "K_std_floor_rel", "amplitude_std_floor_rel", "omega_std_floor_rel")
        for key in nonneg:
            if not getattr(self, key) >= 0:
                raise ConfigError(f"estimator.{key} must be >= 0 (got {getattr(self, key)!r})")
        for key in ("drawbar_pull_floor_N", "normal_force_floor_N", "torque_floor_Nm"):
            if not getattr(self, key) > 0:
                raise ConfigError(f"estimator.{key} must be > 0 (got {getattr(self, key)!r})")
        if not 1e-4 <= self.alpha <= 1:
            raise ConfigError(f"estimator.alpha must be in [1e-4, 1] (got {self.alpha!r})")
        if not self.kappa > -DIM_X:      # Van der Merwe weights divide by alpha^2 (n + kappa)
            raise ConfigError(f"estimator.kappa must be > -{DIM_X} (got {self.kappa!r})")
        if not 0 <= self.grouser_shape_harmonics <= 16:
            raise ConfigError(f"estimator.grouser_shape_harmonics must be in [0, 16] "
                              f"(got {self.grouser_shape_harmonics!r})")
        if not 2 <= self.quadrature_nodes <= 64:
            raise ConfigError(f"estimator.quadrature_nodes must be in [2, 64] "
                              f"(got {self.quadrature_nodes!r})")
        if self.phi_prior_std_deg >= 30:
            raise ConfigError("estimator.phi_prior_std_deg must be < 30")


# ---------------------------------------------------------------------------------------
# data types
# ---------------------------------------------------------------------------------------
class Sample(NamedTuple):
    """One testbed sample (CONTRACT.md signs and units)."""

    t_s: float
    sinkage_m: float
    drawbar_pull_N: float
    normal_force_N: float
    torque_Nm: float
    wheel_angle_rad: float
    wheel_speed_rad_s: float
    carriage_speed_m_s: float


class UpdateResult(NamedTuple):
    accepted: bool
    reason: str | None = None
    reset: bool = False
    new_estimate: bool = False


@dataclass
class Estimate:
    """Published estimate: ``values[name] = (value, std)``, predictions/residuals per channel."""

    t_s: float
    values: dict[str, tuple[float, float]]
    predicted: dict[str, float]
    residual: dict[str, float]
    held: tuple[str, ...] = ()
    nis: float = float("nan")

    def to_dict(self) -> dict:
        return {"t_s": self.t_s,
                "estimates": {k: {"value": v, "std": s} for k, (v, s) in self.values.items()},
                "predicted": dict(self.predicted), "residual": dict(self.residual),
                "held": list(self.held), "nis": self.nis}


# ---------------------------------------------------------------------------------------
# the measurement model, vectorised over sigma points
# ---------------------------------------------------------------------------------------
class _Geometry:
    """Soil-independent contact geometry at one sinkage and slip (Eqs. 3.14-3.16, 3.19, 4.2).

    The Wong-Reece stress is sigma(theta) = keq * shape(theta) with keq = c k'c + gamma b k'phi
    (Eq. 4.2), so every sigma-weighted integral of Eqs. 4.9-4.11 is keq times a geometric
    constant; only the shear mobilisation 1 - exp(-j/K) (Eq. 3.18) needs the nodes per soil.
    ``moments`` are the node weights that turn mob into the six needed integrals.
    """

    __slots__ = ("j", "moments", "S_sw", "S_cw", "sum_sw", "sum_cw")

    def __init__(self, z: float, slip: float, cfg: TestbedConfig, n_nodes: int):
        w, soil = cfg.wheel, cfg.soil
        r, b = w.radius_m, w.width_m
        tf, tr, tm = (float(a) for a in model.contact_angles(z, slip, w, cfg.contact))
        th, wt = model.quadrature_nodes(tf, tr, tm, n_nodes)
        th_eq = model.equivalent_angle(th, tf, tr, tm)                    # ERRATA 2
        base = np.maximum(np.cos(th_eq) - math.cos(tf), 0.0)
        shape = (r / b) ** soil.n * (base if soil.n == 1.0 else np.power(base, soil.n))
        self.j = model.shear_displacement(th, tf, slip, r)                # Eq. 3.19
        sw, cw = np.sin(th) * wt, np.cos(th) * wt
        # columns: cos, sin, 1, shape*cos, shape*sin, shape (all times the weights)
        self.moments = np.column_stack([cw, sw, wt, shape * cw, shape * sw, shape * wt])
        self.S_sw = float(shape @ sw)
        self.S_cw = float(shape @ cw)
        self.sum_sw = float(sw.sum())
        self.sum_cw = float(cw.sum())


def batch_force_parts(geo: _Geometry, cfg: TestbedConfig, kphi, tanphi, K):
    """F0 and G (Eqs. 4.9-4.11) for arrays of soil parameters at one geometry.

    With tau = (c + sigma tan phi) mob and d tau / d sigma = tan phi mob (Eq. 3.18):
    Fz = r b int(tau sin + sigma cos), DP = r b int(tau cos - sigma sin), T = r^2 b int(tau),
    and the unit-pressure gains G are the same integrals with sigma -> 1, tau -> tan phi mob.
    Returns six arrays (F0x, F0z, T0, Gx, Gz, GT), one entry per soil parameter set.
    """
    w, soil = cfg.wheel, cfg.soil
    r, b = w.radius_m, w.width_m
    keq = soil.c_Pa * soil.kc_prime + soil.gamma_N_per_m3 * b * np.asarray(kphi, float)
    tanphi = np.asarray(tanphi, float)
    mob = 1.0 - np.exp(-geo.j[None, :] / np.asarray(K, float)[:, None])
    m = mob @ geo.moments                          # (n, 6)
    m_c, m_s, m_1, m_shc, m_shs, m_sh = m.T
    c = soil.c_Pa
    kt = keq * tanphi
    rb = r * b
    f0x = rb * (c * m_c + kt * m_shc - keq * geo.S_sw)
    f0z = rb * (c * m_s + kt * m_shs + keq * geo.S_cw)
    t0 = rb * r * (c * m_1 + kt * m_sh)
    gx = rb * (tanphi * m_c - geo.sum_sw)
    gz = rb * (tanphi * m_s + geo.sum_cw)
    gt = rb * r * (tanphi * m_1)
    return f0x, f0z, t0, gx, gz, gt


class _Processing:
    """Complex frequency response of the data processing: Butterworth (if declared) x boxcar."""

    def __init__(self, cfg: TestbedConfig, block_n: int):
        self.fs = cfg.run.sample_rate_Hz
        self.block_n = block_n
        sn = cfg.sensor
        self.filtered = bool(sn.enabled and sn.filter_enabled)
        if self.filtered:
            b, a = signal.butter(sn.filter_order, sn.filter_cutoff_Hz / (self.fs / 2))
            self.b = np.asarray(b)[::-1].copy()   # for np.polyval in z^-1 (highest power first)
            self.a = np.asarray(a)[::-1].copy()
            self.b_df = [float(v) for v in b]     # direct-form coefficients (a[0] == 1)
            self.a_df = [float(v) for v in a]
            self.zi_unit = [float(v) for v in signal.lfilter_zi(b, a)]

    def response(self, omega):
        """H(omega) of filter then block mean (mean stamped at the block centre)."""
        x = np.asarray(omega, float) / self.fs        # rad per sample
        n = self.block_n
        if n > 1:
            sx = np.sin(0.5 * x)
            small = np.abs(sx) < 1e-12
            box = np.where(small, 1.0, np.sin(0.5 * n * x) / (n * np.where(small, 1.0, sx)))
        else:
            box = np.ones_like(x)
        if not self.filtered:
            return box.astype(complex)
        zinv = np.exp(-1j * x)
        num = np.zeros_like(zinv)
        den = np.zeros_like(zinv)
        for bk, ak in zip(self.b, self.a):          # Horner in z^-1, highest power first
            num = num * zinv + bk
            den = den * zinv + ak
        return box * num / den


class _BatchUKF(UnscentedKalmanFilter):
    """filterpy's UKF with the per-sigma-point Python loops vectorised.

    ``fx_batch(sigmas, dt, **kw)`` and ``hx_batch(sigmas, **kw)`` evaluate all sigma points
    at once; filterpy's own ``update`` still drives the step: ``hx`` handed to it returns
    the rows of one batch evaluation in order.
    """

    def __init__(self, *a, fx_batch, hx_batch, **kw):
        super().__init__(*a, **kw)
        self.fx_batch = fx_batch
        self.hx_batch = hx_batch

    def compute_process_sigmas(self, dt, fx=None, **fx_args):
        sigmas = self.points_fn.sigma_points(self.x, self.P)
        self.sigmas_f = self.fx_batch(sigmas, dt, **fx_args)

    def cross_variance(self, x, z, sigmas_f, sigmas_h):
        dx = sigmas_f - x
        dz = sigmas_h - z
        return (dx * self.Wc[:, None]).T @ dz

    def update_batch(self, z, R, gate=math.inf, **hx_args):
        """filterpy update from one batch hx call; robust to outliers.

        When the innovation's NIS exceeds ``gate`` the measurement noise is inflated by
        NIS/gate for this update (a Huber-like down-weighting), so a transient the model
        does not describe (a slip step through the data filter) cannot throw the state.
        Returns (NIS before inflation, whether it was inflated).
        """
        rows = self.hx_batch(self.sigmas_f, **hx_args)
        zp = self.Wm @ rows
        d = rows - zp
        S = (d * self.Wc[:, None]).T @ d + R
        y = z - zp
        nis = float(y @ np.linalg.solve(S, y))
        gated = nis > gate
        if gated:
            R = R * (nis / gate)
        it = iter(rows)
        super().update(z, R=R, hx=lambda s, **_: next(it))
        return nis, gated


# ---------------------------------------------------------------------------------------
# the estimator
# ---------------------------------------------------------------------------------------
class OnlineEstimator:
    """Streaming UKF over the dynamic model; feed it samples with :meth:`update`."""

    def __init__(self, declared_cfg: TestbedConfig, params: EstimatorParams | None = None):
        self.params = params if params is not None else EstimatorParams()
        self.params.validate()
        self._cfg = declared_cfg
        self._last_sample_wall: float | None = None
        self.rejected: dict[str, int] = {}
        self._last_reject_wall = -math.inf
        self._last_reject_data_t = -math.inf     # data stamp when the last rejection happened
        self._last_reject_reason: str | None = None
        self.resets = 0
        self.filter_error: str | None = None
        self.dim_x = DIM_X + (3 if self.params.bias_rel > 0 else 0)
        self._configure(declared_cfg)
        self.reset()

    # -- configuration -----------------------------------------------------------------
    def _configure(self, cfg: TestbedConfig) -> None:
        self._cfg = cfg
        self.grouser = cfg.wheel.has_grousers
        fs = cfg.run.sample_rate_Hz
        self.block_n = max(1, int(round(fs / self.params.update_rate_Hz)))
        self._proc = _Processing(cfg, self.block_n)
        self._r = cfg.wheel.radius_m
        self._zmax = 0.999 * cfg.wheel.radius_m / max(cfg.contact.eta, 1.0)
        self._t0_block = 0.0
        p = self.params
        dt_u = self.block_n / fs
        # R per update: white noise averaged over the update interval (PSD matched, the
        # low-pass keeps the band of interest) plus a model floor
        self._R0 = np.diag(self._noise_std(cfg, p) ** 2)
        self._dt_nominal = dt_u

    @staticmethod
    def _noise_std(cfg: TestbedConfig, p: EstimatorParams) -> np.ndarray:
        """1-sigma noise of (DP, Fz, T) per filter update: sensor noise averaged over the
        block (white noise's PSD is kept: the low-pass keeps the band of interest) plus the
        model-error floor (absolute and proportional to the declared load)."""
        n = max(1, int(round(cfg.run.sample_rate_Hz / p.update_rate_Hz)))
        W, r = cfg.rig.normal_load_N, cfg.wheel.radius_m
        sensor = np.array([p.drawbar_pull_noise_N, p.normal_force_noise_N, p.torque_noise_Nm])
        floor = np.hypot([p.drawbar_pull_floor_N, p.normal_force_floor_N, p.torque_floor_Nm],
                         p.model_error_rel * W * np.array([1.0, 1.0, r]))
        return np.sqrt(sensor ** 2 / n + floor ** 2)

    def _prior_oscillation(self, slip: float) -> tuple[float, float]:
        """(A, k) priors from the declared dynamic model at the declared sinkage."""
        cfg = self._cfg
        try:
            from terra_ros.core.testbed import static_sinkage
            z0 = static_sinkage(cfg, slip=slip)
        except Exception:
            z0 = 0.01
        d = cfg.dynamic
        A = self.params.amplitude_prior_Pa
        if A <= 0:
            on = replace(cfg, dynamic=replace(d, enabled=True))
            A = float(np.mean(model.dynamic_amplitude(z0, np.linspace(0, 2 * np.pi, 64), on, slip)))
        if self.grouser:
            k = float(cfg.wheel.grouser_count)
        else:
            ww, r = cfg.run.wheel_speed_rad_s, cfg.wheel.radius_m
            V = max((1.0 - slip) * ww * r, 1e-6)
            k = float(model.smooth_wheel_frequency(slip, d, ww, r)) / V
            if not k > 0:
                k = d.ripple_wavenumber_rad_per_m
        return max(A, 1.0), k

    def set_declared(self, cfg: TestbedConfig) -> None:
        """A new ``/testbed/config`` (e.g. another load): keep the soil, re-open the ripple."""
        wheel_changed = (cfg.wheel != self._cfg.wheel)
        rate_changed = cfg.run.sample_rate_Hz != self._cfg.run.sample_rate_Hz
        self._configure(cfg)
        if wheel_changed or self.ukf is None:
            self.reset()
            return
        if rate_changed:
            self._flush_acc()
        self._reopen_oscillation(full_wavenumber=False)
        self._reopen_bias()

    def _reopen_bias(self) -> None:
        """A new operating point (load): the model-error offsets are new unknowns.

        The offsets stand for what the model gets wrong at one operating point; they are
        not expected to carry over to another load, so they restart at their prior (and
        uncorrelated), and the soil is not dragged by the old offsets.
        """
        if self.dim_x == DIM_X or self.ukf is None:
            return
        P = self.ukf.P.copy()
        P[I_BIAS, :] = 0.0
        P[:, I_BIAS] = 0.0
        P[I_BIAS, I_BIAS] = np.diag(self._bias_scale() ** 2)
        self.ukf.P = P
        self.ukf.x[I_BIAS] = 0.0
        self._estimate_cache = None

    @property
    def declared(self) -> TestbedConfig:
        return self._cfg

    def reset(self) -> None:
        """Forget all data (counters of rejected samples are kept)."""
        p = self.params
        cfg = self._cfg
        slip0 = cfg.run.slip
        A0, k0 = self._prior_oscillation(slip0)
        self._A_scale = A0
        self._k_prior = k0
        self._update_shape(None, slip0)
        soil = cfg.soil
        x0 = np.array([math.log(max(soil.kphi_prime, 1e-3)), soil.phi_deg, math.log(soil.K_m),
                       0.0, 0.0, k0] + [0.0] * (self.dim_x - DIM_X))
        sA = max(p.amplitude_prior_rel_std * A0, p.amplitude_floor_Pa)
        P0 = np.diag([p.kphi_prior_rel_std ** 2, p.phi_prior_std_deg ** 2, p.K_prior_rel_std ** 2,
                      sA ** 2, sA ** 2, (p.wavenumber_prior_rel_std * k0) ** 2]
                     + list(self._bias_scale() ** 2))
        points = MerweScaledSigmaPoints(self.dim_x, alpha=p.alpha, beta=p.beta, kappa=p.kappa)
        ukf = _BatchUKF(self.dim_x, 3, self._dt_nominal, hx=None, fx=None, points=points,
                        fx_batch=self._fx_batch, hx_batch=self._hx_batch)
        ukf.x = x0
        ukf.P = P0
        ukf.R = self._R0.copy()
        self.ukf = ukf
        self._x_prior0 = x0.copy()
        self._P_prior0 = P0.copy()
        self._faded = 0
        self._last_t: float | None = None
        self._last_v = 0.0
        self._X = 0.0                     # terrain distance since the (re)start [m]
        self._acc = [0.0] * 10
        self._acc_n = 0
        self._slip_zi: list[float] | None = None    # state of the slip's processing filter
        self._gated = 0
        self._prev_block: tuple[float, float] | None = None   # (t, s) of the previous update
        self._slip_ref: float | None = None
        self._slip_min = math.inf
        self._slip_max = -math.inf
        self._nis_avg = 1.0
        self._r_scale = 1.0
        self._last_nis = float("nan")
        self._updates = 0
        self._last_block: dict | None = None
        self._estimate_cache: Estimate | None = None
        self.filter_error = None

    # -- per-sample path ----------------------------------------------------------------
    def update(self, s: Sample) -> UpdateResult:
        return self._ingest(*s)

    def _reject(self, why: str, key: str) -> UpdateResult:
        self.rejected[key] = self.rejected.get(key, 0) + 1
        self._last_reject_wall = time.monotonic()
        # before any accepted sample: +inf marks "pending", set to the next accepted stamp
        self._last_reject_data_t = self._last_t if self._last_t is not None else math.inf
        self._last_reject_reason = why
        return UpdateResult(False, why, False, False)

    def _ingest(self, t, z, dp, fz, tq, ang, ww, v) -> UpdateResult:
        total = t + z + dp + fz + tq + ang + ww + v
        if total - total != 0.0:            # NaN or inf anywhere (an inf makes inf - inf NaN)
            return self._reject("non-finite value in sample", "non-finite")
        reset = False
        last = self._last_t
        if last is not None and t <= last:
            if last - t > self.params.reset_jump_s:
                # the stamps jumped back: a bag restarted or the source was reset
                keep = dict(self.rejected)
                self.reset()
                self.rejected = keep
                self.resets += 1
                reset = True
                last = None
            else:
                return self._reject(f"out of order (stamp {t:.6f} s <= last {last:.6f} s)",
                                    "out of order")
        wr = ww * self._r
        if not wr > 1e-9:
            return self._reject("wheel not turning: slip undefined (Eq. 3.17)", "wheel stopped")
        if not 0.0 < z < self._zmax:
            return self._reject(f"sinkage {z:.4g} m outside the model's domain", "sinkage domain")
        self._last_sample_wall = time.monotonic()
        if last is not None:
            gap = t - last
            if gap > self.params.reset_jump_s:
                # data gap: close the block; the ripple phase is lost -> re-open it
                self._flush_acc()
                self._X += v * gap
                self._reopen_oscillation(full_wavenumber=False, phase_only=True)
            else:
                self._X += 0.5 * (v + self._last_v) * gap
        self._last_t = t
        self._last_v = v
        if self._last_reject_data_t == math.inf:
            self._last_reject_data_t = t
        a = self._acc
        if self._acc_n == 0:
            self._t0_block = t
        a[0] += t - self._t0_block; a[1] += z; a[2] += dp; a[3] += fz; a[4] += tq
        a[5] += ang; a[6] += ww; a[7] += v; a[8] += self._X
        a[9] += self._processed_slip((wr - v) / wr)
        self._acc_n += 1
        if self._acc_n >= self.block_n:
            return UpdateResult(True, None, reset, self._process_block())
        return UpdateResult(True, None, reset, False)

    def _processed_slip(self, slip: float) -> float:
        """Slip passed through the data's declared low-pass (the forces saw that slip).

        The speeds are published raw while the forces went through the Butterworth: to first
        order Butter(F(slip(t))) = F(Butter(slip(t))), so h(x) uses the filtered slip.
        Direct form II transposed, O(1) per sample, started at steady state.
        """
        pr = self._proc
        if not pr.filtered:
            return slip
        zi = self._slip_zi
        b, a = pr.b_df, pr.a_df
        if zi is None:
            zi = self._slip_zi = [float(v) * slip for v in pr.zi_unit]
        y = b[0] * slip + zi[0]
        n = len(zi)
        for k in range(n - 1):
            zi[k] = b[k + 1] * slip + zi[k + 1] - a[k + 1] * y
        zi[n - 1] = b[n] * slip - a[n] * y
        return y

    def _flush_acc(self) -> None:
        self._acc = [0.0] * 10
        self._acc_n = 0

    # -- filter step ----------------------------------------------------------------------
    def _process_block(self) -> bool:
        n = self._acc_n
        a = [v / n for v in self._acc]
        self._flush_acc()
        t, z, dp, fz, tq, ang, ww, v, X, slip = a
        t += self._t0_block
        r = self._cfg.wheel.radius_m
        if not -0.5 < slip < 0.999:
            self.rejected["slip range"] = self.rejected.get("slip range", 0) + 1
            return False
        s = ang if self.grouser else X
        rate = ww if self.grouser else v        # ds/dt
        self._slip_min = min(self._slip_min, slip)
        self._slip_max = max(self._slip_max, slip)
        if self._slip_ref is None:
            self._slip_ref = slip
        elif abs(slip - self._slip_ref) > self.params.slip_change_threshold:
            self._slip_ref = slip
            self._reopen_oscillation(full_wavenumber=True)
            if self.params.reopen_bias_on_slip_change:
                self._reopen_bias()
        ukf = self.ukf
        geo = _Geometry(z, slip, self._cfg, self.params.quadrature_nodes)
        try:
            if self._prev_block is not None:
                dt = max(t - self._prev_block[0], 1e-6)
                ds = s - self._prev_block[1]
                ukf.Q = self._Q(dt)
                ukf.predict(dt=dt, ds=ds)
            else:
                ukf.sigmas_f = ukf.points_fn.sigma_points(ukf.x, ukf.P)
                ukf.x_prior = ukf.x.copy()
                ukf.P_prior = ukf.P.copy()
            meas = np.array([dp, fz, tq])
            R = self._R0 * self._r_scale
            nis, gated = ukf.update_batch(meas, R, self.params.nis_gate, geo=geo, rate=rate,
                                          angle=ang)
            self._gated += gated
            if not (np.all(np.isfinite(ukf.x)) and np.all(np.isfinite(ukf.P))):
                raise np.linalg.LinAlgError("non-finite state or covariance")
            if max(ukf.x[I_KPHI], ukf.x[I_K]) > 700.0:      # exp() of the log states overflows
                raise np.linalg.LinAlgError("ln k'phi or ln K diverged")
            ukf.P = 0.5 * (ukf.P + ukf.P.T)
        except (np.linalg.LinAlgError, ValueError, FloatingPointError, ArithmeticError) as exc:
            self.resets += 1
            keep = self.rejected
            self.reset()
            self.rejected = keep
            self.filter_error = f"filter reset after numerical failure ({exc})"
            return False
        # running NIS (per channel) and adaptive measurement-noise scale
        self._last_nis = nis
        alpha = min(1.0, self._dt_nominal / self.params.nis_time_constant_s)
        self._nis_avg += alpha * (nis / 3.0 - self._nis_avg)
        p = self.params
        if p.adaptive_noise:
            self._r_scale = max(1.0, min(p.max_noise_inflation,
                                         self._r_scale * (1.0 + alpha * (self._nis_avg - 1.0))))
            if self._nis_avg < 1.0:
                self._r_scale = max(1.0, self._r_scale * (1.0 - alpha * 0.5))
        if self._nis_avg > p.reopen_nis:
            self._fade_soil(1.0 + alpha * (self._nis_avg - 1.0))
        self._prev_block = (t, s)
        self._updates += 1
        raw_slip = (ww * r - v) / (ww * r)
        self._last_block = {"t": t, "z": z, "slip": slip, "raw_slip": raw_slip, "s": s,
                            "rate": rate, "ww": ww,
                            "meas": (dp, fz, tq), "geo": geo, "angle": ang}
        self._estimate_cache = None
        return True

    def _fade_soil(self, factor: float) -> None:
        """Persistent large innovations (the soil changed under the wheel, an effect the model
        lacks): widen the soil and offset variances by ``factor`` (correlations kept, capped
        at the prior) so the filter can follow instead of going deaf."""
        P = self.ukf.P
        idx = [I_KPHI, I_PHI, I_K] + list(range(DIM_X, self.dim_x))
        cap = np.diag(self._P_prior0)
        f = np.ones(self.dim_x)
        for i in idx:
            f[i] = math.sqrt(min(factor, max(cap[i] / max(P[i, i], 1e-300), 1.0)))
        self.ukf.P = P * np.outer(f, f)
        self._faded += 1

    def _Q(self, dt: float) -> np.ndarray:
        p = self.params
        qa = p.q_amplitude_rel * self._A_scale
        return np.diag([p.q_kphi_rel ** 2, p.q_phi_deg ** 2, p.q_K_rel ** 2, qa ** 2, qa ** 2,
                        (p.q_wavenumber_rel * self._k_prior) ** 2]
                       + list((self._bias_scale() * p.q_bias_rel) ** 2)) * dt

    def _bias_scale(self) -> np.ndarray:
        """Prior std of the model-error offset states (DP, Fz, T): bias_rel * (W, W, W r)."""
        if self.dim_x == DIM_X:
            return np.zeros(0)
        W, r = self._cfg.rig.normal_load_N, self._cfg.wheel.radius_m
        return self.params.bias_rel * W * np.array([1.0, 1.0, r])

    def _reopen_oscillation(self, full_wavenumber: bool, phase_only: bool = False) -> None:
        """Operating point changed (slip, load, gap): widen the ripple states' covariance."""
        ukf = self.ukf
        if ukf is None:
            return
        p = self.params
        slip = self._slip_ref if self._slip_ref is not None else self._cfg.run.slip
        A0, k0 = self._prior_oscillation(slip)
        self._A_scale = A0
        if not phase_only:
            x = ukf.x
            est_soil = replace(self._cfg.soil, kphi_prime=float(math.exp(x[I_KPHI])),
                               phi_deg=float(np.clip(x[I_PHI], 1.0, 60.0)),
                               K_m=float(math.exp(x[I_K])))
            z = self._last_block["z"] if self._last_block is not None else None
            self._update_shape(z, slip, est_soil)
        sA = max(p.amplitude_prior_rel_std * A0, p.amplitude_floor_Pa)
        P = ukf.P.copy()
        idx = [I_P1, I_P2] + ([I_WN] if full_wavenumber else [])
        if phase_only:
            amp = math.hypot(ukf.x[I_P1], ukf.x[I_P2])
            sA = max(sA * 0.5, amp)
        for i in idx:
            P[i, :] = 0.0
            P[:, i] = 0.0
        P[I_P1, I_P1] = P[I_P2, I_P2] = sA ** 2
        if full_wavenumber:
            if not self.grouser:
                # keep the estimated wavenumber relative to the declared slip law
                ukf.x[I_WN] *= k0 / self._k_prior if self._k_prior > 0 else 1.0
            self._k_prior = k0
            P[I_WN, I_WN] = (p.wavenumber_prior_rel_std * k0) ** 2
        if not phase_only:
            ukf.x[I_P1] *= 0.5
            ukf.x[I_P2] *= 0.5
        ukf.P = P
        self._estimate_cache = None

    # -- model functions (batched over sigma points) -------------------------------------------
    @staticmethod
    def _fx_batch(sig, dt, ds=0.0):
        out = sig.copy()
        d = sig[:, I_WN] * ds
        c, s = np.cos(d), np.sin(d)
        p1, p2 = sig[:, I_P1], sig[:, I_P2]
        out[:, I_P1] = p1 * c + p2 * s
        out[:, I_P2] = p2 * c - p1 * s
        return out

    def _hx_batch(self, sig, geo, rate, angle=0.0):
        kphi = np.exp(sig[:, I_KPHI])
        tanphi = np.tan(np.radians(np.clip(sig[:, I_PHI], 1.0, 60.0)))
        K = np.exp(np.clip(sig[:, I_K], -12.0, 2.0))
        f0x, f0z, t0, gx, gz, gt = batch_force_parts(geo, self._cfg, kphi, tanphi, K)
        if self.params.ripple_gains_at_mean:
            # the ripple's gains G at the state mean (row 0: filterpy's sigma point 0 is the
            # mean, and single-row calls pass the mean): the oscillation informs A, omega and
            # Phi but not the soil, whose ripple information is of the size of the empirical
            # dynamic term's own approximations
            gx = np.full_like(gx, gx[0]); gz = np.full_like(gz, gz[0]); gt = np.full_like(gt, gt[0])
        c = sig[:, I_P2] + 1j * sig[:, I_P1]           # A e^{i theta}
        m, alpha = self._shape
        if len(m) == 1:
            H = self._proc.response(sig[:, I_WN] * rate)
            dpf = (H * c).imag
        else:
            # dp = A a(angle) sin(theta), a = sum_m alpha_m e^{i m n_g angle}: each term at
            # its own frequency (m n_g + k) omega_w through the processing response
            ng = self._cfg.wheel.grouser_count
            H = self._proc.response((m[None, :] * ng + sig[:, I_WN][:, None]) * rate)
            rot = alpha * np.exp(1j * m * ng * angle)
            dpf = (c * (H @ rot)).imag
        out = np.column_stack([f0x + dpf * gx, f0z + dpf * gz, t0 + dpf * gt])
        if sig.shape[1] > DIM_X:
            out += sig[:, I_BIAS]
        return out

    def _update_shape(self, z: float | None, slip: float, soil=None) -> None:
        """Fourier coefficients of the grouser amplitude's modulation a(angle) = A(angle)/A.

        The declared grouser model (Eqs. 5.3-5.8) makes A depend on the wheel angle (the
        passive stress of the grousers in contact, period 2 pi / n_g), so
        A(angle) sin(n_g angle + Phi) has a DC part and harmonics besides the fundamental.
        Its normalised shape, from the declared model at the current sinkage, slip and soil
        estimate, is built into h(x), so that the filter's A is the mean amplitude and the
        DC part does not bias the soil.  Smooth wheel (or k'g = 0): a = 1.
        """
        cfg = self._cfg
        d = cfg.dynamic
        self._shape = (np.array([0.0]), np.array([1.0 + 0j]))
        if not (self.grouser and d.kg_prime > 0 and self.params.grouser_shape_harmonics > 0):
            return
        from terra_ros.core.testbed import static_sinkage
        use = cfg if soil is None else replace(cfg, soil=soil)
        use = replace(use, dynamic=replace(d, enabled=True))
        try:
            zz = static_sinkage(use, slip=slip) if z is None else z
            ng = cfg.wheel.grouser_count
            npts = 128
            ang = np.arange(npts) * (2 * np.pi / ng) / npts
            a = np.asarray(model.dynamic_amplitude(zz, ang, use, slip), float)
        except Exception:
            return
        if not (np.all(np.isfinite(a)) and a.mean() > 0):
            return
        a = a / a.mean()
        M = self.params.grouser_shape_harmonics
        m = np.arange(-M, M + 1, dtype=float)
        alpha = np.array([np.mean(a * np.exp(-1j * mm * ng * ang)) for mm in m])
        self._shape = (m, alpha)

        # -- outputs ------------------------------------------------------------------------------
    def _far_from_prior(self) -> str:
        """The data pull a state beyond ``mismatch_sigma`` prior stds: the model does not
        describe them (an offset the model-error allowance cannot absorb, or a soil far from
        its declared prior)."""
        p, x = self.params, self.ukf.x
        out = []
        if self.dim_x > DIM_X:
            scale = self._bias_scale()
            for name, unit, v, sc in zip(("drawbar pull", "normal force", "torque"),
                                         ("N", "N", "N m"), x[I_BIAS], scale):
                if abs(v) > p.mismatch_sigma * sc:
                    out.append(f"{name} offset {v:+.3g} {unit} beyond the model-error "
                               f"allowance ({p.mismatch_sigma:g} x {sc:.3g} {unit})")
        x0 = self._x_prior0
        for name, i, sd in (("kphi_prime", I_KPHI, p.kphi_prior_rel_std),
                            ("phi_deg", I_PHI, p.phi_prior_std_deg),
                            ("K_m", I_K, p.K_prior_rel_std)):
            if abs(x[i] - x0[i]) > p.mismatch_sigma * sd:
                out.append(f"{name} {abs(x[i] - x0[i]) / sd:.1f} prior stds from the declared prior")
        return "; ".join(out)

    def held(self) -> tuple[str, ...]:
        """Soil parameters the data has not informed: posterior std > ``held_fraction`` x prior.

        At a fixed slip phi and K are seen only through tan(phi) (1 - exp(-j/K)) (see
        :func:`observability`): the filter then keeps phi near its prior with a prior-sized
        std (K follows along the ridge) and reports it here until the slip has varied.
        """
        P, p = self.ukf.P, self.params
        out = []
        for name, i, prior in (("kphi_prime", I_KPHI, p.kphi_prior_rel_std),
                               ("phi_deg", I_PHI, p.phi_prior_std_deg),
                               ("K_m", I_K, p.K_prior_rel_std)):
            if math.sqrt(max(P[i, i], 0.0)) > p.held_fraction * prior:
                out.append(name)
        return tuple(out)

    def estimate(self) -> Estimate | None:
        if self._last_block is None:
            return None
        if self._estimate_cache is not None:
            return self._estimate_cache
        x, P = self.ukf.x, self.ukf.P
        b = self._last_block
        sd = np.sqrt(np.maximum(np.diag(P), 0.0))
        vals: dict[str, tuple[float, float]] = {}
        p = self.params
        kphi = math.exp(x[I_KPHI]); K = math.exp(x[I_K])
        s_kphi, s_phi, s_K = sd[I_KPHI], sd[I_PHI], sd[I_K]
        vals["kphi_prime"] = (kphi, kphi * math.hypot(s_kphi, p.kphi_std_floor_rel))
        vals["phi_deg"] = (float(x[I_PHI]), float(math.hypot(s_phi, p.phi_std_floor_deg)))
        vals["K_m"] = (K, K * math.hypot(s_K, p.K_std_floor_rel))
        p1, p2 = float(x[I_P1]), float(x[I_P2])
        A = math.hypot(p1, p2)
        Pp = P[np.ix_([I_P1, I_P2], [I_P1, I_P2])]
        if A > 0:
            g = np.array([p1, p2]) / A
            sA = math.sqrt(max(float(g @ Pp @ g), 0.0))
        else:
            sA = math.sqrt(max(np.trace(Pp) / 2, 0.0))
        vals["amplitude_Pa"] = (A, math.hypot(sA, p.amplitude_std_floor_rel * A))
        rate = b["rate"]
        om = float(x[I_WN] * rate)
        vals["omega_rad_s"] = (om, math.hypot(float(sd[I_WN] * abs(rate)), p.omega_std_floor_rel * om))
        # phase Phi: theta = k s + Phi (grouser: s = wheel angle; smooth: s = X from the start)
        th = math.atan2(p1, p2)
        sref = b["s"]
        phase = th - x[I_WN] * sref
        phase = (phase + math.pi) % (2 * math.pi) - math.pi
        idx = [I_P1, I_P2, I_WN]
        A2 = max(A * A, 1e-300)
        g = np.array([p2 / A2, -p1 / A2, -sref])
        sph = math.sqrt(max(float(g @ P[np.ix_(idx, idx)] @ g), 0.0))
        vals["phase_rad"] = (float(phase), min(sph, math.pi / math.sqrt(3)))
        vals["wavenumber"] = (float(x[I_WN]), float(sd[I_WN]))
        # slip as the forces saw it (through the data filter); its std: a 1e-4 resolution
        # floor and the lag behind the raw speeds during a slip change
        vals["slip"] = (float(b["slip"]), math.hypot(1e-4, b["slip"] - b["raw_slip"]))
        # predictions at the posterior mean
        h = self._hx_batch(x[None, :], b["geo"], rate, b["angle"])[0]
        meas = b["meas"]
        pred = {"sinkage_m": float(b["z"])}
        pred.update({ch: float(h[i]) for i, ch in enumerate(MEAS_CHANNELS)})
        res = {"sinkage_m": 0.0}
        res.update({ch: float(meas[i] - h[i]) for i, ch in enumerate(MEAS_CHANNELS)})
        est = Estimate(float(b["t"]), vals, pred, res, self.held(), self._last_nis)
        self._estimate_cache = est
        return est

    def health(self, now: float | None = None) -> tuple[str, str]:
        """('OK'|'WARN'|'ERROR', reason).  ``now``: time.monotonic() seconds (default: now)."""
        now = time.monotonic() if now is None else now
        p = self.params
        if self.filter_error and self._updates == 0:
            return "ERROR", self.filter_error
        if self._last_sample_wall is None:
            if self.rejected:
                counts = ", ".join(f"{k}: {v}" for k, v in sorted(self.rejected.items()))
                return "WARN", (f"no data yet; rejected samples ({counts}); "
                                f"last: {self._last_reject_reason}")
            return "WARN", "no data yet"
        silent = now - self._last_sample_wall
        if silent > p.silence_s:
            return "WARN", f"no data for {silent:.1f} s"
        if self._updates == 0:
            return "WARN", "collecting first samples"
        P = self.ukf.P
        if not np.all(np.isfinite(P)):
            return "ERROR", "covariance is not finite"
        # rejections are "recent" for rejected_warn_window_s of data after them
        lr = self._last_reject_data_t
        if lr == math.inf or (lr > -math.inf and self._last_t is not None
                              and self._last_t - lr < p.rejected_warn_window_s):
            counts = ", ".join(f"{k}: {v}" for k, v in sorted(self.rejected.items()))
            return "WARN", f"rejected samples ({counts}); last: {self._last_reject_reason}"
        if self._nis_avg > p.nis_warn:
            return "WARN", f"innovations too large (running NIS/channel {self._nis_avg:.1f})"
        far = self._far_from_prior()
        if far:
            return "WARN", f"model mismatch: {far}"
        if self._r_scale > p.noise_inflation_warn:
            return "WARN", (f"model mismatch: measurement noise inflated x{self._r_scale:.0f} "
                            f"to match the innovations")
        held = self.held()
        note = ""
        if held:
            note = (f"; {', '.join(held)} held near prior (not separable at the slips seen,"
                    f" slip span {self._slip_max - self._slip_min:.2f})")
        gated = f", {self._gated} down-weighted" if self._gated else ""
        return "OK", f"tracking ({self._updates} updates{gated}){note}"


# ---------------------------------------------------------------------------------------
# offline: whole arrays (SampleBlock, BagData, or a mapping of arrays)
# ---------------------------------------------------------------------------------------
_FIELDS = Sample._fields


def _get(arrays, name):
    if isinstance(arrays, Mapping):
        return np.asarray(arrays[name], float)
    return np.asarray(getattr(arrays, name), float)


def estimate_arrays(declared_cfg: TestbedConfig, arrays_like, params: EstimatorParams | None = None,
                    progress: Callable[[int, int], None] | None = None,
                    history_rate_Hz: float = 10.0):
    """Run the same :class:`OnlineEstimator` over whole arrays.

    Returns ``(final Estimate or None, history list of Estimate)``; the history holds one
    estimate per 1/``history_rate_Hz`` of data.  ``progress(done, total)`` is called now
    and then.
    """
    est = OnlineEstimator(declared_cfg, params)
    cols = [_get(arrays_like, f).tolist() for f in _FIELDS]
    n = len(cols[0])
    history: list[Estimate] = []
    next_t = -math.inf
    step = 1.0 / history_rate_Hz
    ingest = est._ingest
    chunk = max(1, n // 100)
    for i in range(n):
        r = ingest(cols[0][i], cols[1][i], cols[2][i], cols[3][i], cols[4][i], cols[5][i],
                   cols[6][i], cols[7][i])
        if r.reset:
            next_t = -math.inf
        if r.new_estimate:
            t = est._last_block["t"]
            if t >= next_t - 1e-9:
                history.append(est.estimate())
                next_t = next_t + step if t < next_t + step else t + step
        if progress is not None and (i % chunk == 0 or i == n - 1):
            progress(i + 1, n)
    return est.estimate(), history


def simulate_slip_sweep(cfg: TestbedConfig, slips, segment_s: float, seed: int | None = 0,
                        effects=()):
    """An identification run: the virtual testbed at each slip in turn for ``segment_s``.

    phi and K separate only when the slip varies (see :func:`observability`); this is the
    simulated counterpart of ``terra-ros record --slip-steps``.  Returns one SampleBlock.
    """
    from terra_ros.core.testbed import SampleBlock, VirtualTestbed

    tb = VirtualTestbed(cfg.with_overrides(slip=float(slips[0])), seed=seed, effects=effects)
    n = int(round(segment_s * cfg.run.sample_rate_Hz))
    parts = []
    for k, slip in enumerate(slips):
        if k:
            tb.set_slip(float(slip))
        parts.append(tb.advance(n))
    return SampleBlock.concatenate(parts)


# ---------------------------------------------------------------------------------------
# observability of the soil parameters at given slips
# ---------------------------------------------------------------------------------------
def observability(cfg: TestbedConfig, slips, params: EstimatorParams | None = None) -> dict:
    """Fisher information of (ln k'phi, phi, ln K) from the mean forces at the given slips.

    For each slip the static sinkage of the declared load is found, and the Jacobian of
    (DP, Fz, T) and of the unit-pressure gains w.r.t. the soil parameters is taken by
    central differences, weighted by the filter's per-update noise.  Returns the condition
    number of the (scaled) information matrix and the phi-K posterior correlation from it.
    """
    from terra_ros.core.testbed import static_sinkage

    p = params or EstimatorParams()
    soil = cfg.soil
    x0 = np.array([math.log(soil.kphi_prime), soil.phi_deg, math.log(soil.K_m)])
    steps = np.array([0.01, 0.05, 0.01])
    sig = OnlineEstimator._noise_std(cfg, p)
    info = np.zeros((3, 3))
    for slip in np.atleast_1d(slips):
        z = static_sinkage(cfg, slip=float(slip))
        geo = _Geometry(z, float(slip), cfg, p.quadrature_nodes)
        J = np.zeros((6, 3))
        for k in range(3):
            xs = np.array([x0, x0])
            xs[0, k] += steps[k]
            xs[1, k] -= steps[k]
            out = np.array(batch_force_parts(geo, cfg, np.exp(xs[:, 0]), np.tan(np.radians(xs[:, 1])),
                                             np.exp(xs[:, 2])))
            J[:, k] = (out[:, 0] - out[:, 1]) / (2 * steps[k])
        # mean forces weighted by the floor noise; gains weighted by a 500 Pa ripple
        W = np.concatenate([1.0 / sig, 500.0 / sig])
        Jw = J * W[:, None]
        info += Jw.T @ Jw
    d = np.sqrt(np.diag(info))
    scaled = info / np.outer(d, d)
    cov = np.linalg.pinv(info)
    sd = np.sqrt(np.diag(cov))
    corr = cov / np.outer(sd, sd)
    return {"slips": [float(s) for s in np.atleast_1d(slips)],
            "condition_number": float(np.linalg.cond(scaled)),
            "corr_phi_K": float(corr[1, 2]),
            "std_ln_kphi": float(sd[0]), "std_phi_deg": float(sd[1]), "std_ln_K": float(sd[2])}
