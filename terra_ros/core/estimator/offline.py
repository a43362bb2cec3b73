"""Offline use of the estimator: whole arrays, the slip sweep, observability."""
from __future__ import annotations

import math
from typing import Callable, Mapping

import numpy as np

from ..config import TestbedConfig
from ..samples import CHANNELS, SAMPLE_FIELDS
from .driver import Estimate, OnlineEstimator, check_channels
from .measurement import soil_forces
from .options import EstimatorParams


def _get(arrays, name):
    if isinstance(arrays, Mapping):
        return np.asarray(arrays[name], float)
    return np.asarray(getattr(arrays, name), float)


def measured_channels(arrays_like, listed=None) -> tuple[str, ...]:
    """The channels a source measures: its ``channels:`` list, else those not NaN throughout
    (CONTRACT "Channels not measured").  Raises SourceError when too little is left."""
    if listed is not None:
        out = tuple(ch for ch in CHANNELS if ch in set(listed))
    else:
        out = tuple(ch for ch in CHANNELS if np.any(np.isfinite(_get(arrays_like, ch))))
    check_channels(out)
    return out


def estimate_arrays(declared_cfg: TestbedConfig, arrays_like, params: EstimatorParams | None = None,
                    progress: Callable[[int, int], None] | None = None,
                    history_rate_Hz: float = 10.0, channels=None, estimator_out: list | None = None):
    """Run the same :class:`OnlineEstimator` over whole arrays.

    Returns ``(final Estimate or None, history list of Estimate)``; the history holds one
    estimate per 1/``history_rate_Hz`` of data.  ``channels``: the source's declared list.
    ``estimator_out``: a list that receives the estimator (for its health).
    """
    measured = measured_channels(arrays_like, channels)
    feed = ArrayFeed(declared_cfg, measured, params, channels=channels, progress=progress,
                     history_rate_Hz=history_rate_Hz)
    if estimator_out is not None:
        estimator_out.append(feed.est)
    arrays = [_get(arrays_like, f) for f in SAMPLE_FIELDS]
    feed.total = len(arrays[0])
    feed.feed(arrays)
    return feed.finish()


class ArrayFeed:
    """:func:`estimate_arrays` fed piece by piece (a bag read chunk by chunk): the data are
    cut into the same spans whatever the pieces, so the numbers are the same as one call on
    the whole arrays.  Memory: one span (``block_n * 250`` samples) plus one piece.

    ``measured``: the channels the source measures (:func:`measured_channels`).
    ``on_estimate(Estimate)``: called once per 1/``history_rate_Hz`` of data; with
    ``keep_history`` the estimates are also kept (:meth:`finish` returns them).  With neither,
    no intermediate estimate is formed at all (the filter's result does not depend on it).
    """

    def __init__(self, declared_cfg: TestbedConfig, measured, params: EstimatorParams | None = None,
                 channels=None, progress: Callable[[int, int], None] | None = None,
                 history_rate_Hz: float = 10.0, on_estimate=None, keep_history: bool = True,
                 total: int | None = None):
        self.est = OnlineEstimator(declared_cfg, params, channels=channels, measured=measured)
        self.span = max(self.est.block_n * 250, 1)
        self.progress = progress
        self.total = total
        self.history: list[Estimate] = []
        self._keep = keep_history
        self._on_estimate = on_estimate
        self._want = keep_history or on_estimate is not None
        self._next_t = -math.inf
        self._step = 1.0 / history_rate_Hz
        self._buf: list[list[np.ndarray]] = []
        self._nbuf = 0
        self.done = 0

    def _keep_estimate(self, t) -> None:
        nt = self._next_t
        if t >= nt - 1e-9:
            self._next_t = nt + self._step if t < nt + self._step else t + self._step
            if self._want:
                e = self.est.estimate()
                if self._keep:
                    self.history.append(e)
                if self._on_estimate is not None:
                    self._on_estimate(e)

    def feed(self, cols) -> None:
        """The next samples: arrays in ``SAMPLE_FIELDS`` order."""
        cols = [np.asarray(c, float) for c in cols]
        if not len(cols[0]):
            return
        self._buf.append(cols)
        self._nbuf += len(cols[0])
        while self._nbuf >= self.span:
            self._span(self._take(self.span))

    def _take(self, n: int) -> list[np.ndarray]:
        parts = self._buf if len(self._buf) > 1 else None
        joined = ([np.concatenate([b[k] for b in parts]) for k in range(len(SAMPLE_FIELDS))]
                  if parts else self._buf[0])
        out = [c[:n] for c in joined]
        rest = [c[n:] for c in joined]
        self._nbuf -= n
        self._buf = [rest] if self._nbuf else []
        return out

    def finish(self):
        """Process what is left; ``(final Estimate or None, history)``."""
        if self._nbuf:
            self._span(self._take(self._nbuf))
        return self.est.estimate(), self.history

    def _span(self, cols) -> None:
        # clean spans go through the vectorised block path; anything the per-sample path would
        # reject, reset on or re-open for (NaN, order, gaps, domain) goes sample by sample
        est = self.est
        n = len(cols[0])
        if est.clean_span(cols):
            est.feed_clean(cols, self._keep_estimate)
        else:
            lists = [c.tolist() for c in cols]
            ingest = est._ingest
            for k in range(n):
                r = ingest(*(c[k] for c in lists))
                if r.reset:
                    self._next_t = -math.inf
                if r.new_estimate:
                    self._keep_estimate(est._last_block["t"])
        self.done += n
        if self.progress is not None:
            self.progress(self.done, self.total if self.total is not None else self.done)


def simulate_slip_sweep(cfg: TestbedConfig, slips, segment_s: float, seed: int | None = 0,
                        effects=()):
    """An identification run: the virtual testbed at each slip in turn for ``segment_s``.

    phi and K separate only when the slip varies (see :func:`observability`); this is the
    simulated counterpart of ``terra-ros record --slip-steps``.  Returns one SampleBlock.
    """
    from ..testbed import SampleBlock, VirtualTestbed

    tb = VirtualTestbed(cfg.with_overrides(slip=float(slips[0])), seed=seed, effects=effects)
    n = int(round(segment_s * cfg.run.sample_rate_Hz))
    parts = []
    for k, slip in enumerate(slips):
        if k:
            tb.set_slip(float(slip))
        parts.append(tb.advance(n))
    return SampleBlock.concatenate(parts)


def observability(cfg: TestbedConfig, slips, params: EstimatorParams | None = None) -> dict:
    """Fisher information of (ln k'phi, phi, ln K) from the mean forces at the given slips.

    For each slip the static sinkage of the declared load is found, and the Jacobian of
    (DP, Fz, T) and of the unit-pressure gains w.r.t. the soil parameters is taken by
    central differences, weighted by the filter's per-update noise.  Returns the condition
    number of the (scaled) information matrix and the phi-K posterior correlation from it.
    """
    from ..testbed import static_sinkage

    p = params or EstimatorParams()
    soil = cfg.soil
    x0 = np.array([math.log(soil.kphi_prime), soil.phi_deg, math.log(soil.K_m)])
    steps = np.array([0.01, 0.05, 0.01])
    sig = OnlineEstimator._noise_std(cfg, p)
    info = np.zeros((3, 3))
    for slip in np.atleast_1d(slips):
        z = static_sinkage(cfg, slip=float(slip))
        J = np.zeros((6, 3))
        for k in range(3):
            xs = np.array([x0, x0])
            xs[0, k] += steps[k]
            xs[1, k] -= steps[k]
            out = np.array(soil_forces(np.full(2, z), float(slip), cfg, np.exp(xs[:, 0]),
                                       np.tan(np.radians(xs[:, 1])), np.exp(xs[:, 2]),
                                       np.full(2, cfg.contact.eta), p.quadrature_nodes))
            J[:, k] = (out[:, 0] - out[:, 1]) / (2 * steps[k])
        W = np.concatenate([1.0 / sig, 500.0 / sig])     # gains weighted by a 500 Pa ripple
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
