"""Helpers for the core tests: models with given parameters."""

import numpy as np

from qgmm import QGMM, gaussian


def make_model(space, weights, means, covariances, covariance_type="full"):
    """A fitted-looking QGMM with the given parameters (for sampling and references)."""
    model = QGMM(space, len(weights), covariance_type=covariance_type, random_state=0)
    model.weights_ = np.asarray(weights, float)
    model.means_ = np.asarray(means, float)
    model.covariances_ = np.asarray(covariances, float)
    model.precisions_cholesky_ = gaussian.precision_cholesky(model.covariances_, covariance_type)
    return model


def random_spd(rng, d, scale):
    A = rng.normal(size=(d, d))
    S = A @ A.T / d + 0.3 * np.eye(d)
    return S * scale
