"""Robots from URDF files: batched forward kinematics and reachable-space samples.

:class:`Robot` parses a URDF with `yourdfpy` and evaluates the forward
kinematics of many joint vectors at once in numpy, from the joints yourdfpy
parsed (``fixed``, ``revolute``, ``continuous``, ``prismatic``, and ``mimic``
joints following their leader with ``multiplier * q + offset``). The result
agrees with yourdfpy's own ``update_cfg`` + ``get_transform`` to rounding (the
tests check 1e-9 on the bundled arm and on third-party robots) and is orders of
magnitude faster per sample (see ``benchmarks/fk_results.md``).

Conventions: poses are of a link frame in the robot's root-link frame;
positions in the URDF's units (metres), orientations as unit quaternions,
scalar first ``[w, x, y, z]``, canonical (``w >= 0``). Joint vectors are in
the order of :attr:`Robot.joint_names` (yourdfpy's actuated joints), radians
for revolute joints and metres for prismatic ones.

As in yourdfpy, a revolute axis is normalised and a prismatic joint moves by
``q * axis`` as written in the file. ``floating`` and ``planar`` joints are not
supported: they are held at their origin (with a warning) and are not part of
the joint vector.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import kernels
from . import quaternion as quat
from .data import PoseData

__all__ = ["Robot"]

Array = NDArray[np.float64]
PathLike = str | os.PathLike
DEFAULT_CHUNK_SIZE = 65_536
_MOVABLE = ("revolute", "continuous", "prismatic")
#: Link-name fragments preferred as the default link among equally long chains.
_TIP_HINTS = ("tcp", "tool", "ee", "end_effector", "flange", "grasp")


@dataclass(frozen=True)
class _Step:
    """One movable joint of a chain, in its canonical frame, followed by a constant transform.

    Revolute joints are rotated into a frame where their axis is z (the frame
    change is folded into the neighbouring constants), so the motion is a
    cheap right-multiplication by ``Rz(q)``; prismatic joints translate by
    ``q * axis``.
    """

    kind: str             # "revolute" (about z) or "prismatic" (along axis)
    index: int            # column of the joint vector driving this joint
    multiplier: float
    offset: float
    axis: Array           # prismatic: (3,) axis as written (in the canonical frame)
    after_R: Array        # (3, 3) constant rotation applied after the motion
    after_t: Array        # (3,) constant translation applied after the motion


@dataclass(frozen=True)
class _Chain:
    """``T = C_0 M_1 C_1 ... M_k C_k`` with constants ``C_i`` and joint motions ``M_i``."""

    first_R: Array
    first_t: Array
    steps: tuple[_Step, ...]


class Robot:
    """A URDF robot with batched forward kinematics.

    Build one with :meth:`from_urdf`. Attributes:

    - ``urdf``: the ``yourdfpy.URDF`` (its scene renders the robot);
    - ``name``, ``source`` (the file), ``root_link``;
    - ``joint_names``: the actuated joints in yourdfpy's order (mimic, fixed,
      floating and planar joints are not listed);
    - ``joint_limits``: ``(n_joints, 2)`` lower, upper (continuous joints
      ``(-pi, pi)``);
    - ``link_names``: every link, in file order;
    - ``default_link``: the tip of the longest chain (most revolute joints
      from the root; ties: fewest prismatic joints, then most joints in all,
      then a name containing tcp/tool/ee/flange/grasp), e.g.
      ``panda_hand_tcp`` for a Panda.
    """

    def __init__(self, urdf, source: str = "<urdf>") -> None:
        self.urdf = urdf
        self.source = str(source)
        robot = urdf.robot
        self.name = str(robot.name or Path(self.source).stem)
        self.link_names: list[str] = [link.name for link in robot.links]
        if not self.link_names:
            raise ValueError(f"{self.source}: the URDF has no links")
        links = set(self.link_names)
        self._parent: dict[str, object] = {}  # child link -> joint
        for j in robot.joints:
            if j.parent not in links or j.child not in links:
                missing = j.parent if j.parent not in links else j.child
                raise ValueError(f"{self.source}: joint {j.name!r} refers to the unknown link "
                                 f"{missing!r}")
            if j.child in self._parent:
                raise ValueError(f"{self.source}: link {j.child!r} is the child of two joints "
                                 f"({self._parent[j.child].name!r} and {j.name!r})")
            self._parent[j.child] = j
        roots = [n for n in self.link_names if n not in self._parent]
        if not roots:
            raise ValueError(f"{self.source}: the joints form a cycle (no root link)")
        self.root_link = roots[0]
        if len(roots) > 1:
            warnings.warn(f"{self.source}: {len(roots)} root links {roots}; using "
                          f"{self.root_link!r} (links under the others have no pose)", stacklevel=3)
        unsupported = [j.name for j in robot.joints if j.type in ("floating", "planar")]
        if unsupported:
            warnings.warn(f"{self.source}: floating/planar joints {unsupported} are held at "
                          f"their origin and are not part of the joint vector", stacklevel=3)
        for j in robot.joints:
            if j.type not in (*_MOVABLE, "fixed", "floating", "planar"):
                raise ValueError(f"{self.source}: joint {j.name!r} has unknown type {j.type!r}")
        self.joint_names: list[str] = [n for n in urdf.actuated_joint_names
                                       if urdf.joint_map[n].type in _MOVABLE]
        self._index = {n: i for i, n in enumerate(self.joint_names)}
        self.joint_limits = self._limits()
        self._chains: dict[str, _Chain] = {}
        self.default_link = self._default_link()

    # ------------------------------------------------------------ loading
    @classmethod
    def from_urdf(cls, path: PathLike, load_meshes: bool = True,
                  mesh_dir: PathLike | None = None) -> Robot:
        """Load a URDF file with yourdfpy.

        Parameters
        ----------
        path : the ``.urdf`` file.
        load_meshes : load the visual mesh files (for rendering). Mesh files
            that cannot be found or read give a warning; kinematics never need
            them.
        mesh_dir : where relative and ``package://`` mesh paths are looked up
            (default: the URDF's folder and its parents, as yourdfpy does).
        """
        import yourdfpy

        path = Path(path)
        source = str(path)
        if not path.is_file():
            raise ValueError(f"{source}: no such file" if not path.exists()
                             else f"{source}: not a file")
        mesh_dir = str(path.parent if mesh_dir is None else mesh_dir)
        try:
            urdf = yourdfpy.URDF.load(source, build_scene_graph=True, load_meshes=False,
                                      mesh_dir=mesh_dir)
        except Exception as exc:  # yourdfpy/lxml raise many kinds
            raise ValueError(f"{source}: not a readable URDF ({type(exc).__name__}: {exc})"
                             ) from None
        if urdf.robot is None or not urdf.robot.links:
            raise ValueError(f"{source}: not a URDF robot description (no links)")
        if load_meshes:
            urdf = _with_meshes(urdf, yourdfpy, mesh_dir, source)
        return cls(urdf, source)

    def _limits(self) -> Array:
        limits = np.empty((len(self.joint_names), 2))
        for i, n in enumerate(self.joint_names):
            j = self.urdf.joint_map[n]
            if j.type == "continuous":
                limits[i] = (-np.pi, np.pi)
                continue
            if j.limit is None:
                fallback = (-np.pi, np.pi) if j.type == "revolute" else (0.0, 0.0)
                warnings.warn(f"{self.source}: {j.type} joint {n!r} has no <limit>; using "
                              f"{fallback}", stacklevel=4)
                limits[i] = fallback
                continue
            lo = 0.0 if j.limit.lower is None else float(j.limit.lower)
            hi = 0.0 if j.limit.upper is None else float(j.limit.upper)
            if not (np.isfinite(lo) and np.isfinite(hi)) or lo > hi:
                raise ValueError(f"{self.source}: joint {n!r} has limits lower={lo}, upper={hi}; "
                                 f"expected finite lower <= upper")
            limits[i] = (lo, hi)
        return limits

    def _path(self, link: str) -> list:
        """Joints from the root to ``link``."""
        if link not in self._parent and link != self.root_link:
            if link in self.link_names:
                raise ValueError(f"link {link!r} is not connected to the root link "
                                 f"{self.root_link!r}")
            raise ValueError(f"unknown link {link!r}; {self.name} has {self.link_names}")
        path = []
        while link != self.root_link:
            if link not in self._parent:
                raise ValueError(f"link {link!r} is not connected to the root link "
                                 f"{self.root_link!r}")
            j = self._parent[link]
            path.append(j)
            link = j.parent
        return path[::-1]

    def _default_link(self) -> str:
        best, best_key = self.root_link, (-1, 0, -1, False)
        for link in self.link_names:
            try:
                path = self._path(link)
            except ValueError:
                continue
            hint = any(h in link.lower() for h in _TIP_HINTS)
            key = (sum(j.type in ("revolute", "continuous") for j in path),
                   -sum(j.type == "prismatic" for j in path), len(path), hint)
            if key > best_key:
                best, best_key = link, key
        return best

    @property
    def n_joints(self) -> int:
        """Length of a joint vector."""
        return len(self.joint_names)

    def __repr__(self) -> str:
        return (f"Robot({self.name!r}, {self.n_joints} joints, {len(self.link_names)} links, "
                f"default link {self.default_link!r})")

    # --------------------------------------------------------- kinematics
    def _chain(self, link: str) -> _Chain:
        chain = self._chains.get(link)
        if chain is not None:
            return chain
        moves = []       # (kind, index, multiplier, offset, axis in its canonical frame)
        constants = []   # 4x4 constants between the motions (one more than moves)
        C = np.eye(4)
        for j in self._path(link):
            origin = np.eye(4) if j.origin is None else np.asarray(j.origin, dtype=np.float64)
            C = C @ origin
            if j.type not in _MOVABLE:
                continue
            index, multiplier, offset = self._driver(j)
            axis = np.asarray(j.axis if j.axis is not None else (1.0, 0.0, 0.0), dtype=np.float64)
            norm = float(np.linalg.norm(axis))
            if not norm > 0.0 or not np.all(np.isfinite(axis)):
                raise ValueError(f"{self.source}: joint {j.name!r} has axis {axis.tolist()}; "
                                 f"expected a non-zero vector")
            kind = "prismatic" if j.type == "prismatic" else "revolute"
            if index < 0:  # a mimic joint whose leader is not actuated: constant motion
                C = C @ _motion(kind, axis, offset)
                continue
            if kind == "revolute":
                A = np.eye(4)
                A[:3, :3] = _frame_with_z(axis / norm)
                constants.append(C @ A)   # Rot(a, q) = A Rz(q) A^T
                C = A.T.copy()
                moves.append((kind, index, multiplier, offset, np.zeros(3)))
            else:
                constants.append(C)
                C = np.eye(4)
                moves.append((kind, index, multiplier, offset, axis.copy()))
        constants.append(C)
        steps = tuple(_Step(kind, index, mult, off, axis, constants[i + 1][:3, :3].copy(),
                            constants[i + 1][:3, 3].copy())
                      for i, (kind, index, mult, off, axis) in enumerate(moves))
        chain = _Chain(constants[0][:3, :3].copy(), constants[0][:3, 3].copy(), steps)
        self._chains[link] = chain
        return chain

    def _driver(self, j) -> tuple[int, float, float]:
        """(joint-vector column, multiplier, offset); column -1 means a constant."""
        if j.mimic is None:
            return self._index[j.name], 1.0, 0.0
        mult = 1.0 if j.mimic.multiplier is None else float(j.mimic.multiplier)
        off = 0.0 if j.mimic.offset is None else float(j.mimic.offset)
        if j.mimic.joint in self._index:
            return self._index[j.mimic.joint], mult, off
        warnings.warn(f"{self.source}: joint {j.name!r} mimics {j.mimic.joint!r}, which is not "
                      f"actuated; it is held at its offset {off} (as yourdfpy does)", stacklevel=4)
        return -1, mult, off

    def _check_q(self, q: ArrayLike) -> tuple[Array, bool]:
        try:
            q = np.asarray(q, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("joint vectors must be numbers") from None
        single = q.ndim == 1
        if single:
            q = q[None, :]
        n = self.n_joints
        if q.ndim != 2 or q.shape[1] != n:
            raise ValueError(f"joint vectors must have shape (N, {n}) or ({n},) for "
                             f"{self.joint_names}, got {q.shape}")
        bad = ~np.isfinite(q)
        if bad.any():
            row, col = np.argwhere(bad)[0]
            raise ValueError(f"joint vector {row}: {self.joint_names[col]} is {q[row, col]}")
        return q, single

    def fk(self, q: ArrayLike, link: str | None = None, chunk_size: int = DEFAULT_CHUNK_SIZE
           ) -> tuple[Array, Array]:
        """Forward kinematics of many joint vectors.

        Parameters
        ----------
        q : (N, n_joints) joint vectors (radians / metres, order of
            ``joint_names``), or one ``(n_joints,)`` vector.
        link : the link whose frame is returned (default ``default_link``).

        Returns
        -------
        positions (N, 3) and quaternions (N, 4) (scalar first, canonical) of
        the link frame in the root-link frame; ``(3,)`` and ``(4,)`` for one
        joint vector. Joint limits are not enforced.
        """
        q, single = self._check_q(q)
        chain = self._chain(self.default_link if link is None else link)
        fused = kernels.compiled()
        if fused is not None:  # one fused pass per configuration, no chunking needed
            pos, rot = fused.fk(chain, q)
            return (pos[0], rot[0]) if single else (pos, rot)
        N = q.shape[0]
        pos, rot = np.empty((N, 3)), np.empty((N, 4))
        step = max(1, int(chunk_size))
        for start in range(0, N, step):
            R, t = _evaluate(chain, q[start:start + step])
            pos[start:start + step] = t.T
            rot[start:start + step] = _soa_to_quaternions(R)
        return (pos[0], rot[0]) if single else (pos, rot)

    def fk_matrices(self, q: ArrayLike, link: str | None = None) -> Array:
        """Homogeneous transforms ``(N, 4, 4)`` (or ``(4, 4)`` for one vector) of ``link``."""
        q, single = self._check_q(q)
        R, t = _evaluate(self._chain(self.default_link if link is None else link), q)
        T = np.zeros((q.shape[0], 4, 4))
        T[:, :3, :3], T[:, :3, 3], T[:, 3, 3] = np.moveaxis(R, 2, 0), t.T, 1.0
        return T[0] if single else T

    def link_poses(self, q: ArrayLike, links: Sequence[str] | None = None
                   ) -> dict[str, tuple[Array, Array]]:
        """``{link: (positions, quaternions)}`` for several links (default: all connected ones)."""
        if links is None:
            links = [n for n in self.link_names if self._connected(n)]
        return {n: self.fk(q, n) for n in links}

    def _connected(self, link: str) -> bool:
        try:
            self._path(link)
        except ValueError:
            return False
        return True

    # ----------------------------------------------------------- sampling
    def random_configurations(self, n: int, rng: int | np.random.Generator | None = None
                              ) -> Array:
        """``(n, n_joints)`` joint vectors drawn uniformly within ``joint_limits``."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"n must be a non-negative integer, got {n!r}")
        rng = np.random.default_rng(rng)
        lo, hi = self.joint_limits[:, 0], self.joint_limits[:, 1]
        return lo + (hi - lo) * rng.random((int(n), self.n_joints))

    def sample_reachable(self, n: int, link: str | None = None,
                         rng: int | np.random.Generator | None = None,
                         callback: Callable[[int, int], bool | None] | None = None,
                         chunk_size: int = DEFAULT_CHUNK_SIZE) -> PoseData:
        """Poses of ``link`` at ``n`` joint vectors drawn uniformly within the joint limits.

        Streams in chunks of ``chunk_size`` rows, so memory beyond the output
        arrays (``n * (7 + n_joints) * 8`` bytes) stays at a few tens of MB.
        The draws do not depend on ``chunk_size``: the same ``rng`` seed gives
        the same samples.

        Parameters
        ----------
        n : number of samples.
        link : default ``default_link``.
        rng : seed or ``numpy.random.Generator``.
        callback : ``callback(done, total)`` after each chunk; returning
            ``True`` cancels, and the samples drawn so far are returned (check
            ``len(result) < n``).

        Returns
        -------
        PoseData with ``positions (n, 3)``, ``quaternions (n, 4)`` and
        ``joints (n, n_joints)``; named after the robot and the link.
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer)) \
                or chunk_size < 1:
            raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
        n = int(n)
        link = self.default_link if link is None else link
        chain = self._chain(link)
        rng = np.random.default_rng(rng)
        lo, hi = self.joint_limits[:, 0], self.joint_limits[:, 1]
        joints = np.empty((n, self.n_joints))
        pos, rot = np.empty((n, 3)), np.empty((n, 4))
        fused = kernels.compiled()
        done = 0
        while done < n:
            m = min(int(chunk_size), n - done)
            block = joints[done:done + m]
            rng.random(out=block)
            block *= hi - lo
            block += lo
            if fused is not None:
                fused.fk(chain, block, pos[done:done + m], rot[done:done + m])
            else:
                R, t = _evaluate(chain, block)
                pos[done:done + m] = t.T
                rot[done:done + m] = _soa_to_quaternions(R)
            done += m
            if callback is not None and callback(done, n) is True and done < n:
                joints, pos, rot = joints[:done].copy(), pos[:done].copy(), rot[:done].copy()
                break
        data = PoseData.__new__(PoseData)
        data.positions, data.quaternions, data.joints = pos, rot, joints
        data.time = data.demo = None
        data.name = f"{self.name} reachable {link}"
        return data


# -------------------------------------------------------------- helpers
def _motion(kind: str, axis: Array, q: float) -> Array:
    T = np.eye(4)
    if kind == "prismatic":
        T[:3, 3] = q * axis
    else:
        a = axis / np.linalg.norm(axis)
        K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
        T[:3, :3] = np.eye(3) + np.sin(q) * K + (1.0 - np.cos(q)) * (K @ K)
    return T


def _frame_with_z(a: Array) -> Array:
    """A rotation matrix whose third column is the unit vector ``a`` (exact for +-x, y, z)."""
    helper = np.array([0.0, 0.0, 1.0]) if abs(a[0]) > 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(helper, a)
    u /= np.linalg.norm(u)
    v = np.cross(a, u)
    return np.column_stack([u, v, a])


def _evaluate(chain: _Chain, q: Array) -> tuple[Array, Array]:
    """Rotations ``(3, 3, N)`` and translations ``(3, N)`` of a chain at joint vectors q (N, n).

    Structure-of-arrays layout (each matrix entry is a contiguous length-N
    vector), so that every operation is a fast elementwise pass.
    """
    N = q.shape[0]
    R = np.empty((3, 3, N))
    R[:] = chain.first_R[:, :, None]
    t = np.empty((3, N))
    t[:] = chain.first_t[:, None]
    tmp = np.empty((3, N))
    for s in chain.steps:
        x = q[:, s.index]
        if s.multiplier != 1.0:
            x = x * s.multiplier
        if s.offset != 0.0:
            x = x + s.offset
        if s.kind == "revolute":  # R <- R Rz(x): rotate columns 0 and 1
            c, sn = np.cos(x), np.sin(x)
            col0, col1 = R[:, 0], R[:, 1]
            np.copyto(tmp, col0)
            col0 *= c
            col0 += sn * col1
            col1 *= c
            tmp *= sn
            col1 -= tmp
        else:                     # t <- t + x R axis
            t += x * np.einsum("ijn,j->in", R, s.axis)
        if np.any(s.after_t != 0.0):
            t += np.einsum("ijn,j->in", R, s.after_t)
        if not np.array_equal(s.after_R, _EYE3):
            R = np.einsum("ijn,jk->ikn", R, s.after_R)
    return R, t


def _soa_to_quaternions(R: Array) -> Array:
    """Canonical unit quaternions ``(N, 4)`` of rotation matrices in ``(3, 3, N)`` layout.

    Shepperd's method: from the symmetric matrix ``P = 4 q q^T`` (its diagonal
    and off-diagonal entries are sums and differences of matrix entries), take
    the row of the largest diagonal entry, which is numerically the most
    accurate.
    """
    r00, r01, r02 = R[0]
    r10, r11, r12 = R[1]
    r20, r21, r22 = R[2]
    P = np.empty((4, 4, R.shape[2]))
    P[0, 0] = 1.0 + r00 + r11 + r22
    P[1, 1] = 1.0 + r00 - r11 - r22
    P[2, 2] = 1.0 - r00 + r11 - r22
    P[3, 3] = 1.0 - r00 - r11 + r22
    P[0, 1] = P[1, 0] = r21 - r12
    P[0, 2] = P[2, 0] = r02 - r20
    P[0, 3] = P[3, 0] = r10 - r01
    P[1, 2] = P[2, 1] = r01 + r10
    P[1, 3] = P[3, 1] = r02 + r20
    P[2, 3] = P[3, 2] = r12 + r21
    k = np.argmax(np.stack([P[0, 0], P[1, 1], P[2, 2], P[3, 3]]), axis=0)
    rows = np.take_along_axis(P, k[None, None, :], axis=0)[0]  # (4, N): 4 q_k q
    rows /= np.sqrt(np.einsum("in,in->n", rows, rows))
    return quat.canonical(rows.T)


_EYE3 = np.eye(3)


def _with_meshes(urdf, yourdfpy, mesh_dir: str, source: str):
    """Reload the parsed robot with its visual meshes; warn about missing files."""
    handler = partial(yourdfpy.filename_handler_magic, dir=mesh_dir)
    files = [v.geometry.mesh.filename for link in urdf.robot.links for v in link.visuals
             if v.geometry is not None and v.geometry.mesh is not None]
    if not files:
        return urdf
    import logging

    logger = logging.getLogger("yourdfpy")
    level = logger.level
    logger.setLevel(logging.ERROR)  # we report missing files ourselves, once
    try:
        missing = [f for f in files if not os.path.isfile(handler(fname=f))]
        if missing:
            warnings.warn(f"{source}: {len(missing)} of {len(files)} mesh files not found "
                          f"(first: {missing[0]}); kinematics are unaffected, those links have "
                          f"no visual geometry", stacklevel=3)
        if len(missing) == len(files):
            return urdf
        try:
            return yourdfpy.URDF(robot=urdf.robot, build_scene_graph=True, load_meshes=True,
                                 mesh_dir=mesh_dir)
        except Exception as exc:  # trimesh raises many kinds for unreadable meshes
            warnings.warn(f"{source}: could not load the meshes ({type(exc).__name__}: {exc}); "
                          f"kinematics are unaffected", stacklevel=3)
            return urdf
    finally:
        logger.setLevel(level)
