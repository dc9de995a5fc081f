"""The EM kernel's batched charts agree with the reference algebra, edge cases included."""

import numpy as np

from qgmm import Space
from qgmm import quaternion as Q
from qgmm.tangent import Charts, exp_at, log_from


def test_charts_equal_log_map_including_edge_cases():
    rng = np.random.default_rng(0)
    space = Space(p=2, orientation="quaternion")
    means = np.column_stack([rng.normal(size=(4, 2)), Q.random(4, rng)])
    q = Q.random(50, rng)
    mu0 = means[0, 2:]
    edge = np.array([
        mu0, -mu0,  # the mean itself, both signs
        Q.exp_map(mu0, [1e-12, 0, 0]),  # a hair away
        Q.exp_map(mu0, [0, 0, np.pi]),  # a half turn: on the cut locus
        Q.exp_map(mu0, [0, np.pi - 1e-9, 0]),
    ])
    q = np.vstack([q, edge])
    X = np.column_stack([rng.normal(size=(len(q), 2)), q])
    Z = Charts(space, means).tangent(np.ascontiguousarray(X.T))  # (K, t, n)
    for k in range(4):
        ref_rot = Q.log_map(means[k, 2:], q)
        got = Z[k, 2:].T
        # at a half turn +-pi about the same axis are the same rotation
        same = np.allclose(got[-3], ref_rot[-3]) or np.allclose(got[-3], -ref_rot[-3])
        assert same
        keep = np.ones(len(q), bool)
        keep[-3] = False
        assert np.allclose(got[keep], ref_rot[keep], atol=1e-13, rtol=1e-12)
        assert np.allclose(Z[k, :2].T, X[:, :2] - means[k, :2])
    assert np.array_equal(Z[0, 2:, -5], np.zeros(3)) or np.abs(Z[0, 2:, -5]).max() < 1e-15
    # a 1e-12 rad rotation keeps its digits to the rounding of the product (arccos would
    # lose half of them: an error of ~1e-8)
    assert np.abs(Z[0, 2:, -3] - np.array([1e-12, 0, 0])).max() < 1e-15


def test_exp_at_inverts_log_from():
    rng = np.random.default_rng(1)
    space = Space(t=1, a="quaternion", b="quaternion")
    base = np.column_stack([rng.normal(size=(20, 1)), Q.random(20, rng), Q.random(20, rng)])
    rot = rng.normal(size=(20, 2, 3))
    rot *= rng.uniform(0, 3.1, size=(20, 2, 1)) / np.linalg.norm(rot, axis=2, keepdims=True)
    d = np.column_stack([rng.normal(size=(20, 1)), rot.reshape(20, 6)])  # angles below pi
    moved = exp_at(space, base, d)
    assert np.allclose(log_from(space, base, moved), d, atol=1e-12)
