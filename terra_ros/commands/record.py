"""`terra-ros record`: write a contract bag straight from the virtual testbed (no DDS).

The bag carries the four measurement topics, /testbed/config (what the experimenter knows:
the preset's soil as ``soil_prior``, the slip schedule if any) and the simulated truth under
/sim/: the full simulation configuration, the seed, the effects, the steady-state means of
the dynamic term (amplitude_Pa, omega_rad_s) per operating point, and per-sample truth
(/sim/samples).  :func:`make_bag` is the reusable core (scripts/make_bundled_bags.py).
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..core import bagio
from ..core.config import (ConfigError, SoilParams, TestbedConfig, config_to_dict,
                           contract_config_dict, load_config, validate)


def add_parser(sub):
    p = sub.add_parser("record", help="write a contract bag from the virtual testbed (no DDS)",
                       description=__doc__.splitlines()[0])
    p.add_argument("--config", required=True, help="preset YAML (see config/)")
    p.add_argument("--out", required=True, metavar="DIR", help="bag directory to create")
    p.add_argument("--force", action="store_true", help="replace an existing bag at --out")
    p.add_argument("--load", type=float, help="normal load W [N]")
    p.add_argument("--slip", type=float, help="slip ratio i in [0, 1)")
    p.add_argument("--eta", type=float, help="rear sinkage ratio eta")
    p.add_argument("--duration", type=float,
                   help="simulated time [s] (default: preset, or steps x --step-every)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor noise")
    p.add_argument("--sensor", action=argparse.BooleanOptionalAction, default=True,
                   help="sensor model: noise + the thesis' 5 Hz Butterworth (default: on)")
    p.add_argument("--undeclared-dynamic", action="store_true",
                   help="simulate the dynamic term but declare the classic model "
                        "(dynamic.enabled: false in /testbed/config)")
    p.add_argument("--slip-steps", metavar="I1,I2,...",
                   help="slip schedule: one slip per segment of --step-every seconds")
    p.add_argument("--step-every", type=float, metavar="S", help="segment length of --slip-steps [s]")
    p.add_argument("--soil", metavar="KEY=VAL,...",
                   help="simulate with other soil parameters, e.g. kphi_prime=55,phi_deg=33 "
                        "(the declared soil_prior stays the preset's unless --declare-soil)")
    p.add_argument("--declare-soil", action="store_true",
                   help="declare the --soil values as soil_prior (default: the preset's)")
    p.add_argument("--settle", type=float, default=0.0, metavar="S",
                   help="simulate S seconds first and drop them (stamps keep simulated time)")
    p.add_argument("--log-rate", type=float, metavar="HZ",
                   help="keep every k-th sample (sample_rate_Hz / HZ must be an integer); "
                        "the declared sample_rate_Hz becomes HZ")
    p.add_argument("--model", choices=("thesis", "augmented"), default="thesis",
                   help="thesis model (default) or with the effect found in the published data")
    p.add_argument("--no-truth-samples", action="store_true",
                   help="omit the per-sample truth (/sim/samples); /sim/truth is always written")
    p.add_argument("--namespace", metavar="NS",
                   help="put the wheel's topics under NS (/NS/wheel/wrench ..., CONTRACT "
                        "\"Several wheels\")")
    p.add_argument("--wheel", action="append", metavar="NS[:KEY=VAL,...]", dest="wheels",
                   help="a bag of several wheels: one --wheel per wheel, each under its "
                        "namespace, with its own load, slip, eta or seed (e.g. "
                        "--wheel fl:load=20,slip=0.2 --wheel fr:load=18); other options "
                        "apply to every wheel; seeds default to --seed + the wheel's index")
    return p


_WHEEL_KEYS = {"load": float, "slip": float, "eta": float, "seed": int}


def parse_wheel(spec: str) -> tuple[str, dict]:
    """``'fl:load=20,slip=0.2'`` -> ``('/fl', {'load': 20.0, 'slip': 0.2})``."""
    ns, _, rest = spec.partition(":")
    ns = ns.strip().strip("/")
    if not ns or any(ch in ns for ch in " :=,"):
        raise ConfigError(f"--wheel {spec!r}: expected NS[:KEY=VAL,...] with a namespace such as fl")
    out = {}
    for item in rest.split(","):
        if not item.strip():
            continue
        key, sep, val = item.partition("=")
        key = key.strip()
        if not sep or key not in _WHEEL_KEYS:
            raise ConfigError(f"--wheel {spec!r}: unknown setting {item!r} "
                              f"(known: {', '.join(_WHEEL_KEYS)})")
        try:
            out[key] = _WHEEL_KEYS[key](val)
        except ValueError:
            raise ConfigError(f"--wheel {spec!r}: {key} must be a number, got {val!r}") from None
    return "/" + ns, out


# -- argument parsing helpers ---------------------------------------------------------------
def parse_float_list(text: str, what: str) -> list[float]:
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"{what}: expected comma-separated numbers, got {text!r}") from None
    if not vals:
        raise ConfigError(f"{what}: empty list")
    return vals


def parse_soil(text: str) -> dict:
    known = {f.name for f in dataclasses.fields(SoilParams)}
    out = {}
    for item in text.split(","):
        if not item.strip():
            continue
        key, sep, val = item.partition("=")
        key = key.strip()
        if not sep:
            raise ConfigError(f"--soil: expected KEY=VALUE, got {item!r}")
        if key not in known:
            raise ConfigError(f"--soil: unknown soil parameter '{key}' (known: {', '.join(sorted(known))})")
        try:
            out[key] = float(val)
        except ValueError:
            raise ConfigError(f"--soil: {key} must be a number, got {val!r}") from None
    return out


def with_soil(cfg: TestbedConfig, soil: dict) -> TestbedConfig:
    out = replace(cfg, soil=replace(cfg.soil, **soil)) if soil else cfg
    validate(out)
    return out


# -- the reusable core ------------------------------------------------------------------------
class _Progress:
    def __init__(self, label: str, total_s: float, enabled: bool):
        self.label, self.total, self.enabled = label, total_s, enabled
        self.t0 = self.last = time.perf_counter()

    def __call__(self, done_s: float) -> None:
        now = time.perf_counter()
        if self.enabled and (now - self.last > 1.0 or done_s >= self.total):
            print(f"{self.label}: simulated {done_s:.1f}/{self.total:.1f} s "
                  f"({now - self.t0:.1f} s wall)", file=sys.stderr, flush=True)
            self.last = now


#: runs longer than this many samples are recorded streaming (see make_bag)
STREAM_ABOVE_SAMPLES = 300_000
#: a streamed recording holds one simulated second at a time: only a sanity limit
MAX_STREAM_SAMPLES = 1_000_000_000


def schedule_segments(cfg: TestbedConfig, duration_s: float, schedule=None):
    """[(k0, k1, slip)] sample ranges of constant slip; ``schedule`` [(t_start_s, slip)]."""
    fs = cfg.run.sample_rate_Hz
    n_total = int(round(duration_s * fs))
    if n_total < 2:
        raise ConfigError(f"duration {duration_s:g} s gives fewer than two samples at {fs:g} Hz")
    changes = sorted(schedule or [(0.0, cfg.run.slip)])
    bounds = [int(round(t * fs)) for t, _ in changes] + [n_total]
    out = []
    for (t_start, slip), k0, k1 in zip(changes, bounds[:-1], bounds[1:]):
        k0, k1 = max(k0, 0), min(k1, n_total)
        if k1 > k0:
            out.append((k0, k1, float(slip)))
    return out


def iter_schedule(cfg: TestbedConfig, duration_s: float, *, seed: int = 0, effects=(),
                  schedule=None, progress=None):
    """The testbed run as blocks of at most one simulated second (set_slip at each change)."""
    from ..core.testbed import VirtualTestbed   # scipy: only when simulating
    fs = cfg.run.sample_rate_Hz
    segs = schedule_segments(cfg, duration_s, schedule)
    tb = VirtualTestbed(cfg, seed=seed, effects=effects)
    for k0, k1, slip in segs:
        if not math.isclose(slip, tb.slip):
            tb.set_slip(slip)
        k = k0
        while k < k1:
            m = min(k1 - k, int(fs))            # one simulated second per block
            yield tb.advance(m)
            k += m
            if progress:
                progress(k / fs)


def simulate_schedule(cfg: TestbedConfig, duration_s: float, *, seed: int = 0, effects=(),
                      schedule=None, progress=None):
    """Run the testbed; ``schedule`` is a list of (t_start_s, slip) applied with set_slip.

    Returns the SampleBlock and the segments [(t0, t1, slip)] of constant slip.
    """
    from ..core.testbed import SampleBlock
    fs = cfg.run.sample_rate_Hz
    segments = [(k0 / fs, k1 / fs, slip) for k0, k1, slip in
                schedule_segments(cfg, duration_s, schedule)]
    blocks = list(iter_schedule(cfg, duration_s, seed=seed, effects=effects, schedule=schedule,
                                progress=progress))
    return SampleBlock.concatenate(blocks), segments


def _steady_windows(segments, settle_s: float):
    # steady state: after the settle time, and the second half of each segment
    return [(max(t0 + 0.5 * (t1 - t0), settle_s), t1, slip) for t0, t1, slip in segments]


class _SteadySums:
    """Streaming version of _steady_means (sums per window; for streamed recordings)."""

    def __init__(self, segments, settle_s: float):
        self.windows = _steady_windows(segments, settle_s)
        self.sums = [np.zeros(5) for _ in self.windows]       # n, A, A^2, omega, W

    def add(self, block) -> None:
        for (lo, t1, _), acc in zip(self.windows, self.sums):
            m = (block.t_s >= lo) & (block.t_s < t1)
            if m.any():
                a = block.amplitude_Pa[m]
                acc += (m.sum(), a.sum(), (a * a).sum(), block.omega_rad_s[m].sum(),
                        block.normal_load_N[m].sum())

    def means(self) -> list[dict]:
        out = []
        for (lo, t1, slip), (n, a, a2, om, w) in zip(self.windows, self.sums):
            if n < 2:
                continue
            out.append({"t0_s": float(lo), "t1_s": float(t1), "slip": slip,
                        "amplitude_Pa": float(a / n), "amplitude_Pa_rms": float(math.sqrt(a2 / n)),
                        "omega_rad_s": float(om / n), "normal_load_N": float(w / n)})
        return out


def _steady_means(block, segments, settle_s: float) -> list[dict]:
    out = []
    for lo, t1, slip in _steady_windows(segments, settle_s):
        m = (block.t_s >= lo) & (block.t_s < t1)
        if m.sum() < 2:
            continue
        out.append({"t0_s": float(lo), "t1_s": float(t1), "slip": slip,
                    "amplitude_Pa": float(np.mean(block.amplitude_Pa[m])),
                    "amplitude_Pa_rms": float(np.sqrt(np.mean(block.amplitude_Pa[m] ** 2))),
                    "omega_rad_s": float(np.mean(block.omega_rad_s[m])),
                    "normal_load_N": float(np.mean(block.normal_load_N[m]))})
    return out


def make_bag(cfg: TestbedConfig, out, *, duration_s: float | None = None, seed: int = 0,
             effects=(), effects_names=(), declared_cfg: TestbedConfig | None = None,
             declare_dynamic: bool = True, slip_steps=None, step_every_s: float | None = None,
             settle_s: float = 0.0, decimate: int = 1, truth_samples: bool = True,
             overwrite: bool = False, compression_level: int | None = None,
             extra_truth: dict | None = None, progress: bool = False,
             stream: bool | None = None) -> dict:
    """Simulate ``cfg`` and write a contract bag at ``out``; returns a summary dict.

    ``declared_cfg`` is what /testbed/config declares (default ``cfg``; e.g. the preset's
    soil when ``cfg`` has other soil).  ``settle_s`` of simulated time are dropped; with
    ``decimate`` k only every k-th sample is kept (the declared sample rate is divided by k).

    ``stream`` (default: runs of more than STREAM_ABOVE_SAMPLES samples) records with memory
    that does not grow with the run: a first pass over the run computes the steady-state
    means /sim/truth holds (it is written first), a second pass simulates the same run
    again, one simulated second at a time, into :class:`~terra_ros.core.bagio.BagWriter`.
    The samples are the same; the truth's means are sums over blocks instead of numpy's
    pairwise mean (equal to ~1e-15 relative).  Shorter runs are simulated in memory (the
    bundled bags keep their bytes).
    """
    out = Path(out)
    if out.exists() and not overwrite:
        raise bagio.BagError(f"{out} exists already (not overwriting; use --force)")
    schedule = None
    if slip_steps:
        if not step_every_s or step_every_s <= 0:
            raise ConfigError("--slip-steps needs --step-every S > 0")
        for s in slip_steps:
            if not 0.0 <= s < 1.0:
                raise ConfigError(f"--slip-steps: slip {s:g} must be in [0, 1)")
        cfg = cfg.with_overrides(slip=slip_steps[0])
        schedule = [(settle_s + k * step_every_s if k else 0.0, s) for k, s in enumerate(slip_steps)]
        if duration_s is None:
            duration_s = len(slip_steps) * step_every_s
    if duration_s is None:
        duration_s = cfg.run.duration_s
    if duration_s <= 0 or not math.isfinite(duration_s):
        raise ConfigError(f"--duration must be > 0 (got {duration_s!r})")
    if settle_s < 0 or not math.isfinite(settle_s):
        raise ConfigError(f"--settle must be >= 0 (got {settle_s!r})")
    decimate = int(decimate)
    if decimate < 1:
        raise ConfigError("decimation factor must be >= 1")
    total = settle_s + duration_s
    from .sim import MAX_SAMPLES          # one run is held in memory, as for `sim`
    n_total = total * cfg.run.sample_rate_Hz
    if stream is None:
        stream = n_total > STREAM_ABOVE_SAMPLES
    if stream and n_total > MAX_STREAM_SAMPLES:
        raise ConfigError(f"--settle + --duration {total:g} s at {cfg.run.sample_rate_Hz:g} Hz is "
                          f"{n_total:.3g} samples, more than {MAX_STREAM_SAMPLES:.0e} in one bag")
    if not stream and n_total > MAX_SAMPLES:
        raise ConfigError(f"--settle + --duration {total:g} s at {cfg.run.sample_rate_Hz:g} Hz is "
                          f"{total * cfg.run.sample_rate_Hz:.3g} samples, more than "
                          f"{MAX_SAMPLES:.0e} in one bag")
    cfg = cfg.with_overrides(duration_s=total)      # the truth records what was simulated
    label = f"record {out.name}"
    t_wall = time.perf_counter()
    run = dict(seed=seed, effects=effects, schedule=schedule)
    fs = cfg.run.sample_rate_Hz
    segments = [(k0 / fs, k1 / fs, slip) for k0, k1, slip in schedule_segments(cfg, total, schedule)]
    if stream:
        sums = _SteadySums(segments, settle_s)
        for blk in iter_schedule(cfg, total, progress=_Progress(label + " (pass 1: truth)",
                                                                total, progress), **run):
            sums.add(blk)
        means = sums.means()
        block = None
    else:
        block, segments = simulate_schedule(cfg, total, progress=_Progress(label, total, progress),
                                            **run)
        means = _steady_means(block, segments, settle_s)
        keep = block.t_s >= settle_s - 0.5 / cfg.run.sample_rate_Hz
        block = block.slice(np.flatnonzero(keep)[::decimate])
        if len(block) < 2:
            raise ConfigError("nothing left to record after --settle and decimation")
    sim_wall = time.perf_counter() - t_wall

    decl = declared_cfg or cfg
    declared = contract_config_dict(decl.with_overrides(slip=cfg.run.slip), declare_dynamic=declare_dynamic)
    declared["run"]["sample_rate_Hz"] = cfg.run.sample_rate_Hz / decimate
    if decimate > 1:   # the filter ran at the acquisition rate, before keeping every k-th sample
        declared["sensor"]["filter_sample_rate_Hz"] = cfg.run.sample_rate_Hz
        declared["run"]["decimation"] = decimate
    if schedule:
        declared["run"]["slip_schedule"] = [[float(t), float(s)] for t, s in schedule]
    truth = {
        "note": "simulated by terra_ros' virtual testbed (Irani 2011 model); not measured",
        "simulation": config_to_dict(cfg),
        "seed": seed,
        "effects": list(effects_names),
        "declared_dynamic": bool(declare_dynamic),
        "simulated_sample_rate_Hz": cfg.run.sample_rate_Hz,
        "decimation": decimate,
        "settle_dropped_s": float(settle_s),
        "segments": [{"t0_s": a, "t1_s": b, "slip": s} for a, b, s in segments],
        "steady_state": means,
        "amplitude_Pa": float(np.mean([m["amplitude_Pa"] for m in means])) if means else None,
        "omega_rad_s": float(np.mean([m["omega_rad_s"] for m in means])) if means else None,
    }
    if extra_truth:
        truth.update(extra_truth)
    t_wall = time.perf_counter()
    if stream:
        n_kept, t_first, t_last = _record_streaming(
            cfg, total, run, out, declared, truth, settle_s, decimate,
            dict(overwrite=overwrite, truth_samples=truth_samples,
                 compression_level=compression_level),
            _Progress(label + " (pass 2: writing)", total, progress))
        write_wall = time.perf_counter() - t_wall
    else:
        if progress:
            print(f"{label}: writing {len(block)} samples", file=sys.stderr, flush=True)
        bagio.write_bag(out, block, declared, truth=truth, overwrite=overwrite,
                        truth_samples=truth_samples, compression_level=compression_level)
        write_wall = time.perf_counter() - t_wall
        n_kept, t_first, t_last = len(block), float(block.t_s[0]), float(block.t_s[-1])
    return {"path": str(out), "samples": n_kept, "duration_s": float(t_last - t_first),
            "size_bytes": bagio.bag_size_bytes(out), "sim_wall_s": sim_wall,
            "write_wall_s": write_wall, "truth": truth, "declared": declared}


def _record_streaming(cfg, total, run, out, declared, truth, settle_s, decimate, writer_kw,
                      progress):
    """Pass 2 of a streamed recording: simulate again and write block by block.

    Keeps the samples the in-memory path keeps (t >= settle - dt/2, then every
    ``decimate``-th counted from the first kept one).  Returns (samples, t_first, t_last).
    """
    thr = settle_s - 0.5 / cfg.run.sample_rate_Hz
    seen = 0                       # kept-before-decimation samples so far
    n_kept, t_first, t_last = 0, None, None
    with bagio.BagWriter(out, declared, truth, **writer_kw) as w:
        for blk in iter_schedule(cfg, total, progress=progress, **run):
            idx = np.flatnonzero(blk.t_s >= thr)
            sel = idx[(seen + np.arange(len(idx))) % decimate == 0]
            seen += len(idx)
            if len(sel):
                part = blk.slice(sel)
                w.write_block(part)
                n_kept += len(part)
                t_first = float(part.t_s[0]) if t_first is None else t_first
                t_last = float(part.t_s[-1])
        if n_kept < 2:
            raise ConfigError("nothing left to record after --settle and decimation")
    return n_kept, t_first, t_last


def run(args) -> int:
    """One wheel (root names, or under --namespace), or several (--wheel ..., one bag)."""
    wheels = [parse_wheel(w) for w in (args.wheels or [])]
    if wheels and args.namespace:
        raise ConfigError("--namespace is for one wheel; with --wheel each wheel names its own")
    if not wheels and not args.namespace:
        return run_one(args)
    if args.namespace:
        ns = "/" + args.namespace.strip().strip("/")
        if ns == "/":
            raise ConfigError("--namespace: give a namespace such as fl (the root is the default)")
        wheels = [(ns, {})]
    seen = set()
    for ns, _ in wheels:
        if ns in seen:
            raise ConfigError(f"--wheel {ns} given twice")
        seen.add(ns)
    out = Path(args.out)
    if out.exists() and not args.force:
        raise bagio.BagError(f"{out} exists already (not overwriting; use --force)")
    import shutil
    import tempfile
    from argparse import Namespace
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.wheels.", dir=out.parent if
                                out.parent.exists() else None))
    try:
        parts = {}
        for k, (ns, over) in enumerate(wheels):
            sub = Namespace(**{**vars(args), "out": str(tmp / ns.strip("/").replace("/", "_")),
                               "force": False, "load": over.get("load", args.load),
                               "slip": over.get("slip", args.slip),
                               "eta": over.get("eta", args.eta),
                               "seed": over.get("seed", args.seed + k)})
            print(f"wheel {ns}:", end=" ", flush=True)
            run_one(sub)
            parts[ns] = sub.out
        bagio.merge_wheel_bags(parts, out, overwrite=args.force)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"wrote {out}: {len(parts)} wheel{'s' if len(parts) > 1 else ''} "
          f"({', '.join(parts)}), {bagio.bag_size_bytes(out) / 1e6:.2f} MB")
    return 0


def run_one(args) -> int:
    cfg = load_config(args.config).with_overrides(load_N=args.load, slip=args.slip, eta=args.eta)
    cfg = replace(cfg, sensor=replace(cfg.sensor, enabled=bool(args.sensor)))
    declared_cfg = cfg
    soil = parse_soil(args.soil) if args.soil else {}
    cfg = with_soil(cfg, soil)
    if args.declare_soil:
        declared_cfg = cfg
    steps = parse_float_list(args.slip_steps, "--slip-steps") if args.slip_steps else None
    if args.step_every is not None and not steps:
        raise ConfigError("--step-every needs --slip-steps")
    decimate = 1
    if args.log_rate is not None:
        ratio = cfg.run.sample_rate_Hz / args.log_rate if args.log_rate > 0 else float("nan")
        if not (ratio >= 1 and abs(ratio - round(ratio)) < 1e-9):
            raise ConfigError(f"--log-rate {args.log_rate:g}: sample_rate_Hz "
                              f"{cfg.run.sample_rate_Hz:g} must be an integer multiple of it")
        decimate = int(round(ratio))
    from ..core.augmented import model_effects
    effects = model_effects(cfg, args.model)
    names = tuple(getattr(e, "name", type(e).__name__) for e in effects)
    summary = make_bag(cfg, args.out, duration_s=args.duration, seed=args.seed, effects=effects,
                       effects_names=names, declared_cfg=declared_cfg,
                       declare_dynamic=not args.undeclared_dynamic, slip_steps=steps,
                       step_every_s=args.step_every, settle_s=args.settle, decimate=decimate,
                       truth_samples=not args.no_truth_samples, overwrite=args.force,
                       progress=True)
    print(f"wrote {summary['path']}: {summary['samples']} samples x 4 topics, "
          f"{summary['duration_s']:.2f} s, {summary['size_bytes'] / 1e6:.2f} MB "
          f"(simulated in {summary['sim_wall_s']:.2f} s, written in {summary['write_wall_s']:.2f} s)")
    return 0
