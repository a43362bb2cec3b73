"""Compiled RK4 loop of the virtual testbed (optional, numba).

The testbed's vertical dynamics (Appendix A step 6, ``M z'' = W - Fz(z, t) - C z'``) are
integrated by classical RK4 with the soil force read from the tables that
:class:`terra_ros.core.testbed._Tables` builds with :mod:`terra_ros.core.model`.  The
Python loop in ``VirtualTestbed.advance`` is the reference; :func:`rk4_block` here does the
same floating-point operations in the same order (no fast-math, so no fused multiply-add or
re-association), and therefore gives bit-identical samples (``test/test_testbed_kernel.py``
checks every ``SampleBlock`` field).  The kernel holds no physics of its own: the force,
gain, amplitude and grouser tables (Eqs. 4.9-4.11, 4.21, 5.3-5.8) come from model.py.

Switch with ``TERRA_ROS_TESTBED_KERNEL``:

* ``auto`` (default): the compiled loop when numba imports, else the Python loop;
* ``compiled``: the compiled loop, an error if numba is missing;
* ``python``: the Python reference loop.

Guide-friction laws are Python callables; the kernel knows the two used in the project
(:class:`terra_ros.core.effects.GuideFriction` and
:class:`terra_ros.core.augmented.GuideFriction`), and each law is checked bit for bit
against its Python function before use: any other law runs the Python loop.
"""
from __future__ import annotations

import math
import os

import numpy as np

ENV = "TERRA_ROS_TESTBED_KERNEL"
MODES = ("auto", "compiled", "python")

#: friction law kinds understood by the kernel (see _friction_law)
FRICTION_TANH_DIV = 0        # fc * tanh(v / vs)
FRICTION_STRIBECK = 1        # tanh(v / vs) * (fc + ds * exp(-(v / vst)^2))
FRICTION_TANH_MUL = 2        # fc * tanh(v * inv_vs)

#: status codes returned by the kernel
OK, OUT_OF_TABLE, DIVERGED = 0, 1, 2

_kernel = None
_friction_eval = None
_import_error: str | None = None


class KernelError(RuntimeError):
    """The compiled kernel was requested but cannot be used."""


def mode() -> str:
    m = os.environ.get(ENV, "auto").strip().lower() or "auto"
    if m not in MODES:
        raise KernelError(f"{ENV} must be one of {', '.join(MODES)} (got {m!r})")
    return m


def _load() -> bool:
    """Import numba and compile (or load from the on-disk cache) the kernel once."""
    global _kernel, _friction_eval, _import_error
    if _kernel is not None:
        return True
    if _import_error is not None:
        return False
    try:
        from . import testbed_jit
    except ImportError as exc:       # the Python loop runs, with the same numbers
        _import_error = str(exc)
        return False
    _friction_eval = testbed_jit.guide_friction_sum
    _kernel = testbed_jit.rk4_block
    return True


def use_compiled() -> bool:
    """Whether ``advance`` should run the compiled loop (per the switch and numba)."""
    m = mode()
    if m == "python":
        return False
    ok = _load()
    if m == "compiled" and not ok:
        raise KernelError(f"{ENV}=compiled but numba does not import ({_import_error})")
    return ok


def _friction_law(effect):
    """(kind, a, b, c, d) of a known friction effect, computed as its Python closure does."""
    from . import augmented, effects
    if type(effect) is effects.GuideFriction:
        fc = effect.coulomb_N
        ds = effect.stiction_N - effect.coulomb_N
        if ds == 0.0:
            return (FRICTION_TANH_DIV, fc, effect.velocity_scale_m_s, 1.0, 0.0)
        return (FRICTION_STRIBECK, fc, effect.velocity_scale_m_s,
                effect.stribeck_velocity_m_s, ds)
    if type(effect) is augmented.GuideFriction:
        return (FRICTION_TANH_MUL, effect.coulomb_N, 1.0 / effect.velocity_m_s, 1.0, 0.0)
    return None


#: velocities [m/s] at which a law is compared with its Python function before use
_CHECK_V = (0.0, 1e-7, -3e-6, 2e-5, -1.5e-4, 2e-4, 7e-4, -1e-3, 3e-3, -0.02, 0.3)


def friction_table(effects_with_friction):
    """The kernel's friction rows, or None when a law is unknown or differs from Python."""
    rows = []
    for e in effects_with_friction:
        law = _friction_law(e)
        if law is None:
            return None
        rows.append(law)
    laws = np.array(rows, dtype=np.float64).reshape(len(rows), 5)
    for k, e in enumerate(effects_with_friction):
        one = laws[k:k + 1]
        for v in _CHECK_V:
            py = e.guide_friction(v, 0.0)
            if _friction_eval(one, v) != py or math.copysign(1.0, _friction_eval(one, v)) != \
                    math.copysign(1.0, py):
                return None
    return laws


_EMPTY = np.zeros(2)


def run_block(z, v, n, m, hs, W, C, inv_m, *, sin_arg, scale, extra, zoff, laws, has_fx,
              tables, psi, out_z):
    """Run the compiled loop over one block; ``tables`` is the testbed's ``_Tables``.

    Returns (z, v, status, z_bad) with status OK, OUT_OF_TABLE or DIVERGED.
    """
    tb = tables
    ar = tb.arrays
    f64 = np.float64
    use_g = bool(tb.grouser)
    clip = bool(tb.clip)
    if use_g:
        q = ar["q_flat"]
        g = (f64(tb.psi_period), f64(1.0 / tb.dd), f64(1.0 / tb.dtg), tb.NSEG, tb.NSEG - 1,
             tb.NZG, tb.c_max)
    else:
        q, psi = _EMPTY, _EMPTY
        g = (f64(1.0), f64(1.0), f64(1.0), 2, 1, 2, 1)
    if clip:
        cz = ar["clip_cz"]
        cl = (tb.NU, f64(1.0 / tb.dzc), f64(1.0 / tb.du), tb.NU - 2)
    else:
        cz = _EMPTY
        cl = (2, f64(1.0), f64(1.0), 0)
    if laws is None:
        laws = np.zeros((0, 5))
    p = (sin_arg, scale, extra, zoff, laws, ar["f0z"], ar["gz"], ar["a_gamma"],
         ar["theta_f"], ar["span"], psi, q, cz, f64(1.0 / tb.dz), tb.nz - 1) + g + cl
    return _kernel(f64(z), f64(v), int(n), int(m), f64(hs), f64(W), f64(C), f64(inv_m),
                   bool(has_fx), clip, use_g, p, out_z)
