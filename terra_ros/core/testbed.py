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

import copy
import math
import os
from collections import OrderedDict
from dataclasses import dataclass, replace

import numpy as np
from scipy import optimize

# scipy.signal (sensor filter) is imported where used: it costs ~0.7 s of CLI start-up

from . import model, testbed_kernel
from .config import TestbedConfig, validate
from .samples import CHANNELS  # the sample contract's channel names (core/samples.py)

#: force tables reach Z_BAND times the static (or present) sinkage, see _build_tables
Z_BAND = 1.5
#: longest RK4 step [s]; coarser sample intervals are split into equal sub-steps
MAX_STEP_S = 2e-3


#: per-process memo of force tables and static sinkages (see _memo); entries kept
CACHE_ENTRIES = 64
CACHE_ENV = "TERRA_ROS_TESTBED_CACHE"
_CACHE: OrderedDict = OrderedDict()


def _memo(key, make):
    """``make()`` once per key in this process (least recently used dropped first).

    Tables and static sinkages are pure functions of (wheel, soil, contact, dynamic, slip,
    load, table range): a re-simulation at the same operating point with other effects
    (the analysis' candidates, the published loop's seeds) reuses them, bit for bit.
    ``TERRA_ROS_TESTBED_CACHE=0`` turns the memo off (for the benchmarks' comparison).
    """
    if os.environ.get(CACHE_ENV, "1") == "0":
        return make()
    try:
        val = _CACHE.pop(key)
    except KeyError:
        val = make()
    _CACHE[key] = val
    while len(_CACHE) > CACHE_ENTRIES:
        _CACHE.popitem(last=False)
    return val


def _physics_key(cfg: TestbedConfig) -> str:
    """What the force tables depend on (frozen dataclasses; repr keeps every float bit)."""
    return repr((cfg.wheel, cfg.soil, cfg.contact, cfg.dynamic))


def clear_cache() -> None:
    _CACHE.clear()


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
    """Sinkage at which the static vertical force equals the load, Fz0(z) = W [m].

    Solved once per (wheel, soil, contact, slip, load) in a process (see _memo).
    """
    slip = cfg.run.slip if slip is None else slip
    W = cfg.rig.normal_load_N if load_N is None else load_N
    return _memo(("z_eq", repr((cfg.wheel, cfg.soil, cfg.contact)), float(slip), float(W)),
                 lambda: _solve_static_sinkage(cfg, slip, W))


def _solve_static_sinkage(cfg: TestbedConfig, slip: float, W: float) -> float:
    zmax = 0.999 * cfg.wheel.radius_m / max(cfg.contact.eta, 1.0)

    def f(z):
        return float(model.force_parts(z, slip, cfg.wheel, cfg.soil, cfg.contact).normal_force_N[0]) - W

    if f(zmax) < 0:
        raise SimulationError(f"the soil cannot carry {W} N before the wheel sinks beyond "
                              f"its radius (eta*z > r): lower the load or stiffen the soil")
    z_lo = 1e-9
    if f(z_lo) >= 0:
        raise SimulationError(f"a load of {W:g} N sinks the wheel less than {z_lo:g} m: "
                              "below the model's resolution, raise the load")
    try:
        return float(optimize.brentq(f, z_lo, zmax, xtol=1e-12))
    except (RuntimeError, ValueError) as exc:       # no convergence / NaN forces
        raise SimulationError(f"no static sinkage found for W = {W:g} N "
                              f"in (0, {zmax:.4g}) m ({exc})") from None


class _Tables:
    """Force tables in z (and grouser phase) for one operating point.

    * 1-D tables on a fine uniform z grid: static forces F0, unit-pressure gains G
      (Eqs. 4.9-4.11 split as F = F0 + dp G), A_gamma (Eq. 4.21/5.8), theta_f and theta_r.
    * Grousers: A_sigma = k'g sigma_p_bar(z, grouser phase) (Eqs. 5.3-5.7).  sigma_p_bar jumps
      whenever a grouser enters (theta_k = theta_f) or leaves (theta_k = theta_r) the contact,
      at phases that move with z, so it is not tabulated as such.  With d in [0, P) the
      distance of the front-most grouser in contact below theta_f (P = 2 pi / n_g), the
      grousers in contact sit at theta_f - d - m P, m = 0 .. c-1, with
      c = floor((theta_f - theta_r - d) / P) + 1 computed exactly from the actual z at every
      evaluation.  The tables hold the partial sums Q_c(z, d) = sum_{m<c} sigma_p(theta_f - d - m P)
      of the continuous single-grouser stress (model.grouser_passive_stress), which are smooth
      in (z, d), divided by c: sigma_p_bar = Q_c / c.  The jumps are therefore exact, not
      smeared over a table cell.
    * With ``dynamic.clip_negative_stress`` (ERRATA 9), the clipping correction
      C(z, u) = F(sigma0 + u clipped at 0) - (F0 + u G) for u < 0 on a (z, u) grid.
    """

    #: z rows and points per contact segment of the grouser table
    NZG = 101
    NSEG = 65
    #: (z, u) grid of the clipping correction
    NZC = 101
    NU = 65

    def __init__(self, cfg: TestbedConfig, slip: float, z_top: float, nz: int = 4001,
                 clip_u_max: float = 0.0):
        self.z_top = z_top
        self.nz = nz
        self.dz = z_top / (nz - 1)
        self.cfg, self.slip = cfg, slip
        z = np.linspace(0.0, z_top, nz)
        z[0] = 1e-12
        fp = model.force_parts(z, slip, cfg.wheel, cfg.soil, cfg.contact)
        d = cfg.dynamic
        lc = model.contact_length(fp.theta_f, fp.theta_r, cfg.wheel.radius_m)
        amp = model.density_amplitude(lc, d, cfg.soil) if d.enabled else np.zeros_like(lc)
        self.amp_max = float(np.max(amp))
        # the tables (the compiled loop and the vectorised output step read these arrays;
        # the Python loop reads them as lists, see as_list)
        self._lists: dict[str, list] = {}
        self.arrays = {"f0z": fp.normal_force_N, "f0x": fp.drawbar_pull_N, "t0": fp.torque_Nm,
                       "gz": fp.gain_normal_m2, "gx": fp.gain_drawbar_m2, "gt": fp.gain_torque_m3,
                       "a_gamma": amp, "theta_f": fp.theta_f, "span": fp.theta_f - fp.theta_r}
        # grouser passive-stress partial sums Q_c(z, d), c = 1 .. c_max (see class docstring)
        self.grouser = cfg.wheel.has_grousers and d.enabled and d.kg_prime > 0
        if self.grouser:
            period = 2 * math.pi / cfg.wheel.grouser_count
            self.psi_period = period
            # rows uniform in theta_f (the geometry is smooth in the angle, not in z ~ theta^2)
            tf_top = float(model.entry_angle(z_top, cfg.wheel.radius_m))
            self.dtg = tf_top / (self.NZG - 1)
            self.dd = period / (self.NSEG - 1)
            tf = np.linspace(0.0, tf_top, self.NZG)
            tf[0] = 1e-9
            zg = cfg.wheel.radius_m * (1.0 - np.cos(tf))
            span = tf - model.exit_angle(zg, cfg.wheel.radius_m, cfg.contact.eta)
            self.c_max = int(np.max(span) // period) + 1
            dgrid = np.linspace(0.0, period, self.NSEG)
            m = np.arange(self.c_max)
            theta = tf[:, None, None] - dgrid[None, :, None] - m[None, None, :] * period
            sp = model.grouser_passive_stress(zg[:, None, None], theta, slip, cfg.wheel,
                                              cfg.soil, cfg.contact)   # (NZG, NSEG, c_max)
            # k'g sigma_p_bar = k'g Q_c / c, stored per c
            q = d.kg_prime * np.cumsum(sp, axis=-1) / (1.0 + m)
            self.q_sums = np.moveaxis(q, -1, 0)                       # (c_max, NZG, NSEG)
            self.arrays["q_flat"] = self.q_sums.ravel()
            self.amp_max += d.kg_prime * float(np.max(sp))
        self.clip = bool(cfg.dynamic.clip_negative_stress)
        self.clip_u_max = 0.0
        if self.clip:
            self._build_clip(max(clip_u_max, 1.25 * self.amp_max, 1.0))

    def lookup(self, z, wheel_angle_rad):
        """Vectorised table look-up: (index, fraction, amplitude A [Pa]) at sinkages z.

        The same interpolation as the testbed's integration loop, for its outputs.
        """
        z = np.asarray(z, float)
        x = z / self.dz
        i = np.clip(x.astype(np.int64), 0, self.nz - 2)
        fr = x - i

        def lerp(name):
            arr = self.arrays[name]
            return arr[i] + fr * (arr[i + 1] - arr[i])

        amp = lerp("a_gamma")
        if self.grouser:
            period = self.psi_period
            tfz = lerp("theta_f")
            span = lerp("span")
            dd = np.mod(np.mod(wheel_angle_rad, period) + tfz, period)
            inside = span >= dd
            c = np.clip(np.floor((span - dd) / period).astype(np.int64) + 1, 1, self.c_max)
            y = dd / self.dd
            js = np.minimum(y.astype(np.int64), self.NSEG - 2)
            fs = y - js
            xg = tfz / self.dtg
            ig = np.clip(xg.astype(np.int64), 0, self.NZG - 2)
            frg = xg - ig
            q = self.q_sums
            lo = q[c - 1, ig, js] + fs * (q[c - 1, ig, js + 1] - q[c - 1, ig, js])
            hi = q[c - 1, ig + 1, js] + fs * (q[c - 1, ig + 1, js + 1] - q[c - 1, ig + 1, js])
            amp = amp + np.where(inside, lo * (1 - frg) + hi * frg, 0.0)
        return i, fr, amp

    def _build_clip(self, u_max: float) -> None:
        cfg = self.cfg
        self.clip_u_max = u_max
        self.dzc = self.z_top / (self.NZC - 1)
        self.du = u_max / (self.NU - 1)
        zc = np.linspace(0.0, self.z_top, self.NZC)
        zc[0] = 1e-12
        u = -np.linspace(0.0, u_max, self.NU)
        zz, uu = (a.ravel() for a in np.meshgrid(zc, u, indexing="ij"))
        lin = model.force_parts(zz, self.slip, cfg.wheel, cfg.soil, cfg.contact).with_pressure(uu)
        clipped = model.wheel_forces(zz, self.slip, cfg.wheel, cfg.soil, cfg.contact, uu,
                                     clip_negative_stress=True)
        corr = [np.asarray(c) - np.asarray(l) for c, l in zip(clipped, lin)]  # (Fz, DP, T)
        self.clip_corr = [c.reshape(self.NZC, self.NU) for c in corr]
        self.arrays["clip_cz"] = np.ascontiguousarray(corr[0])
        self._lists.pop("clip_cz", None)

    def with_clip(self, u_max: float) -> "_Tables":
        """A copy whose clipping table covers u_max (the tables are shared read-only)."""
        def make():
            new = copy.copy(self)
            new.arrays = dict(self.arrays)
            new._lists = dict(self._lists)
            new._build_clip(u_max)
            return new
        out = _memo((self.key, "clip", u_max), make)
        out.key = (self.key, "clip", u_max)
        return out

    def as_list(self, name: str) -> list:
        """A table as a Python list (the scalar Python loop indexes lists fastest), built
        once on first use."""
        if name not in self._lists:
            self._lists[name] = self.arrays[name].tolist()
        return self._lists[name]

    def clip_correction(self, z, u):
        """C(z, u) for (Fz, DP, T), vectorised; zero for u >= 0 (bilinear on the grid)."""
        z = np.asarray(z, float)
        u = np.asarray(u, float)
        x = z / self.dzc
        i = np.clip(x.astype(int), 0, self.NZC - 2)
        fx = x - i
        y = np.minimum(np.maximum(-u, 0.0) / self.du, self.NU - 1 - 1e-9)
        j = y.astype(int)
        fy = y - j
        out = []
        for c in self.clip_corr:
            a = c[i, j] + fy * (c[i, j + 1] - c[i, j])
            b = c[i + 1, j] + fy * (c[i + 1, j + 1] - c[i + 1, j])
            out.append(a + fx * (b - a))
        return out


def _tables(cfg: TestbedConfig, slip: float, z_top: float, nz: int = 4001,
            clip_u_max: float = 0.0) -> _Tables:
    """The force tables for an operating point, built once per process (_memo)."""
    key = (_physics_key(cfg), float(slip), float(z_top), int(nz), float(clip_u_max))
    tb = _memo(key, lambda: _Tables(cfg, slip, z_top, nz, clip_u_max))
    tb.key = key
    return tb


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
        self.substeps = max(1, math.ceil(self.dt / MAX_STEP_S - 1e-9))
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
        if isinstance(seed, (int, np.integer)) and seed < 0:
            raise SimulationError(f"the noise seed must be a non-negative integer (got {seed})")
        self.rng = np.random.default_rng(seed)
        self._sensor_state = None
        self._build_tables()

    # -- operating point -------------------------------------------------------------------
    def _build_tables(self) -> None:
        z_eq = static_sinkage(self.cfg, self.slip, self.load)
        zgeo = 0.999 * self.cfg.wheel.radius_m / max(self.cfg.contact.eta, 1.0)
        # The tables span [0, z_top] with z_top a band above the larger of the static
        # sinkage and the present one; a state that leaves it re-tabulates over twice the
        # range (_retry_wider), so the band only sets the cost, never the result.
        z_top = min(zgeo, max(Z_BAND * z_eq, Z_BAND * self.z, 0.004))
        self.z_eq = z_eq
        self.tables = _tables(self.cfg, self.slip, z_top, clip_u_max=self._clip_u_max())

    def _clip_u_max(self) -> float:
        old = getattr(self, "tables", None)
        return old.clip_u_max if old is not None else 0.0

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
        m = self.substeps                # RK4 steps per sample (1 at rates >= 500 Hz)
        hs = dt / m                      # RK4 step
        # time-only quantities, at whole and half RK4 steps; samples every 2 m entries
        k = np.arange(2 * n * m + 1) * 0.5
        t_half = self.n * dt + k * hs
        x_half = self.terrain_x + self.carriage_speed * hs * k
        ang_half = self.wheel_angle + ww * hs * k
        if grouser:
            arg = ng * ang_half + phi0
        else:
            arg = self.phase_time + omega * hs * k + phi0
        sin_arr = np.sin(arg)
        smp = slice(0, 2 * n * m, 2 * m)
        scale = np.ones_like(k); extra = np.zeros_like(k); zoff = np.zeros_like(k)
        fric = []
        fric_effects = []
        for e in self.effects:
            scale = scale * e.stress_scale(t_half, x_half, ang_half)
            extra = extra + e.extra_pressure_Pa(t_half, x_half, ang_half)
            zoff = zoff + e.sinkage_offset_m(t_half, x_half, ang_half)
            if getattr(e, "guide_friction", None) is not None:
                fric.append(e.guide_friction)
                fric_effects.append(e)
        has_fx = bool(self.effects)
        laws = self._kernel_friction(fric_effects)
        if tb.clip:
            # the clipping table must cover the largest negative pressure of this block
            need = (tb.amp_max + float(np.max(np.abs(extra)))) / max(float(np.min(scale)), 1e-6)
            if need > tb.clip_u_max:
                self.tables = tb = tb.with_clip(1.25 * need)
        use_g = tb.grouser
        psi_arr = np.mod(ang_half, tb.psi_period) if use_g else None
        out_z = np.empty(n)
        if laws is not False:
            # the compiled loop (terra_ros.core.testbed_kernel): the same operations in the
            # same order as the reference loop below, bit-identical results
            z, v, status, z_bad = testbed_kernel.run_block(
                self.z, self.v, n, m, hs, W, C, 1.0 / M, sin_arg=sin_arr, scale=scale,
                extra=extra, zoff=zoff, laws=laws, has_fx=has_fx, tables=tb, psi=psi_arr,
                out_z=out_z)
            if status == testbed_kernel.OUT_OF_TABLE:
                return self._retry_wider(n, z_bad)
            if status == testbed_kernel.DIVERGED:
                raise SimulationError("simulation diverged (sinkage is NaN)")
        else:
            z, v = self._integrate_reference(n, m, hs, W, C, M, sin_arr, scale, extra, zoff,
                                             fric, has_fx, psi_arr, out_z)
            if z is None:
                return self._retry_wider(n, v)
        return self._finish_block(n, out_z, z, v, W, omega, arg, smp, ang_half, scale, extra,
                                  zoff, has_fx)

    def _kernel_friction(self, fric_effects):
        """Friction rows for the compiled loop, None without friction; False: Python loop."""
        if not testbed_kernel.use_compiled():
            return False
        if not fric_effects:
            return None
        key = tuple(id(e) for e in fric_effects)
        cached = getattr(self, "_laws_cache", None)
        if cached is None or cached[0] != key:
            laws = testbed_kernel.friction_table(fric_effects)
            self._laws_cache = cached = (key, False if laws is None else laws)
        return cached[1]

    def _integrate_reference(self, n, m, hs, W, C, M, sin_arr, scale, extra, zoff, fric,
                             has_fx, psi_arr, out_z):
        """The reference RK4 loop in Python; (z, v) after the block, or (None, z_bad) when
        the state left the force tables."""
        tb = self.tables
        sin_arg = sin_arr.tolist()
        scale_l, extra_l, zoff_l = scale.tolist(), extra.tolist(), zoff.tolist()
        if len(fric) > 1:          # several guide-friction laws act together
            def fric_fn(v_, f_, _laws=tuple(fric)):
                return sum(law(v_, f_) for law in _laws)
        else:
            fric_fn = fric[0] if fric else None
        clip = tb.clip
        if clip:
            cz_flat, nu, inv_dzc, inv_du = tb.as_list("clip_cz"), tb.NU, 1.0 / tb.dzc, 1.0 / tb.du
            nu2 = tb.NU - 2
        use_g = tb.grouser
        if use_g:
            period = tb.psi_period
            psi_l = psi_arr.tolist()
            q_flat, nseg, nzg, c_max = tb.as_list("q_flat"), tb.NSEG, tb.NZG, tb.c_max
            nseg1, inv_dd, inv_dtg = tb.NSEG - 1, 1.0 / tb.dd, 1.0 / tb.dtg
            thf, spn = tb.as_list("theta_f"), tb.as_list("span")
        f0z, gz, ag = tb.as_list("f0z"), tb.as_list("gz"), tb.as_list("a_gamma")
        inv_dz = 1.0 / tb.dz
        nz1 = tb.nz - 1
        z, v = self.z, self.v
        inv_m = 1.0 / M

        def accel(zz, vv, h):
            """z'' = (W - Fz - C z') / M with Fz from the tables (inlined for speed)."""
            ze = zz + zoff_l[h] if has_fx else zz
            x = ze * inv_dz
            i = int(x)
            if i < 0 or i >= nz1:
                raise _OutOfTable(ze)
            fr = x - i
            a = ag[i] + fr * (ag[i + 1] - ag[i])
            if use_g:
                # grousers in contact: count c from the actual z, partial sum Q_c (see _Tables)
                tfz = thf[i] + fr * (thf[i + 1] - thf[i])
                span = spn[i] + fr * (spn[i + 1] - spn[i])
                dd = (psi_l[h] + tfz) % period
                if span >= dd:
                    c = int((span - dd) / period) + 1
                    if c > c_max:
                        c = c_max
                    y = dd * inv_dd
                    js = int(y)
                    if js >= nseg1:
                        js = nseg1 - 1
                    fs = y - js
                    xg = tfz * inv_dtg
                    ig = int(xg)
                    if ig > nzg - 2:
                        ig = nzg - 2
                    frg = xg - ig
                    base = ((c - 1) * nzg + ig) * nseg + js
                    a00 = q_flat[base]; a01 = q_flat[base + 1]
                    a10 = q_flat[base + nseg]; a11 = q_flat[base + nseg + 1]
                    a += (a00 + fs * (a01 - a00)) * (1 - frg) + (a10 + fs * (a11 - a10)) * frg
            dp = a * sin_arg[h]
            if has_fx:
                sc = scale_l[h]
                dp += extra_l[h]
                fz = sc * (f0z[i] + fr * (f0z[i + 1] - f0z[i])) + dp * (gz[i] + fr * (gz[i + 1] - gz[i]))
                if clip and dp < 0:
                    fz += sc * clip_fz(ze, dp / sc)
                f = W - fz - C * vv
                if fric_fn is not None:
                    f -= fric_fn(vv, f)
                return f * inv_m
            fz = f0z[i] + fr * (f0z[i + 1] - f0z[i]) + dp * (gz[i] + fr * (gz[i + 1] - gz[i]))
            if clip and dp < 0:
                fz += clip_fz(zz, dp)
            return (W - fz - C * vv) * inv_m

        def clip_fz(zz, u):
            # C(z, u) for the vertical force, u < 0 (bilinear on the clipping grid)
            x = zz * inv_dzc
            ic = int(x)
            fc = x - ic
            y = -u * inv_du
            iu = int(y)
            if iu > nu2:
                iu = nu2
            fu = y - iu
            b = ic * nu + iu
            c00 = cz_flat[b]; c01 = cz_flat[b + 1]; c10 = cz_flat[b + nu]; c11 = cz_flat[b + nu + 1]
            return (c00 + fu * (c01 - c00)) * (1 - fc) + (c10 + fu * (c11 - c10)) * fc

        hdt = 0.5 * hs
        sixth = hs / 6.0
        try:
            for s in range(n):
                out_z[s] = z
                for h in range(2 * m * s, 2 * m * (s + 1), 2):
                    # classical RK4 on (z, v)
                    k1v = accel(z, v, h)
                    k2z = v + hdt * k1v
                    k2v = accel(z + hdt * v, k2z, h + 1)
                    k3z = v + hdt * k2v
                    k3v = accel(z + hdt * k2z, k3z, h + 1)
                    k4z = v + hs * k3v
                    k4v = accel(z + hs * k3z, k4z, h + 2)
                    z += sixth * (v + 2 * k2z + 2 * k3z + k4z)
                    v += sixth * (k1v + 2 * k2v + 2 * k3v + k4v)
                if not (z == z):  # NaN guard
                    raise SimulationError("simulation diverged (sinkage is NaN)")
        except _OutOfTable as exc:
            return None, exc.z
        return z, v

    def _finish_block(self, n, out_z, z, v, W, omega, arg, smp, ang_half, scale, extra, zoff,
                      has_fx) -> SampleBlock:
        """Outputs at the sample states and the clock advanced past the block."""
        cfg, tb, dt = self.cfg, self.tables, self.dt
        ww = cfg.run.wheel_speed_rad_s
        clip = tb.clip
        # outputs from the tables at the sample states (vectorised, same interpolation)
        ze = out_z + zoff[smp] if has_fx else out_z
        idx, fr, out_amp = tb.lookup(ze, ang_half[smp])

        def lerp(name):
            arr = tb.arrays[name]
            return arr[idx] + fr * (arr[idx + 1] - arr[idx])
        dp = out_amp * np.sin(arg[smp]) + extra[smp]
        sc = scale[smp]
        fz = sc * lerp("f0z") + dp * lerp("gz")
        fx = sc * lerp("f0x") + dp * lerp("gx")
        tq = sc * lerp("t0") + dp * lerp("gt")
        if clip:
            neg = dp < 0
            if np.any(neg):
                cz, cx, ct = tb.clip_correction(ze[neg], dp[neg] / sc[neg])
                fz[neg] += sc[neg] * cz
                fx[neg] += sc[neg] * cx
                tq[neg] += sc[neg] * ct
        t = (self.n + np.arange(n)) * dt
        angle = self.wheel_angle + ww * dt * np.arange(n)
        block = SampleBlock(
            t_s=t, sinkage_m=out_z, drawbar_pull_N=fx, normal_force_N=fz, torque_Nm=tq,
            wheel_angle_rad=angle, wheel_speed_rad_s=np.full(n, ww),
            carriage_speed_m_s=np.full(n, self.carriage_speed),
            amplitude_Pa=out_amp, omega_rad_s=np.full(n, omega),
            phase_arg_rad=np.asarray(arg[smp]), slip=np.full(n, self.slip),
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
        old = self.tables
        self.tables = _tables(self.cfg, self.slip, min(zgeo, 2 * old.z_top),
                              nz=min(2 * old.nz - 1, 16001), clip_u_max=old.clip_u_max)
        return self.advance(n)

    # -- sensor model (noise + Eq. 2.4 Butterworth) -------------------------------------------
    def _apply_sensor(self, block: SampleBlock) -> SampleBlock:
        sn = self.cfg.sensor
        noise = {"sinkage_m": sn.sinkage_noise_m, "drawbar_pull_N": sn.drawbar_pull_noise_N,
                 "normal_force_N": sn.normal_force_noise_N, "torque_Nm": sn.torque_noise_Nm}
        if self._sensor_state is None:
            from scipy import signal
            b, a = butterworth(self.cfg)
            zi0 = signal.lfilter_zi(b, a)
            self._sensor_state = {"b": b, "a": a,
                                  "zi": {ch: zi0 * getattr(block, ch)[0] for ch in CHANNELS}}
        from scipy import signal
        st = self._sensor_state
        out = {}
        # one row of draws per sample: the noise does not depend on how the run is blocked
        draws = self.rng.standard_normal((len(block), len(CHANNELS)))
        for col, ch in enumerate(CHANNELS):
            x = getattr(block, ch) + noise[ch] * draws[:, col]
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
    from scipy import signal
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
