"""Least-squares fitting of the declared model (and of candidate effects) to a run.

Everything is a *parameter family*: a few numbers that either change the declared
configuration (:class:`BaseFamily`: the poorly known soil constants k'phi, phi, K, the rear
ratio eta and, when the declared model has it, the oscillation term's amplitude factor and
phase) or add an effect from :mod:`terra_ros.core.effects` to the virtual testbed.  A
prediction is one run of :class:`~terra_ros.core.testbed.VirtualTestbed` (noise-free) passed
through the declared data filter (Eq. 2.4), so residuals compare like with like.

Fits are Gauss-Newton steps with finite-difference columns from whole simulations
(a 20 s run takes ~0.1-0.3 s).  Each channel's rows are weighted by its noise level and
counted as its *effective* number of independent samples, both taken from the declared
model's own residual (its RMS and :func:`.data.independent_fraction` of its spectrum),
never from a declared filter: an undeclared filter cannot inflate the evidence.  The soil
is regularised by the declared ``soil_prior`` with the estimator's prior widths (MAP), and
the phi-K ridge is reported as such (:func:`soil_posterior`).
"""
from __future__ import annotations

import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np

from .. import model as tm
from ..samples import CHANNELS
from ..testbed import SimulationError, VirtualTestbed, static_sinkage
from .data import RunData, apply_filter, independent_fraction


class Family:
    """A block of parameters; subclasses map theta to a config change and/or effects."""

    name = "family"
    kind = "base"
    labels: tuple = ()
    evidence = ""
    holdout_refit = False          # stochastic: the realisation is re-estimated on held-out

    def __init__(self):
        self.theta0 = np.zeros(len(self.labels))
        self.step = np.ones(len(self.labels))
        self.prior_sigma = None    # None: no prior rows

    def configure(self, cfg, theta):
        return cfg

    def effects(self, theta) -> list:
        return []

    @property
    def n_params(self) -> int:
        return len(self.labels)

    def describe(self, theta, data: RunData) -> dict:
        return {"name": self.name, "kind": self.kind, "frequency_rad_s": None,
                "parameters": dict(zip(self.labels, map(float, theta))), "evidence": self.evidence}


class BaseFamily(Family):
    """The declared model's poorly known constants: log k'phi, phi [deg], log K, eta, and
    (alpha, beta) = a (cos dPhi, sin dPhi) on the declared oscillation term (Eq. 4.17/5.9:
    k'a and k'g scaled by a, phase shifted by dPhi)."""

    name = "declared_model"
    kind = "base"

    def __init__(self, declared, dynamic: bool):
        self.dynamic = dynamic
        self.labels = ("log_kphi_prime", "phi_deg", "log_K_m", "eta") + (
            ("osc_alpha", "osc_beta") if dynamic else ())
        s, c = declared.soil, declared.contact
        th = [math.log(max(s.kphi_prime, 1e-3)), s.phi_deg, math.log(s.K_m), c.eta]
        st = [0.03, 0.5, 0.05, 0.02]
        # the estimator's prior widths around the declared soil_prior (one prior, two users)
        from ..estimator import EstimatorParams
        ep = EstimatorParams()
        sg = [ep.kphi_prior_rel_std, ep.phi_prior_std_deg, ep.K_prior_rel_std, 0.4]
        if dynamic:
            th += [1.0, 0.0]
            st += [0.1, 0.1]
            sg += [np.inf, np.inf]
        self.theta0 = np.array(th, float)
        self.prior_mean = self.theta0.copy()
        self.step = np.array(st, float)
        self.prior_sigma = np.array(sg, float)

    @staticmethod
    def clip(theta):
        t = np.array(theta, float)
        t[0] = np.clip(t[0], math.log(1.0), math.log(5000.0))
        t[1] = np.clip(t[1], 10.0, 50.0)
        t[2] = np.clip(t[2], math.log(5e-4), math.log(0.3))
        t[3] = np.clip(t[3], 0.2, 3.0)
        return t

    def configure(self, cfg, theta):
        t = self.clip(theta)
        soil = replace(cfg.soil, kphi_prime=math.exp(t[0]), phi_deg=float(t[1]),
                       K_m=math.exp(t[2]))
        cfg = replace(cfg, soil=soil, contact=replace(cfg.contact, eta=float(t[3])))
        if self.dynamic:
            a = math.hypot(t[4], t[5])
            dphi = math.atan2(t[5], t[4])
            d = cfg.dynamic
            cfg = replace(cfg, dynamic=replace(d, ka_prime=d.ka_prime * a, kg_prime=d.kg_prime * a,
                                               phase_rad=d.phase_rad + dphi))
        return cfg

    def soil_summary(self, theta) -> dict:
        t = self.clip(theta)
        out = {"kphi_prime": math.exp(t[0]), "phi_deg": float(t[1]), "K_m": math.exp(t[2]),
               "eta": float(t[3])}
        if self.dynamic:
            out["oscillation_amplitude_factor"] = math.hypot(t[4], t[5])
            out["oscillation_phase_shift_rad"] = math.atan2(t[5], t[4])
        return out


#: simulations run side by side by Evaluator.predict_many (the testbed's compiled loop and
#: numpy release the GIL); TERRA_ROS_ANALYSIS_THREADS overrides, 1 runs them one by one
THREADS_ENV = "TERRA_ROS_ANALYSIS_THREADS"


def simulation_threads() -> int:
    raw = os.environ.get(THREADS_ENV, "").strip()
    if raw:
        try:
            n = int(raw)
        except ValueError:
            raise ValueError(f"{THREADS_ENV} must be a whole number (got {raw!r})") from None
        return max(1, n)
    return max(1, min(2, os.cpu_count() or 1))


class Evaluator:
    """Runs predictions for a :class:`RunData`; holds the train/held-out split and weights."""

    def __init__(self, data: RunData, settle_s: float = 1.0, holdout: float = 0.4,
                 progress=None):
        self.data = data
        self.settle_s = float(settle_s)
        self.cfg0 = data.model_config()
        t = data.t_s - data.t_s[0]
        if not 0.1 <= holdout <= 0.8:
            raise ValueError(f"holdout fraction must be in [0.1, 0.8] (got {holdout})")
        usable = t >= settle_s
        if usable.sum() < 200:
            raise ValueError("the run is too short for the settling time")
        t_use = t[usable]
        self.split_s = float(t_use[0] + (1 - holdout) * (t_use[-1] - t_use[0]))
        self.used = usable
        self.train = usable & (t < self.split_s)
        self.test = usable & (t >= self.split_s)
        self.t_rel = t
        self.meas = data.channels
        # until the declared model has been fitted: the measured channels' own spread and
        # spectra; then :meth:`set_noise_from` takes both from the residual
        self.sigma = {ch: max(float(np.std(data.channels[ch][usable])), 1e-12) for ch in CHANNELS}
        self.independence = {ch: independent_fraction(data.channels[ch][usable]) for ch in CHANNELS}
        self.progress = progress or (lambda msg: None)
        self.n_sims = 0
        self._count_lock = threading.Lock()
        self._pool = None

    def set_noise_from(self, pred) -> None:
        """Noise level and effective-sample share per channel from the residual of ``pred``
        on the usable part (held fixed afterwards, so every candidate is scored alike)."""
        res = self.residuals(pred)
        for ch in CHANNELS:
            r = res[ch][self.used]
            self.sigma[ch] = max(float(np.sqrt(np.mean(r * r))), 1e-12)
            self.independence[ch] = independent_fraction(r)

    def n_eff(self, mask, ch: str | None = None) -> float:
        """Effective independent samples of ``mask`` (one channel, or the channels' mean)."""
        n = int(np.sum(mask))
        if ch is not None:
            return max(2.0, n * self.independence[ch])
        return max(2.0, n * float(np.mean([self.independence[c] for c in CHANNELS])))

    @property
    def n_eff_train(self) -> float:
        return self.n_eff(self.train)

    @property
    def n_eff_test(self) -> float:
        return self.n_eff(self.test)

    # -- predictions ---------------------------------------------------------------------------
    def predict(self, families, thetas) -> dict | None:
        cfg = self.cfg0
        effects = []
        for fam, th in zip(families, thetas):
            cfg = fam.configure(cfg, th)
            effects += fam.effects(th)
        with self._count_lock:
            self.n_sims += 1
        k = self.data.decimation
        try:
            tb = VirtualTestbed(cfg, seed=None, effects=effects)
            # the run starts where the data start: the grouser phase is the measured angle
            tb.wheel_angle = float(self.data.wheel_angle_rad[0])
            blk = tb.advance(self.data.n * k)
        except (SimulationError, tm.ModelError, ValueError):
            return None
        out = {}
        for ch in CHANNELS:
            x = np.asarray(getattr(blk, ch), float)
            out[ch] = (apply_filter(cfg, x) if self.data.filtered else x)[::k]
        if not all(np.all(np.isfinite(v)) for v in out.values()):
            return None
        return out

    def predict_many(self, families, thetas_list) -> list:
        """``predict`` for several parameter sets, in threads (same results as one by one:
        each simulation is independent and deterministic)."""
        n_thr = simulation_threads()
        if n_thr == 1 or len(thetas_list) < 2:
            return [self.predict(families, th) for th in thetas_list]
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=n_thr)
        return list(self._pool.map(lambda th: self.predict(families, th), thetas_list))

    def residuals(self, pred) -> dict:
        return {ch: self.meas[ch] - pred[ch] for ch in CHANNELS}

    # -- criteria --------------------------------------------------------------------------------
    def rms(self, pred, mask) -> dict:
        return {ch: float(np.sqrt(np.mean((self.meas[ch][mask] - pred[ch][mask]) ** 2)))
                for ch in CHANNELS}

    def criterion(self, pred, mask, k: int) -> float:
        """BIC-type score on ``mask``: sum_ch n_eff_ch ln(MSE_ch) + k ln(n_eff) (lower is
        better); n_eff_ch from each channel's own residual spectrum (:meth:`n_eff`)."""
        s = 0.0
        for ch in CHANNELS:
            mse = float(np.mean((self.meas[ch][mask] - pred[ch][mask]) ** 2))
            s += self.n_eff(mask, ch) * math.log(max(mse, 1e-300))
        return s + k * math.log(self.n_eff(mask))

    def weighted_cost(self, pred, mask) -> float:
        return sum(float(np.mean((self.meas[ch][mask] - pred[ch][mask]) ** 2)) / self.sigma[ch] ** 2
                   for ch in CHANNELS)

    # -- linear algebra helpers --------------------------------------------------------------------
    def stack(self, arrays: dict, mask, counted: bool = False) -> np.ndarray:
        """Channels on ``mask`` over their noise level; ``counted``: also times
        sqrt(n_eff/n), so that the rows weigh what their independent samples are worth."""
        if not counted:
            return np.concatenate([arrays[ch][mask] / self.sigma[ch] for ch in CHANNELS])
        return np.concatenate([arrays[ch][mask] * math.sqrt(self.independence[ch]) / self.sigma[ch]
                               for ch in CHANNELS])

    def columns(self, families, thetas, pred, which: list[int]) -> list[dict]:
        """Finite-difference columns d pred / d theta for the families with index in which."""
        # the forward-difference simulations of every plain family, side by side
        trials = []
        for fi in which:
            fam = families[fi]
            if getattr(fam, "make_columns", None) is None:
                for j in range(fam.n_params):
                    th = [t.copy() for t in thetas]
                    th[fi][j] += fam.step[j]
                    trials.append(th)
        forward = iter(self.predict_many(families, trials))
        cols = []
        for fi in which:
            fam = families[fi]
            custom = getattr(fam, "make_columns", None)
            if custom is not None:
                cols += custom(self, families, thetas, pred)
                continue
            for j in range(fam.n_params):
                h = fam.step[j]
                p = next(forward)
                if p is None:          # backward instead (the same arithmetic as before)
                    th = [t.copy() for t in thetas]
                    th[fi][j] += h
                    th[fi][j] -= 2 * h
                    h = -h
                    p = self.predict(families, th)
                if p is None:
                    cols.append({ch: np.zeros(self.data.n) for ch in CHANNELS})
                else:
                    cols.append({ch: (p[ch] - pred[ch]) / h for ch in CHANNELS})
        return cols

    def solve(self, families, thetas, pred, cols, free: list[int], mask, lam=1e-6):
        """One (damped) Gauss-Newton step for the parameters of families ``free``."""
        r = self.stack(self.residuals(pred), mask, counted=True)
        J = (np.column_stack([self.stack(c, mask, counted=True) for c in cols]) if cols
             else np.zeros((len(r), 0)))
        rows_J, rows_r = [J], [r]
        # priors (the soil_prior is a starting guess: weak Gaussian rows)
        p0 = 0
        for fi in free:
            fam = families[fi]
            if fam.prior_sigma is not None:
                for j in range(fam.n_params):
                    sg = fam.prior_sigma[j]
                    if np.isfinite(sg):
                        row = np.zeros(J.shape[1])
                        row[p0 + j] = 1.0 / sg
                        rows_J.append(row[None, :])
                        rows_r.append(np.array([-(thetas[fi][j] - fam.prior_mean[j]) / sg]))
            p0 += fam.n_params
        A = np.vstack(rows_J)
        b = np.concatenate(rows_r)
        scale = np.sqrt(np.sum(A * A, axis=0))
        scale[scale == 0] = 1.0
        As = A / scale
        M = As.T @ As + lam * np.eye(As.shape[1])
        delta = np.linalg.solve(M, As.T @ b) / scale
        out = []
        p0 = 0
        for fi in free:
            n = families[fi].n_params
            out.append(delta[p0:p0 + n])
            p0 += n
        return out

    def gauss_newton(self, families, thetas, free: list[int], mask, iters: int = 2,
                     pred=None):
        """Iterate Gauss-Newton with step halving on the weighted train cost."""
        thetas = [np.array(t, float) for t in thetas]
        pred = pred if pred is not None else self.predict(families, thetas)
        if pred is None:
            raise ValueError("the starting point does not simulate")
        cost = self.weighted_cost(pred, mask)
        for _ in range(iters):
            cols = self.columns(families, thetas, pred, free)
            deltas = self.solve(families, thetas, pred, cols, free, mask)
            accepted = False
            for frac in (1.0, 0.5, 0.25):
                trial = [t.copy() for t in thetas]
                for fi, d in zip(free, deltas):
                    trial[fi] = trial[fi] + frac * d
                p = self.predict(families, trial)
                if p is not None:
                    c = self.weighted_cost(p, mask)
                    if c < cost:
                        thetas, pred, cost, accepted = trial, p, c, True
                        break
            if not accepted:
                break
        return thetas, pred


# -------------------------------------------------------------------------------------------
# quasi-static start (Eqs. 4.9-4.11 at the static sinkage): fast, from the train means
# -------------------------------------------------------------------------------------------
def quasi_static_fit(ev: Evaluator, base: BaseFamily) -> np.ndarray:
    from scipy.optimize import least_squares

    m = ev.train
    means = {ch: float(np.mean(ev.meas[ch][m])) for ch in CHANNELS}
    cfg0 = ev.cfg0
    scale = {"sinkage_m": 0.01 * abs(means["sinkage_m"]) + 1e-5,
             "drawbar_pull_N": 0.01 * abs(means["drawbar_pull_N"]) + 0.02,
             "torque_Nm": 0.01 * abs(means["torque_Nm"]) + 0.002}
    idx = [0, 1, 2, 3]
    th0 = base.theta0.copy()

    def fun(u):
        th = th0.copy()
        th[idx] = u
        cfg = base.configure(cfg0, th)
        try:
            z = static_sinkage(cfg)
            fp = tm.force_parts(z, cfg.run.slip, cfg.wheel, cfg.soil, cfg.contact)
        except Exception:
            return np.full(3 + len(idx), 1e3)
        res = [(z - means["sinkage_m"]) / scale["sinkage_m"],
               (float(fp.drawbar_pull_N[0]) - means["drawbar_pull_N"]) / scale["drawbar_pull_N"],
               (float(fp.torque_Nm[0]) - means["torque_Nm"]) / scale["torque_Nm"]]
        pri = (u - base.prior_mean[idx]) / base.prior_sigma[idx] * 0.3
        return np.concatenate([res, pri])

    lo = np.array([math.log(1.0), 10.0, math.log(5e-4), 0.2])
    hi = np.array([math.log(5000.0), 50.0, math.log(0.3), 3.0])
    u0 = np.clip(th0[idx], lo + 1e-9, hi - 1e-9)
    sol = least_squares(fun, u0, bounds=(lo, hi), diff_step=1e-3, max_nfev=200)
    th = th0.copy()
    th[idx] = sol.x
    return th


def fit_declared(ev: Evaluator) -> tuple[BaseFamily, np.ndarray, dict]:
    """Fit the declared model on the train part: quasi-static start, then Gauss-Newton on the
    simulated time series (soil constants + oscillation amplitude/phase if declared)."""
    dyn = bool(ev.data.declared.dynamic.enabled)
    base = BaseFamily(ev.data.declared, dyn)
    ev.progress("fitting the declared model (quasi-static start)")
    th = quasi_static_fit(ev, base)
    pred = ev.predict([base], [th])
    if pred is None:
        th = base.theta0.copy()
        pred = ev.predict([base], [th])
        if pred is None:
            raise ValueError("the declared model does not simulate at the measured operating point")
    ev.progress("fitting the declared model (Gauss-Newton on the time series)")
    thetas, pred = ev.gauss_newton([base], [th], [0], ev.train, iters=3, pred=pred)
    # MAP with honest weights: noise level and effective samples from this residual, then
    # two more steps (the prior now weighs against what the data are really worth)
    ev.set_noise_from(pred)
    thetas, pred = ev.gauss_newton([base], thetas, [0], ev.train, iters=2, pred=pred)
    ev.set_noise_from(pred)
    return base, thetas[0], pred


def soil_posterior(ev: Evaluator, base: BaseFamily, theta, pred) -> dict:
    """Posterior of the soil constants at the MAP (linearised): stds and the phi-K ridge.

    Covariance (J^T J + P)^-1 of (ln k'phi, phi, ln K, eta) from the train rows (weighted as
    in the fit) and the prior rows.  phi and K trade off along a ridge when only one slip is
    seen: their correlation is reported with the direction of the ridge and the combination
    the data do determine, instead of two confident numbers."""
    cols = ev.columns([base], [theta], pred, [0])[:4]
    J = np.column_stack([ev.stack(c, ev.train, counted=True) for c in cols])
    P = np.diag(1.0 / np.asarray(base.prior_sigma[:4], float) ** 2)
    try:
        cov = np.linalg.inv(J.T @ J + P)
    except np.linalg.LinAlgError:
        return {}
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    rho = float(cov[1, 2] / (sd[1] * sd[2])) if sd[1] > 0 and sd[2] > 0 else 0.0
    sub = cov[1:3, 1:3] / np.outer(base.prior_sigma[1:3], base.prior_sigma[1:3])
    w, v = np.linalg.eigh(sub)                 # in prior units: phi/sigma_phi, lnK/sigma_lnK
    det = v[:, 0] / np.asarray(base.prior_sigma[1:3])   # best-determined combination
    det = det / det[0] if abs(det[0]) > 1e-12 else det
    ridge = v[:, 1] * np.asarray(base.prior_sigma[1:3])  # direction of the ridge
    slope = float(ridge[1] / ridge[0]) if abs(ridge[0]) > 1e-12 else float("inf")
    t = base.clip(theta)
    held = sd[:3] / np.asarray(base.prior_sigma[:3])
    comb_val = float(t[1] + det[1] * t[2])
    comb_sd = float(math.sqrt(max(np.array([1.0, det[1]]) @ cov[1:3, 1:3] @ np.array([1.0, det[1]]), 0.0)))
    return {
        "kphi_prime_rel_std": float(sd[0]), "phi_deg_std": float(sd[1]),
        "K_rel_std": float(sd[2]), "eta_std": float(sd[3]),
        "posterior_over_prior_std": {"kphi_prime": float(held[0]), "phi_deg": float(held[1]),
                                     "K_m": float(held[2])},
        "phi_K_correlation": rho,
        "phi_K_ridge": bool(abs(rho) > 0.8),
        "ridge_direction": f"+1 deg of phi goes with K x {math.exp(slope):.3g}" if math.isfinite(slope)
                           else "K alone",
        "determined_combination": f"phi_deg {'+' if det[1] >= 0 else '-'} {abs(det[1]):.3g} ln(K/m) "
                                  f"= {comb_val:.4g} +- {comb_sd:.2g}",
    }
