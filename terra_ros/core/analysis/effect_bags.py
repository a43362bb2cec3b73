"""Bags that hold effects their ``/testbed/config`` does not declare (tests and examples).

Each bag is simulated by the project's virtual testbed with one effect from
:mod:`terra_ros.core.effects` injected through the effects hook, and written with
:func:`terra_ros.core.bagio.write_bag`.  The declared configuration is only the preset
(``contract_config_dict``); the effect and its parameters go to ``/sim/truth`` (which the
analysis never reads).
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from .. import bagio
from .. import effects as fx
from ..config import config_to_dict, contract_config_dict, load_config
from ..testbed import simulate

CONFIG_DIR = Path(__file__).resolve().parents[3] / "config"

#: name -> (preset, overrides, effect factory(cfg), kind, declare_dynamic, default duration)
SPECS = {
    "none": ("smooth_wheel", {}, lambda cfg: [], None, True, 15.0),
    "runout": ("smooth_wheel", {}, lambda cfg: [fx.WheelRunout(80e-6, 0.7, 1, cfg.run.wheel_speed_rad_s)],
               "periodic", True, 20.0),
    "excavation": ("smooth_wheel", {"slip": 0.75}, lambda cfg: [fx.ProgressiveSinkage(2e-5)],
                   "trend", True, 15.0),
    "friction": ("smooth_wheel", {}, lambda cfg: [fx.GuideFriction(1.5, 2.5)], "friction", True, 15.0),
    "density": ("smooth_wheel", {}, lambda cfg: [fx.TerrainDensityVariation(0.04, 0.05, seed=2)],
                "stochastic", True, 15.0),
    "soil_change": ("smooth_wheel", {}, lambda cfg: [fx.SoilChange(5.0, 1.15)], "step", True, 15.0),
    # the thesis' own effect, undeclared: a grouser wheel analysed with the classic model
    "undeclared_oscillation": ("grouser_16x10", {}, lambda cfg: [], "periodic", False, 12.0),
}


def make_effect_bag(name: str, out, duration_s: float | None = None, seed: int = 1,
                    overwrite: bool = False) -> dict:
    """Simulate spec ``name`` with sensor noise + the 5 Hz filter and write the bag at ``out``.

    Returns the truth: {"effect": name, "kind", "effects": [repr], "parameters",
    "frequency_rad_s", "declared": /testbed/config dict}.
    """
    if name not in SPECS:
        raise KeyError(f"unknown effect bag {name!r} (choose from {', '.join(SPECS)})")
    preset, over, make, kind, declare_dyn, dur = SPECS[name]
    dur = dur if duration_s is None else duration_s
    cfg = load_config(CONFIG_DIR / f"{preset}.yaml").with_overrides(duration_s=dur, **over)
    cfg = replace(cfg, sensor=replace(cfg.sensor, enabled=True))
    effects = make(cfg)
    block = simulate(cfg, seed=seed, effects=effects)
    declared = contract_config_dict(cfg, declare_dynamic=declare_dyn)
    freq = next((e.frequency_rad_s for e in effects if e.frequency_rad_s is not None), None)
    if name == "undeclared_oscillation":
        freq = cfg.wheel.grouser_count * cfg.run.wheel_speed_rad_s
    truth = {"effect": name, "kind": kind, "effects": [repr(e) for e in effects],
             "parameters": [e.parameters() for e in effects], "frequency_rad_s": freq,
             "seed": seed, "simulation": config_to_dict(cfg), "declared_dynamic": declare_dyn}
    bagio.write_bag(out, block, declared, truth=truth, overwrite=overwrite, truth_samples=False)
    return {**truth, "declared": declared}
