"""Where the app's data comes from: bundled datasets and robots, uploads, files, model samples.

Everything here is plain Python (no viser). A :class:`Dataset` is what the
app shows and fits: a :class:`qgmm.data.PoseData` (positions ``(N, 3)`` in metres, unit
quaternions ``(N, 4)`` scalar first ``[w, x, y, z]``, optional time ``(N,)`` and demo ids)
with where it came from. The variables are qgmm.data's pose vocabulary
(:data:`qgmm.data.POSE_VARIABLES`: ``time`` (1), ``position`` (3), ``orientation``
(quaternion)), their spaces :func:`qgmm.data.pose_space`.
"""

from __future__ import annotations

import io
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qgmm import QGMM, Space
from qgmm import quaternion as quat
from qgmm.data import POSE_VARIABLES, PoseData, is_pose_space, pose_space

Array = NDArray[np.float64]

#: Time stamps above this (s) are absolute (Unix time): shown relative to the first sample.
ABSOLUTE_TIME = 1e6
SYNTHETIC_NAME = "synthetic: helix"
ROBOT_PREFIX = "robot: "
DATASET_PREFIX = "data: "


#: Joint samples of the bundled robot by default: uniform within this many radians of the
#: middle of each joint's range (a task region, where position predicts orientation well).
TASK_SPREAD = 0.3


@dataclass
class RobotSource:
    """A robot whose reachable space is the data: the loaded ``qgmm.robot.Robot``,
    the URDF it came from, the end-effector link, the number of samples and how joint
    vectors are drawn: ``spread`` None, uniform within the joint limits (the whole
    reachable space); a number (rad or m), uniform within ``spread`` of the middle of each
    joint's range, clipped to the limits."""

    robot: Any
    path: Path
    link: str
    samples: int
    spread: float | None = None
    urdfs: tuple[str, ...] = ()  # the URDFs of an uploaded archive, when it holds several
    urdf: str | None = None  # the one loaded


@dataclass
class Dataset:
    """Poses the app shows and fits: a :class:`qgmm.data.PoseData` (its time relative to the
    app's t = 0, absolute time ``poses.time_origin + time``), where it came from, and the
    robot whose reachable space it is, if any."""

    poses: PoseData
    source: str = "file"
    robot: RobotSource | None = None
    name: str = ""
    bag: Any = None  # the app.uploads.BagSource it was read from, for an uploaded bag

    def __post_init__(self) -> None:
        if not isinstance(self.poses, PoseData):
            raise ValueError(f"a Dataset holds a qgmm.data.PoseData, got "
                             f"{type(self.poses).__name__}")
        if len(self.poses) == 0:
            raise ValueError(f"{self.name or self.poses.name or 'data'}: no samples")
        self.name = self.name or self.poses.name or "poses"

    @classmethod
    def create(cls, name: str, *, positions: Any = None, quaternions: Any = None,
               time: Any = None, demo: Any = None, source: str = "file") -> Dataset:
        """A dataset from arrays (checked by ``PoseData.create``, errors naming ``name``)."""
        return cls(PoseData.create(positions=positions, quaternions=quaternions, time=time,
                                   demo=demo, name=name, source=name), source=source)

    def __len__(self) -> int:
        return len(self.poses)

    @property
    def positions(self) -> Array | None:
        return self.poses.positions

    @property
    def quaternions(self) -> Array | None:
        return self.poses.quaternions

    @property
    def time(self) -> Array | None:
        return self.poses.time

    @property
    def demo(self) -> NDArray[np.int64] | None:
        return self.poses.demo

    @property
    def time_origin(self) -> float | None:
        """Absolute seconds of t = 0, when known (None: the stamps are relative already)."""
        return float(self.poses.time_origin) if self.poses.time_origin else None

    @property
    def origin_is_first_sample(self) -> bool:
        """Whether t = 0 is the first sample's time (so the readouts may say so)."""
        t = self.poses.time
        return t is not None and len(t) > 0 and float(t[0]) == 0.0

    @property
    def variables(self) -> tuple[str, ...]:
        """The variables this data has, in the order of ``qgmm.data.POSE_VARIABLES``."""
        return tuple(self.poses.space().names)

    def column(self, name: str) -> Array:
        """``(N, dim)`` values of one variable."""
        if name not in self.variables:
            raise ValueError(f"{self.name} has no variable {name!r} "
                             f"(it has {list(self.variables)})")
        return self.poses.to_array(pose_space([name]))

    def array(self, names: tuple[str, ...] | list[str], index: NDArray | None = None) -> Array:
        """Samples ``(N, d)`` with the columns of ``names`` side by side (rows ``index``)."""
        out = self.poses.to_array(space_for(names))
        return out if index is None else out[index]


def space_for(names: tuple[str, ...] | list[str]) -> Space:
    """The ``Space`` of some pose variables, in the order given (``qgmm.data.pose_space``)."""
    return pose_space(list(names))


def check_model_space(space: Space) -> None:
    """Raise ``ValueError`` unless the model's variables are pose variables the app draws."""
    if not is_pose_space(space):
        raise ValueError(
            f"the model has the variables {space.to_dict()}; the app shows models over "
            + ", ".join(f"{n} ({k})" for n, k in POSE_VARIABLES.items())
            + " with a position or an orientation")


def from_poses(poses: PoseData, source: str = "file") -> Dataset:
    """A :class:`Dataset` from a ``qgmm.data.PoseData``. A ``time_origin`` stored with the
    data is kept; without one, stamps that look absolute (above 1e6 s, Unix time) are made
    relative to the first sample, which becomes t = 0 (``time_origin`` its absolute time)."""
    time = poses.time
    if time is not None and not poses.time_origin and len(time) \
            and float(np.nanmin(np.abs(time))) > ABSOLUTE_TIME:
        origin = float(time[0])
        poses = PoseData.create(positions=poses.positions, quaternions=poses.quaternions,
                                time=time - origin, demo=poses.demo, joints=poses.joints,
                                name=poses.name, time_origin=origin, source=poses.name or
                                "poses")
    return Dataset(poses, source=source)


def synthetic_helix(n: int = 4000, demos: int = 4, seed: int = 0) -> Dataset:
    """Small built-in demonstrations: ``demos`` noisy passes along a helix (radius 0.3 m,
    rise 0.4 m), orientation turning with the tangent (x axis along the motion,
    a full turn about z), time in [0, 1] s. Always available, also without the bundled assets."""
    rng = np.random.default_rng(seed)
    per = max(n // demos, 2)
    t = np.tile(np.linspace(0.0, 1.0, per), demos)
    demo = np.repeat(np.arange(demos), per)
    phase = 2 * np.pi * t
    pos = np.stack([0.3 * np.cos(phase), 0.3 * np.sin(phase), 0.4 * t], axis=1)
    pos += rng.normal(scale=0.01, size=pos.shape) + rng.normal(scale=0.02, size=(demos, 3))[demo]
    yaw = phase + np.pi / 2
    half = 0.5 * yaw
    q_yaw = np.stack([np.cos(half), 0 * half, 0 * half, np.sin(half)], axis=1)
    tilt = quat.from_rotvec(np.stack([0.3 * np.ones_like(t), 0 * t, 0 * t], axis=1))
    q = quat.multiply(q_yaw, tilt)
    q = quat.exp_map(q, rng.normal(scale=np.deg2rad(3.0), size=(q.shape[0], 3)))
    return Dataset.create(SYNTHETIC_NAME, positions=pos, quaternions=q, time=t, demo=demo,
                          source="synthetic")


def model_samples(model: QGMM, n: int = 5000, name: str = "model") -> Dataset:
    """Samples drawn from a model, as a dataset (for a model opened without its data)."""
    check_model_space(model.space)
    X, _ = model.sample(n, random_state=0)
    return Dataset(PoseData.from_array(X, model.space, name=f"samples of {name}"),
                   source="model samples")


# ------------------------------------------------------------------ catalogue
def catalogue() -> dict[str, tuple[str, Path | None]]:
    """Bundled choices for the Data dropdown: ``{label: (kind, path)}``, kind in
    {"robot", "dataset", "synthetic"}. Robots first, the synthetic helix last."""
    out: dict[str, tuple[str, Path | None]] = {}
    try:
        from qgmm import assets
    except ImportError:
        assets = None
    for lister, prefix, kind in (("list_robots", ROBOT_PREFIX, "robot"),
                                 ("list_datasets", DATASET_PREFIX, "dataset")):
        try:
            found = getattr(assets, lister)() if assets is not None else {}
        except (OSError, ValueError, AttributeError):  # no assets folder: the helix only
            found = {}
        for name, path in sorted(found.items()):
            out[prefix + name] = (kind, Path(path))
    out[SYNTHETIC_NAME] = ("synthetic", None)
    return out


def default_choice(catalog: dict[str, tuple[str, Path | None]]) -> str:
    """The label opened with no arguments: the default robot, else the default dataset,
    else the synthetic helix."""
    try:
        from qgmm import assets
    except ImportError:
        return SYNTHETIC_NAME
    for getter in ("default_robot", "default_dataset"):
        try:
            path = Path(getattr(assets, getter)())
        except (OSError, ValueError, AttributeError):  # missing asset: the next choice
            continue
        for label, (_, p) in catalog.items():
            if p is not None and p.resolve() == path.resolve():
                return label
    return next(iter(catalog))


# --------------------------------------------------------------------- loading
def load_pose_file(path: Path, topic: str | None = None, parent_frame: str | None = None,
                   child_frame: str | None = None) -> Dataset:
    """Read a pose file (any format ``qgmm.data.load_poses`` reads; ``topic`` and the frames
    choose what a ROS bag gives)."""
    from qgmm.data import load_poses

    return from_poses(load_poses(Path(path), topic=topic, parent_frame=parent_frame,
                                 child_frame=child_frame))


def load_pose_bytes(name: str, content: bytes) -> Dataset:
    """Read an uploaded pose file from its bytes; the name's suffix picks the format."""
    from qgmm.data import load_poses

    buffer = io.BytesIO(content)
    buffer.name = name
    return from_poses(load_poses(buffer))


def load_robot(path: Path) -> Any:
    """``qgmm.robot.Robot.from_urdf`` with the path as a ``Path``. Its warning about mesh
    files that are not found is not printed: the app lists them in the Data tab
    (:func:`app.uploads.missing_meshes`)."""
    import warnings

    from qgmm.robot import Robot

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*mesh files not found")
        return Robot.from_urdf(Path(path))


def sample_robot(source: RobotSource, seed: int = 0,
                 cancelled: Callable[[], bool] | None = None) -> Dataset:
    """Sample the reachable space of ``source`` (joint vectors uniform in the limits, FK to
    ``source.link``) as a dataset. ``cancelled()`` returning True stops early."""
    def callback(*_args: Any, **_kwargs: Any) -> bool:
        return bool(cancelled and cancelled())

    robot, rng = source.robot, np.random.default_rng(seed)
    if source.spread is None:
        poses = robot.sample_reachable(source.samples, link=source.link, rng=rng,
                                       callback=callback)
        what = "reachable space"
    else:
        limits = np.asarray(robot.joint_limits, dtype=float).reshape(-1, 2)
        middle = limits.mean(axis=1)
        q = middle + rng.uniform(-source.spread, source.spread, (source.samples, len(middle)))
        q = np.clip(q, limits[:, 0], limits[:, 1])
        p, wxyz = robot.fk(q, source.link)
        poses = PoseData.create(positions=p, quaternions=wxyz, joints=q,
                                name=Path(source.path).stem, source=str(source.path))
        what = f"poses within {source.spread:g} rad of mid-range"
    data = from_poses(poses, source="robot")
    data.name = f"{Path(source.path).stem} {what} ({source.link})"
    data.robot = source
    return data


def fixed_link_note(source: RobotSource | None) -> str | None:
    """What to say when ``source``'s link never moves (no joint between it and the root link
    has a range of motion): its reachable space is a single pose. None otherwise."""
    if source is None or source.robot.moves(source.link):
        return None
    return (f"**{source.link} does not move** (no joint between it and the root link has a "
            "range of motion): its reachable space is a single pose")


def export_csv(data: Dataset) -> bytes:
    """The dataset as CSV bytes through ``qgmm.data.save_poses`` (so ``load_poses`` reads it)."""
    from qgmm.data import save_poses

    poses = data.poses
    with tempfile.TemporaryDirectory(prefix="qgmm-app-") as folder:
        path = Path(folder) / "data.csv"
        save_poses(path, poses)
        return path.read_bytes()
