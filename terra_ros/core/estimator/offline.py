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
    est = OnlineEstimator(declared_cfg, params, channels=channels, measured=measured)
    if estimator_out is not None:
        estimator_out.append(est)
    arrays = [_get(arrays_like, f) for f in SAMPLE_FIELDS]
    n = len(arrays[0])
    history: list[Estimate] = []
    state = {"next_t": -math.inf}
    step = 1.0 / history_rate_Hz

    def keep(t):
        nt = state["next_t"]
        if t >= nt - 1e-9:
            history.append(est.estimate())
            state["next_t"] = nt + step if t < nt + step else t + step

    # clean spans go through the vectorised block path; anything the per-sample path would
    # reject, reset on or re-open for (NaN, order, gaps, domain) goes sample by sample
    span = max(est.block_n * 250, 1)
    i = 0
    while i < n:
        j = min(n, i + span)
        cols = [a[i:j] for a in arrays]
        if est.clean_span(cols):
            est.feed_clean(cols, keep)
        else:
            lists = [c.tolist() for c in cols]
            ingest = est._ingest
            for k in range(j - i):
                r = ingest(*(c[k] for c in lists))
                if r.reset:
                    state["next_t"] = -math.inf
                if r.new_estimate:
                    keep(est._last_block["t"])
        if progress is not None:
            progress(j, n)
        i = j
    return est.estimate(), history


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
