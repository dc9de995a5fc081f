"""Robots from URDF files: batched forward kinematics and reachable-space samples.

:class:`Robot` parses a URDF with `yourdfpy` and evaluates the forward
kinematics of many joint vectors at once in numpy, from the joints yourdfpy
parsed (``fixed``, ``revolute``, ``continuous``, ``prismatic``, and ``mimic``
joints following their leader with ``multiplier * q + offset``). The result
agrees with yourdfpy's own ``update_cfg`` + ``get_transform`` to rounding (the
tests check 1e-9 on the bundled arm and on third-party robots) and is orders of
magnitude faster per sample (see ``benchmarks/results/kinematics.md``). The chain
itself (its steps, the FK loop, Jacobians, tool frames) is :mod:`qgmm.kinematics`;
the solver is :mod:`qgmm.ik`.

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

import math
import os
import warnings
import zipfile
from collections.abc import Callable, Iterable, Sequence
from functools import partial
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import kernels
from ._validation import (
    check_callback,
    check_int,
    float_array,
    rng_from,
)
from .data import PoseData
from .ik import IKResult
from .kinematics import (
    MOVABLE,
    Chain,
    ToolFrame,
    fk_one,
    forward,
    overflow_message,
    single_plan,
    soa_to_quaternions,
)
from .robot_tree import Tree, check_joint, joint_limits
from .urdf_files import (
    archive_mesh_handler,
    check_cycles,
    extract_archive,
    pick_urdf,
)
from .urdf_meshes import build_urdf

__all__ = ["IKResult", "Robot", "ToolFrame"]

Array = NDArray[np.float64]
PathLike = str | os.PathLike
DEFAULT_CHUNK_SIZE = 65_536
#: Largest output of a sampling call (joint vectors and poses), in bytes.
MAX_OUTPUT_BYTES = 4 * 2**30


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

    Wherever a link is taken (:meth:`fk`, :meth:`fk_matrices`, :meth:`sample_reachable`,
    :meth:`ik`), ``tcp=`` a :class:`~qgmm.kinematics.ToolFrame` (a frame fixed to a link at
    a constant offset) is taken instead.
    """

    def __init__(self, urdf, source: str = "<urdf>",
                 missing_meshes: Sequence[str] = (),
                 unreadable_meshes: Sequence[str] = ()) -> None:
        self.urdf = urdf
        self.source = str(source)
        #: mesh files named in the URDF that were not found (as written in the file)
        self.missing_meshes: list[str] = list(missing_meshes)
        #: mesh files that were found but that trimesh could not read (an error; a
        #: file that trimesh reads as empty is not detected)
        self.unreadable_meshes: list[str] = list(unreadable_meshes)
        robot = urdf.robot
        self.name = str(robot.name or Path(self.source).stem)
        self.link_names: list[str] = [link.name for link in robot.links]
        self.joint_names: list[str] = [n for n in urdf.actuated_joint_names
                                       if urdf.joint_map[n].type in MOVABLE]
        self._tree = Tree(self.link_names, robot.joints, self.joint_names, self.source)
        for j in robot.joints:
            check_joint(j, self.source)
        check_cycles({c: (j.name, j.parent) for c, j in self._tree.parent.items()}, self.source)
        self.root_link = self._tree.root
        roots = self._tree.roots
        if len(roots) > 1:
            warnings.warn(f"{self.source}: {len(roots)} root links {roots}; using "
                          f"{self.root_link!r} (links under the others have no pose)", stacklevel=3)
        unsupported = [j.name for j in robot.joints if j.type in ("floating", "planar")]
        if unsupported:
            warnings.warn(f"{self.source}: floating/planar joints {unsupported} are held at "
                          f"their origin and are not part of the joint vector", stacklevel=3)
        self.joint_limits = joint_limits(self.urdf.joint_map, self.joint_names, self.source)
        self._chains: dict[str | ToolFrame, Chain] = {}
        self._banks: dict[str | ToolFrame, object] = {}
        self._single: dict[str | ToolFrame, tuple] = {}
        self.default_link = self._tree.default_link()

    # ------------------------------------------------------------ loading
    @classmethod
    def from_urdf(cls, path: PathLike, load_meshes: bool = True,
                  mesh_dir: PathLike | None = None, urdf: str | None = None) -> Robot:
        """Load a URDF file, or a ``.zip`` of a robot description (see :meth:`from_archive`).

        Parameters
        ----------
        path : the ``.urdf`` file or a ``.zip`` archive, or the bytes of
            either (an upload; meshes of URDF bytes are looked up only under
            ``mesh_dir``).
        load_meshes : load the visual mesh files (for rendering). Mesh files
            that cannot be found or read give a warning and are listed in
            ``missing_meshes`` / ``unreadable_meshes``; kinematics never need
            them (:meth:`skeleton` gives a drawing without them).
        mesh_dir : where relative and ``package://`` mesh paths are looked up
            (default: the URDF's folder and its parents, as yourdfpy does).
        urdf : for an archive, which ``.urdf`` member to load.

        Raises ``ValueError`` naming the file (and line, joint or link) for a
        missing or malformed description, ``OSError`` if it cannot be read.
        """
        if isinstance(path, (bytes, bytearray)):
            if bytes(path[:4]) == b"PK\x03\x04":
                return cls.from_archive(path, urdf=urdf, load_meshes=load_meshes)
            # URDF text: meshes are looked up only under mesh_dir (if given)
            if mesh_dir is None:
                return cls._build(bytes(path), "<urdf>", lambda fname: "", load_meshes)
            import yourdfpy

            return cls._build(bytes(path), "<urdf>",
                              partial(yourdfpy.filename_handler_magic, dir=str(mesh_dir)),
                              load_meshes)
        if not isinstance(path, (str, os.PathLike)):
            raise ValueError(f"path must be a file name (str or os.PathLike), got "
                             f"{type(path).__name__}")
        path = Path(path)
        source = str(path)
        if not path.is_file():
            raise ValueError(f"{source}: no such file" if not path.exists()
                             else f"{source}: not a file")
        if path.suffix.lower() == ".zip" or zipfile.is_zipfile(path):
            return cls.from_archive(path, urdf=urdf, load_meshes=load_meshes)
        data = path.read_bytes()
        if mesh_dir is not None and not isinstance(mesh_dir, (str, os.PathLike)):
            raise ValueError(f"mesh_dir must be a folder name, got {type(mesh_dir).__name__}")
        import yourdfpy

        handler = partial(yourdfpy.filename_handler_magic,
                          dir=str(path.parent if mesh_dir is None else mesh_dir))
        return cls._build(data, source, handler, load_meshes)

    @classmethod
    def from_archive(cls, source: PathLike | bytes, urdf: str | None = None,
                     load_meshes: bool = True) -> Robot:
        """Load a robot from a ``.zip`` holding a URDF and its mesh folders.

        The archive is extracted to a temporary folder (members outside the
        archive, symbolic links, more than 20 000 members or 2 GiB are
        refused), the meshes are loaded from it, and the folder is removed.
        ``package://NAME/rest`` mesh paths resolve to ``D/rest`` for a folder
        ``D`` of the archive named ``NAME`` (or with a ``package.xml`` named
        ``NAME``), else to ``rest`` from the archive root or the URDF's
        folders; nothing outside the archive is read.

        Parameters
        ----------
        source : the archive's path, or its bytes (an upload).
        urdf : which ``.urdf`` member to load (its path in the archive or
            its file name); default: the only one, or the only shallowest one.
        load_meshes : as in :meth:`from_urdf`.
        """
        import tempfile

        if isinstance(source, (bytes, bytearray)):
            label = "<archive>"
        elif isinstance(source, (str, os.PathLike)):
            label = str(source)
            if not Path(source).is_file():
                raise ValueError(f"{label}: no such file" if not Path(source).exists()
                                 else f"{label}: not a file")
        else:
            raise ValueError(f"source must be a file name or the archive's bytes, got "
                             f"{type(source).__name__}")
        if urdf is not None and not isinstance(urdf, str):
            raise ValueError(f"urdf must be the name of a .urdf member, got {type(urdf).__name__}")
        with tempfile.TemporaryDirectory(prefix="qgmm-robot-") as tmp:
            root = Path(tmp)
            names = extract_archive(source, root, label)
            rel = pick_urdf(names, urdf, label)
            handler = archive_mesh_handler(root, rel, names)
            return cls._build((root / rel).read_bytes(), f"{label}:{rel}", handler, load_meshes)

    @classmethod
    def _build(cls, data: bytes, source: str, handler: Callable[..., str],
               load_meshes: bool) -> Robot:
        """Validate URDF text, parse it with yourdfpy, load the meshes it can."""
        urdf, missing, unreadable = build_urdf(data, source, handler, load_meshes)
        return cls(urdf, source, missing_meshes=missing, unreadable_meshes=unreadable)

    def _path(self, link: str) -> list:
        """Joints from the root to ``link``."""
        return self._tree.path(link)

    @property
    def n_joints(self) -> int:
        """Length of a joint vector."""
        return len(self.joint_names)

    def __repr__(self) -> str:
        return (f"Robot({self.name!r}, {self.n_joints} joints, {len(self.link_names)} links, "
                f"default link {self.default_link!r})")

    # --------------------------------------------------------- kinematics
    def _frame(self, link: str | None, tcp: ToolFrame | None) -> str | ToolFrame:
        """The frame named by ``link`` and ``tcp``: a link name or a tool frame (a cache key)."""
        if link is not None and not isinstance(link, str):
            raise ValueError(f"link must be a link name (str), got {type(link).__name__}")
        if tcp is None:
            return self.default_link if link is None else link
        if not isinstance(tcp, ToolFrame):
            raise ValueError(f"tcp must be a qgmm.kinematics.ToolFrame or None, got "
                             f"{type(tcp).__name__}")
        if link is not None and link != tcp.link:
            raise ValueError(f"link {link!r} and tcp.link {tcp.link!r} differ; the tool frame "
                             f"names its link (pass link=None)")
        return tcp

    def _chain(self, frame: str | ToolFrame) -> Chain:
        """The kinematic chain of a link or a tool frame (cached)."""
        chain = self._chains.get(frame)
        if chain is None:
            if isinstance(frame, ToolFrame):
                chain = self._chain(frame.link).with_tool(frame.rotation,
                                                          np.array(frame.translation))
            else:
                chain = self._tree.chain(frame)
            self._chains[frame] = chain
        return chain

    def _check_q(self, q: ArrayLike, name: str = "q") -> tuple[Array, bool]:
        q = float_array(q, name, "joint vectors")
        single = q.ndim == 1
        if single:
            q = q[None, :]
        n = self.n_joints
        if q.ndim != 2 or q.shape[1] != n:
            raise ValueError(f"{name}: joint vectors must have shape (N, {n}) or ({n},) for "
                             f"{self.joint_names}, got {q.shape}")
        if not np.isfinite(q).all():
            row, col = np.argwhere(~np.isfinite(q))[0]
            raise ValueError(f"{name}: joint vector {row}: {self.joint_names[col]} is "
                             f"{q[row, col]}")
        return q, single

    def fk(self, q: ArrayLike, link: str | None = None, chunk_size: int = DEFAULT_CHUNK_SIZE,
           *, tcp: ToolFrame | None = None) -> tuple[Array, Array]:
        """Forward kinematics of many joint vectors.

        Parameters
        ----------
        q : (N, n_joints) joint vectors (radians / metres, order of
            ``joint_names``), or one ``(n_joints,)`` vector.
        link : the link whose frame is returned (default ``default_link``).
        tcp : a :class:`~qgmm.kinematics.ToolFrame` (a frame fixed to a link at an
            offset) whose pose is returned instead; ``None``: the link itself.

        Returns
        -------
        positions (N, 3) and quaternions (N, 4) (scalar first, canonical) of
        the frame in the root-link frame; ``(3,)`` and ``(4,)`` for one
        joint vector. Joint limits are not enforced.
        """
        chunk = check_int(chunk_size, "chunk_size", 1)
        frame = self._frame(link, tcp)
        q, single = self._check_q(q)
        chain = self._chain(frame)
        fused = kernels.compiled()
        if fused is not None:  # one fused pass per configuration (numba), no chunking needed
            pos, rot, finite = fused.fk(chain, q)
            if not finite:
                raise ValueError(overflow_message(self.joint_names, q))
            return (pos[0], rot[0]) if single else (pos, rot)
        if single:  # one configuration: scalar arithmetic, no per-call array set-up
            plan = self._single.get(frame)
            if plan is None:
                plan = self._single[frame] = single_plan(chain)
            p, r = fk_one(plan, q[0].tolist())
            if not all(map(math.isfinite, p + r)):
                raise ValueError(overflow_message(self.joint_names, q))
            return np.array(p), np.array(r)
        N = q.shape[0]
        pos, rot = np.empty((N, 3)), np.empty((N, 4))
        with np.errstate(over="ignore", invalid="ignore"):  # overflow: checked below
            for start in range(0, N, chunk):
                R, t = forward(chain, q[start:start + chunk])
                pos[start:start + chunk] = t.T
                rot[start:start + chunk] = soa_to_quaternions(R)
        if not (np.isfinite(pos).all() and np.isfinite(rot).all()):
            raise ValueError(overflow_message(self.joint_names, q))
        return pos, rot

    def fk_matrices(self, q: ArrayLike, link: str | None = None, *,
                    tcp: ToolFrame | None = None) -> Array:
        """Homogeneous transforms ``(N, 4, 4)`` (or ``(4, 4)`` for one vector) of ``link``
        (or of the tool frame ``tcp``)."""
        chain = self._chain(self._frame(link, tcp))
        q, single = self._check_q(q)
        with np.errstate(over="ignore", invalid="ignore"):  # overflow: checked below
            R, t = forward(chain, q)
        if not (np.isfinite(R).all() and np.isfinite(t).all()):
            raise ValueError(overflow_message(self.joint_names, q))
        T = np.zeros((q.shape[0], 4, 4))
        T[:, :3, :3], T[:, :3, 3], T[:, 3, 3] = np.moveaxis(R, 2, 0), t.T, 1.0
        return T[0] if single else T

    def link_poses(self, q: ArrayLike, links: Sequence[str] | None = None
                   ) -> dict[str, tuple[Array, Array]]:
        """``{link: (positions, quaternions)}`` for several links (default: all connected ones)."""
        if links is None:
            links = [n for n in self.link_names if self._connected(n)]
        elif isinstance(links, str) or not isinstance(links, Iterable) \
                or not all(isinstance(n, str) for n in links):
            raise ValueError(f"links must be a list of link names, got {links!r:.200}")
        return {n: self.fk(q, n) for n in links}

    def _connected(self, link: str) -> bool:
        return self._tree.connected(link)

    def skeleton(self, q: ArrayLike | None = None) -> tuple[Array, Array]:
        """A stick drawing of the robot at one joint vector (for links without meshes).

        Parameters
        ----------
        q : ``(n_joints,)`` joint vector (default: zeros clipped into the limits).

        Returns
        -------
        joint_positions : (J, 3) the origin of every joint connected to the
            root link (the frame of its child link), in the order of the URDF.
        segments : (S, 2, 3) a segment from each such joint's parent-link
            origin to its child-link origin, for the joints whose origin is
            offset from their parent's (draw a cylinder per segment and a
            sphere per joint). Root-link frame, URDF units (metres).
        """
        if q is None:
            q = np.clip(np.zeros(self.n_joints), *self.joint_limits.T)
        q, single = self._check_q(q)
        if not single:
            raise ValueError(f"q: skeleton takes one joint vector ({self.n_joints},), got "
                             f"{q.shape}")
        joints = [j for j in self.urdf.robot.joints if self._connected(j.child)]
        origin = {self.root_link: np.zeros(3)}
        for j in joints:
            for link in (j.parent, j.child):
                if link not in origin:
                    origin[link] = self.fk(q[0], link)[0]
        points = np.array([origin[j.child] for j in joints]).reshape(-1, 3)
        segs = [(origin[j.parent], origin[j.child]) for j in joints
                if np.linalg.norm(origin[j.child] - origin[j.parent]) > 1e-12]
        return points, np.array(segs).reshape(-1, 2, 3)

    # ----------------------------------------------------------- sampling
    def random_configurations(self, n: int, rng: int | np.random.Generator | None = None
                              ) -> Array:
        """``(n, n_joints)`` joint vectors drawn uniformly within ``joint_limits``."""
        n = check_int(n, "n", 0, maximum=self._max_rows(self.n_joints))
        rng = rng_from(rng, "rng")
        lo, hi = self.joint_limits[:, 0], self.joint_limits[:, 1]
        return lo + (hi - lo) * rng.random((n, self.n_joints))

    def _max_rows(self, floats_per_row: int) -> int:
        """The most rows of ``floats_per_row`` float64 values an output may hold."""
        return max(1, MAX_OUTPUT_BYTES // (8 * max(1, floats_per_row)))

    def moves(self, link: str | None = None, *, tcp: ToolFrame | None = None) -> bool:
        """Whether the frame's pose depends on the joint vector within the joint limits
        (False for the root link, a link fixed to it, or joints whose limits are equal)."""
        return self._chain_moves(self._chain(self._frame(link, tcp)))

    def _chain_moves(self, chain: Chain) -> bool:
        lo, hi = self.joint_limits[:, 0], self.joint_limits[:, 1]
        return any(hi[s.index] > lo[s.index] for s in chain.steps)

    def sample_reachable(self, n: int, link: str | None = None,
                         rng: int | np.random.Generator | None = None,
                         callback: Callable[[int, int], bool | None] | None = None,
                         chunk_size: int = DEFAULT_CHUNK_SIZE, *,
                         tcp: ToolFrame | None = None) -> PoseData:
        """Poses of ``link`` (or of the tool frame ``tcp``) at ``n`` joint vectors drawn
        uniformly within the joint limits.

        Streams in chunks of ``chunk_size`` rows, so memory beyond the output
        arrays (``n * (7 + n_joints) * 8`` bytes, at most 4 GiB) stays at a few
        tens of MB. The draws do not depend on ``chunk_size``: the same ``rng``
        seed gives the same samples. A frame that does not move (see
        :meth:`moves`) gives ``n`` copies of one pose and a warning.

        Parameters
        ----------
        n : number of samples.
        link : default ``default_link``.
        rng : seed or ``numpy.random.Generator``.
        callback : ``callback(done, total)`` after each chunk; returning
            ``True`` cancels, and the samples drawn so far are returned (check
            ``len(result) < n``).
        tcp : a :class:`~qgmm.kinematics.ToolFrame`: sample its poses instead of the link's.

        Returns
        -------
        PoseData with ``positions (n, 3)``, ``quaternions (n, 4)`` and
        ``joints (n, n_joints)``; named after the robot and the frame.
        """
        n = check_int(n, "n", 1, maximum=self._max_rows(7 + self.n_joints),
                      why=f"{8 * (7 + self.n_joints)} bytes per sample, at most "
                          f"{MAX_OUTPUT_BYTES / 2**30:g} GiB of output")
        chunk_size = check_int(chunk_size, "chunk_size", 1)
        callback = check_callback(callback)
        frame = self._frame(link, tcp)
        chain = self._chain(frame)
        rng = rng_from(rng, "rng")
        if not self._chain_moves(chain):
            warnings.warn(f"{self.name}: {frame} does not move (no joint between it and the "
                          f"root link {self.root_link!r} has a range of motion): all {n} "
                          f"samples are the same pose", stacklevel=2)
        lo, hi = self.joint_limits[:, 0], self.joint_limits[:, 1]
        joints = np.empty((n, self.n_joints))
        pos, rot = np.empty((n, 3)), np.empty((n, 4))
        fused = kernels.compiled()
        done = 0
        while done < n:
            m = min(chunk_size, n - done)
            block = joints[done:done + m]
            rng.random(out=block)
            block *= hi - lo
            block += lo
            if fused is not None:
                fused.fk(chain, block, pos[done:done + m], rot[done:done + m])
            else:
                R, t = forward(chain, block)
                pos[done:done + m] = t.T
                rot[done:done + m] = soa_to_quaternions(R)
            done += m
            if callback is not None and callback(done, n) is True and done < n:
                joints, pos, rot = joints[:done].copy(), pos[:done].copy(), rot[:done].copy()
                break
        name = f"{self.name} reachable {frame}"
        return PoseData.create(positions=pos, quaternions=rot, joints=joints, name=name,
                               source=name, copy=False)

    # ---------------------------------------------------- inverse kinematics
    def ik(self, positions: ArrayLike, quaternions: ArrayLike, link: str | None = None,
           q0: ArrayLike | None = None, n_starts: int = 8,
           random_state: int | np.random.Generator | None = None, *,
           position_tol: float = 1e-6, angle_tol: float = 1e-4, max_iter: int = 100,
           callback: Callable[[int, int], bool | None] | None = None,
           chunk_size: int = 2048, tcp: ToolFrame | None = None) -> IKResult:
        """Batched inverse kinematics within the joint limits.

        Every (target, start) pair is solved at once by damped least squares
        (Levenberg-Marquardt, analytic Jacobian); the starts per target are
        ``q0`` (if given), then the joint vectors of the cached reachable
        samples nearest to the target, then uniform random configurations; a
        stalled start restarts from a random one (see :mod:`qgmm.ik`). The
        ``q0`` start's solution is preferred when it succeeds (for a redundant
        arm, the solution nearest ``q0``: continuity while dragging).

        Parameters
        ----------
        positions : (M, 3) target positions in the root-link frame (metres),
            or one ``(3,)``.
        quaternions : (M, 4) target orientations, scalar first (normalised;
            ``q`` and ``-q`` are the same target), or one ``(4,)``.
        link : the link to place (default ``default_link``).
        q0 : ``(n_joints,)`` or ``(M, n_joints)`` first start (e.g. the last
            solution, for continuity); clipped into the joint limits.
        n_starts : starts per target (1 to 10 000). Of those not taken by
            ``q0``, half (rounded up) come from the seed bank, the rest are random.
        random_state : seed or ``numpy.random.Generator`` of the random starts.
        position_tol : success tolerance in metres (default 1e-6).
        angle_tol : success tolerance in degrees (default 1e-4).
        max_iter : iterations per start (default 100, at most 100 000).
        callback : ``callback(done, total)`` after each chunk of targets;
            returning ``True`` cancels: the targets solved so far are returned
            (check ``len(result) < M``).
        chunk_size : targets solved together (bounds memory; fewer when
            ``chunk_size * n_starts`` problems would need more than 256 MB).
        tcp : a :class:`~qgmm.kinematics.ToolFrame`: place this tool frame on the
            targets instead of the link.

        Returns
        -------
        IKResult with ``q (M, n_joints)``, ``success (M,)``, ``position_error
        (M,)`` in metres (``position_error_mm``), ``angle_error (M,)`` in
        degrees and ``iterations (M,)``; for one target, ``(n_joints,)`` and
        scalars.

        Examples
        --------
        >>> from qgmm.assets import default_robot
        >>> robot = Robot.from_urdf(default_robot(), load_meshes=False)
        >>> p, q = robot.fk(robot.random_configurations(3, rng=0))
        >>> res = robot.ik(p, q, random_state=0)
        >>> res.q.shape, bool(res.success.all()), bool(res.position_error.max() < 1e-6)
        ((3, 7), True, True)
        >>> robot.ik([5.0, 0, 0], [1.0, 0, 0, 0]).success   # out of reach
        False
        """
        from .ik import inverse_kinematics

        frame = self._frame(link, tcp)
        chain = self._chain(frame)
        start0 = None if q0 is None else self._check_q(q0, "q0")[0]
        wrap = np.array([self.urdf.joint_map[n].type == "continuous" for n in self.joint_names],
                        dtype=bool)
        return inverse_kinematics(
            chain, self.joint_limits, wrap, lambda: self._seed_bank(frame), positions,
            quaternions, start0, n_starts=n_starts, random_state=random_state,
            position_tol=position_tol, angle_tol=angle_tol, max_iter=max_iter,
            callback=callback, chunk_size=chunk_size)

    def _seed_bank(self, frame: str | ToolFrame, size: int = 4096):
        """The cached :class:`qgmm.ik.SeedBank` of a link or tool frame (seeded, so
        deterministic)."""
        from .ik import SeedBank, orientation_length

        bank = self._banks.get(frame)
        if bank is None:
            chain = self._chain(frame)
            joints = self.random_configurations(size, rng=0)
            with np.errstate(over="ignore", invalid="ignore"):
                R, t = forward(chain, joints)
            positions = np.ascontiguousarray(t.T)
            bank = SeedBank(joints, positions, soa_to_quaternions(R),
                            orientation_length(positions))
            self._banks[frame] = bank
        return bank
