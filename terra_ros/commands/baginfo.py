"""`terra-ros bag-info BAG`: validate a contract bag and summarise it."""
from __future__ import annotations

import json

import numpy as np

from ..core import bagio


def add_parser(sub):
    p = sub.add_parser("bag-info", aliases=["baginfo"], help="validate a contract bag and summarise it")
    p.add_argument("bag", help="rosbag2 directory (metadata.yaml + .mcap)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--wheel", metavar="NS", help="the wheel to summarise in a bag of several "
                   "wheels (default: the first; all are listed)")
    return p


def _finite_mean(a) -> float | None:
    """Mean of the finite values (the non-finite ones are counted in the diagnostics)."""
    a = np.asarray(a, float)
    ok = np.isfinite(a)
    return float(np.mean(a[ok])) if ok.any() else None


def run(args) -> int:
    wheels = bagio.bag_wheels(args.bag)
    wheel = getattr(args, "wheel", None)
    if wheel is None and len(wheels) > 1:
        wheel = wheels[0]
    data = bagio.read_bag(args.bag, sim=True, wheel=wheel)
    topics = bagio.bag_topics(args.bag)
    cfg = data.config
    info = {
        "path": str(data.path),
        "samples": len(data),
        "duration_s": float(data.t_s[-1] - data.t_s[0]) if len(data) else 0.0,
        "sample_rate_Hz": data.sample_rate_Hz,
        "size_bytes": bagio.bag_size_bytes(args.bag),
        "topics": [{"name": t.name, "type": t.msgtype, "count": t.count,
                    "transient_local": t.transient_local} for t in topics],
        "declared": {"wheel_grousers": cfg.wheel.grouser_count, "normal_load_N": cfg.rig.normal_load_N,
                     "slip": cfg.run.slip, "eta": cfg.contact.eta,
                     "filtered": bool(cfg.sensor.enabled and cfg.sensor.filter_enabled)},
        "means": {f: _finite_mean(getattr(data, f)) for f in bagio.MEASUREMENT_FIELDS},
        "wheels": wheels,
        "wheel": bagio.normalize_namespace(wheel) if wheel is not None else (wheels or ["/"])[0],
        "has_truth": data.truth is not None,
        "diagnostics": data.diagnostics,
    }
    if args.json:    # strict JSON: an undefined number (one sample's rate) is null
        rate = info["sample_rate_Hz"]
        info["sample_rate_Hz"] = rate if np.isfinite(rate) else None
        print(json.dumps(info, allow_nan=False))
        return 0
    print(f"{info['path']}: {info['samples']} samples, {info['duration_s']:.3f} s at "
          f"{info['sample_rate_Hz']:.1f} Hz, {info['size_bytes'] / 1e6:.2f} MB")
    for t in topics:
        print(f"  {t.name:<22} {t.msgtype:<34} {t.count:>7}{'  transient-local' if t.transient_local else ''}")
    if len(wheels) > 1:
        print(f"wheels: {', '.join(wheels)} (summarised: {info['wheel']}; --wheel NS for another)")
    d = info["declared"]
    print(f"declared: grousers {d['wheel_grousers']}, W = {d['normal_load_N']:g} N, slip = {d['slip']:g}, "
          f"eta = {d['eta']:g}, filtered = {d['filtered']}")
    print("means: " + ", ".join(f"{k} {'n/a' if v is None else format(v, '.5g')}"
                                for k, v in info["means"].items()))
    for line in data.diagnostics:
        print(f"diagnostic: {line}")
    return 0
