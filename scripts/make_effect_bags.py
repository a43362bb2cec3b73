#!/usr/bin/env python3
"""Write bags that hold effects their /testbed/config does not declare (issue 5 examples).

    .venv/bin/python scripts/make_effect_bags.py OUT_DIR [--only runout,friction] [--duration S]

One bag per entry of terra_ros.core.analysis.effect_bags.SPECS: the virtual testbed with one
effect injected through the effects hook, sensor noise + the 5 Hz filter, the preset as the
declared configuration; the effect is recorded under /sim/truth only.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from terra_ros.core.analysis.effect_bags import SPECS, make_effect_bag  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", help="directory for the bags")
    p.add_argument("--only", help=f"comma-separated subset of {','.join(SPECS)}")
    p.add_argument("--duration", type=float, help="override the duration [s]")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--force", action="store_true", help="replace existing bags")
    a = p.parse_args(argv)
    names = a.only.split(",") if a.only else list(SPECS)
    for n in names:
        if n not in SPECS:
            print(f"make_effect_bags: error: unknown bag {n!r}", file=sys.stderr)
            return 2
    for n in names:
        t = make_effect_bag(n, Path(a.out) / n, a.duration, a.seed, overwrite=a.force)
        print(f"{Path(a.out) / n}: {t['kind'] or 'no effect'} {'; '.join(t['effects'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
