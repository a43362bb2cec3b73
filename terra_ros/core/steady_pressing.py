"""Vertical pressing tests: the pressure-sinkage law from plates and from the pressed wheel.

* Plates (circular, diameter D, b = D/2 as Bekker's smaller dimension of a circular plate):
  F = (pi D^2 / 4) p(z), p = (c k'c + gamma b k'phi)(z/b)^n  (Reece, Eq. 3.12 / 4.14, through
  :func:`terra_ros.core.model.reece_pressure`).  The cohesive term c k'c is kept only if the
  data ask for it (an F-test on the pooled plates).
* b-scaling: with c = 0 the Reece law says p(z) = gamma k'phi b^(1-n) z^n, so at a fixed sinkage
  the pressure scales with b^(1-n).  Fitting ln p = ln a_D + n ln z with a common n, the slope
  m of ln a_D against ln b is compared with 1 - n.
* The pressed wheel: Fz0(z) of Eq. 4.9 with a symmetric contact (eta = 1, theta_m = 0) and no
  shear (phi = 0: nothing rolls), again through :func:`model.force_parts`.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy import optimize, stats

from . import model
from .config import ContactParams, SoilParams, WheelParams
from .steady import SteadyInputError

#: samples below this sinkage are left out of the fits (seating of the tool on the surface)
MIN_SINKAGE_M = 1.0e-3


@dataclass
class PressingData:
    plates: dict          # diameter_m -> list of (z array, F array), one per test
    wheel: list           # list of (z, F)


def read_pressing(path: str | Path) -> PressingData:
    """Read ``pressing_tests.csv`` (test, tool, plate_diameter_mm, t_s, sinkage_m, Fz_N).

    Only the loading branch (up to each test's deepest sample) is kept.
    """
    p = Path(path)
    if not p.is_file():
        raise SteadyInputError(f"pressing file not found: {p}")
    with p.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise SteadyInputError(f"{p}: no pressing samples")
    for c in ("test", "tool", "plate_diameter_mm", "sinkage_m", "Fz_N"):
        if c not in rows[0]:
            raise SteadyInputError(f"{p}: missing column {c!r}")
    tests: dict = {}
    for k, r in enumerate(rows):
        try:
            z, f = float(r["sinkage_m"]), float(r["Fz_N"])
        except ValueError:
            raise SteadyInputError(f"{p}: line {k + 2}: sinkage_m/Fz_N not a number") from None
        if not (math.isfinite(z) and math.isfinite(f)):
            raise SteadyInputError(f"{p}: line {k + 2}: sinkage_m/Fz_N not finite")
        if z > 0.5:
            raise SteadyInputError(f"{p}: line {k + 2}: sinkage {z:g} m (millimetres given as metres?)")
        tests.setdefault((r["test"], r["tool"], r["plate_diameter_mm"]), []).append((z, f))
    plates: dict = {}
    wheel = []
    for (name, tool, dia), v in tests.items():
        a = np.array(v)
        a = a[: int(np.argmax(a[:, 0])) + 1]
        if tool == "plate":
            try:
                d = float(dia) * 1e-3
            except ValueError:
                raise SteadyInputError(f"{p}: test {name}: plate diameter {dia!r}") from None
            plates.setdefault(d, []).append((a[:, 0], a[:, 1]))
        else:
            wheel.append((a[:, 0], a[:, 1]))
    return PressingData(plates, wheel)


def _stack(curves, min_z=MIN_SINKAGE_M):
    z = np.concatenate([c[0] for c in curves])
    f = np.concatenate([c[1] for c in curves])
    m = (z >= min_z) & (f > 0)
    return z[m], f[m]


@dataclass
class PlateFit:
    kphi_prime: float
    n: float
    cohesive_Pa: float                     # c k'c (0 unless the data ask)
    cohesion_asked: bool
    cohesion_p_value: float
    rms_rel: float                         # RMS of ln(F_meas / F_fit)
    per_plate: dict                        # D -> {"kphi_prime", "n"} fitted alone
    b_slope: float                         # slope m of ln a_D vs ln b (common n)
    b_slope_se: float
    b_expected: float                      # 1 - n
    b_scaling_holds: bool


def plate_force(z, diameter_m, kphi_prime, n, gamma, cohesive_Pa=0.0):
    b = 0.5 * diameter_m
    soil = SoilParams(kphi_prime=kphi_prime, n=n, gamma_N_per_m3=gamma, c_Pa=cohesive_Pa,
                      kc_prime=1.0 if cohesive_Pa else 0.0)
    return math.pi * diameter_m ** 2 / 4 * model.reece_pressure(z, soil, b)


def fit_plates(data: PressingData, gamma: float) -> PlateFit:
    """k'phi, n (and c k'c if asked) pooled over the plates; the b-scaling verdict."""
    if not data.plates:
        raise SteadyInputError("pressing data hold no plate test")
    sets = {d: _stack(c) for d, c in data.plates.items()}

    def res(x, with_c):
        out = []
        for d, (z, f) in sets.items():
            fm = plate_force(z, d, math.exp(x[0]), x[1], gamma, x[2] if with_c else 0.0)
            out.append(np.log(np.maximum(fm, 1e-12) / f))
        return np.concatenate(out)

    s0 = optimize.least_squares(res, [math.log(100.0), 1.0], args=(False,),
                                bounds=([-5, 0.1], [15, 3.0]))
    s1 = optimize.least_squares(res, [s0.x[0], s0.x[1], 10.0], args=(True,),
                                bounds=([-5, 0.1, 0.0], [15, 3.0, 1e6]))
    npts = s0.fun.size
    rss0, rss1 = float(np.sum(s0.fun ** 2)), float(np.sum(s1.fun ** 2))
    fstat = (rss0 - rss1) / max(rss1 / (npts - 3), 1e-300)
    pval = float(stats.f.sf(max(fstat, 0.0), 1, npts - 3))
    asked = bool(pval < 0.01 and s1.x[2] > 0 and (rss0 - rss1) / rss0 > 0.05)
    best = s1 if asked else s0
    per = {}
    for d, (z, f) in sets.items():
        sl = stats.linregress(np.log(z), np.log(f))
        b = 0.5 * d
        # ln F = ln(A gamma k'phi b^(1-n)) + n ln z
        kp = math.exp(sl.intercept) / (math.pi * d ** 2 / 4 * gamma * b ** (1 - sl.slope))
        per[d] = {"kphi_prime": kp, "n": float(sl.slope)}
    # common n, one intercept per plate: ln p = ln a_D + n ln z
    ds = sorted(sets)
    X, y = [], []
    for k, d in enumerate(ds):
        z, f = sets[d]
        p = f / (math.pi * d ** 2 / 4)
        rows = np.zeros((z.size, len(ds) + 1))
        rows[:, k] = 1.0
        rows[:, -1] = np.log(z)
        X.append(rows)
        y.append(np.log(p))
    X, y = np.vstack(X), np.concatenate(y)
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    n_common = float(coef[-1])
    lb = np.log(0.5 * np.array(ds))
    la = coef[:-1]
    if len(ds) >= 3:
        reg = stats.linregress(lb, la)
        slope, se = float(reg.slope), float(reg.stderr)
    else:
        slope, se = float((la[-1] - la[0]) / (lb[-1] - lb[0])), float("nan")
    expected = 1.0 - n_common
    holds = bool(abs(slope - expected) <= 2 * (se if math.isfinite(se) else 0.05) + 0.05)
    return PlateFit(math.exp(best.x[0]), float(best.x[1]), float(best.x[2]) if asked else 0.0,
                    asked, pval, float(np.sqrt(np.mean(best.fun ** 2))), per, slope, se,
                    expected, holds)


#: contact of a wheel pressed straight down: symmetric, peak stress at the bottom
PRESSED_CONTACT = ContactParams(eta=1.0, b0=0.0, b1=0.0)


def pressed_wheel_force(z, wheel: WheelParams, kphi_prime, n, gamma, nodes=16):
    """Fz0(z) of a wheel pressed without rolling (Eq. 4.9, symmetric contact, no shear)."""
    soil = SoilParams(kphi_prime=kphi_prime, n=n, gamma_N_per_m3=gamma, phi_deg=0.0)
    return model.force_parts(np.asarray(z, float), 0.0, wheel, soil, PRESSED_CONTACT,
                             nodes).normal_force_N


@dataclass
class WheelPressFit:
    kphi_prime: float
    n: float
    rms_rel: float


def fit_pressed_wheel(data: PressingData, wheel: WheelParams, gamma: float) -> WheelPressFit:
    if not data.wheel:
        raise SteadyInputError("pressing data hold no wheel test")
    z, f = _stack(data.wheel)
    z = np.minimum(z, 0.98 * wheel.radius_m)

    def res(x):
        return np.log(np.maximum(pressed_wheel_force(z, wheel, math.exp(x[0]), x[1], gamma),
                                 1e-12) / f)

    s = optimize.least_squares(res, [math.log(100.0), 1.0], bounds=([-5, 0.1], [15, 3.0]))
    return WheelPressFit(math.exp(s.x[0]), float(s.x[1]), float(np.sqrt(np.mean(s.fun ** 2))))


def static_sinkage_pressed(load_N, wheel, kphi_prime, n, gamma) -> float:
    """Sinkage of the pressed wheel under a load (model)."""
    top = 0.98 * wheel.radius_m
    g = lambda z: float(pressed_wheel_force(np.array([z]), wheel, kphi_prime, n, gamma)[0]) - load_N
    if g(top) < 0:
        return float("nan")
    return float(optimize.brentq(g, 1e-7, top, xtol=1e-10))


def measured_pressed_sinkage(data: PressingData, load_N: float) -> tuple[float, float]:
    """Mean and std over the wheel tests of the sinkage where F first reaches the load."""
    zs = []
    for z, f in data.wheel:
        fm = np.maximum.accumulate(f)
        if fm[-1] >= load_N:
            zs.append(float(np.interp(load_N, fm, z)))
    if not zs:
        return float("nan"), float("nan")
    return float(np.mean(zs)), float(np.std(zs, ddof=1)) if len(zs) > 1 else 0.0
