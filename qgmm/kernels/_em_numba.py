"""Fused numba kernels for EM and scoring (imported only when the numba backend is used).

Layout: samples are processed in *lanes* of ``LANES`` samples, transposed
into ``(columns, LANES)`` scratch arrays, so every inner loop runs over a
compile-time-constant number of contiguous lanes and LLVM vectorises it.
Sums are accumulated per lane, reduced per fixed block of ``BLOCK`` samples
and the blocks added in index order: the result does not depend on the
number of threads (nor on QGMM's ``chunk_size``, which this path ignores).

Variables are described by small integer arrays: ``kinds[v]`` (1 quaternion,
0 Euclidean), ambient offset ``aoff[v]``, tangent offset ``toff[v]`` and
ambient width ``dims[v]``. Precision Cholesky factors are always ``(K, D, D)``
(diagonal matrices for ``"diag"``, flagged by ``diag``).
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, prange
from numba.core import types
from numba.extending import intrinsic

LANES = 32
BLOCK = 1024  # samples per reduction block; a multiple of GROUPS * LANES
#: Lane groups whose statistics the generated kernels add to the accumulators at once.
GROUPS = 4
LOG_2PI = math.log(2.0 * math.pi)

#: 'contract' lets LLVM fuse a * b + c into one FMA (one rounding instead of two): results
#: move by an ulp, stay deterministic (the same code for every thread count and chunk) and the
#: kernels take about a quarter less time. No reassociation: sums keep their written order.
FASTMATH = {"contract"}
_SERIAL = {"cache": True, "fastmath": FASTMATH, "error_model": "numpy", "nogil": True}
_PARALLEL = {**_SERIAL, "parallel": True}


@intrinsic
def int_bits_as_float(typingctx, bits):
    """The float64 whose IEEE-754 bit pattern is the int64 ``bits`` (a vectorisable bitcast)."""
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return sig, codegen


# Cephes' atan coefficients: atan(x) = x + x z P(z) / Q(z), z = x^2, after reduction to
# |x| <= tan(pi / 8) (~1 ulp). Pure arithmetic, so loops calling it vectorise (libm's atan is
# a scalar call).
_T3P8 = 2.41421356237309504880  # tan(3 pi / 8)
_MOREBITS = 6.123233995736765886130e-17
_P0, _P1, _P2, _P3, _P4 = (-8.750608600031904122785e-1, -1.615753718733365076637e1,
                           -7.500855792314704667340e1, -1.228866684490136173410e2,
                           -6.485021904942025371773e1)
_Q0, _Q1, _Q2, _Q3, _Q4 = (2.485846490142306297962e1, 1.650270098316988542046e2,
                           4.328810604912902668951e2, 4.853903996359136964868e2,
                           1.945506571482613964425e2)


@njit(**_SERIAL)
def atan_nonneg(x):
    """``atan(x)`` for ``x >= 0`` (``+inf`` gives pi/2)."""
    big = x > _T3P8
    mid = x > 0.66
    xr = -1.0 / x if big else ((x - 1.0) / (x + 1.0) if mid else x)
    base = 0.5 * math.pi if big else (0.25 * math.pi if mid else 0.0)
    extra = _MOREBITS if big else (0.5 * _MOREBITS if mid else 0.0)
    z = xr * xr
    p = (((_P0 * z + _P1) * z + _P2) * z + _P3) * z + _P4
    q = ((((z + _Q0) * z + _Q1) * z + _Q2) * z + _Q3) * z + _Q4
    return base + ((xr * (z * p / q) + xr) + extra)


@njit(**_SERIAL)
def rotvec_scale(vn, w):
    """``2 atan(vn / |w|) / max(vn, 1e-300)`` for ``vn >= 0``: the factor taking the vector
    part of a unit quaternion to its rotation vector (``qgmm.tangent.rotvec_into``).

    ``atan_nonneg`` written over a common denominator: two divisions instead of four (the
    divisions bound the log map's speed); within 1e-15 relative of numpy's arctan form.
    """
    a = abs(w)
    big = vn > _T3P8 * a  # vn / a > tan(3 pi / 8), also at a = 0
    mid = vn > 0.66 * a
    num = -a if big else (vn - a if mid else vn)
    den = vn if big else (vn + a if mid else a)
    base = (0.5 * math.pi + _MOREBITS) if big else \
        ((0.25 * math.pi + 0.5 * _MOREBITS) if mid else 0.0)
    xr = num / den
    z = xr * xr
    p = (((_P0 * z + _P1) * z + _P2) * z + _P3) * z + _P4
    q = ((((z + _Q0) * z + _Q1) * z + _Q2) * z + _Q3) * z + _Q4
    return 2.0 * ((base + xr) * q + xr * z * p) / (q * max(vn, 1e-300))


# exp(x) = 2^n exp(r), x = n ln2 + r (Cody-Waite), exp(r) by its Taylor polynomial of degree 13
# (truncation < 5e-18 for |r| <= ln2 / 2), 2^n from the exponent bits (n split in two halves
# so that 2^n reaches the subnormals): no division, no table, no call, so it vectorises.
_LN2_HI = 6.93145751953125e-1
_LN2_LO = 1.42860682030941723212e-6
(_E2, _E3, _E4, _E5, _E6, _E7, _E8, _E9, _E10, _E11, _E12,
 _E13) = (1.0 / math.factorial(i) for i in range(2, 14))


@njit(**_SERIAL)
def exp_nonpos(x):
    """``exp(x)`` for ``x <= 0`` (``-inf`` and anything below -745.2 give 0)."""
    xc = max(x, -745.0)
    n = math.floor(1.4426950408889634 * xc + 0.5)
    r = (xc - n * _LN2_HI) - n * _LN2_LO
    p = ((((((((((((_E13 * r + _E12) * r + _E11) * r + _E10) * r + _E9) * r + _E8) * r + _E7)
                * r + _E6) * r + _E5) * r + _E4) * r + _E3) * r + _E2) * r + 1.0) * r + 1.0
    ni = int(n)
    half = ni >> 1
    out = p * int_bits_as_float((half + 1023) << 52) * int_bits_as_float((ni - half + 1023) << 52)
    return out if x >= -745.2 else 0.0


@njit(**_SERIAL)
def load_lanes(X, n0, nb, XT):
    """Rows ``n0 .. n0+nb`` of ``X (N, A)`` into ``XT (A, LANES)``; pads with row ``n0``."""
    A = X.shape[1]
    for b in range(LANES):
        src = n0 + b if b < nb else n0
        for c in range(A):
            XT[c, b] = X[src, c]


@njit(**_SERIAL)
def tangent_lanes(XT, means, k, kinds, aoff, toff, dims, Z):
    """Tangent vectors ``Z (D, LANES)`` of the lanes at the mean of component ``k``.

    Quaternions: ``2 log(sign(w) q ⊗ conj(mu))`` with ``atan(|v|/|w|)``, as
    ``qgmm.tangent.rotvec_into``.
    """
    for v in range(kinds.shape[0]):
        a = aoff[v]
        t = toff[v]
        if kinds[v] == 1:
            mw = means[k, a]
            mx = means[k, a + 1]
            my = means[k, a + 2]
            mz = means[k, a + 3]
            for b in range(LANES):
                qw = XT[a, b]
                qx = XT[a + 1, b]
                qy = XT[a + 2, b]
                qz = XT[a + 3, b]
                rw = qw * mw + qx * mx + qy * my + qz * mz
                rx = -qw * mx + qx * mw - qy * mz + qz * my
                ry = -qw * my + qx * mz + qy * mw - qz * mx
                rz = -qw * mz - qx * my + qy * mx + qz * mw
                vn = math.sqrt(rx * rx + ry * ry + rz * rz)
                # at w = ±0 the first non-zero of x, y, z gives the sign (q and -q agree)
                sw = rw if rw != 0.0 else (rx if rx != 0.0 else (ry if ry != 0.0 else rz))
                s = math.copysign(rotvec_scale(vn, rw), sw)
                Z[t, b] = rx * s
                Z[t + 1, b] = ry * s
                Z[t + 2, b] = rz * s
        else:
            for i in range(dims[v]):
                m = means[k, a + i]
                for b in range(LANES):
                    Z[t + i, b] = XT[a + i, b] - m


@njit(**_SERIAL)
def log_joint_lanes(XT, means, prec, diag, log_det, log_pi, kinds, aoff, toff, dims,
                    Z, y, logp):
    """``logp (K, LANES)`` = log pi_k + log N(z_k; 0, Σ_k) of the lanes."""
    K = means.shape[0]
    D = Z.shape[0]
    for k in range(K):
        tangent_lanes(XT, means, k, kinds, aoff, toff, dims, Z)
        row = logp[k]
        for b in range(LANES):
            row[b] = 0.0
        if diag:
            for i in range(D):
                p = prec[k, i, i]
                for b in range(LANES):
                    yi = Z[i, b] * p
                    row[b] += yi * yi
        else:
            for i in range(D):  # y_i = (U_kᵀ z)_i = sum_{j <= i} U[j, i] z_j
                for b in range(LANES):
                    y[b] = 0.0
                for j in range(i + 1):
                    u = prec[k, j, i]
                    for b in range(LANES):
                        y[b] += u * Z[j, b]
                for b in range(LANES):
                    row[b] += y[b] * y[b]
        c = D * LOG_2PI
        ld = log_det[k]
        lp = log_pi[k]
        for b in range(LANES):
            row[b] = ((row[b] + c) * -0.5 + ld) + lp


#: Log responsibilities (relative to the largest of the sample) below which responsibilities
#: are 0 (e^-575 ~ 1e-250): without it ~1 % of the sample-component pairs of a typical fit
#: ran through subnormal numbers (a ~100-cycle microcode assist per operation on x86), which
#: cost ~0.1 s per EM iteration at N = 10^6, K = 16. A dropped term changes no likelihood
#: (below an ulp of the largest term) and no sum of a live component by more than ~1e-240
#: relative (a component is dead below 1e-8 of the total weight).
FLUSH_BELOW = -575.0


@njit(**_SERIAL)
def normalize_lanes(logp, top, lognorm):
    """Log-sum-exp over components: ``logp`` becomes responsibilities, ``lognorm`` (LANES,)."""
    K = logp.shape[0]
    for b in range(LANES):
        top[b] = -np.inf
    for k in range(K):
        for b in range(LANES):
            top[b] = max(top[b], logp[k, b])
    normalize_lanes_from_top(logp, top, lognorm)


@njit(**_SERIAL)
def normalize_lanes_from_top(logp, top, lognorm):
    """``normalize_lanes`` given ``top (LANES,)``, the maximum of ``logp`` over components
    (overwritten)."""
    K = logp.shape[0]
    for b in range(LANES):
        if not math.isfinite(top[b]):
            top[b] = 0.0
        lognorm[b] = 0.0
    for k in range(K):
        for b in range(LANES):
            d = logp[k, b] - top[b]
            e = exp_nonpos(d) if d >= FLUSH_BELOW else 0.0
            logp[k, b] = e
            lognorm[b] += e
    for b in range(LANES):
        total = lognorm[b]
        lognorm[b] = math.log(total) + top[b]
        top[b] = 1.0 / total  # one division per sample, not per component
    for k in range(K):
        for b in range(LANES):
            logp[k, b] *= top[b]


@njit(**_SERIAL)
def sum_blocks(partial):
    """``partial (nblk, K, F)`` summed over blocks in index order, ``(K, F)``.

    A serial loop on purpose: written as ``out += partial[blk]`` inside a ``parallel=True``
    kernel, each of the ``nblk`` additions became a parallel region of its own, and waking
    the threads ~1000 times per pass cost more than the pass gained from the second thread.
    """
    nblk, K, F = partial.shape
    out = np.zeros((K, F))
    for blk in range(nblk):
        for k in range(K):
            for f in range(F):
                out[k, f] += partial[blk, k, f]
    return out


@njit(**_PARALLEL)
def em_first_pass(X, w, means, prec, diag, log_det, log_pi, kinds, aoff, toff, dims,
                  ecols, qcols, store, resp_out, lognorm_out):
    """Pass 1 of EM: E-step and first-moment statistics.

    Returns ``(sum_n w_n log p(x_n), moments (K, F))`` with the columns of
    ``moments`` ``[N_k, Σ rw e_c for c in ecols, Σ rw q_i q_j (i <= j, 10 per
    quaternion in qcols)]``. Writes ``lognorm_out (N,)`` and, when ``store``,
    the responsibilities into ``resp_out (K, N)``.
    """
    N, A = X.shape
    K = means.shape[0]
    D = prec.shape[1]
    E = ecols.shape[0]
    F = 1 + E + 10 * qcols.shape[0]
    nblk = (N + BLOCK - 1) // BLOCK
    partial = np.zeros((nblk, K, F))
    ll_part = np.zeros(nblk)
    for blk in prange(nblk):
        XT = np.empty((A, LANES))
        Z = np.empty((D, LANES))
        y = np.empty(LANES)
        logp = np.empty((K, LANES))
        top = np.empty(LANES)
        lognorm = np.empty(LANES)
        wl = np.empty(LANES)
        rw = np.empty(LANES)
        feat = np.empty((F, LANES))
        acc = np.zeros((K, F, LANES))
        ll_acc = np.zeros(LANES)
        start = blk * BLOCK
        stop = min(start + BLOCK, N)
        for n0 in range(start, stop, LANES):
            nb = min(LANES, stop - n0)
            load_lanes(X, n0, nb, XT)
            for b in range(LANES):
                wl[b] = w[n0 + b] if b < nb else 0.0
            log_joint_lanes(XT, means, prec, diag, log_det, log_pi, kinds, aoff, toff, dims,
                            Z, y, logp)
            normalize_lanes(logp, top, lognorm)
            for b in range(LANES):
                feat[0, b] = 1.0
            for e in range(E):
                c = ecols[e]
                for b in range(LANES):
                    feat[1 + e, b] = XT[c, b]
            f = 1 + E
            for j in range(qcols.shape[0]):
                a = qcols[j]
                for r in range(4):
                    for s in range(r, 4):
                        for b in range(LANES):
                            feat[f, b] = XT[a + r, b] * XT[a + s, b]
                        f += 1
            for k in range(K):
                for b in range(LANES):
                    rw[b] = logp[k, b] * wl[b]
                for f in range(F):
                    for b in range(LANES):
                        acc[k, f, b] += rw[b] * feat[f, b]
            for b in range(LANES):
                ll_acc[b] += wl[b] * lognorm[b]
            if store:
                for k in range(K):
                    for b in range(nb):
                        resp_out[k, n0 + b] = logp[k, b]
            for b in range(nb):
                lognorm_out[n0 + b] = lognorm[b]
        for k in range(K):
            for f in range(F):
                s = 0.0
                for b in range(LANES):
                    s += acc[k, f, b]
                partial[blk, k, f] = s
        s = 0.0
        for b in range(LANES):
            s += ll_acc[b]
        ll_part[blk] = s
    ll = 0.0
    for blk in range(nblk):
        ll += ll_part[blk]
    return ll, sum_blocks(partial)


@njit(**_PARALLEL)
def em_second_pass(X, w, new_means, diag, kinds, aoff, toff, dims, use_stored, resp,
                   old_means, prec, log_det, log_pi):
    """Pass 2 of EM: ``Σ_n r_nk w_n z z ᵀ`` about ``new_means``.

    Returns ``(K, P)``: the ``D`` diagonal entries for ``diag``, else the
    ``D (D + 1) / 2`` entries ``(i, j), j <= i`` row by row. Responsibilities
    come from ``resp (K, N)`` when ``use_stored``, else are recomputed from the
    old parameters.
    """
    N, A = X.shape
    K = new_means.shape[0]
    D = prec.shape[1]
    P = D if diag else D * (D + 1) // 2
    nblk = (N + BLOCK - 1) // BLOCK
    partial = np.zeros((nblk, K, P))
    for blk in prange(nblk):
        XT = np.empty((A, LANES))
        Z = np.empty((D, LANES))
        y = np.empty(LANES)
        rr = np.empty((K, LANES))
        top = np.empty(LANES)
        lognorm = np.empty(LANES)
        wl = np.empty(LANES)
        rw = np.empty(LANES)
        acc = np.zeros((K, P, LANES))
        start = blk * BLOCK
        stop = min(start + BLOCK, N)
        for n0 in range(start, stop, LANES):
            nb = min(LANES, stop - n0)
            load_lanes(X, n0, nb, XT)
            for b in range(LANES):
                wl[b] = w[n0 + b] if b < nb else 0.0
            if use_stored:
                for k in range(K):
                    for b in range(LANES):
                        rr[k, b] = resp[k, n0 + b] if b < nb else 0.0
            else:
                log_joint_lanes(XT, old_means, prec, diag, log_det, log_pi, kinds, aoff, toff,
                                dims, Z, y, rr)
                normalize_lanes(rr, top, lognorm)
            for k in range(K):
                tangent_lanes(XT, new_means, k, kinds, aoff, toff, dims, Z)
                for b in range(LANES):
                    rw[b] = rr[k, b] * wl[b]
                if diag:
                    for i in range(D):
                        for b in range(LANES):
                            acc[k, i, b] += (rw[b] * Z[i, b]) * Z[i, b]
                else:
                    p = 0
                    for i in range(D):
                        for j in range(i + 1):
                            for b in range(LANES):
                                acc[k, p, b] += (rw[b] * Z[i, b]) * Z[j, b]
                            p += 1
        for k in range(K):
            for p in range(P):
                s = 0.0
                for b in range(LANES):
                    s += acc[k, p, b]
                partial[blk, k, p] = s
    return sum_blocks(partial)


@njit(**_PARALLEL)
def score_pass(X, means, prec, diag, log_det, log_pi, kinds, aoff, toff, dims, mode,
               out_kn, out_n):
    """Per-sample scoring. ``mode`` 0: log joint into ``out_kn (K, N)``; 1: responsibilities
    into ``out_kn`` and log-likelihoods into ``out_n (N,)``; 2: log-likelihoods only."""
    N, A = X.shape
    K = means.shape[0]
    D = prec.shape[1]
    nblk = (N + BLOCK - 1) // BLOCK
    for blk in prange(nblk):
        XT = np.empty((A, LANES))
        Z = np.empty((D, LANES))
        y = np.empty(LANES)
        logp = np.empty((K, LANES))
        top = np.empty(LANES)
        lognorm = np.empty(LANES)
        start = blk * BLOCK
        stop = min(start + BLOCK, N)
        for n0 in range(start, stop, LANES):
            nb = min(LANES, stop - n0)
            load_lanes(X, n0, nb, XT)
            log_joint_lanes(XT, means, prec, diag, log_det, log_pi, kinds, aoff, toff, dims,
                            Z, y, logp)
            if mode != 0:
                normalize_lanes(logp, top, lognorm)
                for b in range(nb):
                    out_n[n0 + b] = lognorm[b]
            if mode != 2:
                for k in range(K):
                    for b in range(nb):
                        out_kn[k, n0 + b] = logp[k, b]
