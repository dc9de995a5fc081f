"""GMR: agreement with the gmr package on Euclidean data, the full-turn task, invariances."""

import numpy as np
import pytest
from gmr import GMM
from known_models import make_model, random_spd

from qgmm import QGMM, Space
from qgmm import quaternion as Q


def euclidean_model(seed=0, K=4, D=5):
    rng = np.random.default_rng(seed)
    means = rng.normal(scale=2.0, size=(K, D))
    covs = np.stack([random_spd(rng, D, 1.0) for _ in range(K)])
    weights = rng.dirichlet(np.ones(K))
    return make_model(Space(a=2, b=1, c=2), weights, means, covs)


def test_euclidean_regression_matches_gmr():
    model = euclidean_model()
    ref = GMM(4, priors=model.weights_, means=model.means_, covariances=model.covariances_)
    A = np.random.default_rng(1).normal(scale=2.0, size=(200, 2))
    pred = model.regress({"a": A}, output=["b", "c"])
    assert np.allclose(pred.mean, ref.predict(np.array([0, 1]), A), rtol=1e-10, atol=1e-12)
    # covariance: law of total covariance over gmr's conditional mixture
    for i in range(0, 200, 37):
        cond = ref.condition(np.array([0, 1]), A[i])
        m = cond.priors @ cond.means
        cov = sum(p * (S + np.outer(mu - m, mu - m))
                  for p, mu, S in zip(cond.priors, cond.means, cond.covariances, strict=True))
        assert np.allclose(pred.covariance[i], cov, rtol=1e-9, atol=1e-12)
        assert np.allclose(pred.responsibilities[i], cond.priors, rtol=1e-9, atol=1e-12)


def test_regression_with_inputs_in_any_order():
    model = euclidean_model(seed=2)
    ref = GMM(4, priors=model.weights_, means=model.means_, covariances=model.covariances_)
    X = np.random.default_rng(3).normal(size=(20, 3))
    pred = model.regress({"c": X[:, 1:], "b": X[:, :1]}, output="a")
    assert np.allclose(pred.mean, ref.predict(np.array([3, 4, 2]), X[:, [1, 2, 0]]), rtol=1e-10)


def full_turn_data(n=1000, noise_deg=2.0, seed=0):
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 2 * np.pi, n)
    R = Q.to_matrix(Q.from_rotvec(np.column_stack([0 * t, 0 * t, t])))
    noise = Q.to_matrix(Q.from_rotvec(rng.normal(size=(n, 3)) * np.deg2rad(noise_deg)
                                      / np.sqrt(3)))
    q = Q.from_matrix(noise @ R)  # w >= 0, as a sensor gives them
    return t, q


def test_full_turn_about_z_is_learned():
    t, q = full_turn_data()
    model = QGMM(Space(t=1, orientation="quaternion"), 6, n_init=3, random_state=0).fit(
        np.column_stack([t, q]))
    grid = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    pred = model.regress({"t": grid}, output="orientation")
    truth = Q.from_rotvec(np.column_stack([0 * grid, 0 * grid, grid]))
    err = np.rad2deg(Q.angle(pred.mean, truth))
    assert err.mean() < 0.5 and err.max() < 2.0
    assert pred.mean.shape == (2000, 4) and pred.covariance.shape == (2000, 3, 3)
    # the predicted 1-sigma spread is of the order of the 2 deg noise per axis / sqrt(3)
    sigma = np.rad2deg(np.sqrt(np.trace(pred.covariance, axis1=1, axis2=2)))
    assert np.all((sigma > 1.0) & (sigma < 4.0))


def test_one_query_gives_unbatched_results(pose_truth):
    batch = pose_truth.regress({"position": np.array([[0.1, 0.0, 0.0]])}, "orientation")
    one = pose_truth.regress({"position": np.array([0.1, 0.0, 0.0])}, "orientation")
    assert one.mean.shape == (4,) and one.covariance.shape == (3, 3)
    assert one.responsibilities.shape == (3,) and np.ndim(one.log_density) == 0
    assert np.array_equal(one.mean, batch.mean[0])
    assert np.array_equal(one["orientation"], one.mean)


def test_single_component_closed_form(pose_truth):
    one = make_model(pose_truth.space, [1.0], pose_truth.means_[:1], pose_truth.covariances_[:1])
    S = one.covariances_[0]
    P = np.array([[0.05, -0.02, 0.03], [0.0, 0.0, 0.0]])
    pred = one.regress({"position": P}, "orientation")
    gain = S[3:, :3] @ np.linalg.inv(S[:3, :3])
    u = (P - one.means_[0, :3]) @ gain.T
    assert np.allclose(pred.mean, Q.exp_map(one.means_[0, 3:], u), atol=1e-12)
    cond = S[3:, 3:] - gain @ S[:3, 3:]
    assert np.allclose(pred.covariance, cond, atol=1e-12)


def test_quaternion_input_and_sign_invariance(pose_truth):
    X, _ = pose_truth.sample(30, random_state=3)
    q = X[:, 3:]
    a = pose_truth.regress({"orientation": q}, output="position")
    b = pose_truth.regress({"orientation": -q}, output="position")
    assert np.allclose(a.mean, b.mean, atol=1e-12) and np.allclose(a.covariance, b.covariance)
    flipped = make_model(pose_truth.space, pose_truth.weights_,
                         np.column_stack([pose_truth.means_[:, :3], -pose_truth.means_[:, 3:]]),
                         pose_truth.covariances_)
    c = flipped.regress({"position": X[:, :3]}, output="orientation")
    d = pose_truth.regress({"position": X[:, :3]}, output="orientation")
    assert np.allclose(c.mean, d.mean, atol=1e-12) and np.all(d.mean[:, 0] >= 0)


def test_blend_is_markley_mean_of_component_predictions(pose_truth):
    P = np.random.default_rng(4).normal(scale=0.5, size=(40, 3))
    pred = pose_truth.regress({"position": P}, "orientation")
    for i in range(0, 40, 7):
        ys = []
        for k in range(3):
            one = make_model(pose_truth.space, [1.0], pose_truth.means_[k:k + 1],
                             pose_truth.covariances_[k:k + 1])
            ys.append(one.regress({"position": P[i]}, "orientation").mean)
        ref = Q.weighted_mean(np.array(ys), pred.responsibilities[i])
        assert Q.angle(pred.mean[i], ref) < 1e-10
        assert np.all(np.linalg.eigvalsh(pred.covariance[i]) > 0)


def test_blending_across_the_cut_locus_stays_between_the_components():
    # Two components whose orientations are 170 deg apart, each with a tight
    # orientation; a query half way between has both responsibilities near 0.5.
    space = Space(t=1, orientation="quaternion")
    qa = Q.from_rotvec(np.array([0.0, 0.0, 0.0]))
    qb = Q.from_rotvec(np.array([0.0, 0.0, np.deg2rad(170)]))
    cov = np.diag([1.0, 1e-4, 1e-4, 1e-4])
    model = make_model(space, [0.5, 0.5], [np.r_[0.0, qa], np.r_[1.0, qb]], [cov, cov])
    pred = model.regress({"t": 0.5}, "orientation")
    assert np.allclose(pred.responsibilities, 0.5, atol=1e-9)
    # the blend is the rotation of 85 deg about z, on the short geodesic between them
    assert np.rad2deg(Q.angle(pred.mean, Q.from_rotvec(np.array([0, 0, np.deg2rad(85)])))) < 1e-6
    # its covariance has the 85 deg spread term about z
    assert np.isclose(np.sqrt(pred.covariance[2, 2]), np.deg2rad(85), rtol=1e-3)


def test_joint_outputs_from_time():
    space = Space(time=1, position=3, orientation="quaternion")
    rng = np.random.default_rng(5)
    t = rng.uniform(0, 1, 2000)
    pos = np.column_stack([t, t**2, 0 * t]) + rng.normal(scale=0.01, size=(2000, 3))
    q = Q.exp_map(Q.from_rotvec(np.column_stack([t, 0 * t, 0 * t])),
                  rng.normal(scale=0.01, size=(2000, 3)))
    model = QGMM(space, 5, random_state=0).fit(np.column_stack([t, pos, q]))
    grid = np.linspace(0.05, 0.95, 30)
    pred = model.regress({"time": grid}, output=["position", "orientation"])
    assert pred.mean.shape == (30, 7) and pred.covariance.shape == (30, 6, 6)
    assert np.abs(pred["position"][:, 0] - grid).max() < 0.02
    assert np.rad2deg(Q.angle(pred["orientation"], Q.from_rotvec(
        np.column_stack([grid, 0 * grid, 0 * grid])))).max() < 1.5
    assert np.allclose(pred.covariance, np.swapaxes(pred.covariance, 1, 2))


def test_log_density_is_the_input_marginal(pose_truth):
    P = np.random.default_rng(6).normal(size=(25, 3))
    pred = pose_truth.regress({"position": P}, "orientation")
    assert np.allclose(pred.log_density, pose_truth.marginal(["position"]).score_samples(P))


def test_many_queries_are_chunked_consistently(pose_truth):
    from qgmm import regression

    P = np.random.default_rng(7).normal(size=(3 * regression.QUERY_CHUNK + 5, 3))
    full = pose_truth.regress({"position": P}, "orientation")
    part = pose_truth.regress({"position": P[-5:]}, "orientation")
    assert np.allclose(full.mean[-5:], part.mean, atol=1e-14)


@pytest.mark.parametrize("inputs, output, message", [
    ({"position": np.zeros((2, 3))}, "position", "both inputs and outputs"),
    ({"pos": np.zeros((2, 3))}, "orientation", "unknown variable 'pos'"),
    ({"position": np.zeros((2, 2))}, "orientation", r"shape \(N, 3\)"),
    ({"position": np.full((2, 3), np.nan)}, "orientation", "non-finite"),
    ({}, "orientation", "non-empty"),
])
def test_bad_regression_queries(pose_truth, inputs, output, message):
    with pytest.raises(ValueError, match=message):
        pose_truth.regress(inputs, output)


def test_covariance_matches_a_direct_reference_with_s3_transport(pose_truth):
    # Reference for step 4 of docs/model.md#regression, one query and one component at a time, with
    # the S^3 parallel-transport formula (quaternion.transport) and scipy-free log maps.
    model = pose_truth
    P = np.random.default_rng(8).normal(scale=0.6, size=(30, 3))  # > 16 queries: power path
    pred = model.regress({"position": P}, output=["orientation"])
    S = model.covariances_
    for i in (0, 11, 29):
        h = pred.responsibilities[i]
        total = np.zeros((3, 3))
        for k in range(3):
            gain = S[k][3:, :3] @ np.linalg.inv(S[k][:3, :3])
            y = Q.exp_map(model.means_[k, 3:], gain @ (P[i] - model.means_[k, :3]))
            cond = S[k][3:, 3:] - gain @ S[k][:3, 3:]
            A = Q.transport(y, pred.mean[i])
            d = Q.log_map(pred.mean[i], y)
            total += h[k] * (A @ cond @ A.T + np.outer(d, d))
        assert np.allclose(pred.covariance[i], total, rtol=1e-9, atol=1e-14)
    no_cov = model.regress({"position": P}, output="orientation", covariance=False)
    assert no_cov.covariance is None and np.array_equal(no_cov.mean, pred.mean)


def _two_input_model():
    space = Space(t=1, p=2, q="quaternion")
    rng = np.random.default_rng(11)
    means = [np.r_[rng.normal(size=3), Q.random(1, rng)[0]] for _ in range(3)]
    covs = np.stack([random_spd(rng, 6, 0.2) for _ in range(3)])
    return make_model(space, [0.5, 0.3, 0.2], np.array(means), covs)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_quick_and_validated_query_paths_agree(backend):
    """float64 arrays of the expected shapes skip Space.validate; every other spelling of
    the same queries goes through it: all give the same answer."""
    import qgmm

    if backend == "numba":
        pytest.importorskip("numba")
    model = _two_input_model()
    rng = np.random.default_rng(12)
    wide = rng.normal(size=(40, 5))
    t, p = wide[:, 0], wide[:, 3:]  # non-contiguous views
    with qgmm.set_backend(backend):
        ref = model.regress({"t": t.copy(), "p": p.copy()}, "q")
        for inputs in ({"t": t, "p": p}, {"t": t[:, None], "p": p},
                       {"t": t.tolist(), "p": p.tolist()}, {"p": p, "t": t}):
            got = model.regress(inputs, ["q"])
            np.testing.assert_allclose(got.mean, ref.mean, rtol=0, atol=1e-12)
            np.testing.assert_allclose(got.covariance, ref.covariance, rtol=0, atol=1e-12)
        ints = model.regress({"t": np.arange(3), "p": np.ones((3, 2), dtype=np.int32)}, "q")
        floats = model.regress({"t": np.arange(3.0), "p": np.ones((3, 2))}, "q")
        np.testing.assert_array_equal(ints.mean, floats.mean)
        one = model.regress({"t": np.float64(t[5]), "p": p[5].copy()}, "q")
        for spelling in ({"t": float(t[5]), "p": list(p[5])}, {"t": np.array(t[5]), "p": p[5]}):
            again = model.regress(spelling, "q")
            assert again.mean.shape == (4,) and again.covariance.shape == (3, 3)
            np.testing.assert_allclose(again.mean, one.mean, rtol=0, atol=1e-12)
        np.testing.assert_allclose(one.mean, ref.mean[5], rtol=0, atol=1e-12)


@pytest.mark.parametrize("value, message", [
    (np.array([0.1, np.nan, 0.0]), "non-finite"),
    (np.array([0.1, np.inf, 0.0]), "non-finite"),
    (np.zeros(2), r"shape \(N, 3\)"),
    (np.zeros((0, 3)), "no samples"),
    (np.zeros((2, 3, 1)), r"shape \(N, 3\)"),
])
def test_bad_queries_after_good_ones_still_get_clear_errors(pose_truth, value, message):
    pose_truth.regress({"position": np.zeros(3)}, "orientation")  # names and conditioner cached
    with pytest.raises(ValueError, match=message):
        pose_truth.regress({"position": value}, "orientation")


def test_cached_requests_follow_parameter_changes(pose_truth):
    X, _ = pose_truth.sample(600, random_state=3)
    model = QGMM(pose_truth.space, 2, max_iter=5, random_state=0).fit(X[:300])
    P = X[:7, :3]
    model.regress({"position": P}, "orientation")
    model.fit(X[300:])  # new parameters, new version_
    fresh = QGMM(pose_truth.space, 2, max_iter=5, random_state=0).fit(X[300:])
    np.testing.assert_array_equal(model.regress({"position": P}, "orientation").mean,
                                  fresh.regress({"position": P}, "orientation").mean)
