"""Which part of the model does not fit: per-channel statistics of the filter's innovations.

A filter whose model is wrong shows it in its innovations (measurement minus prediction),
normalised by their predicted spread with the *declared* noise (not the adaptively inflated
one).  Per force channel this keeps running means of the normalised innovation ``u``, of
``u**2`` and of ``u_k u_(k-1)`` (lag one update), with the filter's own NIS time constant, and
reads three signatures off them:

* a **bias** (|mean u| a large share of rms u): the mean forces do not fit, i.e. the
  classical stress model (Eqs. 4.9-4.11: sinkage exponent, shear, the peak-stress angle
  theta_m of Eq. 3.16) or a force offset the model-error allowance does not cover;
* a **zero-mean, correlated** excess (lag-one correlation high): the fluctuating part of the
  model does not fit, the declared dynamic term (Eq. 4.17: amplitude, frequency or shape) or
  a fluctuation the model lacks; the message says how much of it lies near the dynamic
  term's frequency or its harmonics and where its spectral peak is (``terra-ros analyze``
  separates the two);
* a **white** excess (lag-one correlation low): the declared noise is too small.

The spectrum is the periodogram of the last :attr:`InnovationStats.WINDOW` updates.

Nothing here changes the filter; :meth:`InnovationStats.describe` is what the health says.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

#: how each force channel is named in the health message
CHANNEL_WORDS = {"drawbar_pull_N": "drawbar pull", "normal_force_N": "normal force",
                 "torque_Nm": "torque"}


class InnovationStats:
    """Running per-channel innovation statistics (see the module docstring)."""

    #: rms of the normalised innovation above which a channel is named
    RMS_NAMED = 2.0
    #: |mean| / rms above which the excess is a bias (the mean model)
    BIAS_SHARE = 0.5
    #: lag-one correlation above which a zero-mean excess is a fluctuation, not white noise
    SLOW_CORR = 0.5
    #: updates kept for the spectrum
    WINDOW = 1024
    #: share of the excess power near the dynamic term's frequency (or its harmonics) above
    #: which the dynamic term is named
    IN_BAND_SHARE = 0.5
    #: relative half-width of "near a frequency"
    BAND = 0.15

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.mean: dict[str, float] = {}
        self.square: dict[str, float] = {}
        self.lag1: dict[str, float] = {}
        self._prev: dict[str, float] = {}
        self._recent: dict[str, deque] = {}
        self.updates = 0

    def add(self, channels, innovation, spread, alpha: float) -> None:
        """One update: ``innovation`` y and its predicted std (declared noise) per channel."""
        self.updates += 1
        for ch, y, s in zip(channels, np.asarray(innovation, float), np.asarray(spread, float)):
            if not (math.isfinite(y) and s > 0):
                continue
            u = float(y / s)
            if ch not in self.mean:
                self.mean[ch], self.square[ch], self.lag1[ch] = u, u * u, 0.0
            else:
                self.mean[ch] += alpha * (u - self.mean[ch])
                self.square[ch] += alpha * (u * u - self.square[ch])
                if ch in self._prev:
                    self.lag1[ch] += alpha * (u * self._prev[ch] - self.lag1[ch])
            self._prev[ch] = u
            self._recent.setdefault(ch, deque(maxlen=self.WINDOW)).append(u)

    def spectrum_share(self, ch: str, dt_s: float, omega_rad_s: float | None):
        """(share of the power within BAND of omega or its harmonics 2-3, peak frequency
        [rad/s]) of a channel's recent normalised innovations; (nan, nan) if too few."""
        u = np.asarray(self._recent.get(ch, ()), float)
        if len(u) < 64 or not dt_s > 0:
            return math.nan, math.nan
        u = u - u.mean()
        power = np.abs(np.fft.rfft(u * np.hanning(len(u)))) ** 2
        w = 2 * math.pi * np.fft.rfftfreq(len(u), dt_s)
        power[0] = 0.0
        total = power.sum()
        if not total > 0:
            return math.nan, math.nan
        peak = float(w[int(np.argmax(power))])
        if not (omega_rad_s and math.isfinite(omega_rad_s) and omega_rad_s > 0):
            return math.nan, peak
        near = np.zeros(len(w), bool)
        for k in (1, 2, 3):
            near |= np.abs(w - k * omega_rad_s) <= self.BAND * k * omega_rad_s
        return float(power[near].sum() / total), peak

    def channel(self, ch: str) -> dict:
        """rms, bias (mean) and lag-one correlation of one channel's normalised innovation."""
        sq = self.square.get(ch, math.nan)
        rms = math.sqrt(sq) if sq == sq else math.nan
        mean = self.mean.get(ch, math.nan)
        var = sq - mean * mean if sq == sq else math.nan
        corr = ((self.lag1.get(ch, 0.0) - mean * mean) / var) if var and var > 1e-12 else 0.0
        if rms != rms:
            kind = None
        elif abs(mean) >= self.BIAS_SHARE * rms:
            kind = "mean"
        elif corr >= self.SLOW_CORR:
            kind = "fluctuation"
        else:
            kind = "noise"
        return {"rms": rms, "bias": mean, "lag1_corr": corr, "kind": kind}

    def as_dict(self) -> dict:
        return {ch: self.channel(ch) for ch in self.mean}

    def describe(self, dt_s: float = math.nan, omega_rad_s: float | None = None) -> str:
        """The channels whose innovations are too large, each with the part of the model its
        signature points to (empty when none is).  ``dt_s``: time between updates;
        ``omega_rad_s``: the dynamic term's current angular frequency."""
        rows = sorted(((c, self.channel(c)) for c in self.mean),
                      key=lambda kv: -kv[1]["rms"])
        parts = []
        for ch, st in rows:
            if not st["rms"] > self.RMS_NAMED:
                continue
            what = {"mean": "biased: the mean force model (Eqs. 4.9-4.11, theta_m of Eq. 3.16) "
                            "does not fit",
                    "noise": "zero-mean and white: the declared noise is too small"}.get(st["kind"])
            if st["kind"] == "fluctuation":
                share, peak = self.spectrum_share(ch, dt_s, omega_rad_s)
                where = []
                if share == share:
                    where.append(f"{100 * share:.0f} % of it within {100 * self.BAND:.0f} % of "
                                 f"the dynamic term's {omega_rad_s:.3g} rad/s or its harmonics")
                if peak == peak:
                    where.append(f"peak at {peak:.3g} rad/s")
                where = f" ({', '.join(where)})" if where else ""
                what = ("zero-mean and correlated: the fluctuating part of the model does not "
                        "fit (the dynamic term, Eq. 4.17, or a fluctuation the model lacks)"
                        + where)
            parts.append(f"{CHANNEL_WORDS.get(ch, ch)} innovations {st['rms']:.1f} sigma rms "
                         f"(bias {st['bias']:+.1f} sigma, lag-1 corr {st['lag1_corr']:.2f}), "
                         f"{what}")
        return "; ".join(parts)
