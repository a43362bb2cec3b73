"""`terra-ros ARGV` in the test process: ``terra_ros.cli.main``, what the installed console
script calls, with stdout, stderr and the exit status captured like ``subprocess.run``'s.

For the many bad-input cases that end before any work, this saves a Python start (and the
numpy/scipy imports) per case; tests that need their own process (ROS nodes, signals,
timeouts, the console script itself) keep using a subprocess.
"""
from __future__ import annotations

import contextlib
import io
import os
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run_cli(argv, cwd=REPO) -> subprocess.CompletedProcess:
    from terra_ros.cli import main
    argv = [str(a) for a in argv]
    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = main(argv)
            except SystemExit as exc:               # argparse: usage errors exit 2
                rc = exc.code if isinstance(exc.code, int) else 1
    finally:
        os.chdir(here)
    return subprocess.CompletedProcess(["terra-ros"] + argv, rc, out.getvalue(), err.getvalue())
