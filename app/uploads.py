"""Uploaded files, without a browser: ``read_upload(name, content)`` turns the bytes of an
upload into a :class:`~app.sources.Dataset` or a :class:`~app.sources.RobotSource`.

Accepted: a pose file (anything ``qgmm.data.load_poses`` reads, by its name's suffix), a URDF,
or a ``.zip`` of a robot description (one URDF plus its mesh folders; ``package://NAME/...``
mesh paths are resolved against the archive). Every problem is a ``ValueError`` that starts
with the file's name; the app turns it into a "Could not load data" notification.
"""

from __future__ import annotations

import io
import re
import tempfile
import zipfile
from pathlib import Path, PurePosixPath

from .sources import Dataset, RobotSource, load_pose_bytes, load_robot

#: Largest archive accepted (bytes, uncompressed), against zip bombs.
MAX_ARCHIVE_BYTES = 512 * 2**20
_PACKAGE = re.compile(r"package://([^/\"']+)/([^\"']+)")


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
    """Open an upload. ``folder`` receives the files a robot needs (default: a new temporary
    folder; the app passes one it deletes at exit). Raises ``ValueError`` naming the file."""
    if not isinstance(content, (bytes, bytearray)):
        raise ValueError(f"{name}: expected the file's bytes, got {type(content).__name__}")
    content = bytes(content)
    if not content:
        raise ValueError(f"{name}: the file is empty")
    if is_zip(name, content) or is_urdf(name, content):
        folder = Path(tempfile.mkdtemp(prefix="qgmm-app-")) if folder is None else Path(folder)
        target = Path(tempfile.mkdtemp(prefix="upload-", dir=folder))
        if is_zip(name, content):
            path = _unpack_robot(name, content, target)
        else:
            path = target / (Path(name).name or "robot.urdf")
            path.write_bytes(content)
        try:
            robot = load_robot(path)
        except (ValueError, OSError) as exc:
            raise ValueError(f"{name}: {str(exc).replace(str(path), path.name)}") from None
        return RobotSource(robot, path, robot.default_link, int(robot_samples))
    return load_pose_bytes(name, content)


def _unpack_robot(name: str, content: bytes, target: Path) -> Path:
    """Extract a robot archive into ``target`` and return the path of a URDF whose
    ``package://`` mesh paths point into the archive."""
    try:
        archive = zipfile.ZipFile(io.BytesIO(content))
    except zipfile.BadZipFile:
        raise ValueError(f"{name}: not a readable .zip archive") from None
    with archive:
        infos = [i for i in archive.infolist() if not i.is_dir()]
        if sum(i.file_size for i in infos) > MAX_ARCHIVE_BYTES:
            raise ValueError(f"{name}: the archive unpacks to more than "
                             f"{MAX_ARCHIVE_BYTES // 2**20} MB")
        for info in infos:
            rel = PurePosixPath(info.filename)
            if rel.is_absolute() or ".." in rel.parts:
                raise ValueError(f"{name}: unsafe path {info.filename!r} in the archive")
        urdfs = sorted(i.filename for i in infos if i.filename.lower().endswith(".urdf")
                       and not PurePosixPath(i.filename).name.startswith("."))
        if not urdfs:
            raise ValueError(f"{name}: the archive holds no .urdf file")
        if len(urdfs) > 1:
            raise ValueError(f"{name}: the archive holds {len(urdfs)} URDF files "
                             f"({', '.join(urdfs[:5])}); upload an archive with one")
        try:
            archive.extractall(target)
        except (zipfile.BadZipFile, OSError, RuntimeError) as exc:
            raise ValueError(f"{name}: cannot unpack the archive ({exc})") from None
    urdf = target / urdfs[0]
    files = [p.relative_to(target).as_posix() for p in target.rglob("*") if p.is_file()]
    text = urdf.read_text(encoding="utf-8", errors="replace")
    resolved = _PACKAGE.sub(lambda m: _resolve(m, files, target), text)
    if resolved != text:
        urdf.write_text(resolved, encoding="utf-8")
    return urdf


def _resolve(match: re.Match, files: list[str], root: Path) -> str:
    """``package://NAME/REST`` -> the archive file ``.../NAME/REST`` (or ``.../REST``), as an
    absolute path; unchanged when the archive has no such file."""
    package, rest = match.group(1), match.group(2)
    for wanted in (f"{package}/{rest}", rest):
        hits = [f for f in files if f == wanted or f.endswith("/" + wanted)]
        if hits:
            return str(root / min(hits, key=len))
    return match.group(0)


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
