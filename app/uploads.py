"""Uploaded files, without a browser: ``read_upload(name, content)`` turns the bytes of an
upload into a :class:`~app.sources.Dataset` or a :class:`~app.sources.RobotSource`.

Accepted: a pose file (anything ``qgmm.data.load_poses`` reads, by its name's suffix), a URDF,
or a ``.zip`` of a robot description (one URDF plus its mesh folders; ``package://NAME/...``
mesh paths are resolved against the archive by ``qgmm.robot.Robot.from_archive``). Every
problem is a ``ValueError`` that starts with the file's name; the app turns it into a "Could
not load data" notification.
"""

from __future__ import annotations

import tempfile
import warnings
from pathlib import Path

from .sources import Dataset, RobotSource, load_pose_bytes, load_robot


def is_urdf(name: str, content: bytes | None = None) -> bool:
    """Whether an upload is a URDF (by suffix, or an XML document with a <robot> root)."""
    if name.lower().endswith(".urdf"):
        return True
    if content is None:
        return False
    head = content[:2048].lstrip().lower()
    return head.startswith(b"<robot") or (head.startswith(b"<?xml") and b"<robot" in head)


def is_zip(name: str, content: bytes) -> bool:
    return name.lower().endswith(".zip") or content[:4] == b"PK\x03\x04"


def read_upload(name: str, content: bytes, folder: Path | None = None,
                robot_samples: int = 20000) -> Dataset | RobotSource:
    """Open an upload. ``folder`` receives a copy of a robot upload (default: a new temporary
    folder; the app passes one it deletes at exit). Raises ``ValueError`` naming the file."""
    if not isinstance(content, (bytes, bytearray)):
        raise ValueError(f"{name}: expected the file's bytes, got {type(content).__name__}")
    content = bytes(content)
    if not content:
        raise ValueError(f"{name}: the file is empty")
    if not (is_zip(name, content) or is_urdf(name, content)):
        return load_pose_bytes(name, content)
    folder = Path(tempfile.mkdtemp(prefix="qgmm-app-")) if folder is None else Path(folder)
    path = Path(tempfile.mkdtemp(prefix="upload-", dir=folder)) / (Path(name).name or "robot")
    path.write_bytes(content)
    try:
        if is_zip(name, content):  # package:// mesh paths resolve inside the archive
            from qgmm.robot import Robot

            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message=".*mesh files not found")
                robot = Robot.from_archive(content)
        else:
            robot = load_robot(path)
    except (ValueError, OSError) as exc:
        text = str(exc).replace(str(path), path.name).replace("<archive>", path.name)
        raise ValueError(text if text.startswith(path.name) else f"{name}: {text}") from None
    return RobotSource(robot, path, robot.default_link, int(robot_samples))


def missing_meshes(robot) -> list[str]:
    """Visual mesh paths of ``robot`` that were not found (``Robot.missing_meshes`` when the
    library has it)."""
    listed = getattr(robot, "missing_meshes", None)
    if listed is not None:
        return list(listed)
    import yourdfpy

    urdf = robot.urdf
    mesh_dir = str(Path(robot.source).parent)
    files = [v.geometry.mesh.filename for link in urdf.robot.links for v in link.visuals
             if v.geometry is not None and v.geometry.mesh is not None]
    return [f for f in files
            if not Path(yourdfpy.filename_handler_magic(f, dir=mesh_dir)).is_file()]
