#!/usr/bin/env python3
"""Regenerate the bundled contract bags in bags/ (deterministic: fixed seeds).

The thesis' experimental matrix (Sections 4.5 and 5.3-5.4, Table 6.1) as testbed data,
SYNTHESIZED from the published model and parameters with terra_ros' virtual testbed, not
measured.  Every bag: 3 s settle transient simulated and dropped, then 20 s of steady state;
simulated at 1 kHz with sensor noise and the thesis' 5 Hz Butterworth (ERRATA 3), logged at
250 Hz (every 4th filtered sample) so that all bags fit in 30 MB; ground truth under /sim/.

    .venv/bin/python scripts/make_bundled_bags.py            # all bags + bags/README.md
    .venv/bin/python scripts/make_bundled_bags.py --only smooth_W15_i025 --out /tmp/x
    .venv/bin/python scripts/make_bundled_bags.py --check    # compare bags/ with the code
"""
from __future__ import annotations

import argparse
import re
import sys
import time
import zlib
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from terra_ros.commands.record import make_bag  # noqa: E402
from terra_ros.core import bagio  # noqa: E402
from terra_ros.core.config import load_config  # noqa: E402

SETTLE_S = 3.0
DURATION_S = 20.0
LOG_RATE_HZ = 250.0
ZSTD_LEVEL = 19
SIZE_BUDGET_BYTES = 30_000_000

# (preset, label, load N, slips, eta for each slip)  -- ERRATA item 8 for the smooth wheel
def _smooth_eta(load: float, slip: float) -> float:
    if load == 15:
        return 0.85
    if load == 48:
        return 0.85 if slip >= 0.95 else 0.5
    return 0.6


MATRIX = []
for _W in (15, 48, 64):
    for _i in (0.25, 0.5, 0.75, 0.95):
        MATRIX.append(("smooth_wheel", "smooth", _W, _i, _smooth_eta(_W, _i)))
for _W, _slips in ((15, (0.25, 0.35, 0.5, 0.75)), (48, (0.25, 0.35, 0.5, 0.75)),
                   (66, (0.25, 0.35, 0.5))):
    for _i in _slips:
        MATRIX.append(("grouser_16x10", "g16x10", _W, _i, 1.15))
for _i in (0.15, 0.25, 0.35, 0.5, 0.75):
    MATRIX.append(("table61_16x23", "g16x23", 15, _i, 1.35))
for _i in (0.25, 0.5, 0.6, 0.75):
    MATRIX.append(("table61_32x10", "g32x10", 15, _i, 1.35))


def bag_name(label: str, load: float, slip: float) -> str:
    return f"{label}_W{load:g}_i{round(slip * 100):03d}"


def bag_seed(name: str) -> int:
    return zlib.crc32(name.encode()) % 2**31


def entries():
    for preset, label, load, slip, eta in MATRIX:
        yield bag_name(label, load, slip), preset, load, slip, eta


# The declared soil_prior is offset from the soil the data were made with (issue 15: an
# estimator that merely returns its prior must not pass): k'phi x(1 +- 30 %), phi +- 4 deg,
# K x(1 +- 40 %).  The sign pattern cycles through all eight (k'phi, phi, K) combinations in
# the order of MATRIX, so every pattern occurs four times and each preset sees several.
PRIOR_KPHI_REL, PRIOR_PHI_DEG, PRIOR_K_REL = 0.30, 4.0, 0.40
PRIOR_SIGNS = [(+1, -1, +1), (-1, +1, -1), (+1, +1, -1), (-1, -1, +1),
               (+1, -1, -1), (-1, +1, +1), (+1, +1, +1), (-1, -1, -1)]


def prior_offset(index: int) -> dict:
    """The declared prior's offset from the truth for the ``index``-th bag of MATRIX."""
    sk, sp, sK = PRIOR_SIGNS[index % len(PRIOR_SIGNS)]
    return {"kphi_prime_rel": sk * PRIOR_KPHI_REL, "phi_deg": sp * PRIOR_PHI_DEG,
            "K_rel": sK * PRIOR_K_REL}


def declared_soil(soil, offset: dict):
    """The soil_prior /testbed/config declares: the true soil moved by ``offset``."""
    return replace(soil, kphi_prime=round(soil.kphi_prime * (1.0 + offset["kphi_prime_rel"]), 9),
                   phi_deg=soil.phi_deg + offset["phi_deg"],
                   K_m=round(soil.K_m * (1.0 + offset["K_rel"]), 9))


def make_one(name, preset, load, slip, eta, out_dir: Path, level: int = ZSTD_LEVEL,
             duration_s: float = DURATION_S, settle_s: float = SETTLE_S,
             log_rate_Hz: float = LOG_RATE_HZ) -> dict:
    cfg = load_config(REPO / "config" / f"{preset}.yaml").with_overrides(load_N=load, slip=slip, eta=eta)
    cfg = replace(cfg, sensor=replace(cfg.sensor, enabled=True))
    offset = prior_offset([e[0] for e in entries()].index(name))
    declared = replace(cfg, soil=declared_soil(cfg.soil, offset))
    decimate = int(round(cfg.run.sample_rate_Hz / log_rate_Hz))
    return make_bag(cfg, out_dir / name, duration_s=duration_s, seed=bag_seed(name),
                    settle_s=settle_s, decimate=decimate, overwrite=True,
                    compression_level=level, declared_cfg=declared,
                    extra_truth={"bundled": {"preset": preset, "name": name,
                                             "generator": "scripts/make_bundled_bags.py"},
                                 "declared_prior_offset": offset,
                                 "soil": {"kphi_prime": cfg.soil.kphi_prime,
                                          "phi_deg": cfg.soil.phi_deg, "K_m": cfg.soil.K_m,
                                          "n": cfg.soil.n}})


CHECK_SECONDS = 2.0


def check_one(name: str, work_dir: Path, bags_dir: Path = REPO / "bags") -> list[str]:
    """Regenerate the first CHECK_SECONDS of bag ``name`` into ``work_dir`` and compare it
    bit for bit with the committed one; returns the differences (empty: identical)."""
    entry = next(e for e in entries() if e[0] == name)
    make_one(*entry, out_dir=work_dir, level=1, duration_s=CHECK_SECONDS)
    new = bagio.read_bag(work_dir / name, sim=True)
    old = bagio.read_bag(bags_dir / name, sim=True)
    n = len(new)
    if len(old) < n:
        return [f"{name}: {len(old)} samples, fewer than the {n} regenerated"]
    diff = []
    for f in ("stamp_ns",) + tuple(bagio.MEASUREMENT_FIELDS):
        if getattr(new, f).tobytes() != getattr(old, f)[:n].tobytes():
            diff.append(f"{name}: {f} differs in the first {CHECK_SECONDS:g} s")
    if new.config_yaml != old.config_yaml:
        diff.append(f"{name}: /testbed/config differs")
    for key in ("declared_prior_offset", "soil", "bundled", "seed"):
        if (new.truth or {}).get(key) != (old.truth or {}).get(key):
            diff.append(f"{name}: /sim/truth {key} differs")
    return diff


def table_rows(out_dir: Path, names) -> list[dict]:
    rows = []
    for name in names:
        d = bagio.read_bag(out_dir / name)
        c = d.config
        steady = d.truth.get("steady_state") or [{}]
        rows.append({
            "name": name,
            "wheel": (f"{c.wheel.grouser_count}x{c.wheel.grouser_height_m * 1e3:g} mm grousers"
                      if c.wheel.grouser_count else "smooth"),
            "W": c.rig.normal_load_N, "slip": c.run.slip, "eta": c.contact.eta,
            "seconds": float(d.t_s[-1] - d.t_s[0] + 1.0 / d.sample_rate_Hz),
            "rate": d.sample_rate_Hz, "samples": len(d),
            "size": bagio.bag_size_bytes(out_dir / name),
            "z_mm": 1e3 * float(np.mean(d.sinkage_m)), "DP": float(np.mean(d.drawbar_pull_N)),
            "Fz": float(np.mean(d.normal_force_N)), "T": float(np.mean(d.torque_Nm)),
            "A": float(steady[0].get("amplitude_Pa", float("nan"))),
            "omega": float(steady[0].get("omega_rad_s", float("nan"))),
            "offset": d.truth.get("declared_prior_offset") or {},
        })
    return rows


def _offset_text(off: dict) -> str:
    if not off:
        return "none"
    return (f"{100 * off['kphi_prime_rel']:+.0f} % / {off['phi_deg']:+.0f} deg / "
            f"{100 * off['K_rel']:+.0f} %")


def render_table(rows) -> str:
    head = ("| bag | wheel | W [N] | slip | eta | s | Hz | kB | mean z [mm] | mean DP [N] "
            "| mean Fz [N] | mean T [N m] | truth A [Pa] | truth omega [rad/s] "
            "| prior offset k'phi / phi / K |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    body = "".join(
        f"| `{r['name']}` | {r['wheel']} | {r['W']:g} | {r['slip']:g} | {r['eta']:g} | "
        f"{r['seconds']:.0f} | {r['rate']:.0f} | {r['size'] / 1e3:.0f} | {r['z_mm']:.2f} | "
        f"{r['DP']:.2f} | {r['Fz']:.2f} | {r['T']:.3f} | {r['A']:.1f} | {r['omega']:.2f} | "
        f"{_offset_text(r['offset'])} |\n"
        for r in rows)
    total = sum(r["size"] for r in rows)
    return head + body + f"\n{len(rows)} bags, {total / 1e6:.1f} MB in all.\n"


README_HEAD = """# Bundled bags: synthesized testbed data (not measured)

Each directory is a rosbag2 bag (metadata.yaml + .mcap, storage mcap, serialization cdr,
metadata version 9) that follows CONTRACT.md.  **The data are synthesized from the published
model and parameters** (Irani 2011, with the corrections of ERRATA.md) by terra_ros' virtual
testbed; they are not the thesis' measurements.  They cover the thesis' experimental matrix:
the smooth wheel at 15/48/64 N (eta per ERRATA item 8), the 16x10 mm grouser wheel at
15/48/66 N (eta 1.15) and the Table 6.1 wheels 16x23 mm and 32x10 mm at 15 N (eta 1.35).

* Simulated at 1 kHz; a 3 s settle transient is simulated and **dropped**; 20 s of steady
  state are kept (stamps keep the simulated time, so they start at 3 s).
* Sensor model on: white noise, then the thesis' 2nd-order 5 Hz Butterworth at 1 kHz.
* Logged at **250 Hz** (every 4th filtered sample).  Why: MCAP stores a 16-byte message-index
  entry per message outside the compressed chunks (rosbags needs it), so 32 bags x 20 s x
  1 kHz x 4 topics would be ~75 MB; at 250 Hz all bags fit in 30 MB.  The declared
  /testbed/config says `run.sample_rate_Hz: 250`, `run.decimation: 4` and
  `sensor.filter_sample_rate_Hz: 1000`.  Make 1 kHz bags with `terra-ros record`.
* /testbed/config declares the preset, except that its **soil_prior is offset from the soil
  the data were made with**: k'phi x(1 +- 30 %), phi +- 4 deg, K x(1 +- 40 %), the sign pattern
  cycling through all eight combinations (columns "prior offset" below).  An estimator that
  returns its prior is therefore visibly wrong on these bags.
  /sim/truth has the full simulation config (the true soil also as `soil`), the offset as
  `declared_prior_offset`, the seed, and the steady-state means of the dynamic term;
  /sim/samples the per-sample truth (amplitude_Pa, omega_rad_s, ...).
* Regenerate (deterministic, fixed seeds): `.venv/bin/python scripts/make_bundled_bags.py`.

"""

MARK_BEGIN, MARK_END = "<!-- bags-table:begin -->", "<!-- bags-table:end -->"


def update_marked(path: Path, table: str) -> bool:
    if not path.is_file():
        return False
    text = path.read_text()
    pat = re.compile(re.escape(MARK_BEGIN) + ".*?" + re.escape(MARK_END), re.S)
    if not pat.search(text):
        return False
    path.write_text(pat.sub(lambda _m: f"{MARK_BEGIN}\n{table}{MARK_END}", text))
    return True


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=REPO / "bags", help="output directory (default bags/)")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="only these bags")
    ap.add_argument("--list", action="store_true", help="list the bag names and exit")
    ap.add_argument("--no-readme", action="store_true", help="do not write README.md / the docs table")
    ap.add_argument("--readme-section", action="store_true",
                    help="also rewrite the marked table in docs/bags.md")
    ap.add_argument("--check", action="store_true",
                    help=f"regenerate the first {CHECK_SECONDS:g} s of each bag in a temporary "
                         "directory and compare bit for bit with bags/ (exit 1 on a difference)")
    ap.add_argument("--table-only", action="store_true",
                    help="only rewrite bags/README.md and the docs table from the existing bags")
    args = ap.parse_args(argv)
    todo = list(entries())
    if args.list:
        for e in todo:
            print(e[0])
        return 0
    if args.only:
        unknown = sorted(set(args.only) - {e[0] for e in todo})
        if unknown:
            print(f"make_bundled_bags: error: unknown bag {', '.join(unknown)}", file=sys.stderr)
            return 2
        todo = [e for e in todo if e[0] in args.only]
    if args.check:
        import tempfile
        bad = []
        with tempfile.TemporaryDirectory() as tmp:
            for k, e in enumerate(todo, 1):
                d = check_one(e[0], Path(tmp), args.out)
                bad += d
                print(f"[{k}/{len(todo)}] {e[0]}: {'; '.join(d) or 'identical'}", file=sys.stderr,
                      flush=True)
        if bad:
            print(f"make_bundled_bags: error: {len(bad)} difference(s); bags/ is stale: run "
                  ".venv/bin/python scripts/make_bundled_bags.py", file=sys.stderr)
        return 1 if bad else 0
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    for k, (name, preset, load, slip, eta) in enumerate([] if args.table_only else todo, 1):
        s = make_one(name, preset, load, slip, eta, args.out)
        print(f"[{k}/{len(todo)}] {name}: {s['samples']} samples, {s['size_bytes'] / 1e3:.0f} kB "
              f"(sim {s['sim_wall_s']:.1f} s, write {s['write_wall_s']:.1f} s)", file=sys.stderr, flush=True)
    names = [e[0] for e in todo]
    rows = table_rows(args.out, names)
    total = sum(r["size"] for r in rows)
    print(f"{len(rows)} bags, {total / 1e6:.2f} MB, {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    if not args.no_readme and not args.only:
        table = render_table(rows)
        (args.out / "README.md").write_text(README_HEAD + table)
        if args.readme_section:       # docs/bags.md belongs to the README's editor: opt-in
            update_marked(REPO / "docs" / "bags.md", table)
    if not args.only and total > SIZE_BUDGET_BYTES:
        print(f"make_bundled_bags: error: {total / 1e6:.1f} MB exceeds the 30 MB budget", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
