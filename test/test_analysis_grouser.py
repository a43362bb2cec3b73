"""The analysis on grouser data (issue 12): harmonics are named as harmonics, the declared
grouser term's shape mismatch is a model-form residual (not an undeclared effect), effective
samples come from the residual itself (an undeclared filter cannot inflate the evidence),
and the soil's phi-K ridge is reported.  Short: unit checks plus one 8 s generated bag."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from terra_ros.core.analysis import RunData, analyze
from terra_ros.core.analysis.data import independent_fraction
from terra_ros.core.analysis.diagnose import base_frequencies, diagnose, name_line
from terra_ros.core.analysis.effect_bags import generated_run
from terra_ros.core.testbed import CHANNELS

WW = 0.91
BASES = [("grouser", "grouser passing n_g*omega_w (n_g=16)", 16 * WW), ("wheel", "wheel rotation", WW)]


@pytest.mark.parametrize("k", [1, 2, 3, 4, 7, 11])
def test_any_integer_multiple_of_the_grouser_frequency_is_named_a_harmonic(k):
    f = k * 16 * WW * (1 + 0.004)
    key, kk, label, f_law = name_line(f, 0.01, 0.45, BASES)
    assert (key, kk) == ("grouser", k)
    assert f_law == pytest.approx(k * 16 * WW)
    assert label.startswith("grouser passing")


def test_a_line_between_harmonics_is_not_named():
    # 2.5 x n_g omega_w: no multiple of the grouser frequency; omega_w's comb (0.91 rad/s) is
    # too dense at this tolerance to claim it (k > 4 and tol > omega_w / 4)
    assert name_line(2.5 * 16 * WW, 0.05, 0.45, BASES) is None
    # the wheel rotation and its low multiples are still named
    assert name_line(2 * WW * 1.01, 0.01, 0.45, BASES)[:2] == ("wheel", 2)


def test_independent_fraction_from_the_residual_itself():
    rng = np.random.default_rng(4)
    white = rng.normal(size=8000)
    assert independent_fraction(white) > 0.8
    b, a = signal.butter(2, 5.0 / 500.0)
    low = signal.lfilter(b, a, white)
    # 2nd-order Butterworth at 5 Hz, 1 kHz: about 2 * 1.11 * 5 / 1000 = 0.011 (noise bandwidth)
    assert 0.7 * 0.0111 < independent_fraction(low) < 1.6 * 0.0111


@pytest.fixture(scope="module")
def grouser_run():
    """16 x 10 mm, 8 s: soil off the preset, random eta, filtered but the filter undeclared."""
    block, declared, truth = generated_run("16x10", seed=3, effect="none", duration_s=8.0)
    assert declared["sensor"]["filtered"] is False
    return RunData.from_block(block, declared), truth


def test_declared_grouser_shape_is_a_model_form_residual(grouser_run):
    data, _ = grouser_run
    assert [b[0] for b in base_frequencies(data)] == ["grouser", "wheel"]
    # the declared model's residual on this run: a comb of grouser harmonics (the filter
    # was not declared, so the model's jumps are not smoothed like the data's)
    from terra_ros.core.analysis.fitting import Evaluator, fit_declared
    ev = Evaluator(data)
    base, th, pred = fit_declared(ev)
    d = diagnose(data, ev.residuals(pred), ev.used, independence=ev.independence)
    assert d.model_form, "expected lines at multiples of n_g omega_w"
    assert all(p.base == "grouser" and p.harmonic >= 1 for p in d.model_form)
    assert all(p.base != "grouser" for p in d.peaks)
    assert all(p.frequency_sigma_rad_s > 0 for p in d.model_form)
    # effective samples: the data are 5 Hz filtered, so far fewer than the samples
    for ch in CHANNELS:
        assert ev.independence[ch] < 0.05, (ch, ev.independence[ch])


def test_no_effect_on_a_clean_grouser_run_and_the_ridge_is_reported(grouser_run):
    data, truth = grouser_run
    res = analyze(data)
    assert res["conclusion"] == "no significant unexplained effect", res["screened"]
    assert res["model_form_residuals"]
    n_test = int(res["_internal"]["ev"].test.sum())
    assert res["split"]["n_eff_held_out"] < 0.05 * n_test
    post = res["declared_model"]["soil_posterior"]
    assert set(post) >= {"phi_K_correlation", "phi_K_ridge", "determined_combination"}
    assert -1.0 <= post["phi_K_correlation"] <= 1.0
    # MAP with the declared prior: the soil stays in a physical range (no slide to 10 deg)
    fit = res["declared_model"]["fitted"]
    assert 18.0 < fit["phi_deg"] < 38.0
    assert math.isfinite(fit["K_m"]) and 0.005 < fit["K_m"] < 0.2
