"""Degenerate but valid data: every case must be accepted with finite output.

K close to N, data on a line, identical orientations, identical rows, q and -q mixed,
rotations 180 degrees apart, positions at scales 1e-12 and 1e12. Each case fits, then
scores, predicts, samples, regresses and round-trips through a model file, and checks
that flipping the sign of every quaternion changes no score.
"""

from __future__ import annotations

import io
import warnings

import numpy as np
import pytest
from fuzzlib import assert_unit, classify

import qgmm
from qgmm import QGMM, Space
from qgmm import quaternion as Q

POSE = Space(position=3, orientation="quaternion")
N = 30


def _dataset(kind: str, seed: int) -> np.ndarray:
    rng = np.random.default_rng([7, seed])
    pos = rng.normal(size=(N, 3))
    q = Q.exp_map(Q.random(1, rng), 0.2 * rng.normal(size=(N, 3)))
    if kind == "line":
        pos = np.outer(np.linspace(0, 1, N), rng.normal(size=3))
        q = np.repeat(q[:1], N, axis=0)
    elif kind == "identical_orientations":
        q = np.repeat(q[:1], N, axis=0)
    elif kind == "identical_rows":
        pos, q = np.repeat(pos[:1], N, axis=0), np.repeat(q[:1], N, axis=0)
    elif kind == "sign_mixed":
        q = q * np.where(rng.random(N) < 0.5, -1.0, 1.0)[:, None]
    elif kind == "half_turn_apart":
        flip = Q.from_rotvec(np.array([np.pi, 0.0, 0.0]))
        q[N // 2:] = Q.multiply(flip, q[N // 2:])
    elif kind == "exact_half_turns":  # w = 0 exactly: the sign-flip boundary
        q = np.zeros((N, 4))
        q[:, 1] = 1.0
        q[::3] = [0.0, 0.0, 1.0, 0.0]
    elif kind == "tiny_scale":
        pos = pos * 1e-12
    elif kind == "huge_scale":
        pos = pos * 1e12
    elif kind == "mixed_scales":
        pos[:, 0] *= 1e12
        pos[:, 1] *= 1e-12
    elif kind == "full_turn":
        angles = np.linspace(0, 2 * np.pi, N, endpoint=False)
        q = Q.from_rotvec(np.outer(angles, [0.0, 0.0, 1.0]))
    elif kind == "two_points":
        pos = np.where(np.arange(N)[:, None] % 2 == 0, 0.0, 1.0) * np.ones((N, 3))
        q = np.repeat(q[:1], N, axis=0)
    return np.column_stack([pos, q])


KINDS = ["line", "identical_orientations", "identical_rows", "sign_mixed", "half_turn_apart",
         "exact_half_turns", "tiny_scale", "huge_scale", "mixed_scales", "full_turn",
         "two_points", "plain"]


def _exercise(X: np.ndarray, K: int, ctype: str, reg: float, seed: int):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # regularisation / convergence notes
        model = QGMM(POSE, K, covariance_type=ctype, reg_covar=reg, random_state=seed,
                     max_iter=60).fit(X)
        scores = model.score_samples(X)
        flipped = X.copy()
        flipped[:, 3:] *= -1.0
        np.testing.assert_allclose(model.score_samples(flipped), scores, rtol=1e-9, atol=1e-6)
        proba = model.predict_proba(X)
        assert np.allclose(proba.sum(axis=1), 1.0)
        S, _ = model.sample(20, random_state=seed)
        assert_unit(S[:, 3:], "sample")
        pred = model.regress({"position": X[:5, :3]}, "orientation")
        buf = io.StringIO()
        model.save(buf)
        again = qgmm.load(buf.getvalue().encode())
        np.testing.assert_array_equal(again.score_samples(X), scores)
    return model, scores, proba, S, pred


def _cases():
    out = []
    for kind in KINDS:
        for K in (1, 3, N - 1, N):
            for ctype in ("full", "diag"):
                for reg in (1e-6, 0.0):
                    long = K >= N - 1 or reg == 0.0 or ctype == "diag"
                    if kind in ("identical_rows", "two_points") and K == 3 and ctype == "full":
                        long = False  # more components than distinct points: in the default run
                    marks = [pytest.mark.fuzz_long] if long else []
                    out.append(pytest.param(kind, K, ctype, reg,
                                            id=f"{kind}-K{K}-{ctype}-reg{reg:g}", marks=marks))
    return out


@pytest.mark.parametrize("kind,K,ctype,reg", _cases())
def test_degenerate_data_is_accepted(kind, K, ctype, reg):
    X = _dataset(kind, 0)
    outcome = classify(lambda: _exercise(X, K, ctype, reg, 0), [],
                       what=f"{kind} K={K} {ctype} reg={reg}", timeout=60)
    assert outcome == "accepted"


@pytest.mark.parametrize("kind", ["huge_scale", "tiny_scale", "half_turn_apart", "sign_mixed"])
def test_degenerate_regression_recovers_the_mean(kind):
    """A check with a known answer: a single-component fit of data with one constant
    orientation regresses exactly that orientation everywhere."""
    X = _dataset(kind, 1)
    if kind in ("half_turn_apart", "sign_mixed"):
        X[:, 3:] = np.where(np.arange(N)[:, None] % 2 == 0, 1.0, -1.0) * Q.from_rotvec(
            np.array([0.3, 0.0, 0.0]))
    else:
        X[:, 3:] = Q.from_rotvec(np.array([0.3, 0.0, 0.0]))
    model = QGMM(POSE, 1, random_state=0).fit(X)
    pred = model.regress({"position": X[:4, :3]}, "orientation")
    np.testing.assert_allclose(pred.mean, np.repeat(Q.canonical(Q.from_rotvec(
        np.array([0.3, 0.0, 0.0])))[None], 4, axis=0), atol=1e-9)
