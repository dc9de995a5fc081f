"""Helpers for the core tests: models with given parameters."""

import numpy as np

from qgmm import QGMM


def make_model(space, weights, means, covariances, covariance_type="full"):
    """A fitted-looking QGMM with the given parameters (for sampling and references)."""
    return QGMM.from_parameters(space, weights, means, covariances, covariance_type,
                                random_state=0)


def random_spd(rng, d, scale):
    A = rng.normal(size=(d, d))
    S = A @ A.T / d + 0.3 * np.eye(d)
    return S * scale
