"""`terra-ros sim`: run the virtual testbed and summarise it (mean and RMS per channel)."""
from __future__ import annotations

import json
import math
import sys
import time

from ..core.config import load_config
from ..core.testbed import CHANNELS, VirtualTestbed, summarize


def add_parser(sub):
    p = sub.add_parser("sim", help="simulate the single-wheel testbed")
    p.add_argument("--config", required=True, help="preset YAML (see config/)")
    p.add_argument("--load", type=float, help="normal load W [N]")
    p.add_argument("--slip", type=float, help="slip ratio i in [0, 1)")
    p.add_argument("--eta", type=float, help="rear sinkage ratio eta")
    p.add_argument("--duration", type=float, help="simulated time [s] (default: preset)")
    p.add_argument("--window", type=float, nargs=2, metavar=("T0", "T1"),
                   help="RMS/mean window [s] (default: second half of the run)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor noise")
    p.add_argument("--sensor", action="store_true", help="enable the sensor model (noise + 5 Hz filter)")
    p.add_argument("--model", choices=("thesis", "augmented"), default="thesis",
                   help="thesis model (default) or the model augmented with the effect found "
                        "in the published data (see README, 'Closing the loop on published data')")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="PNG", help="draw the four time series to a PNG file")
    p.add_argument("--force", action="store_true", help="replace an existing --plot file")
    p.error = _one_line_error
    return p


def _one_line_error(message: str):
    """argparse errors as one line (the CLI's convention), exit code 2."""
    print(f"terra-ros sim: error: {message}", file=sys.stderr)
    sys.exit(2)


#: one run is held in memory (about 100 bytes per sample): a cap keeps it well inside RAM
MAX_SAMPLES = 50_000_000


def _check_args(args, cfg) -> None:
    from ..cli import CommandError, check_output_file

    n = cfg.run.duration_s * cfg.run.sample_rate_Hz
    if n > MAX_SAMPLES:
        raise CommandError(f"--duration {cfg.run.duration_s:g} s at {cfg.run.sample_rate_Hz:g} Hz "
                           f"is {n:.3g} samples, more than {MAX_SAMPLES:.0e} in one run")
    if round(n) < 3:             # the default window (second half) needs two samples
        raise CommandError(f"--duration {cfg.run.duration_s:g} s at {cfg.run.sample_rate_Hz:g} Hz "
                           f"gives {round(n)} samples, fewer than 3")

    if args.window is not None:
        t0, t1 = args.window
        dur = cfg.run.duration_s
        if not (math.isfinite(t0) and math.isfinite(t1) and 0.0 <= t0 < t1 <= dur):
            raise CommandError(f"--window {t0:g} {t1:g}: need 0 <= T0 < T1 <= duration ({dur:g} s)")
        if (t1 - t0) * cfg.run.sample_rate_Hz < 2:
            raise CommandError(f"--window {t0:g} {t1:g} holds fewer than two samples")
    if args.plot:
        check_output_file(args.plot, "--plot", args.force)


def build_testbed(args):
    cfg = load_config(args.config).with_overrides(load_N=args.load, slip=args.slip, eta=args.eta,
                                                  duration_s=args.duration)
    if args.sensor:
        from dataclasses import replace
        cfg = replace(cfg, sensor=replace(cfg.sensor, enabled=True))
    _check_args(args, cfg)
    from ..core.augmented import model_effects
    return cfg, VirtualTestbed(cfg, seed=args.seed, effects=model_effects(cfg, args.model))


def run(args) -> int:
    from ..cli import CommandError

    t0 = time.perf_counter()
    cfg, tb = build_testbed(args)   # per operating point: force tables, static sinkage
    t_tables = time.perf_counter()
    # one-time: a throwaway one-sample run loads the compiled loop (numba's disk cache) with
    # the run's types; the tables come from the memo, the run itself is untouched
    build_testbed(args)[1].advance(1)
    t_setup = time.perf_counter()
    n = int(round(cfg.run.duration_s * cfg.run.sample_rate_Hz))
    block = tb.advance(n)
    t_end = time.perf_counter()
    wall = t_end - t0
    try:
        summary = summarize(block, tuple(args.window) if args.window else None)
    except ValueError as exc:       # a window without two samples
        raise CommandError(str(exc)) from None
    # the whole command (as before), and the loop alone: what a re-simulation loop (analysis,
    # published loop) pays per run once the kernel is loaded and the tables are memoised
    summary["realtime_factor"] = cfg.run.duration_s / wall if wall > 0 else float("inf")
    loop = t_end - t_setup
    summary["realtime_factor_loop"] = cfg.run.duration_s / loop if loop > 0 else float("inf")
    summary["startup_s"] = {"kernel_load": t_setup - t_tables, "tables": t_tables - t0}
    if args.plot:
        try:
            plot_block(block, args.plot, title=f"{cfg.name}: W={cfg.rig.normal_load_N:g} N, "
                       f"i={cfg.run.slip:g}, eta={cfg.contact.eta:g}, model={args.model}")
        except (OSError, ValueError) as exc:
            raise CommandError(f"--plot {args.plot}: {exc}") from None
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{cfg.name}: W = {cfg.rig.normal_load_N:g} N, slip = {cfg.run.slip:g}, "
              f"eta = {cfg.contact.eta:g}, {cfg.run.duration_s:g} s at {cfg.run.sample_rate_Hz:g} Hz, "
              f"model = {args.model}")
        t0w, t1w = summary["window_s"]
        print(f"window {t0w:.2f}-{t1w:.2f} s        mean          RMS (mean-adjusted)")
        units = {"sinkage_m": (1e3, "mm"), "drawbar_pull_N": (1, "N"),
                 "normal_force_N": (1, "N"), "torque_Nm": (1, "N m")}
        for ch in CHANNELS:
            f, u = units[ch]
            print(f"  {ch:<16} {summary['mean'][ch] * f:12.4f} {summary['rms'][ch] * f:12.4f}  {u}")
        st = summary["startup_s"]
        print(f"real-time factor: {summary['realtime_factor_loop']:.0f}x for the simulation loop; "
              f"{summary['realtime_factor']:.0f}x for the whole command (one-time start-up: "
              f"compiled loop {st['kernel_load']:.2f} s, force tables {st['tables']:.3f} s)")
        if args.plot:
            print(f"plot: {args.plot}")
    return 0


def plot_block(block, path, title=""):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(9, 8), sharex=True)
    spec = [("sinkage_m", 1e3, "sinkage [mm]"), ("drawbar_pull_N", 1, "drawbar pull [N]"),
            ("normal_force_N", 1, "normal force [N]"), ("torque_Nm", 1, "torque [N m]")]
    for ax, (ch, f, label) in zip(axes, spec):
        ax.plot(block.t_s, getattr(block, ch) * f, lw=0.8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
