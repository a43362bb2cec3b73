"""Runs holding effects shaped unlike the analysis' catalogue (issue 15, item 5).

The catalogue fits friction as ``F_c tanh(v / 2e-4)``, a soil change with a 0.2 s linear
ramp, runout exactly at the wheel speed and a density variation with a Gaussian spectrum.
Data from the field do not oblige.  The runs here inject, on the smooth wheel:

``stick_slip``      guide friction with a break-away (Stribeck) level twice the Coulomb level
                    and another regularisation velocity (5e-4 m/s);
``arctan_friction`` Coulomb friction regularised with arctan instead of tanh;
``soil_ramp``       a soil change with a raised-cosine ramp of 0-5 s;
``runout_drift``    growing rim runout on a rig whose wheel speed drifts by 3-6 % through
                    the run (:func:`drift_wheel_speed`): the runout stays locked to the wheel
                    angle, its frequency in time drifts;
``density_exp``     a terrain-fixed density variation with an exponential covariance
                    (Lorentzian spectrum) instead of a Gaussian one;
``runout_and_step`` two effects at once: growing runout and a ramped soil change.

The soil is drawn off the preset (k'phi x e^U(-0.3, 0.3), phi +- 4 deg, K x e^U(-0.4, 0.4)),
eta +- 0.2, slip U(0.2, 0.6); sensor noise and the 5 Hz filter are applied and the filter is
not declared; the declared soil_prior is the preset's.  ``EXPECTED`` is the kind (or kinds)
the analysis should report.  ``scripts/analysis_shapes.py`` runs them over seeds and counts.
"""
from __future__ import annotations


import numpy as np

from .. import effects as fx
from ..config import contract_config_dict, load_config
from ..testbed import simulate
from .effect_bags import (CONFIG_DIR, ArctanFriction, GrowingRunout, RaisedCosineSoilChange,
                          off_preset_run)

#: injected shape -> the kinds the analysis should report (sorted)
EXPECTED = {"none": (), "stick_slip": ("friction",), "arctan_friction": ("friction",),
            "soil_ramp": ("step",), "runout_drift": ("periodic",),
            "density_exp": ("stochastic",), "runout_and_step": ("periodic", "step")}


def drift_wheel_speed(block, drift: float):
    """The run as it would be measured with a wheel speed that drifts linearly through it,
    omega_w(t) = omega_0 (1 + drift t / T), at the same slip (a rig whose speed control
    wanders).  Everything locked to the wheel angle (runout, grousers) moves with it: the
    samples are the same states met at the angle psi(t) = omega_0 (t + drift t^2 / 2T),
    resampled on the uniform clock; the joint velocity and the carriage speed carry the
    drift.  Time-locked parts (the rig's vertical dynamics, the sensor filter) are stretched
    by the same few per cent, which the drift implies anyway to first order."""
    from ..testbed import SampleBlock
    t = np.asarray(block.t_s, float)
    T = float(t[-1] - t[0]) or 1.0
    u = t - t[0]
    t_old = t[0] + u + 0.5 * drift * u * u / T          # where the constant-speed run was
    keep = t_old <= t[-1]
    scale = 1.0 + drift * u[keep] / T
    out = {}
    for name in SampleBlock.__dataclass_fields__:
        if name == "t_s":
            out[name] = t[keep]
        else:
            out[name] = np.interp(t_old[keep], t, np.asarray(getattr(block, name), float))
    out["wheel_speed_rad_s"] = out["wheel_speed_rad_s"] * scale
    out["carriage_speed_m_s"] = out["carriage_speed_m_s"] * scale
    return SampleBlock(**out)


class ExponentialDensityVariation(fx.TerrainDensityVariation):
    """As the catalogue's density variation, with an exponential covariance exp(-|d| / L)
    (wavenumbers from a Cauchy distribution of scale 1/L: a Lorentzian spectrum, rougher at
    short wavelengths than the Gaussian one)."""

    name = "terrain_density_variation_exp"

    def __init__(self, std: float, correlation_length_m: float, seed: int = 0, modes: int = 64):
        super().__init__(std, correlation_length_m, seed, modes)
        rng = np.random.default_rng([seed, 7])
        self._k = rng.standard_cauchy(modes) / self.correlation_length_m
        self._k = np.clip(self._k, -200.0 / self.correlation_length_m,
                          200.0 / self.correlation_length_m)


def _injected(shape: str, cfg, rng, duration_s: float) -> list:
    W, ww = cfg.rig.normal_load_N, cfg.run.wheel_speed_rad_s

    def runout():
        return GrowingRunout(rng.uniform(80e-6, 150e-6), rng.uniform(0, 2 * np.pi),
                             rng.uniform(0.0, 0.4), duration_s, ww)

    def step():
        ramp = float(rng.choice([0.0, 2.5, 5.0]))
        at = rng.uniform(3.0, max(3.1, 0.5 * duration_s - ramp))
        ratio = rng.choice([rng.uniform(0.8, 0.88), rng.uniform(1.12, 1.25)])
        return RaisedCosineSoilChange(at, ratio, ramp)

    if shape == "none":
        return []
    if shape == "stick_slip":
        fc = rng.uniform(0.03, 0.06) * W
        return [fx.GuideFriction(fc, stiction_N=2.0 * fc, velocity_scale_m_s=5e-4,
                                 stribeck_velocity_m_s=1e-3)]
    if shape == "arctan_friction":
        return [ArctanFriction(rng.uniform(0.03, 0.06) * W)]
    if shape == "soil_ramp":
        return [step()]
    if shape == "runout_drift":
        return [runout()]
    if shape == "density_exp":
        return [ExponentialDensityVariation(rng.uniform(0.04, 0.07), rng.uniform(0.01, 0.02),
                                            seed=int(rng.integers(1 << 30)))]
    if shape == "runout_and_step":
        return [runout(), step()]
    raise KeyError(f"unknown shape {shape!r} (choose from {', '.join(EXPECTED)})")


def shaped_run(shape: str, seed: int, duration_s: float = 20.0, preset: str = "smooth_wheel"):
    """(SampleBlock, declared /testbed/config dict, truth dict) of one run (module docstring)."""
    if shape not in EXPECTED:
        raise KeyError(f"unknown shape {shape!r} (choose from {', '.join(EXPECTED)})")
    rng = np.random.default_rng([15, seed, list(EXPECTED).index(shape)])
    base = load_config(CONFIG_DIR / f"{preset}.yaml")
    declared_cfg, truth_cfg, soil, eta, slip = off_preset_run(base, rng, duration_s)
    effects = _injected(shape, truth_cfg, rng, duration_s)
    block = simulate(truth_cfg, seed=int(seed), effects=effects)
    drift = 0.0
    if shape == "runout_drift":
        drift = float(rng.choice([-1, 1]) * rng.uniform(0.03, 0.06))
        block = drift_wheel_speed(block, drift)
    declared = contract_config_dict(declared_cfg)
    declared["sensor"]["filtered"] = False          # filtered, but not declared
    truth = {"shape": shape, "seed": int(seed), "expected": list(EXPECTED[shape]),
             "effects": [repr(e) for e in effects],
             "wheel_speed_drift": drift,
             "frequencies_rad_s": [e.frequency_rad_s * (1.0 + 0.5 * drift) for e in effects
                                   if getattr(e, "frequency_rad_s", None)],
             "soil": {"kphi_prime": soil.kphi_prime, "phi_deg": soil.phi_deg, "K_m": soil.K_m},
             "eta": eta, "slip": slip}
    return block, declared, truth
