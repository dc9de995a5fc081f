"""Where should a mobile manipulator stand to grasp an object? Base placement on a floor.

:func:`place_base` scores base poses ``(x, y, yaw)`` on a grid over a floor
region by the calibrated probability (a :class:`qgmm.reach_model.ReachModel`)
that a grasp of the object is reachable from there, and verifies the best
bases with the robot's IK.

Frames: the world frame has z up; a base pose puts the robot's root frame at
``(x, y, base_height)`` turned by ``yaw`` about world z. Grasps are hand poses
(position in metres, quaternion scalar first) in the object's frame, moved into
the world by the object's pose, then into each base's frame.

Score of a base: the largest ``P(reachable)`` over the object's grasps (the
probability that the best grasp from there is reachable), ties broken by the
mean (how many grasps are). To keep a query fast, grasps farther from the
shoulder than the arm's largest reach (from the model's FK samples, plus the
tolerance and ``qgmm.reach_model.FAR_MARGIN``) are not scored (probability 0), and the grid is
scored with at most ``max_grasps`` grasps (an even subsample); the ``refine``
best bases are then rescored with every grasp, and the ``verify`` best of those
are solved by IK on their ``ik_grasps`` most probable grasps. The answer is the
best-ranked base where IK reached a grasp, with that grasp and its joint
vector, or none (``verified`` False).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import quaternion as quat
from ._parameters import MAX_ABS_VALUE
from ._validation import check_callback, check_int, check_number, float_array, rng_from

__all__ = ["place_base", "BasePlacement"]

Array = NDArray[np.float64]
CHUNK = 65_536  # poses scored at once


@dataclass
class BasePlacement:
    """Result of :func:`place_base`.

    Attributes
    ----------
    xs, ys, yaws : the grid's axes (metres, metres, radians).
    scores : (len(ys), len(xs), len(yaws)) the base score on the grid (max P over
        the scored grasps; NaN where cancelled).
    heat : (len(ys), len(xs)) the best score over yaw (a floor heat map).
    ranked : (M, 3) the rescored bases ``[x, y, yaw]``, best first, with
        ``ranked_scores (M,)`` (max P over all grasps) and ``ranked_mean (M,)``.
    verified : whether IK reached a grasp from some verified base.
    base : (3,) the best verified base ``[x, y, yaw]`` (``None`` if none).
    grasp_index : the index of its grasp in ``grasps``; ``grasp`` (7,) that grasp in the
        base's frame; ``joints`` its IK solution.
    n_ik : IK targets solved.
    """

    xs: Array
    ys: Array
    yaws: Array
    scores: Array
    heat: Array
    ranked: Array
    ranked_scores: Array
    ranked_mean: Array
    verified: bool
    base: Array | None
    grasp_index: int | None
    grasp: Array | None
    joints: Array | None
    n_ik: int


def world_grasps(grasps: ArrayLike, object_pose: ArrayLike | None) -> Array:
    """``(G, 7)`` grasps in the world: ``grasps (G, 7)`` (object frame) moved by
    ``object_pose (7,) = [x, y, z, qw, qx, qy, qz]`` (``None``: already in the world)."""
    P, Q = _poses(grasps, "grasps", "grasp poses (G, 7)", (None, 7))
    if P.shape[0] == 0:
        raise ValueError("grasps must hold at least one grasp")
    if object_pose is None:
        return np.column_stack([P, quat.canonical(Q)])
    t, r = _poses(object_pose, "object_pose", "[x, y, z, qw, qx, qy, qz]", (7,))
    return np.column_stack([P @ quat.to_matrix(r).T + t,
                            quat.canonical(quat.multiply(r, Q))])


def _poses(value: ArrayLike, name: str, what: str, shape: tuple) -> tuple[Array, Array]:
    """Positions (within ±MAX_ABS_VALUE) and unit quaternions of pose rows ``[p, q]``."""
    A = float_array(value, name, what, shape=shape, finite=True)
    if A.size and np.max(np.abs(A[..., :3])) > MAX_ABS_VALUE:
        raise ValueError(f"{name}: positions must lie within ±{MAX_ABS_VALUE:g}")
    zero = np.max(np.abs(A[..., 3:]), axis=-1, initial=0.0) == 0.0
    if np.any(zero):
        at = f" (row {int(np.flatnonzero(zero)[0])})" if A.ndim == 2 else ""
        raise ValueError(f"{name}: a zero quaternion{at} is no orientation")
    return A[..., :3], quat.normalize(A[..., 3:]) if A.size else A[..., 3:]


def to_base(W: Array, base: Array, height: float) -> Array:
    """Poses ``W (G, 7)`` in the world -> in the frame of ``base = [x, y, yaw]``."""
    c, s = np.cos(base[2]), np.sin(base[2])
    d = W[:, :3] - [base[0], base[1], height]
    P = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]])
    turn = np.array([np.cos(base[2] / 2), 0.0, 0.0, -np.sin(base[2] / 2)])
    return np.column_stack([P, quat.canonical(quat.multiply(turn, W[:, 3:]))])


def _scores(model, W: Array, bases: Array, height: float, reach: float
            ) -> tuple[Array, Array]:
    """Max and mean ``P(reachable)`` over grasps ``W`` from each of ``bases (B, 3)``."""
    B, G = bases.shape[0], W.shape[0]
    best, mean = np.zeros(B), np.zeros(B)
    c, s = np.cos(bases[:, 2])[:, None], np.sin(bases[:, 2])[:, None]
    dx = W[None, :, 0] - bases[:, 0:1]
    dy = W[None, :, 1] - bases[:, 1:2]
    px, py = c * dx + s * dy, -s * dx + c * dy                 # (B, G)
    pz = np.broadcast_to(W[None, :, 2] - height, (B, G))
    sh = model.shoulder
    near = (px - sh[0]) ** 2 + (py - sh[1]) ** 2 + (pz - sh[2]) ** 2 <= reach ** 2
    bi, gi = np.nonzero(near)
    if bi.size == 0:
        return best, mean
    half = bases[bi, 2] / 2
    turn = np.column_stack([np.cos(half), np.zeros((bi.size, 2)), -np.sin(half)])
    p = np.empty(bi.size)
    for a in range(0, bi.size, CHUNK):
        sl = slice(a, a + CHUNK)
        X = np.column_stack([px[bi[sl], gi[sl]], py[bi[sl], gi[sl]], pz[bi[sl], gi[sl]],
                             quat.multiply(turn[sl], W[gi[sl], 3:])])
        p[sl] = model.probability_ambient(X)
    np.maximum.at(best, bi, p)
    np.add.at(mean, bi, p)
    return best, mean / G


def place_base(reach_model, grasps: ArrayLike, object_pose: ArrayLike | None,
               region: tuple[float, float, float, float], robot=None, *,
               resolution: float = 0.1, n_yaw: int = 12, base_height: float = 0.0,
               max_grasps: int = 32, refine: int = 24, verify: int = 6, ik_grasps: int = 8,
               random_state: int | np.random.Generator | None = 0,
               callback: Callable[[int, int], bool | None] | None = None) -> BasePlacement:
    """Base poses in ``region`` ranked by the probability that a grasp is reachable.

    Parameters
    ----------
    reach_model : a :class:`qgmm.reach_model.ReachModel` of the robot (root frame).
    grasps : (G, 7) grasp poses in the object's frame (metres, ``[w, x, y, z]``).
    object_pose : (7,) the object's world pose, or ``None`` if ``grasps`` are in the world.
    region : ``(x_min, x_max, y_min, y_max)`` of the base's position (metres).
    robot : the :class:`qgmm.robot.Robot`: verify the best bases by IK (``None``: no
        verification, ``verified`` False).
    resolution : grid spacing in metres; ``n_yaw`` headings over a full turn.
    base_height : height of the robot's root frame above the world origin.
    max_grasps, refine, verify, ik_grasps : the speed knobs of the module docstring.
    callback : ``callback(done, total)`` after each block of grid rows; ``True`` cancels
        (the grid keeps NaN where it was not scored; refinement and IK still run on
        what was scored).
    """
    from .reach_model import ReachModel, _check_tolerance

    if not isinstance(reach_model, ReachModel):
        raise ValueError(f"reach_model must be a qgmm.reach_model.ReachModel, got "
                         f"{type(reach_model).__name__}")
    if robot is not None:
        reach_model.check_robot(robot)
    W = world_grasps(grasps, object_pose)
    reg = float_array(region, "region", "(x_min, x_max, y_min, y_max)", shape=(4,),
                      finite=True)
    if not (reg[0] <= reg[1] and reg[2] <= reg[3]) or np.max(np.abs(reg)) > MAX_ABS_VALUE:
        raise ValueError(f"region must be (x_min, x_max, y_min, y_max) with min <= max, "
                         f"within ±{MAX_ABS_VALUE:g}, got {reg.tolist()}")
    resolution = check_number(resolution, "resolution", 1e-3, None)
    # squared distances between bases and grasps must not overflow
    height = check_number(base_height, "base_height", -MAX_ABS_VALUE, MAX_ABS_VALUE)
    n_yaw = check_int(n_yaw, "n_yaw", 1, 3600)
    max_grasps = check_int(max_grasps, "max_grasps", 1, 10**6)
    refine = check_int(refine, "refine", 1, 10**5)
    verify = check_int(verify, "verify", 0, 10**4)
    ik_grasps = check_int(ik_grasps, "ik_grasps", 1, 10**4)
    callback = check_callback(callback)
    rng = rng_from(random_state)
    nx, ny = ((reg[1] - reg[0]) / resolution + 1, (reg[3] - reg[2]) / resolution + 1)
    if nx * ny * n_yaw > 10**7:  # counted before the grid is allocated
        raise ValueError(f"the grid over region {reg.tolist()} has {nx * ny * n_yaw:.3g} "
                         "bases (more than 10^7): shrink region, coarsen resolution or lower "
                         "n_yaw")
    xs = np.arange(reg[0], reg[1] + 1e-9, resolution)
    ys = np.arange(reg[2], reg[3] + 1e-9, resolution)
    yaws = np.arange(n_yaw, dtype=np.float64) * (2 * np.pi / n_yaw)
    tol = _check_tolerance(tuple(reach_model.meta.get("tolerance", (0.002, 2.0))))
    reach = reach_model.reach_limit()
    sub = W if W.shape[0] <= max_grasps else \
        W[np.linspace(0, W.shape[0] - 1, max_grasps).round().astype(int)]

    scores = np.full((ys.size, xs.size, n_yaw), np.nan)
    means = np.full_like(scores, np.nan)
    X, Y, A = np.meshgrid(xs, ys, yaws, indexing="xy")           # (ny, nx, n_yaw)
    rows_per_block = max(1, 4096 // max(xs.size * n_yaw, 1))
    for r0 in range(0, ys.size, rows_per_block):
        r1 = min(ys.size, r0 + rows_per_block)
        bases = np.column_stack([X[r0:r1].ravel(), Y[r0:r1].ravel(), A[r0:r1].ravel()])
        b, m = _scores(reach_model, sub, bases, height, reach)
        scores[r0:r1] = b.reshape(r1 - r0, xs.size, n_yaw)
        means[r0:r1] = m.reshape(r1 - r0, xs.size, n_yaw)
        if callback is not None and callback(r1, ys.size) is True:
            break
    flat_s = np.nan_to_num(scores.ravel(), nan=-1.0)
    flat_m = np.nan_to_num(means.ravel(), nan=-1.0)
    top = np.lexsort((-flat_m, -flat_s))[:refine]
    top = top[flat_s[top] >= 0]
    cand = np.column_stack([X.ravel()[top], Y.ravel()[top], A.ravel()[top]])
    full_s, full_m = _scores(reach_model, W, cand, height, reach) if cand.size else \
        (np.zeros(0), np.zeros(0))
    order = np.lexsort((-full_m, -full_s))
    ranked, rs, rm = cand[order], full_s[order], full_m[order]

    verified, best = False, None
    g_index = None
    grasp = joints = None
    n_ik = 0
    if robot is not None and verify and ranked.shape[0]:
        kw = reach_model.ik_frame()
        for base in ranked[:verify]:
            Wb = to_base(W, base, height)
            p = reach_model.probability_ambient(Wb)
            pick = np.argsort(-p, kind="stable")[:ik_grasps]
            pick = pick[p[pick] > 0]
            if pick.size == 0:
                continue
            res = robot.ik(Wb[pick, :3], Wb[pick, 3:], n_starts=4,
                           random_state=rng, position_tol=tol[0], angle_tol=tol[1], **kw)
            n_ik += pick.size
            ok = np.flatnonzero(np.asarray(res.success))
            if ok.size:
                verified, best = True, base.copy()
                g_index = int(pick[ok[0]])
                grasp, joints = Wb[g_index].copy(), np.asarray(res.q)[ok[0]].copy()
                break
    heat = np.max(np.where(np.isnan(scores), -np.inf, scores), axis=2)
    heat = np.where(np.isinf(heat), np.nan, heat)
    return BasePlacement(xs=xs, ys=ys, yaws=yaws, scores=scores, heat=heat, ranked=ranked,
                         ranked_scores=rs, ranked_mean=rm, verified=verified, base=best,
                         grasp_index=g_index, grasp=grasp, joints=joints, n_ik=n_ik)
