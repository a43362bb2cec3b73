"""Diagnosis of residuals: spectra against the noise floor, the run's own frequencies,
trends, steps, low-frequency excess and the friction signature.

The diagnosis only *points* to candidate effects; whether one is kept is decided on held-out
data (:mod:`terra_ros.core.analysis.select`).  It looks at the whole usable run (after the
settling time) so that slow periodic effects such as wheel runout (one cycle per 6.9 s at
omega_w = 0.91 rad/s) can be resolved at all.

Lines: every spectral peak's frequency is refined by a local least-squares sine fit and
given with its 1-sigma uncertainty; a line at an integer multiple of a frequency the run
offers (grouser passing n_g omega_w, the smooth-wheel ripple, the wheel rotation omega_w) is
named a harmonic of it.  A line at a multiple of the *declared* oscillation is a model-form
residual of the declared term (its shape or amplitude is not the data's), listed apart and
never counted as an undeclared effect (issue 12).  Statistics count effective samples from
the residual's own spectrum (:func:`.data.independent_fraction`), never from a declared
filter.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from .. import model as tm
from .data import RunData, independent_fraction

#: a periodogram ordinate of filtered noise is floor * Exp(1): P(ratio > x) = e^-x
PEAK_RATIO = 16.0
#: |t| of a trend or step in a residual that counts as significant (effective samples)
T_SIGNIFICANT = 6.0


@dataclass
class Peak:
    channel: str
    frequency_rad_s: float         # refined (local least-squares sine fit)
    ratio: float                   # PSD / noise floor
    amplitude: float               # sinusoid amplitude in channel units
    matches: list = field(default_factory=list)   # [(label, law frequency rad/s)]
    frequency_sigma_rad_s: float = 0.0            # 1 sigma of the refined frequency
    base: str | None = None        # "grouser", "ripple_thesis", "ripple_speed", "wheel"
    harmonic: int = 0              # k: the line sits at k x the base frequency
    model_form: bool = False       # a harmonic of the declared oscillation term

    def as_dict(self):
        return {"channel": self.channel, "frequency_rad_s": self.frequency_rad_s,
                "frequency_sigma_rad_s": self.frequency_sigma_rad_s,
                "ratio_to_floor": self.ratio, "amplitude": self.amplitude,
                "harmonic_of": self.base, "harmonic": self.harmonic,
                "model_form_residual": self.model_form,
                "matches": [{"law": lab, "frequency_rad_s": f} for lab, f in self.matches]}


@dataclass
class Diagnosis:
    peaks: list
    trend_t: dict                  # channel -> t statistic of a linear trend
    trend_slope: dict
    step_t: dict                   # channel -> t statistic of the best single step
    step_time_s: dict              # channel -> time of that step (relative to the start)
    lowfreq_excess: dict           # channel -> PSD(<0.5 Hz, no peaks) / floor(1-3 Hz)
    friction: dict                 # friction/hysteresis signature numbers
    state: dict                    # residual vs state (sinkage, wheel angle, velocity)
    run_frequencies: list          # [(label, rad/s)]
    spectra: dict                  # channel -> (omega, psd, floor) for plots
    notes: list
    model_form: list = field(default_factory=list)    # Peaks at multiples of the declared term
    independence: dict = field(default_factory=dict)  # channel -> n_eff / n of the residual

    def as_dict(self):
        return {"peaks": [p.as_dict() for p in self.peaks],
                "trend_t": self.trend_t, "trend_slope_per_s": self.trend_slope,
                "step_t": self.step_t, "step_time_s": self.step_time_s,
                "lowfreq_excess": self.lowfreq_excess, "friction": self.friction,
                "state_dependence": self.state,
                "run_frequencies": [{"law": a, "frequency_rad_s": b} for a, b in self.run_frequencies],
                "model_form_residuals": [p.as_dict() for p in self.model_form],
                "independent_fraction": self.independence,
                "notes": self.notes}

    @property
    def significant(self) -> bool:
        return bool(self.peaks or any(abs(v) > T_SIGNIFICANT for v in self.trend_t.values())
                    or any(abs(v) > T_SIGNIFICANT for v in self.step_t.values())
                    or any(v > 4.0 for v in self.lowfreq_excess.values()))


def base_frequencies(data: RunData) -> list:
    """[(key, label, rad/s)] the run offers, most specific first: grouser passing n_g omega_w
    (Eq. 5.2 with ERRATA 1), the smooth-wheel ripple (Eq. 4.22 and the speed law, ERRATA 4),
    the wheel rotation omega_w."""
    cfg = data.declared
    ww, slip = data.wheel_speed, data.slip
    out = []
    if cfg.wheel.has_grousers:
        ng = cfg.wheel.grouser_count
        out.append(("grouser", f"grouser passing n_g*omega_w (n_g={ng})", ng * ww))
    else:
        out.append(("ripple_thesis", "smooth-wheel ripple, Eq. 4.22 (-36.9 i + 36.5)",
                    float(-36.9 * slip + 36.5)))
        kappa = cfg.dynamic.ripple_wavenumber_rad_per_m
        out.append(("ripple_speed", "smooth-wheel ripple, speed law kappa*V",
                    float(kappa * data.carriage_speed)))
    out.append(("wheel", "wheel rotation", ww))
    return out


def declared_base(data: RunData) -> str | None:
    """The base frequency of the declared oscillation term (None: not declared)."""
    cfg = data.declared
    if not cfg.dynamic.enabled:
        return None
    if cfg.wheel.has_grousers:
        return "grouser" if cfg.dynamic.kg_prime > 0 or cfg.dynamic.ka_prime > 0 else None
    return "ripple_thesis" if cfg.dynamic.frequency_law == "thesis" else "ripple_speed"


def harmonic_label(key: str, label: str, k: int) -> str:
    if k == 1:
        return label
    short = {"grouser": "grouser passing", "wheel": "wheel rotation"}.get(key, label)
    return f"{short} x{k}"


def name_line(f: float, sigma_f: float, resol: float, bases: list) -> tuple | None:
    """(key, k, label, k x base) when f is an integer multiple k >= 1 of a base frequency.

    Tolerance: max(3 sigma_f, 1.5 resolution, 3 % of the base), the fundamental's tolerance of
    before; a multiple k > 4 is named only when that tolerance is below a quarter of the base
    (the comb of harmonics is resolved), so that a dense comb (omega_w = 0.91 rad/s) does not
    claim every line."""
    for key, label, F in bases:
        if F <= 0:
            continue
        k = int(round(f / F))
        if k < 1:
            continue
        tol = max(3.0 * sigma_f, 1.5 * resol, 0.03 * F)
        if abs(f - k * F) > tol:
            continue
        if k > 4 and tol >= 0.25 * F:
            continue
        return key, k, harmonic_label(key, label, k), k * F
    return None


def run_frequencies(data: RunData) -> list:
    """The frequencies a run offers [rad/s] and their first harmonics (for the report); any
    integer multiple is matched by :func:`name_line`."""
    out = []
    for key, label, F in base_frequencies(data):
        ks = (1, 2, 3, 4) if key != "grouser" else (1, 2, 3, 4, 5, 6)
        out += [(harmonic_label(key, label, k), k * F) for k in ks]
    return out


def refine_line(t, x, om0, resol, n_eff_per_sample=1.0, local_noise_var=None):
    """Frequency of the line near om0 by a local least-squares sine fit (golden search over
    +-resolution), with its 1-sigma uncertainty from the Cramer-Rao form
    sigma_w = sqrt(12) s / (a T sqrt(n_eff)) (a: amplitude).  With ``local_noise_var`` (the
    noise floor's level at the line, as the variance of white noise of that spectral
    density) s is that and every sample counts (n_eff = n): a strong slow line elsewhere in
    the residual (runout) does not blur a weak fast one.  Otherwise s is the residual std
    after the fit and n_eff = n x ``n_eff_per_sample``."""
    def cost(om):
        A = np.column_stack([np.sin(om * t), np.cos(om * t), np.ones_like(t)])
        c, *_ = np.linalg.lstsq(A, x, rcond=None)
        r = x - A @ c
        return float(r @ r), math.hypot(c[0], c[1])

    lo, hi = om0 - resol, om0 + resol
    g = (math.sqrt(5) - 1) / 2
    a_, b_ = hi - g * (hi - lo), lo + g * (hi - lo)
    fa, fb = cost(a_)[0], cost(b_)[0]
    for _ in range(18):
        if fa < fb:
            hi, b_, fb = b_, a_, fa
            a_ = hi - g * (hi - lo)
            fa = cost(a_)[0]
        else:
            lo, a_, fa = a_, b_, fb
            b_ = lo + g * (hi - lo)
            fb = cost(b_)[0]
    om = 0.5 * (lo + hi)
    rss, amp = cost(om)
    n = len(t)
    T = float(t[-1] - t[0]) or 1e-9
    if local_noise_var is not None:
        s, neff = math.sqrt(max(float(local_noise_var), 0.0)), float(n)
    else:
        s, neff = math.sqrt(rss / n), max(2.0, n * n_eff_per_sample)
    sig = math.sqrt(12.0) * s / (max(amp, 1e-300) * T * math.sqrt(neff))
    return float(om), float(sig), float(amp)


def _periodogram(x, dt, pad=8):
    n = len(x)
    w = np.hanning(n)
    nfft = int(2 ** math.ceil(math.log2(n * pad)))
    X = np.fft.rfft((x - x.mean()) * w, nfft)
    psd = np.abs(X) ** 2 / np.sum(w ** 2)
    om = 2 * np.pi * np.fft.rfftfreq(nfft, dt)
    return om, psd, nfft // n


def _detrend(t, x):
    A = np.column_stack([np.ones_like(t), t - t.mean()])
    c, *_ = np.linalg.lstsq(A, x, rcond=None)
    return x - A @ c, c[1]


def _sine_amp(t, x, om):
    A = np.column_stack([np.sin(om * t), np.cos(om * t), np.ones_like(t)])
    c, *_ = np.linalg.lstsq(A, x, rcond=None)
    return float(math.hypot(c[0], c[1]))


def diagnose(data: RunData, residuals: dict, used: np.ndarray, pred_dynamic: dict | None = None,
             velocity=None, independence: dict | None = None) -> Diagnosis:
    """``independence``: n_eff/n per channel (default: from these residuals themselves)."""
    t = data.t_s[used] - data.t_s[0]
    dt = data.dt
    T = len(t) * dt
    chans = tuple(data.measured)            # the channels measured (CONTRACT)
    res = {ch: residuals[ch][used] for ch in chans}
    freqs = run_frequencies(data)
    bases = base_frequencies(data)
    decl = declared_base(data)
    resol = 2 * np.pi / T
    if independence is None:
        independence = {ch: independent_fraction(res[ch]) for ch in chans}
    # search band: up to where the residual's own noise floor has fallen 30 dB below its
    # low-frequency level (an undeclared filter limits it just as a declared one), at most
    # 0.45 of the sample rate
    om_max = 2 * np.pi * 0.45 / dt
    peaks, spectra, lowf, model_form = [], {}, {}, []
    trend_t, trend_slope, step_t, step_time = {}, {}, {}, {}
    for ch in chans:
        x = res[ch]
        frac = independence[ch]
        xd, slope = _detrend(t, x)
        om, psd, pad = _periodogram(xd, dt)
        # noise floor: running median over +-12 independent bins (excludes narrow peaks)
        floor = ndimage.median_filter(psd, size=25 * pad, mode="nearest") / math.log(2)
        floor = np.maximum(floor, 1e-30)
        spectra[ch] = (om, psd, floor)
        ratio = psd / floor
        ref = float(np.median(floor[(om > 1.2 * resol) & (om < 2 * np.pi * 2.0)])) if np.any(
            (om > 1.2 * resol) & (om < 2 * np.pi * 2.0)) else float(floor[1])
        above = np.nonzero((om > 2 * np.pi * 2.0) & (floor < 1e-3 * ref))[0]
        om_top = min(om_max, float(om[above[0]]) if len(above) else om_max)
        band = (om > 1.2 * resol) & (om < om_top)
        # local maxima above the threshold
        cand = np.where(band[1:-1] & (ratio[1:-1] > PEAK_RATIO) & (psd[1:-1] >= psd[:-2])
                        & (psd[1:-1] >= psd[2:]))[0] + 1
        cand = sorted(cand, key=lambda i: -ratio[i])
        taken, taken_psd = [], []
        for i in cand:
            # the same peak, or a window side lobe of a much stronger one
            if any(abs(om[i] - o) < 2 * resol or (abs(om[i] - o) < 6 * resol and psd[i] < 1e-2 * q)
                   for o, q in zip(taken, taken_psd)):
                continue
            taken.append(om[i])
            taken_psd.append(psd[i])
            f_ref, f_sig, amp = refine_line(t, xd, float(om[i]), resol, frac,
                                            local_noise_var=float(floor[i]))
            named = name_line(f_ref, f_sig, resol, bases)
            pk = Peak(ch, f_ref, float(ratio[i]), amp, [], f_sig)
            if named is not None:
                key, k, lab, f_law = named
                pk.matches = [(lab, f_law)]
                pk.base, pk.harmonic = key, k
                pk.model_form = key == decl
            (model_form if pk.model_form else peaks).append(pk)
            # the declared term's own lines do not use up the budget of the others
            if sum(p.channel == ch for p in peaks) >= 6 or len(taken) >= 40:
                break
        # low-frequency excess (outside peaks): PSD below 0.5 Hz vs the 1-3 Hz floor
        lo = (om > 1.2 * resol) & (om < 2 * np.pi * 0.5)
        for o in taken:
            lo &= np.abs(om - o) > 2 * resol
        mid = (om > 2 * np.pi * 1.0) & (om < 2 * np.pi * 3.0)
        for o in taken:
            mid &= np.abs(om - o) > 2 * resol
        if lo.any() and mid.any():
            lowf[ch] = float(np.median(psd[lo]) / max(np.median(psd[mid]), 1e-30))
        else:
            lowf[ch] = 0.0
        # trend: t statistic of the slope with the residual's own effective samples
        s = float(np.std(xd)) or 1e-30
        se = s / math.sqrt(max(np.sum((t - t.mean()) ** 2) * frac, 1e-30))
        trend_t[ch] = float(slope / se)
        trend_slope[ch] = float(slope)
        # best single step (mean change) on the raw residual
        c = np.cumsum(x - x.mean())
        k = np.arange(1, len(x) + 1)
        lo_i, hi_i = int(0.05 * len(x)), int(0.95 * len(x))
        kk = k[lo_i:hi_i]
        stat = np.abs(c[lo_i:hi_i]) / np.sqrt(kk * (len(x) - kk) / len(x))
        j = int(np.argmax(stat)) + lo_i
        before, after = x[:j + 1], x[j + 1:]
        pooled = math.sqrt((np.var(before) * len(before) + np.var(after) * len(after)) / len(x)) or 1e-30
        ne_b = max(2.0, len(before) * frac)
        ne_a = max(2.0, len(after) * frac)
        step_t[ch] = float((after.mean() - before.mean()) / (pooled * math.sqrt(1 / ne_b + 1 / ne_a)))
        step_time[ch] = float(t[j])
    # state dependence: residual vs sinkage, vs wheel angle (sin, cos), vs rig velocity sign
    state = {}
    # (sinkage not measured: no correlation with it, None)
    z = data.channels["sinkage_m"][used] if "sinkage_m" in chans else None
    ang = data.wheel_angle_rad[used]
    for ch in chans:
        x = res[ch]
        r_ang = _sine_amp(ang, x, 1.0)
        state[ch] = {"corr_with_sinkage": None if z is None else
                     float(np.corrcoef(x, z)[0, 1]) if np.std(z) > 0 else 0.0,
                     "wheel_angle_sine_amplitude": r_ang}
    friction = {}
    if pred_dynamic is not None and velocity is not None:
        v = velocity[used]
        sgn = np.tanh(v / (0.3 * (np.std(v) + 1e-12)))
        for ch in chans:
            x = res[ch]
            d = pred_dynamic[ch][used]
            dd = float(np.dot(d, d)) or 1e-30
            friction[ch] = {"amplitude_ratio_error": float(np.dot(x, d) / dd),
                            "corr_with_velocity_sign": float(np.corrcoef(x, sgn)[0, 1])
                            if np.std(sgn) > 0 else 0.0}
    notes = []
    if model_form:
        notes.append("lines at multiples of the declared oscillation (model-form residual of "
                     "the declared term, not an undeclared effect): " + ", ".join(
                         f"{p.channel} {p.matches[0][0]} at {p.frequency_rad_s:.4g} "
                         f"+- {p.frequency_sigma_rad_s:.2g} rad/s" for p in model_form))
    return Diagnosis(peaks, trend_t, trend_slope, step_t, step_time, lowf, friction, state,
                     freqs, spectra, notes, model_form, dict(independence))
