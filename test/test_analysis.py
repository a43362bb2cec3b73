"""`terra-ros analyze` on real MCAP bags that hold effects their /testbed/config does not
declare: each effect is found, named by its kind (and frequency), and halves the held-out
RMS of the channel it affects; a bag without an extra effect gives no false positive.

Truth is what the simulator was given (terra_ros.core.analysis.effect_bags.SPECS).
"""
from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from terra_ros import cli
from terra_ros.core import bagio
from terra_ros.core.analysis.effect_bags import CONFIG_DIR, SPECS, make_effect_bag
from terra_ros.core.config import load_config
from terra_ros.core.effects import KINDS
from terra_ros.core.testbed import CHANNELS, simulate

EFFECT_BAGS = ["runout", "excavation", "friction", "density", "soil_change", "undeclared_oscillation"]


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("effect_bags")
    out = {}
    for name in EFFECT_BAGS + ["none"]:
        out[name] = (root / name, make_effect_bag(name, root / name, seed=5))
    return out


def _analyze(capsys, bag, *extra):
    rc = cli.main(["analyze", str(bag), "--json", "--quiet", *extra])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    return json.loads(cap.out)


def _affected_channel(name):
    """The channel the injected effect changes most relative to that channel's sensor noise
    (noise-free simulations with and without the effect)."""
    preset, over, make, kind, declare_dyn, dur = SPECS[name]
    cfg = load_config(CONFIG_DIR / f"{preset}.yaml").with_overrides(duration_s=dur, **over)
    effects = make(cfg)
    ref_cfg = cfg if declare_dyn else replace(cfg, dynamic=replace(cfg.dynamic, enabled=False))
    a, b = simulate(cfg, effects=effects), simulate(ref_cfg)
    sn = cfg.sensor
    noise = {"sinkage_m": sn.sinkage_noise_m, "drawbar_pull_N": sn.drawbar_pull_noise_N,
             "normal_force_N": sn.normal_force_noise_N, "torque_Nm": sn.torque_noise_Nm}
    m = a.t_s > 1.0
    return max(CHANNELS, key=lambda ch: np.std((getattr(a, ch) - getattr(b, ch))[m]) / noise[ch])


def _check_schema(j):
    assert set(j) >= {"effects", "rms_before", "rms_after"}
    for key in ("rms_before", "rms_after"):
        assert set(j[key]) == set(CHANNELS)
        assert all(v >= 0 and math.isfinite(v) for v in j[key].values())
    for e in j["effects"]:
        assert set(e) >= {"name", "kind", "frequency_rad_s", "parameters", "evidence"}
        assert e["kind"] in KINDS
        assert isinstance(e["parameters"], dict) and isinstance(e["evidence"], str) and e["evidence"]
        assert e["frequency_rad_s"] is None or e["frequency_rad_s"] > 0


@pytest.mark.parametrize("name", EFFECT_BAGS)
def test_undeclared_effect_is_found(capsys, bags, name):
    path, truth = bags[name]
    # the bag declares the preset only: the effect is not in /testbed/config
    declared = bagio.read_bag(path, sim=False).config_yaml
    for word in ("runout", "friction", "excavat", "density_variation", "soil_change"):
        assert word not in declared
    j = _analyze(capsys, path)
    _check_schema(j)
    assert j["effects"], j["conclusion"]
    top = j["effects"][0]
    assert top["kind"] == truth["kind"]
    assert all(e["kind"] == truth["kind"] for e in j["effects"]), j["effects"]
    if truth["frequency_rad_s"] is not None:
        assert top["frequency_rad_s"] == pytest.approx(truth["frequency_rad_s"], rel=0.02)
    ch = _affected_channel(name)
    assert j["rms_after"][ch] <= 0.5 * j["rms_before"][ch], (ch, j["rms_before"], j["rms_after"])
    # and nothing got worse by more than noise
    for c in CHANNELS:
        assert j["rms_after"][c] <= 1.1 * j["rms_before"][c]
    # the fitted parameters are the simulated ones
    p, tp = top["parameters"], (truth["parameters"][0] if truth["parameters"] else {})
    if name == "runout":
        assert p["offset_m"] == pytest.approx(tp["offset_m"], rel=0.1)
        assert top["name"] == "wheel_runout"
    elif name == "excavation":
        assert p["rate_m_s"] == pytest.approx(tp["rate_m_s"], rel=0.1)
    elif name == "friction":
        assert p["coulomb_N"] == pytest.approx(tp["coulomb_N"], rel=0.3)
        assert p["stiction_N"] == pytest.approx(tp["stiction_N"], rel=0.3)
    elif name == "soil_change":
        assert p["at_s"] == pytest.approx(tp["at_s"], abs=0.35)
        assert p["ratio"] == pytest.approx(tp["ratio"], rel=0.02)
    elif name == "density":
        assert p["std"] == pytest.approx(tp["std"], rel=0.5)
    elif name == "undeclared_oscillation":
        assert top["name"] == "thesis_oscillation"


def test_no_false_positive_without_an_extra_effect(capsys, bags, tmp_path):
    path, _ = bags["none"]
    rep = tmp_path / "report"
    j = _analyze(capsys, path, "--report", str(rep))
    _check_schema(j)
    assert j["effects"] == []
    assert j["conclusion"] == "no significant unexplained effect"
    assert j["rms_after"] == j["rms_before"]
    md = (rep / "report.md").read_text()
    assert "no significant unexplained effect" in md
    assert json.loads((rep / "report.json").read_text())["effects"] == []
    for png in ("residuals.png", "spectra.png"):
        assert (rep / png).read_bytes()[:4] == b"\x89PNG"
        assert (rep / png).stat().st_size < 200_000


def test_classic_declared_model_finds_the_thesis_ripple(capsys, bags):
    """The same noise-only smooth-wheel bag analysed against the classic model (no A sin()
    term): the thesis' own ripple shows up at the Eq. 4.22 frequency."""
    path, truth = bags["none"]
    cfg = load_config(CONFIG_DIR / "smooth_wheel.yaml")
    om = -36.9 * cfg.run.slip + 36.5
    j = _analyze(capsys, path, "--declared-model", "classic")
    assert j["declared_model"]["analysed_as"] == "classic"
    assert j["effects"] and j["effects"][0]["kind"] == "periodic"
    assert j["effects"][0]["frequency_rad_s"] == pytest.approx(om, rel=0.02)
    for ch in ("sinkage_m", "normal_force_N"):
        assert j["rms_after"][ch] <= 0.5 * j["rms_before"][ch]


def test_bad_input_is_one_line_and_nonzero(capsys, tmp_path, bags):
    rc = cli.main(["analyze", str(tmp_path / "missing"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("terra-ros: error:") and "\n" not in err
    path, _ = bags["none"]
    rc = cli.main(["analyze", str(path), "--holdout", "0.95", "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "--holdout" in err and "\n" not in err
    # a truncated MCAP file
    import shutil
    bad = tmp_path / "truncated"
    shutil.copytree(path, bad)
    mcap = next(bad.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 3])
    rc = cli.main(["analyze", str(bad), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("terra-ros: error:") and "\n" not in err
    # too short to analyse
    cfg = load_config(CONFIG_DIR / "smooth_wheel.yaml").with_overrides(duration_s=0.15)
    from terra_ros.core.config import contract_config_dict
    bagio.write_bag(tmp_path / "short", simulate(cfg), contract_config_dict(cfg))
    rc = cli.main(["analyze", str(tmp_path / "short"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "samples" in err and "\n" not in err


BUNDLED = CONFIG_DIR.parent / "bags"


@pytest.mark.skipif(not (BUNDLED / "g16x10_W15_i025").is_dir(), reason="bundled bags absent")
@pytest.mark.parametrize("bag", ["g16x10_W15_i025", "smooth_W15_i050"])
def test_bundled_bag_against_the_classic_model(capsys, bag):
    """Bundled bags (250 Hz, filtered at 1 kHz then decimated) analysed against the classic
    model: the thesis' own oscillation is found at the frequency the simulator used."""
    path = BUNDLED / bag
    truth = bagio.read_bag(path, sim=True).truth          # the test may read /sim/; analyze may not
    j = _analyze(capsys, path, "--declared-model", "classic")
    top = j["effects"][0]
    assert top["name"] == "thesis_oscillation" and top["kind"] == "periodic"
    assert top["frequency_rad_s"] == pytest.approx(truth["omega_rad_s"], rel=0.02)
    # the fitted pressure amplitude is the simulator's mean A of the dynamic term
    assert top["parameters"]["amplitude_Pa"] == pytest.approx(truth["amplitude_Pa"], rel=0.15)
    for ch in ("sinkage_m", "normal_force_N"):
        assert j["rms_after"][ch] <= 0.5 * j["rms_before"][ch]


def test_changing_operating_point_is_refused(capsys, tmp_path):
    from terra_ros.core.config import contract_config_dict
    cfg = load_config(CONFIG_DIR / "smooth_wheel.yaml").with_overrides(duration_s=2)
    blk = simulate(cfg)
    v = blk.carriage_speed_m_s.copy()
    v[len(v) // 2:] *= 0.5                                  # slip 0.25 -> 0.625 half-way
    bagio.write_bag(tmp_path / "steps", replace(blk, carriage_speed_m_s=v), contract_config_dict(cfg))
    rc = cli.main(["analyze", str(tmp_path / "steps"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "slip changes" in err and "\n" not in err


def test_non_finite_samples_are_refused(capsys, tmp_path):
    from terra_ros.core.config import contract_config_dict
    cfg = load_config(CONFIG_DIR / "smooth_wheel.yaml").with_overrides(duration_s=2)
    blk = simulate(cfg)
    z = blk.sinkage_m.copy()
    z[500] = np.nan
    bagio.write_bag(tmp_path / "nan", replace(blk, sinkage_m=z), contract_config_dict(cfg))
    rc = cli.main(["analyze", str(tmp_path / "nan"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "non-finite" in err and "\n" not in err
