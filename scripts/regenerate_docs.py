#!/usr/bin/env python3
"""Regenerate every generated document in terra_ros.core.provenance.REGISTRY, with progress.

    .venv/bin/python scripts/regenerate_docs.py            # every producer, in registry order
    .venv/bin/python scripts/regenerate_docs.py --stale    # only docs whose stamp is stale
    .venv/bin/python scripts/regenerate_docs.py --list     # docs, their state and commands

Each producer writes its doc with a fresh provenance stamp; test/test_provenance.py then
passes.  (The bundled bags are golden files too, but regenerated on purpose only:
`.venv/bin/python scripts/make_bundled_bags.py`, guarded by test/test_golden.py.)
"""
from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from terra_ros.core import provenance  # noqa: E402


def argv_of(command: str) -> list[str]:
    """The producer's command run by this interpreter (`.venv/bin/python`, `terra-ros`)."""
    argv = shlex.split(command)
    if argv and argv[0].endswith("bin/python"):
        argv[0] = sys.executable
    elif argv and argv[0].endswith("bin/terra-ros"):
        argv[:1] = [sys.executable, "-m", "terra_ros.cli"]
    return argv


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stale", action="store_true", help="only the docs whose stamp is stale or missing")
    ap.add_argument("--list", action="store_true", help="list the docs and their state, run nothing")
    ap.add_argument("--only", nargs="+", metavar="DOC", choices=list(provenance.REGISTRY),
                    help="only these docs")
    args = ap.parse_args(argv)
    todo = [provenance.REGISTRY[d] for d in (args.only or provenance.REGISTRY)]
    if args.list:
        for p in todo:
            why = provenance.check(p.doc)
            print(f"{'stale' if why else 'fresh':<6}{p.doc:<36}~{p.minutes:g} min  {p.command}")
        return 0
    if args.stale:
        todo = [p for p in todo if provenance.check(p.doc)]
    total = sum(p.minutes for p in todo)
    print(f"regenerate_docs: {len(todo)} producer(s), ~{total:g} min on an idle 2-core machine",
          file=sys.stderr, flush=True)
    t0, failed = time.perf_counter(), []
    for k, p in enumerate(todo, 1):
        print(f"[{k}/{len(todo)}] {p.doc}: {p.command}", file=sys.stderr, flush=True)
        t = time.perf_counter()
        r = subprocess.run(argv_of(p.command), cwd=REPO)
        why = provenance.check(p.doc)
        state = "FAILED" if r.returncode else ("still stale: " + why if why else "fresh")
        if r.returncode or why:
            failed.append(p.doc)
        print(f"[{k}/{len(todo)}] {p.doc}: {state} ({time.perf_counter() - t:.0f} s, "
              f"{time.perf_counter() - t0:.0f} s in all)", file=sys.stderr, flush=True)
    if failed:
        print(f"regenerate_docs: error: {', '.join(failed)} not regenerated", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
