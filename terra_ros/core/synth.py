"""Contract-only test sources: data the estimator (or any consumer) gets from OUTSIDE.

The virtual testbed simulates a wheel on a soil drawn at random, with a rear ratio eta and a
sensor filter the source does not declare; the result is written the way a real source would
write it (CONTRACT.md): the /testbed/config document carries ONLY the contract's keys
(wheel, rig, run, soil_prior, optionally ``channels``), the soil_prior is off the truth
(k'phi +-30 %, phi +-4 deg, K +-40 %, signs drawn), and channels the source "does not
measure" are NaN or their topic is left out.

Used by the estimator tests and benchmarks (issue 9) and meant for reuse (helpers 12/15)::

    d = draw_source(np.random.default_rng(1))           # soil, eta, wheel, filter, seed
    truth_cfg, blk = simulate_source(d, duration_s=12)
    doc = contract_document(truth_cfg, d)               # only the contract's keys
    arrays = drop_channels(blk, "torque_nan")           # what the source measures
    write_contract_bag(path, blk, doc, mode="no_sinkage")
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .config import TestbedConfig, load_config
from .samples import CHANNELS, SAMPLE_FIELDS

#: preset per wheel kind (shipped configs; their soil/eta are replaced by the draw)
WHEEL_PRESETS = {"smooth": "smooth_wheel.yaml", "grouser": "grouser_16x10.yaml"}
#: ranges of the draws (issue 9)
KPHI_RANGE = (40.0, 120.0)
PHI_RANGE_DEG = (24.0, 36.0)
K_RANGE_M = (0.010, 0.050)
ETA_RANGE = (0.5, 1.35)
#: prior offsets from the truth (issue 15's rule for estimator tests)
PRIOR_OFFSETS = {"kphi_rel": 0.30, "phi_deg": 4.0, "K_rel": 0.40}
#: what a source may leave out
MODES = ("all", "torque_nan", "dp_nan", "no_sinkage")


@dataclass(frozen=True)
class SourceDraw:
    """One random source: the truth and how it is hidden."""

    wheel: str                   # "smooth" | "grouser"
    kphi_prime: float
    phi_deg: float
    K_m: float
    eta: float
    filtered: bool               # the thesis' Butterworth applied, never declared
    prior_signs: tuple[int, int, int]   # signs of the soil_prior offsets (k'phi, phi, K)
    slip: float
    load_N: float
    seed: int


def draw_source(rng: np.random.Generator, wheel: str | None = None, filtered: bool | None = None,
                slip: float | None = None) -> SourceDraw:
    """A soil k'phi 40-120, phi 24-36 deg, K 10-50 mm (log-uniform), eta 0.5-1.35."""
    w = wheel or ("smooth" if rng.random() < 0.5 else "grouser")
    kphi = float(rng.uniform(*KPHI_RANGE))
    phi = float(rng.uniform(*PHI_RANGE_DEG))
    K = float(math.exp(rng.uniform(math.log(K_RANGE_M[0]), math.log(K_RANGE_M[1]))))
    eta = float(rng.uniform(*ETA_RANGE))
    filt = bool(rng.random() < 0.5) if filtered is None else bool(filtered)
    signs = tuple(int(s) for s in rng.choice([-1, 1], size=3))
    sl = float(rng.uniform(0.2, 0.6)) if slip is None else float(slip)
    load = 15.0 if w == "smooth" else float(rng.choice([48.0, 66.0]))
    return SourceDraw(w, kphi, phi, K, eta, filt, signs, sl, load, int(rng.integers(0, 2**31 - 1)))


def truth_config(d: SourceDraw, config_dir: str | Path | None = None) -> TestbedConfig:
    """The testbed configuration that generates the source (the hidden truth)."""
    base = Path(config_dir) if config_dir else Path(__file__).resolve().parents[2] / "config"
    cfg = load_config(base / WHEEL_PRESETS[d.wheel]).with_overrides(
        load_N=d.load_N, slip=d.slip, eta=d.eta)
    cfg = replace(cfg, soil=replace(cfg.soil, kphi_prime=d.kphi_prime, phi_deg=d.phi_deg, K_m=d.K_m),
                  sensor=replace(cfg.sensor, enabled=True, filter_enabled=d.filtered))
    return cfg


def simulate_source(d: SourceDraw, duration_s: float = 12.0, effects=(),
                    config_dir: str | Path | None = None):
    """(truth config, SampleBlock) of one draw."""
    from .testbed import simulate
    cfg = truth_config(d, config_dir)
    return cfg, simulate(cfg, duration_s=duration_s, seed=d.seed, effects=effects)


def prior_soil(cfg: TestbedConfig, d: SourceDraw) -> dict:
    """soil_prior off the truth: k'phi x (1 +- 0.3), phi +- 4 deg, K x (1 +- 0.4)."""
    sk, sp, sK = d.prior_signs
    s = cfg.soil
    return {"phi_deg": s.phi_deg + sp * PRIOR_OFFSETS["phi_deg"],
            "K_m": s.K_m * (1.0 + sK * PRIOR_OFFSETS["K_rel"]),
            "kphi_prime": s.kphi_prime * (1.0 + sk * PRIOR_OFFSETS["kphi_rel"]),
            "n": s.n, "gamma_N_per_m3": s.gamma_N_per_m3, "c_Pa": s.c_Pa, "kc_prime": s.kc_prime}


def contract_document(cfg: TestbedConfig, d: SourceDraw, channels=None) -> dict:
    """The /testbed/config of a source that declares only the contract's keys.

    No eta, no filter, no dynamic coefficients; the rig section is the contract's (load,
    moving mass, damping)."""
    doc = {
        "wheel": {"radius_m": cfg.wheel.radius_m, "width_m": cfg.wheel.width_m,
                  "grousers": {"count": cfg.wheel.grouser_count,
                               "height_m": cfg.wheel.grouser_height_m}},
        # the rig section as CONTRACT.md shows it: the load and the vertical dynamics
        "rig": {"normal_load_N": cfg.rig.normal_load_N, "moving_mass_kg": cfg.rig.moving_mass_kg,
                "damping_Ns_per_m": cfg.rig.damping_Ns_per_m},
        "run": {"slip": cfg.run.slip, "wheel_speed_rad_s": cfg.run.wheel_speed_rad_s,
                "sample_rate_Hz": cfg.run.sample_rate_Hz},
        "soil_prior": prior_soil(cfg, d),
    }
    if channels is not None:
        doc["channels"] = list(channels)
    return doc


def declared_config(doc: dict) -> TestbedConfig:
    """What a consumer makes of the document (through YAML, as from a bag or topic)."""
    import yaml
    from .config import config_from_contract_yaml
    return config_from_contract_yaml(yaml.safe_dump(doc))


def drop_channels(block, mode: str = "all") -> dict:
    """The block's sample arrays as the source would publish them (``MODES``)."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)} (got {mode!r})")
    out = {f: np.asarray(getattr(block, f), float).copy() for f in SAMPLE_FIELDS}
    gone = {"torque_nan": "torque_Nm", "dp_nan": "drawbar_pull_N", "no_sinkage": "sinkage_m"}.get(mode)
    if gone:
        out[gone][:] = np.nan
    return out


def measured_in(mode: str) -> tuple[str, ...]:
    gone = {"torque_nan": "torque_Nm", "dp_nan": "drawbar_pull_N", "no_sinkage": "sinkage_m"}.get(mode)
    return tuple(ch for ch in CHANNELS if ch != gone)


def write_contract_bag(path, block, doc: dict, mode: str = "all", overwrite: bool = False,
                       topic_offset_ns=None, topic_every=None, truth: dict | None = None):
    """A contract bag as the source writes it: NaN fields, no /wheel/sinkage for
    ``no_sinkage``, optionally topics on their own clocks/rates.  No /sim/ topics unless
    ``truth`` is given (then /sim/truth only)."""
    from .bagio import SINKAGE, write_bag
    arrays = drop_channels(block, mode)
    blk = replace(block, **{k: v for k, v in arrays.items() if k != "t_s"})
    omit = (SINKAGE,) if mode == "no_sinkage" else ()
    return write_bag(path, blk, doc, truth=truth, overwrite=overwrite, truth_samples=False,
                     omit_topics=omit, topic_offset_ns=topic_offset_ns, topic_every=topic_every)
