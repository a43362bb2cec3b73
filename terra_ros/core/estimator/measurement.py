"""The wheel-soil measurement model of the estimator: named state blocks, a typed
measurement, h(x) over all sigma points at once.

The forces come from :func:`terra_ros.core.model.contact_force_integrals`, the same kernel
as :func:`terra_ros.core.model.force_parts` (Eqs. 4.9-4.11 with the Wong-Reece stress of
Eq. 4.2, ERRATA 2, and the Janosi-Hanamoto shear of Eqs. 3.18/3.19): one copy of the physics.
With the dynamic term (Eq. 4.17) split as in ``force_parts``::

    F(z) = F0(z; k'phi, phi, K, eta) + dp(t) * G(z; k'phi, phi, K, eta),    dp = A sin(theta)

State blocks (:class:`StateLayout`)::

    soil     [ln k'phi, phi [deg], ln K]
    ripple   [p1, p2, k]        (p1, p2) = A (sin theta, cos theta), turning by k * ds
    offsets  [b_DP, b_Fz, b_T]  slowly varying model-error offsets (optional)
    eta      [eta]              rear ratio of Eq. 3.15 (CONTRACT: the consumer's choice)
    sinkage  [ln z]             only when the source does not measure sinkage, or
             [z0 [m]]           with the rig's vertical dynamics: z = z0 + zeta(t), zeta
                                driven by the measured Fz (:class:`RigSinkage`), z0 the
                                offset the integration cannot know (a slow random walk)

``s`` is the coordinate the ripple is tied to: the terrain distance X (smooth wheel, k in
rad/m, ERRATA 4) or the wheel angle (grousers, k ripples per revolution, Eq. 5.2/ERRATA 1).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy import signal

from .. import model
from ..config import TestbedConfig
from ..samples import FORCE_CHANNELS
from .innovations import roughness_noise

#: units of the published estimates (every value has a 1-sigma std in the same unit)
ESTIMATE_UNITS = {
    "kphi_prime": "1",
    "phi_deg": "deg",
    "K_m": "m",
    "amplitude_Pa": "Pa",
    "omega_rad_s": "rad/s",
    "phase_rad": "rad",
    "wavenumber": "rad/m (smooth) or 1/rev (grousers)",
    "slip": "1",
    "eta": "1",
    "sinkage_m": "m",
}
ESTIMATE_NAMES = tuple(ESTIMATE_UNITS)

# fixed indices of the soil and ripple blocks
I_KPHI, I_PHI, I_K, I_P1, I_P2, I_WN = range(6)
DIM_BASE = 6
ETA_RANGE = (0.3, 1.6)


class StateLayout:
    """Which state blocks the filter carries, and where each named state sits."""

    def __init__(self, offsets: bool, eta: bool, sinkage: bool, rig_driven: bool = False):
        blocks = [("soil", ("ln_kphi", "phi_deg", "ln_K")), ("ripple", ("p1", "p2", "wavenumber"))]
        if offsets:
            blocks.append(("offsets", ("b_drawbar_pull_N", "b_normal_force_N", "b_torque_Nm")))
        if eta:
            blocks.append(("eta", ("eta",)))
        if sinkage:
            blocks.append(("sinkage", ("sinkage_offset_m",) if rig_driven else ("ln_sinkage",)))
        self.blocks: dict[str, slice] = {}
        self.index: dict[str, int] = {}
        i = 0
        for name, states in blocks:
            self.blocks[name] = slice(i, i + len(states))
            for s in states:
                self.index[s] = i
                i += 1
        self.dim = i
        self.offsets = self.blocks.get("offsets")
        self.i_eta = self.index.get("eta")
        self.z_linear = sinkage and rig_driven
        self.i_z = self.index.get("sinkage_offset_m" if self.z_linear else "ln_sinkage")

    def has(self, block: str) -> bool:
        return block in self.blocks


@dataclass
class Measurement:
    """One filter update's data: block means of the channels present, with their noise.

    ``channels`` names the force channels present (a subset of ``FORCE_CHANNELS``, in that
    order), ``values``/``noise_std`` the matching block means and 1-sigma noise; ``z`` is
    the measured sinkage (NaN when not measured: then it is a state); ``rate`` = ds/dt.
    ``source`` says where the data came from (``bag``, ``arrays``, ``node``...).
    """

    t_s: float
    channels: tuple[str, ...]
    values: np.ndarray
    noise_std: np.ndarray
    z: float
    slip: float
    raw_slip: float
    s: float
    rate: float
    angle: float
    wheel_speed: float
    source: str = "samples"
    z_rig: float = 0.0

    # ``z_rig``: sinkage not measured -- the block mean of the deviation the rig's vertical
    # dynamics gives from the measured normal force (:class:`RigSinkage`); h(x) adds it to
    # the sinkage state.  0 when sinkage is measured.

    @property
    def rows(self) -> list[int]:
        return [FORCE_CHANNELS.index(c) for c in self.channels]


class Processing:
    """Complex frequency response of the data processing: Butterworth (if declared) x boxcar."""

    def __init__(self, cfg: TestbedConfig, block_n: int):
        self.fs = cfg.run.sample_rate_Hz
        self.block_n = block_n
        sn = cfg.sensor
        self.filtered = bool(sn.enabled and sn.filter_enabled)
        if self.filtered:
            b, a = signal.butter(sn.filter_order, sn.filter_cutoff_Hz / (self.fs / 2))
            self.b = np.asarray(b)[::-1].copy()   # for Horner in z^-1 (highest power first)
            self.a = np.asarray(a)[::-1].copy()
            self.b_df = [float(v) for v in b]     # direct-form coefficients (a[0] == 1)
            self.a_df = [float(v) for v in a]
            self.zi_unit = [float(v) for v in signal.lfilter_zi(b, a)]
            self._ba = np.stack([self.b, self.a], axis=1)     # (order + 1, 2): num, den

    def response(self, omega):
        """H(omega) of filter then block mean (mean stamped at the block centre)."""
        x = np.asarray(omega, float) / self.fs        # rad per sample
        box = self._box(x)
        if box is None:
            return self._response_guarded(x)
        if not self.filtered:
            return np.broadcast_to(box, x.shape).astype(complex)
        num, den = self._filter_terms(x)
        return box * num / den

    def ripple(self, omega, p1, p2):
        """Im(H(omega) (p2 + i p1)): the ripple A sin(theta) with (p1, p2) = A (sin theta,
        cos theta) after the processing, for a 1-D ``omega``: the numbers of
        ``(self.response(omega) * (p2 + 1j * p1)).imag``; without a declared filter the
        imaginary part of the real boxcar gain times p2 + i p1, taken as H p1."""
        x = omega / self.fs
        box = self._box(x)
        if box is None:
            return (self._response_guarded(x) * (p2 + 1j * p1)).imag
        if not self.filtered:
            return box * p1
        num, den = self._filter_terms(x)
        return (box * num / den * (p2 + 1j * p1)).imag

    # h(x) evaluates these once per filter update on 2n + 1 values (or 2n + 1 x harmonics):
    # written for few NumPy calls (the cost of such small arrays is the calls), with the
    # numbers of the plain form: sin(n x / 2) / (n sin(x / 2)) with its zero guard, and
    # Horner's scheme for num(z^-1) / den(z^-1) from 0
    def _box(self, x):
        """The boxcar's gain, or None when a value needs the zero guard (then
        :meth:`_response_guarded`)."""
        n = self.block_n
        if n <= 1:
            return 1.0
        sx = np.sin(0.5 * x)
        if sx.size and np.abs(sx).min() < 1e-12:
            return None
        return np.sin(0.5 * n * x) / (n * sx)

    def _filter_terms(self, x):
        """(num(z^-1), den(z^-1)) of the declared Butterworth at z^-1 = e^(-i x): Horner's
        first step (0 z^-1 + b_0 = b_0) skipped, numerator and denominator as two rows."""
        zinv = np.exp(-1j * x)
        ba = self._ba.reshape(self._ba.shape[:2] + (1,) * zinv.ndim)
        nd = ba[0] * zinv + ba[1]
        for c in ba[2:]:
            nd = nd * zinv + c
        return nd[0], nd[1]

    def _response_guarded(self, x):
        """:meth:`response` the plain way (any value near a zero of sin(x / 2))."""
        n = self.block_n
        sx = np.sin(0.5 * x)
        small = np.abs(sx) < 1e-12
        box = np.where(small, 1.0, np.sin(0.5 * n * x) / (n * np.where(small, 1.0, sx)))
        if not self.filtered:
            return box.astype(complex)
        zinv = np.exp(-1j * x)
        num = np.zeros_like(zinv)
        den = np.zeros_like(zinv)
        for bk, ak in zip(self.b, self.a):
            num = num * zinv + bk
            den = den * zinv + ak
        return box * num / den


def _clip(a, lo: float, hi: float):
    """``np.clip(a, lo, hi)`` for finite bounds: the same values (max, then min) without
    np.clip's Python-level wrapper."""
    return np.minimum(np.maximum(a, lo), hi)


class RigSinkage:
    """The sinkage's fast part from the rig's vertical dynamics and the measured normal force.

    The counterbalanced rig (Appendix A, Fig. 3.6; CONTRACT ``rig``: normal_load_N,
    moving_mass_kg, damping_Ns_per_m) moves the wheel vertically by ``M z'' = W - Fz - C z'``
    (the testbed model, :mod:`terra_ros.core.testbed`), so the measured ``Fz`` drives the
    sinkage: ``v`` is integrated exactly over each sample period (zero-order hold on
    ``W - Fz``), ``zeta`` = integral of ``v`` (``leak_s`` > 0: leaky with that time constant,
    which bounds a drift from a declared load off the mean force but also forgets the
    settling; 0: none).  The integration constant is the state z0.  ``step`` (one sample) and ``run`` (an
    array, :func:`scipy.signal.lfilter` with the same state) give the same numbers.
    """

    def __init__(self, cfg: TestbedConfig, leak_s: float):
        g = cfg.rig
        dt = 1.0 / cfg.run.sample_rate_Hz
        M, C = g.moving_mass_kg, g.damping_Ns_per_m
        self.W = g.normal_load_N
        if C > 0:
            self.a_v = math.exp(-C * dt / M)
            self.b_v = (1.0 - self.a_v) / C
        else:
            self.a_v, self.b_v = 1.0, dt / M
        self.a_z = math.exp(-dt / leak_s) if leak_s > 0 else 1.0
        self.dt = dt
        self.reset()

    #: raw Fz samples kept from the start for :meth:`roughness`
    ROUGH_SAMPLES = 40

    def reset(self) -> None:
        self.v = 0.0
        self.zeta = 0.0
        self._first: list[float] = []

    def roughness(self) -> float | None:
        """RMS second difference / sqrt(6) of the first raw Fz samples [N]: the white sensor
        noise per sample when nothing low-passed Fz (the signal itself -- the settling, a
        ripple of a few Hz -- adds ~1e-3 N at the sample rate), a thousandth of it after a
        5 Hz low-pass: the data's bandwidth read from the data.  None before 3 samples."""
        if len(self._first) < 3:
            return None
        return roughness_noise(self._first)

    def step(self, fz: float, periods: int = 1) -> float:
        """One sample (``periods`` > 1: samples lost since the last one, Fz held)."""
        if len(self._first) < self.ROUGH_SAMPLES:
            self._first.append(float(fz))
        u = self.W - fz
        for _ in range(periods):
            self.v = self.a_v * self.v + self.b_v * u
            self.zeta = self.a_z * self.zeta + self.dt * self.v
        return self.zeta

    def run(self, fz, periods=None) -> np.ndarray:
        """Samples ``fz`` in order; ``periods[k]`` sample periods before sample k (lost
        samples, as in :meth:`step`); None or all 1: one lfilter pass."""
        if periods is not None and np.any(periods != 1):
            return np.array([self.step(float(f), int(k)) for f, k in zip(fz, periods)])
        u = self.W - np.asarray(fz, float)
        if len(self._first) < self.ROUGH_SAMPLES:
            self._first.extend(float(f) for f in fz[:self.ROUGH_SAMPLES - len(self._first)])
        v, zv = signal.lfilter([self.b_v], [1.0, -self.a_v], u, zi=[self.a_v * self.v])
        zeta, zz = signal.lfilter([self.dt], [1.0, -self.a_z], v, zi=[self.a_z * self.zeta])
        if len(u):
            self.v, self.zeta = float(v[-1]), float(zeta[-1])
        return zeta


def soil_forces(z, slip, cfg: TestbedConfig, kphi, tanphi, K, eta, n_nodes: int):
    """(F0x, F0z, T0, Gx, Gz, GT) for arrays of (z, k'phi, tan phi, K, eta), one row each.

    The soil-to-force map of :func:`model.force_parts` through the same kernel, with the
    document's n, gamma, c, k'c and the peak-angle law b0 + b1 i (Eq. 3.16)."""
    soil, w, c = cfg.soil, cfg.wheel, cfg.contact
    keq = soil.c_Pa * soil.kc_prime + soil.gamma_N_per_m3 * w.width_m * np.asarray(kphi, float)
    out = model.contact_force_integrals(np.asarray(z, float), slip, w, soil.n, keq, soil.c_Pa,
                                        np.asarray(tanphi, float), np.asarray(K, float),
                                        np.asarray(eta, float), c.b0, c.b1, n_nodes)
    _, _, _, _, f0z, f0x, t0, gz, gx, gt = out
    return f0x, f0z, t0, gx, gz, gt


class MeasurementModel:
    """h(x) for all sigma points at once, and the ripple's process model."""

    def __init__(self, cfg: TestbedConfig, params, layout: StateLayout, processing: Processing,
                 shape: bool = True, gains_at_mean: bool | None = None):
        self.cfg = cfg
        self.params = params
        self.layout = layout
        self.proc = processing
        self.grouser = cfg.wheel.has_grousers
        self.model_shape = shape           # False: a(angle) = 1 (shape not declared)
        self.shape = (np.array([0.0]), np.array([1.0 + 0j]))
        self._zmax = 0.999 * cfg.wheel.radius_m
        # the ripple's gains G at the state mean (the soil from the mean forces only), or
        # per sigma point (the ripple's split across the channels informs z, eta, phi, K)
        self.gains_at_mean = params.ripple_gains_at_mean if gains_at_mean is None else gains_at_mean
        self._rows_of: dict[tuple, list[int]] = {}

    # -- state -> physical quantities ---------------------------------------------------
    def eta_of(self, sig):
        i = self.layout.i_eta
        if i is None:
            return np.full(len(sig), self.cfg.contact.eta)
        return _clip(sig[:, i], *ETA_RANGE)

    def sinkage_of(self, sig, m: Measurement):
        """z per sigma point: measured, exp(ln z), or the rig-driven z0 + zeta."""
        i = self.layout.i_z
        if i is None:
            return np.full(len(sig), m.z)
        if self.layout.z_linear:
            return _clip(sig[:, i] + m.z_rig, 1e-5, self._zmax)
        return np.exp(_clip(sig[:, i], math.log(1e-5), math.log(self._zmax)))

    # -- process model ---------------------------------------------------------------------
    @staticmethod
    def fx(sig, ds=0.0):
        """The ripple pair turns by k ds; every other state is a random walk (Q)."""
        out = sig.copy()
        d = sig[:, I_WN] * ds
        c, s = np.cos(d), np.sin(d)
        p1, p2 = sig[:, I_P1], sig[:, I_P2]
        out[:, I_P1] = p1 * c + p2 * s
        out[:, I_P2] = p2 * c - p1 * s
        return out

    # -- measurement model -------------------------------------------------------------------
    def hx(self, sig, m: Measurement, all_channels: bool = False):
        """Predicted block means of the channels present in ``m`` (rows: sigma points).

        Called once per filter update on all sigma points: written for few NumPy calls (the
        cost of the small arrays here is the calls); the arithmetic is that of the
        straightforward form (``column_stack`` of the three channels, offsets added, rows
        taken), value for value."""
        kphi = np.exp(sig[:, I_KPHI])
        tanphi = np.tan(np.radians(_clip(sig[:, I_PHI], 1.0, 60.0)))
        K = np.exp(_clip(sig[:, I_K], -12.0, 2.0))
        eta = self.eta_of(sig)
        # eta z inside the wheel; a measured sinkage is one number for every sigma point
        z = m.z if self.layout.i_z is None else self.sinkage_of(sig, m)
        z = np.minimum(z, self._zmax / np.maximum(eta, 1.0))
        f0x, f0z, t0, gx, gz, gt = soil_forces(z, m.slip, self.cfg, kphi, tanphi, K, eta,
                                               self.params.quadrature_nodes)
        if self.gains_at_mean:
            # the ripple's gains G at the state mean (row 0 = filterpy's mean sigma point):
            # the oscillation informs A, omega and Phi, the soil comes from the mean forces
            gx, gz, gt = gx[0], gz[0], gt[0]
        mm, alpha = self.shape
        if len(mm) == 1:
            dpf = self.proc.ripple(sig[:, I_WN] * m.rate, sig[:, I_P1], sig[:, I_P2])
        else:
            # dp = A a(angle) sin(theta), a = sum_m alpha_m e^{i m n_g angle}: each term at
            # its own frequency (m n_g + k) omega_w through the processing response
            c = sig[:, I_P2] + 1j * sig[:, I_P1]           # A e^{i theta}
            ng = self.cfg.wheel.grouser_count
            H = self.proc.response((mm[None, :] * ng + sig[:, I_WN][:, None]) * m.rate)
            rot = alpha * np.exp(1j * mm * ng * m.angle)
            dpf = (c * (H @ rot)).imag
        forces = (f0x + dpf * gx, f0z + dpf * gz, t0 + dpf * gt)
        rows = range(3) if all_channels else self._rows(m.channels)
        # the memory order of column_stack(...)[:, rows] (Fortran) and of column_stack (C):
        # the matrix products on it then sum in the same order
        out = np.empty((len(sig), len(rows)), order="C" if all_channels else "F")
        off = self.layout.offsets
        for j, r in enumerate(rows):
            out[:, j] = forces[r] if off is None else forces[r] + sig[:, off.start + r]
        return out

    def _rows(self, channels) -> list[int]:
        """Measurement.rows, kept per channel tuple."""
        rows = self._rows_of.get(channels)
        if rows is None:
            rows = self._rows_of[channels] = [FORCE_CHANNELS.index(c) for c in channels]
        return rows

    def update_shape(self, z: float | None, slip: float, soil=None, eta: float | None = None) -> None:
        """Fourier coefficients of the grouser amplitude's modulation a(angle) = A(angle)/A.

        The declared grouser model (Eqs. 5.3-5.8) makes A depend on the wheel angle (the
        passive stress of the grousers in contact, period 2 pi / n_g); its normalised
        shape at the current sinkage, slip and soil estimate is built into h(x), so the
        filter's A is the mean amplitude.  Smooth wheel (or k'g = 0): a = 1.
        """
        cfg = self.cfg
        d = cfg.dynamic
        self.shape = (np.array([0.0]), np.array([1.0 + 0j]))
        if not (self.grouser and self.model_shape and d.kg_prime > 0
                and self.params.grouser_shape_harmonics > 0):
            return
        from ..testbed import static_sinkage
        use = cfg if soil is None else replace(cfg, soil=soil)
        if eta is not None:
            use = replace(use, contact=replace(use.contact, eta=float(eta)))
        use = replace(use, dynamic=replace(d, enabled=True))
        try:
            zz = static_sinkage(use, slip=slip) if z is None else z
            ng = cfg.wheel.grouser_count
            npts = 128
            ang = np.arange(npts) * (2 * np.pi / ng) / npts
            a = np.asarray(model.dynamic_amplitude(zz, ang, use, slip), float)
        except Exception:
            return
        if not (np.all(np.isfinite(a)) and a.mean() > 0):
            return
        a = a / a.mean()
        M = self.params.grouser_shape_harmonics
        mh = np.arange(-M, M + 1, dtype=float)
        alpha = np.array([np.mean(a * np.exp(-1j * k * ng * ang)) for k in mh])
        self.shape = (mh, alpha)
