"""Which grasps of an object can a robot reach? A grasp model meets a reach model.

:func:`reachable_grasps` combines a model of a robot's reachable space (hand
poses in the robot's base frame, e.g. fitted to ``Robot.sample_reachable``)
with a model of an object's grasps (hand poses in the object's frame, e.g.
fitted to :func:`qgmm.grasps.antipodal_grasps`) for the object at a world
pose ``T = (position, quaternion)``, following the paper's use case: "a robot
can calculate if any graspable part of the object lies inside its reachable
space".

**Reachable** means: the reach model's log-density at the pose is above a
threshold ``tau``. The rule for ``tau`` (:func:`reach_threshold`): the
``level`` quantile (default 1 %) of the reach model's log-density over its
training data when it is given (``reach_data``), otherwise over 20 000 poses
sampled from the reach model itself (seeded, cached per model). So with
``level=0.01``, 99 % of what the model was built from counts as reachable.

What is computed how:

- The grasp model is moved to the object's pose exactly with
  :meth:`QGMM.transform` (closed form).
- The probability that a grasp drawn from grasp component ``k`` is reachable,
  ``P_k = P(log p_reach(x) > tau)``, has no closed form (a Gaussian integrated
  over a super-level set of a mixture): it is a **Monte Carlo** estimate from
  ``ceil(n_samples / K_grasp)`` draws of the transformed component
  (stratified: every component gets the same number of draws), with its
  binomial standard error. The overall fraction is ``sum_k w_k P_k``.
- The best grasp is the reachable draw with the highest grasp density; when
  the reach model is a QGMM it is then **refined on the product density**
  ``p_grasp p_reach`` (the product mixture of :func:`qgmm.product`, of the
  components of either model that carry its density at the draw, at most 4
  each): a few mean-shift (fixed-point) steps of that mixture in the tangent
  chart at the current pose, each kept only if the product density rises and
  the pose stays reachable. With ``overlap=True`` the result also carries the
  full product's log normaliser ``log ∫ p_grasp p_reach`` (closed form up to
  the product's Laplace step), a smooth score of how well the two models
  overlap.

Speed: with the default ``n_samples=2000`` a call costs about one scoring of
2000 poses under the reach model plus the product (see
``benchmarks/bench_grasps.py`` and ``benchmarks/results/grasps.md``), for
use in a live drag loop. Pass a fixed ``random_state`` there: the same draws
(common random numbers) then make the estimate move smoothly with the object.
"""

from __future__ import annotations

import hashlib
import weakref
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import gaussian
from . import quaternion as quat
from .tangent import exp_at, log_from

if TYPE_CHECKING:
    from .mixture import QGMM

__all__ = ["reachable_grasps", "reach_threshold", "ReachableGrasps"]

Array = NDArray[np.float64]
#: Poses drawn from the reach model for the default threshold rule.
THRESHOLD_SAMPLES = 20_000
_THRESHOLD_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


@dataclass
class ReachableGrasps:
    """Result of :func:`reachable_grasps` (world frame, metres, quaternions scalar first).

    Attributes
    ----------
    fraction : probability that a grasp drawn from the grasp model (at the
        object's pose) is reachable, ``sum_k w_k per_component[k]``.
    per_component : (K_grasp,) that probability per grasp component.
    standard_error : (K_grasp,) Monte Carlo standard errors of ``per_component``.
    fraction_error : standard error of ``fraction``.
    best_position, best_quaternion : (3,), (4,) the best grasp (canonical).
    best_reachable : whether the best grasp is reachable; ``False`` when no
        draw was, and then the best grasp is the draw with the highest reach
        density (the nearest to reachable).
    best_component : grasp component the best grasp was drawn from.
    best_refined : whether the product-density refinement moved it.
    threshold : ``tau``, the reach model's log-density threshold.
    overlap : ``log ∫ p_grasp p_reach`` of the transformed grasp model and the
        reach model (``nan`` if the reach model is not a QGMM).
    grasp_model : the grasp model transformed to the object's pose.
    n_samples : draws per grasp component.
    """

    fraction: float
    per_component: Array
    standard_error: Array
    fraction_error: float
    best_position: Array
    best_quaternion: Array
    best_reachable: bool
    best_component: int
    best_refined: bool
    threshold: float
    overlap: float
    grasp_model: QGMM
    n_samples: int


def _fingerprint(model) -> bytes:
    h = hashlib.blake2b(digest_size=16)
    for name in ("means_", "covariances_", "weights_"):
        value = getattr(model, name, None)
        if isinstance(value, np.ndarray):
            h.update(np.ascontiguousarray(value).tobytes())
    return h.digest()


def reach_threshold(reach_model, level: float = 0.01, data: ArrayLike | None = None,
                    n_samples: int = THRESHOLD_SAMPLES, random_state: int = 0) -> float:
    """The log-density threshold ``tau`` above which a pose counts as reachable.

    ``tau`` is the ``level`` quantile of ``reach_model.score_samples`` over
    ``data`` (the model's training poses, ``(N, ambient_dim)``) when given,
    otherwise over ``n_samples`` poses drawn from the model with
    ``random_state`` (cached per model and parameters; refitting the model
    invalidates the cache).
    """
    level = _check_level(level)
    if data is not None:
        values = np.asarray(reach_model.score_samples(data), dtype=np.float64)
        if values.size == 0:
            raise ValueError("reach_data is empty")
        return float(np.quantile(values, level))
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) \
            or n_samples < 100:
        raise ValueError(f"n_samples must be an integer >= 100, got {n_samples!r}")
    key = (float(level), int(n_samples), int(random_state), _fingerprint(reach_model))
    try:
        cache = _THRESHOLD_CACHE.setdefault(reach_model, {})
    except TypeError:  # not weak-referenceable: no cache
        cache = {}
    if key not in cache:
        X, _ = reach_model.sample(int(n_samples), random_state=random_state)
        cache.clear()
        cache[key] = float(np.quantile(reach_model.score_samples(X), level))
    return cache[key]


def _check_level(level) -> float:
    if isinstance(level, bool) or not isinstance(level, (int, float, np.number)) \
            or not 0.0 < float(level) < 1.0:
        raise ValueError(f"level must be a quantile in (0, 1), got {level!r}")
    return float(level)


def _check_pose(position: ArrayLike, quaternion: ArrayLike) -> tuple[Array, Array]:
    try:
        p = np.asarray(position, dtype=np.float64)
        q = np.asarray(quaternion, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError("the object pose must be numbers: position (3,), quaternion (4,)"
                         ) from None
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"position must be 3 finite numbers (metres), got {p.tolist()}")
    if q.shape != (4,) or not np.all(np.isfinite(q)) or not np.linalg.norm(q) > 1e-12:
        raise ValueError(f"quaternion must be 4 finite numbers [w, x, y, z], not zero, got "
                         f"{q.tolist()}")
    return p, quat.canonical(q / np.linalg.norm(q))


def _check_spaces(reach_model, grasp_model):
    for label, model in (("reach_model", reach_model), ("grasp_model", grasp_model)):
        if getattr(model, "means_", None) is None or not hasattr(model, "space"):
            raise ValueError(f"{label} must be a fitted mixture (fit it first)")
    if not hasattr(grasp_model, "transform"):
        raise ValueError(f"grasp_model must be a qgmm.QGMM (it is transformed to the object's "
                         f"pose), got {type(grasp_model).__name__}")
    if reach_model.space != grasp_model.space:
        raise ValueError(f"reach_model and grasp_model must have the same variables; "
                         f"got {reach_model.space} and {grasp_model.space}")
    space = grasp_model.space
    if "position" not in space.names or space.dim("position") != 3 \
            or len(space.quaternion_names) != 1:
        raise ValueError(f"the models need a 3-D 'position' and one quaternion variable, got "
                         f"{space}")
    return space


def sample_components(model, m: int, rng: np.random.Generator) -> Array:
    """``(K, m, ambient_dim)``: ``m`` draws from each component of a fitted QGMM."""
    K, t = model.n_components, model.space.tangent_dim
    chol = np.linalg.cholesky(gaussian.as_full(model.covariances_, model.covariance_type))
    Z = np.einsum("kij,kmj->kmi", chol, rng.standard_normal((K, m, t)))
    return exp_at(model.space, model.means_[:, None, :], Z)


def reachable_grasps(reach_model, grasp_model, position: ArrayLike, quaternion: ArrayLike,
                     level: float = 0.01, n_samples: int = 2000,
                     random_state: int | np.random.Generator | None = None,
                     threshold: float | None = None, reach_data: ArrayLike | None = None,
                     refine_steps: int = 5, overlap: bool = False) -> ReachableGrasps:
    """How much of an object's grasp model at a world pose lies in a robot's reachable space.

    Parameters
    ----------
    reach_model : fitted mixture of hand poses in the robot's base frame
        (``QGMM``, or a baseline with ``score_samples`` and ``sample``), over
        the same variables as ``grasp_model``.
    grasp_model : fitted ``QGMM`` of grasp (hand) poses in the object's frame,
        with a 3-D ``position`` and one quaternion variable.
    position : (3,) object position in the robot's base frame (metres).
    quaternion : (4,) object orientation, scalar first (``q`` and ``-q`` are
        the same pose).
    level : the quantile of the threshold rule (module docstring).
    n_samples : Monte Carlo draws in all (``ceil(n_samples / K_grasp)`` per
        component).
    random_state : seed or Generator of the draws (fix it in a live loop).
    threshold : ``tau`` itself (skips the rule; e.g. computed once with
        :func:`reach_threshold`).
    reach_data : the reach model's training poses, for the rule's data
        variant (ignored when ``threshold`` is given).
    refine_steps : mean-shift steps of the best grasp on the product density
        (0: no refinement; only for a QGMM reach model).
    overlap : also compute ``log ∫ p_grasp p_reach`` (the full ``K_grasp x
        K_reach`` product; slower, off by default for live use).

    Returns
    -------
    :class:`ReachableGrasps`.
    """
    space = _check_spaces(reach_model, grasp_model)
    p, r = _check_pose(position, quaternion)
    level = _check_level(level)
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) \
            or n_samples < 1:
        raise ValueError(f"n_samples must be a positive integer, got {n_samples!r}")
    if isinstance(refine_steps, bool) or not isinstance(refine_steps, (int, np.integer)) \
            or refine_steps < 0:
        raise ValueError(f"refine_steps must be a non-negative integer, got {refine_steps!r}")
    if threshold is None:
        tau = reach_threshold(reach_model, level, data=reach_data)
    else:
        tau = float(threshold)
        if not np.isfinite(tau):
            raise ValueError(f"threshold must be a finite log-density, got {threshold!r}")
    rng = np.random.default_rng(random_state)
    moved = grasp_model.transform(r, p)
    K = moved.n_components
    m = int(-(-int(n_samples) // K))
    draws = sample_components(moved, m, rng)                          # (K, m, a)
    flat = draws.reshape(K * m, -1)
    reach_ll = np.asarray(reach_model.score_samples(flat)).reshape(K, m)
    ok = reach_ll > tau
    per = ok.mean(axis=1)
    se = np.sqrt(per * (1.0 - per) / m)
    w = np.asarray(moved.weights_, dtype=np.float64)
    fraction = float(w @ per)
    fraction_error = float(np.sqrt(np.sum((w * se) ** 2)))

    grasp_ll = moved.score_samples(flat).reshape(K, m)
    if ok.any():
        idx = np.flatnonzero(np.where(ok, grasp_ll, -np.inf).ravel() == np.max(
            np.where(ok, grasp_ll, -np.inf)))[0]
    else:
        idx = int(np.argmax(reach_ll))
    best = flat[idx].copy()
    best_reachable = bool(ok.ravel()[idx])
    overlap_value = float("nan")
    refined = False
    if _is_qgmm(reach_model):
        from .product import product

        if overlap:
            overlap_value = float(product(moved, reach_model)[1])
        if best_reachable and refine_steps:
            local = product(_dominant(moved, best), _dominant(reach_model, best),
                            steps=_PRODUCT_STEPS)[0]
            best, refined = _refine(local, reach_model, best, tau, refine_steps)
    pos = space.columns("position")
    rot = space.columns(space.quaternion_names[0])
    return ReachableGrasps(
        fraction=fraction, per_component=per, standard_error=se, fraction_error=fraction_error,
        best_position=best[pos].copy(), best_quaternion=quat.canonical(best[rot]),
        best_reachable=best_reachable, best_component=int(idx // m), best_refined=refined,
        threshold=tau, overlap=overlap_value, grasp_model=moved, n_samples=m)


def _is_qgmm(model) -> bool:
    from .mixture import QGMM

    return isinstance(model, QGMM)


#: Components whose responsibility at the best draw is below this are left out of the product
#: the refinement climbs (they carry no density there), at most ``_MAX_LOCAL`` per model.
_MIN_RESPONSIBILITY = 1e-3
_MAX_LOCAL = 4
#: Gauss-Newton re-centring steps of the local product (its default is 10).
_PRODUCT_STEPS = 4


def _point_log_joint(model, x: Array) -> Array:
    """``log w_k + log N_k(x)`` ``(K,)`` of a fitted QGMM at one point ``x`` (ambient).

    The same Gaussian as ``score_samples`` (``gaussian.log_density_stack`` in each
    component's chart), without the batch machinery: the refinement evaluates single points.
    """
    Z = log_from(model.space, np.asarray(model.means_), x[None, :])       # (K, D)
    prec_chol = model.precisions_cholesky_
    log_det = gaussian.log_det_precision(prec_chol, model.covariance_type)
    with np.errstate(divide="ignore"):
        log_w = np.log(np.asarray(model.weights_, dtype=np.float64))
    return log_w + gaussian.log_density_stack(Z[:, :, None], prec_chol, model.covariance_type,
                                              log_det)[:, 0]


def _log_sum(values: Array) -> float:
    top = float(np.max(values))
    return top if not np.isfinite(top) else top + float(np.log(np.sum(np.exp(values - top))))


def _dominant(model, x: Array):
    """The sub-mixture of ``model``'s components that carry its density at ``x``."""
    from .mixture import QGMM

    joint = _point_log_joint(model, x)
    resp = np.exp(joint - _log_sum(joint))
    idx = np.argsort(resp)[::-1][:_MAX_LOCAL]
    idx = idx[resp[idx] >= _MIN_RESPONSIBILITY * resp[idx[0]]]
    w = np.asarray(model.weights_)[idx]
    covs = gaussian.as_full(model.covariances_, model.covariance_type)[idx]
    return QGMM.from_parameters(model.space, w / w.sum(), np.asarray(model.means_)[idx], covs,
                                "full", reg_covar=model.reg_covar)


def _refine(prod, reach_model, x: Array, tau: float, steps: int) -> tuple[Array, bool]:
    """Mean-shift steps of the product mixture from ``x``; kept while its density rises and
    ``x`` stays reachable. Each step solves, in the chart at ``x``, the stationarity
    condition of ``log sum_k pi_k N(x; mu_k, Sigma_k)`` with the responsibilities frozen:
    ``delta = (sum_k r_k P_k)^-1 sum_k r_k P_k log_x(mu_k)``."""
    space = prod.space
    prec = np.linalg.inv(gaussian.as_full(prod.covariances_, prod.covariance_type))
    current = x
    joint = _point_log_joint(prod, current)
    score = _log_sum(joint)
    moved = False
    for _ in range(steps):
        resp = np.exp(joint - score)                                  # (K,)
        d = log_from(space, current[None, :], prod.means_)           # (K, t)
        A = np.einsum("k,kij->ij", resp, prec)
        b = np.einsum("k,kij,kj->i", resp, prec, d)
        try:
            delta = np.linalg.solve(A, b)
        except np.linalg.LinAlgError:
            break
        candidate = exp_at(space, current, delta)
        new_joint = _point_log_joint(prod, candidate)
        new_score = _log_sum(new_joint)
        if not new_score > score or not _log_sum(_point_log_joint(reach_model, candidate)) > tau:
            break
        current, joint, score, moved = candidate, new_joint, new_score, True
        if np.linalg.norm(delta) < 1e-9:
            break
    return current, moved
