#!/usr/bin/env python3
"""Close the loop on the thesis' published measurements: write docs/published_loop.md.

Simulates every published operating point (thesis Tables 4.3/4.4/4.5/5.2) with the thesis model
and with the augmented model over the fit grid (terra_ros.core.published.GRID), fits the
augmentation, cross-validates it (leave one load out, leave one table out), and writes the
Markdown report with its figures (docs/published/*.png).  Simulations are cached in
build/published_cache/ (keyed by a hash of the code and data they depend on), so a re-run
after an unrelated change is quick; a cold run is ~15-25 min on two cores
(about 3500 simulations).

    .venv/bin/python scripts/published_loop.py              # report only
    .venv/bin/python scripts/published_loop.py --fit-yaml   # also write terra_ros/data/augmented.yaml
"""
from __future__ import annotations

import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from terra_ros.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(["published", "--report", *sys.argv[1:]]))
