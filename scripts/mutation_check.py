#!/usr/bin/env python3
"""Break the model in small ways and show which tests notice (issue 15: a test suite at the
strength of its claims must fail on each).

    .venv/bin/python scripts/mutation_check.py                      # default test selection
    .venv/bin/python scripts/mutation_check.py --only b1_sign -- test/test_model.py

Each mutant is applied to a temporary copy of the package (terra_ros/, config/, test/,
scripts/; bags/ and docs/ linked), never to this tree; pytest then runs the selected tests in
the copy (PYTHONPATH set to it) and the failing tests are printed.  A control run of the
unmodified copy must pass, or the comparison means nothing.

Mutants:
  ka_kg_x0.85   k'a and k'g of every preset (config/*.yaml) scaled by 0.85
  b1_sign       theta_m = (b0 - b1 i) theta_f instead of (b0 + b1 i) theta_f (Eq. 3.16)
  omega_half    the dynamic term's frequency halved (Eqs. 4.22, 5.2: both wheels)
The model mutants are appended to model.py as re-bindings of its module-level functions, so
they survive edits to the function bodies; if a function is renamed the mutant is refused.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
COPY_DIRS = ("terra_ros", "config", "test", "scripts")
LINK_DIRS = ("bags", "docs")
DEFAULT_TESTS = ("test/test_model.py", "test/test_testbed.py", "test/test_independent_wheel.py",
                 "test/test_golden.py", "test/test_config.py", "test/test_effects.py")


class MutationError(RuntimeError):
    """A mutant cannot be applied (its target is gone): update MUTANTS."""


def _append_to_model(root: Path, needs: tuple[str, ...], code: str) -> None:
    path = root / "terra_ros" / "core" / "model.py"
    text = path.read_text()
    for name in needs:
        if not re.search(rf"^def {name}\(", text, re.M):
            raise MutationError(f"model.py has no function {name}(): update scripts/mutation_check.py")
    path.write_text(text + "\n\n# ---- mutation_check ----\n" + code)


def _scale_presets(root: Path, factor: float = 0.85) -> None:
    n = 0
    for path in sorted((root / "config").glob("*.yaml")):
        text = path.read_text()

        def scaled(m):
            return f"{m.group(1)}: {float(m.group(2)) * factor:.12g}"
        new, k = re.subn(r"\b(ka_prime|kg_prime):\s*([0-9.eE+-]+)", scaled, text)
        n += k
        path.write_text(new)
    if n == 0:
        raise MutationError("no ka_prime/kg_prime in config/*.yaml: update scripts/mutation_check.py")


def mutate_ka_kg(root: Path) -> None:
    _scale_presets(root)


def mutate_b1_sign(root: Path) -> None:
    _append_to_model(root, ("peak_stress_angle",), (
        "_mc_peak_stress_angle = peak_stress_angle\n\n\n"
        "def peak_stress_angle(theta_f, slip, b0, b1):\n"
        "    return _mc_peak_stress_angle(theta_f, slip, b0, -b1)\n"))


def mutate_omega_half(root: Path) -> None:
    _append_to_model(root, ("grouser_frequency", "smooth_wheel_frequency"), (
        "_mc_grouser_frequency = grouser_frequency\n"
        "_mc_smooth_wheel_frequency = smooth_wheel_frequency\n\n\n"
        "def grouser_frequency(*a, **k):\n"
        "    return 0.5 * _mc_grouser_frequency(*a, **k)\n\n\n"
        "def smooth_wheel_frequency(*a, **k):\n"
        "    return 0.5 * _mc_smooth_wheel_frequency(*a, **k)\n"))


MUTANTS = {"ka_kg_x0.85": mutate_ka_kg, "b1_sign": mutate_b1_sign, "omega_half": mutate_omega_half}


def make_copy(dst: Path, mutant: str | None = None) -> Path:
    """A copy of the package at ``dst`` with ``mutant`` applied (None: unmodified)."""
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".pytest_cache")
    for d in COPY_DIRS:
        shutil.copytree(REPO / d, dst / d, ignore=ignore)
    for d in LINK_DIRS:
        (dst / d).symlink_to(REPO / d, target_is_directory=True)
    for f in ("setup.py", "setup.cfg", "package.xml"):
        if (REPO / f).is_file():
            shutil.copy2(REPO / f, dst / f)
    if mutant is not None:
        MUTANTS[mutant](dst)
    return dst


def run_tests(root: Path, tests, timeout_s: float = 1800.0) -> tuple[int, list[str], str]:
    """(pytest return code, failing test ids, tail of the output) of ``tests`` in ``root``."""
    env = dict(os.environ, PYTHONPATH=str(root), PYTHONDONTWRITEBYTECODE="1")
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rfE",
                        "--no-header", *tests], cwd=root, env=env, capture_output=True, text=True,
                       timeout=timeout_s)
    failed = [ln.split()[1] for ln in r.stdout.splitlines() if ln.startswith(("FAILED ", "ERROR "))]
    return r.returncode, failed, "\n".join(r.stdout.strip().splitlines()[-3:])


def check(mutant: str | None, tests, work: Path) -> tuple[int, list[str], str]:
    root = make_copy(work / (mutant or "control"), mutant)
    return run_tests(root, tests)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", choices=list(MUTANTS), help="only these mutants")
    ap.add_argument("--no-control", action="store_true", help="skip the unmodified control run")
    ap.add_argument("tests", nargs="*", default=list(DEFAULT_TESTS),
                    help=f"pytest selection (default: {' '.join(DEFAULT_TESTS)})")
    args = ap.parse_args(argv)
    survived = []
    with tempfile.TemporaryDirectory(prefix="terra_mutation_") as tmp:
        work = Path(tmp)
        todo = ([] if args.no_control else [None]) + list(args.only or MUTANTS)
        for mutant in todo:
            t0 = time.perf_counter()
            rc, failed, tail = check(mutant, args.tests, work)
            label = mutant or "control (unmodified)"
            dt = time.perf_counter() - t0
            if mutant is None:
                print(f"{label}: rc {rc}, {len(failed)} failing ({dt:.0f} s)  {tail.splitlines()[-1] if tail else ''}",
                      flush=True)
                if rc != 0:
                    print("mutation_check: error: the unmodified copy fails; fix that first:\n  "
                          + "\n  ".join(failed), file=sys.stderr)
                    return 2
                continue
            print(f"{label}: {len(failed)} failing test(s) ({dt:.0f} s)", flush=True)
            for t in failed:
                print(f"    {t}")
            if not failed:
                survived.append(mutant)
    if survived:
        print(f"mutation_check: SURVIVED (no test failed): {', '.join(survived)}")
        return 1
    print("mutation_check: every mutant fails at least one test")
    return 0


if __name__ == "__main__":
    sys.exit(main())
