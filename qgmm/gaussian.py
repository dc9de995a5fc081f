"""Zero-mean Gaussians in tangent coordinates: Cholesky factors and log densities.

Covariances come in two layouts, as in scikit-learn: ``"full"`` ``(K, D, D)``
and ``"diag"`` ``(K, D)`` (the variances). We never form inverses: densities
use the *precision Cholesky factor* ``U`` (upper triangular, ``U Uᵀ = Σ⁻¹``),
so that ``|U ᵀz|² = zᵀ Σ⁻¹ z`` and ``log det Σ = -2 Σ log diag U``.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

Array = NDArray[np.float64]

LOG_2PI = float(np.log(2.0 * np.pi))
COVARIANCE_TYPES = ("full", "diag")


class RegularizationWarning(UserWarning):
    """A covariance was not positive definite and was regularised further."""


def as_full(covariances: Array, covariance_type: str) -> Array:
    """``(K, D, D)`` covariance matrices from either layout."""
    if covariance_type == "diag":
        K, D = covariances.shape
        full = np.zeros((K, D, D))
        full[:, np.arange(D), np.arange(D)] = covariances
        return full
    return covariances


def precision_cholesky(covariances: Array, covariance_type: str) -> Array:
    """Precision Cholesky factors: ``(K, D, D)`` upper triangular, or ``(K, D)`` for diag.

    A covariance that is not numerically positive definite gets extra
    diagonal loading (10x steps from ``1e-10 * trace / D``) with a warning,
    instead of failing: data on a lower-dimensional set (rotation about one
    axis only, duplicated samples) is common in robotics.
    """
    if covariance_type == "diag":
        var = np.array(covariances, dtype=np.float64)
        floor = np.finfo(float).tiny
        if np.any(var <= floor):
            warnings.warn("non-positive variances were raised to a small floor",
                          RegularizationWarning, stacklevel=3)
            var = np.maximum(var, np.maximum(1e-12 * var.max(axis=1, keepdims=True), 1e-300))
        return 1.0 / np.sqrt(var)
    try:  # the common case in one batched LAPACK call per step
        lower = np.linalg.cholesky(covariances)
        return np.swapaxes(np.linalg.inv(lower), 1, 2)
    except np.linalg.LinAlgError:
        pass
    out = np.empty_like(covariances)
    for k in range(covariances.shape[0]):
        out[k] = _precision_cholesky_one(covariances[k], k)
    return out


def _precision_cholesky_one(cov: Array, k: int) -> Array:
    D = cov.shape[0]
    jitter = 0.0
    base = max(float(np.trace(cov)) / D, 1e-300) * 1e-10
    for _ in range(30):
        try:
            lower = np.linalg.cholesky(cov + jitter * np.eye(D))
            if jitter:
                warnings.warn(
                    f"component {k}: covariance was not positive definite; added {jitter:.3g} "
                    "to its diagonal (raise reg_covar to avoid this)",
                    RegularizationWarning, stacklevel=4)
            return scipy.linalg.solve_triangular(lower, np.eye(D), lower=True).T
        except np.linalg.LinAlgError:
            jitter = base if jitter == 0.0 else jitter * 10.0
    raise ValueError(f"component {k}: covariance could not be made positive definite")


def log_det_precision(prec_chol: Array, covariance_type: str) -> Array:
    """``(K,)`` values of ``sum log diag U = -0.5 log det Σ``."""
    if covariance_type == "diag":
        return np.sum(np.log(prec_chol), axis=1)
    return np.sum(np.log(np.diagonal(prec_chol, axis1=1, axis2=2)), axis=1)


def log_density_stack(Z: Array, prec_chol: Array, covariance_type: str, log_det: Array) -> Array:
    """Log densities ``(K, n)`` of component-major tangent vectors ``Z (K, D, n)``."""
    D = Z.shape[1]
    if covariance_type == "diag":
        Y = Z * prec_chol[:, :, None]
    else:
        Y = np.matmul(np.swapaxes(prec_chol, 1, 2), Z)  # U_kᵀ z
    Y *= Y
    maha = np.sum(Y, axis=1)
    maha += D * LOG_2PI
    maha *= -0.5
    maha += log_det[:, None]
    return maha


def normalize_log_in_place(log_p: Array) -> Array:
    """Turn ``(K, n)`` log joint values into responsibilities in place; return
    the ``(n,)`` log-sum-exp (log-likelihood of each sample)."""
    top = np.max(log_p, axis=0)
    top = np.where(np.isfinite(top), top, 0.0)
    log_p -= top
    np.exp(log_p, out=log_p)
    total = np.sum(log_p, axis=0)
    log_p /= total
    with np.errstate(divide="ignore"):
        return np.log(total) + top
