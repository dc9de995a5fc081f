"""Numba GMR kernel against the numpy path: means, covariances, responsibilities, densities."""

import numpy as np
import pytest
from known_models import make_model, random_spd

import qgmm
from qgmm import Space, kernels
from qgmm import quaternion as Q

pytest.importorskip("numba", reason="numba kernels need the optional extra qgmm[fast]")

TOL = 1e-10


@pytest.fixture(scope="module", autouse=True)
def _warm():
    kernels.warm_up()


def _both(model, inputs, output, covariance=True):
    out = {}
    for backend in ("numpy", "numba"):
        with qgmm.set_backend(backend):
            out[backend] = model.regress(inputs, output, covariance=covariance)
    return out["numpy"], out["numba"]


def _assert_same(a, b):
    np.testing.assert_allclose(b.mean, a.mean, rtol=0, atol=TOL)
    np.testing.assert_allclose(b.responsibilities, a.responsibilities, rtol=0, atol=TOL)
    np.testing.assert_allclose(b.log_density, a.log_density, rtol=TOL, atol=TOL)
    if a.covariance is None:
        assert b.covariance is None
    else:
        np.testing.assert_allclose(b.covariance, a.covariance, rtol=0, atol=TOL)


def _model(space, K, seed):
    rng = np.random.default_rng(seed)
    D, means = space.tangent_dim, []
    for _ in range(K):
        parts = []
        for name in space.names:
            if space.is_quaternion(name):
                parts.append(Q.random(1, rng)[0])
            else:
                parts.append(rng.normal(scale=0.5, size=space.dim(name)))
        means.append(np.concatenate(parts))
    covs = np.stack([random_spd(rng, D, 0.05) for _ in range(K)])
    return make_model(space, rng.dirichlet(np.ones(K)), np.array(means), covs)


@pytest.mark.parametrize("covariance", [True, False])
def test_pose_regression_both_directions_equal_the_numpy_path(pose_truth, covariance):
    rng = np.random.default_rng(0)
    X, _ = pose_truth.sample(300, random_state=1)
    X[::2, 3:] *= -1  # q and -q
    P = np.vstack([X[:, :3], rng.normal(size=(20, 3))])  # and positions away from the data
    _assert_same(*_both(pose_truth, {"position": P}, "orientation", covariance))
    _assert_same(*_both(pose_truth, {"orientation": X[:, 3:]}, "position", covariance))
    # one unbatched query (the serial kernel)
    a, b = _both(pose_truth, {"position": P[0]}, "orientation", covariance)
    assert b.mean.shape == (4,) and b.responsibilities.shape == (3,)
    _assert_same(a, b)


def test_mixed_inputs_and_several_outputs_equal_the_numpy_path():
    space = Space(t=1, q1="quaternion", p=2, q2="quaternion")
    model = _model(space, 5, seed=2)
    rng = np.random.default_rng(3)
    n = 257
    inputs = {"q1": Q.random(n, rng), "t": rng.normal(size=n)}
    _assert_same(*_both(model, inputs, ["q2", "p"]))
    _assert_same(*_both(model, inputs, ["p", "q2"], covariance=False))


def test_regression_across_the_cut_locus_equals_the_numpy_path():
    space = Space(t=1, orientation="quaternion")
    qa = Q.from_rotvec(np.array([0.0, 0.0, 0.0]))
    qb = Q.from_rotvec(np.array([0.0, 0.0, np.deg2rad(170)]))
    cov = np.diag([1.0, 1e-4, 1e-4, 1e-4])
    model = make_model(space, [0.5, 0.5], [np.r_[0.0, qa], np.r_[1.0, qb]], [cov, cov])
    grid = np.linspace(-0.5, 1.5, 41)
    a, b = _both(model, {"t": grid}, "orientation")
    _assert_same(a, b)
    mid = _both(model, {"t": 0.5}, "orientation")[1]
    assert np.rad2deg(Q.angle(mid.mean, Q.from_rotvec(np.array([0, 0, np.deg2rad(85)])))) < 1e-6


def test_regression_does_not_depend_on_the_thread_count(pose_truth, monkeypatch):
    from qgmm.kernels import _numba_kernels

    numba = pytest.importorskip("numba")
    monkeypatch.setattr(_numba_kernels, "PARALLEL_MIN_QUERIES", 0)
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs 2 numba threads")
    P = np.random.default_rng(4).normal(scale=0.5, size=(3000, 3))
    before = numba.get_num_threads()
    out = []
    try:
        for threads in (1, 2):
            numba.set_num_threads(threads)
            with qgmm.set_backend("numba"):
                out.append(pose_truth.regress({"position": P}, "orientation"))
    finally:
        numba.set_num_threads(before)
    np.testing.assert_array_equal(out[0].mean, out[1].mean)
    np.testing.assert_array_equal(out[0].covariance, out[1].covariance)
