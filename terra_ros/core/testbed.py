"""The virtual single-wheel testbed (thesis Appendix A/B, Fig. 3.6).

Vertical dynamics of the counterbalanced rig, sinkage z positive down:

    M z'' = W - Fz(z, t) - C z'          (Appendix A step 6)

with W the net normal load, M the moving mass (rig + counterbalance + pulley, ERRATA 7),
C the viscous damper (800 N s/m).  The wheel turns at omega_w; the carriage moves the
terrain at V = (1 - i) omega_w r.  Samples at ``run.sample_rate_Hz``.

Speed: the soil forces depend on the state only through z (and, for grousers, the grouser
phase), so they are tabulated once per operating point with the vectorised model and then
read by linear interpolation inside a scalar RK4 loop.  The tables are exact model values
(tests compare them with direct evaluation); a slip or load change re-tabulates.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy import optimize, signal

from . import model
from .config import TestbedConfig, validate

CHANNELS = ("sinkage_m", "drawbar_pull_N", "normal_force_N", "torque_Nm")


class SimulationError(RuntimeError):
    """The simulated wheel left the model's domain (e.g. sank beyond the wheel)."""


@dataclass
class SampleBlock:
    """A block of consecutive testbed samples (all arrays of equal length)."""

    t_s: np.ndarray
    sinkage_m: np.ndarray
    drawbar_pull_N: np.ndarray
    normal_force_N: np.ndarray
    torque_Nm: np.ndarray
    wheel_angle_rad: np.ndarray
    wheel_speed_rad_s: np.ndarray
    carriage_speed_m_s: np.ndarray
    # ground truth of the dynamic term (never published as a measurement)
    amplitude_Pa: np.ndarray
    omega_rad_s: np.ndarray
    phase_arg_rad: np.ndarray    # omega t + Phi as used by the model
    slip: np.ndarray
    normal_load_N: np.ndarray

    def __len__(self) -> int:
        return len(self.t_s)

    @staticmethod
    def concatenate(blocks: list["SampleBlock"]) -> "SampleBlock":
        names = SampleBlock.__dataclass_fields__.keys()
        return SampleBlock(**{n: np.concatenate([getattr(b, n) for b in blocks]) for n in names})

    def slice(self, sl: slice) -> "SampleBlock":
        names = SampleBlock.__dataclass_fields__.keys()
        return SampleBlock(**{n: getattr(self, n)[sl] for n in names})


def static_sinkage(cfg: TestbedConfig, slip: float | None = None, load_N: float | None = None) -> float:
    """Sinkage at which the static vertical force equals the load, Fz0(z) = W [m]."""
    slip = cfg.run.slip if slip is None else slip
    W = cfg.rig.normal_load_N if load_N is None else load_N
    zmax = 0.999 * cfg.wheel.radius_m / max(cfg.contact.eta, 1.0)

    def f(z):
        return float(model.force_parts(z, slip, cfg.wheel, cfg.soil, cfg.contact).normal_force_N[0]) - W

    if f(zmax) < 0:
        raise SimulationError(f"the soil cannot carry {W} N before the wheel sinks beyond "
                              f"its radius (eta*z > r): lower the load or stiffen the soil")
    return float(optimize.brentq(f, 1e-9, zmax, xtol=1e-12))


class _Tables:
    """Force tables in z (and grouser phase) for one operating point."""

    def __init__(self, cfg: TestbedConfig, slip: float, z_top: float, nz: int = 8001):
        self.z_top = z_top
        self.nz = nz
        self.dz = z_top / (nz - 1)
        z = np.linspace(0.0, z_top, nz)
        z[0] = 1e-12
        fp = model.force_parts(z, slip, cfg.wheel, cfg.soil, cfg.contact)
        self.f0z = fp.normal_force_N.tolist()
        self.f0x = fp.drawbar_pull_N.tolist()
        self.t0 = fp.torque_Nm.tolist()
        self.gz = fp.gain_normal_m2.tolist()
        self.gx = fp.gain_drawbar_m2.tolist()
        self.gt = fp.gain_torque_m3.tolist()
        d = cfg.dynamic
        lc = model.contact_length(fp.theta_f, fp.theta_r, cfg.wheel.radius_m)
        amp = model.density_amplitude(lc, d, cfg.soil) if d.enabled else np.zeros_like(lc)
        self.a_gamma = amp.tolist()
        # grouser passive-stress amplitude on a (z, grouser phase) grid
        self.grouser = cfg.wheel.has_grousers and d.enabled and d.kg_prime > 0
        if self.grouser:
            ng = cfg.wheel.grouser_count
            self.npsi = 128
            self.psi_period = 2 * math.pi / ng
            self.nzg = 201
            self.dzg = z_top / (self.nzg - 1)
            zg = np.linspace(0.0, z_top, self.nzg)
            zg[0] = 1e-12
            psi = np.arange(self.npsi + 1) * self.psi_period / self.npsi
            rows = []
            for k0 in range(0, self.nzg, 50):
                zz = zg[k0:k0 + 50, None]
                rows.append(d.kg_prime * model.mean_passive_stress(
                    zz, psi[None, :], slip, cfg.wheel, cfg.soil, cfg.contact))
            self.a_sigma = np.vstack(rows)  # (nzg, npsi+1)
            self.a_sigma_flat = self.a_sigma.ravel().tolist()


class VirtualTestbed:
    """Streaming simulation of the single-wheel testbed.

    >>> tb = VirtualTestbed(cfg, seed=1)
    >>> block = tb.advance(1000)       # one second at 1 kHz
    >>> tb.set_slip(0.5)               # operating point changes are tracked
    """

    def __init__(self, cfg: TestbedConfig, seed: int | None = 0, effects=()):
        validate(cfg)
        self.cfg = cfg
        self.effects = list(effects)     # undeclared physics, see terra_ros.core.effects
        self.dt = 1.0 / cfg.run.sample_rate_Hz
        self.n = 0                       # samples produced so far
        self.t = 0.0
        self.z = cfg.rig.initial_sinkage_m
        self.v = 0.0
        self.wheel_angle = 0.0
        self.slip = cfg.run.slip
        self.load = cfg.rig.normal_load_N
        self.omega = model.oscillation_frequency(cfg, self.slip)
        self.phase_time = 0.0            # integral of omega dt for the smooth wheel
        self.terrain_x = 0.0             # distance travelled over the terrain [m]
        self.rng = np.random.default_rng(seed)
        self._sensor_state = None
        self._build_tables()

    # -- operating point -------------------------------------------------------------------
    def _build_tables(self) -> None:
        z_eq = static_sinkage(self.cfg, self.slip, self.load)
        zgeo = 0.999 * self.cfg.wheel.radius_m / max(self.cfg.contact.eta, 1.0)
        z_top = min(zgeo, max(3.0 * z_eq, 2.0 * self.z, 0.01))
        self.z_eq = z_eq
        self.tables = _Tables(self.cfg, self.slip, z_top)

    def set_slip(self, slip: float) -> None:
        cfg = self.cfg.with_overrides(slip=slip)   # validates
        self.cfg = cfg
        self.slip = float(slip)
        self.omega = model.oscillation_frequency(cfg, self.slip)
        self._build_tables()

    def set_load(self, load_N: float) -> None:
        cfg = self.cfg.with_overrides(load_N=load_N)
        self.cfg = cfg
        self.load = float(load_N)
        self._build_tables()

    @property
    def carriage_speed(self) -> float:
        return (1.0 - self.slip) * self.cfg.run.wheel_speed_rad_s * self.cfg.wheel.radius_m

    # -- simulation ------------------------------------------------------------------------
    def advance(self, n_samples: int) -> SampleBlock:
        """Produce the next n samples (sample k at t = (n0 + k) dt, state before the step)."""
        cfg = self.cfg
        tb = self.tables
        dt = self.dt
        M, C, W = cfg.rig.moving_mass_kg, cfg.rig.damping_Ns_per_m, self.load
        ww = cfg.run.wheel_speed_rad_s
        phi0 = cfg.dynamic.phase_rad
        grouser = cfg.wheel.has_grousers
        ng = cfg.wheel.grouser_count
        omega = self.omega
        n = int(n_samples)
        # time-only quantities, at whole and half steps
        k = np.arange(2 * n + 1) * 0.5
        if grouser:
            ang = self.wheel_angle + ww * dt * k
            arg = ng * ang + phi0
        else:
            arg = self.phase_time + omega * dt * k + phi0
        sin_arg = np.sin(arg).tolist()
        t_half = (self.n + k) * dt
        x_half = self.terrain_x + self.carriage_speed * dt * k
        ang_half = self.wheel_angle + ww * dt * k
        scale = np.ones_like(k); extra = np.zeros_like(k); zoff = np.zeros_like(k)
        fric = []
        for e in self.effects:
            scale = scale * e.stress_scale(t_half, x_half, ang_half)
            extra = extra + e.extra_pressure_Pa(t_half, x_half, ang_half)
            zoff = zoff + e.sinkage_offset_m(t_half, x_half, ang_half)
            if getattr(e, "guide_friction", None) is not None:
                fric.append(e.guide_friction)
        has_fx = bool(self.effects)
        scale_l, extra_l, zoff_l = scale.tolist(), extra.tolist(), zoff.tolist()
        fric_fn = fric[0] if fric else None
        if tb.grouser:
            psi = np.mod(self.wheel_angle + ww * dt * k, tb.psi_period) / tb.psi_period * tb.npsi
            psi_i = np.minimum(psi.astype(int), tb.npsi - 1)
            psi_f = (psi - psi_i).tolist()
            psi_i = psi_i.tolist()
            a_flat, npsi1, dzg = tb.a_sigma_flat, tb.npsi + 1, tb.dzg
        f0z, gz, ag = tb.f0z, tb.gz, tb.a_gamma
        inv_dz = 1.0 / tb.dz
        nz1 = tb.nz - 1
        z, v = self.z, self.v
        out_z = np.empty(n); out_v = np.empty(n); out_amp = np.empty(n)
        out_idx = np.empty(n, dtype=np.int64); out_fr = np.empty(n)
        use_g = tb.grouser

        def amp_at(zz, h):
            x = zz * inv_dz
            i = int(x)
            if i < 0 or i >= nz1:
                raise _OutOfTable(zz)
            fr = x - i
            a = ag[i] + fr * (ag[i + 1] - ag[i])
            if use_g:
                xg = zz / dzg
                ig = int(xg)
                frg = xg - ig
                jp, fp = psi_i[h], psi_f[h]
                base = ig * npsi1 + jp
                a00 = a_flat[base]; a01 = a_flat[base + 1]
                a10 = a_flat[base + npsi1]; a11 = a_flat[base + npsi1 + 1]
                a += (a00 + fp * (a01 - a00)) * (1 - frg) + (a10 + fp * (a11 - a10)) * frg
            return i, fr, a

        def accel(zz, vv, h):
            if has_fx:
                ze = zz + zoff_l[h]
                i, fr, a = amp_at(ze, h)
                fz = scale_l[h] * (f0z[i] + fr * (f0z[i + 1] - f0z[i])) + (
                    a * sin_arg[h] + extra_l[h]) * (gz[i] + fr * (gz[i + 1] - gz[i]))
                f = W - fz - C * vv
                if fric_fn is not None:
                    f -= fric_fn(vv, f)
                return f / M
            i, fr, a = amp_at(zz, h)
            fz = f0z[i] + fr * (f0z[i + 1] - f0z[i]) + a * sin_arg[h] * (gz[i] + fr * (gz[i + 1] - gz[i]))
            return (W - fz - C * vv) / M

        hdt = 0.5 * dt
        try:
            for s in range(n):
                h = 2 * s
                i, fr, a = amp_at(z + zoff_l[h] if has_fx else z, h)
                out_z[s] = z; out_v[s] = v; out_amp[s] = a; out_idx[s] = i; out_fr[s] = fr
                # classical RK4 on (z, v)
                k1v = accel(z, v, h); k1z = v
                k2v = accel(z + hdt * k1z, v + hdt * k1v, h + 1); k2z = v + hdt * k1v
                k3v = accel(z + hdt * k2z, v + hdt * k2v, h + 1); k3z = v + hdt * k2v
                k4v = accel(z + dt * k3z, v + dt * k3v, h + 2); k4z = v + dt * k3v
                z += dt / 6.0 * (k1z + 2 * k2z + 2 * k3z + k4z)
                v += dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
                if not (z == z):  # NaN guard
                    raise SimulationError("simulation diverged (sinkage is NaN)")
        except _OutOfTable as exc:
            return self._retry_wider(n, exc.z)
        # outputs from the tables at the sample states
        idx, fr = out_idx, out_fr
        def lerp(tab):
            arr = np.asarray(tab)
            return arr[idx] + fr * (arr[idx + 1] - arr[idx])
        dp = out_amp * np.asarray(sin_arg[0:2 * n:2]) + extra[0:2 * n:2]
        sc = scale[0:2 * n:2]
        fz = sc * lerp(tb.f0z) + dp * lerp(tb.gz)
        fx = sc * lerp(tb.f0x) + dp * lerp(tb.gx)
        tq = sc * lerp(tb.t0) + dp * lerp(tb.gt)
        t = (self.n + np.arange(n)) * dt
        angle = self.wheel_angle + ww * dt * np.arange(n)
        block = SampleBlock(
            t_s=t, sinkage_m=out_z, drawbar_pull_N=fx, normal_force_N=fz, torque_Nm=tq,
            wheel_angle_rad=angle, wheel_speed_rad_s=np.full(n, ww),
            carriage_speed_m_s=np.full(n, self.carriage_speed),
            amplitude_Pa=out_amp, omega_rad_s=np.full(n, omega),
            phase_arg_rad=np.asarray(arg[0:2 * n:2]), slip=np.full(n, self.slip),
            normal_load_N=np.full(n, W))
        # advance the clock
        self.z, self.v = z, v
        self.n += n
        self.t = self.n * dt
        self.wheel_angle += ww * dt * n
        self.terrain_x += self.carriage_speed * dt * n
        self.phase_time += omega * dt * n
        if cfg.sensor.enabled:
            block = self._apply_sensor(block)
        return block

    def _retry_wider(self, n: int, z_bad: float) -> SampleBlock:
        zgeo = 0.999 * self.cfg.wheel.radius_m / max(self.cfg.contact.eta, 1.0)
        if not math.isfinite(z_bad) or z_bad < 0 or self.tables.z_top >= zgeo:
            raise SimulationError(
                f"sinkage {z_bad:.4g} m left the model's domain [0, {zgeo:.4g}) m "
                "(eta*z beyond the wheel radius)")
        self.tables = _Tables(self.cfg, self.slip, min(zgeo, 2 * self.tables.z_top))
        return self.advance(n)

    # -- sensor model (noise + Eq. 2.4 Butterworth) -------------------------------------------
    def _apply_sensor(self, block: SampleBlock) -> SampleBlock:
        sn = self.cfg.sensor
        noise = {"sinkage_m": sn.sinkage_noise_m, "drawbar_pull_N": sn.drawbar_pull_noise_N,
                 "normal_force_N": sn.normal_force_noise_N, "torque_Nm": sn.torque_noise_Nm}
        if self._sensor_state is None:
            b, a = butterworth(self.cfg)
            zi0 = signal.lfilter_zi(b, a)
            self._sensor_state = {"b": b, "a": a,
                                  "zi": {ch: zi0 * getattr(block, ch)[0] for ch in CHANNELS}}
        st = self._sensor_state
        out = {}
        for ch in CHANNELS:
            x = getattr(block, ch) + self.rng.normal(0.0, noise[ch], len(block))
            if sn.filter_enabled:
                x, st["zi"][ch] = signal.lfilter(st["b"], st["a"], x, zi=st["zi"][ch])
            out[ch] = x
        return replace(block, **out)


class _OutOfTable(Exception):
    def __init__(self, z):
        self.z = z


def butterworth(cfg: TestbedConfig):
    """The thesis' data filter (Eq. 2.4, corrected by ERRATA 3): Butterworth low-pass."""
    sn = cfg.sensor
    return signal.butter(sn.filter_order, sn.filter_cutoff_Hz / (cfg.run.sample_rate_Hz / 2))


def simulate(cfg: TestbedConfig, duration_s: float | None = None, seed: int | None = 0,
             effects=()) -> SampleBlock:
    """Run the testbed for ``duration_s`` (default ``run.duration_s``) and return all samples.

    ``effects`` are optional undeclared physics (:mod:`terra_ros.core.effects`).
    """
    dur = cfg.run.duration_s if duration_s is None else duration_s
    n = int(round(dur * cfg.run.sample_rate_Hz))
    tb = VirtualTestbed(cfg, seed=seed, effects=effects)
    return tb.advance(n)


def mean_adjusted_rms(x) -> float:
    """RMS about the mean over the window: how the thesis' RMS tables are computed."""
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean((x - x.mean()) ** 2)))


def summarize(block: SampleBlock, window_s: tuple[float, float] | None = None) -> dict:
    """Mean and mean-adjusted RMS of the four channels over a window (default: 2nd half)."""
    t = block.t_s
    if window_s is None:
        window_s = (float(t[0] + 0.5 * (t[-1] - t[0])), float(t[-1]))
    t0, t1 = window_s
    m = (t >= t0) & (t <= t1)
    if m.sum() < 2:
        raise ValueError(f"window {window_s} holds fewer than two samples")
    return {
        "mean": {ch: float(np.mean(getattr(block, ch)[m])) for ch in CHANNELS},
        "rms": {ch: mean_adjusted_rms(getattr(block, ch)[m]) for ch in CHANNELS},
        "window_s": [float(t0), float(t1)],
    }
