"""Where the app's data comes from: bundled datasets and robots, uploads, files, model samples.

Everything here is plain Python (no viser). A :class:`Dataset` is what the
app shows and fits: positions ``(N, 3)`` in metres, unit quaternions
``(N, 4)`` scalar first ``[w, x, y, z]``, optional time ``(N,)`` and demo ids.
The variable names are those of :meth:`qgmm.data.PoseData.space`:
``time`` (1), ``position`` (3) and ``orientation`` (quaternion).
"""

from __future__ import annotations

import io
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qgmm import QGMM, Space
from qgmm import quaternion as quat

Array = NDArray[np.float64]

#: Variables the app knows, in the column order it uses, with their Space specs.
VARIABLES: dict[str, int | str] = {"time": 1, "position": 3, "orientation": "quaternion"}

#: Time stamps above this (s) are absolute (Unix time): shown relative to the first sample.
ABSOLUTE_TIME = 1e6
SYNTHETIC_NAME = "synthetic: helix"
ROBOT_PREFIX = "robot: "
DATASET_PREFIX = "data: "


@dataclass
class RobotSource:
    """A robot whose reachable space is the data: the loaded ``qgmm.robot.Robot``,
    the URDF it came from, the end-effector link and the number of samples."""

    robot: Any
    path: Path
    link: str
    samples: int


@dataclass
class Dataset:
    """Poses the app shows and fits (see the module docstring for shapes and units)."""

    name: str
    positions: Array | None
    quaternions: Array | None
    time: Array | None = None
    demo: NDArray[np.int64] | None = None
    source: str = "file"
    poses: Any = None  # the qgmm.data.PoseData it came from, when there is one
    robot: RobotSource | None = None
    extra: dict = field(default_factory=dict)
    time_origin: float | None = None  # absolute time (s) of t = 0, when known

    def __post_init__(self) -> None:
        n = None
        for what, arr, width in (("positions", self.positions, 3),
                                 ("quaternions", self.quaternions, 4)):
            if arr is None:
                continue
            arr = np.asarray(arr, dtype=np.float64)
            if arr.ndim != 2 or arr.shape[1] != width:
                raise ValueError(f"{self.name}: {what} must be (N, {width}), got {arr.shape}")
            setattr(self, what, arr)
            n = arr.shape[0] if n is None else n
            if arr.shape[0] != n:
                raise ValueError(f"{self.name}: positions and quaternions differ in length")
        if n is None:
            raise ValueError(f"{self.name}: a dataset needs positions or orientations")
        if self.time is not None:
            self.time = np.asarray(self.time, dtype=np.float64).reshape(-1)
            if self.time.shape[0] != n:
                raise ValueError(f"{self.name}: time has {self.time.shape[0]} rows, expected {n}")
        if n == 0:
            raise ValueError(f"{self.name}: no samples")

    def __len__(self) -> int:
        arr = self.positions if self.positions is not None else self.quaternions
        return int(arr.shape[0])

    @property
    def variables(self) -> tuple[str, ...]:
        """The variables this data has, in the app's column order."""
        have = {"time": self.time is not None, "position": self.positions is not None,
                "orientation": self.quaternions is not None}
        return tuple(v for v in VARIABLES if have[v])

    def column(self, name: str) -> Array:
        """``(N, dim)`` values of one variable."""
        if name == "time" and self.time is not None:
            return self.time[:, None]
        if name == "position" and self.positions is not None:
            return self.positions
        if name == "orientation" and self.quaternions is not None:
            return self.quaternions
        raise ValueError(f"{self.name} has no variable {name!r} (it has {list(self.variables)})")

    def array(self, names: tuple[str, ...] | list[str], index: NDArray | None = None) -> Array:
        """Samples ``(N, d)`` with the columns of ``names`` side by side (rows ``index``)."""
        cols = [self.column(n) for n in names]
        out = np.concatenate(cols, axis=1)
        return out if index is None else out[index]


def space_for(names: tuple[str, ...] | list[str]) -> Space:
    """The ``Space`` of some of the app's variables, in the order given."""
    unknown = [n for n in names if n not in VARIABLES]
    if unknown or not names:
        raise ValueError(f"choose variables among {list(VARIABLES)}, got {list(names)}")
    return Space(**{n: VARIABLES[n] for n in names})


def check_model_space(space: Space) -> None:
    """Raise ``ValueError`` unless the model's variables are ones the app can draw."""
    for name, spec in space.to_dict().items():
        if name not in VARIABLES or VARIABLES[name] != spec:
            raise ValueError(
                f"the model has a variable {name!r} ({spec!r}); the app shows models over "
                "time (1), position (3) and orientation (quaternion)")


def from_poses(poses: Any, source: str = "file") -> Dataset:
    """A :class:`Dataset` from a ``qgmm.data.PoseData``. Time is shown relative to its first
    sample: ``time_origin`` is the absolute time of t = 0 (``PoseData.time_origin`` when it is
    set, i.e. not 0; else the first stamp when the stamps look absolute, above 1e6 s)."""
    time = getattr(poses, "time", None)
    origin = float(getattr(poses, "time_origin", 0.0) or 0.0) or None  # 0: none stored
    if time is not None and origin is None:
        time = np.asarray(time, dtype=np.float64)
        if time.size and np.nanmin(np.abs(time)) > ABSOLUTE_TIME:
            origin = float(time[0])
            time = time - origin
    return Dataset(name=str(getattr(poses, "name", "poses")), positions=poses.positions,
                   quaternions=poses.quaternions, time=time, demo=getattr(poses, "demo", None),
                   source=source, poses=poses,
                   time_origin=None if origin is None else float(origin))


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
    return Dataset(name=SYNTHETIC_NAME, positions=pos, quaternions=q, time=t, demo=demo,
                   source="synthetic")


def model_samples(model: QGMM, n: int = 5000, name: str = "model") -> Dataset:
    """Samples drawn from a model, as a dataset (for a model opened without its data)."""
    check_model_space(model.space)
    X, _ = model.sample(n, random_state=0)
    parts = model.space.split(X)
    return Dataset(name=f"samples of {name}", positions=parts.get("position"),
                   quaternions=parts.get("orientation"),
                   time=None if "time" not in parts else parts["time"][:, 0],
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
def load_pose_file(path: Path) -> Dataset:
    """Read a pose file (any format ``qgmm.data.load_poses`` reads)."""
    from qgmm.data import load_poses

    return from_poses(load_poses(Path(path)))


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

    poses = source.robot.sample_reachable(source.samples, link=source.link,
                                          rng=np.random.default_rng(seed), callback=callback)
    data = from_poses(poses, source="robot")
    data.name = f"{Path(source.path).stem} reachable space ({source.link})"
    data.robot = source
    return data


def export_csv(data: Dataset) -> bytes:
    """The dataset as CSV bytes through ``qgmm.data.save_poses`` (so ``load_poses`` reads it)."""
    from qgmm.data import PoseData, save_poses

    poses = data.poses
    if poses is None:
        poses = PoseData(positions=data.positions, quaternions=data.quaternions,
                         time=data.time, demo=data.demo, name=data.name)
    with tempfile.TemporaryDirectory(prefix="qgmm-app-") as folder:
        path = Path(folder) / "data.csv"
        save_poses(path, poses)
        return path.read_bytes()
