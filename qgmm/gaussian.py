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


#: Smallest variance regularisation gives a degenerate covariance (one of zeros, say):
#: squared Mahalanobis distances of unit-scale offsets stay far from overflow (1e110),
#: where a denormal floor made densities, regression gains and samples inf or NaN.
VARIANCE_FLOOR = 1e-110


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
        return 1.0 / np.sqrt(regularized_covariances(covariances, "diag", stacklevel=4))
    try:  # the common case in one batched LAPACK call per step
        lower = np.linalg.cholesky(covariances)
        return np.swapaxes(np.linalg.inv(lower), 1, 2)
    except np.linalg.LinAlgError:
        pass
    out = np.empty_like(covariances)
    for k in range(covariances.shape[0]):
        out[k] = _precision_cholesky_one(covariances[k], k)[0]
    return out


def regularized_covariances(covariances: Array, covariance_type: str, stacklevel: int = 3
                            ) -> Array:
    """The covariances that :func:`precision_cholesky` factorises: unchanged when they are
    positive definite, else with its variance floor or diagonal loading (and warning).

    ``precision_cholesky`` of the result needs no more regularisation and gives
    bit-identical factors, so a fit can store the covariance its densities use.
    """
    if covariance_type == "diag":
        var = np.array(covariances, dtype=np.float64)
        floor = np.finfo(float).tiny
        if np.any(var <= floor):
            warnings.warn("non-positive variances were raised to a small floor",
                          RegularizationWarning, stacklevel=stacklevel)
            var = np.maximum(var, np.maximum(1e-12 * var.max(axis=1, keepdims=True),
                                             VARIANCE_FLOOR))
        return var
    try:
        np.linalg.cholesky(covariances)
        return covariances
    except np.linalg.LinAlgError:
        pass
    out = np.array(covariances, dtype=np.float64)
    D = out.shape[-1]
    for k in range(out.shape[0]):
        jitter = _precision_cholesky_one(out[k], k)[1]
        if jitter:
            out[k] = out[k] + jitter * np.eye(D)
    return out


def _precision_cholesky_one(cov: Array, k: int) -> tuple[Array, float]:
    D = cov.shape[0]
    jitter = 0.0
    base = max(float(np.trace(cov)) / D * 1e-10, VARIANCE_FLOOR)
    for _ in range(30):
        try:
            lower = np.linalg.cholesky(cov + jitter * np.eye(D))
            if jitter:
                warnings.warn(
                    f"component {k}: covariance was not positive definite; added {jitter:.3g} "
                    "to its diagonal (raise reg_covar to avoid this)",
                    RegularizationWarning, stacklevel=4)
            return scipy.linalg.solve_triangular(lower, np.eye(D), lower=True).T, jitter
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
    with np.errstate(over="ignore", invalid="ignore"):
        if covariance_type == "diag":
            Y = Z * prec_chol[:, :, None]
        else:
            Y = np.matmul(np.swapaxes(prec_chol, 1, 2), Z)  # U_kᵀ z
        Y *= Y
        maha = np.sum(Y, axis=1)
    maha += D * LOG_2PI
    maha *= -0.5
    maha += log_det[:, None]
    finite = np.isfinite(maha)
    if finite.all():
        return maha
    maha[np.isnan(maha)] = -np.inf  # inf - inf inside the product: overflow, i.e. very far
    far = ~finite.any(axis=0)
    if far.any():
        _floor_far_columns(maha, Z, prec_chol, covariance_type, np.flatnonzero(far))
    return maha


#: Log density given to a sample whose Mahalanobis distance to every component
#: overflows float64 (log density below about -9e307): the nearest component
#: gets this value (so it takes the whole responsibility), the others -inf.
FAR_LOG_DENSITY = -0.5 * float(np.finfo(np.float64).max)


def _floor_far_columns(out: Array, Z: Array, prec_chol: Array, covariance_type: str,
                       cols: NDArray[np.intp]) -> None:
    """Columns ``cols`` of ``out (K, n)`` overflowed for every component: find the nearest
    component (smallest Mahalanobis distance, computed in scaled arithmetic) of each."""
    Zc = Z[:, :, cols]  # (K, D, m)
    scale = np.max(np.abs(Zc), axis=1, keepdims=True)  # (K, 1, m), > 0 since it overflowed
    scale = np.where(scale > 0, scale, 1.0)
    Zs = Zc / scale
    if covariance_type == "diag":
        Y = Zs * prec_chol[:, :, None]
    else:
        Y = np.matmul(np.swapaxes(prec_chol, 1, 2), Zs)
    with np.errstate(over="ignore", divide="ignore"):
        ymax = np.max(np.abs(Y), axis=1)  # (K, m)
        ysafe = np.where(ymax > 0, ymax, 1.0)
        # log maha = 2 log scale + 2 log ymax + log |Y / ymax|²
        log_maha = 2.0 * (np.log(scale[:, 0, :]) + np.log(ysafe)) + np.log(
            np.sum((Y / ysafe[:, None, :]) ** 2, axis=1))
    log_maha = np.where(np.isfinite(log_maha), log_maha, np.inf)
    nearest = np.argmin(log_maha, axis=0)
    out[:, cols] = -np.inf
    out[nearest, cols] = FAR_LOG_DENSITY


def normalize_log_in_place(log_p: Array) -> Array:
    """Turn ``(K, n)`` log joint values into responsibilities in place; return
    the ``(n,)`` log-sum-exp (log-likelihood of each sample)."""
    top = np.max(log_p, axis=0)
    if np.isnan(top).any():
        raise ValueError("log densities are NaN: the model's parameters are not finite")
    top = np.where(np.isfinite(top), top, 0.0)
    log_p -= top
    np.exp(log_p, out=log_p)
    total = np.sum(log_p, axis=0)
    log_p /= total
    with np.errstate(divide="ignore"):
        return np.log(total) + top
