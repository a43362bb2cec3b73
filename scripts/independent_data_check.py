#!/usr/bin/env python3
"""The estimator on data its own measurement model did not make (issue 15, item 4).

    .venv/bin/python scripts/independent_data_check.py        # every case, ~1 min idle

Cases (smooth wheel, 15 N; declared prior off the truth: k'phi +30 %, phi -4 deg, K +40 %):
  independent      test/independent_wheel.py (scipy quad, no code shared with model.py)
  b1 0.6 declared 0.2   the same, made with another peak-stress coefficient (Eq. 3.16)
  augmented        the virtual testbed with --model augmented, declared as the thesis model
each at one slip (0.5, 10 s) and over a slip sweep (0.25/0.5/0.75, 5 s each).  The rule: the
estimates meet their targets with honest sigma (truth inside 2 sigma), or the health names
the misfit.  A case that does neither is printed as SILENT MISFIT (exit 1).
"""
from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
for p in (REPO, REPO / "test"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

import independent_wheel as iw  # noqa: E402
from terra_ros.core.config import load_config  # noqa: E402
from terra_ros.core.estimator import OnlineEstimator, Sample  # noqa: E402

#: targets for "meets its target" (k'phi, K relative; phi absolute, degrees)
TARGETS = {"kphi_prime": 0.10, "K_m": 0.40, "phi_deg": 4.0}


def offset_prior(soil):
    """The declared soil_prior: k'phi +30 %, phi -4 deg, K +40 % from the truth."""
    return replace(soil, kphi_prime=soil.kphi_prime * 1.3, phi_deg=soil.phi_deg - 4.0,
                   K_m=soil.K_m * 1.4)


def feed(declared_cfg, data):
    """Run the online estimator over arrays keyed like Sample; (estimate, (level, why))."""
    est = OnlineEstimator(declared_cfg)
    for i in range(len(data["t_s"])):
        est.update(Sample(*(float(data[f][i]) for f in Sample._fields)))
    return est.estimate(), est.health(time.monotonic())


def smooth_250Hz(slip):
    cfg = load_config(REPO / "config" / "smooth_wheel.yaml").with_overrides(slip=slip)
    return replace(cfg, run=replace(cfg.run, sample_rate_Hz=250.0),
                   sensor=replace(cfg.sensor, enabled=False))


def misses(est, truth_soil) -> list[str]:
    """The soil estimates that miss their target or have the truth outside 2 sigma."""
    out = []
    for name, tv in (("kphi_prime", truth_soil.kphi_prime), ("phi_deg", truth_soil.phi_deg),
                     ("K_m", truth_soil.K_m)):
        v, s = est.values[name]
        lim = TARGETS[name] if name == "phi_deg" else TARGETS[name] * tv
        if abs(v - tv) > 2 * s or abs(v - tv) > lim:
            out.append(f"{name} {v:.4g} +- {s:.2g} (truth {tv:.4g}, {(v - tv) / s:+.1f} sigma)")
    return out


def case_data(kind: str, slips, seconds):
    """(declared cfg, arrays, truth soil) of one case."""
    cfg = smooth_250Hz(slips[0])
    if kind == "augmented":
        from terra_ros.core.augmented import augmented_effects
        from terra_ros.core.estimator import simulate_slip_sweep
        cfg = replace(cfg, run=replace(cfg.run, sample_rate_Hz=1000.0),
                      sensor=replace(cfg.sensor, enabled=True))
        blk = simulate_slip_sweep(cfg, slips, seconds, seed=3, effects=augmented_effects(cfg))
        data = {f: getattr(blk, f) for f in Sample._fields}
    else:
        truth = cfg if kind == "independent" else replace(cfg, contact=replace(cfg.contact, b1=0.6))
        data = iw.synthetic_run(truth, slips, seconds, rate_Hz=250.0, seed=1)
    return replace(cfg, soil=offset_prior(cfg.soil)), data, cfg.soil


def main() -> int:
    silent = 0
    for kind in ("independent", "b1 0.6 declared 0.2", "augmented"):
        for label, slips, secs in (("one slip 0.5", [0.5], 10.0),
                                   ("sweep 0.25/0.5/0.75", [0.25, 0.5, 0.75], 5.0)):
            t0 = time.perf_counter()
            declared, data, truth = case_data(kind.split()[0], slips, secs)
            est, (level, why) = feed(declared, data)
            bad = misses(est, truth)
            verdict = ("targets met" if not bad else
                       "misfit named" if level != "OK" and "mismatch" in why else "SILENT MISFIT")
            silent += verdict == "SILENT MISFIT"
            vals = ", ".join(f"{n} {est.values[n][0]:.4g} +- {est.values[n][1]:.2g}"
                             for n in ("kphi_prime", "phi_deg", "K_m", "amplitude_Pa", "omega_rad_s"))
            print(f"{kind:<20} {label:<20} {verdict:<14} {vals}; held {list(est.held)}; "
                  f"health {level}: {why} ({time.perf_counter() - t0:.0f} s)", flush=True)
            for b in bad:
                print(f"{'':<42}off: {b}")
    return 1 if silent else 0


if __name__ == "__main__":
    sys.exit(main())
