"""KITTI odometry poses: 12 numbers a line, the 3x4 matrix ``[R | t]`` row major.

No time stamps in the file; a ``<stem>_times.txt`` or ``times.txt`` beside it
(one time in seconds a line, as in KITTI's ``sequences/NN/times.txt``) is read
when present and has as many lines. Each ``R`` is projected onto the nearest
rotation (the polar factor, by Newton-Schulz iteration: :func:`nearest_rotations`);
a matrix with ``||R^T R - I||_F > 2 ROTATION_TOL`` or a reflection is an error
naming its line.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import quaternion as quat
from .columns import to_relative_seconds
from .poses import PoseData
from .text import Lines, Text, read_table, write_table

__all__ = ["load_kitti", "save_kitti", "times_path", "ROTATION_TOL"]

#: About the largest accepted deviation of a singular value of ``R`` from 1 (the
#: test is ``||R^T R - I||_F <= 2 ROTATION_TOL``; KITTI files print 6-9 significant
#: digits, so real rotations deviate by ~1e-6).
ROTATION_TOL = 1e-3
_FIELDS = tuple(f"r{i}{j}" if j < 3 else f"t{'xyz'[i]}" for i in range(3) for j in range(4))


def times_path(path: Path) -> Path | None:
    """The time stamps file of the KITTI poses file ``path``, if there is one."""
    for candidate in (path.with_name(f"{path.stem}_times.txt"), path.with_name("times.txt")):
        if candidate.is_file() and candidate != path:
            return candidate
    return None


def nearest_rotations(R: np.ndarray, source: str = "matrices",
                      where=lambda row: f"row {row}") -> np.ndarray:
    """The rotation nearest to each ``(N, 3, 3)`` matrix (the polar factor), vectorised.

    A matrix is accepted when ``||R^T R - I||_F <= 2 ROTATION_TOL`` (so every singular
    value is within about ``ROTATION_TOL`` of 1) and ``det R > 0``; the polar factor
    then comes from the Newton-Schulz iteration ``X <- X (3 I - X^T X) / 2``, which
    converges quadratically from such a start (a few matrix products, no SVD).
    """
    gram = np.matmul(R.transpose(0, 2, 1), R)
    gram[:, [0, 1, 2], [0, 1, 2]] -= 1.0
    off = np.sqrt(np.einsum("nij,nij->n", gram, gram))
    det = np.linalg.det(R)
    bad = ~(off <= 2 * ROTATION_TOL) | ~(det > 0)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        what = "a reflection (determinant < 0)" if det[row] < 0 else (
            f"||R^T R - I|| = {off[row]:.3g}, more than {2 * ROTATION_TOL:g}")
        raise ValueError(f"{source}, {where(row)}: the 3x3 part is not a rotation matrix "
                         f"({what}; {int(bad.sum())} row(s) in all)")
    X = np.array(R, dtype=np.float64)
    todo = np.flatnonzero(off > 1e-15)
    for _ in range(8):
        if not todo.size:
            break
        Y = X[todo]
        G = np.matmul(Y.transpose(0, 2, 1), Y)
        X[todo] = 1.5 * Y - 0.5 * np.matmul(Y, G)
        E = np.matmul(X[todo].transpose(0, 2, 1), X[todo])
        E[:, [0, 1, 2], [0, 1, 2]] -= 1.0
        todo = todo[np.max(np.abs(E), axis=(1, 2)) > 4e-16]
    return X


def load_kitti(text: Text, name: str) -> PoseData:
    """Read a KITTI pose file (and its times file, see the module text)."""
    source = text.source
    if not any(line.strip() and not line.lstrip().startswith("#") for _, line in text.head()):
        raise ValueError(f"{source}: empty file (no data rows)")
    block, _ = read_table(text, None, 0, _FIELDS, range(12), layout="KITTI")
    if block.shape[0] == 0:
        raise ValueError(f"{source}: empty file (no data rows)")
    where = Lines(text, 1)
    bad = ~np.isfinite(block)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise ValueError(f"{source}, {where(int(row))}: field {col + 1} ({_FIELDS[col]}) is "
                         f"{block[row, col]} (expected a finite number)")
    M = block.reshape(-1, 3, 4)
    R, positions = M[:, :, :3], np.ascontiguousarray(M[:, :, 3])
    rotations = nearest_rotations(R, source, where)
    quaternions = quat.from_matrix(rotations)
    time, origin = None, 0.0
    if text.path is not None and (tpath := times_path(text.path)) is not None:
        time, origin = _load_times(tpath, len(positions))
    return PoseData.create(positions=positions, quaternions=quaternions, time=time,
                           time_origin=origin, name=name, source=source, row_label=where)


def _load_times(path: Path, n: int) -> tuple[np.ndarray, float]:
    from .csv_format import _stored_origin

    text = Text(str(path), path, None)
    block, ints = read_table(text, None, 0, ("time",), [0], integer=0,
                              layout="KITTI times")
    if block.shape[0] != n:
        raise ValueError(f"{path}: {block.shape[0]} time stamps for {n} poses in the KITTI file "
                         f"beside it")
    stored = _stored_origin(text)
    time = block[:, 0]
    if not np.isfinite(time).all():
        row = int(np.flatnonzero(~np.isfinite(time))[0])
        raise ValueError(f"{path}, {Lines(text, 1)(row)}: time is {time[row]}")
    time, origin = to_relative_seconds(ints if ints is not None else time, None, "time",
                                       str(path))
    return time, origin + stored


def save_kitti(path: Path, data: PoseData) -> None:
    """Write positions and orientations as KITTI ``[R | t]`` rows (and ``<stem>_times.txt``
    beside it when ``data`` has time). Positions are exact; orientations come back to
    within a few 1e-16 (quaternion -> matrix -> quaternion)."""
    if data.positions is None or data.quaternions is None:
        raise ValueError(f"{path}: KITTI needs positions and quaternions")
    if data.demo is not None or data.joints is not None:
        raise ValueError(f"{path}: KITTI cannot hold demo labels or joints; save as .csv or .npz")
    R = quat.to_matrix(data.quaternions)
    M = np.concatenate([R, data.positions[:, :, None]], axis=2).reshape(-1, 12)
    write_table(path, None, list(M.T), sep=" ")
    if data.time is not None:
        comments = [] if data.time_origin == 0.0 else [
            f"time_origin: {data.time_origin!r} (seconds; absolute time = time_origin + t)"]
        write_table(path.with_name(f"{path.stem}_times.txt"), None, [data.time],
                    comments=comments)
