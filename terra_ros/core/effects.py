"""Physics the declared model lacks, injected into the virtual testbed.

An effect is any object with these methods (vectorised over time arrays; all optional
through :class:`Effect`'s neutral defaults):

* ``stress_scale(t_s, x_m, wheel_angle_rad)`` -> factor on the static soil stress
  (density variation, a change of soil: sigma0 scales with gamma*k'phi when c = 0)
* ``extra_pressure_Pa(t_s, x_m, wheel_angle_rad)`` -> uniform pressure added like A sin()
* ``sinkage_offset_m(t_s, x_m, wheel_angle_rad)`` -> added to z where the soil forces are
  evaluated (runout/eccentricity: +e sin(angle); progressive excavation: -rate*t)
* ``guide_friction`` -> None, or a scalar function f(v_m_s, net_force_N) -> friction force
  [N] opposing the rig's vertical motion (stiction/Coulomb friction in the guide).

``x_m`` is the distance travelled over the terrain, for terrain-fixed effects.
The testbed's measured normal force stays the soil force Fz; guide friction acts on the rig.

The concrete classes below are the catalogue of candidate effects used by
:mod:`terra_ros.core.analysis` (to explain residuals) and by ``scripts/make_effect_bags.py``
(to make bags that hold effects their ``/testbed/config`` does not declare).  Each has a
``kind`` (periodic, trend, friction, stochastic, step), a few ``parameters()`` and, where it
is periodic, ``frequency_rad_s``.
"""
from __future__ import annotations

import math

import numpy as np

KINDS = ("periodic", "trend", "friction", "stochastic", "step")


class Effect:
    name = "effect"
    kind = "effect"
    guide_friction = None

    def stress_scale(self, t_s, x_m, wheel_angle_rad):
        return np.ones_like(np.asarray(t_s, float))

    def extra_pressure_Pa(self, t_s, x_m, wheel_angle_rad):
        return np.zeros_like(np.asarray(t_s, float))

    def sinkage_offset_m(self, t_s, x_m, wheel_angle_rad):
        return np.zeros_like(np.asarray(t_s, float))

    # -- description -----------------------------------------------------------------------
    frequency_rad_s = None

    def parameters(self) -> dict:
        return {}

    def __repr__(self) -> str:
        p = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v!r}"
                      for k, v in self.parameters().items())
        return f"{type(self).__name__}({p})"


class WheelRunout(Effect):
    """Wheel eccentricity/runout: the rim's distance to the axle varies with the wheel angle.

    The soil sees the rim ``e sin(h*angle + phase)`` deeper than the rig position says, so the
    forces are evaluated at z + e sin(...).  The thesis measured a 42 um offset between the
    axle and the rim centre (Section 2.4, CMM check); ``harmonic`` h = 1 is eccentricity,
    h = 2 ovality.  Periodic at h*omega_w.
    """

    name = "wheel_runout"
    kind = "periodic"

    def __init__(self, offset_m: float = 42e-6, phase_rad: float = 0.0, harmonic: int = 1,
                 wheel_speed_rad_s: float | None = None):
        self.offset_m = float(offset_m)
        self.phase_rad = float(phase_rad)
        self.harmonic = int(harmonic)
        self.frequency_rad_s = (None if wheel_speed_rad_s is None
                                else self.harmonic * float(wheel_speed_rad_s))

    def sinkage_offset_m(self, t_s, x_m, wheel_angle_rad):
        return self.offset_m * np.sin(self.harmonic * np.asarray(wheel_angle_rad, float)
                                      + self.phase_rad)

    def parameters(self):
        return {"offset_m": self.offset_m, "phase_rad": self.phase_rad, "harmonic": self.harmonic}


class PeriodicPressure(Effect):
    """A uniform pressure ``a sin(phase_arg + phase)`` on the contact, like Eq. 4.17's A sin().

    ``clock`` says what the disturbance is locked to:

    * ``time``:    phase_arg = omega t (the thesis' smooth-wheel ripple law, Eq. 4.22)
    * ``angle``:   phase_arg = m * wheel angle (m = n_g: grouser passing, Eq. 5.2/ERRATA 1)
    * ``terrain``: phase_arg = kappa x (ripples at a fixed spacing in the terrain, ERRATA 4)

    With the amplitude fitted this is the thesis' own oscillation term at steady state
    (A = k'a l_c dgamma is constant once the sinkage has settled).
    """

    name = "periodic_pressure"
    kind = "periodic"

    def __init__(self, amplitude_Pa: float, phase_rad: float = 0.0, *, clock: str = "time",
                 omega_rad_s: float | None = None, multiple: float | None = None,
                 wavenumber_rad_per_m: float | None = None, frequency_rad_s: float | None = None,
                 name: str | None = None):
        if clock not in ("time", "angle", "terrain"):
            raise ValueError(f"clock must be time, angle or terrain (got {clock!r})")
        self.amplitude_Pa = float(amplitude_Pa)
        self.phase_rad = float(phase_rad)
        self.clock = clock
        self.omega_rad_s = omega_rad_s
        self.multiple = multiple
        self.wavenumber_rad_per_m = wavenumber_rad_per_m
        if clock == "time" and omega_rad_s is None:
            raise ValueError("clock 'time' needs omega_rad_s")
        if clock == "angle" and multiple is None:
            raise ValueError("clock 'angle' needs multiple")
        if clock == "terrain" and wavenumber_rad_per_m is None:
            raise ValueError("clock 'terrain' needs wavenumber_rad_per_m")
        self.frequency_rad_s = frequency_rad_s if frequency_rad_s is not None else omega_rad_s
        if name:
            self.name = name

    def _arg(self, t_s, x_m, wheel_angle_rad):
        if self.clock == "time":
            return self.omega_rad_s * np.asarray(t_s, float)
        if self.clock == "angle":
            return self.multiple * np.asarray(wheel_angle_rad, float)
        return self.wavenumber_rad_per_m * np.asarray(x_m, float)

    def extra_pressure_Pa(self, t_s, x_m, wheel_angle_rad):
        return self.amplitude_Pa * np.sin(self._arg(t_s, x_m, wheel_angle_rad) + self.phase_rad)

    def parameters(self):
        p = {"amplitude_Pa": self.amplitude_Pa, "phase_rad": self.phase_rad, "clock": self.clock}
        for k in ("omega_rad_s", "multiple", "wavenumber_rad_per_m"):
            if getattr(self, k) is not None:
                p[k] = float(getattr(self, k))
        return p


class ProgressiveSinkage(Effect):
    """Progressive sinkage by excavation at high slip (thesis Section 6.4.1, future work 1).

    The grousers mill soil away below the wheel at ``rate_m_s``: the remaining soil surface
    drops, so the soil forces act as if the wheel were ``rate*(t - onset)`` shallower than the
    rig position and the rig keeps sinking ("a steady state of increasing sinkage", Sec. 2.4).
    """

    name = "progressive_sinkage"
    kind = "trend"

    def __init__(self, rate_m_s: float, onset_s: float = 0.0):
        self.rate_m_s = float(rate_m_s)
        self.onset_s = float(onset_s)

    def sinkage_offset_m(self, t_s, x_m, wheel_angle_rad):
        return -self.rate_m_s * np.maximum(np.asarray(t_s, float) - self.onset_s, 0.0)

    def parameters(self):
        return {"rate_m_s": self.rate_m_s, "onset_s": self.onset_s}


class GuideFriction(Effect):
    """Friction/stiction in the rig's vertical linear bearing (thesis discussion of Fig. 4.13).

    Regularised Stribeck law (smooth, so the RK4 loop stays stable and cheap):

        f(v) = tanh(v / v_s) * (F_c + (F_s - F_c) exp(-(v / v_st)^2))

    F_c the Coulomb level, F_s >= F_c the break-away (stiction) level, v_s the regularising
    velocity (the law is a stiff damper F_s/v_s below it, which is what holds the rig still
    while the normal force varies).  Keep F_s/(v_s M) * dt below ~2 for the RK4 step.
    """

    name = "guide_friction"
    kind = "friction"

    def __init__(self, coulomb_N: float, stiction_N: float | None = None,
                 velocity_scale_m_s: float = 2e-4, stribeck_velocity_m_s: float = 1e-3):
        self.coulomb_N = float(coulomb_N)
        self.stiction_N = float(coulomb_N if stiction_N is None else stiction_N)
        self.velocity_scale_m_s = float(velocity_scale_m_s)
        self.stribeck_velocity_m_s = float(stribeck_velocity_m_s)
        fc, ds = self.coulomb_N, self.stiction_N - self.coulomb_N
        vs, vst = self.velocity_scale_m_s, self.stribeck_velocity_m_s
        tanh, exp = math.tanh, math.exp
        if ds == 0.0:
            def f(v, net_force_N):
                return fc * tanh(v / vs)
        else:
            def f(v, net_force_N):
                q = v / vst
                return tanh(v / vs) * (fc + ds * exp(-q * q))
        self.guide_friction = f

    def parameters(self):
        return {"coulomb_N": self.coulomb_N, "stiction_N": self.stiction_N,
                "velocity_scale_m_s": self.velocity_scale_m_s}


class TerrainDensityVariation(Effect):
    """Random, terrain-fixed variation of the soil density (thesis Sec. 4.5, the disturbances
    at 7.5 s and 11 s of Fig. 4.13: "local variability in the void ratio").

    stress_scale(x) = 1 + std * g(x) with g a unit-variance Gaussian random field of
    correlation length L (sum of ``modes`` random cosines with a Gaussian spectrum), fixed by
    ``seed``: the same terrain gives the same variation.
    """

    name = "terrain_density_variation"
    kind = "stochastic"

    def __init__(self, std: float, correlation_length_m: float, seed: int = 0, modes: int = 64):
        self.std = float(std)
        self.correlation_length_m = float(correlation_length_m)
        self.seed = int(seed)
        rng = np.random.default_rng(seed)
        # Gaussian covariance exp(-d^2 / (2 L^2)) <-> wavenumbers ~ N(0, 1/L^2)
        self._k = rng.normal(0.0, 1.0 / self.correlation_length_m, modes)
        self._p = rng.uniform(0.0, 2 * np.pi, modes)
        self._a = math.sqrt(2.0 / modes)

    def field(self, x_m):
        x = np.asarray(x_m, float)
        return self._a * np.cos(np.multiply.outer(x, self._k) + self._p).sum(axis=-1)

    def stress_scale(self, t_s, x_m, wheel_angle_rad):
        return 1.0 + self.std * self.field(x_m)

    def parameters(self):
        return {"std": self.std, "correlation_length_m": self.correlation_length_m, "seed": self.seed}


class TabulatedStressScale(Effect):
    """A stress factor given at knot times, linear in between: the analysis' estimate of a
    density variation (piecewise-linear latent s(t) = 1 + sum c_k hat_k(t))."""

    name = "terrain_density_variation"
    kind = "stochastic"

    def __init__(self, knots_s, values, std: float | None = None, spacing_s: float | None = None):
        self.knots_s = np.asarray(knots_s, float)
        self.values = np.asarray(values, float)
        self.std = float(np.std(self.values - 1.0)) if std is None else float(std)
        self.spacing_s = spacing_s

    def stress_scale(self, t_s, x_m, wheel_angle_rad):
        return np.interp(np.asarray(t_s, float), self.knots_s, self.values)

    def parameters(self):
        p = {"std": self.std, "knots": int(len(self.knots_s))}
        if self.spacing_s is not None:
            p["knot_spacing_s"] = float(self.spacing_s)
        return p


class SoilChange(Effect):
    """A change of soil part-way through the run (a stiffer/denser or looser patch).

    The static stress scales by ``ratio`` from ``at_s`` on (sigma0 ~ gamma k'phi for c = 0),
    ramped over ``ramp_s`` (the wheel's contact patch takes a moment to cross the boundary).
    """

    name = "soil_change"
    kind = "step"

    def __init__(self, at_s: float, ratio: float, ramp_s: float = 0.2):
        self.at_s = float(at_s)
        self.ratio = float(ratio)
        self.ramp_s = float(ramp_s)

    def stress_scale(self, t_s, x_m, wheel_angle_rad):
        t = np.asarray(t_s, float)
        u = np.clip((t - self.at_s) / max(self.ramp_s, 1e-9), 0.0, 1.0)
        return 1.0 + (self.ratio - 1.0) * u

    def parameters(self):
        return {"at_s": self.at_s, "ratio": self.ratio, "ramp_s": self.ramp_s}
