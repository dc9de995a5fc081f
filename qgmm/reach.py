"""Which grasps of an object can a robot reach? A grasp model meets a reach model.

:func:`reachable_grasps` combines a model of a robot's reachable space (hand
poses in the robot's base frame) with a model of an object's grasps (hand
poses in the object's frame, e.g. fitted to
:func:`qgmm.grasps.antipodal_grasps`) for the object at a world pose
``T = (position, quaternion)``, following the paper's use case: "a robot
can calculate if any graspable part of the object lies inside its reachable
space".

The reach model is normally a :class:`qgmm.reach_model.ReachModel`: its
calibrated ``P(reachable)`` (fitted against IK labels) is averaged over grasp
draws. The best-grasp candidates (the draws, or the object's own grasps when
``candidates`` is given) are ranked by ``P(reachable)``, the grasp density breaking
ties (ranking by the product ``P(reachable) * p_grasp`` lets the grasp density,
which spans many nats over one object's grasps, outvote the probability: measured
on the reachability experiment's grasp protocol, the product's top 16 missed every
IK-reachable draw at 3-5 % of the poses, ranking by ``P`` at none). Given a robot,
the candidates are solved by IK in rank order, in growing batches, until one is
reached or the budget (``verify`` candidates, ``verify_seconds``) is spent; the best
grasp is the first one IK reaches, with its joint vector and IK's position and
angle errors; if none is, the result says so.

A plain mixture (e.g. a QGMM fitted to ``Robot.sample_reachable``) is still
accepted, with the density-threshold rule: **reachable** means that the reach
model's log-density at the pose is above a threshold ``tau``. The rule for
``tau`` (:func:`reach_threshold`): the ``level`` quantile (default 1 %) of the
reach model's log-density over its training data when it is given
(``reach_data``), otherwise over 20 000 poses sampled from the reach model
itself (seeded, cached per model). So with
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
``benchmarks/bench_reach.py`` and ``benchmarks/results/reach.md``), for
use in a live drag loop. Pass a fixed ``random_state`` there: the same draws
(common random numbers) then make the estimate move smoothly with the object.
"""

from __future__ import annotations

import hashlib
import time
import weakref
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import gaussian
from . import quaternion as quat
from ._parameters import MAX_ABS_VALUE
from ._validation import check_int, check_number, float_array, rng_from, short_repr
from .reach_model import ReachModel
from .tangent import exp_at, log_from

if TYPE_CHECKING:
    from .mixture import QGMM

__all__ = ["reachable_grasps", "reach_threshold", "ReachableGrasps", "ReachModel"]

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
    best_reachable : whether the best grasp is reachable. With a robot this is
        IK's verdict (``best_verified``): ``False`` means that none of the verified
        draws is reachable, and the best grasp is then only the top-ranked draw, not
        something to execute. Without a robot it is the model's prediction; when no
        draw is predicted reachable the best grasp is the draw nearest to reachable.
    best_component : grasp component the best grasp was drawn from.
    best_refined : whether the product-density refinement moved it.
    threshold : ``tau``, the reach model's log-density threshold.
    overlap : ``log ∫ p_grasp p_reach`` of the transformed grasp model and the
        reach model (``nan`` if the reach model is not a QGMM).
    grasp_model : the grasp model transformed to the object's pose.
    n_samples : draws per grasp component.
    best_verified : IK reached the best grasp (only with a robot).
    best_joints : (n_joints,) the IK solution of the best grasp, or ``None``.
    best_probability : calibrated ``P(reachable)`` of the best grasp (``nan`` for a
        mixture reach model).
    best_position_error_mm, best_angle_error_deg : IK's errors at the best grasp (with a
        robot: the verified grasp's, or the top-ranked candidate's best attempt when IK
        reached none; ``nan`` without a robot).
    tolerance : ``(metres, degrees)`` the IK check used (``None`` without a robot).
    n_verified : candidates IK tried (0 without a robot).
    from_candidates : the best grasp is one of the ``candidates`` given (not a draw);
        ``best_index`` is its row (``-1`` for a draw).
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
    best_verified: bool = False
    best_joints: Array | None = None
    best_probability: float = float("nan")
    best_position_error_mm: float = float("nan")
    best_angle_error_deg: float = float("nan")
    tolerance: tuple[float, float] | None = None
    n_verified: int = 0
    from_candidates: bool = False
    best_index: int = -1

    def summary(self) -> str:
        """A few lines of plain text: the reachable share, the best grasp and what IK
        measured at it against which tolerance."""
        pose = (" ".join(f"{v:.4f}" for v in self.best_position) + " m, q = "
                + " ".join(f"{v:.4f}" for v in self.best_quaternion))
        what = f"grasp {self.best_index} of the candidates" if self.from_candidates else \
            f"a draw of component {self.best_component}"
        lines = [f"reachable fraction {self.fraction:.3f} +- {self.fraction_error:.3f} "
                 f"({self.n_samples} draws per component)"]
        prob = f", P(reachable) {self.best_probability:.2f}" \
            if np.isfinite(self.best_probability) else ""
        if self.tolerance is None:
            state = "predicted reachable" if self.best_reachable else "predicted unreachable"
            lines.append(f"best grasp ({what}{prob}; {state}, not checked by IK): {pose}")
            return "\n".join(lines)
        tol = f"{self.tolerance[0] * 1000:g} mm / {self.tolerance[1]:g} deg"
        errors = (f"position error {self.best_position_error_mm:.2f} mm, angle error "
                  f"{self.best_angle_error_deg:.2f} deg (tolerance {tol})")
        if self.best_verified:
            lines.append(f"best grasp ({what}{prob}; reached by IK): {pose}")
            lines.append(f"IK: {errors}")
        elif self.n_verified == 0:
            lines.append(f"no grasp reachable: every candidate lies beyond the reach model's "
                         f"reach limit (no IK tried); the top-ranked one: {pose}")
        else:
            lines.append(f"no grasp reachable: IK reached none of the {self.n_verified} "
                         f"best-ranked candidates; the top-ranked one (NOT reachable): {pose}")
            lines.append(f"IK's best attempt at it: {errors}")
        return "\n".join(lines)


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
        data = float_array(data, "reach_data", "an (N, ambient_dim) array of poses")
        if data.ndim != 2 or data.shape[0] == 0:
            raise ValueError(f"reach_data must be a non-empty (N, ambient_dim) array of the "
                             f"reach model's training poses, got shape {data.shape}")
        values = np.asarray(reach_model.score_samples(data), dtype=np.float64)
        return float(np.quantile(values, level))
    n_samples = check_int(n_samples, "n_samples", 100, 10**7)
    random_state = check_int(random_state, "random_state", 0, None)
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
    """A quantile strictly between 0 and 1."""
    return check_number(level, "level", 0.0, 1.0, strict_minimum=True, strict_maximum=True)


def _check_pose(position: ArrayLike, quaternion: ArrayLike) -> tuple[Array, Array]:
    p = float_array(position, "position", "3 numbers (metres)")
    q = float_array(quaternion, "quaternion", "4 numbers [w, x, y, z]")
    if p.shape != (3,) or not np.all(np.isfinite(p)) or np.max(np.abs(p)) > MAX_ABS_VALUE:
        raise ValueError(f"position must be 3 finite numbers (metres) within "
                         f"±{MAX_ABS_VALUE:g}, got {short_repr(p.tolist())}")
    if q.shape != (4,) or not np.all(np.isfinite(q)) or not np.max(np.abs(q)) > 1e-12:
        raise ValueError(f"quaternion must be 4 finite numbers [w, x, y, z], not zero, got "
                         f"{short_repr(q.tolist())}")
    return p, quat.canonical(quat.normalize(q))


def _check_grasp_space(grasp_model):
    if getattr(grasp_model, "means_", None) is None or not hasattr(grasp_model, "transform"):
        raise ValueError("grasp_model must be a fitted qgmm.QGMM (fit it first)")
    space = grasp_model.space
    if "position" not in space.names or space.dim("position") != 3 \
            or len(space.quaternion_names) != 1 or space.ambient_dim != 7:
        raise ValueError(f"the grasp model needs exactly a 3-D 'position' and one quaternion "
                         f"variable, got {space}")
    return space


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
                     refine_steps: int = 5, overlap: bool = False, robot=None,
                     verify: int = 128, tolerance: tuple[float, float] | None = None,
                     ik_starts: int = 4, link: str | None = None,
                     tcp=None, candidates: ArrayLike | None = None,
                     verify_seconds: float = 2.0) -> ReachableGrasps:
    """How much of an object's grasp model at a world pose lies in a robot's reachable space.

    Parameters
    ----------
    reach_model : a :class:`qgmm.reach_model.ReachModel` (calibrated ``P(reachable)``,
        the default way), or a fitted mixture of hand poses in the robot's base frame
        (``QGMM``, or a baseline with ``score_samples`` and ``sample``; the density
        threshold rule of the module docstring then applies), over the same variables
        as ``grasp_model``.
    grasp_model : fitted ``QGMM`` of grasp (hand) poses in the object's frame,
        with a 3-D ``position`` and one quaternion variable.
    position : (3,) object position in the robot's base frame (metres).
    quaternion : (4,) object orientation, scalar first (``q`` and ``-q`` are
        the same pose).
    level : the quantile of the threshold rule (mixture reach models only).
    n_samples : Monte Carlo draws in all (``ceil(n_samples / K_grasp)`` per
        component).
    random_state : seed or Generator of the draws (fix it in a live loop).
    threshold : ``tau`` itself (mixture reach models; skips the rule).
    reach_data : the reach model's training poses, for the rule's data
        variant (mixture reach models; ignored when ``threshold`` is given).
    refine_steps : mean-shift steps of the best grasp on the product density
        (0: no refinement; only for a QGMM reach model and without ``candidates``).
    overlap : also compute ``log ∫ p_grasp p_reach`` (QGMM reach models).
    robot : a :class:`qgmm.robot.Robot`: the best-ranked candidates are solved by
        ``Robot.ik`` in rank order and the best grasp is the first one IK reaches (with
        its joint vector and IK's errors), or none (``best_reachable`` False). Without a
        robot the best grasp is the model's prediction, not verified.
    verify : candidates solved by IK at most (highest rank first; in batches of 8, 16,
        32, ... until one is reached). With a :class:`ReachModel`, candidates beyond its
        ``reach_limit()`` from the shoulder are not tried (no IK reaches them).
    verify_seconds : no further batch is started after this many seconds of IK.
    tolerance : ``(metres, degrees)`` of the IK check (default: the reach model's own,
        else 2 mm / 2 deg).
    ik_starts : IK starts per verified candidate.
    link, tcp : the link or the tool frame (:class:`qgmm.kinematics.ToolFrame`) IK places
        (default: the reach model's own, else the robot's default link).
    candidates : ``(G, 7)`` grasp poses ``[x, y, z, qw, qx, qy, qz]`` in the object's
        frame (e.g. the grasps the grasp model was fitted to): the best grasp is then one
        of these (ranked and verified the same way; ``best_index`` its row) rather than a
        draw of the grasp model. The fraction is still the Monte Carlo estimate.

    Returns
    -------
    :class:`ReachableGrasps`. With a :class:`ReachModel`, ``per_component[k]`` is the
    mean calibrated probability of the draws of component ``k`` and candidates are ranked
    by ``P(reachable)``, then grasp density; with a mixture, ``per_component[k]`` is the
    share of draws above the threshold and reachable candidates are ranked by ``p_grasp``.
    """
    from .reach_model import ReachModel, require_robot

    calibrated = isinstance(reach_model, ReachModel)
    if robot is not None:
        require_robot(robot)
    if calibrated and robot is not None:
        reach_model.check_robot(robot)   # a model of another robot's kinematics is refused
    if calibrated:
        space = _check_grasp_space(grasp_model)
    else:
        space = _check_spaces(reach_model, grasp_model)
    p, r = _check_pose(position, quaternion)
    level = _check_level(level)
    n_samples = check_int(n_samples, "n_samples", 1, 10**7)
    refine_steps = check_int(refine_steps, "refine_steps", 0, 1000)
    verify = check_int(verify, "verify", 1, 10_000)
    verify_seconds = check_number(verify_seconds, "verify_seconds", 0.0, 3600.0)
    ik_starts = check_int(ik_starts, "ik_starts", 1, 64)
    given = None if candidates is None else _check_candidates(candidates)
    rng = rng_from(random_state)
    moved = grasp_model.transform(r, p)
    K = moved.n_components
    m = int(-(-int(n_samples) // K))
    draws = sample_components(moved, m, rng)                          # (K, m, a)
    flat = draws.reshape(K * m, -1)
    pos = space.columns("position")
    rot = space.columns(space.quaternion_names[0])
    poses = np.column_stack([flat[:, pos], flat[:, rot]])             # (K m, 7)
    grasp_ll = moved.score_samples(flat)
    w = np.asarray(moved.weights_, dtype=np.float64)
    if calibrated:
        prob = reach_model.probability_ambient(poses)
        per = prob.reshape(K, m).mean(axis=1)
        se = prob.reshape(K, m).std(axis=1) / np.sqrt(m)
        tau = float("nan")
    else:
        tau = _threshold(reach_model, level, threshold, reach_data)
        reach_ll = np.asarray(reach_model.score_samples(flat))
        per = (reach_ll > tau).reshape(K, m).mean(axis=1)
        se = np.sqrt(per * (1.0 - per) / m)
    fraction = float(w @ per)
    fraction_error = float(np.sqrt(np.sum((w * se) ** 2)))
    if given is not None:      # the object's own grasps, moved to its pose
        world = np.column_stack([given[:, :3] @ quat.to_matrix(r).T + p,
                                 quat.canonical(quat.multiply(r, given[:, 3:]))])
        flat = np.empty((len(world), space.ambient_dim))
        flat[:, pos], flat[:, rot] = world[:, :3], world[:, 3:]
        poses, grasp_ll = world, moved.score_samples(flat)
        if calibrated:
            prob = reach_model.probability_ambient(poses)
        else:
            reach_ll = np.asarray(reach_model.score_samples(flat))
    order, predicted = (_rank(prob, None, tau, grasp_ll) if calibrated
                        else _rank(None, reach_ll, tau, grasp_ll))
    idx = int(order[0])
    best = flat[idx].copy()
    best_reachable = bool(predicted[idx])
    overlap_value = float("nan")
    refined = False
    if _is_qgmm(reach_model):
        from .product import product

        if overlap:
            overlap_value = float(product(moved, reach_model)[1])
        if best_reachable and refine_steps and given is None:
            local = product(_dominant(moved, best), _dominant(reach_model, best),
                            steps=_PRODUCT_STEPS)[0]
            best, refined = _refine(local, reach_model, best, tau, refine_steps)
    joints = None
    verified = False
    check = _Check(None, None, float("nan"), float("nan"), 0, None)
    if robot is not None:
        ranked = order
        if calibrated:   # beyond the model's reach limit IK cannot succeed: not tried
            d = poses[order, :3] - reach_model.shoulder
            ranked = order[np.einsum("ij,ij->i", d, d) <= reach_model.reach_limit() ** 2]
        ranked = ranked[:verify]
        top = poses[ranked]
        best7 = np.concatenate([best[pos], best[rot]])
        tried = np.concatenate([best7[None, :], top[1:]]) if refined else top
        origin = np.concatenate([[idx], ranked[1:]]) if refined else ranked
        check = _verify(robot, reach_model, tried, tolerance, ik_starts, rng, link, tcp,
                        verify_seconds)
        verified = check.hit is not None
        best_reachable = verified
        if verified:
            assert check.hit is not None
            joints = check.joints
            refined = refined and check.hit == 0
            idx = int(origin[check.hit])
            best = best if refined else flat[idx].copy()
    best_prob = float(reach_model.probability_ambient(
        np.concatenate([best[pos], best[rot]])[None, :])[0]) if calibrated else float("nan")
    best_component = int(idx // m) if given is None else \
        int(np.argmax(_point_log_joint(moved, best)))
    return ReachableGrasps(
        fraction=fraction, per_component=per, standard_error=se, fraction_error=fraction_error,
        best_position=best[pos].copy(), best_quaternion=quat.canonical(best[rot]),
        best_reachable=best_reachable, best_component=best_component, best_refined=refined,
        threshold=tau, overlap=overlap_value, grasp_model=moved, n_samples=m,
        best_verified=verified, best_joints=joints, best_probability=best_prob,
        best_position_error_mm=check.error_mm, best_angle_error_deg=check.error_deg,
        tolerance=check.tolerance, n_verified=check.tried, from_candidates=given is not None,
        best_index=idx if given is not None else -1)


def _rank(prob: Array | None, reach_ll: Array | None, tau: float, grasp_ll: Array
          ) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
    """Rank order of the candidates and which are predicted reachable. Calibrated
    (``prob``): by ``P(reachable)``, then grasp density. Threshold rule (``reach_ll``): the
    predicted reachable by grasp density; if none is, nearest to reachable first."""
    if prob is not None:
        return np.lexsort((-grasp_ll, -prob)), prob > 0.5
    assert reach_ll is not None
    predicted = reach_ll > tau
    rank = np.where(predicted, grasp_ll, -np.inf) if predicted.any() else reach_ll
    return np.argsort(-rank, kind="stable"), predicted


def _check_candidates(candidates: ArrayLike) -> Array:
    """``(G, 7)`` finite grasp poses, quaternions normalised (ValueError otherwise)."""
    C = float_array(candidates, "candidates", "a (G, 7) array of grasp poses "
                    "[x, y, z, qw, qx, qy, qz]", finite=True)
    if C.ndim != 2 or C.shape[1] != 7 or C.shape[0] == 0 or C.shape[0] > 10**6:
        raise ValueError(f"candidates must be a (G, 7) array of grasp poses [x, y, z, qw, qx, "
                         f"qy, qz] in the object's frame, 1 <= G <= 10^6, got shape {C.shape}")
    if np.max(np.abs(C[:, :3])) > MAX_ABS_VALUE:
        raise ValueError(f"candidates' positions must lie within ±{MAX_ABS_VALUE:g} m")
    if np.any(np.max(np.abs(C[:, 3:]), axis=1) < 1e-12):
        raise ValueError("candidates' quaternions (columns 3-6) must not be zero")
    return np.column_stack([C[:, :3], quat.canonical(quat.normalize(C[:, 3:]))])


def _threshold(reach_model, level, threshold, reach_data) -> float:
    if threshold is None:
        return reach_threshold(reach_model, level, data=reach_data)
    tau = float(threshold)
    if not np.isfinite(tau):
        raise ValueError(f"threshold must be a finite log-density, got {threshold!r}")
    return tau


class _Check(NamedTuple):
    """What :func:`_verify` found: the row IK reached first (or ``None``), its joint vector,
    IK's errors there (or at the first row's best attempt), rows tried, the tolerance."""

    hit: int | None
    joints: Array | None
    error_mm: float
    error_deg: float
    tried: int
    tolerance: tuple[float, float] | None


#: The first batch of candidates solved together by the verification (then 2x, 4x, ...).
_FIRST_BATCH = 8


def _verify(robot, reach_model, candidates: Array, tolerance, ik_starts: int,
            rng: np.random.Generator, link: str | None, tcp, seconds: float) -> _Check:
    """IK on ``candidates (M, 7)`` in rank order, in batches of 8, 16, 32, ... until one is
    reached, all are tried or ``seconds`` have passed after a batch."""
    meta = getattr(reach_model, "meta", {})
    if tolerance is None:
        tolerance = tuple(meta.get("tolerance", (0.002, 2.0)))
    from .reach_model import _check_tolerance

    tol = _check_tolerance(tolerance)
    frame = reach_model.ik_frame() if hasattr(reach_model, "ik_frame") else {}
    if link is not None or tcp is not None:
        frame = {"link": link, "tcp": tcp}
    kw = {k: v for k, v in frame.items() if v is not None}
    t0 = time.perf_counter()
    start, size = 0, _FIRST_BATCH
    first = (float("nan"), float("nan"))
    while start < len(candidates):
        batch = candidates[start:start + size]
        res = robot.ik(batch[:, :3], batch[:, 3:], n_starts=ik_starts, random_state=rng,
                       position_tol=tol[0], angle_tol=tol[1], **kw)
        err_m = np.atleast_1d(np.asarray(res.position_error, dtype=np.float64))
        err_deg = np.atleast_1d(np.asarray(res.angle_error, dtype=np.float64))
        if start == 0:
            first = (1000.0 * float(err_m[0]), float(err_deg[0]))
        ok = np.flatnonzero(np.asarray(res.success))
        if ok.size:
            i = int(ok[0])
            return _Check(start + i, np.asarray(res.q)[i].copy(), 1000.0 * float(err_m[i]),
                          float(err_deg[i]), start + len(batch), tol)
        start += len(batch)
        size *= 2
        if time.perf_counter() - t0 > seconds:
            break
    return _Check(None, None, first[0], first[1], start, tol)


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
