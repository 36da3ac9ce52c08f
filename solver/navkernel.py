"""Compiled inner loop of the strapdown navigation (:mod:`solver.strapdown`), one dataset.

The navigation's arithmetic per sample interval is a few hundred flops on 3-vectors:
interpolate the raw samples at the six Magnus/quadrature fractions, apply the calibration
there, take the fourth-order Magnus step, chain the attitude and accumulate the velocity
integrand.  As numpy array passes it cost ~2 us per sample (dozens of temporaries of the
whole dataset); as one compiled loop it is ~0.1 us and needs no temporaries beyond the
outputs, so a solve's memory is the dataset itself.  The formulas are exactly those of
``strapdown._navigate_numpy`` (the reference, kept for the tests), in the same order.

Pure function: arrays in, arrays filled; no files, clocks or threads.  Compiled by numba on
first use and cached beside this file (``cache=True``), so later processes load it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

SQ3 = math.sqrt(3.0)
G1, G2 = 0.5 - SQ3 / 6.0, 0.5 + SQ3 / 6.0
BLOCK = 64


@njit(cache=True, nogil=True)
def _magnus(wa0, wa1, wa2, wb0, wb1, wb2, tau):
    c = (SQ3 / 12.0) * tau * tau
    return (0.5 * tau * (wa0 + wb0) + c * (wa1 * wb2 - wa2 * wb1),
            0.5 * tau * (wa1 + wb1) + c * (wa2 * wb0 - wa0 * wb2),
            0.5 * tau * (wa2 + wb2) + c * (wa0 * wb1 - wa1 * wb0))


@njit(cache=True, nogil=True)
def _rotate(p0, p1, p2, v0, v1, v2):
    """exp([p x]) v (Rodrigues; the series below 1e-8 rad^2 as in strapdown._rotate)."""
    a2 = p0 * p0 + p1 * p1 + p2 * p2
    if a2 < 1e-8:
        s1 = 1.0 - a2 / 6.0 + a2 * a2 / 120.0
        s2 = 0.5 - a2 / 24.0 + a2 * a2 / 720.0
    else:
        a = math.sqrt(a2)
        s1 = math.sin(a) / a
        s2 = (1.0 - math.cos(a)) / (a * a)
    c0 = p1 * v2 - p2 * v1
    c1 = p2 * v0 - p0 * v2
    c2 = p0 * v1 - p1 * v0
    d0 = p1 * c2 - p2 * c1
    d1 = p2 * c0 - p0 * c2
    d2 = p0 * c1 - p1 * c0
    return v0 + s1 * c0 + s2 * d0, v1 + s1 * c1 + s2 * d1, v2 + s1 * c2 + s2 * d2


@njit(cache=True, nogil=True)
def _dcm(qw, qx, qy, qz, out):
    out[0, 0] = 1 - 2 * (qy * qy + qz * qz)
    out[0, 1] = 2 * (qx * qy - qw * qz)
    out[0, 2] = 2 * (qx * qz + qw * qy)
    out[1, 0] = 2 * (qx * qy + qw * qz)
    out[1, 1] = 1 - 2 * (qx * qx + qz * qz)
    out[1, 2] = 2 * (qy * qz - qw * qx)
    out[2, 0] = 2 * (qx * qz - qw * qy)
    out[2, 1] = 2 * (qy * qz + qw * qx)
    out[2, 2] = 1 - 2 * (qx * qx + qy * qy)


@njit(cache=True, nogil=True)
def navigate_kernel(xw, xf, start, off, W, h, q0, M, b, e, Ma, ba, r,
                    earth_rate, Ku, g_n, A_out, contrib):
    """Fill ``A_out`` (n + 1, 3, 3) with A at the interval boundaries and ``contrib``
    (n, 3) with each interval's velocity quadrature (before the final Earth factor).

    xw, xf: per-sample raw rates and forces (N, 3) (mean rates for increments); interval j
    interpolates rows start[j] .. start[j] + width - 1 with the weights W[off[j], k, :] at
    fraction k of (G1, G2, G1 G1, G1 G2, G2 G1, G2 G2).  The Earth factors at the velocity
    nodes s (a = earth_rate s, Ku = [u x], u the Earth-rate axis) are computed here, not
    stored: E1(s) = I + sin(a) Ku + (1 - cos a) Ku^2 and E2(s) g = g + sin(2a) Ku g +
    (1 - cos 2a) Ku^2 g, with 1 - cos a = 2 sin^2(a/2).  The calibration acts on the
    interpolated (instantaneous) raw rate at each node: w = M w_r + b + e w_r^2, and the
    accelerometer's size effect on the calibrated rates there: f = Ma f_r + ba + r H(w)."""
    n = start.shape[0]
    width = W.shape[2]
    Ku2 = Ku @ Ku
    Kg = Ku @ g_n
    K2g = Ku2 @ g_n
    wr = np.empty((6, 3))
    wc = np.empty((6, 3))
    fc = np.empty((2, 3))
    qw, qx, qy, qz = q0[0], q0[1], q0[2], q0[3]  # carried: the attitude at the block start
    lw, lx, ly, lz = 1.0, 0.0, 0.0, 0.0  # the product of the block's intervals so far
    nw, nx, ny, nz = qw, qx, qy, qz
    _dcm(qw, qx, qy, qz, A_out[0])
    frac_h = (G1 * h, G2 * h)
    node_g = (G1, G2)
    for j in range(n):
        s = start[j]
        o = off[j]
        for k in range(6):
            a0 = 0.0
            a1 = 0.0
            a2 = 0.0
            for t in range(width):
                wt = W[o, k, t]
                a0 += wt * xw[s + t, 0]
                a1 += wt * xw[s + t, 1]
                a2 += wt * xw[s + t, 2]
            wr[k, 0] = a0
            wr[k, 1] = a1
            wr[k, 2] = a2
        for k in range(6):
            for i in range(3):
                wc[k, i] = (M[i, 0] * wr[k, 0] + M[i, 1] * wr[k, 1] + M[i, 2] * wr[k, 2]
                            + b[i] + e[i] * (wr[k, i] * wr[k, i]))
        for k in range(2):
            a0 = 0.0
            a1 = 0.0
            a2 = 0.0
            for t in range(width):
                wt = W[o, k, t]
                a0 += wt * xf[s + t, 0]
                a1 += wt * xf[s + t, 1]
                a2 += wt * xf[s + t, 2]
            s0 = wc[k, 0] * wc[k, 0]
            s1 = wc[k, 1] * wc[k, 1]
            s2 = wc[k, 2] * wc[k, 2]
            tot = s0 + s1 + s2
            fc[k, 0] = Ma[0, 0] * a0 + Ma[0, 1] * a1 + Ma[0, 2] * a2 + ba[0] + r[0] * (tot - s0)
            fc[k, 1] = Ma[1, 0] * a0 + Ma[1, 1] * a1 + Ma[1, 2] * a2 + ba[1] + r[1] * (tot - s1)
            fc[k, 2] = Ma[2, 0] * a0 + Ma[2, 1] * a1 + Ma[2, 2] * a2 + ba[2] + r[2] * (tot - s2)
        A = A_out[j]
        c0 = 0.0
        c1 = 0.0
        c2 = 0.0
        for k in range(2):
            ka = 2 + 2 * k
            p0, p1, p2 = _magnus(wc[ka, 0], wc[ka, 1], wc[ka, 2],
                                 wc[ka + 1, 0], wc[ka + 1, 1], wc[ka + 1, 2], frac_h[k])
            y0, y1, y2 = _rotate(p0, p1, p2, fc[k, 0], fc[k, 1], fc[k, 2])
            x0 = A[0, 0] * y0 + A[0, 1] * y1 + A[0, 2] * y2
            x1 = A[1, 0] * y0 + A[1, 1] * y1 + A[1, 2] * y2
            x2 = A[2, 0] * y0 + A[2, 1] * y1 + A[2, 2] * y2
            a = earth_rate * ((j + node_g[k]) * h)
            sa = math.sin(a)
            sh = math.sin(0.5 * a)
            ca = 2.0 * sh * sh  # 1 - cos a
            s2 = 2.0 * sa * (1.0 - ca)  # sin 2a
            c2a = 2.0 * sa * sa  # 1 - cos 2a
            c0 += (x0 + sa * (Ku[0, 0] * x0 + Ku[0, 1] * x1 + Ku[0, 2] * x2)
                   + ca * (Ku2[0, 0] * x0 + Ku2[0, 1] * x1 + Ku2[0, 2] * x2)
                   + (g_n[0] + s2 * Kg[0] + c2a * K2g[0]))
            c1 += (x1 + sa * (Ku[1, 0] * x0 + Ku[1, 1] * x1 + Ku[1, 2] * x2)
                   + ca * (Ku2[1, 0] * x0 + Ku2[1, 1] * x1 + Ku2[1, 2] * x2)
                   + (g_n[1] + s2 * Kg[1] + c2a * K2g[1]))
            c2 += (x2 + sa * (Ku[2, 0] * x0 + Ku[2, 1] * x1 + Ku[2, 2] * x2)
                   + ca * (Ku2[2, 0] * x0 + Ku2[2, 1] * x1 + Ku2[2, 2] * x2)
                   + (g_n[2] + s2 * Kg[2] + c2a * K2g[2]))
        contrib[j, 0] = 0.5 * h * c0
        contrib[j, 1] = 0.5 * h * c1
        contrib[j, 2] = 0.5 * h * c2
        # Attitude: q <- q * exp(theta / 2), theta the interval's Magnus rotation vector.
        t0, t1, t2 = _magnus(wc[0, 0], wc[0, 1], wc[0, 2], wc[1, 0], wc[1, 1], wc[1, 2], h)
        a2 = t0 * t0 + t1 * t1 + t2 * t2
        a = math.sqrt(a2)
        if a2 < 1e-10:
            half = 0.5 - a2 / 48.0
        else:
            half = math.sin(0.5 * a) / a
        dw = math.cos(0.5 * a)
        dx, dy, dz = t0 * half, t1 * half, t2 * half
        # Two-level chain (as strapdown's prefix product): the product within a block of
        # BLOCK intervals, applied to the block's carried start, so rounding grows like
        # sqrt(BLOCK + n / BLOCK) steps instead of sqrt(n) (the finite-difference checks of
        # the error model see it).
        lw, lx, ly, lz = (lw * dw - lx * dx - ly * dy - lz * dz,
                          lw * dx + lx * dw + ly * dz - lz * dy,
                          lw * dy - lx * dz + ly * dw + lz * dx,
                          lw * dz + lx * dy - ly * dx + lz * dw)
        nw = qw * lw - qx * lx - qy * ly - qz * lz
        nx = qw * lx + qx * lw + qy * lz - qz * ly
        ny = qw * ly - qx * lz + qy * lw + qz * lx
        nz = qw * lz + qx * ly - qy * lx + qz * lw
        norm = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        nw, nx, ny, nz = nw / norm, nx / norm, ny / norm, nz / norm
        _dcm(nw, nx, ny, nz, A_out[j + 1])
        if (j + 1) % BLOCK == 0:
            qw, qx, qy, qz = nw, nx, ny, nz
            lw, lx, ly, lz = 1.0, 0.0, 0.0, 0.0
    q0[0], q0[1], q0[2], q0[3] = nw, nx, ny, nz
