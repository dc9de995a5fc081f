"""Tangent-space charts of a ``Space``: samples <-> tangent vectors at component means.

The joint tangent vector of sample ``x`` at a mean ``m`` is, variable by
variable, ``e - m_e`` for Euclidean variables and ``log_map(m_q, q)`` (the
world-frame rotation vector, radians) for quaternion variables.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from . import quaternion as quat
from .space import Space

Array = NDArray[np.float64]


def log_at_means(space: Space, means: Array, X: Array, names: Sequence[str] | None = None) -> Array:
    """Tangent vectors of every sample at every mean, laid out for batched matmul.

    Parameters
    ----------
    space : the full Space the columns refer to.
    means : (K, a) means with the ambient columns of ``names`` side by side.
    X : (n, a) samples with the same columns.
    names : variables covered by the columns (default: all of ``space``).

    Returns
    -------
    (K, n, t) array: ``out[k, i]`` is the tangent vector of ``X[i]`` at
    ``means[k]``; ``t`` is the tangent width of ``names``.
    """
    names = space.names if names is None else tuple(names)
    K, n = means.shape[0], X.shape[0]
    width = sum(3 if space.is_quaternion(v) else space.dim(v) for v in names)
    out = np.empty((K, n, width))
    a = t = 0
    for v in names:
        d = space.dim(v)
        if space.is_quaternion(v):
            # q ⊗ conj(mu_k) for all pairs is one matmul: q @ W(conj(mu_k))^T.
            right = quat.right_matrix(quat.conjugate(means[:, a:a + 4]))  # (K, 4, 4)
            rel = np.matmul(X[None, :, a:a + 4], np.swapaxes(right, 1, 2))  # (K, n, 4)
            out[:, :, t:t + 3] = quat.to_rotvec(rel)
            a, t = a + 4, t + 3
        else:
            np.subtract(X[None, :, a:a + d], means[:, None, a:a + d], out=out[:, :, t:t + d])
            a, t = a + d, t + d
    return out


def exp_at(space: Space, base: Array, Z: Array, names: Sequence[str] | None = None) -> Array:
    """Points reached from ``base`` by tangent vectors ``Z`` (broadcast over leading axes).

    ``base`` (..., a) ambient points, ``Z`` (..., t) tangent vectors; returns
    (..., a) with canonical quaternions.
    """
    names = space.names if names is None else tuple(names)
    lead = np.broadcast_shapes(base.shape[:-1], Z.shape[:-1])
    out = np.empty((*lead, base.shape[-1]))
    a = t = 0
    for v in names:
        d = space.dim(v)
        if space.is_quaternion(v):
            out[..., a:a + 4] = quat.exp_map(base[..., a:a + 4], Z[..., t:t + 3])
            a, t = a + 4, t + 3
        else:
            out[..., a:a + d] = base[..., a:a + d] + Z[..., t:t + d]
            a, t = a + d, t + d
    return out


def log_from(space: Space, base: Array, X: Array, names: Sequence[str] | None = None) -> Array:
    """Tangent vectors of ``X`` at ``base`` (both (..., a), broadcast); returns (..., t)."""
    names = space.names if names is None else tuple(names)
    lead = np.broadcast_shapes(base.shape[:-1], X.shape[:-1])
    width = sum(3 if space.is_quaternion(v) else space.dim(v) for v in names)
    out = np.empty((*lead, width))
    a = t = 0
    for v in names:
        d = space.dim(v)
        if space.is_quaternion(v):
            out[..., t:t + 3] = quat.log_map(base[..., a:a + 4], X[..., a:a + 4])
            a, t = a + 4, t + 3
        else:
            out[..., t:t + d] = X[..., a:a + d] - base[..., a:a + d]
            a, t = a + d, t + d
    return out
