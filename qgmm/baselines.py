"""Baselines: Euclidean GMMs on embeddings of the orientation, fitted by the project's own EM.

The paper (Kim, Haschke and Ritter, 2017) compares its quaternion GMM against
Gaussian mixtures that treat an orientation as a plain vector:

- :class:`RawQuaternionGMM`: the four quaternion components ``[w, x, y, z]``
  as Euclidean coordinates (the "three or four quaternion components"
  approach the paper criticises). Input quaternions are first made canonical
  (``w >= 0``, the convention a sensor reports), so the model is well defined
  for ``q`` and ``-q`` alike, and the embedding jumps where a rotation path
  crosses ``w = 0`` (a rotation of 180°). Regressed and sampled 4-vectors are
  normalised to unit quaternions.
- :class:`TRGMM`: the first two columns of the rotation matrix (``R6``,
  ``[r11 r21 r31 r12 r22 r32]``), the paper's "state-of-the-art" comparison.
  Regressed and sampled 6-vectors are re-orthonormalised by Gram-Schmidt
  (first column normalised, second made orthogonal to it and normalised,
  third column their cross product).

Both wrap a :class:`qgmm.QGMM` over a Euclidean-only ``Space`` (each
quaternion variable replaced by a Euclidean variable of the same name with 4
or 6 columns), so EM, initialisation, regularisation and regression are
exactly the code the QGMM uses for its Euclidean variables; only the geometry
of the orientation differs. They take the same constructor arguments as
``QGMM`` and answer in the user's ``Space``: ``fit(X)`` and ``score_samples(X)``
take ``(N, space.ambient_dim)`` arrays (or dicts) with quaternion columns, and
``regress`` returns canonical unit quaternions.

Densities (``score_samples``) are with respect to the Lebesgue measure of the
embedding (R^4 or R^6 per orientation): they are comparable between models of
the same class, not with a ``QGMM`` (whose density is per rad³ of rotation
vector) nor between the two baselines.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import quaternion as quat
from .mixture import QGMM, FitProgress
from .space import Space

__all__ = ["RawQuaternionGMM", "TRGMM", "BaselineRegression", "gram_schmidt_r6",
           "r6_from_quaternion"]

Array = NDArray[np.float64]

#: Relative step of the central differences that carry the regression covariance
#: from the embedding to the tangent space at the predicted orientation.
_JACOBIAN_STEP = 1e-6


@dataclass(frozen=True)
class BaselineRegression:
    """Result of a baseline's :meth:`regress`, laid out like :class:`qgmm.Regression`.

    Attributes
    ----------
    mean : (M, a_out) outputs in the user's space: Euclidean values and
        canonical unit quaternions (scalar first); ``(a_out,)`` for one query.
    covariance : (M, t_out, t_out) the conditional covariance carried to the
        tangent space at ``mean`` (world-frame rotation vectors, rad², for
        quaternion outputs) to first order through the normalisation or
        Gram-Schmidt map (delta method).
    responsibilities : (M, K) weight of each component for each query.
    log_density : (M,) log density of the inputs under the marginal over the
        input variables, in the embedding's measure.
    output_space : the ``Space`` of the outputs (column layout of ``mean``).
    representation_mean : (M, e_out) the Euclidean regression output before
        projection (4 or 6 columns per quaternion output).
    representation_covariance : (M, e_out, e_out) its covariance.
    """

    mean: Array
    covariance: Array
    responsibilities: Array
    log_density: Array
    output_space: Space
    representation_mean: Array
    representation_covariance: Array

    def __getitem__(self, name: str) -> Array:
        """Mean of one output variable, e.g. ``pred["orientation"]``."""
        return self.mean[..., self.output_space.columns(name)]


def r6_from_quaternion(q: ArrayLike) -> Array:
    """First two rotation-matrix columns ``(..., 4) -> (..., 6)``: ``[r11 r21 r31 r12 r22 r32]``."""
    R = quat.to_matrix(q)
    return np.concatenate([R[..., :, 0], R[..., :, 1]], axis=-1)


def gram_schmidt_r6(v: ArrayLike) -> Array:
    """Rotation matrices ``(..., 3, 3)`` from R6 vectors ``(..., 6)`` by Gram-Schmidt.

    ``e1 = a / |a|``, ``e2 = (b - (e1·b) e1) / |...|``, ``e3 = e1 × e2`` with
    ``a, b`` the two 3-column halves. A second column parallel to the first
    (a measure-zero case) is replaced by a direction perpendicular to ``e1``.
    Raises ``ValueError`` when the first column is zero.
    """
    v = np.asarray(v, dtype=np.float64)
    if v.shape[-1:] != (6,):
        raise ValueError(f"expected R6 vectors with a last axis of length 6, got shape {v.shape}")
    a, b = v[..., :3], v[..., 3:]
    na = np.linalg.norm(a, axis=-1, keepdims=True)
    if np.any(na < 1e-300):
        row = np.argwhere(na[..., 0] < 1e-300)[0]
        raise ValueError(f"R6 vector at index {tuple(row)} has a zero first column")
    e1 = a / na
    b = b - np.sum(e1 * b, axis=-1, keepdims=True) * e1
    nb = np.linalg.norm(b, axis=-1, keepdims=True)
    # Fallback for b parallel to a: cross e1 with the axis it is least aligned with.
    axis = np.eye(3)[np.argmin(np.abs(e1), axis=-1)]
    other = np.cross(e1, axis)
    other /= np.linalg.norm(other, axis=-1, keepdims=True)
    e2 = np.where(nb > 1e-12 * na, b / np.where(nb > 0, nb, 1.0), other)
    e3 = np.cross(e1, e2)
    return np.stack([e1, e2, e3], axis=-1)


class _EmbeddedGMM:
    """A Euclidean ``QGMM`` on an embedding of each quaternion variable (see module docs)."""

    #: Columns of the embedding of one quaternion.
    width: int = 0
    #: Human-readable name of the embedding.
    representation: str = ""

    def __init__(self, space: Space, n_components: int = 1, **hyperparameters) -> None:
        if not isinstance(space, Space):
            raise ValueError(f"space must be a qgmm.Space, got {type(space).__name__}")
        self.space = space
        self.n_components = n_components
        self.hyperparameters = dict(hyperparameters)
        self.representation_space = Space(**{
            n: (self.width if space.is_quaternion(n) else space.dim(n)) for n in space.names})
        # QGMM checks every hyperparameter and raises the same ValueErrors.
        self.model = QGMM(self.representation_space, n_components, **hyperparameters)

    # --------------------------------------------------------- embedding
    @staticmethod
    def _embed(q: Array) -> Array:  # (..., 4) unit -> (..., width)
        raise NotImplementedError

    @staticmethod
    def _project(y: Array) -> Array:  # (..., width) -> (..., 4) canonical unit
        raise NotImplementedError

    def encode(self, X: ArrayLike | Mapping[str, ArrayLike], names: Sequence[str] | None = None,
               what: str = "X") -> Array:
        """User-space samples ``(N, a)`` (or a dict) -> the embedding's columns ``(N, e)``."""
        names = self.space.names if names is None else tuple(names)
        X = self.space.validate(X, names=names, what=what)
        blocks = []
        for n, block in self.space.split(X, names).items():
            blocks.append(self._embed(block) if self.space.is_quaternion(n) else block)
        return np.concatenate(blocks, axis=1)

    def decode(self, Y: Array, names: Sequence[str] | None = None) -> Array:
        """Embedding columns ``(..., e)`` -> user columns ``(..., a)`` (projected quaternions)."""
        names = self.space.names if names is None else tuple(names)
        blocks = []
        for n, block in self.representation_space.split(Y, names).items():
            blocks.append(self._project(block) if self.space.is_quaternion(n) else block)
        return np.concatenate(blocks, axis=-1)

    # --------------------------------------------------------------- fit
    def fit(self, X: ArrayLike | Mapping[str, ArrayLike], sample_weight: ArrayLike | None = None,
            callback: Callable[[FitProgress], bool | None] | None = None,
            init_labels: ArrayLike | None = None):
        """Fit by the project's EM on the embedded data; ``X`` ``(N, space.ambient_dim)`` or dict.

        The callback's ``FitProgress.means`` are in the embedding's columns.
        """
        self.model.fit(self.encode(X), sample_weight=sample_weight, callback=callback,
                       init_labels=init_labels)
        return self

    # Fitted state of the inner Euclidean model (means and covariances in the embedding).
    weights_ = property(lambda self: self.model.weights_)
    means_ = property(lambda self: self.model.means_)
    covariances_ = property(lambda self: self.model.covariances_)
    converged_ = property(lambda self: self.model.converged_)
    n_iter_ = property(lambda self: self.model.n_iter_)
    lower_bound_ = property(lambda self: self.model.lower_bound_)
    history_ = property(lambda self: self.model.history_)

    # ----------------------------------------------------------- scoring
    def score_samples(self, X: ArrayLike | Mapping[str, ArrayLike]) -> Array:
        """Log density of each sample ``(N,)`` in the embedding's Lebesgue measure."""
        return self.model.score_samples(self.encode(X))

    def score(self, X: ArrayLike | Mapping[str, ArrayLike],
              sample_weight: ArrayLike | None = None) -> float:
        return self.model.score(self.encode(X), sample_weight)

    def predict_proba(self, X: ArrayLike | Mapping[str, ArrayLike]) -> Array:
        return self.model.predict_proba(self.encode(X))

    def predict(self, X: ArrayLike | Mapping[str, ArrayLike]) -> NDArray[np.intp]:
        return self.model.predict(self.encode(X))

    def n_parameters(self) -> int:
        return self.model.n_parameters()

    def bic(self, X: ArrayLike | Mapping[str, ArrayLike]) -> float:
        return self.model.bic(self.encode(X))

    def aic(self, X: ArrayLike | Mapping[str, ArrayLike]) -> float:
        return self.model.aic(self.encode(X))

    def sample(self, n_samples: int = 1, random_state: int | np.random.Generator | None = None
               ) -> tuple[Array, NDArray[np.intp]]:
        """User-space samples ``(n, a)`` (embedded draws projected to rotations) and labels."""
        Y, labels = self.model.sample(n_samples, random_state)
        return self.decode(Y), labels

    def marginal(self, names: Sequence[str]):
        """The mixture of some of the variables, as a baseline of the same class."""
        if isinstance(names, str):
            names = [names]
        out = object.__new__(type(self))
        out.space = self.space.subspace(names)
        out.n_components = self.n_components
        out.hyperparameters = dict(self.hyperparameters)
        out.model = self.model.marginal(names)
        out.representation_space = out.model.space
        return out

    # -------------------------------------------------------- regression
    def regress(self, inputs: Mapping[str, ArrayLike], output: str | Sequence[str]
                ) -> BaselineRegression:
        """Gaussian mixture regression in the embedding, outputs projected back.

        Same call as :meth:`qgmm.QGMM.regress`: ``inputs`` ``{name: (M, dim) or
        (dim,)}`` (quaternion inputs are embedded), ``output`` a name or a list
        of names. Quaternion outputs are the projection (normalisation or
        Gram-Schmidt) of the Euclidean regression mean.
        """
        if not isinstance(inputs, Mapping) or not inputs:
            raise ValueError("inputs must be a non-empty dict {variable name: values}")
        in_names = tuple(inputs)
        out_names = (output,) if isinstance(output, str) else tuple(output)
        for n in in_names + out_names:
            self.space.dim(n)
        single = all(np.ndim(inputs[n]) <= (0 if self.space.dim(n) == 1 else 1) for n in in_names)
        values = {n: np.atleast_1d(inputs[n]) if single else inputs[n] for n in in_names}
        E = self.encode(values, names=in_names, what="inputs")
        rep_inputs = self.representation_space.split(E, in_names)
        pred = self.model.regress(rep_inputs, out_names)
        Y = np.atleast_2d(pred.mean)
        C = pred.covariance.reshape(Y.shape[0], Y.shape[1], Y.shape[1])
        mean = self.decode(Y, out_names)
        J = self._tangent_jacobian(Y, mean, out_names)
        cov = J @ C @ np.swapaxes(J, 1, 2)
        cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
        resp = np.atleast_2d(pred.responsibilities)
        logd = np.atleast_1d(pred.log_density)
        if single:
            mean, cov, resp, logd, Y, C = mean[0], cov[0], resp[0], logd[0], Y[0], C[0]
        return BaselineRegression(mean, cov, resp, logd, self.space.subspace(out_names), Y, C)

    def _tangent_jacobian(self, Y: Array, mean: Array, names: tuple[str, ...]) -> Array:
        """``(M, t_out, e_out)`` derivative of ``y -> tangent of decode(y) at mean``.

        Identity on Euclidean blocks; central differences through the
        projection on quaternion blocks (``log_map(mean, project(y + h e_i))``).
        """
        M = Y.shape[0]
        t_out = sum(3 if self.space.is_quaternion(n) else self.space.dim(n) for n in names)
        J = np.zeros((M, t_out, Y.shape[1]))
        e = t = a = 0
        for n in names:
            if self.space.is_quaternion(n):
                y = Y[:, e:e + self.width]
                mu = mean[:, a:a + 4]
                h = _JACOBIAN_STEP * np.maximum(1.0, np.linalg.norm(y, axis=1))
                for i in range(self.width):
                    step = np.zeros_like(y)
                    step[:, i] = h
                    plus = quat.log_map(mu, self._project(y + step))
                    minus = quat.log_map(mu, self._project(y - step))
                    J[:, t:t + 3, e + i] = (plus - minus) / (2.0 * h[:, None])
                e, t, a = e + self.width, t + 3, a + 4
            else:
                d = self.space.dim(n)
                J[:, np.arange(t, t + d), np.arange(e, e + d)] = 1.0
                e, t, a = e + d, t + d, a + d
        return J

    def __repr__(self) -> str:
        fitted = ", fitted" if hasattr(self.model, "means_") else ""
        return f"{type(self).__name__}({self.space!r}, n_components={self.n_components}{fitted})"


class RawQuaternionGMM(_EmbeddedGMM):
    """Euclidean GMM on the four (canonical, ``w >= 0``) quaternion components.

    ``RawQuaternionGMM(space, n_components, **QGMM hyperparameters)``; regressed
    quaternions are the normalised Euclidean regression mean (see module docs).
    """

    width = 4
    representation = "raw quaternion (R^4, w >= 0)"

    @staticmethod
    def _embed(q: Array) -> Array:
        return quat.canonical(q)

    @staticmethod
    def _project(y: Array) -> Array:
        norm = np.linalg.norm(y, axis=-1, keepdims=True)
        if np.any(norm < 1e-300):
            row = np.argwhere(norm[..., 0] < 1e-300)[0]
            raise ValueError(f"raw-quaternion output at index {tuple(row)} is zero; "
                             "it cannot be normalised to a rotation")
        return quat.canonical(y / norm)


class TRGMM(_EmbeddedGMM):
    """Euclidean GMM on the first two rotation-matrix columns (R6), the paper's TRGMM.

    ``TRGMM(space, n_components, **QGMM hyperparameters)``; regressed
    orientations are the Gram-Schmidt re-orthonormalised regression mean.
    """

    width = 6
    representation = "two rotation-matrix columns (R^6)"

    @staticmethod
    def _embed(q: Array) -> Array:
        return r6_from_quaternion(q)

    @staticmethod
    def _project(y: Array) -> Array:
        return quat.from_matrix(gram_schmidt_r6(y))
