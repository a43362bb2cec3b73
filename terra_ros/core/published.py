"""Closing the loop on the thesis' published measurements (issue 6).

The "RMS Experimental" columns of thesis Tables 4.3, 4.4, 4.5 (smooth wheel, 15/48/64 N),
5.2 and 5.3 (16 x 10 mm grousers, 66 N and 48 N) are measurements nobody here made.  This module

* simulates every published operating point with the thesis model and with the augmented
  model (:mod:`terra_ros.core.augmented`), each run with its eta (ERRATA 8);
* forms the residual per table cell, ``ln(measured / model)`` and ``measured - model``;
* fits the augmentation's parameters on a grid (cached simulations) and cross-validates it:
  leave one smooth-wheel load out, and leave one table out (the grouser table included);
* checks the shape of the mean drawbar pull against Table 2.1 (Bauer et al.).

RMS convention: mean-adjusted RMS over the second half of a ``duration_s`` run (default 20 s,
window 10-20 s) after the thesis' data filter (2nd-order 5 Hz Butterworth, Eq. 2.4 with
ERRATA 3), because the measured columns are filtered records; ``filtered=False`` gives the raw
simulation (what the thesis' model column is).
"""
from __future__ import annotations

import functools
import hashlib
import itertools
import json
import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy import signal

from . import model
from .augmented import AugmentedParams, augmented_effects, static_contact_length
from .config import TestbedConfig, load_config
from .testbed import butterworth, simulate, static_sinkage

REPO = Path(__file__).resolve().parents[2]
TABLES = ("4.3", "4.4", "4.5", "5.2", "5.3")
SMOOTH_TABLES = ("4.3", "4.4", "4.5")
RMS_CHANNELS = ("sinkage_m", "drawbar_pull_N", "normal_force_N")
ALL_CHANNELS = RMS_CHANNELS + ("torque_Nm",)
DURATION_S = 20.0
CACHE_DIR = REPO / "build" / "published_cache"

#: the fit grid (kappa [-], ell [m], F_c [N]); kappa = 0 switches the fluctuation off
GRID = {
    "fluctuation_rms_over_gamma_lc": (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6),
    "correlation_length_m": (0.001, 0.002, 0.005, 0.01, 0.02),
    "coulomb_friction_N": (0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0),
}

#: a candidate is admissible only if its window means (sinkage, DP, Fz, T) stay within this
#: relative distance of the thesis model's on every training point: the augmentation must not
#: buy RMS by moving the means the thesis validated
MEAN_TOL = 0.02

#: bump when simulate_point/window_stats change what a cached result means
CACHE_VERSION = 2


@dataclass(frozen=True)
class OperatingPoint:
    """One row of a published table: a run of the testbed and its measured RMS values."""

    table: str
    preset: str
    load_N: float
    slip: float
    eta: float
    wheel: str
    measured: tuple      # ((channel, SI value), ...)
    thesis_model: tuple  # the thesis' "RMS Proposed Model" column, same layout

    @property
    def key(self) -> str:
        return f"{self.table}@{self.slip:g}"

    def meas(self, ch: str) -> float:
        return dict(self.measured)[ch]

    def thesis(self, ch: str) -> float:
        return dict(self.thesis_model)[ch]

    def config(self, duration_s: float = DURATION_S) -> TestbedConfig:
        return _preset(self.preset).with_overrides(
            load_N=self.load_N, slip=self.slip, eta=self.eta, duration_s=duration_s)


@functools.lru_cache(maxsize=None)
def _preset(rel: str) -> TestbedConfig:
    """A preset read once per process (the config is frozen; YAML parsing was half the
    cost of a simulation here)."""
    return load_config(REPO / rel)


def operating_points(tables=TABLES) -> list[OperatingPoint]:
    """The published operating points of the given tables, in table order."""
    from terra_ros.data import thesis_tables
    doc = thesis_tables()["rms_tables"]
    si = {"sinkage_mm": ("sinkage_m", 1e-3), "drawbar_pull_N": ("drawbar_pull_N", 1.0),
          "normal_force_N": ("normal_force_N", 1.0)}
    out = []
    for tid in tables:
        tab = doc[tid]
        for j, (slip, eta) in enumerate(zip(tab["slips"], tab["eta"])):
            cols = {}
            for col in ("experimental", "model"):
                cols[col] = tuple((si[k][0], float(v[j]) * si[k][1]) for k, v in tab[col].items())
            out.append(OperatingPoint(tid, tab["preset"], float(tab["normal_load_N"]),
                                      float(slip), float(eta), str(tab["wheel"]),
                                      cols["experimental"], cols["model"]))
    return out


# ---------------------------------------------------------------------------------------
# simulation of one operating point
# ---------------------------------------------------------------------------------------
def window_stats(cfg: TestbedConfig, block, filtered: bool = True) -> dict:
    """Mean (raw) and mean-adjusted RMS (optionally after the Eq. 2.4 filter), second half."""
    t = block.t_s
    m = t >= t[0] + 0.5 * (t[-1] - t[0])
    b, a = butterworth(cfg)
    out = {"rms": {}, "mean": {}}
    for ch in ALL_CHANNELS:
        x = np.asarray(getattr(block, ch), float)
        out["mean"][ch] = float(np.mean(x[m]))
        if filtered:
            x, _ = signal.lfilter(b, a, x, zi=signal.lfilter_zi(b, a) * x[0])
        xm = x[m]
        out["rms"][ch] = float(np.sqrt(np.mean((xm - xm.mean()) ** 2)))
    return out


def simulate_point(pt: OperatingPoint, params: AugmentedParams | None = None,
                   duration_s: float = DURATION_S, seed: int = 0, filtered: bool = True,
                   coordinate: str = "rim") -> dict:
    """RMS and means of one operating point: thesis model (``params=None``) or augmented."""
    cfg = pt.config(duration_s)
    effects = () if params is None else augmented_effects(cfg, params, seed=seed,
                                                          coordinate=coordinate)
    out = window_stats(cfg, simulate(cfg, seed=seed, effects=effects), filtered)
    z = static_sinkage(cfg)
    out["static"] = {"sinkage_m": z, "contact_length_m": static_contact_length(cfg),
                     "entry_angle_rad": float(model.entry_angle(z, cfg.wheel.radius_m))}
    return out


# ---------------------------------------------------------------------------------------
# cache + parallel evaluation
# ---------------------------------------------------------------------------------------
def fingerprint() -> str:
    """Hash of the code and data the simulations depend on (invalidates the cache)."""
    h = hashlib.sha256(f"v{CACHE_VERSION}".encode())
    for rel in ("terra_ros/core/model.py", "terra_ros/core/testbed.py",
                "terra_ros/core/config.py", "terra_ros/core/effects.py",
                "terra_ros/core/augmented.py", "terra_ros/data/thesis_tables.yaml",
                "config/smooth_wheel.yaml", "config/grouser_16x10.yaml"):
        p = REPO / rel
        h.update(rel.encode())
        h.update(p.read_bytes() if p.is_file() else b"")
    return h.hexdigest()[:16]


def params_key(params: AugmentedParams | None, coordinate: str = "rim") -> str:
    if params is None:
        return "thesis"
    d = asdict(params)
    return coordinate + ":" + ",".join(f"{k}={d[k]:.6g}" for k in sorted(d))


class SimCache:
    """JSON cache of simulate_point results, keyed by point, parameters and run settings."""

    def __init__(self, path: Path | None = None, enabled: bool = True):
        self.enabled = enabled
        self.fp = fingerprint()
        self.path = Path(path) if path is not None else CACHE_DIR / f"sims-{self.fp}.json"
        self.data: dict = {}
        if enabled and self.path.is_file():
            try:
                self.data = json.loads(self.path.read_text())
            except (OSError, ValueError):
                self.data = {}

    @staticmethod
    def key(pt, params, duration_s, seed, filtered, coordinate="rim") -> str:
        return f"{pt.key}|{params_key(params, coordinate)}|{duration_s:g}|{seed}|{int(filtered)}"

    def save(self) -> None:
        if self.enabled:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_suffix(".tmp")
            tmp.write_text(json.dumps(self.data))
            os.replace(tmp, self.path)


def _task(args):
    pt, params, duration_s, seed, filtered, coordinate = args
    return simulate_point(pt, params, duration_s, seed, filtered, coordinate)


def evaluate(points, params_list, cache: SimCache | None = None, duration_s=DURATION_S,
             seed=0, filtered=True, workers: int | None = None, coordinate="rim",
             progress=None) -> dict:
    """{(point key, params key): result} for every point x parameter set, cached."""
    cache = cache if cache is not None else SimCache(enabled=False)
    todo, out = [], {}
    for params in params_list:
        for pt in points:
            k = SimCache.key(pt, params, duration_s, seed, filtered, coordinate)
            if k in cache.data:
                out[(pt.key, params_key(params, coordinate))] = cache.data[k]
            else:
                todo.append((k, (pt, params, duration_s, seed, filtered, coordinate)))
    if todo:
        workers = workers or min(2, os.cpu_count() or 1)
        if workers > 1 and len(todo) > 1:
            with ProcessPoolExecutor(max_workers=workers) as ex:
                results = ex.map(_task, [a for _, a in todo], chunksize=4)
                for n, ((k, a), r) in enumerate(zip(todo, results)):
                    cache.data[k] = r
                    out[(a[0].key, params_key(a[1], coordinate))] = r
                    if n % 100 == 99:
                        cache.save()
                        if progress:
                            progress(n + 1, len(todo))
        else:
            for k, a in todo:
                r = _task(a)
                cache.data[k] = r
                out[(a[0].key, params_key(a[1], coordinate))] = r
        cache.save()
    return out


# ---------------------------------------------------------------------------------------
# residuals and scores
# ---------------------------------------------------------------------------------------
def log_ratio(model_value: float, measured: float) -> float:
    """ln(model / measured): 0 is a perfect cell, +-0.69 a factor of two."""
    return math.log(max(model_value, 1e-12) / measured)


def cell_errors(points, results: dict, pkey: str, channels=RMS_CHANNELS) -> list[float]:
    """|ln(model/measured)| per cell (point x channel) for one parameter set."""
    return [abs(log_ratio(results[(pt.key, pkey)]["rms"][ch], pt.meas(ch)))
            for pt in points for ch in channels]


def score(points, results: dict, pkey: str, channels=RMS_CHANNELS) -> float:
    """Mean |ln(model / measured)| over the cells of ``points``."""
    e = cell_errors(points, results, pkey, channels)
    return float(np.mean(e)) if e else float("nan")


def rms_relative_error(points, results, pkey, channels=RMS_CHANNELS) -> float:
    """sqrt(mean(((model - measured)/measured)^2)) over the cells."""
    r = [(results[(pt.key, pkey)]["rms"][ch] - pt.meas(ch)) / pt.meas(ch)
         for pt in points for ch in channels]
    return float(np.sqrt(np.mean(np.square(r)))) if r else float("nan")


def grid_params(grid=GRID, base: AugmentedParams | None = None) -> list[AugmentedParams]:
    """Every grid point (kappa = 0 collapses the correlation-length axis)."""
    base = base or AugmentedParams()
    names = list(grid)
    out, seen = [], set()
    for values in itertools.product(*(grid[n] for n in names)):
        kw = dict(zip(names, values))
        if kw.get("fluctuation_rms_over_gamma_lc", 1.0) == 0.0:
            kw["correlation_length_m"] = grid["correlation_length_m"][0]
        p = base.with_values(**kw)
        if p not in seen:
            seen.add(p)
            out.append(p)
    return out


def mean_deviation(points, results: dict, pkey: str) -> float:
    """Largest |mean_model / mean_thesis - 1| over the points and the four channels."""
    return max(abs(results[(pt.key, pkey)]["mean"][ch] / results[(pt.key, "thesis")]["mean"][ch]
                   - 1.0) for pt in points for ch in ALL_CHANNELS)


def fit(train_points, results: dict, candidates, coordinate="rim", mean_tol=MEAN_TOL):
    """The admissible candidate with the lowest training score: (params, score).

    Admissible: window means within ``mean_tol`` of the thesis model's on every training
    point (``mean_tol=None`` drops the constraint).  Only training points are looked at.
    """
    ok = [p for p in candidates if mean_tol is None
          or mean_deviation(train_points, results, params_key(p, coordinate)) <= mean_tol]
    if not ok:
        raise ValueError("no candidate keeps the means within the tolerance")
    best = min(ok, key=lambda p: score(train_points, results, params_key(p, coordinate)))
    return best, score(train_points, results, params_key(best, coordinate))


def inner_table_score(train_points, results: dict, candidates, coordinate: str,
                      mean_tol=MEAN_TOL) -> float:
    """Leave-one-table-out mean over the tables of ``train_points`` only (for choices that
    must be made inside a training fold: issue 15 item 7)."""
    tabs = sorted({p.table for p in train_points})
    out = []
    for t in tabs:
        tr = [p for p in train_points if p.table != t]
        he = [p for p in train_points if p.table == t]
        bp, _ = fit(tr, results, candidates, coordinate, mean_tol)
        out.append(score(he, results, params_key(bp, coordinate)))
    return float(np.mean(out))


def nested_carrier_cv(points, results_by_coord: dict, cands_by_coord: dict,
                      mean_tol=MEAN_TOL) -> list[dict]:
    """Leave one table out with the fluctuation's carrier chosen *inside* each training fold.

    For each held-out table: every carrier (rim, terrain, slip) is scored by an inner
    leave-one-table-out over the training tables alone; the best is refitted on all training
    tables and scored on the held-out table.  The held-out table never takes part in the
    choice (issue 15 item 7: the rim carrier had been kept for its held-out score)."""
    rows = []
    for label, train, held in folds(points, "table"):
        inner = {c: inner_table_score(train, results_by_coord[c], cands_by_coord[c], c, mean_tol)
                 for c in cands_by_coord}
        chosen = min(inner, key=inner.get)
        bp, _ = fit(train, results_by_coord[chosen], cands_by_coord[chosen], chosen, mean_tol)
        rows.append({"label": label, "inner": inner, "carrier": chosen, "params": bp,
                     "held": held,
                     "after": score(held, results_by_coord[chosen], params_key(bp, chosen)),
                     "before": score(held, results_by_coord[chosen], "thesis")})
    return rows


def folds(points, scheme: str) -> list[tuple[str, list, list]]:
    """(held-out label, train points, held-out points).

    ``load``:  smooth wheel only; fit on two loads, score the third (Tables 4.3/4.4/4.5).
    ``table``: all five tables; fit on four, score the fifth (the grouser tables included).
    """
    tables = SMOOTH_TABLES if scheme == "load" else TABLES
    pts = [p for p in points if p.table in tables]
    out = []
    for tid in tables:
        held = [p for p in pts if p.table == tid]
        if not held:
            continue
        train = [p for p in pts if p.table != tid]
        label = f"Table {tid} ({held[0].load_N:g} N, {held[0].wheel})"
        out.append((label, train, held))
    return out


# ---------------------------------------------------------------------------------------
# Table 2.1: the shape of the mean drawbar pull against slip
# ---------------------------------------------------------------------------------------
def table21_shape(loads=(15.0, 48.0, 64.0)) -> dict:
    """Mean DP(slip) of the thesis model (quasi-static, smooth preset) vs Bauer et al.

    The wheel of Table 2.1 is unknown, so each curve is compared after one free scale factor
    (least squares in ln DP); slip -0.04 (a skidding wheel) is outside the model's domain.
    The augmentation has zero mean, so it leaves these means unchanged by construction: the
    table checks the mean model, and cannot constrain the fluctuation.
    """
    from terra_ros.data import thesis_tables
    t = thesis_tables()["table_2_1"]
    slips = np.array([s for s in t["slip"] if s >= 0.0])
    keep = [i for i, s in enumerate(t["slip"]) if s >= 0.0]
    measured = {k: np.array(v, float)[keep] for k, v in t["drawbar_pull_N"].items()}
    base = load_config(REPO / "config/smooth_wheel.yaml")
    curves = {}
    for W in loads:
        dp = []
        for s in slips:
            cfg = base.with_overrides(load_N=W, slip=float(s))
            z = static_sinkage(cfg)
            dp.append(float(model.force_parts(z, float(s), cfg.wheel, cfg.soil,
                                              cfg.contact).drawbar_pull_N[0]))
        curves[W] = np.array(dp)
    comp = {}
    for name, meas in measured.items():
        for W, dp in curves.items():
            ln_scale = float(np.mean(np.log(meas) - np.log(dp)))
            resid = np.log(meas) - np.log(dp) - ln_scale
            comp[(name, W)] = {"scale": math.exp(ln_scale), "resid": resid,
                               "rms_log": float(np.sqrt(np.mean(resid ** 2)))}
    return {"slips": slips, "measured": measured, "model": curves, "comparison": comp}
