"""``QGMM``: Gaussian mixtures over Euclidean variables and unit quaternions, fitted by EM.

Each component ``k`` has a weight ``pi_k``, a mean point ``means_[k]`` (ambient
columns of the ``Space``: Euclidean means and unit quaternions, scalar first)
and a covariance in the joint tangent space at that mean (``tangent_dim``
wide; the quaternion blocks are world-frame rotation vectors in radians). The
component density is the tangent-space Gaussian ``N(z_k(x); 0, Σ_k)`` with
``z_k(x)`` from :class:`qgmm.tangent.Charts`; it is a density with respect
to the tangent coordinates and is not renormalised on SO(3), which is harmless
for components much narrower than a half turn.

EM follows Kim, Haschke and Ritter (2017); see ``docs/model.md#em``. One
iteration is two passes over the data in chunks, each summing per-chunk
sufficient statistics (so memory stays bounded and the same code could run over
the chunks of a distributed array):

1. E-step at the current parameters: responsibilities (kept as ``(K, N)`` up
   to ``RESPONSIBILITY_BYTES``, recomputed in pass 2 beyond it), the
   log-likelihood, ``N_k``, weighted Euclidean sums and the 4x4 Markley scatter
   of each quaternion variable -> new weights and means.
2. Tangent vectors about the **new** means -> second moments -> covariances.
"""

from __future__ import annotations

import itertools
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from . import gaussian, kernels
from . import quaternion as quat
from ._threads import single_blas_thread
from .space import Space
from .tangent import Charts, exp_at

__all__ = ["QGMM", "FitProgress", "ConvergenceWarning", "DegenerateComponentWarning"]

Array = NDArray[np.float64]
DEFAULT_CHUNK_SIZE = 2048
INIT_PARAMS = ("kmeans++", "random", "random_from_data")
#: Largest number of samples k-means++ and Lloyd iterations look at when initialising.
INIT_MAX_SAMPLES = 100_000
#: Most memory EM keeps for the (K, N) responsibilities between its two passes;
#: beyond it they are recomputed in pass 2 (bounded memory for any N and K).
RESPONSIBILITY_BYTES = 2 * 2**30
#: Relative asymmetry ``|C_ij - C_ji| / sqrt(C_ii C_jj)`` a covariance given to
#: ``from_parameters`` may have (EM's own second moments are symmetric to rounding).
SYMMETRY_TOLERANCE = 1e-8
#: How far from 1 the weights given to ``from_parameters`` may sum.
WEIGHT_SUM_TOLERANCE = 1e-9
_VERSIONS = itertools.count(1)  # parameter versions, unique over all models of the process


#: Readers of table-like inputs by type name, ``reader(table, space) -> (N, ambient_dim)``.
#: Higher layers register theirs (``qgmm.data`` registers pandas' ``DataFrame``), so the
#: model never imports the data layer.
TABLE_READERS: dict[str, Callable[[Any, Space], Array]] = {}


class ConvergenceWarning(UserWarning):
    """EM stopped at ``max_iter`` without meeting ``tol``."""


class DegenerateComponentWarning(UserWarning):
    """A component lost (almost) all its samples and was re-seeded."""


@dataclass(frozen=True)
class FitProgress:
    """What a ``fit`` callback receives after each EM iteration.

    ``log_likelihood`` is the weighted mean log-likelihood of the data at the
    parameters of the E-step of this iteration; ``weights`` (K,), ``means``
    (K, ambient_dim) and ``covariances`` are the parameters after its M-step.
    ``init`` counts restarts from 0.
    """

    iteration: int
    log_likelihood: float
    weights: Array
    means: Array
    covariances: Array
    init: int = 0


class QGMM:
    """Gaussian mixture over the variables of a ``Space`` (positions, quaternions, ...).

    Parameters
    ----------
    space : Space
        The variables and their column order.
    n_components : int
        Number of mixture components ``K``.
    covariance_type : {"full", "diag"}
        ``covariances_`` is ``(K, D, D)`` or ``(K, D)`` (variances), ``D = space.tangent_dim``.
    reg_covar : float
        Added to the covariance diagonals, in the data's units (m², rad², ...).
    tol : float
        EM stops when the mean log-likelihood changes by less than this.
    max_iter : int
        Most EM iterations per restart.
    n_init : int
        Restarts; the one with the highest final log-likelihood is kept.
    init_params : {"kmeans++", "random", "random_from_data"}
        ``"kmeans++"``: k-means++ seeding and Lloyd iterations with the joint
        distance ``|e - m|²/scale² + Σ_j angle(mu_j, q_j)²`` (Euclidean columns
        standardised); ``"random"``: random responsibilities (as scikit-learn);
        ``"random_from_data"``: K distinct random samples as means.
    weights_init, means_init : optional arrays ``(K,)`` and ``(K, ambient_dim)``
        starting values (as in scikit-learn).
    warm_start : bool
        Start each ``fit`` from the previous solution (``n_init`` is then 1).
    random_state : int, Generator or None
        Seed; fitting is deterministic for a fixed seed.
    chunk_size : int
        Samples per chunk in each pass; results do not depend on it beyond
        rounding.
    karcher_steps : int
        Gauss-Newton steps from Markley's mean towards the geodesic mean in
        each M-step (each costs one more pass over the data).
    verbose : int
        ``1`` prints a progress line per EM iteration.

    Attributes
    ----------
    weights_ (K,), means_ (K, ambient_dim), covariances_ (K, D, D) or (K, D),
    converged_, n_iter_, lower_bound_ (final mean log-likelihood), history_
    (mean log-likelihood per iteration of the kept restart).
    """

    def __init__(
        self,
        space: Space,
        n_components: int = 1,
        *,
        covariance_type: str = "full",
        reg_covar: float = 1e-6,
        tol: float = 1e-4,
        max_iter: int = 200,
        n_init: int = 1,
        init_params: str = "kmeans++",
        weights_init: ArrayLike | None = None,
        means_init: ArrayLike | None = None,
        warm_start: bool = False,
        random_state: int | np.random.Generator | None = None,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        karcher_steps: int = 0,
        verbose: int = 0,
    ) -> None:
        self.space = space
        self.n_components = n_components
        self.covariance_type = covariance_type
        self.reg_covar = reg_covar
        self.tol = tol
        self.max_iter = max_iter
        self.n_init = n_init
        self.init_params = init_params
        self.weights_init = weights_init
        self.means_init = means_init
        self.warm_start = warm_start
        self.random_state = random_state
        self.chunk_size = chunk_size
        self.karcher_steps = karcher_steps
        self.verbose = verbose
        self._check_params()

    # ------------------------------------------------------------ params
    _PARAM_NAMES = ("space", "n_components", "covariance_type", "reg_covar", "tol", "max_iter",
                    "n_init", "init_params", "weights_init", "means_init", "warm_start",
                    "random_state", "chunk_size", "karcher_steps", "verbose")

    def get_params(self, deep: bool = True) -> dict:
        """The constructor arguments (scikit-learn's estimator protocol: ``clone`` works)."""
        return {name: getattr(self, name) for name in self._PARAM_NAMES}

    def set_params(self, **params) -> QGMM:
        """Change constructor arguments (checked at once); returns ``self``."""
        unknown = sorted(set(params) - set(self._PARAM_NAMES))
        if unknown:
            raise ValueError(f"unknown parameters {unknown}; QGMM takes {list(self._PARAM_NAMES)}")
        previous = {name: getattr(self, name) for name in params}
        for name, value in params.items():
            setattr(self, name, value)
        try:
            self._check_params()
        except BaseException:
            for name, value in previous.items():  # a rejected change leaves the model as it was
                setattr(self, name, value)
            raise
        return self

    # ------------------------------------------------------------ checking
    def _check_params(self) -> None:
        if not isinstance(self.space, Space):
            raise ValueError(f"space must be a qgmm.Space, got {type(self.space).__name__}")
        _check_int("n_components", self.n_components, 1)
        _check_int("max_iter", self.max_iter, 1)
        _check_int("n_init", self.n_init, 1)
        _check_int("chunk_size", self.chunk_size, 1)
        _check_int("karcher_steps", self.karcher_steps, 0)
        if not isinstance(self.covariance_type, str) \
                or self.covariance_type not in gaussian.COVARIANCE_TYPES:
            raise ValueError(
                f"covariance_type must be one of {gaussian.COVARIANCE_TYPES}, "
                f"got {self.covariance_type!r}"
            )
        if not isinstance(self.init_params, str) or self.init_params not in INIT_PARAMS:
            raise ValueError(f"init_params must be one of {INIT_PARAMS}, got {self.init_params!r}")
        _check_number("reg_covar", self.reg_covar)
        _check_number("tol", self.tol)
        if not isinstance(self.warm_start, (bool, np.bool_)):
            raise ValueError(f"warm_start must be True or False, got {self.warm_start!r}")
        _check_int("verbose", self.verbose, 0)
        _check_random_state("random_state", self.random_state)
        K = self.n_components
        if self.weights_init is not None:
            w = _float_array("weights_init", self.weights_init)
            if w.shape != (K,) or not np.all(np.isfinite(w)) or np.any(w < 0) or not w.max() > 0:
                raise ValueError(
                    f"weights_init must be {K} non-negative finite numbers with a positive sum, "
                    f"got {w.tolist() if w.size <= 8 else f'shape {w.shape}'}"
                )
        if self.means_init is not None:
            m = _float_array("means_init", self.means_init)
            if m.shape != (K, self.space.ambient_dim):
                raise ValueError(
                    f"means_init must have shape ({K}, {self.space.ambient_dim}), got {m.shape}"
                )
            _check_moments_fit(self.space, self.space.validate(m, what="means_init"),
                               "means_init")  # finite, non-zero quaternions, not huge

    def _check_warm_start(self) -> bool:
        """The previous fit can be continued: same space, K and covariance layout."""
        K, D = self.n_components, self.space.tangent_dim
        shape = (K, D) if self.covariance_type == "diag" else (K, D, D)
        if self.means_.shape != (K, self.space.ambient_dim) or self.covariances_.shape != shape:
            raise ValueError(
                f"warm_start: the previous fit has means {self.means_.shape} and covariances "
                f"{self.covariances_.shape}, but n_components={K}, covariance_type="
                f"{self.covariance_type!r} and this space need {shape}; set warm_start=False "
                "to refit from scratch")
        return True

    def _check_fitted(self) -> None:
        if not hasattr(self, "means_"):
            raise ValueError("this QGMM is not fitted yet: call fit(X) first")

    def _validate(self, X: ArrayLike | Mapping[str, ArrayLike], what: str = "X") -> Array:
        reader = TABLE_READERS.get(type(X).__name__)
        if reader is not None:  # e.g. a pandas DataFrame: columns by name
            X = reader(X, self.space)
        return self.space.validate(X, what=what)

    # --------------------------------------------------- fitted parameters
    @classmethod
    def from_parameters(
        cls,
        space: Space,
        weights: ArrayLike,
        means: ArrayLike | Mapping[str, ArrayLike],
        covariances: ArrayLike,
        covariance_type: str = "full",
        **params,
    ) -> QGMM:
        """A fitted ``QGMM`` with the given parameters (no data, no EM).

        Parameters
        ----------
        space : Space
        weights : (K,) non-negative, summing to 1 (within ``WEIGHT_SUM_TOLERANCE``),
            at least one positive.
        means : (K, ambient_dim) array or dict ``{name: (K, dim)}``; quaternion
            means (scalar first) are normalised to unit norm.
        covariances : (K, D, D) symmetric positive definite (``"full"``) or (K, D)
            positive variances (``"diag"``), ``D = space.tangent_dim``, in the
            tangent space at each mean (world-frame rotation vectors, rad²).
        covariance_type : {"full", "diag"}
        **params : other constructor arguments (``reg_covar``, ``random_state``, ...).

        Raises
        ------
        ValueError
            naming the argument, the component and what was expected.
        """
        if not isinstance(space, Space):
            raise ValueError(f"space must be a qgmm.Space, got {type(space).__name__}")
        if "n_components" in params:
            raise ValueError("n_components is given by the length of weights")
        w = _as_parameter(weights, "weights")
        if w.ndim != 1 or w.shape[0] < 1:
            raise ValueError(f"weights must be a non-empty 1-D array (K,), got shape {w.shape}")
        model = cls(space, w.shape[0], covariance_type=covariance_type, **params)
        model._set_parameters(*_check_parameters(space, w, means, covariances, covariance_type))
        return model

    def _set_parameters(self, weights: Array, means: Array, covariances: Array) -> None:
        """The one writer of the fitted arrays, their precision Cholesky factors and
        the regression cache; every change gets a new ``version_``.

        The arrays are stored as read-only copies, so an in-place edit of
        ``means_`` raises instead of leaving derived state stale.
        """
        arrays = [np.array(a, dtype=np.float64) for a in (weights, means, covariances)]
        # A singular covariance (reg_covar=0 on identical rows) gets diagonal loading:
        # keep the covariance the densities use, so sample, save and load agree with it.
        arrays[2] = gaussian.regularized_covariances(arrays[2], self.covariance_type, stacklevel=4)
        arrays.append(gaussian.precision_cholesky(arrays[2], self.covariance_type))
        for a in arrays:
            a.flags.writeable = False
        # one assignment: a reader in another thread sees the old or the new set, never a mix
        self._fitted = (*arrays, next(_VERSIONS))
        self._conditioners: dict[Any, Any] = {}

    def _fitted_part(self, index: int):
        try:
            return self.__dict__["_fitted"][index]
        except KeyError:
            raise AttributeError(
                "this QGMM is not fitted yet: call fit(X) or QGMM.from_parameters(...)") from None

    weights_ = property(lambda self: self._fitted_part(0), doc="(K,) component weights.")
    means_ = property(lambda self: self._fitted_part(1),
                      doc="(K, ambient_dim) means (quaternions scalar first).")
    covariances_ = property(lambda self: self._fitted_part(2),
                            doc="(K, D, D) or (K, D) covariances at the means (tangent space).")
    precisions_cholesky_ = property(lambda self: self._fitted_part(3),
                                    doc="Upper Cholesky factors of the precisions (gaussian.py).")
    version_ = property(lambda self: self._fitted_part(4),
                        doc="An int that changes whenever the fitted parameters change (unique "
                            "in the process): key caches of derived data by it.")

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.pop("_conditioners", None)  # derived; rebuilt on use
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if "_fitted" in state:  # unpickled arrays come back writeable: new version
            self._set_parameters(*state["_fitted"][:3])

    # ------------------------------------------------------------------ fit
    @single_blas_thread()  # small matrices: BLAS threads only cost time (see _threads.py)
    def fit(
        self,
        X: ArrayLike | Mapping[str, ArrayLike],
        sample_weight: ArrayLike | None = None,
        callback: Callable[[FitProgress], bool | None] | None = None,
        init_labels: ArrayLike | None = None,
    ) -> QGMM:
        """Fit the mixture by EM.

        Parameters
        ----------
        X : (N, ambient_dim) array or dict ``{name: (N, dim)}``.
        sample_weight : optional (N,) non-negative weights (a weight of 2 counts
            a sample twice).
        callback : called after every EM iteration with a :class:`FitProgress`;
            returning ``True`` stops the fit there (``converged_`` is then False).
        init_labels : optional (N,) integer labels in ``0..K-1`` to initialise from
            (overrides ``init_params``).

        Returns
        -------
        self
        """
        self._check_params()
        from . import distributed  # imports nothing of dask's: only looks whether X is one
        if distributed.is_dask_array(X):
            return distributed.fit(self, X, sample_weight, callback, init_labels)
        X = self._validate(X)
        N, K = X.shape[0], self.n_components
        if N < K:
            raise ValueError(f"X has {N} samples, fewer than n_components={K}")
        weights = _check_sample_weight(sample_weight, N)
        if callback is not None and not callable(callback):
            raise ValueError(f"callback must be a function of one FitProgress, got {callback!r}")
        _check_moments_fit(self.space, X)
        if init_labels is not None:
            init_labels = np.asarray(init_labels)
            if init_labels.shape != (N,) or not np.issubdtype(init_labels.dtype, np.integer) \
                    or init_labels.min() < 0 or init_labels.max() >= K:
                raise ValueError(f"init_labels must be {N} integers in 0..{K - 1}")
        rng = np.random.default_rng(self.random_state)
        warm = self.warm_start and hasattr(self, "means_") and self._check_warm_start()
        n_init = 1 if warm else self.n_init

        best = None
        self._stopped = False
        for init in range(n_init):
            if warm:
                params = (self.weights_.copy(), self.means_.copy(), self.covariances_.copy())
            else:
                params = self._initialize(X, weights, rng, init_labels)
            result = self._em(X, weights, params, callback, init, rng)
            if best is None or result["lower_bound"] > best["lower_bound"]:
                best = result
            if self._stopped:
                break

        assert best is not None  # n_init >= 1 (checked)
        return self._adopt(best, stacklevel=3)

    def _adopt(self, best: dict, stacklevel: int) -> QGMM:
        """Install the best EM run's parameters and record (warning if it did not converge
        and was not stopped); shared by the in-memory and the Dask fit."""
        self._set_parameters(*best["params"])
        self.converged_ = best["converged"]
        self.n_iter_ = best["n_iter"]
        self.lower_bound_ = best["lower_bound"]
        self.history_ = best["history"]
        if not self.converged_ and not self._stopped:
            warnings.warn(
                f"EM did not converge in max_iter={self.max_iter} iterations "
                f"(last change above tol={self.tol}); raise max_iter or tol",
                ConvergenceWarning, stacklevel=stacklevel)
        return self

    def fit_predict(self, X: ArrayLike | Mapping[str, ArrayLike], **fit_kwargs) -> NDArray:
        """Fit, then return the most likely component of each sample."""
        return self.fit(X, **fit_kwargs).predict(X)

    def _em(self, X, weights, params, callback, init, rng) -> dict:
        K, N = self.n_components, X.shape[0]
        # The (K, N) responsibilities kept for pass 2 when they fit the budget (otherwise
        # pass 2 recomputes them chunk by chunk: same numbers, more time), allocated once
        # per run: a fresh 128 MB array per iteration cost 0.1 s of page faults at N = 10^6.
        kept = np.empty((K, N)) if K * N * 8 <= RESPONSIBILITY_BYTES else None
        return self._iterate(lambda p: self._em_step(X, weights, p, kept),
                             lambda p: self._mean_log_likelihood(X, weights, p),
                             params, callback, init)

    def _iterate(self, step, score, params, callback, init: int) -> dict:
        """EM iterations from ``params``: ``step(params) -> (mean log-likelihood, params)``
        until the change is below ``tol``, ``max_iter`` or a stop from ``callback``;
        ``score(params)`` gives the final likelihood. Shared by the in-memory and the
        Dask fit, which differ only in how a step passes over the data."""
        history: list[float] = []
        converged = False
        previous = -np.inf
        n_iter = 0
        for it in range(1, self.max_iter + 1):
            n_iter = it
            ll, params = step(params)
            history.append(ll)
            if self.verbose:
                print(f"[qgmm] init {init} iteration {it:4d}  mean log-likelihood {ll: .6f}",
                      flush=True)
            if callback is not None:
                w, m, c = params
                stop = callback(FitProgress(it, ll, w.copy(), m.copy(), c.copy(), init))
                if stop is True:
                    self._stopped = True
                    break
            if abs(ll - previous) < self.tol:
                converged = True
                break
            previous = ll
        # The recorded likelihood is at the parameters before the last M-step
        # (as scikit-learn); score once more so lower_bound_ matches the result.
        final = score(params)
        return {"params": params, "lower_bound": final, "converged": converged,
                "n_iter": n_iter, "history": history}

    # ------------------------------------------------------- EM internals
    def _chunks(self, N: int):
        step = int(self.chunk_size)
        for start in range(0, N, step):
            yield slice(start, min(start + step, N))

    def _em_step(self, X: Array, weights: Array, params, stored: Array | None
                 ) -> tuple[float, tuple]:
        """One E-step + M-step. Returns the mean log-likelihood and the new parameters.

        ``stored``: a ``(K, N)`` work array for the responsibilities, or None to recompute
        them in pass 2.
        """
        space, K = self.space, self.n_components
        pi, means, covs = params
        prec = gaussian.precision_cholesky(covs, self.covariance_type)
        log_det = gaussian.log_det_precision(prec, self.covariance_type)
        log_pi = np.log(np.maximum(pi, 1e-300))
        N = X.shape[0]
        estep = _EStep(Charts(space, means), prec, log_det, log_pi, self.covariance_type)
        stats = _MomentStats(space, K)
        ll_sum = 0.0
        worst = _WorstSamples(K)
        fused = kernels.compiled()  # numba kernels, or None for the numpy path below
        if fused is not None:
            ll_sum, stored, log_norm = fused.em_first_pass(space, estep, X, weights, stats,
                                                           stored is not None, out=stored)
            worst.add_later(log_norm)  # the whole pass's values: sorted only if a component died
        else:
            for sl in self._chunks(N):
                XT = np.ascontiguousarray(X[sl].T)
                r, log_norm = estep(XT)
                if stored is not None:
                    stored[:, sl] = r
                w = weights[sl]
                ll_sum += float(w @ log_norm)
                stats.add_first(XT, r * w)
                worst.add(log_norm, sl.start)
        total = float(weights.sum())
        if stored is not None:
            def resp(sl):
                return stored[:, sl]
        elif fused is not None:
            def resp(sl):
                return fused.responsibilities(space, estep, X[sl])[0]
        else:
            def resp(sl):
                return estep(np.ascontiguousarray(X[sl].T))[0]
        new_pi, new_means, dead = stats.means(total)
        for _ in range(self.karcher_steps):
            new_means = self._karcher_step(X, weights, resp, new_means, dead)
        if fused is not None:
            second = fused.em_second_moments(space, X, weights, new_means, self.covariance_type,
                                             stored, estep)
            new_covs = self._finish_covariances(second, stats.nk)
        else:
            new_covs = self._covariances(X, weights, resp, new_means, stats.nk)
        if dead.any():
            new_pi, new_means, new_covs = self._reseed(X, dead, worst, new_pi, new_means, new_covs)
        return ll_sum / total, (new_pi, new_means, new_covs)

    def _covariances(self, X, weights, resp, means, nk) -> Array:
        """Σ_k about ``means``; ``resp(slice)`` gives the (K, n) responsibilities of a chunk."""
        space, K, D = self.space, self.n_components, self.space.tangent_dim
        diag = self.covariance_type == "diag"
        second = np.zeros((K, D) if diag else (K, D, D))
        charts = Charts(space, means)
        for sl in self._chunks(X.shape[0]):
            Z = charts.tangent(np.ascontiguousarray(X[sl].T))  # (K, D, n)
            rw = resp(sl) * weights[sl]
            weighted = Z * rw[:, None, :]
            if diag:
                second += np.einsum("kdn,kdn->kd", weighted, Z)
            else:
                second += np.matmul(weighted, np.swapaxes(Z, 1, 2))
        return self._finish_covariances(second, nk)

    def _finish_covariances(self, second, nk) -> Array:
        """Σ_k from the weighted second moments ``(K, D, D)`` or ``(K, D)`` and ``N_k``."""
        safe_nk = np.maximum(nk, 1e-300)
        if self.covariance_type == "diag":
            return second / safe_nk[:, None] + self.reg_covar
        return second / safe_nk[:, None, None] + self.reg_covar * np.eye(second.shape[1])

    def _karcher_step(self, X, weights, resp, means, dead) -> Array:
        space = self.space
        first = np.zeros((self.n_components, space.tangent_dim))
        nk = np.zeros(self.n_components)
        charts = Charts(space, means)
        for sl in self._chunks(X.shape[0]):
            Z = charts.tangent(np.ascontiguousarray(X[sl].T))
            rw = resp(sl) * weights[sl]
            first += np.einsum("kn,kdn->kd", rw, Z)
            nk += rw.sum(axis=1)
        step = first / np.maximum(nk, 1e-300)[:, None]
        step[dead] = 0.0
        for name in space.euclidean_names:  # Euclidean means are exact already
            step[:, space.tangent_columns(name)] = 0.0
        return exp_at(space, means, step)

    def _reseed(self, X, dead, worst, pi, means, covs):
        """Put dead components on the worst-explained samples."""
        idx = worst.indices()[: int(dead.sum())]
        alive = ~dead
        if alive.any():
            spread = np.average(covs[alive], axis=0, weights=pi[alive])
        else:
            spread = covs.mean(axis=0)
        means, covs, pi = means.copy(), covs.copy(), pi.copy()
        for k, i in zip(np.flatnonzero(dead), idx, strict=False):
            means[k] = X[i]
            covs[k] = spread
            pi[k] = 1.0 / X.shape[0]
        pi /= pi.sum()
        warnings.warn(
            f"components {np.flatnonzero(dead).tolist()} had (almost) no samples and were "
            "re-seeded on the worst-explained samples", DegenerateComponentWarning, stacklevel=4)
        return pi, means, covs

    def _mean_log_likelihood(self, X, weights, params) -> float:
        pi, means, covs = params
        estep = self._scorer(pi, means, gaussian.precision_cholesky(covs, self.covariance_type))
        fused = kernels.compiled()
        if fused is not None:
            values = fused.log_likelihood(self.space, estep, X)
            return float(weights @ values) / float(weights.sum())
        total = 0.0
        for sl in self._chunks(X.shape[0]):
            total += float(weights[sl] @ estep(np.ascontiguousarray(X[sl].T))[1])
        return total / float(weights.sum())

    def _scorer(self, pi, means, prec) -> _EStep:
        """The E-step at given parameters, set up once for all chunks."""
        with np.errstate(divide="ignore"):
            log_pi = np.log(pi)
        log_det = gaussian.log_det_precision(prec, self.covariance_type)
        return _EStep(Charts(self.space, means), prec, log_det, log_pi, self.covariance_type)

    # ------------------------------------------------------ initialisation
    def _initialize(self, X, weights, rng, init_labels):
        K, N = self.n_components, X.shape[0]
        if init_labels is not None:
            resp = np.zeros((K, N))
            resp[init_labels, np.arange(N)] = 1.0
            return self._params_from_resp(X, weights, resp)
        sub = rng.choice(N, INIT_MAX_SAMPLES, replace=False) if N > INIT_MAX_SAMPLES \
            else np.arange(N)
        Xs, ws = X[sub], weights[sub]
        distance = _JointDistance(self.space, Xs, ws)
        if self.means_init is not None:
            means = self.space.canonicalize(self.space.validate(self.means_init, what="means_init"))
            labels = np.argmin(distance(Xs, means), axis=0)
        elif self.init_params == "kmeans++":
            means, labels = _kmeans(self.space, Xs, ws, K, distance, rng)
        elif self.init_params == "random_from_data":
            pool = np.flatnonzero(ws > 0)
            means = Xs[rng.choice(pool, K, replace=pool.size < K)]
            labels = np.argmin(distance(Xs, means), axis=0)
        else:  # "random": random responsibilities, as scikit-learn
            resp = rng.uniform(size=(K, Xs.shape[0]))
            resp /= resp.sum(axis=0, keepdims=True)
            return self._finish_init(self._params_from_resp(Xs, ws, resp))
        resp = np.zeros((K, Xs.shape[0]))
        resp[labels, np.arange(Xs.shape[0])] = 1.0
        pi, _, covs = self._params_from_resp(Xs, ws, resp, means=means)
        return self._finish_init((pi, means, covs))

    def _finish_init(self, params):
        pi, means, covs = params
        if self.weights_init is not None:
            pi = np.asarray(self.weights_init, dtype=float)
            pi = pi / pi.max()  # no overflow of the sum for weights near 1e308
            pi = pi / pi.sum()
        if self.means_init is not None:
            means = self.space.canonicalize(self.space.validate(self.means_init, what="means_init"))
        return pi, means, covs

    def _params_from_resp(self, X, weights, resp, means=None):
        """M-step from given responsibilities ``(K, N)``; empty components get the data spread."""
        stats = _MomentStats(self.space, self.n_components)
        for sl in self._chunks(X.shape[0]):
            stats.add_first(np.ascontiguousarray(X[sl].T), resp[:, sl] * weights[sl])
        pi, fitted_means, dead = stats.means(float(weights.sum()))
        means = fitted_means if means is None else means
        covs = self._covariances(X, weights, lambda sl: resp[:, sl], means, stats.nk)
        if dead.any():
            spread = self._covariances(X, weights, lambda sl: np.ones((1, sl.stop - sl.start)),
                                       means[:1], np.array([weights.sum()]))
            covs[dead] = spread[0]
            pi = np.where(dead, 1.0 / X.shape[0], pi)
            pi /= pi.sum()
        return pi, means, covs

    # -------------------------------------------------------------- scoring
    def _log_joint_all(self, X: Array) -> Array:
        self._check_fitted()
        estep = self._scorer(self.weights_, self.means_, self.precisions_cholesky_)
        fused = kernels.compiled()
        if fused is not None:
            out = fused.log_joint(self.space, estep, X)
            # Samples whose distance to every component overflows: the numpy path finds
            # their nearest component (gaussian.log_density_stack).
            far = np.flatnonzero(~np.isfinite(out).any(axis=0) | np.isnan(out).any(axis=0))
            if far.size:
                out[:, far] = estep.log_joint(np.ascontiguousarray(X[far].T))
            return out
        out = np.empty((self.n_components, X.shape[0]))
        for sl in self._chunks(X.shape[0]):
            out[:, sl] = estep.log_joint(np.ascontiguousarray(X[sl].T))
        return out

    def score_samples(self, X: ArrayLike | Mapping[str, ArrayLike]) -> Array:
        """Log density of each sample, ``(N,)``, w.r.t. the tangent coordinates
        (Lebesgue measure on the Euclidean columns and on rotation vectors)."""
        X = self._validate(X)
        fused = kernels.compiled()
        if fused is not None:  # log-sum-exp in the kernel: no (K, N) array
            self._check_fitted()
            estep = self._scorer(self.weights_, self.means_, self.precisions_cholesky_)
            values = fused.log_likelihood(self.space, estep, X)
            far = np.flatnonzero(~np.isfinite(values))  # overflowed: see _log_joint_all
            if far.size:
                values[far] = gaussian.normalize_log_in_place(
                    estep.log_joint(np.ascontiguousarray(X[far].T)))
            return values
        return gaussian.normalize_log_in_place(self._log_joint_all(X))

    def score(self, X: ArrayLike | Mapping[str, ArrayLike],
              sample_weight: ArrayLike | None = None) -> float:
        """(Weighted) mean log density of the samples."""
        values = self.score_samples(X)
        w = _check_sample_weight(sample_weight, values.shape[0])
        with np.errstate(over="ignore", invalid="ignore"):
            return _finite_total(float(w @ values / w.sum()), "score")

    def predict_proba(self, X: ArrayLike | Mapping[str, ArrayLike]) -> Array:
        """Posterior probability of each component for each sample, ``(N, K)``."""
        resp = self._log_joint_all(self._validate(X))
        gaussian.normalize_log_in_place(resp)
        return resp.T

    def predict(self, X: ArrayLike | Mapping[str, ArrayLike]) -> NDArray[np.intp]:
        """Most likely component of each sample, ``(N,)``."""
        return np.argmax(self._log_joint_all(self._validate(X)), axis=0)

    def n_parameters(self) -> int:
        """Free parameters: K-1 weights, K means (3 per quaternion), K covariances."""
        K, D = self.n_components, self.space.tangent_dim
        cov = D if self.covariance_type == "diag" else D * (D + 1) // 2
        return (K - 1) + K * D + K * cov

    def bic(self, X: ArrayLike | Mapping[str, ArrayLike]) -> float:
        """Bayesian information criterion ``-2 log L + p log N`` (lower is better)."""
        values = self.score_samples(X)
        with np.errstate(over="ignore", invalid="ignore"):
            return _finite_total(float(-2.0 * values.sum() + self.n_parameters()
                                       * np.log(values.shape[0])), "bic")

    def aic(self, X: ArrayLike | Mapping[str, ArrayLike]) -> float:
        """Akaike information criterion ``-2 log L + 2 p`` (lower is better)."""
        values = self.score_samples(X)
        with np.errstate(over="ignore", invalid="ignore"):
            return _finite_total(float(-2.0 * values.sum() + 2.0 * self.n_parameters()), "aic")

    # ------------------------------------------------------------- sampling
    def sample(self, n_samples: int = 1, random_state: int | np.random.Generator | None = None
               ) -> tuple[Array, NDArray[np.intp]]:
        """Draw samples: ``(X (n, ambient_dim), labels (n,))``.

        Each sample is ``exp`` of a tangent vector drawn from ``N(0, Σ_k)`` at
        the mean of a component drawn with probability ``weights_``.
        ``random_state`` defaults to the model's.
        """
        self._check_fitted()
        _check_int("n_samples", n_samples, 1)
        _check_random_state("random_state", random_state)
        rng = np.random.default_rng(self.random_state if random_state is None else random_state)
        labels = rng.choice(self.n_components, size=n_samples, p=self.weights_)
        Z = rng.standard_normal((n_samples, self.space.tangent_dim))
        # z = U⁻ᵀ e has covariance (U Uᵀ)⁻¹ = Σ for the precision Cholesky factor U: the
        # factor the densities use, which exists for every covariance fit or load accepted.
        prec = self.precisions_cholesky_
        with np.errstate(over="ignore", invalid="ignore"):
            if self.covariance_type == "diag":
                Z /= prec[labels]
            else:
                for k in range(self.n_components):
                    members = np.flatnonzero(labels == k)
                    if members.size:
                        Z[members] = scipy.linalg.solve_triangular(
                            prec[k], Z[members].T, trans="T", lower=False).T
        if not np.all(np.isfinite(Z)):
            raise ValueError("cannot sample: the model's covariances overflow float64 "
                             f"(largest variance {np.max(self.covariances_):.3g})")
        X = exp_at(self.space, self.means_[labels], Z)
        if not np.all(np.isfinite(X)):
            raise ValueError("cannot sample: means plus deviations overflow float64 "
                             "(means or covariances near 1e308)")
        return X, labels

    # ------------------------------------------------------------ marginals
    def marginal(self, names: Sequence[str]) -> QGMM:
        """The mixture of a subset of the variables (exact in each component's chart).

        Returns a fitted ``QGMM`` over ``space.subspace(names)``, e.g.
        ``model.marginal(["position"]).score_samples(P)`` is the density of
        positions.
        """
        self._check_fitted()
        if isinstance(names, str):
            names = [names]
        if not isinstance(names, Sequence) or not all(isinstance(n, str) for n in names):
            raise ValueError(f"names must be a variable name or a list of names among "
                             f"{list(self.space.names)}, got {names!r}")
        sub = self.space.subspace(names)
        t_idx = self.space.tangent_index(names)
        if self.covariance_type == "diag":
            covs = self.covariances_[:, t_idx]
        else:
            covs = self.covariances_[:, t_idx][:, :, t_idx]
        return self._like(sub, self.weights_, self.means_[:, self.space.ambient_index(names)],
                          covs, self.covariance_type)

    def _like(self, space: Space, weights, means, covariances, covariance_type: str) -> QGMM:
        """A fitted model with this one's hyperparameters and the given parameters."""
        params = {n: v for n, v in self.get_params().items()
                  if n not in ("space", "n_components", "covariance_type", "means_init")}
        if params["weights_init"] is not None and len(params["weights_init"]) != len(weights):
            params["weights_init"] = None
        return QGMM.from_parameters(space, weights, means, covariances, covariance_type, **params)

    # ----------------------------------------------------------- regression
    def regress(self, inputs: Mapping[str, ArrayLike], output: str | Sequence[str],
                covariance: bool = True):
        """Gaussian mixture regression: the distribution of ``output`` given ``inputs``.

        Parameters
        ----------
        inputs : dict ``{name: (M, dim) or (dim,)}`` of observed variables
            (Euclidean or quaternion). A single unbatched query gives unbatched results.
        output : a variable name or a list of names, disjoint from the inputs.

        Returns
        -------
        :class:`qgmm.regression.Regression` with ``mean (M, a_out)`` (canonical
        quaternions), ``covariance (M, t_out, t_out)`` in the tangent space at
        the mean (world-frame rotation vectors for quaternions) and
        ``responsibilities (M, K)``. ``covariance=False`` skips the covariance
        (it is then ``None``) for speed.
        """
        from .regression import regress

        self._check_fitted()
        return regress(self, inputs, output, covariance)

    def condition(self, inputs: Mapping[str, ArrayLike],
                  output: str | Sequence[str] | None = None) -> QGMM:
        """The conditional mixture of ``output`` given ONE query (as gmr's ``GMM.condition``).

        Parameters
        ----------
        inputs : dict ``{name: (dim,)}`` of observed values (one query; Euclidean
            or quaternion variables).
        output : a variable name, a list of names, or ``None`` for every variable
            not in ``inputs``.

        Returns
        -------
        QGMM over ``space.subspace(output)`` with the same K: weights are the
        responsibilities ``h_k`` of the query (as in :meth:`regress`), means the
        per-component predictions ``y_k`` (quaternions: ``exp`` of the conditional
        tangent mean at the component mean) and covariances the Schur complements
        ``S_k``, re-expressed in the chart at ``y_k`` (``J S_k Jᵀ`` with ``J`` the
        chart-change differential, :func:`qgmm.regression.chart_jacobian`; see
        docs/model.md). Its significant components are the modes of a multimodal
        answer; :meth:`regress` blends them into one.
        """
        from .regression import condition

        self._check_fitted()
        return condition(self, inputs, output)

    def transform(self, rotation: ArrayLike, translation: ArrayLike = (0.0, 0.0, 0.0)) -> QGMM:
        """The model of the poses moved by the rigid transform ``T = (rotation, translation)``.

        ``T`` acts on the left: ``position' = R(r) position + t`` and
        ``q' = r ⊗ q`` for the model's quaternion variable; other variables (time)
        are unchanged. Exact in the world-frame chart: means move as the poses, and
        each covariance's position and rotation-vector blocks (with their cross
        terms) are rotated by ``R(r)``; ``score_samples`` of moved data under the
        moved model equals the original scores.

        Parameters
        ----------
        rotation : (4,) quaternion ``[w, x, y, z]`` (normalised; ``r`` and ``-r`` give
            the same model) or a scipy ``Rotation``.
        translation : (3,) in the units of ``position``.

        Returns
        -------
        QGMM with full covariances (a diagonal model's rotated covariances are not
        diagonal), the same space, weights and hyperparameters.

        Raises
        ------
        ValueError
            when the space has no 3-D variable named ``position`` or not exactly one
            quaternion variable (naming what is missing), or for a bad transform.
        """
        from .transform import transform_model

        return transform_model(self, rotation, translation)

    # ------------------------------------------------------------------ io
    def save(self, path) -> None:
        """Write the model to a JSON file that :func:`qgmm.load` reads back exactly."""
        from .io import save_model  # io builds on this module; import on use

        save_model(self, path)

    def __repr__(self) -> str:
        fitted = f", fitted, log-likelihood {self.lower_bound_:.4g}" if hasattr(
            self, "lower_bound_") else ""
        return f"QGMM({self.space!r}, n_components={self.n_components}{fitted})"


# ---------------------------------------------------------------- helpers
class _EStep:
    """Responsibilities of chunks at fixed parameters (pass 1 of EM, and its recomputation)."""

    def __init__(self, charts: Charts, prec: Array, log_det: Array, log_pi: Array,
                 covariance_type: str) -> None:
        self.charts, self.prec, self.log_det = charts, prec, log_det
        self.log_pi, self.covariance_type = log_pi, covariance_type

    def log_joint(self, XT: Array) -> Array:
        """``(K, n)`` values ``log pi_k + log N(z_k(x); 0, Σ_k)`` of the transposed chunk."""
        out = gaussian.log_density_stack(self.charts.tangent(XT), self.prec,
                                         self.covariance_type, self.log_det)
        out += self.log_pi[:, None]
        return out

    def __call__(self, XT: Array) -> tuple[Array, Array]:
        """``(r (K, n), log-likelihood (n,))`` of the transposed chunk ``XT (a, n)``."""
        r = self.log_joint(XT)
        return r, gaussian.normalize_log_in_place(r)  # r becomes the responsibilities


def _as_parameter(value, what: str) -> Array:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what}: expected numeric data ({exc})") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} has non-finite values")
    return arr


def _check_parameters(space: Space, weights: Array, means, covariances, covariance_type: str
                      ) -> tuple[Array, Array, Array]:
    """Check mixture parameters for ``QGMM.from_parameters``; returns float64 arrays."""
    K, D = weights.shape[0], space.tangent_dim
    if np.any(weights < 0):
        raise ValueError(f"weights must be non-negative; component {np.argmin(weights)} has "
                         f"{weights.min()}")
    if abs(weights.sum() - 1.0) > WEIGHT_SUM_TOLERANCE:
        raise ValueError(f"weights must sum to 1, got {weights.sum()!r}")
    if not isinstance(means, Mapping):
        means = _as_parameter(means, "means")
        if means.shape != (K, space.ambient_dim):
            cols = " ".join(space.column_names())
            raise ValueError(f"means must have shape (K={K}, {space.ambient_dim}) with columns "
                             f"[{cols}], got {means.shape}")
    means = space.validate(means, what="means")  # names the variable; normalises quaternions
    if means.shape[0] != K:
        raise ValueError(f"means has {means.shape[0]} rows, expected K={K} (len(weights))")
    covs = _as_parameter(covariances, "covariances")
    expected = (K, D) if covariance_type == "diag" else (K, D, D)
    if covs.shape != expected:
        raise ValueError(f"covariances must have shape {expected} for covariance_type="
                         f"{covariance_type!r} (tangent dimension {D}), got {covs.shape}")
    if covariance_type == "diag":
        bad = np.argwhere(covs <= 0)
        if bad.size:
            raise ValueError(f"covariances[{bad[0][0]}] has a non-positive variance "
                             f"{covs[tuple(bad[0])]} in column {bad[0][1]}")
        return weights, means, covs
    scale = np.sqrt(np.abs(np.einsum("kii->ki", covs)))
    asym = np.abs(covs - np.swapaxes(covs, 1, 2)) - SYMMETRY_TOLERANCE * (
        scale[:, :, None] * scale[:, None, :])
    if np.any(asym > 0):
        k = int(np.argwhere(asym > 0)[0][0])
        raise ValueError(f"covariances[{k}] is not symmetric")
    try:
        np.linalg.cholesky(covs)
    except np.linalg.LinAlgError:
        # Singular to rounding (a fit with reg_covar=0 on degenerate data) is loaded with
        # the diagonal loading and warning of gaussian.precision_cholesky; indefinite is not.
        eig = np.linalg.eigvalsh(covs)
        indefinite = np.flatnonzero(eig[:, 0] < -1e-12 * np.maximum(eig[:, -1], 0.0))
        if indefinite.size or np.any(eig[:, -1] <= 0):
            k = int(indefinite[0]) if indefinite.size else int(np.argmin(eig[:, -1]))
            raise ValueError(f"covariances[{k}] is not positive definite (smallest eigenvalue "
                             f"{eig[k, 0]:.3g})") from None
    return weights, means, covs


def _check_int(name: str, value, minimum: int) -> None:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")


def _finite_total(value: float, what: str) -> float:
    if not np.isfinite(value):
        raise ValueError(f"{what}: the total log-likelihood of X overflows float64 (samples "
                         "astronomically far from every component)")
    return value


def _check_number(name: str, value) -> None:
    """A finite, non-negative real scalar (not a bool, string or array)."""
    ok = not isinstance(value, (bool, np.bool_)) and isinstance(
        value, (int, float, np.integer, np.floating))
    if ok:
        try:
            ok = bool(np.isfinite(float(value)) and value >= 0)
        except OverflowError:  # an int beyond the float range
            ok = False
    if not ok:
        raise ValueError(f"{name} must be a non-negative number, got {value!r:.80}")


def _check_random_state(name: str, value) -> None:
    """What ``np.random.default_rng`` accepts that can be stated plainly: ``None``, an
    integer >= 0, a ``Generator``, ``BitGenerator`` or ``SeedSequence``."""
    if value is None or isinstance(value, (np.random.Generator, np.random.BitGenerator,
                                           np.random.SeedSequence)):
        return
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or value < 0:
        raise ValueError(f"{name} must be None, an integer >= 0 or a numpy Generator, "
                         f"got {value!r}")


def _float_array(name: str, value) -> Array:
    if np.iscomplexobj(value):
        raise ValueError(f"{name} must be real numbers, got complex values")
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name} must be an array of numbers, got {value!r:.80}") from None


#: Largest Euclidean value EM accepts: beyond it second moments overflow float64.
MAX_ABS_VALUE = 1e150


def _check_moments_fit(space: Space, X: Array, what: str = "X") -> None:
    """EM sums squared deviations: values beyond ``MAX_ABS_VALUE`` would overflow them."""
    for name in space.euclidean_names:
        block = X[:, space.columns(name)]
        big = np.flatnonzero(np.max(np.abs(block), axis=1) > MAX_ABS_VALUE)
        if big.size:
            raise ValueError(
                f"{what}: variable {name!r} has a value of {block[big[0]].max():.3g} at row "
                f"{big[0]}; values beyond ±{MAX_ABS_VALUE:g} overflow the covariances "
                "(rescale the data, e.g. to other units)")


def _check_sample_weight(sample_weight, N: int) -> Array:
    if sample_weight is None:
        return np.ones(N)
    w = _float_array("sample_weight", sample_weight)
    if w.shape != (N,):
        raise ValueError(f"sample_weight must have shape ({N},), got {w.shape}")
    bad = np.flatnonzero(~np.isfinite(w) | (w < 0))
    if bad.size:
        raise ValueError(f"sample_weight must be finite and non-negative; row {bad[0]} "
                         f"is {w[bad[0]]}")
    top = w.max()
    if top <= 0:
        raise ValueError("sample_weight sums to zero")
    with np.errstate(over="ignore"):
        total = w.sum()
    if not np.isfinite(total) or total < 1e-250:  # rescale: only ratios matter
        w = w / top
    return w


_PAIRS = np.triu_indices(4)  # the 10 distinct entries of a symmetric 4x4 matrix


class _MomentStats:
    """First-pass sufficient statistics summed over chunks: ``N_k``, Euclidean
    sums and Markley scatter matrices ``Σ r q qᵀ``.

    All of them are one matrix product per chunk, ``rw @ F``, with the feature
    rows ``F = [1, e, q_i q_j (i <= j), ...]``.
    """

    def __init__(self, space: Space, K: int) -> None:
        self.space = space
        self.K = K
        self.nk = np.zeros(K)
        self.sums = np.zeros((K, space.ambient_dim))
        self.scatter = {n: np.zeros((K, 4, 4)) for n in space.quaternion_names}

    def add_first(self, XT: Array, rw: Array) -> None:
        """``rw`` (K, n): responsibilities times sample weights for the transposed chunk
        ``XT`` (a, n)."""
        space = self.space
        rows = [np.ones((1, XT.shape[1]))]
        for name in space.euclidean_names:
            rows.append(XT[space.columns(name)])
        for name in space.quaternion_names:
            q = XT[space.columns(name)]
            rows.append(q[_PAIRS[0]] * q[_PAIRS[1]])
        F = np.concatenate(rows, axis=0)  # (f, n)
        moments = rw @ F.T  # (K, f)
        self.nk += moments[:, 0]
        col = 1
        for name in space.euclidean_names:
            c = space.columns(name)
            d = c.stop - c.start
            self.sums[:, c] += moments[:, col:col + d]
            col += d
        for scatter in self.scatter.values():
            upper = moments[:, col:col + 10]
            scatter[:, _PAIRS[0], _PAIRS[1]] += upper
            scatter[:, _PAIRS[1], _PAIRS[0]] = scatter[:, _PAIRS[0], _PAIRS[1]]
            col += 10

    def means(self, total: float) -> tuple[Array, Array, NDArray[np.bool_]]:
        """Weights, means and the mask of components too empty to estimate."""
        dead = self.nk < max(1e-8 * total, 10 * np.finfo(float).tiny)
        pi = self.nk / total
        means = np.zeros_like(self.sums)
        safe = np.where(dead, 1.0, self.nk)
        for name in self.space.euclidean_names:
            c = self.space.columns(name)
            means[:, c] = self.sums[:, c] / safe[:, None]
        for name, scatter in self.scatter.items():
            means[:, self.space.columns(name)] = quat.markley_from_scatter(scatter)
        return pi, means, dead


class _WorstSamples:
    """Indices of the K samples with the lowest log-likelihood seen so far."""

    def __init__(self, K: int) -> None:
        self.K = K
        self.values = np.empty(0)
        self.index = np.empty(0, dtype=np.intp)
        self.pending: Array | None = None

    def add(self, log_norm: Array, offset: int) -> None:
        k = min(self.K, log_norm.shape[0])
        part = np.argpartition(log_norm, k - 1)[:k]
        values = np.concatenate([self.values, log_norm[part]])
        index = np.concatenate([self.index, part + offset])
        keep = np.argsort(values, kind="stable")[: self.K]
        self.values, self.index = values[keep], index[keep]

    def add_later(self, log_norm: Array) -> None:
        """``add(log_norm, 0)`` when the indices are first asked for: a partition of all N
        values costs ~7 ms per 10^6 samples, and only an iteration with a dead component needs
        it."""
        self.pending = log_norm

    def indices(self) -> NDArray[np.intp]:
        if self.pending is not None:
            pending, self.pending = self.pending, None
            self.add(pending, 0)
        return self.index


class _JointDistance:
    """Squared joint distance ``|e - m|²/scale² + Σ_j angle(mu_j, q_j)²`` for k-means."""

    def __init__(self, space: Space, X: Array, weights: Array) -> None:
        self.space = space
        scale = np.ones(space.ambient_dim)
        for name in space.euclidean_names:
            c = space.columns(name)
            sd = np.sqrt(np.average((X[:, c] - np.average(X[:, c], axis=0, weights=weights)) ** 2,
                                    axis=0, weights=weights))
            scale[c] = np.where(sd > 0, sd, 1.0)
        self.scale = scale

    def __call__(self, X: Array, centers: Array) -> Array:
        """(K, n) squared distances of samples ``X`` (n, a) to ``centers`` (K, a)."""
        out = np.zeros((centers.shape[0], X.shape[0]))
        for name in self.space.euclidean_names:
            c = self.space.columns(name)
            diff = (X[None, :, c] - centers[:, None, c]) / self.scale[c]
            out += np.einsum("knd,knd->kn", diff, diff)
        for name in self.space.quaternion_names:
            c = self.space.columns(name)
            # angle = 2 acos|<mu, q>|, written with atan2 for precision
            dots = np.abs(centers[:, c] @ X[:, c].T)
            dots = np.minimum(dots, 1.0)
            out += (2.0 * np.arctan2(np.sqrt(np.maximum(1.0 - dots**2, 0.0)), dots)) ** 2
        return out


def _kmeans(space: Space, X: Array, weights: Array, K: int, distance: _JointDistance,
            rng: np.random.Generator, n_lloyd: int = 10) -> tuple[Array, NDArray[np.intp]]:
    """Greedy k-means++ seeding then Lloyd iterations with the joint distance.

    Greedy as scikit-learn's ``_kmeans_plusplus``: each new centre is the best of
    ``2 + int(ln K)`` candidates drawn with probability ∝ weight x squared distance
    to the closest centre so far (the one that lowers the total most).
    """
    N = X.shape[0]
    p = weights / weights.sum()
    n_trials = 2 + int(np.log(K))
    centers = np.empty((K, X.shape[1]))
    centers[0] = X[rng.choice(N, p=p)]
    closest = distance(X, centers[:1])[0]
    for k in range(1, K):
        mass = np.cumsum(closest * weights)
        total = mass[-1]
        if total <= 0:  # fewer distinct points than components
            candidates = rng.choice(N, size=n_trials, p=p)
        else:
            candidates = np.minimum(np.searchsorted(mass, rng.uniform(size=n_trials) * total),
                                    N - 1)
        trial = np.minimum(closest[None, :], distance(X, X[candidates]))  # (n_trials, N)
        best = int(np.argmin(trial @ weights))
        centers[k] = X[candidates[best]]
        closest = trial[best]
    labels = np.argmin(distance(X, centers), axis=0)
    for _ in range(n_lloyd):
        resp = np.zeros((K, N))
        resp[labels, np.arange(N)] = weights
        stats = _MomentStats(space, K)
        stats.add_first(np.ascontiguousarray(X.T), resp)
        _, new_centers, dead = stats.means(float(weights.sum()))
        new_centers[dead] = centers[dead]
        centers = new_centers
        new_labels = np.argmin(distance(X, centers), axis=0)
        if np.array_equal(new_labels, labels):
            break
        labels = new_labels
    return centers, labels
