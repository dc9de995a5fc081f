"""Baselines: the embeddings, their inverse projections, the shared EM and regression."""

from __future__ import annotations

import numpy as np
import pytest

from qgmm import QGMM, Space
from qgmm import quaternion as quat
from qgmm.baselines import TRGMM, RawQuaternionGMM, gram_schmidt_r6, r6_from_quaternion

SPACE = Space(t=1, orientation="quaternion")
CLASSES = [RawQuaternionGMM, TRGMM]


def _arc_data(n=400, span=1.2, noise_deg=0.5, seed=0):
    """Rotations about a tilted axis by t in [0, span] rad (no 180° crossing), small noise."""
    rng = np.random.default_rng(seed)
    t = rng.uniform(0.0, span, n)
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    q = quat.from_rotvec(t[:, None] * axis)
    q = quat.multiply(quat.from_rotvec(rng.normal(0, np.deg2rad(noise_deg), (n, 3))), q)
    return t, quat.canonical(q), axis


@pytest.fixture(scope="module", params=CLASSES, ids=lambda c: c.__name__)
def arc_fit(request):
    """(class, model fitted with K=4 on a 0.2°-noise arc, t, q, axis), shared by several tests."""
    cls = request.param
    t, q, axis = _arc_data(noise_deg=0.2)
    return cls, cls(SPACE, 4, random_state=0).fit(np.column_stack([t, q])), t, q, axis


# ----------------------------------------------------------- embeddings
def test_r6_round_trip_and_column_layout():
    q = quat.random(200, rng=1)
    R = quat.to_matrix(q)
    v = r6_from_quaternion(q)
    np.testing.assert_allclose(v[:, :3], R[:, :, 0], atol=1e-15)
    np.testing.assert_allclose(v[:, 3:], R[:, :, 1], atol=1e-15)
    np.testing.assert_allclose(gram_schmidt_r6(v), R, atol=1e-12)
    np.testing.assert_allclose(r6_from_quaternion(-q), v, atol=1e-15)  # sign-free


def test_gram_schmidt_matches_qr_reference():
    # Independent reference: QR of [a b] with a positive diagonal gives e1, e2.
    rng = np.random.default_rng(2)
    v = rng.normal(size=(100, 6))
    R = gram_schmidt_r6(v)
    for i in range(0, 100, 7):
        Qm, Rm = np.linalg.qr(np.column_stack([v[i, :3], v[i, 3:]]))
        Qm = Qm * np.sign(np.diag(Rm))
        np.testing.assert_allclose(R[i][:, :2], Qm, atol=1e-12)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


def test_gram_schmidt_degenerate_inputs():
    R = gram_schmidt_r6(np.array([[0.0, 0, 2, 0, 0, 5]]))  # second column parallel to first
    np.testing.assert_allclose(R[0] @ R[0].T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(R[0][:, 0], [0, 0, 1], atol=1e-15)
    with pytest.raises(ValueError, match="zero first column"):
        gram_schmidt_r6(np.array([[0.0, 0, 0, 1, 0, 0]]))
    with pytest.raises(ValueError, match="length 6"):
        gram_schmidt_r6(np.zeros((2, 5)))


def test_representation_spaces_are_euclidean():
    assert RawQuaternionGMM(SPACE, 2).representation_space == Space(t=1, orientation=4)
    assert TRGMM(Space(position=3, orientation="quaternion"), 2).representation_space == \
        Space(position=3, orientation=6)


@pytest.mark.filterwarnings("ignore::qgmm.ConvergenceWarning")
@pytest.mark.parametrize("cls", CLASSES)
def test_uses_the_projects_euclidean_em(cls):
    """The baseline is exactly a QGMM fitted on the embedded columns (no second EM)."""
    t, q, _ = _arc_data()
    X = np.column_stack([t, q])
    model = cls(SPACE, 3, random_state=4, n_init=2, max_iter=40).fit(X)
    assert isinstance(model.model, QGMM)
    embedded = np.column_stack([t, quat.canonical(q) if cls is RawQuaternionGMM
                                else r6_from_quaternion(q)])
    ref = QGMM(model.representation_space, 3, random_state=4, n_init=2, max_iter=40).fit(embedded)
    # Equal up to the rounding of validate()'s re-normalisation of the input quaternions.
    np.testing.assert_allclose(model.means_, ref.means_, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(model.covariances_, ref.covariances_, rtol=1e-10, atol=1e-15)
    assert model.lower_bound_ == pytest.approx(ref.lower_bound_, rel=1e-12)
    assert model.n_iter_ == ref.n_iter_
    np.testing.assert_allclose(model.score_samples(X), ref.score_samples(embedded))


@pytest.mark.parametrize("cls", CLASSES)
def test_input_sign_does_not_matter(cls):
    t, q, _ = _arc_data()
    X = np.column_stack([t, q])
    flipped = np.column_stack([t, -q])
    a = cls(SPACE, 3, random_state=0).fit(X)
    b = cls(SPACE, 3, random_state=0).fit(flipped)
    np.testing.assert_array_equal(a.means_, b.means_)
    np.testing.assert_allclose(a.score_samples(X), a.score_samples(flipped), atol=0)


# ------------------------------------------------------------ regression
def test_regression_recovers_a_smooth_arc(arc_fit):
    """On an arc far from 180° both baselines are accurate: the projections are right."""
    cls, model, t, q, axis = arc_fit
    grid = np.linspace(0.1, 1.1, 200)
    pred = model.regress({"t": grid[:, None]}, "orientation")
    truth = quat.from_rotvec(grid[:, None] * axis)
    assert pred.mean.shape == (200, 4)
    np.testing.assert_allclose(np.linalg.norm(pred.mean, axis=1), 1.0, atol=1e-12)
    assert np.all(pred.mean[:, 0] >= 0)
    err = np.rad2deg(quat.angle(pred.mean, truth))
    assert err.max() < 0.5, err.max()
    np.testing.assert_array_equal(pred["orientation"], pred.mean)
    np.testing.assert_allclose(pred.responsibilities.sum(axis=1), 1.0)
    single = model.regress({"t": 0.5}, "orientation")
    assert single.mean.shape == (4,) and single.covariance.shape == (3, 3)
    np.testing.assert_allclose(single.mean, model.regress({"t": [[0.5]]}, "orientation").mean[0])


def test_quaternion_inputs_and_euclidean_outputs(arc_fit):
    cls, model, t, q, _ = arc_fit
    pred = model.regress({"orientation": q[:50]}, "t")
    assert pred.mean.shape == (50, 1) and pred.covariance.shape == (50, 1, 1)
    # Same answer for -q: inputs are embedded sign-free.
    np.testing.assert_allclose(model.regress({"orientation": -q[:50]}, "t").mean, pred.mean)
    assert np.abs(pred.mean[:, 0] - t[:50]).max() < 0.05


@pytest.mark.parametrize("cls", CLASSES)
def test_regression_covariance_is_the_delta_method(cls):
    """Tangent covariance at the projected mean matches Monte-Carlo through the projection."""
    t, q, _ = _arc_data(noise_deg=3.0)
    model = cls(SPACE, 2, random_state=0).fit(np.column_stack([t, q]))
    pred = model.regress({"t": 0.6}, "orientation")
    rng = np.random.default_rng(5)
    L = np.linalg.cholesky(pred.representation_covariance)
    scale = 0.05  # shrink: the delta method is a first-order statement
    draws = pred.representation_mean + scale * rng.standard_normal((200_000, cls.width)) @ L.T
    tangent = quat.log_map(pred.mean, cls._project(draws))
    empirical = np.cov(tangent.T) / scale**2
    np.testing.assert_allclose(empirical, pred.covariance, rtol=0.03,
                               atol=0.03 * np.abs(pred.covariance).max())


# ---------------------------------------------- scoring, sampling, errors
def test_marginal_density_integrates_to_one(arc_fit):
    cls, model, t, q, _ = arc_fit
    marginal = model.marginal(["t"])
    assert marginal.space == Space(t=1)
    grid = np.linspace(-3.0, 4.0, 20001)
    density = np.exp(marginal.score_samples(grid[:, None]))
    assert abs(np.trapezoid(density, grid) - 1.0) < 1e-6


def test_sample_returns_unit_canonical_quaternions(arc_fit):
    cls, model, t, q, _ = arc_fit
    X, labels = model.sample(500, random_state=1)
    assert X.shape == (500, 5) and labels.shape == (500,)
    np.testing.assert_allclose(np.linalg.norm(X[:, 1:], axis=1), 1.0, atol=1e-12)
    assert np.all(X[:, 1] >= 0)
    # Regressing the data's arc at the sampled t: the samples lie near it.
    near = model.regress({"t": X[:, :1]}, "orientation").mean
    assert np.median(np.rad2deg(quat.angle(X[:, 1:], near))) < 10
    Xd = np.column_stack([t, q])
    D = 1 + cls.width  # the embedding's dimension
    assert model.n_parameters() == 3 + 4 * D + 4 * D * (D + 1) // 2
    expected_bic = -2 * model.score_samples(Xd).sum() + model.n_parameters() * np.log(t.size)
    assert model.bic(Xd) == pytest.approx(expected_bic, rel=1e-12)
    np.testing.assert_allclose(model.predict_proba(Xd).sum(axis=1), 1.0)
    np.testing.assert_array_equal(model.predict(Xd), model.predict_proba(Xd).argmax(axis=1))


def test_clear_errors():
    with pytest.raises(ValueError, match="qgmm.Space"):
        TRGMM({"t": 1}, 2)
    with pytest.raises(ValueError, match="reg_covar"):
        RawQuaternionGMM(SPACE, 2, reg_covar=-1.0)
    with pytest.raises(ValueError, match="not fitted"):
        TRGMM(SPACE, 2, random_state=0).score_samples(np.zeros((1, 5)) + [0, 1, 0, 0, 0])


def test_clear_errors_of_a_fitted_model(arc_fit):
    model = arc_fit[1]
    with pytest.raises(ValueError, match="unknown variable"):
        model.regress({"time": [0.1]}, "orientation")
    with pytest.raises(ValueError, match="shape"):
        model.score_samples(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="zero quaternion"):
        model.regress({"orientation": np.zeros((1, 4))}, "t")
    with pytest.raises(ValueError, match="zero"):
        RawQuaternionGMM._project(np.zeros((2, 4)))
