"""The numba-compiled RK4 loop of the testbed (imported only by testbed_kernel).

See :mod:`terra_ros.core.testbed_kernel`: the same operations in the same order as the
Python reference loop in ``VirtualTestbed.advance``, compiled without fast-math and cached
on disk (``cache=True``: the first use in a fresh install compiles for a few seconds).
"""
import math

import numba

from .testbed_kernel import (DIVERGED, FRICTION_STRIBECK, FRICTION_TANH_DIV, OK,
                             OUT_OF_TABLE)

_jit = numba.njit(cache=True, nogil=True)
#: the force evaluation is inlined into the RK4 loop (numba IR inlining)
_jit_inline = numba.njit(cache=True, nogil=True, inline="always")


@_jit
def guide_friction_sum(laws, v):
    """Sum of guide-friction forces [N] at rig velocity v; ``laws`` rows (kind, a, b, c, d)."""
    total = 0.0         # several laws add up as sum() does: 0 + f1 + f2 ...
    for k in range(laws.shape[0]):
        kind = laws[k, 0]
        if kind == FRICTION_TANH_DIV:
            f = laws[k, 1] * math.tanh(v / laws[k, 2])
        elif kind == FRICTION_STRIBECK:
            q = v / laws[k, 3]
            f = math.tanh(v / laws[k, 2]) * (laws[k, 1] + laws[k, 4] * math.exp(-q * q))
        else:
            f = laws[k, 1] * math.tanh(v * laws[k, 2])
        if laws.shape[0] == 1:
            return f
        total = total + f
    return total


@_jit_inline
def clip_fz(zz, u, cz, nu, inv_dzc, inv_du, nu2):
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
    c00 = cz[b]
    c01 = cz[b + 1]
    c10 = cz[b + nu]
    c11 = cz[b + nu + 1]
    return (c00 + fu * (c01 - c00)) * (1 - fc) + (c10 + fu * (c11 - c10)) * fc


@_jit_inline
def accel(zz, vv, h, p, W, C, inv_m, has_fx, clip, use_g, n_fric):
    """z'' = (W - Fz - C z') / M; returns (accel, out-of-table flag, z evaluated)."""
    (sin_arg, scale, extra, zoff, laws, f0z, gz, ag, thf, spn, psi, q, cz,
     inv_dz, nz1, period, inv_dd, inv_dtg, nseg, nseg1, nzg, c_max,
     nu, inv_dzc, inv_du, nu2) = p
    ze = zz + zoff[h] if has_fx else zz
    x = ze * inv_dz
    # int(x) < 0 or >= nz1 in the Python loop (it truncates towards zero)
    if not (x > -1.0) or x >= nz1:
        return 0.0, True, ze
    i = int(x)
    fr = x - i
    a = ag[i] + fr * (ag[i + 1] - ag[i])
    if use_g:
        tfz = thf[i] + fr * (thf[i + 1] - thf[i])
        span = spn[i] + fr * (spn[i + 1] - spn[i])
        dd = (psi[h] + tfz) % period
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
            a00 = q[base]
            a01 = q[base + 1]
            a10 = q[base + nseg]
            a11 = q[base + nseg + 1]
            a += (a00 + fs * (a01 - a00)) * (1 - frg) + (a10 + fs * (a11 - a10)) * frg
    dp = a * sin_arg[h]
    if has_fx:
        sc = scale[h]
        dp += extra[h]
        fz = sc * (f0z[i] + fr * (f0z[i + 1] - f0z[i])) + dp * (gz[i] + fr * (gz[i + 1] - gz[i]))
        if clip and dp < 0:
            fz += sc * clip_fz(ze, dp / sc, cz, nu, inv_dzc, inv_du, nu2)
        f = W - fz - C * vv
        if n_fric > 0:
            f -= guide_friction_sum(laws, vv)
        return f * inv_m, False, ze
    fz = f0z[i] + fr * (f0z[i + 1] - f0z[i]) + dp * (gz[i] + fr * (gz[i + 1] - gz[i]))
    if clip and dp < 0:
        fz += clip_fz(zz, dp, cz, nu, inv_dzc, inv_du, nu2)
    return (W - fz - C * vv) * inv_m, False, ze


@_jit
def rk4_block(z, v, n, m, hs, W, C, inv_m, has_fx, clip, use_g, p, out_z):
    """n samples of m RK4 steps each; returns (z, v, status, z where it failed)."""
    n_fric = p[4].shape[0]
    hdt = 0.5 * hs
    sixth = hs / 6.0
    for s in range(n):
        out_z[s] = z
        for h in range(2 * m * s, 2 * m * (s + 1), 2):
            k1v, bad, zb = accel(z, v, h, p, W, C, inv_m, has_fx, clip, use_g, n_fric)
            if bad:
                return z, v, OUT_OF_TABLE, zb
            k2z = v + hdt * k1v
            k2v, bad, zb = accel(z + hdt * v, k2z, h + 1, p, W, C, inv_m, has_fx, clip,
                                 use_g, n_fric)
            if bad:
                return z, v, OUT_OF_TABLE, zb
            k3z = v + hdt * k2v
            k3v, bad, zb = accel(z + hdt * k2z, k3z, h + 1, p, W, C, inv_m, has_fx, clip,
                                 use_g, n_fric)
            if bad:
                return z, v, OUT_OF_TABLE, zb
            k4z = v + hs * k3v
            k4v, bad, zb = accel(z + hs * k3z, k4z, h + 2, p, W, C, inv_m, has_fx, clip,
                                 use_g, n_fric)
            if bad:
                return z, v, OUT_OF_TABLE, zb
            z += sixth * (v + 2 * k2z + 2 * k3z + k4z)
            v += sixth * (k1v + 2 * k2v + 2 * k3v + k4v)
        if not (z == z):
            return z, v, DIVERGED, z
    return z, v, OK, z
