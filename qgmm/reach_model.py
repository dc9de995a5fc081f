"""A robot's reachable hand poses as a calibrated probability, fitted against IK labels.

:class:`ReachModel` answers ``P(reachable | pose)`` for hand poses (position in
metres and a scalar-first quaternion, in the robot's root-link frame) of one
link of one robot, where *reachable* means: the robot's IK (``Robot.ik``)
places the link on the pose within a tolerance (default 2 mm and 2 deg).

Why not a density threshold: forward kinematics of joint vectors drawn
uniformly within the limits gives poses whose density varies by orders of
magnitude inside the reachable set (dense near the singular, folded-up
configurations, sparse at the outer shell and for awkward orientations), so
no single level set of that density traces the set's boundary. The model
instead learns the boundary from labelled candidates drawn from the
distribution it will be asked about:

1. **Candidates**: half uniform in a box that covers the workspace (the
   bounding box of ``n_samples`` FK positions, padded by ``BOX_PAD``) x
   uniform SO(3); half near the boundary (FK poses moved by Gaussian noise of
   ``NEAR_POSITION`` metres and ``NEAR_ANGLE`` degrees). Each is labelled by IK.
2. **Generative classifier**: one QGMM fitted to the reachable candidates, one
   to the unreachable ones, and one to the FK poses; the log-density ratio of
   the first two, the FK log-density (floored), the distance from the
   shoulder (and its square) and which way the hand faces relative to the
   direction from the shoulder (that direction in the hand frame, with its
   products with the distance and its squares, and its height) are combined
   by a logistic regression (``FEATURES``). The direction features carry what
   the mixtures resolve least at the outer shell: there, only a hand facing
   away from the shoulder is reachable. Last, the geometry of the wrist: the
   hand's distance from the first joint's axis, and of the wrist point (a point
   fixed in the hand frame on the last joint's axis, :func:`wrist_point`) its
   distance from the shoulder and from that axis, with their squares; and the
   nearest and farthest shoulder distances of the wrist circle (the circle the
   last joint turns the second-last joint's point on, :func:`wrist_circle`).
   They carry what bounds an arm without a spherical wrist (a UR): its wrist
   point, not its hand, has a reach shell, and it cannot come near the base
   axis; two hinges, the wrist point's axis radius below the smallest one among
   the FK poses and its shoulder distance beyond the largest one (zero inside),
   mark where that bound lies (on a UR the smallest axis radius is the
   shoulder offset). The shoulder point lies on the first joint's axis
   (:func:`shoulder_point`), so no distance depends on the base angle.
3. **Calibration**: isotonic regression (pool-adjacent-violators) of the
   labels on the logistic score, on candidates the mixtures were not fitted to;
   its quality (accuracy, false-positive rate, ROC-AUC, expected calibration
   error) is measured on a further held-out share and stored with the model.

The alternatives measured on the bundled Panda (docs/results/reachability.md):
isotonic calibration of the FK log-density alone, and of a density fitted with
density-flattening sample weights (``1 / p_fk``), both rank and calibrate worse
than the two-mixture classifier.

Model files: JSON, format ``qgmm-reach-model`` version 3 (version 1 and 2 files,
with the first four or fifteen features only, are still read), holding the three
mixtures as ``qgmm-model`` documents (:mod:`qgmm.io`), the shoulder point, the
first joint's axis, the wrist point, circle and range of the features, the
robot's name and a SHA-256 of its kinematics (joints, origins, axes, limits),
the link, the TCP, the tolerance, the calibration and its measured quality.
``qgmm.load`` still reads plain model files; :func:`load_reach_model` reads
either kind.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import quaternion as quat
from ._parameters import MAX_ABS_VALUE
from ._validation import check_callback, check_int, check_number, float_array, rng_from
from .space import Space

__all__ = ["ReachModel", "Cancelled", "load_reach_model", "bundled_reach_model", "kinematics_hash",
           "base_axis", "shoulder_point", "wrist_point", "wrist_circle"]

Array = NDArray[np.float64]
SPACE = Space(position=3, orientation="quaternion")
FORMAT = "qgmm-reach-model"
VERSION = 3
#: The logistic stack's features (version 1 files have the first four only, version 2
#: files the first fifteen).
FEATURES = ("log ratio", "fk log-density", "shoulder distance", "shoulder distance squared",
            "radial x in hand", "radial y in hand", "radial z in hand",
            "radial x in hand times distance", "radial y in hand times distance",
            "radial z in hand times distance", "radial x in hand squared",
            "radial y in hand squared", "radial z in hand squared", "radial height",
            "radial height times distance", "axis radius", "axis radius squared",
            "wrist distance", "wrist distance squared", "wrist axis radius",
            "wrist axis radius squared", "wrist circle near distance",
            "wrist circle far distance", "wrist circle near distance squared",
            "wrist circle far distance squared", "wrist axis radius below the fk minimum",
            "wrist distance beyond the fk maximum")
FEATURES_V1 = FEATURES[:4]
FEATURES_V2 = FEATURES[:15]
#: Feature names by file version.
VERSION_FEATURES = {1: FEATURES_V1, 2: FEATURES_V2, 3: FEATURES}
BOX_PAD = 0.05  # m, the candidate box around the FK positions' bounding box
NEAR_POSITION = 0.03  # m, noise of the near-boundary candidates
NEAR_ANGLE = 20.0  # deg
LOG_FLOOR = -40.0  # FK log-densities below this are all "far outside"
#: Metres beyond the largest FK reach (plus the tolerance) where P(reachable) is 0: IK reached
#: no pose of the bundled Panda farther than the FK reach plus the position tolerance.
FAR_MARGIN = 0.02
#: Shares of the labelled candidates: mixtures + logistic / isotonic / quality.
SPLIT = (0.7, 0.15, 0.15)
IK_STARTS = 4
MAX_SAMPLES = 10**7
#: The pre-fitted reach model of the bundled Panda (``assets/robots/panda/make_reach_model.py``).
BUNDLED = "robots/panda/panda_reach.json"
BUNDLED_LINK = "panda_hand_tcp"


class Cancelled(Exception):
    """Raised by :meth:`ReachModel.fit` when its callback returned ``True``."""


def require_robot(robot, name: str = "robot") -> None:
    """ValueError naming ``name`` unless ``robot`` is a :class:`qgmm.robot.Robot`."""
    from .robot import Robot

    if not isinstance(robot, Robot):
        raise ValueError(f"{name} must be a qgmm.robot.Robot, got {type(robot).__name__}")


def kinematics_hash(robot) -> str:
    """SHA-256 (hex) of a robot's kinematics: every joint's name, type, parent, child,
    origin, axis, limits and mimic rule (meshes and materials do not count)."""
    h = hashlib.sha256()
    for j in robot.urdf.robot.joints:
        origin = np.eye(4) if j.origin is None else np.asarray(j.origin, dtype=float)
        axis = np.zeros(3) if j.axis is None else np.asarray(j.axis, dtype=float)
        lim = j.limit
        limits = [] if lim is None else [lim.lower, lim.upper]
        mimic = None if j.mimic is None else [j.mimic.joint, j.mimic.multiplier, j.mimic.offset]
        h.update(json.dumps([j.name, j.type, j.parent, j.child,
                             np.round(origin, 12).tolist(), np.round(axis, 12).tolist(),
                             limits, mimic], default=str).encode())
    return h.hexdigest()


def _movable_chain(robot, link: str) -> list:
    """The movable joints (revolute, continuous, prismatic) from the root to ``link``."""
    parent = {j.child: j for j in robot.urdf.robot.joints}
    chain, name = [], link
    while name in parent:
        chain.append(parent[name])
        name = parent[name].parent
    return [j for j in reversed(chain) if j.type in ("revolute", "continuous", "prismatic")]


def _zero_configuration(robot) -> Array:
    return np.clip(np.zeros(robot.n_joints), robot.joint_limits[:, 0], robot.joint_limits[:, 1])


def _joint_line(robot, joint, q: Array) -> tuple[Array, Array]:
    """A joint's axis at configuration ``q``: ``(point (3,), unit direction (3,))`` in the
    root frame (the point: the joint's origin)."""
    T = np.asarray(robot.fk_matrices(q, joint.parent)).reshape(4, 4)
    W = T @ (np.eye(4) if joint.origin is None else np.asarray(joint.origin, dtype=float))
    a = W[:3, :3] @ (np.array([1.0, 0.0, 0.0]) if joint.axis is None
                     else np.asarray(joint.axis, dtype=float))
    return W[:3, 3].copy(), a / np.linalg.norm(a)


def base_axis(robot, link: str) -> tuple[Array, Array]:
    """The first movable joint's axis on the chain to ``link`` (it does not move with the
    joints): ``(point (3,), unit direction (3,))`` in the root frame; the root's z axis if the
    chain has no movable joint."""
    movable = _movable_chain(robot, link)
    if not movable:
        return np.zeros(3), np.array([0.0, 0.0, 1.0])
    return _joint_line(robot, movable[0], _zero_configuration(robot))


def shoulder_point(robot, link: str) -> Array:
    """The centre of the arm's reach for the shoulder-distance features and the max-radius
    check, in the root frame: the origin of the second movable joint on the chain to
    ``link`` at the zero configuration (clipped into the limits), projected onto the first
    joint's axis when that joint turns. The projection keeps the centre fixed however the
    first joint turns (an arm whose shoulder sits off the base axis, as on a UR, otherwise
    gets a centre that is right at one base angle only). The root origin if the chain has
    fewer than two movable joints."""
    movable = _movable_chain(robot, link)
    if len(movable) < 2:
        return np.zeros(3)
    q0 = _zero_configuration(robot)
    T = np.asarray(robot.fk_matrices(q0, movable[1].parent)).reshape(4, 4)
    origin = np.eye(4) if movable[1].origin is None else np.asarray(movable[1].origin)
    point = (T @ origin)[:3, 3].copy()
    if movable[0].type == "prismatic":
        return point
    p0, a0 = _joint_line(robot, movable[0], q0)
    return p0 + float((point - p0) @ a0) * a0


def _nearest_on(line: tuple[Array, Array], other: tuple[Array, Array]) -> Array:
    """The point of ``line = (point, unit direction)`` nearest to the line ``other`` (the
    line's point if the two are parallel)."""
    (p, a), (q, b) = line, other
    n = np.cross(b, np.cross(a, b))  # normal of the plane through `other` containing a x b
    if abs(a @ n) < 1e-9:
        return p
    return p + float((q - p) @ n / (a @ n)) * a


def _hand_lines(robot, link: str, tcp: Any) -> tuple[Array, list[tuple[Array, Array]]]:
    """The hand's transform ``(4, 4)`` and the movable joints' axes (root frame) at the zero
    configuration."""
    q0 = _zero_configuration(robot)
    T = np.asarray(robot.fk_matrices(q0, link) if tcp is None
                   else robot.fk_matrices(q0, tcp=tcp)).reshape(4, 4)
    return T, [_joint_line(robot, j, q0) for j in _movable_chain(robot, link)]


def wrist_point(robot, link: str, tcp: Any = None) -> Array:
    """The wrist point in the hand frame (``link``'s, or the tool frame ``tcp``'s), metres:
    the point of the last joint's axis nearest to the second-last joint's axis (where they
    cross, if they do; the last joint's origin if they are parallel or there is one joint).
    It is fixed in the hand frame, and where the hand pose puts it is what the arm up to the
    last two joints has to reach."""
    T, lines = _hand_lines(robot, link, tcp)
    if not lines:
        return np.zeros(3)
    w = lines[-1][0] if len(lines) < 2 else _nearest_on(lines[-1], lines[-2])
    return T[:3, :3].T @ (w - T[:3, 3])


def wrist_circle(robot, link: str, tcp: Any = None) -> tuple[Array, Array, float]:
    """The circle the last joint turns the second-last joint's point about, in the hand
    frame: ``(centre (3,), unit axis (3,), radius)`` (metres). The point is that of the
    second-last joint's axis nearest to the third-last's; the circle is fixed in the hand
    frame, and the arm up to the last three joints has to reach one of its points. Radius 0
    at :func:`wrist_point` if the chain has fewer than three movable joints."""
    T, lines = _hand_lines(robot, link, tcp)
    R, t = T[:3, :3], T[:3, 3]
    if len(lines) < 3:
        return wrist_point(robot, link, tcp), R.T @ (lines[-1][1] if lines else R[:, 2]), 0.0
    (p1, a1), point = lines[-1], _nearest_on(lines[-2], lines[-3])
    centre = p1 + float((point - p1) @ a1) * a1
    return R.T @ (centre - t), R.T @ a1, float(np.linalg.norm(point - centre))


def axis_radius(P: Array, axis: tuple[Array, Array]) -> Array:
    """``(N,)`` distances of points ``P (N, 3)`` from the line ``axis = (point, unit
    direction)``."""
    d = P - axis[0]
    along = d @ axis[1]
    return np.sqrt(np.maximum(np.einsum("ij,ij->i", d, d) - along * along, 0.0))


# ------------------------------------------------------------ calibration maths
def isotonic_fit(x: Array, y: Array, max_knots: int = 200) -> tuple[Array, Array]:
    """Non-decreasing least-squares fit of ``y`` (0/1) on ``x`` (pool adjacent violators).

    Returns knots ``(xs, ys)`` for ``np.interp`` (at most ``max_knots``, thinned evenly),
    ``ys`` in ``[0, 1]`` and non-decreasing.
    """
    order = np.argsort(x, kind="stable")
    xs, ys = x[order], y[order].astype(np.float64)
    level: list[float] = []
    weight: list[float] = []
    left: list[float] = []
    right: list[float] = []
    for xi, yi in zip(xs, ys, strict=True):
        level.append(yi)
        weight.append(1.0)
        left.append(xi)
        right.append(xi)
        while len(level) > 1 and level[-2] >= level[-1]:
            w = weight[-2] + weight[-1]
            level[-2] = (level[-2] * weight[-2] + level[-1] * weight[-1]) / w
            weight[-2], right[-2] = w, right[-1]
            del level[-1], weight[-1], left[-1], right[-1]
    knots_x = np.column_stack([left, right]).ravel()
    knots_y = np.repeat(np.asarray(level), 2)
    if knots_x.size > max_knots:
        idx = np.unique(np.linspace(0, knots_x.size - 1, max_knots).round().astype(int))
        knots_x, knots_y = knots_x[idx], knots_y[idx]
    return knots_x, np.clip(knots_y, 0.0, 1.0)


def logistic_fit(F: Array, y: Array, l2: float = 1e-3, steps: int = 50) -> Array:
    """Weights ``(F.shape[1] + 1,)`` (last: intercept) of an L2-regularised logistic
    regression of ``y`` on standardised ``F`` by Newton's method; returned for raw ``F``."""
    mu, sd = F.mean(axis=0), F.std(axis=0)
    sd = np.where(sd > 0, sd, 1.0)
    Z = np.column_stack([(F - mu) / sd, np.ones(len(F))])
    w = np.zeros(Z.shape[1])
    reg = np.full(Z.shape[1], l2 * len(F))
    reg[-1] = 0.0
    for _ in range(steps):
        p = 1.0 / (1.0 + np.exp(-np.clip(Z @ w, -50, 50)))
        grad = Z.T @ (p - y) + reg * w
        H = (Z * (p * (1 - p))[:, None]).T @ Z + np.diag(reg + 1e-9)
        step = np.linalg.solve(H, grad)
        w -= step
        if np.max(np.abs(step)) < 1e-10:
            break
    coef = w[:-1] / sd
    return np.append(coef, w[-1] - coef @ mu)


def quality(p: Array, y: NDArray[np.bool_], score: Array | None = None) -> dict[str, float]:
    """Accuracy, precision, recall, false-positive rate (at ``p > 0.5``), ROC-AUC (of
    ``score``, default ``p``) and expected calibration error (10 equal-width bins)."""
    y = np.asarray(y, dtype=bool)
    pred = p > 0.5
    s = p if score is None else score
    bins = np.minimum((p * 10).astype(int), 9)
    ece = sum(abs(p[bins == b].mean() - y[bins == b].mean()) * np.mean(bins == b)
              for b in range(10) if np.any(bins == b))
    tp, fp = int(np.sum(pred & y)), int(np.sum(pred & ~y))
    return {"n": int(y.size), "positives": float(y.mean()),
            "accuracy": float(np.mean(pred == y)),
            "precision": tp / max(tp + fp, 1), "recall": tp / max(int(y.sum()), 1),
            "fpr": fp / max(int((~y).sum()), 1),
            "auc": float(roc_auc(s[y], s[~y])) if y.any() and (~y).any() else float("nan"),
            "ece": float(ece)}


def roc_auc(positive: Array, negative: Array) -> float:
    """Area under the ROC curve of scores that should be higher for ``positive``: the
    Mann-Whitney statistic, ties counted one half (mid-ranks)."""
    from scipy.stats import rankdata

    ranks = rankdata(np.concatenate([positive, negative]))
    n1, n0 = len(positive), len(negative)
    return float((ranks[:n1].sum() - n1 * (n1 + 1) / 2.0) / (n1 * n0))


# -------------------------------------------------------------- candidates
def haar_quaternions(n: int, rng: np.random.Generator) -> Array:
    """``(n, 4)`` canonical quaternions uniform on SO(3) (normalised Gaussians)."""
    q = rng.standard_normal((n, 4))
    return quat.canonical(q / np.linalg.norm(q, axis=1, keepdims=True))


def candidates(fk: Array, n: int, rng: np.random.Generator,
               box: tuple[Array, Array] | None = None) -> Array:
    """``(n, 7)`` candidate poses: half uniform in ``box`` (default: the FK positions'
    bounding box padded by ``BOX_PAD``) x uniform SO(3), half FK poses moved by noise."""
    lo, hi = workspace_box(fk) if box is None else box
    n_box = n - n // 2
    P = lo + (hi - lo) * rng.random((n_box, 3))
    i = rng.integers(0, fk.shape[0], n // 2)
    near_p = fk[i, :3] + NEAR_POSITION * rng.standard_normal((n // 2, 3))
    turn = quat.from_rotvec(np.radians(NEAR_ANGLE) * rng.standard_normal((n // 2, 3)))
    near_q = quat.canonical(quat.multiply(turn, fk[i, 3:]))
    return np.concatenate([np.column_stack([P, haar_quaternions(n_box, rng)]),
                           np.column_stack([near_p, near_q])])


def workspace_box(fk: Array) -> tuple[Array, Array]:
    """The bounding box of FK positions ``(N, 3+)`` padded by ``BOX_PAD`` metres."""
    return fk[:, :3].min(axis=0) - BOX_PAD, fk[:, :3].max(axis=0) + BOX_PAD


# -------------------------------------------------------------- the model
class ReachModel:
    """Calibrated ``P(reachable)`` of hand poses of one robot link (see the module docs).

    Build one with :meth:`fit`; read one with :meth:`load`. Attributes: ``positive``,
    ``negative``, ``fk`` (fitted QGMMs), ``coef`` (``n_features + 1``,), ``knots``
    (isotonic ``(x, y)``), ``shoulder`` (3,), ``axis`` (the first joint's axis: point (3,)
    and unit direction (3,), root frame), ``wrist`` (the wrist point in the hand frame,
    (3,)), ``circle`` (the wrist circle in the hand frame: centre (3,), unit axis (3,),
    radius), ``meta`` (robot name, kinematics hash, link, tcp, tolerance, sizes) and
    ``quality`` (held-out measures of :func:`quality`), ``wrist_range`` (the smallest axis
    radius and the largest shoulder distance of the wrist point among the FK poses, metres).
    ``axis``, ``wrist``, ``circle`` and ``wrist_range`` are ``None`` for a model read from a
    version 1 or 2 file (its features do not use them).
    """

    space = SPACE

    def __init__(self, positive, negative, fk, coef: ArrayLike, knots: tuple[ArrayLike, ArrayLike],
                 shoulder: ArrayLike, meta: dict[str, Any], quality: dict[str, float],
                 axis: tuple[ArrayLike, ArrayLike] | None = None,
                 wrist: ArrayLike | None = None,
                 circle: tuple[ArrayLike, ArrayLike, float] | None = None,
                 wrist_range: tuple[float, float] | None = None) -> None:
        self.positive, self.negative, self.fk = positive, negative, fk
        self.axis = None if axis is None else (np.asarray(axis[0], dtype=np.float64),
                                               np.asarray(axis[1], dtype=np.float64))
        self.wrist = None if wrist is None else np.asarray(wrist, dtype=np.float64)
        self.circle = None if circle is None else (np.asarray(circle[0], dtype=np.float64),
                                                   np.asarray(circle[1], dtype=np.float64),
                                                   float(circle[2]))
        self.wrist_range = None if wrist_range is None else (float(wrist_range[0]),
                                                             float(wrist_range[1]))
        self.coef = np.asarray(coef, dtype=np.float64)
        self.knots = (np.asarray(knots[0], dtype=np.float64),
                      np.asarray(knots[1], dtype=np.float64))
        self.shoulder = np.asarray(shoulder, dtype=np.float64)
        self.meta = dict(meta)
        self.quality = dict(quality)

    def __repr__(self) -> str:
        m = self.meta
        return (f"ReachModel({m.get('robot')!r}, link={m.get('link')!r}, tolerance="
                f"{m.get('tolerance')}, accuracy={self.quality.get('accuracy', float('nan')):.3f})")

    # ---------------------------------------------------------- fitting
    @classmethod
    def fit(cls, robot, link: str | None = None, tcp: Any = None, n_samples: int = 50_000,
            n_components: int = 32, n_candidates: int = 20_000,
            tolerance: tuple[float, float] = (0.002, 2.0), fk_components: int = 16,
            ik_starts: int = IK_STARTS, random_state: int | np.random.Generator | None = 0,
            callback: Callable[[str, int, int], bool | None] | None = None) -> ReachModel:
        """Fit a reach model of ``robot``'s ``link`` (default ``robot.default_link``).

        Parameters
        ----------
        robot : a :class:`qgmm.robot.Robot`.
        link : the link whose frame is placed (default: ``tcp.link``, else the robot's
            default link).
        tcp : a :class:`qgmm.kinematics.ToolFrame` (a frame fixed to a link), passed on to
            ``Robot.sample_reachable`` and ``Robot.ik`` (``None``: the link's own frame).
        n_samples : FK poses of uniform joint vectors (the box, the near-boundary
            candidates and the FK mixture).
        n_components : components of the reachable and unreachable mixtures.
        n_candidates : candidates labelled by IK (the expensive part: about 1500-2500
            per second and core on a 6-7 joint arm).
        tolerance : ``(metres, degrees)`` of "reachable".
        fk_components : components of the FK-pose mixture.
        callback : ``callback(stage, done, total)`` during sampling, labelling and fitting;
            returning ``True`` raises :class:`Cancelled`.
        """
        from .mixture import QGMM

        require_robot(robot)
        n_samples = check_int(n_samples, "n_samples", 100, MAX_SAMPLES)
        n_components = check_int(n_components, "n_components", 1, 1000)
        fk_components = check_int(fk_components, "fk_components", 1, 1000)
        n_candidates = check_int(n_candidates, "n_candidates", 200, MAX_SAMPLES)
        ik_starts = check_int(ik_starts, "ik_starts", 1, 64)
        pos_tol, ang_tol = _check_tolerance(tolerance)
        callback = check_callback(callback)
        rng = rng_from(random_state)
        if tcp is not None:
            from .kinematics import ToolFrame

            if not isinstance(tcp, ToolFrame):
                raise ValueError(f"tcp must be a qgmm.kinematics.ToolFrame or None, got "
                                 f"{type(tcp).__name__}")
            if link is not None and link != tcp.link:
                raise ValueError(f"link {link!r} and tcp.link {tcp.link!r} differ")
            link = tcp.link
        link = robot.default_link if link is None else link
        tcp_kw = {} if tcp is None else {"tcp": tcp}

        def progress(stage: str):
            if callback is None:
                return None
            return lambda done, total: _stop(callback(stage, done, total))

        fk_data = robot.sample_reachable(n_samples, link=link, rng=rng,
                                         callback=progress("sampling"), **tcp_kw)
        FK = fk_data.to_array(SPACE)
        C = candidates(FK, n_candidates, rng)
        ik = robot.ik(C[:, :3], C[:, 3:], link=link, n_starts=ik_starts, random_state=rng,
                      position_tol=pos_tol, angle_tol=ang_tol, callback=progress("labelling"),
                      **tcp_kw)
        y = np.asarray(ik.success, dtype=bool)
        order = rng.permutation(len(C))
        a, b = int(SPLIT[0] * len(C)), int((SPLIT[0] + SPLIT[1]) * len(C))
        fit_i, cal_i, test_i = order[:a], order[a:b], order[b:]
        seed = int(rng.integers(2**31))
        fit_cb = progress("fitting")

        def mixture(X: Array, k: int, step: int):
            if fit_cb is not None:
                fit_cb(step, 3)
            k = max(1, min(k, X.shape[0] // 20))
            return QGMM(SPACE, k, random_state=seed, n_init=1).fit(X)

        Xf, yf = C[fit_i], y[fit_i]
        if yf.sum() < 20 or (~yf).sum() < 20:
            raise ValueError(f"only {int(yf.sum())} of {yf.size} labelled candidates are "
                             f"reachable: too few of one class to fit a reach model (raise "
                             f"n_candidates or loosen the tolerance)")
        fk_model = mixture(FK, fk_components, 0)
        positive = mixture(Xf[yf], n_components, 1)
        negative = mixture(Xf[~yf], n_components, 2)
        shoulder = shoulder_point(robot, link)
        model = cls(positive, negative, fk_model, np.zeros(len(FEATURES) + 1),
                    (np.zeros(2), np.zeros(2)), shoulder, {}, {}, base_axis(robot, link),
                    wrist_point(robot, link, tcp), wrist_circle(robot, link, tcp))
        model.wrist_range = model.wrist_extent(FK)
        model.coef = logistic_fit(model.features(Xf), yf.astype(np.float64))
        model.knots = isotonic_fit(model.score(C[cal_i]), y[cal_i])
        p_test = model.probability_ambient(C[test_i])
        model.quality = quality(p_test, y[test_i], model.score(C[test_i]))
        model.meta = {
            "robot": robot.name, "kinematics_sha256": kinematics_hash(robot), "link": link,
            "tcp": None if tcp is None else tcp.to_dict(), "tolerance": [pos_tol, ang_tol],
            "n_samples": n_samples, "n_candidates": n_candidates, "ik_starts": ik_starts,
            "box": [list(map(float, v)) for v in workspace_box(FK)],
            "max_radius": float(np.max(np.linalg.norm(FK[:, :3] - shoulder, axis=1))),
        }
        if fit_cb is not None:
            fit_cb(3, 3)
        return model

    # ---------------------------------------------------------- queries
    @property
    def n_features(self) -> int:
        """Features of the logistic stack: 27 (``FEATURES``), or 4 / 15 for a version 1 / 2
        file."""
        return self.coef.size - 1

    def features(self, X: Array) -> Array:
        """``(N, n_features)`` features of ambient poses ``X (N, 7)`` (``FEATURES``):
        log-density ratio reachable/unreachable, floored FK log-density, shoulder distance
        ``r`` and ``r^2``; then the unit direction from the shoulder expressed in the hand
        frame ``v = R^T u`` (which way the hand faces relative to the arm's reach), ``v r``,
        ``v^2``, the direction's height ``u_z`` and ``u_z r``; then the hand position's
        distance ``rho`` from the first joint's axis and ``rho^2``, and of the wrist point
        ``w = p + R wrist`` its distance from the shoulder ``r_w``, ``r_w^2``, its distance
        from the first joint's axis ``rho_w`` and ``rho_w^2`` (what an arm without a
        spherical wrist can reach is bounded in ``r_w``, and near the base axis in
        ``rho_w``); last, the nearest and farthest distances ``n``, ``f`` of the wrist circle
        (centre ``p + R centre``, axis ``R axis``) from the shoulder, ``n^2`` and ``f^2``: the
        range of shoulder distances the arm up to the last three joints has to reach; and the
        hinges ``max(0, rho_min - rho_w)`` and ``max(0, r_w - r_max)`` of ``wrist_range``."""
        ratio = self.positive.score_samples(X) - self.negative.score_samples(X)
        base = np.maximum(self.fk.score_samples(X), LOG_FLOOR)
        d = X[:, :3] - self.shoulder
        r = np.sqrt(np.einsum("ij,ij->i", d, d))
        if self.n_features == len(FEATURES_V1):
            return np.column_stack([ratio, base, r, r * r])
        u = d / np.maximum(r, 1e-12)[:, None]
        R = quat.to_matrix(X[:, 3:])
        v = np.einsum("nji,nj->ni", R, u)
        F = [ratio, base, r, r * r, v, v * r[:, None], v * v, u[:, 2], u[:, 2] * r]
        if self.n_features == len(FEATURES_V2):
            return np.column_stack(F)
        if self.axis is None or self.circle is None or self.wrist_range is None:
            raise ValueError("a reach model with the wrist features needs its axis, wrist, "
                             "circle and wrist range")
        rho = axis_radius(X[:, :3], self.axis)
        r_w, rho_w = self._wrist_geometry(X, R)
        centre, normal, radius = self.circle
        e = self.shoulder - (X[:, :3] + R @ centre)
        along = np.einsum("ij,ij->i", e, R @ normal)
        across = np.sqrt(np.maximum(np.einsum("ij,ij->i", e, e) - along * along, 0.0))
        near = np.hypot(along, across - radius)
        far = np.hypot(along, across + radius)
        return np.column_stack(F + [rho, rho * rho, r_w, r_w * r_w, rho_w, rho_w * rho_w,
                                    near, far, near * near, far * far,
                                    np.maximum(self.wrist_range[0] - rho_w, 0.0),
                                    np.maximum(r_w - self.wrist_range[1], 0.0)])

    def _wrist_geometry(self, X: Array, R: Array) -> tuple[Array, Array]:
        """Shoulder distances and axis radii ``(N,)`` of the wrist points of ambient poses
        ``X (N, 7)`` with rotation matrices ``R (N, 3, 3)``."""
        if self.axis is None or self.wrist is None:
            raise ValueError("a reach model with the wrist features needs its axis and wrist")
        W = X[:, :3] + R @ self.wrist
        dw = W - self.shoulder
        return np.sqrt(np.einsum("ij,ij->i", dw, dw)), axis_radius(W, self.axis)

    def wrist_extent(self, X: Array) -> tuple[float, float]:
        """``(smallest axis radius, largest shoulder distance)`` of the wrist points of poses
        ``X (N, 7)`` (the FK poses at fitting: the ``wrist_range`` of the hinge features)."""
        r_w, rho_w = self._wrist_geometry(X, quat.to_matrix(X[:, 3:]))
        return float(rho_w.min()), float(r_w.max())

    def score(self, X: Array) -> Array:
        """``(N,)`` the logistic score (log-odds before calibration) of ambient poses."""
        return self.features(X) @ self.coef[:-1] + self.coef[-1]

    def reach_limit(self) -> float:
        """Metres from the shoulder beyond which no pose is reachable: the largest FK reach
        (``meta["max_radius"]``) plus the position tolerance and ``FAR_MARGIN`` (``inf`` if
        the model does not record its reach)."""
        tol = self.meta.get("tolerance", (0.0, 0.0))
        return float(self.meta.get("max_radius", np.inf)) + float(tol[0]) + FAR_MARGIN

    def probability_ambient(self, X: Array) -> Array:
        """``(N,)`` calibrated ``P(reachable)`` of ambient poses ``X (N, 7)``; 0 beyond
        :meth:`reach_limit` (the mixtures are not evaluated there)."""
        near = np.einsum("ij,ij->i", X[:, :3] - self.shoulder, X[:, :3] - self.shoulder) \
            <= self.reach_limit() ** 2
        out = np.zeros(X.shape[0])
        if near.all():
            return np.interp(self.score(X), self.knots[0], self.knots[1])
        if near.any():
            out[near] = np.interp(self.score(X[near]), self.knots[0], self.knots[1])
        return out

    def probability(self, positions: ArrayLike, quaternions: ArrayLike) -> Array:
        """Calibrated ``P(reachable)`` ``(N,)`` of poses ``positions (N, 3)`` metres and
        ``quaternions (N, 4)`` scalar first (normalised; the sign does not matter), in the
        robot's root frame; one pose ``(3,), (4,)`` gives a float array of shape ``()``."""
        P = float_array(positions, "positions", finite=True)
        Q = float_array(quaternions, "quaternions", finite=True)
        single = P.ndim == 1
        P, Q = np.atleast_2d(P), np.atleast_2d(Q)
        if P.shape[1:] != (3,) or Q.shape[1:] != (4,) or P.shape[0] != Q.shape[0]:
            raise ValueError(f"positions must be (N, 3) and quaternions (N, 4) with the same N, "
                             f"got {P.shape} and {Q.shape}")
        if P.size and np.max(np.abs(P)) > MAX_ABS_VALUE:  # squared distances would overflow
            raise ValueError(f"positions must lie within ±{MAX_ABS_VALUE:g} m")
        scale = np.max(np.abs(Q), axis=1, keepdims=True) if Q.size else np.ones((0, 1))
        if np.any(scale < 1e-12):
            raise ValueError("quaternions must not be zero")
        # scaled by the largest component (no overflow of the norm); the mixtures normalise
        # again and do not depend on the sign, so no canonical sign is needed here
        p = self.probability_ambient(np.column_stack([P, Q / scale]))
        return p[0] if single else p

    def check_robot(self, robot, link: str | None = None) -> None:
        """ValueError unless ``robot`` is a Robot with the kinematics (and ``link``) this model
        was fitted to."""
        require_robot(robot)
        if kinematics_hash(robot) != self.meta.get("kinematics_sha256"):
            raise ValueError(f"the reach model was fitted to robot {self.meta.get('robot')!r} "
                             f"with other kinematics than {robot.name!r} (hash differs)")
        if link is not None and link != self.meta.get("link"):
            raise ValueError(f"the reach model is of link {self.meta.get('link')!r}, not "
                             f"{link!r}")

    @property
    def tool_frame(self):
        """The :class:`qgmm.kinematics.ToolFrame` the model places, or ``None`` (the link's
        own frame)."""
        from .kinematics import ToolFrame

        doc = self.meta.get("tcp")
        return None if doc is None else ToolFrame.from_dict(doc)

    def ik_frame(self) -> dict[str, Any]:
        """``{"link": ..., "tcp": ...}`` keyword arguments of ``Robot.ik`` for this model."""
        tcp = self.tool_frame
        return {"link": self.meta.get("link")} if tcp is None else {"tcp": tcp}

    def size_bytes(self) -> int:
        """Bytes of the model file."""
        return len(json.dumps(self.to_dict(), indent=None).encode())

    # ---------------------------------------------------------- files
    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready document (format ``qgmm-reach-model``, version 3; 1 or 2 for a
        model read from a version 1 or 2 file)."""
        from .io import model_to_dict

        version = next(v for v, names in VERSION_FEATURES.items()
                       if len(names) == self.n_features)
        extra: dict[str, Any] = {}
        if version >= 3 and self.axis is not None and self.wrist is not None \
                and self.circle is not None and self.wrist_range is not None:
            extra = {"axis": {"point": self.axis[0].tolist(),
                              "direction": self.axis[1].tolist()},
                     "wrist": self.wrist.tolist(),
                     "wrist_circle": {"centre": self.circle[0].tolist(),
                                      "axis": self.circle[1].tolist(),
                                      "radius": self.circle[2]},
                     "wrist_range": {"axis_radius_min": self.wrist_range[0],
                                     "distance_max": self.wrist_range[1]}}
        return {"format": FORMAT, "version": version, "meta": self.meta, **extra,
                "quality": self.quality, "shoulder": self.shoulder.tolist(),
                "calibration": {"features": list(FEATURES[:self.n_features]),
                                "coef": self.coef.tolist(), "knots_x": self.knots[0].tolist(),
                                "knots_y": self.knots[1].tolist()},
                "mixtures": {"positive": model_to_dict(self.positive),
                             "negative": model_to_dict(self.negative),
                             "fk": model_to_dict(self.fk)}}

    def save(self, path: str | os.PathLike) -> None:
        """Write the model file (JSON)."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=None), encoding="utf-8")

    @classmethod
    def from_dict(cls, doc: Any, source: str = "<reach model>") -> ReachModel:
        """Build a model from its document, checking every part (ValueError naming it)."""
        from .io import model_from_dict

        def fail(msg: str) -> ValueError:
            return ValueError(f"{source}: {msg}")

        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise fail(f"not a reach model file (expected \"format\": \"{FORMAT}\")")
        version = doc.get("version")
        if type(version) is not int or version not in VERSION_FEATURES:
            raise fail(f"reach model version {version!r} is not supported "
                       f"(this qgmm reads versions 1 to {VERSION})")
        names = VERSION_FEATURES[version]
        axis = wrist = circle = wrist_range = None
        try:
            mix = doc["mixtures"]
            models = [model_from_dict(mix[k], f"{source} mixtures.{k}")
                      for k in ("positive", "negative", "fk")]
            cal = doc["calibration"]
            coef = float_array(cal["coef"], "calibration.coef", shape=(len(names) + 1,),
                               finite=True)
            if version != 1 and tuple(cal.get("features", ())) != names:
                raise ValueError(f"calibration.features must be {list(names)}")
            if version >= 3:
                axis = (float_array(doc["axis"]["point"], "axis.point", shape=(3,),
                                    finite=True), _unit(doc["axis"]["direction"], "axis.direction"))
                wrist = float_array(doc["wrist"], "wrist", shape=(3,), finite=True)
                c = doc["wrist_circle"]
                circle = (float_array(c["centre"], "wrist_circle.centre", shape=(3,),
                                      finite=True), _unit(c["axis"], "wrist_circle.axis"),
                          check_number(c["radius"], "wrist_circle.radius", 0, MAX_ABS_VALUE))
                e = doc["wrist_range"]
                wrist_range = (check_number(e["axis_radius_min"], "wrist_range.axis_radius_min",
                                            0, MAX_ABS_VALUE),
                               check_number(e["distance_max"], "wrist_range.distance_max", 0,
                                            MAX_ABS_VALUE))
            kx = float_array(cal["knots_x"], "calibration.knots_x", shape=(None,), finite=True)
            ky = float_array(cal["knots_y"], "calibration.knots_y", shape=(kx.size,),
                             finite=True)
            shoulder = float_array(doc["shoulder"], "shoulder", shape=(3,), finite=True)
            meta, qual = doc["meta"], doc["quality"]
        except KeyError as exc:
            raise fail(f"missing key {exc.args[0]!r}") from None
        except (TypeError, ValueError) as exc:
            raise fail(str(exc)) from None
        if kx.size < 2 or np.any(np.diff(kx) < 0) or np.any(np.diff(ky) < 0) \
                or ky.min() < 0 or ky.max() > 1:
            raise fail("calibration knots must be >= 2 non-decreasing points with y in [0, 1]")
        if not isinstance(meta, dict) or not isinstance(qual, dict):
            raise fail("meta and quality must be objects")
        if meta.get("tcp") is not None:
            from .kinematics import ToolFrame

            try:
                ToolFrame.from_dict(meta["tcp"])
            except ValueError as exc:
                raise fail(f"meta.tcp: {exc}") from None
        return cls(models[0], models[1], models[2], coef, (kx, ky), shoulder, meta, qual,
                   axis, wrist, circle, wrist_range)

    @classmethod
    def load(cls, path: str | os.PathLike) -> ReachModel:
        """Read a reach model file."""
        model = load_reach_model(path)
        if not isinstance(model, ReachModel):
            raise ValueError(f"{os.fspath(path)}: a plain model file, not a reach model (fit "
                             f"one with ReachModel.fit or `qgmm reach-model`)")
        return model


def load_reach_model(path: str | os.PathLike):
    """A :class:`ReachModel` from a reach model file, or a ``QGMM`` from a plain model file
    (the density-threshold rule of :func:`qgmm.reach.reachable_grasps` then applies)."""
    from .io import load

    source = os.fspath(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
        doc = json.loads(text)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError):
        return load(path)  # the plain reader's messages name what is wrong
    if isinstance(doc, dict) and doc.get("format") == FORMAT:
        return ReachModel.from_dict(doc, source)
    return load(path)


def bundled_reach_model(robot=None) -> ReachModel:
    """The pre-fitted :class:`ReachModel` of the bundled Panda (its ``panda_hand_tcp`` link,
    ``BUNDLED_LINK``, 2 mm / 2 deg; file ``assets/robots/panda/panda_reach.json``).

    It is checked against ``robot`` (default: the bundled URDF, read without meshes): a
    ValueError says so if that robot's kinematics hash (:func:`kinematics_hash`) differs
    from the one the model was fitted to, e.g. after the URDF was edited; then refit it
    with ``python assets/robots/panda/make_reach_model.py`` or :meth:`ReachModel.fit`.
    """
    from .assets import asset_path, default_robot

    model = ReachModel.load(asset_path(BUNDLED))
    if robot is None:
        from .robot import Robot

        robot = Robot.from_urdf(default_robot(), load_meshes=False)
    require_robot(robot)
    found, fitted = kinematics_hash(robot), model.meta.get("kinematics_sha256")
    if found != fitted:
        raise ValueError(f"the bundled reach model ({BUNDLED}) was fitted to robot "
                         f"{model.meta.get('robot')!r} with kinematics hash {str(fitted)[:12]}..., "
                         f"but {robot.name!r} has {found[:12]}... (its URDF's joints, origins, "
                         f"axes or limits differ): refit it with python "
                         f"assets/robots/panda/make_reach_model.py or ReachModel.fit")
    return model


def _unit(value: Any, name: str) -> Array:
    """A unit 3-vector from a file (ValueError naming ``name`` otherwise)."""
    v = float_array(value, name, shape=(3,), finite=True)
    if abs(np.linalg.norm(v) - 1.0) > 1e-9:
        raise ValueError(f"{name} must be a unit vector, got {v.tolist()}")
    return v


def _check_tolerance(tolerance) -> tuple[float, float]:
    if not isinstance(tolerance, (tuple, list)) or len(tolerance) != 2:
        raise ValueError(f"tolerance must be (metres, degrees), got {tolerance!r}")
    return (check_number(tolerance[0], "tolerance[0] (metres)", 0, 1, strict_minimum=True),
            check_number(tolerance[1], "tolerance[1] (degrees)", 0, 180, strict_minimum=True))


def _stop(answer) -> None:
    if answer is True:
        raise Cancelled("reach model fit cancelled")
