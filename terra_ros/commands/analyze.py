"""`terra-ros analyze BAG...`: fit the declared model to a bag, diagnose the residuals,
find and fit the effects the declaration lacks, and report before/after (issue 5).

Progress goes to stderr; ``--json`` prints the result (one object per bag; a list when
several bags are given) to stdout; ``--report DIR`` writes report.md, report.json and
residuals/spectra PNGs (DIR/<bag name>/ when several bags are given).
"""
from __future__ import annotations

import json
import shlex
import sys
import time
from dataclasses import replace
from pathlib import Path


def add_parser(sub):
    p = sub.add_parser("analyze", help="find effects a bag holds that its /testbed/config "
                       "does not declare (residuals, spectra, candidate effects, report)",
                       description=__doc__.splitlines()[0])
    p.add_argument("bags", nargs="+", metavar="BAG", help="contract bag directory")
    p.add_argument("--report", metavar="DIR", help="write report.md/report.json/PNGs here")
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    p.add_argument("--declared-model", choices=("as-declared", "classic"), default="as-declared",
                   help="'classic': analyse against the model without the oscillation term "
                        "(dynamic.enabled false), whatever the bag declares")
    p.add_argument("--holdout", type=float, default=0.4, metavar="F",
                   help="fraction of the run (after settling) held out for scoring (default 0.4)")
    p.add_argument("--settle", type=float, default=1.0, metavar="S",
                   help="seconds at the start left out of fits and scores (default 1)")
    p.add_argument("--max-effects", type=int, default=3, metavar="N",
                   help="at most N effects (default 3)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument("--wheel", metavar="NS", help="the wheel to analyse in a bag of several "
                   "wheels (e.g. /fl; default: every wheel, reported as BAG[/fl])")
    return p


def _items(bags, wheel):
    """(path, wheel, label) per analysis: a bag of several wheels gives one per wheel."""
    from ..core import bagio
    out = []
    for path in bags:
        wheels = [wheel] if wheel is not None else bagio.bag_wheels(path)
        if len(wheels) > 1:
            out += [(path, w, f"{path}[{w}]") for w in wheels]
        else:
            out.append((path, wheel, path))
    return out


def run(args) -> int:
    from ..cli import CommandError
    from ..core import bagio
    from ..core.analysis import AnalysisError, RunData, analyze, to_json, write_report

    if not 0.1 <= args.holdout <= 0.8:
        raise CommandError(f"--holdout must be between 0.1 and 0.8 (got {args.holdout:g})")
    if args.settle < 0:
        raise CommandError(f"--settle must be >= 0 (got {args.settle:g})")
    if args.max_effects < 0:
        raise CommandError(f"--max-effects must be >= 0 (got {args.max_effects})")
    if args.report:
        rep = Path(args.report)
        while not rep.exists() and rep.parent != rep:
            rep = rep.parent
        if not rep.is_dir():
            raise CommandError(f"--report {args.report}: {rep} is not a directory")
    t0 = time.perf_counter()

    def say(msg):
        if not args.quiet:
            print(f"[{time.perf_counter() - t0:6.1f} s] {msg}", file=sys.stderr, flush=True)

    results = []
    command = "terra-ros analyze " + " ".join(shlex.quote(a) for a in sys.argv[2:]) \
        if len(sys.argv) > 2 and sys.argv[1] == "analyze" else None
    items = _items(args.bags, getattr(args, "wheel", None))
    for path, wheel, label in items:
        say(f"reading {label}")
        try:
            bag = bagio.read_bag(path, sim=False, wheel=wheel)      # never /sim/
            for note in bag.diagnostics:        # what the reader did to the bag (rate, stamps)
                say(f"reader: {note}")
            data = RunData.from_bag(bag, source=label)
            if args.declared_model == "classic":
                d = data.declared
                data.declared = replace(d, dynamic=replace(d.dynamic, enabled=False))
            res = analyze(data, settle_s=args.settle, holdout=args.holdout,
                          max_effects=args.max_effects, progress=say)
        except AnalysisError as exc:
            raise CommandError(str(exc)) from None
        except ValueError as exc:
            if isinstance(exc, bagio.BagError):
                raise
            raise CommandError(f"{path}: {exc}") from None
        res["declared_model"]["analysed_as"] = args.declared_model
        res["reader_notes"] = list(bag.diagnostics)
        if args.report:
            name = Path(path).name + ("" if label == path else "_" + wheel.strip("/").replace("/", "_"))
            out = Path(args.report) if len(items) == 1 else Path(args.report) / name
            try:
                md = write_report(res, out, command)
            except OSError as exc:
                raise CommandError(f"--report {out}: {exc}") from None
            say(f"report: {md}")
        say(f"{label}: {res['conclusion']}")
        results.append(to_json(res))
        if not args.json:
            _print_summary(results[-1])
    if args.json:
        print(json.dumps(results[0] if len(results) == 1 else results, indent=1))
    return 0


def _print_summary(j):
    from ..core.analysis.report import UNITS
    print(f"{j['source']}: {j['conclusion']}")
    for note in j.get("reader_notes", ()):
        print(f"  reader: {note}")
    for note in (j.get("channels") or {}).get("not_checked", []):
        print(f"  ({note})")
    for e in j["effects"]:
        fr = "" if e["frequency_rad_s"] is None else f" at {e['frequency_rad_s']:.4g} rad/s"
        print(f"  {e['name']} [{e['kind']}]{fr}: " + ", ".join(
            f"{k}={v:.4g}" if isinstance(v, (int, float)) else f"{k}={v}"
            for k, v in e["parameters"].items()))
    print("  held-out RMS        before        after")
    for ch, (f, u) in UNITS.items():
        if j["rms_before"][ch] is None:
            print(f"  {ch:<16} {'not measured':>12}")
            continue
        print(f"  {ch:<16} {j['rms_before'][ch] * f:12.5g} {j['rms_after'][ch] * f:12.5g}  {u}")
