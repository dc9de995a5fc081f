"""Batched inverse kinematics: damped least squares (Levenberg-Marquardt) within joint limits.

:meth:`qgmm.robot.Robot.ik` is the public entry point; this module holds the
solver, which works on a kinematic chain of :mod:`qgmm.robot` (the same
structure-of-arrays form its forward kinematics evaluates) and is vectorised
over every (target, start) pair at once.

The residual of a joint vector ``q`` for a target pose ``(p*, q*)`` is

    e(q) = [ p* - p(q) ;  L * log_map(q(q), q*) ]

(position in metres, then the world-frame rotation vector from the current to
the target orientation, in radians, scaled by a length ``L`` in metres per
radian so that both parts are commensurate). The Jacobian is analytic: for a
revolute joint with world axis ``z_i`` through the point ``o_i``,
``dp/dq_i = z_i x (p - o_i)`` and ``dw/dq_i = z_i``; for a prismatic joint
``dp/dq_i = R_i a_i``; a mimic joint adds ``multiplier`` times its column to
its leader's. Each iteration solves ``(J^T J + lambda I) dq = J^T e`` for every
problem, projects onto the joint limits (continuous joints wrap into
``[-pi, pi)``), and accepts the step if the cost ``|e|^2`` fell (then
``lambda`` shrinks, towards Gauss-Newton and its quadratic convergence) or
rejects it (``lambda`` grows). Joints at a limit whose descent direction
points out of the box are frozen for that step. When ``lambda`` exceeds
``1e8`` (a local minimum, or a target out of reach), or when ten iterations
did not halve the cost, the start begins again from a random configuration,
up to ``2 S`` restarts per target (``S`` starts). A start stops when it is
within the tolerances or after ``max_iter`` iterations in all; a target stops as soon as one of its
starts succeeds. Targets farther from the chain's first joint than the sum
of its link lengths (and prismatic travel) are reported as failures without
iterating.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:  # pragma: no cover
    from .robot import _Chain

__all__ = ["IKResult"]

Array = NDArray[np.float64]
_LAMBDA0 = 1e-3
_LAMBDA_MIN = 1e-12
_LAMBDA_MAX = 1e8
_CHECK = 10  # iterations between progress checks


@dataclass(frozen=True)
class IKResult:
    """Joint vectors solving inverse kinematics for ``M`` target poses.

    Attributes
    ----------
    q : (M, n_joints) joint vectors (order of ``Robot.joint_names``), within
        the joint limits. For a target that failed, the best start found.
    success : (M,) bool, position and angle errors within the tolerances.
    position_error : (M,) distance in metres between the link's position at
        ``q`` and the target.
    angle_error : (M,) geodesic angle in degrees between the link's
        orientation at ``q`` and the target.
    iterations : (M,) solver iterations spent on the returned start.

    For one target given as ``(3,)`` and ``(4,)``, the fields are ``(n_joints,)``
    and scalars.
    """

    q: Array
    success: NDArray[np.bool_] | bool
    position_error: Array | float
    angle_error: Array | float
    iterations: NDArray[np.int64] | int

    @property
    def position_error_mm(self) -> Array | float:
        """``position_error`` in millimetres."""
        return self.position_error * 1e3

    def __len__(self) -> int:
        return 1 if np.ndim(self.success) == 0 else int(np.shape(self.success)[0])


class SeedBank:
    """Joint vectors of stored reachable samples, searchable by pose.

    A pose ``(p, q)`` is embedded as ``[p, L q]`` (and ``[p, -L q]``, so that
    the sign of a quaternion does not matter); the nearest samples in that
    space are close in position and in orientation (``|q - q'|^2`` is about
    ``theta^2 / 4``).
    """

    def __init__(self, joints: Array, positions: Array, quaternions: Array,
                 length: float) -> None:
        from scipy.spatial import cKDTree

        self.joints = np.ascontiguousarray(joints, dtype=np.float64)
        self.length = float(length)
        q = self.length * np.asarray(quaternions, dtype=np.float64)
        points = np.vstack([np.hstack([positions, q]), np.hstack([positions, -q])])
        self._tree = cKDTree(points)
        self._n = len(self.joints)

    def nearest(self, positions: Array, quaternions: Array, k: int) -> NDArray[np.intp]:
        """Indices ``(M, k)`` into ``joints`` of the ``k`` nearest samples of each target."""
        k = min(int(k), self._n)
        if k == 0:
            return np.empty((len(positions), 0), dtype=np.intp)
        points = np.hstack([positions, self.length * quaternions])
        _, idx = self._tree.query(points, k=k)
        return np.asarray(idx, dtype=np.intp).reshape(len(positions), k) % self._n


def orientation_length(positions: Array) -> float:
    """Metres per radian that make orientation residuals commensurate with positions.

    Half the RMS distance of reachable positions from their centroid (about
    0.2 m for a Panda); 1 when the positions do not spread.
    """
    spread = float(np.sqrt(np.mean(np.sum((positions - positions.mean(axis=0)) ** 2, axis=1))))
    return 0.5 * spread if spread > 0.0 and np.isfinite(spread) else 1.0


class _Plan:
    """What the Jacobian needs of a chain: used columns, revolute mask, column weights."""

    def __init__(self, chain: _Chain) -> None:
        self.chain = chain
        used = sorted({s.index for s in chain.steps})
        self.cols = np.asarray(used, dtype=np.intp)
        column = {j: i for i, j in enumerate(used)}
        k = len(chain.steps)
        self.revolute = np.array([s.kind == "revolute" for s in chain.steps], dtype=bool)
        # W[c, i]: how much step i moves per unit of used column c (mimic multipliers)
        self.W = np.zeros((len(used), k))
        for i, s in enumerate(chain.steps):
            self.W[column[s.index], i] += s.multiplier
        self.identity = self.W.shape[0] == self.W.shape[1] and np.array_equal(
            self.W, np.eye(k))


def _pose_and_jacobian(plan: _Plan, q: Array) -> tuple[Array, Array, Array]:
    """Positions (B, 3), canonical quaternions (B, 4) and the Jacobian (B, 6, n_cols).

    Rows of the Jacobian: linear velocity (3), then world-frame angular
    velocity (3), per unit of each used joint-vector column (``plan.cols``).
    """
    from .robot import _EYE3, _soa_to_quaternions

    chain = plan.chain
    B, k = q.shape[0], len(chain.steps)
    R = np.empty((3, 3, B))
    R[:] = chain.first_R[:, :, None]
    t = np.empty((3, B))
    t[:] = chain.first_t[:, None]
    tmp = np.empty((3, B))
    Z = np.empty((k, 3, B))  # revolute: world axis; prismatic: world motion per unit
    O = np.zeros((k, 3, B))  # revolute: a point on the axis
    for i, s in enumerate(chain.steps):
        x = q[:, s.index]
        if s.multiplier != 1.0:
            x = x * s.multiplier
        if s.offset != 0.0:
            x = x + s.offset
        if s.kind == "revolute":
            c, sn = np.cos(x), np.sin(x)
            col0, col1 = R[:, 0], R[:, 1]
            np.copyto(tmp, col0)
            col0 *= c
            col0 += sn * col1
            col1 *= c
            tmp *= sn
            col1 -= tmp
            Z[i] = R[:, 2]
            O[i] = t
        else:
            d = np.matmul(s.axis, R)  # (3, B): R @ axis
            Z[i] = d
            t += x * d
        if np.any(s.after_t != 0.0):
            t += np.matmul(s.after_t, R)
        if not np.array_equal(s.after_R, _EYE3):
            R = np.matmul(s.after_R.T, R)  # R @ after_R in the (3, 3, B) layout
    V = np.zeros((k, 6, B))
    D = t - O
    z0, z1, z2 = Z[:, 0], Z[:, 1], Z[:, 2]
    d0, d1, d2 = D[:, 0], D[:, 1], D[:, 2]
    rev = plan.revolute
    V[:, 0] = np.where(rev[:, None], z1 * d2 - z2 * d1, z0)
    V[:, 1] = np.where(rev[:, None], z2 * d0 - z0 * d2, z1)
    V[:, 2] = np.where(rev[:, None], z0 * d1 - z1 * d0, z2)
    V[rev, 3:] = Z[rev]
    if plan.identity:  # one step per column, in order: no mixing needed
        J = V.transpose(2, 1, 0)
    else:
        J = np.tensordot(plan.W, V, axes=(1, 0)).transpose(2, 1, 0)  # (B, 6, n_cols)
    return t.T.copy(), _soa_to_quaternions(R), np.ascontiguousarray(J)


def _residual(p: Array, q: Array, target_p: Array, target_q: Array, length: float
              ) -> tuple[Array, Array, Array]:
    """Weighted residuals (B, 6), position errors (B,) in m and angle errors (B,) in rad.

    The orientation part is ``log_map(q, target_q)`` (world-frame rotation
    vector), written out on components for speed.
    """
    dp = target_p - p
    w1, x1, y1, z1 = target_q.T
    w2, x2, y2, z2 = q.T          # r = target ⊗ conj(q)
    rw = w1 * w2 + x1 * x2 + y1 * y2 + z1 * z2
    rx = -w1 * x2 + x1 * w2 - y1 * z2 + z1 * y2
    ry = -w1 * y2 + x1 * z2 + y1 * w2 - z1 * x2
    rz = -w1 * z2 - x1 * y2 + y1 * x2 + z1 * w2
    vn = np.sqrt(rx * rx + ry * ry + rz * rz)
    angle = 2.0 * np.arctan2(vn, np.abs(rw))
    scale = np.where(vn > 0.0, angle / np.where(vn > 0.0, vn, 1.0),
                     2.0 / np.maximum(np.abs(rw), 1e-300))
    scale = np.where(rw < 0.0, -scale, scale)
    e = np.empty((p.shape[0], 6))
    e[:, :3] = dp
    e[:, 3], e[:, 4], e[:, 5] = (length * scale) * rx, (length * scale) * ry, \
        (length * scale) * rz
    return e, np.sqrt(np.einsum("ij,ij->i", dp, dp)), angle


def solve(chain: _Chain, limits: Array, wrap: NDArray[np.bool_], target_p: Array,
          target_q: Array, starts: Array, *, position_tol: float, angle_tol: float,
          max_iter: int, length: float, rng: np.random.Generator | None = None,
          keep_first: bool = False, max_restarts: int | None = None) -> IKResult:
    """Solve ``M`` targets from ``S`` starts each.

    Parameters
    ----------
    chain : the link's kinematic chain.
    limits : (n_joints, 2) lower, upper.
    wrap : (n_joints,) True for continuous joints (wrapped into ``[-pi, pi)``).
    target_p, target_q : (M, 3) positions, (M, 4) unit quaternions.
    starts : (M, S, n_joints) initial joint vectors, within the limits.
    position_tol : metres; angle_tol : radians.
    max_iter : iterations per start.
    length : metres per radian weighting the orientation residual.
    rng : when given, a start that stalls in a local minimum restarts from a
        uniform random configuration (within the same ``max_iter`` budget).
    max_restarts : restarts per target before it gives up (default ``2 S``).
    keep_first : the first start of each target is the caller's ``q0``: it
        runs on (until it succeeds, stalls or runs out) after another start
        has succeeded, and its solution is preferred.
    """
    M, S, n = starts.shape
    if max_restarts is None:
        max_restarts = 2 * S
    plan = _Plan(chain)
    cols = plan.cols
    n_cols = len(cols)
    lo, hi = limits[cols, 0], limits[cols, 1]
    wrap_c = wrap[cols]
    owner = np.repeat(np.arange(M), S)
    X = starts.reshape(M * S, n).copy()
    tp, tq = target_p[owner], target_q[owner]
    p, q, J = _pose_and_jacobian(plan, X)
    E, perr, aerr = _residual(p, q, tp, tq, length)
    J[:, 3:] *= length
    cost = np.einsum("ij,ij->i", E, E)
    lam = np.full(M * S, _LAMBDA0)
    iters = np.zeros(M * S, dtype=np.int64)
    done = (perr <= position_tol) & (aerr <= angle_tol)
    # a sound bound on the reach: |p - first_t| <= sum |after_t| + sum |x axis| (prismatic)
    reach = 0.0
    for s in chain.steps:
        reach += float(np.linalg.norm(s.after_t))
        if s.kind == "prismatic":
            x = s.multiplier * limits[s.index] + s.offset
            reach += float(np.abs(x).max() * np.linalg.norm(s.axis))
    out_of_reach = np.linalg.norm(target_p - chain.first_t, axis=1) > \
        reach * (1.0 + 1e-9) + position_tol
    stalled = out_of_reach[owner].copy()  # not worth an iteration
    solved = np.zeros(M, dtype=bool)
    np.logical_or.at(solved, owner, done)
    eye = np.eye(n_cols)
    first = np.zeros(M * S, dtype=bool)  # the q0 start of each target, while it runs as such
    if keep_first:
        first[::S] = ~done[::S]
    checkpoint = cost.copy()
    since = np.zeros(M * S, dtype=np.int64)
    restarts = np.zeros(M, dtype=np.int64)
    best_cost = np.full(M, np.inf)      # configurations given up by restarts
    best_q = np.zeros((M, n))
    best_err = np.zeros((M, 2))
    for _ in range(max_iter if n_cols else 0):
        # a solved target stops, except its q0 start, which may still finish (continuity)
        active = np.flatnonzero(~done & ~stalled & (~solved[owner] | first))
        if active.size == 0:
            break
        Ja, Ea, Xa = J[active], E[active], X[active][:, cols]
        g = np.einsum("bki,bk->bi", Ja, Ea)  # J^T e: the descent direction
        frozen = ((Xa <= lo) & (g < 0.0) & ~wrap_c) | ((Xa >= hi) & (g > 0.0) & ~wrap_c)
        if frozen.any():
            Ja = Ja * ~frozen[:, None, :]
            g = np.where(frozen, 0.0, g)
        A = np.matmul(Ja.transpose(0, 2, 1), Ja)  # J^T J (3x faster than einsum here)
        A += lam[active, None, None] * eye
        dq = np.linalg.solve(A, g[:, :, None])[:, :, 0]
        cand = Xa + dq
        cand = np.where(wrap_c, np.mod(cand + np.pi, 2.0 * np.pi) - np.pi, np.clip(cand, lo, hi))
        Xc = X[active].copy()
        Xc[:, cols] = cand
        pc, qc, Jc = _pose_and_jacobian(plan, Xc)
        Ec, perr_c, aerr_c = _residual(pc, qc, tp[active], tq[active], length)
        Jc[:, 3:] *= length
        cost_c = np.einsum("ij,ij->i", Ec, Ec)
        iters[active] += 1
        better = cost_c < cost[active]
        good = active[better]
        X[good], E[good], J[good], cost[good] = Xc[better], Ec[better], Jc[better], cost_c[better]
        perr[good], aerr[good] = perr_c[better], aerr_c[better]
        lam[good] = np.maximum(lam[good] * 0.3, _LAMBDA_MIN)
        bad = active[~better]
        lam[bad] *= 10.0
        stuck = bad[lam[bad] > _LAMBDA_MAX]
        # slow progress (a valley along a joint limit, a near-singular pose): less than
        # halving the cost in _CHECK iterations counts as stuck too
        since[active] += 1
        check = active[since[active] % _CHECK == 0]
        slow = check[cost[check] > 0.5 * checkpoint[check]]
        checkpoint[check] = cost[check]
        stuck = np.union1d(stuck, slow)
        now = good[(perr[good] <= position_tol) & (aerr[good] <= angle_tol)]
        done[now] = True
        solved[owner[now]] = True
        first[now] = False
        if stuck.size and rng is not None:
            # a local minimum: start again from a random configuration (same budget);
            # keep the old one if it is the target's best so far
            first[stuck] = False
            stuck = stuck[~solved[owner[stuck]]]
            np.add.at(restarts, owner[stuck], 1)
            spent = restarts[owner[stuck]] > max_restarts  # this target has tried enough
            stalled[stuck[spent]] = True
            stuck = stuck[~spent]
            stuck = stuck[np.argsort(-cost[stuck], kind="stable")]  # the best is written last
            fresh = X[stuck].copy()
            fresh[:, cols] = lo + (hi - lo) * rng.random((stuck.size, n_cols))
            pf, qf, Jf = _pose_and_jacobian(plan, fresh)
            Ef, perr_f, aerr_f = _residual(pf, qf, tp[stuck], tq[stuck], length)
            Jf[:, 3:] *= length
            keep_old = cost[stuck] < best_cost[owner[stuck]]
            best_cost[owner[stuck[keep_old]]] = cost[stuck[keep_old]]
            best_q[owner[stuck[keep_old]]] = X[stuck[keep_old]]
            best_err[owner[stuck[keep_old]]] = np.column_stack(
                [perr[stuck[keep_old]], aerr[stuck[keep_old]]])
            X[stuck], E[stuck], J[stuck] = fresh, Ef, Jf
            cost[stuck] = np.einsum("ij,ij->i", Ef, Ef)
            perr[stuck], aerr[stuck] = perr_f, aerr_f
            lam[stuck] = _LAMBDA0
            checkpoint[stuck] = cost[stuck]
            since[stuck] = 0
            now = stuck[(perr_f <= position_tol) & (aerr_f <= angle_tol)]
            done[now] = True
            solved[owner[now]] = True
        elif stuck.size:
            stalled[stuck] = True
            first[stuck] = False
    # per target: the first successful start, else the start of lowest cost
    key = np.where(done, 0.0, 1.0 + cost).reshape(M, S)
    best = np.argmin(key, axis=1) + np.arange(M) * S
    q_out, ok = X[best], done[best]
    p_out, a_out = perr[best], aerr[best]
    older = ~ok & (best_cost < cost[best])  # a configuration abandoned by a restart was better
    q_out[older] = best_q[older]
    p_out[older], a_out[older] = best_err[older, 0], best_err[older, 1]
    return IKResult(q=q_out, success=ok, position_error=p_out,
                    angle_error=np.degrees(a_out), iterations=iters[best])
