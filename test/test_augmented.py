"""The augmented model (issue 6): its effects, its parameter file, and that it keeps the means."""
from __future__ import annotations

import contextlib
import io
import json
import math

import numpy as np
import pytest
import yaml

from terra_ros.cli import main
from terra_ros.core import model
from terra_ros.core.augmented import (AugmentedParams, GuideFriction, Runout, StressFluctuation,
                                      augmented_effects, load_params, params_from_dict,
                                      unit_field)
from terra_ros.core.config import ConfigError, load_config
from terra_ros.core.testbed import static_sinkage

from conftest import REPO


def _sim_json(*args):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["sim", *args, "--json"])
    assert rc == 0
    return json.loads(buf.getvalue())


def test_field_is_deterministic_gaussian_correlated_and_unit_rms():
    f1, du = unit_field(3, 0.004)
    f2, _ = unit_field(3, 0.004)
    f3, _ = unit_field(4, 0.004)
    assert np.array_equal(f1, f2)
    assert not np.allclose(f1, f3)
    assert math.isclose(float(np.sqrt(np.mean(f1 ** 2))), 1.0, rel_tol=1e-9)
    assert abs(float(np.mean(f1))) < 0.05
    # correlation exp(-(lag/ell)^2): e^-1 at one correlation length, ~0 at three
    lag = int(round(0.004 / du))
    r1 = float(np.mean(f1 * np.roll(f1, lag)))
    r3 = float(np.mean(f1 * np.roll(f1, 3 * lag)))
    assert abs(r1 - math.exp(-1.0)) < 0.05
    assert abs(r3) < 0.05


def test_fluctuation_scales_with_the_wheels_own_density_term():
    """Grouser wheel (k'a = 0.03, Table 5.1): rms = kappa gamma l_c k'a / 2.0, i.e. 1.5 % of
    the smooth wheel's scale at the same l_c (issue 12)."""
    cfg = load_config(REPO / "config/grouser_16x10.yaml").with_overrides(load_N=48, slip=0.35)
    p = AugmentedParams(fluctuation_rms_over_gamma_lc=0.4, correlation_length_m=0.002,
                        coulomb_friction_N=0.0, runout_m=0.0)
    fl = next(e for e in augmented_effects(cfg, p) if isinstance(e, StressFluctuation))
    z = static_sinkage(cfg)
    r = cfg.wheel.radius_m
    lc = (model.entry_angle(z, r) - model.exit_angle(z, r, cfg.contact.eta)) * r
    assert math.isclose(fl.rms_Pa, 0.4 * cfg.soil.gamma_N_per_m3 * lc * 0.03 / 2.0, rel_tol=1e-9)


def test_fluctuation_scale_is_kappa_gamma_lc_and_follows_the_rim():
    cfg = load_config(REPO / "config/smooth_wheel.yaml").with_overrides(load_N=48, slip=0.5, eta=0.5)
    p = AugmentedParams(fluctuation_rms_over_gamma_lc=0.2, correlation_length_m=0.005,
                        coulomb_friction_N=1.5, runout_m=42e-6, seed=7)
    eff = augmented_effects(cfg, p)
    kinds = {type(e) for e in eff}
    assert kinds == {StressFluctuation, GuideFriction, Runout}
    fl = next(e for e in eff if isinstance(e, StressFluctuation))
    z = static_sinkage(cfg)
    r = cfg.wheel.radius_m
    lc = (model.entry_angle(z, r) - model.exit_angle(z, r, cfg.contact.eta)) * r
    assert math.isclose(fl.rms_Pa, 0.2 * cfg.soil.gamma_N_per_m3 * lc, rel_tol=1e-9)
    # driven by the wheel angle (rim distance), not by time or the terrain distance
    ang = np.linspace(0.0, 200.0, 200001)
    t = np.zeros_like(ang)
    a = fl.extra_pressure_Pa(t, np.zeros_like(ang), ang)
    b = fl.extra_pressure_Pa(t + 5.0, np.full_like(ang, 0.3), ang)
    assert np.array_equal(a, b)
    assert math.isclose(float(np.sqrt(np.mean(a ** 2))), fl.rms_Pa, rel_tol=0.1)
    # the other two pieces
    ro = next(e for e in eff if isinstance(e, Runout))
    assert np.allclose(ro.sinkage_offset_m(t[:5], t[:5], np.full(5, math.pi / 2)), 42e-6)
    gf = next(e for e in eff if isinstance(e, GuideFriction)).guide_friction
    assert gf(1e-2, 0.0) > 0.99 * 1.5 and gf(-1e-2, 0.0) < -0.99 * 1.5
    assert gf(0.0, 5.0) == 0.0
    assert 0 < gf(p.friction_velocity_m_s * 0.1, 0.0) < 0.15 * 1.5


def test_zero_parameters_give_no_effects_and_the_thesis_model():
    cfg = load_config(REPO / "config/smooth_wheel.yaml")
    p = AugmentedParams(fluctuation_rms_over_gamma_lc=0.0, coulomb_friction_N=0.0, runout_m=0.0)
    assert augmented_effects(cfg, p) == []


@pytest.mark.parametrize("preset,load,slip,eta", [
    ("config/smooth_wheel.yaml", 15.0, 0.25, 0.85),
    ("config/smooth_wheel.yaml", 48.0, 0.5, 0.5),
    ("config/grouser_16x10.yaml", 66.0, 0.35, 1.15),
])
def test_means_stay_those_of_the_thesis_model(preset, load, slip, eta):
    """--model augmented must not buy RMS by moving the means the thesis validated."""
    common = ["--config", str(REPO / preset), "--load", str(load), "--slip", str(slip),
              "--eta", str(eta), "--duration", "20"]
    th = _sim_json(*common, "--model", "thesis")
    au = _sim_json(*common, "--model", "augmented")
    for ch in ("sinkage_m", "drawbar_pull_N", "normal_force_N", "torque_Nm"):
        assert au["mean"][ch] == pytest.approx(th["mean"][ch], rel=0.03), ch
    # ... and the augmentation does act on the oscillations: strongly on the smooth wheel; on
    # a grouser wheel the fluctuation is scaled by that wheel's k'a (0.03 / 2.0), so only the
    # guide friction and the runout remain and the grouser term dominates (issue 12)
    ratio = au["rms"]["drawbar_pull_N"] / th["rms"]["drawbar_pull_N"]
    if "grouser" in preset:
        assert ratio != 1.0 and abs(ratio - 1.0) < 0.1, ratio
    else:
        assert ratio > 1.1, ratio


def test_packaged_parameters_are_physical_with_units():
    p = load_params()
    assert 0.0 <= p.fluctuation_rms_over_gamma_lc < 1.0    # below the weight of the contact column
    assert 1e-4 <= p.correlation_length_m <= 0.1           # grains to the contact length
    assert 0.0 <= p.coulomb_friction_N < 15.0              # below the lightest published load
    assert p.runout_m == pytest.approx(42e-6)               # the thesis' CMM measurement
    doc = yaml.safe_load((REPO / "terra_ros/data/augmented.yaml").read_text())
    entries = [v for sec in doc["effects"].values() for v in sec.values() if isinstance(v, dict)]
    assert len(entries) == 5
    assert all({"value", "unit", "fitted"} <= set(e) for e in entries)
    assert sum(e["fitted"] for e in entries) == 3          # the parameter count the docs state


def _doc(over=None):
    eff = {"stress_fluctuation": {"rms_over_gamma_lc": {"value": 0.2, "unit": "1"},
                                  "correlation_length": {"value": 0.005, "unit": "m"}},
           "guide_friction": {"coulomb_force": {"value": 2.0, "unit": "N"},
                              "regularisation_velocity": {"value": 3e-4, "unit": "m/s"}},
           "wheel_runout": {"eccentricity": {"value": 4.2e-5, "unit": "m"}}}
    for (sec, key), entry in (over or {}).items():
        if entry is None:
            del eff[sec][key]
        else:
            eff[sec][key] = entry
    return {"effects": eff}


def test_parameter_file_errors_name_the_key():
    assert params_from_dict(_doc()).coulomb_friction_N == 2.0
    with pytest.raises(ConfigError, match="coulomb_force"):
        params_from_dict(_doc({("guide_friction", "coulomb_force"): None}))
    with pytest.raises(ConfigError, match="unit must be 'm'"):
        params_from_dict(_doc({("stress_fluctuation", "correlation_length"):
                                {"value": 5, "unit": "mm"}}))
    with pytest.raises(ConfigError, match="must be >= 0"):
        params_from_dict(_doc({("guide_friction", "coulomb_force"): {"value": -1, "unit": "N"}}))
    with pytest.raises(ConfigError, match="must be a number"):
        params_from_dict(_doc({("wheel_runout", "eccentricity"): {"value": "x", "unit": "m"}}))


def test_cli_bad_parameter_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("effects: [1, 2\n")
    rc = main(["published", "--cell", "4.3", "0.25", "--params", str(bad), "--no-cache"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "malformed YAML" in err[0]
