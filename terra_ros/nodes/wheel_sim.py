"""`wheel_sim`: the virtual single-wheel testbed as a ROS 2 node (CONTRACT.md topics).

Runs :class:`terra_ros.core.testbed.VirtualTestbed` live and publishes, per sample and with
identical header stamps, ``/wheel/wrench``, ``/wheel/sinkage``, ``/wheel/joint_states`` and
``/testbed/carriage``; ``/testbed/config`` (transient local) once and again whenever slip or
load change; ground truth for tests on ``/sim/truth`` (transient local, YAML).

Names are relative (``wheel/wrench`` ...): at the root namespace they are the contract's
``/wheel/wrench`` ...; ``-r __ns:=/fl`` moves the wheel's whole set to ``/fl/wheel/wrench`` ...
(``/clock`` stays global).

Pacing: the testbed is computed ``batch_period_s`` (20 ms) at a time, but its samples go out
one sample period apart: a steady-clock tick every ``publish_period_s`` (1 ms) publishes the
samples that are due (``rate_factor`` x real time), each with its own stamp (sample k at
k / sample_rate).  A depth-5 best-effort subscriber (``ros2 topic hz``) therefore never sees
a burst of 20 (benchmarks/bench_pacing.py measures what that costs).
With ``publish_clock`` the node is the clock source: stamps start at 0 and ``/clock``
follows the last published sample, so consumers run with ``use_sim_time:=true`` at any
``rate_factor``.  Without it stamps are ``now() at start + k / sample_rate``.

Parameters (``--ros-args --params-file config/wheel_sim.yaml``): see :data:`PARAMS`.
``slip`` and ``load_N`` may change while running; impossible values (slip outside [0, 1),
load <= 0, NaN, a load the soil cannot carry) are rejected with the reason and the node
keeps running.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import replace

import yaml
from scipy import signal
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from geometry_msgs.msg import PointStamped, TwistStamped, WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from ..core.config import ConfigError, config_to_dict, contract_config_dict, load_config, validate
from ..core.testbed import SimulationError, VirtualTestbed, butterworth, static_sinkage
from . import declare_with_ranges, describe, msgs, node_main, resolve_config, usage

# name: (default, description[, (lo, hi) shown by `ros2 param describe`]); None defaults come
# from the preset.  The node checks every value itself (one-line reasons); the ranges are what
# rclpy enforces on `ros2 param set` while running.
PARAMS = {
    "config": ("smooth_wheel.yaml", "preset YAML: a path, or a name in share/terra_ros/config"),
    "load_N": (None, "normal load W [N] (default: preset); may change while running",
               (1e-3, 1e5)),
    "slip": (None, "slip ratio i in [0, 1) (default: preset); may change while running",
             (0.0, 0.999)),
    "eta": (None, "rear sinkage ratio eta (default: preset)", (1e-3, 10.0)),
    "sensor_noise": (None, "sensor model: white noise + 5 Hz Butterworth (default: preset)"),
    "seed": (0, "seed of the sensor noise", (0, 2**31 - 1)),
    "model": ("thesis", "'thesis' or 'augmented' (adds the effect found in the published data)"),
    "sample_rate_Hz": (None, "sample rate [Hz] (default: preset, 1 kHz)", (1.0, 1e5)),
    "rate_factor": (1.0, "simulated seconds per wall-clock second", (1e-3, 1e3)),
    "publish_clock": (False, "publish /clock (stamps from 0): consumers use use_sim_time"),
    "batch_period_s": (0.02, "simulated block computed at a time [s]; its samples go out one "
                       "per sample period (a depth-5 best-effort subscriber keeps up)", (1e-3, 1.0)),
    "publish_period_s": (0.001, "wall-clock period of the publishing tick [s]: 0.001 = one "
                         "sample a tick at 1 kHz (a depth-5 best-effort queue keeps up)",
                         (1e-4, 1.0)),
    "truth_period_s": (1.0, "simulated time between sim/truth messages [s]", (0.0, 3600.0)),
    "qos_depth": (2000, "history depth of the measurement publishers (resend window)",
                  (1, 100000)),
    "mute": ("", "fault injection: comma-separated measurement topics not published"),
    "prior_kphi_prime": (0.0, "declared soil_prior k'phi (0: the preset's value)", (0.0, 1e5)),
    "prior_phi_deg": (0.0, "declared soil_prior phi [deg] (0: the preset's value)", (0.0, 89.99)),
    "prior_K_m": (0.0, "declared soil_prior K [m] (0: the preset's value)", (0.0, 10.0)),
}
MUTABLE = ("slip", "load_N", "rate_factor", "mute")
#: simulated samples per wall-clock second (sample_rate_Hz x rate_factor) the node accepts:
#: far beyond what it can publish, small enough that a catch-up step fits in memory
MAX_SAMPLES_PER_S = 1.0e6



def as_float(value, name: str) -> float:
    """A finite float from a parameter value, else ValueError with the reason."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a number (got {value!r})")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite (got {value!r})")
    return value


class WheelSim(Node):
    def __init__(self):
        super().__init__("wheel_sim")
        self.declare_parameter("config", PARAMS["config"][0],
                               ParameterDescriptor(description=PARAMS["config"][1]))
        path = resolve_config(self.get_parameter("config").value)
        preset = load_config(path)
        defaults = {"load_N": preset.rig.normal_load_N, "slip": preset.run.slip,
                    "eta": preset.contact.eta, "sensor_noise": preset.sensor.enabled,
                    "sample_rate_Hz": preset.run.sample_rate_Hz}
        for name, (default, descr, *_) in PARAMS.items():
            if name != "config":
                default = defaults.get(name, default)
                # numbers accept ints too (``slip: 0`` in a params file); checked below
                self.declare_parameter(name, default, describe(descr, default))
        p = {name: self.get_parameter(name).value for name in PARAMS}
        cfg = preset.with_overrides(load_N=as_float(p["load_N"], "load_N"),
                                    slip=as_float(p["slip"], "slip"),
                                    eta=as_float(p["eta"], "eta"))
        cfg = replace(cfg, sensor=replace(cfg.sensor, enabled=bool(p["sensor_noise"])),
                      run=replace(cfg.run, sample_rate_Hz=as_float(p["sample_rate_Hz"], "sample_rate_Hz")))
        validate(cfg)                                   # the replaced sample rate and sensor
        self.rate = cfg.run.sample_rate_Hz
        self.rate_factor = self._check_rate_factor(p["rate_factor"])
        self.preset_path = str(path)
        self.seed = int(p["seed"])
        from ..core.augmented import model_effects
        self.tb = VirtualTestbed(cfg, seed=self.seed, effects=model_effects(cfg, p["model"]))
        # the first advance() would import scipy.signal's filters lazily (~1 s on a busy
        # machine) inside the paced loop: load them now
        signal.lfilter(*butterworth(cfg), [0.0, 0.0], zi=signal.lfilter_zi(*butterworth(cfg)))
        self.publish_clock = bool(p["publish_clock"])
        self.truth_period = as_float(p["truth_period_s"], "truth_period_s")
        if self.truth_period < 0:
            raise ValueError(f"truth_period_s must be >= 0 (got {self.truth_period!r})")
        self.prior = {k: as_float(p["prior_" + k], "prior_" + k)
                      for k in ("kphi_prime", "phi_deg", "K_m")}
        self.muted = self._check_mute(p["mute"])
        validate(self.declared_config(cfg))             # e.g. prior_phi_deg beyond 90

        depth = int(p["qos_depth"])
        self.pub_wrench = self.create_publisher(WrenchStamped, msgs.WRENCH_TOPIC, depth)
        self.pub_sinkage = self.create_publisher(PointStamped, msgs.SINKAGE_TOPIC, depth)
        self.pub_joint = self.create_publisher(JointState, msgs.JOINT_TOPIC, depth)
        self.pub_carriage = self.create_publisher(TwistStamped, msgs.CARRIAGE_TOPIC, depth)
        self.pubs = (self.pub_wrench, self.pub_sinkage, self.pub_joint, self.pub_carriage)
        self.pub_config = self.create_publisher(String, msgs.CONFIG_TOPIC, msgs.LATCHED)
        self.pub_truth = self.create_publisher(String, msgs.TRUTH_TOPIC, msgs.LATCHED)
        self.pub_clock = (self.create_publisher(ClockMsg, msgs.CLOCK_TOPIC, 10)
                          if self.publish_clock else None)

        self.stamp0_ns = 0 if self.publish_clock else self.get_clock().now().nanoseconds
        self.n_pub = 0                      # samples simulated so far (stamp index)
        self._started = False
        self.lagged = 0                     # samples skipped because the node fell behind
        self._amp_sum = 0.0
        self._amp_n = 0
        self._amp_min = math.inf
        self._amp_max = -math.inf
        self._next_truth = 0
        self._last = None                   # last computed block (for the truth message)
        self._buf: list = []                # computed, not yet published sample messages
        self._buf_pos = 0
        self._next_clock = 0                # sample index of the next /clock message
        self.failed: str | None = None
        self._rebase()
        self.publish_config()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        period = as_float(p["batch_period_s"], "batch_period_s")
        if not period > 0:
            raise ValueError(f"batch_period_s must be > 0 (got {period!r})")
        self.block_period = period
        tick = as_float(p["publish_period_s"], "publish_period_s")
        if not 0 < tick <= period:
            raise ValueError(f"publish_period_s must be in (0, batch_period_s = {period:g}] "
                             f"(got {tick!r})")
        self.timer = self.create_timer(tick, self._tick, clock=steady)
        declare_with_ranges(self, PARAMS)
        self.get_logger().info(
            f"{cfg.name} ({self.preset_path}): W = {cfg.rig.normal_load_N:g} N, slip = {cfg.run.slip:g}, "
            f"eta = {cfg.contact.eta:g}, sensor = {cfg.sensor.enabled}, {self.rate:g} Hz x "
            f"{self.rate_factor:g}, clock = {self.publish_clock}")

    # -- parameters ---------------------------------------------------------------------------
    def _check_rate_factor(self, value) -> float:
        v = as_float(value, "rate_factor")
        if v <= 0:
            raise ValueError(f"rate_factor must be > 0 (got {v!r})")
        if v * self.rate > MAX_SAMPLES_PER_S:
            raise ValueError(f"rate_factor {v:g} at {self.rate:g} Hz is {v * self.rate:.3g} "
                             f"samples per second, more than {MAX_SAMPLES_PER_S:.0e}")
        return v

    def _check_mute(self, value) -> frozenset:
        """Relative names of the muted topics; ``/wheel/sinkage``, ``wheel/sinkage`` and
        (under /fl) ``/fl/wheel/sinkage`` all name the same topic."""
        if not isinstance(value, str):
            raise ValueError(f"mute must be a string of topic names (got {value!r})")
        given = [t.strip() for t in value.split(",") if t.strip()]
        ns = self.get_namespace()
        unknown = [t for t in given if msgs.relative(t, ns) not in msgs.MEASUREMENT_TOPICS]
        if unknown:
            names = ", ".join(msgs.resolve(t, ns) for t in msgs.MEASUREMENT_TOPICS)
            raise ValueError(f"mute: unknown topic(s) {', '.join(sorted(unknown))} "
                             f"(measurement topics: {names})")
        return frozenset(msgs.relative(t, ns) for t in given)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate first (nothing changes unless every parameter is acceptable), then apply."""
        slip, load, rate_factor = self.tb.slip, self.tb.load, self.rate_factor
        muted = self.muted
        try:
            for prm in params:
                if prm.name == "mute":
                    muted = self._check_mute(prm.value)
                elif prm.name == "slip":
                    slip = as_float(prm.value, "slip")
                elif prm.name == "load_N":
                    load = as_float(prm.value, "load_N")
                elif prm.name == "rate_factor":
                    rate_factor = self._check_rate_factor(prm.value)
                elif prm.name in PARAMS:
                    raise ValueError(f"{prm.name} cannot change while running "
                                     f"(only {', '.join(MUTABLE)}); restart the node")
            if (slip, load) != (self.tb.slip, self.tb.load):
                cand = self.tb.cfg.with_overrides(slip=slip, load_N=load)   # ConfigError
                static_sinkage(cand)                                         # SimulationError
        except (ValueError, ConfigError, SimulationError) as exc:
            reason = str(exc)
            self.get_logger().warning(f"parameter change rejected: {reason}")
            return SetParametersResult(successful=False, reason=reason)
        changed = []
        operating_point = (self.tb.slip, self.tb.load)
        if (slip, load) != operating_point and self._amp_n:
            self._publish_truth()               # close the truth window of the old point
        if muted != self.muted:
            self.muted = muted
            changed.append(f"muted = {sorted(muted)}")
        try:
            if slip != self.tb.slip:
                self.tb.set_slip(slip)
                changed.append(f"slip = {slip:g}")
            if load != self.tb.load:
                self.tb.set_load(load)
                changed.append(f"load = {load:g} N")
        except (ValueError, ConfigError, SimulationError) as exc:   # checked above; be safe
            return SetParametersResult(successful=False, reason=str(exc))
        if rate_factor != self.rate_factor:
            self.rate_factor = rate_factor
            self._rebase()
            changed.append(f"rate_factor = {rate_factor:g}")
        if changed:
            self.get_logger().info("changed: " + ", ".join(changed))
        if (slip, load) != operating_point:     # what the experimenter declares changed
            self.publish_config()
            self._publish_truth()
        return SetParametersResult(successful=True)

    # -- publishing ---------------------------------------------------------------------------
    def declared_config(self, cfg=None):
        """What the experimenter knows: the running config with the declared soil prior."""
        cfg = self.tb.cfg if cfg is None else cfg
        soil = replace(cfg.soil, **{k: v for k, v in self.prior.items() if v > 0})
        return replace(cfg, soil=soil)

    def publish_config(self) -> None:
        doc = contract_config_dict(self.declared_config())
        self.pub_config.publish(String(data=yaml.safe_dump(doc, sort_keys=False)))

    def truth(self) -> dict:
        """Ground truth of the running simulation (for tests; never a measurement)."""
        tb = self.tb
        out = {"t_s": tb.t, "stamp_ns": self.stamp_ns(max(tb.n - 1, 0)),
               "namespace": self.get_namespace(), "node": self.get_fully_qualified_name(),
               "slip": tb.slip, "load_N": tb.load, "omega_rad_s": float(tb.omega),
               "static_sinkage_m": float(tb.z_eq), "sample_rate_Hz": self.rate,
               "seed": self.seed, "preset": self.preset_path, "lagged_samples": self.lagged,
               "simulation": config_to_dict(tb.cfg)}
        if self._amp_n:
            out["amplitude_Pa"] = self._amp_sum / self._amp_n
            out["amplitude_min_Pa"] = self._amp_min
            out["amplitude_max_Pa"] = self._amp_max
        if self._last is not None:
            blk = self._last
            out["phase_arg_rad"] = float(math.remainder(blk.phase_arg_rad[-1], 2 * math.pi))
            out["phase_stamp_ns"] = self.stamp_ns(tb.n - 1)
        if self.failed:
            out["failed"] = self.failed
        if self.muted:
            out["muted"] = sorted(self.muted)
        return out

    def _publish_truth(self) -> None:
        self.pub_truth.publish(String(data=yaml.safe_dump(self.truth(), sort_keys=False)))
        self._amp_sum, self._amp_n = 0.0, 0
        self._amp_min, self._amp_max = math.inf, -math.inf

    def stamp_ns(self, k: int) -> int:
        return self.stamp0_ns + (k * 1_000_000_000 * 1000) // int(round(self.rate * 1000))

    def _rebase(self) -> None:
        self._wall0 = time.monotonic()
        self._n0 = self.n_pub

    def _advance(self, n: int):
        try:
            return self.tb.advance(n)
        except SimulationError as exc:
            self.failed = str(exc)
            self.get_logger().error(f"simulation stopped: {exc}")
            self._publish_truth()
            return None

    def _compute(self, n: int) -> bool:
        """Simulate the next ``n`` samples into the publishing buffer (False: it failed)."""
        blk = self._advance(n)
        if blk is None:
            return False
        k0 = self.n_pub + self._buffered()
        stamps = [self.stamp_ns(k0 + k) for k in range(n)]
        self._buf = self._buf[self._buf_pos:] + msgs.block_msgs(blk, stamps)
        self._buf_pos = 0
        self._last = blk
        self._amp_sum += float(blk.amplitude_Pa.sum())
        self._amp_n += len(blk)
        self._amp_min = min(self._amp_min, float(blk.amplitude_Pa.min()))
        self._amp_max = max(self._amp_max, float(blk.amplitude_Pa.max()))
        if self.tb.t >= self._next_truth:
            self._publish_truth()
            self._next_truth = self.tb.t + self.truth_period
        return True

    def _buffered(self) -> int:
        return len(self._buf) - self._buf_pos

    def _skip(self, n: int) -> bool:
        """Drop ``n`` samples (buffered first): a gap in the data, like a DAQ that lost them."""
        drop = min(n, self._buffered())
        self._buf_pos += drop
        if n > drop and self._advance(n - drop) is None:
            return False
        self.n_pub += n
        return True

    def _tick(self) -> None:
        if self.failed:
            return
        if not self._started:          # pace from the first tick, not from __init__
            self._started = True
            if not self.publish_clock:
                self.stamp0_ns = self.get_clock().now().nanoseconds
            self._rebase()
            return
        per_s = self.rate * self.rate_factor
        due = int((time.monotonic() - self._wall0) * per_s) - (self.n_pub - self._n0)
        cap = max(1, int(5 * per_s * self.block_period))
        if due > cap:                  # fell behind (a starved CPU): do not burst
            skip = due - cap
            self.lagged += skip
            if self.publish_clock:     # we are the clock: simulated time just runs slower
                self._wall0 += skip / per_s
            elif not self._skip(skip):  # stamps stay on the wall clock: a gap in the data
                return
            due = cap
        if due <= 0:
            return
        block_n = max(1, int(round(self.block_period * self.rate)))
        if self._buffered() < due and not self._compute(max(block_n, due - self._buffered())):
            return
        pubs = [(i, pub) for i, (topic, pub) in enumerate(zip(msgs.MEASUREMENT_TOPICS, self.pubs))
                if topic not in self.muted]
        end = self._buf_pos + due
        for sample in self._buf[self._buf_pos:end]:
            for i, pub in pubs:
                pub.publish(sample[i])
        self._buf_pos = end
        self.n_pub += due
        if self.pub_clock is not None and self.n_pub >= self._next_clock:
            # /clock once a block (20 ms), not per sample: the last published stamp
            self.pub_clock.publish(ClockMsg(clock=self._buf[end - 1][0].header.stamp))
            self._next_clock = self.n_pub + block_n


HELP = usage("wheel_sim", "The virtual single-wheel testbed as a ROS 2 node (CONTRACT.md topics).",
             "config/wheel_sim.yaml", PARAMS)


def main(argv: list[str] | None = None) -> int:
    return node_main(WheelSim, "wheel_sim", HELP, argv)


if __name__ == "__main__":
    sys.exit(main())
