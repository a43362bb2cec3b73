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
from terra_ros.core.analysis.fitting import ModelFormNuisance, bandwidth_hz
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


def test_bandwidth_from_the_data_themselves():
    rng = np.random.default_rng(1)
    white = rng.normal(size=15000)
    assert bandwidth_hz(white, 1e-3) is None           # white noise: the whole band
    b, a = signal.butter(2, 5.0 / 500.0)
    # 2nd-order 5 Hz low-pass: 20 dB down at about 5 x 10^(20/40) = 15.8 Hz
    assert 9.0 < bandwidth_hz(signal.lfilter(b, a, white), 1e-3) < 20.0


def _comb(ang, ng, amps, phases):
    return sum(a * np.sin(k * ng * ang + p) for k, (a, p) in enumerate(zip(amps, phases), 1))


def test_nuisance_takes_out_a_common_gain_comb_and_leaves_runout_step_and_friction():
    """The declared term's shape error (its k-th grouser harmonic off by a gain common to
    all channels, fitted on the train part) is removed on the whole run; a runout line at
    omega_w and a step are left intact, and so is a comb whose gain differs between the
    channels (what guide friction does: the sinkage is held while the force swings)."""
    dt, n, ng = 1e-3, 16000, 16
    t = np.arange(n) * dt
    ang = WW * t + 0.3
    train = t < 9.6
    model = {"sinkage_m": _comb(ang, ng, [1.0, 0.5, 0.3, 0.2], [0.1, 0.9, 1.3, 2.0]),
             "normal_force_N": _comb(ang, ng, [0.4, 0.8, 0.2, 0.3], [1.0, 0.2, 2.2, 0.4])}
    gain = np.array([0.9 * np.exp(-0.3j), 0.7 * np.exp(-0.6j), 0.5 * np.exp(-0.9j), 0.3 * np.exp(-1.2j)])

    def shaped(ch, g):        # the model's harmonics times g_k, minus the model
        amps = [1.0, 0.5, 0.3, 0.2] if ch == "sinkage_m" else [0.4, 0.8, 0.2, 0.3]
        ph = [0.1, 0.9, 1.3, 2.0] if ch == "sinkage_m" else [1.0, 0.2, 2.2, 0.4]
        return _comb(ang, ng, np.abs(g) * amps, np.angle(g) + ph) - model[ch]

    runout = 0.2 * np.sin(ang + 1.1)
    step = 0.15 * (t > 5.0)
    resid = {"sinkage_m": shaped("sinkage_m", gain) + runout,
             "normal_force_N": shaped("normal_force_N", gain) + step}
    nu = ModelFormNuisance(ang, ng, train, 40, WW, 2 * np.pi * 60.0,
                           sigma={"sinkage_m": 1.0, "normal_force_N": 1.0})
    assert nu.harmonics == int(2 * np.pi * 60.0 // (ng * WW))
    out = nu.remove(resid, model)
    test = ~train
    for ch, keep in (("sinkage_m", runout), ("normal_force_N", step)):
        err = (out[ch] - keep)[test]
        assert np.std(err) < 0.02 * np.std(resid[ch][test] - keep[test]), ch
    desc = nu.describe(resid, model)
    assert [round(g["gain"], 3) for g in desc["data_over_model"][:4]] == \
        pytest.approx(list(np.round(np.abs(gain), 3)), abs=2e-3)
    # friction-like: the channels' harmonics off by different gains -> not a common gain
    fric = {"sinkage_m": shaped("sinkage_m", 0.3 * np.ones(4)),
            "normal_force_N": shaped("normal_force_N", 1.4 * np.ones(4))}
    left = nu.remove(fric, model)
    assert all(np.std(left[ch]) > 0.3 * np.std(fric[ch]) for ch in fric)
    # with a band limit, the harmonics reach up to it and the slow parts are kept
    nb = ModelFormNuisance(ang, ng, train, 40, WW, 2 * np.pi * 60.0, dt=dt, band_hz=12.0)
    assert nb.harmonics == int(2 * np.pi * 12.0 // (ng * WW))
    outb = nb.remove({"x": runout}, {"x": model["sinkage_m"]})["x"]
    mid = (t > 1.0) & (t < 15.0)
    assert np.std((outb - runout)[mid]) < 0.03 * np.std(runout)


@pytest.fixture(scope="module")
def grouser_run():
    """16 x 10 mm, 8 s: soil off the preset, random eta, filtered but the filter undeclared;
    analysed once for every test below."""
    block, declared, truth = generated_run("16x10", seed=3, effect="none", duration_s=8.0)
    assert declared["sensor"]["filtered"] is False
    data = RunData.from_block(block, declared)
    return data, truth, analyze(data)


def test_declared_grouser_shape_is_a_model_form_residual(grouser_run):
    data, _, res = grouser_run
    assert [b[0] for b in base_frequencies(data)] == ["grouser", "wheel"]
    # the declared model's raw residual on this run: a comb of grouser harmonics (the filter
    # was not declared, so the model's jumps are not smoothed like the data's)
    ev, pred = res["_internal"]["ev"], res["_internal"]["pred_before"]
    d = diagnose(data, ev.raw_residuals(pred), ev.used, independence=ev.independence)
    assert d.model_form, "expected lines at multiples of n_g omega_w"
    assert all(p.base == "grouser" and p.harmonic >= 1 for p in d.model_form)
    assert all(p.base != "grouser" for p in d.peaks)
    assert all(p.frequency_sigma_rad_s > 0 for p in d.model_form)
    # ... fitted as the declared term's nuisance, within the data's own bandwidth (the
    # undeclared 5 Hz filter), it takes out most of the normal-force residual
    nu = res["model_form_nuisance"]
    assert nu and 5.0 < nu["band_hz"] < 25.0 and nu["harmonics"] >= 1
    raw = ev.raw_residuals(pred)["normal_force_N"][ev.used]
    left = ev.residuals(pred)["normal_force_N"][ev.used]
    assert np.std(left) < 0.5 * np.std(raw)
    # effective samples: the data are 5 Hz filtered, so far fewer than the samples
    for ch in CHANNELS:
        assert ev.independence[ch] < 0.05, (ch, ev.independence[ch])


def test_no_effect_on_a_clean_grouser_run_and_the_ridge_is_reported(grouser_run):
    data, truth, res = grouser_run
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
