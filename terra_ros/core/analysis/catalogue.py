"""The catalogue of candidate effects: physically motivated terms with few parameters,
each a :class:`~terra_ros.core.analysis.fitting.Family` over a class of
:mod:`terra_ros.core.effects`, and the rules by which the diagnosis points to them."""
from __future__ import annotations

import math

import numpy as np

from .. import effects as fx
from ..samples import CHANNELS
from .diagnose import T_SIGNIFICANT, Diagnosis
from .fitting import Family


def _ab(theta):
    a, b = float(theta[0]), float(theta[1])
    return math.hypot(a, b), math.atan2(b, a)


class GrowingRunout(fx.Effect):
    """Runout whose eccentricity vector drifts linearly through the run:
    (a + a' u) sin(h angle) + (b + b' u) cos(h angle), u = (t - t_c) / span.  The rim's
    offset need not hold still over a run (a hub working loose, soil caking on one side of
    the rim); a line's slowly varying amplitude and phase, to first order."""

    name = "wheel_runout"
    kind = "periodic"

    def __init__(self, a_m, b_m, da_m, db_m, harmonic: int, wheel_speed_rad_s: float,
                 t_centre_s: float, span_s: float):
        self.a, self.b, self.da, self.db = float(a_m), float(b_m), float(da_m), float(db_m)
        self.harmonic = int(harmonic)
        self.t_centre_s, self.span_s = float(t_centre_s), max(float(span_s), 1e-6)
        self.frequency_rad_s = self.harmonic * float(wheel_speed_rad_s)

    def sinkage_offset_m(self, t_s, x_m, wheel_angle_rad):
        u = (np.asarray(t_s, float) - self.t_centre_s) / self.span_s
        arg = self.harmonic * np.asarray(wheel_angle_rad, float)
        return (self.a + self.da * u) * np.sin(arg) + (self.b + self.db * u) * np.cos(arg)

    def parameters(self):
        return {"a_m": self.a, "b_m": self.b, "da_m": self.da, "db_m": self.db,
                "harmonic": self.harmonic}


class RunoutFamily(Family):
    """Wheel runout/eccentricity (h = 1) or ovality (h = 2): e sin(h angle + phase) added to
    the sinkage at which the soil forces act; (a, b) = e (cos phase, sin phase).

    Screened with a constant offset; the one kept is refitted both ways, constant and with
    the offset vector free to drift linearly over the run (:meth:`refit_family`,
    :class:`GrowingRunout`, 4 parameters), and the form with the better held-out criterion
    (each charged its own parameters) is the one confirmed (``refit_keeps_simple``).  A
    constant offset fitted to a drifting one leaves a line at h omega_w whose amplitude
    grows into the held-out part, and a density realisation re-estimated there buys that
    line back (issue 12: 32x10 runout bags); a drift fitted to a steady offset over three
    wheel turns extrapolates its own noise into the held-out part."""

    kind = "periodic"
    #: the screened (constant) form is refitted as well as the drifting one
    refit_keeps_simple = True

    def __init__(self, harmonic: int, wheel_speed: float, evidence: str = "",
                 drift_window_s=None):
        self.drifting = drift_window_s is not None
        self.labels = ("a_m", "b_m") + (("da_m", "db_m") if self.drifting else ())
        super().__init__()
        self.harmonic = harmonic
        self.wheel_speed = wheel_speed
        self.name = "wheel_runout" if harmonic == 1 else f"wheel_runout_h{harmonic}"
        self.step = np.full(len(self.labels), 1e-5)
        self.evidence = evidence
        self.key = f"runout{harmonic}"
        self.drift_window_s = drift_window_s
        #: (a, b), and their drifts over the run when they drift
        self.scored_params = len(self.labels)
        #: the window (start, end) [s] over which the drift is measured: the run's usable part
        self.window_s = None

    def _window(self):
        t0, t1 = self.drift_window_s
        return 0.5 * (t0 + t1), t1 - t0

    def effects(self, theta):
        if self.drifting:
            tc, span = self._window()
            return [GrowingRunout(*map(float, theta[:4]), self.harmonic, self.wheel_speed, tc, span)]
        e, ph = _ab(theta)
        return [fx.WheelRunout(e, ph, self.harmonic, self.wheel_speed)] if e > 0 else []

    def refit_family(self, theta):
        """The same runout with its offset vector drifting over the run too."""
        f = RunoutFamily(self.harmonic, self.wheel_speed, self.evidence, self.window_s)
        f.key = self.key
        return f, np.array([float(theta[0]), float(theta[1]), 0.0, 0.0])

    def describe(self, theta, data):
        e, ph = _ab(theta)
        p = {"offset_m": e, "phase_rad": ph, "harmonic": self.harmonic}
        if self.drifting:
            tc, span = self._window()
            e0, ph0 = _ab(np.asarray(theta[:2]) - 0.5 * np.asarray(theta[2:4]))
            e1, ph1 = _ab(np.asarray(theta[:2]) + 0.5 * np.asarray(theta[2:4]))
            p.update({"offset_at_s": tc, "offset_start_m": e0, "offset_end_m": e1,
                      "phase_start_rad": ph0, "phase_end_rad": ph1,
                      "drift_window_s": [tc - 0.5 * span, tc + 0.5 * span]})
        return {"name": self.name, "kind": self.kind,
                "frequency_rad_s": self.harmonic * self.wheel_speed,
                "parameters": p, "evidence": self.evidence}


class PressureFamily(Family):
    """A periodic uniform pressure a sin(arg + phase) (the thesis' A sin() of Eq. 4.17 with a
    fitted amplitude): clock ``angle`` (arg = m * wheel angle), ``time`` (arg = omega t) or
    ``terrain`` (arg = kappa x)."""

    kind = "periodic"
    labels = ("a_Pa", "b_Pa")

    def __init__(self, name: str, frequency_rad_s: float, clock: str, *, multiple=None,
                 omega=None, wavenumber=None, evidence: str = "", law: str = ""):
        super().__init__()
        self.name = name
        self.frequency = float(frequency_rad_s)
        self.clock, self.multiple, self.omega, self.wavenumber = clock, multiple, omega, wavenumber
        self.step = np.array([20.0, 20.0])
        self.evidence = evidence
        self.law = law
        self.key = f"pressure:{clock}:{self.frequency:.3f}"

    def effects(self, theta):
        a, ph = _ab(theta)
        if a <= 0:
            return []
        return [fx.PeriodicPressure(a, ph, clock=self.clock, omega_rad_s=self.omega,
                                    multiple=self.multiple, wavenumber_rad_per_m=self.wavenumber,
                                    frequency_rad_s=self.frequency, name=self.name)]

    def describe(self, theta, data):
        a, ph = _ab(theta)
        p = {"amplitude_Pa": a, "phase_rad": ph, "clock": self.clock}
        if self.multiple is not None:
            p["multiple_of_wheel_angle"] = self.multiple
        if self.wavenumber is not None:
            p["wavenumber_rad_per_m"] = self.wavenumber
        if self.law:
            p["law"] = self.law
        return {"name": self.name, "kind": self.kind, "frequency_rad_s": self.frequency,
                "parameters": p, "evidence": self.evidence}


class TrendFamily(Family):
    """Progressive sinkage by excavation (thesis Sec. 6.4.1, future work 1): the soil below the
    wheel is removed at ``rate_m_s``."""

    name = "progressive_sinkage"
    kind = "trend"
    labels = ("rate_m_s",)
    key = "trend"
    #: the soil is milled away below the wheel, so the rig keeps sinking: a kept trend must
    #: cut the sinkage's held-out RMS by the materiality fraction itself
    acts_on = "sinkage_m"

    def __init__(self, evidence=""):
        super().__init__()
        self.step = np.array([2e-5])
        self.evidence = evidence

    def effects(self, theta):
        return [fx.ProgressiveSinkage(float(theta[0]))]

    def describe(self, theta, data):
        return {"name": self.name, "kind": self.kind, "frequency_rad_s": None,
                "parameters": {"rate_m_s": float(theta[0]),
                               "excavated_over_run_m": float(theta[0]) * data.duration_s},
                "evidence": self.evidence}


class SmoothSoilChange(fx.Effect):
    """A change of soil with a smooth transition of ``ramp_s``: the static stress scales by
    1 + (ratio - 1) L(t), L a logistic that is 10 % through at ``at_s`` and 90 % through at
    ``at_s + ramp_s`` (the boundary between the soils is not sharp, or the contact patch
    crosses it over a while; a sharp change is the limit ramp_s -> 0)."""

    name = "soil_change"
    kind = "step"

    #: 10-90 % rise of a logistic, in units of its scale: 2 ln 9
    RISE_PER_SCALE = 2.0 * math.log(9.0)

    def __init__(self, at_s: float, ratio: float, ramp_s: float):
        self.at_s, self.ratio, self.ramp_s = float(at_s), float(ratio), float(ramp_s)

    def stress_scale(self, t_s, x_m, wheel_angle_rad):
        t = np.asarray(t_s, float)
        w = max(self.ramp_s, 1e-6) / self.RISE_PER_SCALE
        u = 0.5 * (1.0 + np.tanh((t - self.at_s - 0.5 * self.ramp_s) / (2.0 * w)))
        return 1.0 + (self.ratio - 1.0) * u

    def parameters(self):
        return {"at_s": self.at_s, "ratio": self.ratio, "ramp_s": self.ramp_s}


class StepFamily(Family):
    """A change of soil starting at ``at_s`` (relative to the run start) over ``ramp_s``
    (:class:`SmoothSoilChange`): the static stress scales by 1 + d (sigma0 ~ gamma k'phi, so
    d is the relative change of gamma k'phi).

    Screened with the ratio alone at a grid of start times and ramps (the start and the ramp
    are counted as fitted parameters all the same, ``scored_params``); the one kept is
    refitted with all three free (:meth:`refit_family`), the start within the train part
    and the ramp up to half of it (``at_bounds_s``, ``max_ramp_s``), so that a slow change
    is explained by one step and leaves no level error on the held-out part."""

    name = "soil_change"
    kind = "step"
    key = "step"
    group = "step"
    #: ratio, start time and ramp: all three fitted (the latter two by the screening grid
    #: and the whole-simulation refit)
    scored_params = 3
    #: the sharpest ramp considered [s] (the contact patch's own crossing time is ~0.1 s)
    MIN_RAMP_S = 0.05
    #: the screening grid's ramps [s]: a sharp change (at five start times) and slow ones
    SHARP_RAMP_S = 0.2
    SLOW_RAMPS_S = (1.0, 2.0, 3.0)

    def __init__(self, at_s: float, evidence="", ramp_s: float = 0.2,
                 at_bounds_s=(0.0, math.inf), max_ramp_s: float = math.inf,
                 fit_shape: bool = False):
        self.fit_shape = bool(fit_shape)
        #: the start and the ramp are nonlinear: one more refit step when they are free
        self.extra_refit_iters = 1 if fit_shape else 0
        self.labels = ("ratio_minus_1",) + (("at_shift_s", "ln_ramp_factor") if fit_shape else ())
        super().__init__()
        self.at_s = float(at_s)
        self.ramp_s = float(ramp_s)
        self.at_bounds_s = (float(at_bounds_s[0]), float(at_bounds_s[1]))
        self.max_ramp_s = max(float(max_ramp_s), self.MIN_RAMP_S)
        self.step = np.array([0.02, 0.1, 0.1][:len(self.labels)])
        self.evidence = evidence

    def shape(self, theta) -> tuple[float, float]:
        """(start, ramp) [s] at ``theta``, within the bounds."""
        at, ramp = self.at_s, self.ramp_s
        if self.fit_shape:
            at += float(theta[1])
            ramp *= math.exp(float(np.clip(theta[2], -20.0, 20.0)))
        ramp = float(np.clip(ramp, self.MIN_RAMP_S, self.max_ramp_s))
        at = float(np.clip(at, *self.at_bounds_s))
        return at, ramp

    def effects(self, theta):
        at, ramp = self.shape(theta)
        return [SmoothSoilChange(at, 1.0 + float(theta[0]), ramp)]

    def refit_family(self, theta):
        """The same step with its start and ramp free too, and its parameters there."""
        f = StepFamily(self.at_s, self.evidence, self.ramp_s, self.at_bounds_s,
                       self.max_ramp_s, fit_shape=True)
        f.key = self.key
        return f, np.array([float(theta[0]), 0.0, 0.0])

    #: a soil change smaller than this is not material, whatever it does to the residual
    #: (a trend misfit buys a 0.4 % "step" otherwise)
    MIN_RATIO_CHANGE = 0.02

    def material(self, theta) -> bool:
        return abs(float(theta[0])) >= self.MIN_RATIO_CHANGE

    def describe(self, theta, data):
        at, ramp = self.shape(theta)
        return {"name": self.name, "kind": self.kind, "frequency_rad_s": None,
                "parameters": {"at_s": at, "at_stamp_s": at + float(data.t_s[0]),
                               "ratio": 1.0 + float(theta[0]), "ramp_s": ramp},
                "evidence": self.evidence}


class FrictionFamily(Family):
    """Friction/stiction in the vertical guide (``GuideFriction``, regularised Stribeck law),
    as the thesis suspects from Fig. 4.13 (flat sinkage while the normal force oscillates):
    Coulomb level F_c and break-away excess F_s - F_c."""

    name = "guide_friction"
    kind = "friction"
    labels = ("coulomb_N", "stiction_excess_N")
    key = "friction"
    #: far from linear: one more whole-simulation Gauss-Newton step in the refit
    extra_refit_iters = 1
    #: the guide acts on the wheel's vertical motion: a kept friction must cut the sinkage's
    #: held-out RMS by the materiality fraction itself (on a grouser wheel the forces'
    #: oscillation ratios are also what the declared term's shape error changes)
    acts_on = "sinkage_m"

    def __init__(self, load_N: float, evidence="", velocity_scale=2e-4):
        super().__init__()
        self.step = np.array([0.2, 0.2])
        self.evidence = evidence
        self.velocity_scale = velocity_scale
        W = load_N
        #: friction is far from linear at F_c = 0: linearise at a few levels instead
        self.start_points = [np.array([f * W, 0.5 * f * W]) for f in (0.01, 0.03, 0.1, 0.3)]

    def _levels(self, theta):
        fc = abs(float(theta[0]))
        return fc, fc + abs(float(theta[1]))

    def effects(self, theta):
        fc, fs = self._levels(theta)
        return [fx.GuideFriction(fc, fs, velocity_scale_m_s=self.velocity_scale)] if fs > 0 else []

    def describe(self, theta, data):
        fc, fs = self._levels(theta)
        return {"name": self.name, "kind": self.kind, "frequency_rad_s": None,
                "parameters": {"coulomb_N": fc, "stiction_N": fs,
                               "velocity_scale_m_s": self.velocity_scale},
                "evidence": self.evidence}


class StochasticFamily(Family):
    """Random terrain density variation: a latent stress factor s(t) = 1 + sum c_k hat_k(t)
    with knots every ``spacing_s`` (the correlation time L/V).  A realisation cannot be
    forecast, so on held-out data the knot values there are re-estimated from the held-out
    samples themselves (all four channels through the model's own response to a density
    change) and every such value counts as a parameter in the criterion: the effect is kept
    only when one common density signal explains the channels together well enough to pay
    for its parameters."""

    name = "terrain_density_variation"
    kind = "stochastic"
    holdout_refit = True
    key = "stochastic"
    group = "stochastic"

    def __init__(self, data, t_start: float, spacing_s: float, split_s: float, evidence=""):
        super().__init__()
        t_end = float(data.t_s[-1] - data.t_s[0])
        self.spacing = float(spacing_s)
        self.knots = np.arange(t_start, t_end + 1e-9, spacing_s)
        self.labels = tuple(f"c{k}" for k in range(len(self.knots)))
        self.theta0 = np.zeros(len(self.knots))
        self.step = np.full(len(self.knots), 0.02)
        self.in_test = self.knots >= split_s
        self.evidence = evidence
        self.dt = data.dt

    def _scale(self, theta):
        kn = np.concatenate([[self.knots[0] - self.spacing], self.knots,
                             [self.knots[-1] + self.spacing]])
        vals = np.concatenate([[1.0], 1.0 + np.asarray(theta, float), [1.0]])
        return fx.TabulatedStressScale(kn, vals, spacing_s=self.spacing)

    def effects(self, theta):
        return [self._scale(theta)] if np.any(np.asarray(theta) != 0) else []

    def make_columns(self, ev, families, thetas, pred):
        """Response to one knot (a hat of stress factor) simulated mid-run, shifted to every
        knot: the rig, soil and filter respond nearly time-invariantly to small changes."""
        fi = families.index(self)
        kc = int(np.argmin(np.abs(self.knots - 0.5 * (self.knots[0] + self.knots[-1]))))
        th = [t.copy() for t in thetas]
        h = 0.02
        th[fi][kc] += h
        p = ev.predict(families, th)
        n = ev.data.n
        cols = []
        for k in range(len(self.knots)):
            m = int(round((self.knots[k] - self.knots[kc]) / self.dt))
            col = {}
            for ch in ev.channels:
                base = (p[ch] - pred[ch]) / h if p is not None else np.zeros(n)
                out = np.zeros(n)
                if m >= 0:
                    out[m:] = base[:n - m]
                else:
                    out[:n + m] = base[-m:]
                col[ch] = out
            cols.append(col)
        return cols

    def describe(self, theta, data):
        c = np.asarray(theta, float)
        return {"name": self.name, "kind": self.kind, "frequency_rad_s": None,
                "parameters": {"std": float(np.std(c)), "knot_spacing_s": self.spacing,
                               "correlation_length_m": self.spacing * data.carriage_speed,
                               "knots": int(len(c)), "knots_refit_on_held_out": int(self.in_test.sum())},
                "evidence": self.evidence}


# -------------------------------------------------------------------------------------------
def build_candidates(data, diag: Diagnosis, ev) -> list:
    """Candidate families the diagnosis points to (each with its evidence string)."""
    cfg = data.declared
    out, keys = [], set()

    def add(f):
        # judged on a channel that is not measured: not offered (docs/analysis.md)
        direct = getattr(f, "acts_on", None)
        if direct is not None and direct not in data.measured:
            ev.not_offered[f.name] = direct
            return
        if f.key not in keys:
            keys.add(f.key)
            out.append(f)

    ww = data.wheel_speed
    # the declared term's own harmonics are model-form residuals (diagnose): no candidate,
    # but a 3rd harmonic of a smooth wheel's declared ripple still hints at guide friction
    x3 = any(p.harmonic == 3 and p.base in ("ripple_thesis", "ripple_speed")
             for p in diag.model_form)
    for p in diag.peaks:
        ev_txt = (f"residual peak in {p.channel} at {p.frequency_rad_s:.4g} "
                  f"+- {p.frequency_sigma_rad_s:.2g} rad/s, {p.ratio:.0f}x the noise floor")
        if not p.matches:
            lam = 2 * math.pi * data.carriage_speed / p.frequency_rad_s
            add(PressureFamily("periodic_disturbance", p.frequency_rad_s, "time",
                               omega=p.frequency_rad_s,
                               evidence=ev_txt + f"; not a multiple of any run frequency (as a "
                               f"terrain feature at carriage speed: wavelength {lam * 1e3:.3g} mm)"))
            continue
        lab, f = p.matches[0]
        ev_txt += f", matches {lab} ({f:.4g} rad/s)"
        k = p.harmonic
        if p.base == "wheel":
            if k <= 2:
                f = RunoutFamily(k, ww, ev_txt)
                f.window_s = (ev.settle_s, float(ev.t_rel[-1]))
                add(f)
            if k <= 4:
                add(PressureFamily("wheel_synchronous_pressure" + ("" if k == 1 else f"_h{k}"),
                                   k * ww, "angle", multiple=k, evidence=ev_txt))
        elif p.base == "grouser":
            # the (undeclared) grouser oscillation; its harmonics belong to it (its shape)
            if k <= 4:
                m = cfg.wheel.grouser_count * k
                fam = PressureFamily("thesis_oscillation" + (f"_x{k}" if k > 1 else ""), m * ww,
                                     "angle", multiple=m, evidence=ev_txt,
                                     law=(f"{k} x " if k > 1 else "") + "grouser passing omega = n_g omega_w (Eq. 5.2, ERRATA 1)")
                if k > 1:
                    fam.harmonic_of = "thesis_oscillation"
                add(fam)
        elif p.base == "ripple_thesis" and k == 1:
            add(PressureFamily("thesis_oscillation", f, "time", omega=f, evidence=ev_txt,
                               law="Eq. 4.22 omega = -36.9 i + 36.5"))
        elif p.base == "ripple_speed" and k == 1:
            kappa = cfg.dynamic.ripple_wavenumber_rad_per_m
            add(PressureFamily("thesis_oscillation", f, "terrain", wavenumber=kappa,
                               evidence=ev_txt, law="speed law omega = kappa V (ERRATA 4)"))
    tz = diag.trend_t
    ch_t = max(tz, key=lambda c: abs(tz[c]))          # over the measured channels
    if abs(tz[ch_t]) > T_SIGNIFICANT:
        add(TrendFamily(f"linear trend in the {ch_t} residual, t = {tz[ch_t]:.1f} "
                        f"(slope {diag.trend_slope[ch_t]:.3g}/s)"))
    st = diag.step_t
    ch_s = max(st, key=lambda c: abs(st[c]))
    if abs(st[ch_s]) > T_SIGNIFICANT:
        t0 = diag.step_time_s[ch_s]
        ev_s = (f"mean of the {ch_s} residual changes at {t0:.2f} s, t = {st[ch_s]:.1f}")
        # a sharp change near the residual's change, and slower ones centred on it (the
        # start and the ramp are then refitted freely, StepFamily.refit_family)
        bounds = (ev.settle_s, ev.split_s - 0.5)
        max_ramp = 0.5 * (ev.split_s - ev.settle_s)
        grid = [(t0 + d, StepFamily.SHARP_RAMP_S) for d in (-0.3, -0.15, 0.0, 0.15, 0.3)]
        grid += [(t0 - 0.5 * r, r) for r in StepFamily.SLOW_RAMPS_S if r <= max_ramp]
        for at, ramp in grid:
            mid = at if ramp == StepFamily.SHARP_RAMP_S else at + 0.5 * ramp
            if bounds[0] + 0.2 < mid < bounds[1]:
                f = StepFamily(at, ev_s, ramp, bounds, max_ramp)
                f.key = f"step{at:.3f}:{ramp:g}"
                add(f)
    lowf = diag.lowfreq_excess
    ch_l = max(lowf, key=lambda c: lowf[c])
    if lowf[ch_l] > 4.0 or abs(tz[ch_t]) > T_SIGNIFICANT or abs(st[ch_s]) > T_SIGNIFICANT:
        ev_l = (f"broadband low-frequency excess in the {ch_l} residual: "
                f"{lowf[ch_l]:.1f}x the 1-3 Hz level below 0.5 Hz")
        for sp in (0.25, 0.5, 1.0, 2.0):
            f = StochasticFamily(data, ev.settle_s, sp, ev.split_s, ev_l)
            f.key = f"stochastic{sp}"
            add(f)
    # the declared term's own lines point to friction on a smooth wheel (the thesis' ripple
    # is a pure sine: friction clips it); a grouser term's shape has harmonics of its own
    mf_hint = bool(diag.model_form) and not cfg.wheel.has_grousers
    if cfg.dynamic.enabled and (diag.peaks or mf_hint or x3 or lowf[ch_l] > 4.0
                                or _friction_sig(diag)):
        add(FrictionFamily(cfg.rig.normal_load_N, _friction_text(diag, x3)))
    return out


def _friction_sig(diag) -> bool:
    f = diag.friction
    if not f or not {"sinkage_m", "normal_force_N"} <= set(f):
        return False                   # the signature compares these two channels
    z = f["sinkage_m"]["amplitude_ratio_error"]
    n = f["normal_force_N"]["amplitude_ratio_error"]
    return abs(z - n) > 0.1 or abs(f["sinkage_m"]["corr_with_velocity_sign"]) > 0.2


def _friction_text(diag, x3) -> str:
    f = diag.friction
    parts = []
    if {"sinkage_m", "normal_force_N"} <= set(f):
        parts.append("sinkage oscillation off by {:+.0%} of the model's, normal force by {:+.0%}"
                     .format(f["sinkage_m"]["amplitude_ratio_error"],
                             f["normal_force_N"]["amplitude_ratio_error"]))
        parts.append("sinkage residual vs sign of the rig velocity r = {:.2f}"
                     .format(f["sinkage_m"]["corr_with_velocity_sign"]))
    if x3:
        parts.append("peak at 3x the oscillation frequency")
    return "; ".join(parts) or "declared oscillation moves the rig"
