"""Pose data: positions, orientations, time stamps and demonstration labels from files.

:class:`PoseData` holds ``N`` poses, row by row:

- ``positions`` ``(N, 3)`` float64, metres (or whatever unit the file uses);
- ``quaternions`` ``(N, 4)`` float64, unit, **scalar first** ``[w, x, y, z]``,
  canonical (``w >= 0``): ``q`` and ``-q`` in a file give the same data;
- ``time`` ``(N,)`` float64 or ``None``; ``demo`` ``(N,)`` int64 (which
  demonstration a row belongs to) or ``None``; ``joints`` ``(N, n_joints)`` or
  ``None`` (the joint vectors that produced the poses, for robot samples);
- ``name`` (the file's stem when loaded).

At least one of ``positions`` and ``quaternions`` is present; either may be
``None`` (for instance the full-turn task has time and orientation only).

File formats (:func:`load_poses` picks one by extension, then by content):

``csv``
    A header row, then one row per pose, comma separated (tab, semicolon or
    whitespace separated files are recognised from the header). Column names
    are matched case-insensitively: ``x y z`` (or ``px py pz``, ``tx ty tz``),
    ``qw qx qy qz`` (the order on disk comes from the names, never from the
    position of the columns), ``t`` / ``time`` / ``timestamp``, ``demo`` and
    ``joint0 joint1 ...``. Other columns are ignored. ``#`` starts a comment
    line; blank lines are skipped.
``tum``
    The TUM RGB-D trajectory format: no header, ``#`` comments, whitespace
    separated ``timestamp tx ty tz qx qy qz qw`` (scalar **last** on disk).
``npz``
    NumPy archive with arrays ``positions (N, 3)``, ``quaternions (N, 4)``
    (scalar first) and optional ``time (N,)``, ``demo (N,)``, ``joints (N, n)``
    and ``name`` (a string).

:func:`save_poses` writes CSV, TUM or NPZ (by extension) so that
``load_poses`` returns exactly the same arrays (floats are written with
Python's shortest round-trip ``repr``).

Every problem with a file raises ``ValueError`` naming the file, the line (or
array) and what is wrong.
"""

from __future__ import annotations

import csv
import io
import os
import re
import warnings
import zipfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import IO, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import quaternion as quat
from .space import Space

__all__ = ["PoseData", "load_poses", "save_poses", "FORMATS", "POSE_VARIABLES", "pose_space",
           "is_pose_space"]

Array = NDArray[np.float64]
PathLike = str | os.PathLike
FORMATS = ("csv", "tum", "npz")

#: The pose vocabulary: each pose variable's name and its :class:`~qgmm.space.Space`
#: kind (dimension, or ``"quaternion"``), in the canonical column order.
POSE_VARIABLES: Mapping[str, int | str] = MappingProxyType(
    {"time": 1, "position": 3, "orientation": "quaternion"})
#: The PoseData field holding each pose variable.
_FIELD_OF = MappingProxyType({"time": "time", "position": "positions",
                              "orientation": "quaternions"})
_ARRAY_FIELDS = ("positions", "quaternions", "time", "demo", "joints")


def pose_space(names: Iterable[str] | None = None) -> Space:
    """The :class:`Space` of the pose variables ``names``, in the order given.

    Parameters
    ----------
    names : names among ``"time"`` (dimension 1), ``"position"`` (3) and
        ``"orientation"`` (a unit quaternion); default all three, in that order.
        A comma-separated string (``"time,orientation"``) is accepted too.

    Raises ``ValueError`` for an unknown or repeated name, or no names.
    """
    if names is None:
        names = list(POSE_VARIABLES)
    elif isinstance(names, str):
        names = [n.strip() for n in names.split(",") if n.strip()]
    else:
        names = list(names)
    unknown = [n for n in names if not isinstance(n, str) or n not in POSE_VARIABLES]
    if not names or unknown:
        raise ValueError(f"expected names among {', '.join(POSE_VARIABLES)} (pose variables), "
                         f"got {names!r}")
    if len(set(names)) != len(names):
        raise ValueError(f"a pose variable is repeated in {names!r}")
    return Space(**{n: POSE_VARIABLES[n] for n in names})


def is_pose_space(space: Space) -> bool:
    """Whether every variable of ``space`` is a pose variable of the right kind, with a
    position or an orientation among them (so that it converts to a :class:`PoseData`)."""
    if not isinstance(space, Space):
        return False
    for n in space.names:
        if n not in POSE_VARIABLES:
            return False
        kind = "quaternion" if space.is_quaternion(n) else space.dim(n)
        if kind != POSE_VARIABLES[n]:
            return False
    return any(n in ("position", "orientation") for n in space.names)


_POSITION_SETS = (("x", "y", "z"), ("px", "py", "pz"), ("tx", "ty", "tz"))
_QUATERNION_COLUMNS = ("qw", "qx", "qy", "qz")
_TIME_COLUMNS = ("t", "time", "timestamp")
_JOINT_RE = re.compile(r"^joint_?(\d+)$")
#: Quaternions whose norm is within this of 1 are kept bit for bit (so that a
#: save/load round trip is exact); others are normalised.
_UNIT_TOL = 1e-14
_ZERO_NORM = 1e-12


# ---------------------------------------------------------------- PoseData
@dataclass(eq=False)
class PoseData:
    """``N`` poses with optional time stamps, demonstration labels and joint vectors.

    Parameters
    ----------
    positions : (N, 3) array or None.
    quaternions : (N, 4) array or None, scalar first; normalised and made
        canonical (``w >= 0``) on construction.
    time : (N,) array or None.
    demo : (N,) integer array or None.
    joints : (N, n_joints) array or None: the joint vectors (radians or metres)
        that produced each pose, e.g. for reachable-space samples.
    name : a label (the file stem for loaded data).
    time_origin : absolute time, in seconds, of ``time == 0`` (for instance
        the first whole second of a file's UNIX time stamps), so that ``time``
        keeps full precision as small relative seconds; ``0.0`` when ``time``
        is absolute already. Absolute time is ``time_origin + time``.

    Raises ``ValueError`` for wrong shapes, mismatched lengths, non-finite
    values, zero quaternions or non-integer demo labels. :meth:`create` is the
    same constructor with error messages naming a source (file, lines, columns).
    """

    positions: Array | None = None
    quaternions: Array | None = None
    time: Array | None = None
    demo: NDArray[np.int64] | None = None
    joints: Array | None = None
    name: str = ""
    time_origin: float = 0.0

    def __post_init__(self) -> None:
        _finish(self, lambda row: f"row {row}", "PoseData")

    @classmethod
    def create(cls, *, positions: ArrayLike | None = None, quaternions: ArrayLike | None = None,
               time: ArrayLike | None = None, demo: ArrayLike | None = None,
               joints: ArrayLike | None = None, name: str = "", time_origin: float = 0.0,
               source: str = "PoseData", row_label: Callable[[int], str] | None = None,
               columns: Mapping[str, Sequence[str]] | None = None,
               copy: bool = True) -> PoseData:
        """The validating constructor, with errors that name where the arrays came from.

        Same checks as ``PoseData(...)``; loaders use it to name the file and line.

        Parameters
        ----------
        positions, quaternions, time, demo, joints, name, time_origin : as for
            the class.
        source : what the arrays are (a file name), first in every error message.
        row_label : maps a row index to its place, e.g. ``lambda i: f"line {i + 2}"``
            (default ``"row i"``).
        columns : column names on disk per field (``{"positions": ["x", "y", "z"]}``)
            for messages about a bad value.
        copy : ``False`` keeps float64 arrays as given (no copy) when they need no
            conversion; the caller must then not modify them.
        """
        data = object.__new__(cls)
        data.positions, data.quaternions, data.time = positions, quaternions, time
        data.demo, data.joints, data.name, data.time_origin = demo, joints, name, time_origin
        _finish(data, row_label or (lambda row: f"row {row}"), source, columns, copy=copy)
        return data

    # ------------------------------------------------------------- basics
    def __len__(self) -> int:
        for arr in (self.positions, self.quaternions):
            if arr is not None:
                return int(arr.shape[0])
        return 0  # unreachable: construction requires one of them

    def __repr__(self) -> str:
        parts = [f"{len(self)} rows"]
        for key in ("time", "positions", "quaternions", "demo", "joints"):
            arr = getattr(self, key)
            if arr is not None:
                parts.append(key if arr.ndim == 1 else f"{key}{tuple(arr.shape[1:])}")
        if self.demo is not None and len(self):
            parts.append(f"{np.unique(self.demo).size} demos")
        return f"PoseData({self.name!r}: {', '.join(parts)})"

    @property
    def n_demos(self) -> int:
        """Number of distinct demonstration labels (0 without ``demo``)."""
        return 0 if self.demo is None else int(np.unique(self.demo).size)

    # --------------------------------------------------------- conversion
    def space(self) -> Space:
        """The ``Space`` of what this data has: ``time=1`` (if any), ``position=3``
        (if any), ``orientation="quaternion"`` (if any), in that order
        (:data:`POSE_VARIABLES`)."""
        return pose_space([v for v, f in _FIELD_OF.items() if getattr(self, f) is not None])

    def to_array(self, space: Space | None = None) -> Array:
        """``(N, space.ambient_dim)`` array with the columns of ``space`` (default :meth:`space`).

        The variables of ``space`` must be among ``time`` (dim 1), ``position``
        (dim 3) and ``orientation`` (quaternion), in any order; a variable this
        data lacks is a ``ValueError``.
        """
        space = self.space() if space is None else space
        if not isinstance(space, Space):
            raise ValueError(f"expected a qgmm.Space, got {type(space).__name__}")
        blocks = []
        for var in space.names:
            arr, kind = self._variable(var)
            if arr is None:
                raise ValueError(
                    f"{self._label()}: the data has no {var!r} "
                    f"(it has {list(self.space().names)})")
            want = "quaternion" if space.is_quaternion(var) else space.dim(var)
            if want != kind:
                raise ValueError(
                    f"{self._label()}: variable {var!r} must be "
                    f"{kind if isinstance(kind, str) else f'{kind}-dimensional'} for pose data, "
                    f"the space has {want!r}")
            blocks.append(arr.reshape(len(self), -1))
        return np.concatenate(blocks, axis=1)

    @classmethod
    def from_array(cls, X: ArrayLike, space: Space, name: str = "",
                   demo: ArrayLike | None = None) -> PoseData:
        """Inverse of :meth:`to_array`: split ``(N, space.ambient_dim)`` columns into a PoseData.

        ``space`` variables must be among ``time`` (1), ``position`` (3) and
        ``orientation`` (quaternion).
        """
        if not isinstance(space, Space):
            raise ValueError(f"from_array: space must be a qgmm.Space, got "
                             f"{type(space).__name__}")
        space.validate(X, what=name or "X")  # shapes, finite values, non-zero quaternions
        X = np.asarray(X, dtype=np.float64)
        X = X[None, :] if X.ndim == 1 else X
        parts: dict[str, Any] = {}
        for var, block in space.split(X).items():
            if var not in POSE_VARIABLES:
                raise ValueError(f"variable {var!r} is not pose data; expected variables among "
                                 f"{list(POSE_VARIABLES)}")
            key, kind = _FIELD_OF[var], POSE_VARIABLES[var]
            want = "quaternion" if space.is_quaternion(var) else space.dim(var)
            if want != kind:
                raise ValueError(f"variable {var!r} must be {kind!r} for pose data, got {want!r}")
            parts[key] = block[:, 0] if key == "time" else block
        return cls.create(**parts, demo=demo, name=name, source=name or "X")

    def subset(self, index: ArrayLike | slice) -> PoseData:
        """The rows ``index`` (integer indices, a boolean mask or a slice) as a new PoseData."""
        n = len(self)
        if not isinstance(index, slice):
            try:
                index = np.asarray(index)
            except (TypeError, ValueError):
                raise ValueError("subset: index must be integers, a boolean mask or a slice"
                                 ) from None
            if index.dtype == bool:
                if index.shape != (n,):
                    raise ValueError(f"subset: boolean index has shape {index.shape}, "
                                     f"expected ({n},)")
            elif index.dtype.kind in "iu" and index.ndim == 1:
                bad = np.flatnonzero((index >= n) | (index < -n))
                if bad.size:
                    raise ValueError(f"subset: index {index[bad[0]].item()} is out of range for "
                                     f"{n} rows")
            elif not (index.ndim == 1 and index.size == 0):
                raise ValueError(f"subset: index must be a 1-D array of integers, a boolean "
                                 f"mask or a slice, got dtype {index.dtype} and shape "
                                 f"{index.shape}")
            else:
                index = index.astype(np.intp)
        out = {}
        for key in _ARRAY_FIELDS:
            arr = getattr(self, key)
            out[key] = None if arr is None else arr[index]
        return PoseData.create(**out, name=self.name, time_origin=self.time_origin,
                               source=self._label())

    def _variable(self, var: str) -> tuple[Array | None, int | str]:
        if var not in POSE_VARIABLES:
            raise ValueError(f"{self._label()}: unknown pose variable {var!r}; pose data has "
                             f"{', '.join(map(repr, POSE_VARIABLES))}")
        return getattr(self, _FIELD_OF[var]), POSE_VARIABLES[var]

    def _label(self) -> str:
        return f"pose data {self.name!r}" if self.name else "pose data"


def _finish(data: PoseData, where: Callable[[int], str], source: str,
            columns: Mapping[str, Sequence[str]] | None = None, copy: bool = True) -> None:
    """Convert and check the arrays of ``data`` in place; errors name ``source`` and rows."""
    columns = columns or {}
    if not isinstance(data.name, str):
        data.name = str(data.name)
    try:
        origin = float(data.time_origin)
    except (TypeError, ValueError):
        raise ValueError(f"{source}: time_origin must be a number of seconds, got "
                         f"{data.time_origin!r}") from None
    if not np.isfinite(origin):
        raise ValueError(f"{source}: time_origin is {origin}, expected a finite number of seconds")
    data.time_origin = origin
    if data.positions is None and data.quaternions is None:
        raise ValueError(f"{source}: no positions and no orientations; expected columns x, y, z "
                         f"and/or qw, qx, qy, qz")
    n = None
    shapes = {"positions": 3, "quaternions": 4, "time": None, "demo": None, "joints": -1}
    for key, width in shapes.items():
        value = getattr(data, key)
        if value is None:
            continue
        try:
            arr = np.array(value, dtype=np.float64, copy=True if copy else None)
        except (TypeError, ValueError):
            raise ValueError(f"{source}: {key} is not a numeric array") from None
        if width is None:
            if arr.ndim == 2 and arr.shape[1] == 1:
                arr = arr[:, 0]
            if arr.ndim != 1:
                raise ValueError(f"{source}: {key} must have shape (N,), got {arr.shape}")
        elif width == -1:
            if arr.ndim != 2:
                raise ValueError(f"{source}: {key} must have shape (N, n_joints), got {arr.shape}")
        elif arr.ndim != 2 or arr.shape[1] != width:
            raise ValueError(f"{source}: {key} must have shape (N, {width}), got {arr.shape}")
        if n is None:
            n, first = arr.shape[0], key
            if n == 0:
                raise ValueError(f"{source}: no rows (pose data needs at least one pose)")
        elif arr.shape[0] != n:
            raise ValueError(f"{source}: mismatched lengths: {first} has {n} rows, "
                             f"{key} has {arr.shape[0]}")
        bad = ~np.isfinite(arr)
        if bad.any():
            idx = np.argwhere(bad)[0]
            row = int(idx[0])
            col = _column_label(key, columns, int(idx[1]) if arr.ndim == 2 else None)
            rows = int(bad.any(axis=-1).sum()) if arr.ndim == 2 else int(bad.sum())
            raise ValueError(f"{source}, {where(row)}: {col} is {arr[tuple(idx)]} "
                             f"(expected a finite number; {rows} row(s) in all)")
        if key == "demo":
            as_int = arr.astype(np.int64)
            wrong = np.flatnonzero(as_int != arr)
            if wrong.size:
                raise ValueError(f"{source}, {where(int(wrong[0]))}: demo label "
                                 f"{arr[wrong[0]].item()!r} is not an integer")
            arr = as_int
        if key == "quaternions":
            arr = _unit_canonical(arr, source, where)
        setattr(data, key, arr)


def _column_label(key: str, columns: dict[str, Sequence[str]], index: int | None) -> str:
    names = columns.get(key)
    if names is not None and index is not None and index < len(names):
        return f"column {names[index]!r}"
    if names is not None and index is None:
        return f"column {names[0]!r}"
    return key if index is None else f"{key}[{index}]"


def _unit_canonical(q: Array, source: str, where: Callable[[int], str]) -> Array:
    norm = np.sqrt(np.einsum("ij,ij->i", q, q))
    zero = np.flatnonzero(norm < _ZERO_NORM)
    if zero.size:
        raise ValueError(f"{source}, {where(int(zero[0]))}: zero quaternion {q[zero[0]].tolist()} "
                         f"({zero.size} row(s) in all); expected a non-zero [qw qx qy qz]")
    off = np.abs(norm - 1.0) > _UNIT_TOL
    if off.any():
        q = q.copy()
        q[off] /= norm[off, None]
    return quat.canonical(q)


# ----------------------------------------------------------------- loading
def load_poses(path_or_file: PathLike | IO[bytes], format: str | None = None) -> PoseData:
    """Read a pose file (CSV, TUM or NPZ) into a :class:`PoseData`.

    Parameters
    ----------
    path_or_file : a path, or a binary file-like object (its ``.name``, if any,
        gives the extension).
    format : ``"csv"``, ``"tum"`` or ``"npz"``; default: from the extension
        (``.csv``, ``.tum``, ``.npz``), otherwise from the content (a zip
        archive is NPZ, a first line of names is CSV, a first line of 8 numbers
        is TUM).

    Raises
    ------
    ValueError naming the file, the line (or array) and the problem.
    """
    if format is not None and format not in FORMATS:
        raise ValueError(f"unknown pose format {format!r}; expected one of {FORMATS}")
    if hasattr(path_or_file, "read"):
        source = str(getattr(path_or_file, "name", "<file>"))
        raw = path_or_file.read()
        if isinstance(raw, str):
            raw = raw.encode("utf-8")
        path = None
    else:
        path = Path(path_or_file)
        source = str(path)
        if not path.is_file():
            raise ValueError(f"{source}: no such file" if not path.exists()
                             else f"{source}: not a file")
        raw = None
    name = Path(source).stem if source not in ("<file>", "") else "poses"
    if format is None:
        format = _guess_format(source, path, raw)
    if format == "npz":
        return _load_npz(path if raw is None else io.BytesIO(raw), source, name)
    text = _Text(source, path, raw)
    if format == "tum":
        return _load_tum(text, name)
    return _load_csv(text, name)


class _Text:
    """A text file read lazily: the first lines for the header, numpy's fast parser for the
    body (from the path when there is one), and all lines only when an error needs them."""

    def __init__(self, source: str, path: Path | None, raw: bytes | None) -> None:
        self.source, self.path, self._raw = source, path, raw
        self._text: str | None = None

    @property
    def text(self) -> str:
        if self._text is None:
            raw = self._raw
            if raw is None:
                try:
                    raw = self.path.read_bytes()
                except OSError as exc:
                    raise ValueError(f"{self.source}: cannot read ({exc.strerror})") from None
            try:
                text = raw.decode("utf-8-sig")
            except UnicodeDecodeError as exc:
                raise ValueError(f"{self.source}: not a text file (byte {exc.start} is not "
                                 f"UTF-8); expected CSV or TUM text, or an .npz archive") from None
            self._text = text.replace("\r\n", "\n").replace("\r", "\n")
        return self._text

    def lines(self) -> list[str]:
        return self.text.split("\n")

    def head(self, limit: int = 10_000):
        """(index, line) pairs of the first lines, read without loading the whole file."""
        if self.path is None or self._text is not None:
            for i, line in enumerate(self.text.split("\n", limit)[:limit]):
                yield i, line
            return
        try:
            with open(self.path, encoding="utf-8-sig", newline=None) as fh:
                for i, line in enumerate(fh):
                    if i >= limit:
                        return
                    yield i, line.rstrip("\n")
        except UnicodeDecodeError as exc:
            raise ValueError(f"{self.source}: not a text file (byte {exc.start} is not UTF-8); "
                             f"expected CSV or TUM text, or an .npz archive") from None
        except OSError as exc:
            raise ValueError(f"{self.source}: cannot read ({exc.strerror})") from None

    def loadtxt(self, **kwargs) -> Array:
        """``np.loadtxt`` of the text (raises ValueError on malformed content)."""
        arg = str(self.path) if self._text is None and self.path is not None \
            else io.StringIO(self.text)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                return np.loadtxt(arg, comments="#", ndmin=2, dtype=np.float64,
                                  encoding="utf-8", **kwargs)
            except UnicodeDecodeError as exc:
                raise ValueError(f"not UTF-8 text at byte {exc.start}") from None


def _guess_format(source: str, path: Path | None, raw: bytes | None) -> str:
    ext = Path(source).suffix.lower()
    if ext in (".csv", ".tum", ".npz"):
        return ext[1:]
    if raw is None:
        try:
            with open(path, "rb") as fh:
                head = fh.read(65536)
        except OSError as exc:
            raise ValueError(f"{source}: cannot read ({exc.strerror})") from None
    else:
        head = raw[:65536]
    if head.startswith(b"PK\x03\x04"):
        return "npz"
    for line in head.decode("utf-8-sig", errors="replace").splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.split()
        try:
            [float(f) for f in fields]
        except ValueError:
            return "csv"
        if len(fields) == 8:
            return "tum"
        raise ValueError(f"{source}: cannot tell the format: the first line has {len(fields)} "
                         f"numbers and no column names; a TUM file has 8 "
                         f"(timestamp tx ty tz qx qy qz qw), a CSV file starts with a header")
    raise ValueError(f"{source}: empty file (no data rows)")


class _Lines:
    """Maps data-row indices to 1-based line numbers (computed only when an error needs it)."""

    def __init__(self, text: _Text, first_line: int) -> None:
        self.src, self.first_line = text, first_line
        self._map: list[int] | None = None

    def __call__(self, row: int) -> str:
        if self._map is None:
            self._map = [i for i, line in enumerate(self.src.lines(), 1)
                         if i >= self.first_line and line.strip()
                         and not line.lstrip().startswith("#")]
        return f"line {self._map[row]}" if row < len(self._map) else f"row {row}"


def _split_header(line: str) -> tuple[list[str], str | None]:
    for delim in (",", "\t", ";"):
        if delim in line:
            return next(csv.reader([line], delimiter=delim)), delim
    return line.split(), None


def _first_line(text: _Text) -> tuple[int, str] | None:
    """Index and content of the first line that is neither blank nor a comment."""
    return next(((i, line) for i, line in text.head()
                 if line.strip() and not line.lstrip().startswith("#")), None)


def _load_csv(text: _Text, name: str) -> PoseData:
    source = text.source
    first = _first_line(text)
    if first is None:
        raise ValueError(f"{source}: empty file (no header row and no data rows)")
    header_idx, header_line = first
    names, delim = _split_header(header_line)
    names = [n.strip().strip('"').strip("'").strip().lower() for n in names]
    header_no = header_idx + 1
    try:
        [float(n) for n in names]
        numeric_header = True
    except ValueError:
        numeric_header = False
    if numeric_header:
        hint = " (8 numbers a line looks like TUM: pass format='tum')" if len(names) == 8 else ""
        raise ValueError(f"{source}, line {header_no}: no header row; a CSV pose file starts with "
                         f"column names such as t,x,y,z,qw,qx,qy,qz{hint}")
    layout = _csv_layout(names, source, header_no)
    where = _Lines(text, header_no + 1)
    try:
        table = text.loadtxt(delimiter=delim, skiprows=header_idx + 1)
        if table.shape[0] and table.shape[1] != len(names):
            raise ValueError("width")
    except ValueError:
        # Slow path: find the first bad line for a precise message; if only
        # unrecognised columns are non-numeric, load the recognised ones.
        _diagnose_csv(text.lines()[header_idx + 1:], header_no, names, delim, layout, source)
        used = sorted({i for idx in layout.values() for i in idx})
        try:
            sub = text.loadtxt(delimiter=delim, skiprows=header_idx + 1, usecols=used)
        except ValueError as exc:
            raise ValueError(f"{source}: cannot read as CSV ({exc})") from None
        table = np.full((sub.shape[0], len(names)), np.nan)
        table[:, used] = sub
    if table.shape[0] == 0:
        raise ValueError(f"{source}: no data rows after the header (line {header_no})")
    return _from_table(table, layout, names, source, name, where)


def _csv_layout(names: list[str], source: str, header_no: int) -> dict[str, list[int]]:
    """Indices of the recognised columns: {"positions": [ix, iy, iz], ...}."""
    seen: dict[str, int] = {}
    for i, n in enumerate(names):
        if n in seen and (n in _QUATERNION_COLUMNS or n in _TIME_COLUMNS or n == "demo"
                          or any(n in s for s in _POSITION_SETS) or _JOINT_RE.match(n)):
            raise ValueError(f"{source}, line {header_no}: column {n!r} appears twice")
        seen.setdefault(n, i)
    layout: dict[str, list[int]] = {}
    found_sets = [s for s in _POSITION_SETS if any(c in seen for c in s)]
    if len(found_sets) > 1:
        raise ValueError(f"{source}, line {header_no}: position columns given twice "
                         f"({' and '.join('/'.join(s) for s in found_sets)})")
    if found_sets:
        s = found_sets[0]
        missing = [c for c in s if c not in seen]
        if missing:
            raise ValueError(f"{source}, line {header_no}: position columns incomplete: "
                             f"missing {missing} (have {[c for c in s if c in seen]})")
        layout["positions"] = [seen[c] for c in s]
    if any(c in seen for c in _QUATERNION_COLUMNS):
        missing = [c for c in _QUATERNION_COLUMNS if c not in seen]
        if missing:
            raise ValueError(f"{source}, line {header_no}: quaternion columns incomplete: "
                             f"missing {missing} (expected qw, qx, qy, qz)")
        layout["quaternions"] = [seen[c] for c in _QUATERNION_COLUMNS]
    times = [c for c in _TIME_COLUMNS if c in seen]
    if len(times) > 1:
        raise ValueError(f"{source}, line {header_no}: more than one time column ({times})")
    if times:
        layout["time"] = [seen[times[0]]]
    if "demo" in seen:
        layout["demo"] = [seen["demo"]]
    joints = sorted((int(m.group(1)), i) for i, n in enumerate(names)
                    if (m := _JOINT_RE.match(n)))
    if joints:
        numbers = [j for j, _ in joints]
        if numbers != list(range(numbers[0], numbers[0] + len(numbers))):
            raise ValueError(f"{source}, line {header_no}: joint columns must be numbered "
                             f"consecutively, got {numbers}")
        layout["joints"] = [i for _, i in joints]
    if "positions" not in layout and "quaternions" not in layout:
        raise ValueError(f"{source}, line {header_no}: no pose columns; expected x,y,z "
                         f"(or px,py,pz / tx,ty,tz) and/or qw,qx,qy,qz, found {names}")
    return layout


def _diagnose_csv(body: list[str], header_no: int, names: list[str], delim: str | None,
                  layout: dict[str, list[int]], source: str) -> None:
    used = {i for idx in layout.values() for i in idx}
    for offset, line in enumerate(body):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        line_no = header_no + 1 + offset
        cells = next(csv.reader([line], delimiter=delim)) if delim else line.split()
        if len(cells) != len(names):
            raise ValueError(f"{source}, line {line_no}: {len(cells)} fields, expected "
                             f"{len(names)} as in the header ({', '.join(names)})")
        for i in used:
            cell = cells[i].strip()
            try:
                float(cell)
            except ValueError:
                what = "an empty cell" if not cell else f"{cell!r} is not a number"
                raise ValueError(f"{source}, line {line_no}, column {names[i]!r}: {what}"
                                 ) from None


def _from_table(table: Array, layout: dict[str, list[int]], names: list[str], source: str,
                name: str, where: Callable[[int], str]) -> PoseData:
    parts: dict[str, Any] = {}
    columns: dict[str, list[str]] = {}
    for key, idx in layout.items():
        block = table[:, idx]
        parts[key] = block[:, 0] if key in ("time", "demo") else block
        columns[key] = [names[i] for i in idx]
    return PoseData.create(**parts, name=name, source=source, row_label=where, columns=columns,
                           copy=False)


_TUM_FIELDS = ("timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw")


def _load_tum(text: _Text, name: str) -> PoseData:
    source = text.source
    first = _first_line(text)
    if first is None:
        raise ValueError(f"{source}: empty file (no data rows)")
    where = _Lines(text, first[0] + 1)
    try:
        table = text.loadtxt()
        ok = table.shape[1] == 8
    except ValueError:
        ok = False
    if not ok:
        for i, line in enumerate(text.lines()):
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            fields = line.split()
            if len(fields) != 8:
                raise ValueError(f"{source}, line {i + 1}: {len(fields)} fields, expected 8 "
                                 f"(TUM: {' '.join(_TUM_FIELDS)})")
            for j, f in enumerate(fields):
                try:
                    float(f)
                except ValueError:
                    raise ValueError(f"{source}, line {i + 1}, field {j + 1} "
                                     f"({_TUM_FIELDS[j]}): {f!r} is not a number") from None
        raise ValueError(f"{source}: cannot read as a TUM trajectory")
    names = ["timestamp", "tx", "ty", "tz", "qw", "qx", "qy", "qz"]
    table = table[:, [0, 1, 2, 3, 7, 4, 5, 6]]  # scalar last on disk -> scalar first
    layout = {"time": [0], "positions": [1, 2, 3], "quaternions": [4, 5, 6, 7]}
    return _from_table(table, layout, names, source, name, where)


def _load_npz(file: Path | IO[bytes], source: str, name: str) -> PoseData:
    try:
        archive = np.load(file, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ValueError(f"{source}: not a readable .npz archive ({exc})") from None
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise ValueError(f"{source}: a single .npy array, expected an .npz archive with "
                         f"positions and quaternions")
    with archive:
        keys = set(archive.files)
        known = {"positions", "quaternions", "time", "demo", "joints", "name"}
        if not keys & {"positions", "quaternions"}:
            raise ValueError(f"{source}: missing arrays 'positions' and 'quaternions' "
                             f"(found {sorted(keys)})")
        parts: dict[str, Any] = {}
        try:
            for key in known - {"name"}:
                if key in keys:
                    parts[key] = archive[key]
            if "name" in keys:
                name = str(archive["name"])
        except (ValueError, OSError, zipfile.BadZipFile) as exc:
            raise ValueError(f"{source}: damaged archive ({exc})") from None
    for key, arr in parts.items():
        if arr.dtype.kind not in "fiub":
            raise ValueError(f"{source}: array {key!r} has dtype {arr.dtype}, expected numbers")
    return PoseData.create(**parts, name=name, source=source,
                           row_label=lambda row: f"array row {row}", copy=False)


# ------------------------------------------------------------------ saving
def save_poses(path: PathLike, data: PoseData) -> None:
    """Write ``data`` as CSV (``.csv``), TUM (``.tum``) or NPZ (``.npz``), chosen by extension.

    :func:`load_poses` of the file returns exactly the same arrays. CSV
    columns: ``t``, ``x y z``, ``qw qx qy qz``, ``demo``, ``joint0 ...`` (those
    present). TUM needs time, positions and quaternions and drops demo/joints
    (a ``ValueError`` if the data has them).
    """
    if not isinstance(data, PoseData):
        raise ValueError(f"save_poses expects a PoseData, got {type(data).__name__}")
    path = Path(path)
    ext = path.suffix.lower()
    if ext == ".npz":
        arrays = {k: getattr(data, k) for k in ("positions", "quaternions", "time", "demo",
                                                 "joints") if getattr(data, k) is not None}
        np.savez_compressed(path, **arrays, name=np.array(data.name),
                            time_origin=np.array(data.time_origin))
        return
    if ext == ".tum":
        if data.time is None or data.positions is None or data.quaternions is None:
            raise ValueError(f"{path}: TUM needs time, positions and quaternions")
        if data.demo is not None or data.joints is not None:
            raise ValueError(f"{path}: TUM cannot hold demo labels or joints; save as .csv or .npz")
        q = data.quaternions
        cols = [data.time, *data.positions.T, q[:, 1], q[:, 2], q[:, 3], q[:, 0]]
        _write_columns(path, None, cols, [], " ")
        return
    if ext != ".csv":
        raise ValueError(f"{path}: unknown extension {ext!r}; save as .csv, .tum or .npz")
    header, cols, int_cols = [], [], []
    if data.time is not None:
        header.append("t")
        cols.append(data.time)
    if data.positions is not None:
        header += ["x", "y", "z"]
        cols += list(data.positions.T)
    if data.quaternions is not None:
        header += list(_QUATERNION_COLUMNS)
        cols += list(data.quaternions.T)
    if data.demo is not None:
        int_cols.append(len(cols))
        header.append("demo")
        cols.append(data.demo)
    if data.joints is not None:
        header += [f"joint{i}" for i in range(data.joints.shape[1])]
        cols += list(data.joints.T)
    _write_columns(path, header, cols, int_cols, ",")


def _write_columns(path: Path, header: list[str] | None, cols: list[np.ndarray],
                   int_cols: list[int], sep: str) -> None:
    strings = [list(map(str, c.tolist())) if i in int_cols else list(map(repr, c.tolist()))
               for i, c in enumerate(cols)]
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        if header is not None:
            fh.write(sep.join(header) + "\n")
        chunk = 65536
        n = len(cols[0]) if cols else 0
        for start in range(0, n, chunk):
            rows = zip(*(s[start:start + chunk] for s in strings), strict=True)
            fh.write("\n".join(map(sep.join, rows)) + "\n")
