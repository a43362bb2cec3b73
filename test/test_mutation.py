"""The model broken three small ways must fail tests (issue 15): a cheap in-suite version of
`scripts/mutation_check.py` (which runs the whole model/testbed/golden selection and prints
every failing test).  Each mutant is applied to a temporary copy of the package, never to
this tree, and a few fast tests run there in a subprocess; they must FAIL (pytest exit 1 with
FAILED lines, not a collection error).  The same tests pass here, unmodified, in this suite."""
from __future__ import annotations

import importlib.util

import pytest

from conftest import REPO

spec = importlib.util.spec_from_file_location("_mutation_check", REPO / "scripts" / "mutation_check.py")
mc = importlib.util.module_from_spec(spec)
spec.loader.exec_module(mc)

CHEAP = {
    # k'a, k'g x 0.85 in every preset: the presets no longer carry the thesis' constants
    "ka_kg_x0.85": ["test/test_config.py::test_thesis_parameters_in_presets"],
    # theta_m = (b0 - b1 i) theta_f: the forces leave the independent quad implementation
    "b1_sign": ["test/test_independent_wheel.py::test_force_parts_agree_with_the_independent_quadrature"],
    # omega halved: the grouser passing frequency and the smooth-wheel law are off
    "omega_half": ["test/test_model.py::test_grouser_frequency_is_passing_frequency",
                   "test/test_independent_wheel.py::test_static_sinkage_and_smooth_ripple_agree"],
}


def test_every_mutant_has_a_cheap_check():
    assert set(CHEAP) == set(mc.MUTANTS)


@pytest.mark.parametrize("mutant", sorted(CHEAP))
def test_mutant_fails_a_test(mutant, tmp_path):
    root = mc.make_copy(tmp_path / mutant, mutant)
    rc, failed, tail = mc.run_tests(root, CHEAP[mutant], timeout_s=300)
    assert rc == 1 and failed, f"{mutant} survived: rc {rc}; {tail}"
    prefixes = tuple(t.split("::")[0] + "::" + t.split("::")[1] for t in CHEAP[mutant])
    assert all(f.startswith(prefixes) for f in failed), failed


def test_unknown_target_is_refused(tmp_path):
    """A mutant whose function is gone is refused, not silently 'survived'."""
    root = mc.make_copy(tmp_path / "c")
    m = root / "terra_ros" / "core" / "model.py"
    m.write_text(m.read_text().replace("def peak_stress_angle(", "def peak_angle_renamed("))
    with pytest.raises(mc.MutationError, match="peak_stress_angle"):
        mc.mutate_b1_sign(root)
