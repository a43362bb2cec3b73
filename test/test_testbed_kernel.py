"""The compiled RK4 loop (terra_ros.core.testbed_kernel) against the Python reference loop:
bit-for-bit on every SampleBlock field, for every wheel, clipping, sub-steps and effect;
the switch; a friction law the kernel does not know; and a run without numba."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest

from terra_ros.core import augmented, effects as fx, testbed, testbed_kernel
from terra_ros.core.config import load_config
from terra_ros.core.testbed import SampleBlock, SimulationError, VirtualTestbed

REPO = Path(__file__).resolve().parents[1]
SMOOTH = load_config(REPO / "config" / "smooth_wheel.yaml")
GROUSER = load_config(REPO / "config" / "grouser_16x10.yaml")
CLIPPED = replace(GROUSER, dynamic=replace(GROUSER.dynamic, clip_negative_stress=True))
SMOOTH_CLIPPED = replace(SMOOTH, dynamic=replace(SMOOTH.dynamic, clip_negative_stress=True,
                                                 ka_prime=4.0 * SMOOTH.dynamic.ka_prime))
# 100 Hz: five RK4 sub-steps per sample (MAX_STEP_S = 2 ms)
SUBSTEPS = replace(GROUSER, run=replace(GROUSER.run, sample_rate_Hz=100.0))

#: blocks of uneven length: the state and the clocks carry over between advance() calls
BLOCKS = (700, 1, 299, 1000)


def _run(cfg, mode, monkeypatch, effects=(), blocks=BLOCKS, seed=3, slip_at=None):
    monkeypatch.setenv(testbed_kernel.ENV, mode)
    tb = VirtualTestbed(cfg, seed=seed, effects=list(effects))
    out = []
    for k, n in enumerate(blocks):
        if slip_at is not None and k == slip_at[0]:
            tb.set_slip(slip_at[1])
        out.append(tb.advance(n))
    return SampleBlock.concatenate(out), tb


def _assert_identical(a: SampleBlock, b: SampleBlock):
    for f in fields(SampleBlock):
        x, y = getattr(a, f.name), getattr(b, f.name)
        assert x.shape == y.shape, f.name
        # bit for bit: the same float64 bytes, NaN or not
        assert x.tobytes() == y.tobytes(), f"{f.name} differs: max |d| = {np.max(np.abs(x - y))}"


def _both(cfg, monkeypatch, **kw):
    compiled, tb_c = _run(cfg, "compiled", monkeypatch, **kw)
    python, tb_p = _run(cfg, "python", monkeypatch, **kw)
    _assert_identical(compiled, python)
    assert (tb_c.z, tb_c.v) == (tb_p.z, tb_p.v)
    return compiled, tb_c


WHEELS = {"smooth": SMOOTH, "grouser": GROUSER, "grouser clipped": CLIPPED,
          "smooth clipped": SMOOTH_CLIPPED, "sub-steps 100 Hz": SUBSTEPS}


@pytest.mark.parametrize("name", list(WHEELS))
def test_compiled_equals_python_loop(name, monkeypatch):
    blk, tb = _both(WHEELS[name], monkeypatch)
    assert len(blk) == sum(BLOCKS)
    # the run did something: the rig settled and the dynamic term acts
    assert np.ptp(blk.sinkage_m) > 1e-4
    assert np.std(blk.normal_force_N[-500:]) > 0.0
    if "sub" in name:
        assert tb.substeps == 5


def test_compiled_clipping_is_exercised(monkeypatch):
    """The clipped case really goes through the clipping branch (negative total stress)."""
    blk, _ = _both(SMOOTH_CLIPPED, monkeypatch)
    ref = replace(SMOOTH_CLIPPED, dynamic=replace(SMOOTH_CLIPPED.dynamic,
                                                  clip_negative_stress=False))
    unclipped, _ = _run(ref, "compiled", monkeypatch)
    assert not np.array_equal(blk.normal_force_N, unclipped.normal_force_N)


EFFECTS = {
    "runout": [fx.WheelRunout(42e-6, 0.3)],
    "periodic pressure (time)": [fx.PeriodicPressure(150.0, 0.2, clock="time", omega_rad_s=9.0)],
    "periodic pressure (angle)": [fx.PeriodicPressure(90.0, clock="angle", multiple=3.0)],
    "progressive sinkage": [fx.ProgressiveSinkage(2e-4, onset_s=0.5)],
    "friction (Coulomb)": [fx.GuideFriction(3.0)],
    "friction (Stribeck)": [fx.GuideFriction(3.0, 6.0)],
    "density variation": [fx.TerrainDensityVariation(0.05, 0.01, seed=4)],
    "tabulated stress scale": [fx.TabulatedStressScale([0.0, 1.0, 2.0], [1.0, 1.1, 0.95])],
    "soil change": [fx.SoilChange(1.0, 1.3, 0.1)],
    "augmented friction + runout": [augmented.GuideFriction(2.0, 1e-3), augmented.Runout(3e-5)],
    "several laws": [fx.GuideFriction(2.0, 3.0), augmented.GuideFriction(1.5, 5e-4),
                     fx.GuideFriction(1.0), fx.PeriodicPressure(80.0, omega_rad_s=4.0)],
}


@pytest.mark.parametrize("name", list(EFFECTS))
@pytest.mark.parametrize("wheel", ["smooth", "grouser clipped"])
def test_compiled_equals_python_with_effects(name, wheel, monkeypatch):
    effects = EFFECTS[name]
    blk, tb = _both(WHEELS[wheel], monkeypatch, effects=effects)
    plain, _ = _run(WHEELS[wheel], "compiled", monkeypatch)
    assert not np.array_equal(blk.sinkage_m, plain.sinkage_m)     # the effect acted
    if any(getattr(e, "guide_friction", None) for e in effects):
        # the known laws run in the kernel (not the Python fall-back)
        assert tb._kernel_friction([e for e in effects if e.guide_friction]) is not False


def test_augmented_model_effects_run_compiled(monkeypatch):
    cfg = GROUSER
    _both(cfg, monkeypatch, effects=augmented.augmented_effects(cfg))


def test_operating_point_change_and_table_widening(monkeypatch):
    """set_slip re-tabulates; a sinkage trend leaves the first table (re-tabulated wider)."""
    eff = [fx.ProgressiveSinkage(6e-3)]
    blk, tb = _both(SMOOTH, monkeypatch, effects=eff, slip_at=(2, 0.5))
    assert tb.tables.z_top > 1.5 * tb.z_eq + 1e-12    # the wider table was needed
    assert blk.slip[-1] == 0.5


class _OddFriction(fx.Effect):
    """A friction law the kernel has no row for: the Python loop must run it."""
    name = "odd_friction"

    def __init__(self):
        self.guide_friction = lambda v, f: 4.0 * np.arctan(v / 1e-4)


def test_unknown_friction_law_falls_back_to_python(monkeypatch):
    monkeypatch.setenv(testbed_kernel.ENV, "compiled")
    odd = _OddFriction()
    tb = VirtualTestbed(SMOOTH, effects=[odd])
    assert tb._kernel_friction([odd]) is False
    _both(SMOOTH, monkeypatch, effects=[odd], blocks=(500,))


def test_friction_rows_are_checked_against_python():
    law = fx.GuideFriction(3.0, 6.0)
    rows = testbed_kernel.friction_table([law])
    assert rows is not None and rows.shape == (1, 5)
    # a law whose parameters no longer match its closure is refused
    law.stiction_N = 7.0
    assert testbed_kernel.friction_table([law]) is None


def test_divergence_and_domain_errors_are_the_same(monkeypatch):
    heavy = SMOOTH.with_overrides(load_N=15.0)
    eff = [fx.ProgressiveSinkage(0.5)]     # the soil surface runs away: beyond the wheel
    msgs = []
    for mode in ("compiled", "python"):
        monkeypatch.setenv(testbed_kernel.ENV, mode)
        with pytest.raises(SimulationError) as exc:
            VirtualTestbed(heavy, effects=eff).advance(3000)
        msgs.append(str(exc.value))
    assert msgs[0] == msgs[1]


def test_switch_values(monkeypatch):
    monkeypatch.setenv(testbed_kernel.ENV, "fast")
    with pytest.raises(testbed_kernel.KernelError, match="auto, compiled, python"):
        VirtualTestbed(SMOOTH).advance(10)
    monkeypatch.setenv(testbed_kernel.ENV, "python")
    assert not testbed_kernel.use_compiled()
    monkeypatch.setenv(testbed_kernel.ENV, "auto")
    assert testbed_kernel.use_compiled()      # numba is a dependency of the package


_NO_NUMBA = r"""
import json, sys
sys.modules["numba"] = None          # as if numba were not installed
from terra_ros.core import testbed, testbed_kernel
from terra_ros.core.config import load_config
cfg = load_config(sys.argv[1])
blk = testbed.simulate(cfg, duration_s=1.5, seed=2)
try:
    import os; os.environ[testbed_kernel.ENV] = "compiled"; testbed_kernel.use_compiled()
    err = None
except testbed_kernel.KernelError as exc:
    err = str(exc)
print(json.dumps({"used": testbed_kernel._kernel is not None, "err": err,
                  "z": blk.sinkage_m.tobytes().hex(), "fz": blk.normal_force_N.tobytes().hex()}))
"""


def test_without_numba_the_python_loop_gives_the_same_numbers(monkeypatch):
    env = dict(os.environ, **{testbed_kernel.ENV: "auto"})
    out = subprocess.run([sys.executable, "-c", _NO_NUMBA, str(REPO / "config" / "grouser_16x10.yaml")],
                         capture_output=True, text=True, env=env, cwd=REPO, timeout=120)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["used"] is False
    assert "numba does not import" in res["err"]
    monkeypatch.setenv(testbed_kernel.ENV, "compiled")
    blk = testbed.simulate(GROUSER, duration_s=1.5, seed=2)
    assert blk.sinkage_m.tobytes().hex() == res["z"]
    assert blk.normal_force_N.tobytes().hex() == res["fz"]
