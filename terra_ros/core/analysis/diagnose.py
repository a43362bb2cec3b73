"""Diagnosis of residuals: spectra against the noise floor, the run's own frequencies,
trends, steps, low-frequency excess and the friction signature.

The diagnosis only *points* to candidate effects; whether one is kept is decided on held-out
data (:mod:`terra_ros.core.analysis.select`).  It looks at the whole usable run (after the
settling time) so that slow periodic effects such as wheel runout (one cycle per 6.9 s at
omega_w = 0.91 rad/s) can be resolved at all.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from .. import model as tm
from ..samples import CHANNELS
from .data import RunData

#: a periodogram ordinate of filtered noise is floor * Exp(1): P(ratio > x) = e^-x
PEAK_RATIO = 16.0
#: |t| of a trend or step in a residual that counts as significant (effective samples)
T_SIGNIFICANT = 6.0


@dataclass
class Peak:
    channel: str
    frequency_rad_s: float
    ratio: float                   # PSD / noise floor
    amplitude: float               # sinusoid amplitude in channel units
    matches: list = field(default_factory=list)   # [(label, law frequency rad/s)]

    def as_dict(self):
        return {"channel": self.channel, "frequency_rad_s": self.frequency_rad_s,
                "ratio_to_floor": self.ratio, "amplitude": self.amplitude,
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

    def as_dict(self):
        return {"peaks": [p.as_dict() for p in self.peaks],
                "trend_t": self.trend_t, "trend_slope_per_s": self.trend_slope,
                "step_t": self.step_t, "step_time_s": self.step_time_s,
                "lowfreq_excess": self.lowfreq_excess, "friction": self.friction,
                "state_dependence": self.state,
                "run_frequencies": [{"law": a, "frequency_rad_s": b} for a, b in self.run_frequencies],
                "notes": self.notes}

    @property
    def significant(self) -> bool:
        return bool(self.peaks or any(abs(v) > T_SIGNIFICANT for v in self.trend_t.values())
                    or any(abs(v) > T_SIGNIFICANT for v in self.step_t.values())
                    or any(v > 4.0 for v in self.lowfreq_excess.values()))


def run_frequencies(data: RunData) -> list:
    """The frequencies a run offers [rad/s]: wheel rotation and harmonics, grouser passing
    (Eq. 5.2 with ERRATA 1), the smooth-wheel ripple (Eq. 4.22 and the speed law, ERRATA 4)
    and, when declared, the model's oscillation and its odd harmonics."""
    cfg = data.declared
    ww, slip = data.wheel_speed, data.slip
    out = [(f"wheel rotation x{k}" if k > 1 else "wheel rotation", k * ww) for k in (1, 2, 3, 4)]
    if cfg.wheel.has_grousers:
        ng = cfg.wheel.grouser_count
        out.append((f"grouser passing n_g*omega_w (n_g={ng})", ng * ww))
        out += [(f"grouser passing x{k}", k * ng * ww) for k in (2, 3)]
    else:
        out.append(("smooth-wheel ripple, Eq. 4.22 (-36.9 i + 36.5)", float(-36.9 * slip + 36.5)))
        kappa = cfg.dynamic.ripple_wavenumber_rad_per_m
        out.append(("smooth-wheel ripple, speed law kappa*V", float(kappa * data.carriage_speed)))
    if cfg.dynamic.enabled:
        w = tm.oscillation_frequency(cfg.with_overrides(slip=min(max(slip, 0.0), 0.99)), None, ww)
        out.append(("declared oscillation x3 (friction/clipping harmonic)", 3 * w))
    return out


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
             velocity=None) -> Diagnosis:
    t = data.t_s[used] - data.t_s[0]
    dt = data.dt
    T = len(t) * dt
    res = {ch: residuals[ch][used] for ch in CHANNELS}
    freqs = run_frequencies(data)
    resol = 2 * np.pi / T
    om_max = 2 * np.pi * (min(4 * data.declared.sensor.filter_cutoff_Hz, 0.45 / dt)
                          if data.filtered else 0.45 / dt)
    peaks, spectra, lowf = [], {}, {}
    trend_t, trend_slope, step_t, step_time = {}, {}, {}, {}
    n_eff = data.effective_samples(len(t))
    for ch in CHANNELS:
        x = res[ch]
        xd, slope = _detrend(t, x)
        om, psd, pad = _periodogram(xd, dt)
        # noise floor: running median over +-12 independent bins (excludes narrow peaks)
        floor = ndimage.median_filter(psd, size=25 * pad, mode="nearest") / math.log(2)
        floor = np.maximum(floor, 1e-30)
        spectra[ch] = (om, psd, floor)
        ratio = psd / floor
        band = (om > 1.2 * resol) & (om < om_max)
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
            matches = [(lab, f) for lab, f in freqs
                       if abs(om[i] - f) < max(1.5 * resol, 0.03 * f)]
            matches.sort(key=lambda m: abs(om[i] - m[1]))
            peaks.append(Peak(ch, float(om[i]), float(ratio[i]), _sine_amp(t, xd, om[i]), matches))
            if len(taken) >= 4:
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
        # trend: t statistic of the slope with effective samples
        s = float(np.std(xd)) or 1e-30
        se = s / math.sqrt(max(np.sum((t - t.mean()) ** 2) * n_eff / len(t), 1e-30))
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
        ne_b = data.effective_samples(len(before))
        ne_a = data.effective_samples(len(after))
        step_t[ch] = float((after.mean() - before.mean()) / (pooled * math.sqrt(1 / ne_b + 1 / ne_a)))
        step_time[ch] = float(t[j])
    # state dependence: residual vs sinkage, vs wheel angle (sin, cos), vs rig velocity sign
    state = {}
    z = data.channels["sinkage_m"][used]
    ang = data.wheel_angle_rad[used]
    for ch in CHANNELS:
        x = res[ch]
        r_ang = _sine_amp(ang, x, 1.0)
        state[ch] = {"corr_with_sinkage": float(np.corrcoef(x, z)[0, 1]) if np.std(z) > 0 else 0.0,
                     "wheel_angle_sine_amplitude": r_ang}
    friction = {}
    if pred_dynamic is not None and velocity is not None:
        v = velocity[used]
        sgn = np.tanh(v / (0.3 * (np.std(v) + 1e-12)))
        for ch in CHANNELS:
            x = res[ch]
            d = pred_dynamic[ch][used]
            dd = float(np.dot(d, d)) or 1e-30
            friction[ch] = {"amplitude_ratio_error": float(np.dot(x, d) / dd),
                            "corr_with_velocity_sign": float(np.corrcoef(x, sgn)[0, 1])
                            if np.std(sgn) > 0 else 0.0}
    notes = []
    return Diagnosis(peaks, trend_t, trend_slope, step_t, step_time, lowf, friction, state,
                     freqs, spectra, notes)
