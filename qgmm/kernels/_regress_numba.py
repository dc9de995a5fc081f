"""Fused numba kernel for Gaussian mixture regression (``qgmm.regression._regress_chunk``).

One query at a time (queries in parallel blocks): input tangent vectors at
each component's input mean, responsibilities by log-sum-exp, the
conditional tangent means ``u_k = G_k z_k``, the component predictions
``y_k``, their blend (weighted mean; Markley's mean for quaternions by power
iteration on ``S^8`` with an ``eigh`` fall-back, as ``blend_quaternions``),
and optionally the covariance ``Σ_k h_k (A_k S_k A_kᵀ + d_k d_kᵀ)``.
No reductions across queries, so results do not depend on the thread count.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ._em_numba import LOG_2PI

_SERIAL = {"cache": True, "fastmath": False, "error_model": "numpy", "nogil": True}
_PARALLEL = {**_SERIAL, "parallel": True}
QUERY_BLOCK = 64


@njit(**_SERIAL)
def _rotvec(rw, rx, ry, rz, out, t):
    """``2 log(sign(w) r)`` into ``out[t:t+3]`` (atan(|v|/|w|) form of ``rotvec_into``)."""
    vn = math.sqrt(rx * rx + ry * ry + rz * rz)
    sw = rw if rw != 0.0 else (rx if rx != 0.0 else (ry if ry != 0.0 else rz))  # w = ±0
    s = math.copysign(2.0 * math.atan(vn / abs(rw)) / max(vn, 1e-300), sw)
    out[t] = rx * s
    out[t + 1] = ry * s
    out[t + 2] = rz * s


#: Power steps on S^8 tried after the first four when the residual is still above 1e-12
#: (the numpy path goes to eigh at once; both are eigenvectors to that residual).
EXTRA_POWER_STEPS = 32


@njit(**_SERIAL)
def _residual(S, v, tmp):
    """``|S v - (vᵀ S v) v|²`` for a unit ``v``."""
    vsv = 0.0
    for i in range(4):
        s = 0.0
        for j in range(4):
            s += S[i, j] * v[j]
        tmp[i] = s
        vsv += v[i] * s
    res = 0.0
    for i in range(4):
        r = tmp[i] - vsv * v[i]
        res += r * r
    return res


@njit(**_SERIAL)
def _markley(S, v, P, Q, tmp):
    """Top eigenvector of the 4x4 scatter ``S`` from the start ``v`` (in place), canonical."""
    for i in range(4):  # P = S^8 by three squarings
        for j in range(4):
            P[i, j] = S[i, j]
    for _ in range(3):
        for i in range(4):
            for j in range(4):
                s = 0.0
                for c in range(4):
                    s += P[i, c] * P[c, j]
                Q[i, j] = s
        for i in range(4):
            for j in range(4):
                P[i, j] = Q[i, j]
    for _ in range(4):
        for i in range(4):
            s = 0.0
            for j in range(4):
                s += P[i, j] * v[j]
            tmp[i] = s
        norm = math.sqrt(tmp[0] ** 2 + tmp[1] ** 2 + tmp[2] ** 2 + tmp[3] ** 2)
        for i in range(4):
            v[i] = tmp[i] / norm
    res = _residual(S, v, tmp)
    for _ in range(EXTRA_POWER_STEPS):  # close top eigenvalues: more steps before eigh
        if res <= 1e-24:
            break
        for i in range(4):
            s = 0.0
            for j in range(4):
                s += P[i, j] * v[j]
            tmp[i] = s
        norm = math.sqrt(tmp[0] ** 2 + tmp[1] ** 2 + tmp[2] ** 2 + tmp[3] ** 2)
        for i in range(4):
            v[i] = tmp[i] / norm
        res = _residual(S, v, tmp)
    if not res <= 1e-24:  # |S v - (vᵀ S v) v| > 1e-12 still (or NaN): eigh
        _, vectors = np.linalg.eigh(S)
        for i in range(4):
            v[i] = vectors[i, 3]
    lead = v[0]
    if lead == 0.0:
        for i in range(4):
            if v[i] != 0.0:
                lead = v[i]
                break
    if lead < 0.0:
        for i in range(4):
            v[i] = -v[i]


@njit(**_SERIAL)
def _one_query(m, X, in_kinds, in_aoff, in_toff, in_dims, means_in, prec, log_det, log_pi,
               gain, out_kinds, out_aoff, out_toff, out_dims, means_out, cond_cov, want_cov,
               z, logp, U, Y, d, A, SA, S4, v4, P4, Q4, t4, mean, cov, resp, log_density):
    K = means_in.shape[0]
    t_in = prec.shape[1]
    t_out = gain.shape[1]
    # 1. input tangent vectors and log densities
    for k in range(K):
        for v in range(in_kinds.shape[0]):
            a = in_aoff[v]
            t = in_toff[v]
            if in_kinds[v] == 1:
                qw, qx, qy, qz = X[m, a], X[m, a + 1], X[m, a + 2], X[m, a + 3]
                mw, mx, my, mz = means_in[k, a], means_in[k, a + 1], means_in[k, a + 2], \
                    means_in[k, a + 3]
                _rotvec(qw * mw + qx * mx + qy * my + qz * mz,
                        -qw * mx + qx * mw - qy * mz + qz * my,
                        -qw * my + qx * mz + qy * mw - qz * mx,
                        -qw * mz - qx * my + qy * mx + qz * mw, z[k], t)
            else:
                for i in range(in_dims[v]):
                    z[k, t + i] = X[m, a + i] - means_in[k, a + i]
        maha = 0.0
        for i in range(t_in):
            y = 0.0
            for j in range(i + 1):
                y += prec[k, j, i] * z[k, j]
            maha += y * y
        logp[k] = ((maha + t_in * LOG_2PI) * -0.5 + log_det[k]) + log_pi[k]
    # 2. responsibilities
    top = -np.inf
    for k in range(K):
        top = max(top, logp[k])
    if not math.isfinite(top):
        top = 0.0
    total = 0.0
    for k in range(K):
        logp[k] = math.exp(logp[k] - top)
        total += logp[k]
    for k in range(K):
        logp[k] /= total
        resp[m, k] = logp[k]
    log_density[m] = math.log(total) + top
    # 3. conditional tangent means and component predictions
    for k in range(K):
        for o in range(t_out):
            s = 0.0
            for i in range(t_in):
                s += gain[k, o, i] * z[k, i]
            U[k, o] = s
        for v in range(out_kinds.shape[0]):
            a = out_aoff[v]
            t = out_toff[v]
            if out_kinds[v] == 1:  # y = exp(u / 2) ⊗ mu
                ux, uy, uz = U[k, t], U[k, t + 1], U[k, t + 2]
                half = 0.5 * math.sqrt(ux * ux + uy * uy + uz * uz)
                ew = math.cos(half)
                sinc = 0.5 * (math.sin(half) / half if half > 0.0 else 1.0)
                ex, ey, ez = ux * sinc, uy * sinc, uz * sinc
                mw, mx, my, mz = means_out[k, a], means_out[k, a + 1], means_out[k, a + 2], \
                    means_out[k, a + 3]
                Y[k, a] = ew * mw - ex * mx - ey * my - ez * mz
                Y[k, a + 1] = ew * mx + ex * mw + ey * mz - ez * my
                Y[k, a + 2] = ew * my - ex * mz + ey * mw + ez * mx
                Y[k, a + 3] = ew * mz + ex * my - ey * mx + ez * mw
            else:
                for i in range(out_dims[v]):
                    Y[k, a + i] = means_out[k, a + i] + U[k, t + i]
    # 4. blends
    for v in range(out_kinds.shape[0]):
        a = out_aoff[v]
        if out_kinds[v] == 1:
            best = 0
            for k in range(K):
                if logp[k] > logp[best]:
                    best = k
            for i in range(4):
                v4[i] = 0.0
                for j in range(4):
                    S4[i, j] = 0.0
            for k in range(K):
                h = logp[k]
                dot = 0.0
                for i in range(4):
                    dot += Y[k, a + i] * Y[best, a + i]
                sh = -h if dot < 0.0 else h
                for i in range(4):
                    v4[i] += sh * Y[k, a + i]
                    for j in range(4):
                        S4[i, j] += h * Y[k, a + i] * Y[k, a + j]
            _markley(S4, v4, P4, Q4, t4)
            for i in range(4):
                mean[m, a + i] = v4[i]
        else:
            for i in range(out_dims[v]):
                s = 0.0
                for k in range(K):
                    s += logp[k] * Y[k, a + i]
                mean[m, a + i] = s
    if not want_cov:
        return
    # 5. covariance at the blend
    for i in range(t_out):
        for j in range(t_out):
            cov[m, i, j] = 0.0
    for k in range(K):
        for i in range(t_out):
            for j in range(t_out):
                A[i, j] = 0.0
        for v in range(out_kinds.shape[0]):
            a = out_aoff[v]
            t = out_toff[v]
            if out_kinds[v] == 1:  # rel = y_k ⊗ conj(blend)
                bw, bx, by, bz = mean[m, a], mean[m, a + 1], mean[m, a + 2], mean[m, a + 3]
                qw, qx, qy, qz = Y[k, a], Y[k, a + 1], Y[k, a + 2], Y[k, a + 3]
                rw = qw * bw + qx * bx + qy * by + qz * bz
                rx = -qw * bx + qx * bw - qy * bz + qz * by
                ry = -qw * by + qx * bz + qy * bw - qz * bx
                rz = -qw * bz - qx * by + qy * bx + qz * bw
                _rotvec(rw, rx, ry, rz, d, t)
                aw = abs(rw)
                f = 1.0 / (1.0 + aw)
                sg = math.copysign(1.0, rw if rw != 0.0 else (
                    rx if rx != 0.0 else (ry if ry != 0.0 else rz)))
                u0, u1, u2 = rx * sg, ry * sg, rz * sg
                # |w| I + u uᵀ / (1 + |w|) - [u]x
                A[t, t] = u0 * (u0 * f) + aw
                A[t + 1, t + 1] = u1 * (u1 * f) + aw
                A[t + 2, t + 2] = u2 * (u2 * f) + aw
                p01, p12, p20 = u0 * (u1 * f), u1 * (u2 * f), u2 * (u0 * f)
                A[t, t + 1] = p01 + u2
                A[t + 1, t] = p01 - u2
                A[t + 1, t + 2] = p12 + u0
                A[t + 2, t + 1] = p12 - u0
                A[t + 2, t] = p20 + u1
                A[t, t + 2] = p20 - u1
            else:
                for i in range(out_dims[v]):
                    d[t + i] = Y[k, a + i] - mean[m, a + i]
                    A[t + i, t + i] = 1.0
        h = logp[k]
        for i in range(t_out):  # SA = S_k Aᵀ
            for j in range(t_out):
                s = 0.0
                for c in range(t_out):
                    s += cond_cov[k, i, c] * A[j, c]
                SA[i, j] = s
        for i in range(t_out):
            for j in range(t_out):
                s = 0.0
                for c in range(t_out):
                    s += A[i, c] * SA[c, j]
                cov[m, i, j] += h * s + (d[i] * h) * d[j]


@njit(**_PARALLEL)
def regress_batch(X, in_kinds, in_aoff, in_toff, in_dims, means_in, prec, log_det, log_pi,
                  gain, out_kinds, out_aoff, out_toff, out_dims, means_out, cond_cov, want_cov,
                  mean, cov, resp, log_density):
    """All queries ``X (M, a_in)``; writes ``mean (M, a_out)``, ``cov (M, t, t)`` (when
    ``want_cov``), ``resp (M, K)`` and ``log_density (M,)``."""
    M = X.shape[0]
    K, t_in = prec.shape[0], prec.shape[1]
    t_out, a_out = gain.shape[1], means_out.shape[1]
    nblk = (M + QUERY_BLOCK - 1) // QUERY_BLOCK
    for blk in prange(nblk):
        z, logp = np.empty((K, t_in)), np.empty(K)
        U, Y = np.empty((K, t_out)), np.empty((K, a_out))
        d, A, SA = np.empty(t_out), np.empty((t_out, t_out)), np.empty((t_out, t_out))
        S4, v4, P4, Q4, t4 = (np.empty((4, 4)), np.empty(4), np.empty((4, 4)),
                              np.empty((4, 4)), np.empty(4))
        for m in range(blk * QUERY_BLOCK, min(M, (blk + 1) * QUERY_BLOCK)):
            _one_query(m, X, in_kinds, in_aoff, in_toff, in_dims, means_in, prec, log_det,
                       log_pi, gain, out_kinds, out_aoff, out_toff, out_dims, means_out,
                       cond_cov, want_cov, z, logp, U, Y, d, A, SA, S4, v4, P4, Q4, t4,
                       mean, cov, resp, log_density)


@njit(**_SERIAL)
def regress_few(X, in_kinds, in_aoff, in_toff, in_dims, means_in, prec, log_det, log_pi,
                gain, out_kinds, out_aoff, out_toff, out_dims, means_out, cond_cov, want_cov,
                mean, cov, resp, log_density):
    """``regress_batch`` without the thread start-up (a handful of queries)."""
    K, t_in = prec.shape[0], prec.shape[1]
    t_out, a_out = gain.shape[1], means_out.shape[1]
    z, logp = np.empty((K, t_in)), np.empty(K)
    U, Y = np.empty((K, t_out)), np.empty((K, a_out))
    d, A, SA = np.empty(t_out), np.empty((t_out, t_out)), np.empty((t_out, t_out))
    S4, v4, P4, Q4, t4 = (np.empty((4, 4)), np.empty(4), np.empty((4, 4)), np.empty((4, 4)),
                          np.empty(4))
    for m in range(X.shape[0]):
        _one_query(m, X, in_kinds, in_aoff, in_toff, in_dims, means_in, prec, log_det, log_pi,
                   gain, out_kinds, out_aoff, out_toff, out_dims, means_out, cond_cov,
                   want_cov, z, logp, U, Y, d, A, SA, S4, v4, P4, Q4, t4, mean, cov, resp,
                   log_density)
