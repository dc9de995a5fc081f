"""NPZ pose archives: ``positions (N, 3)``, ``quaternions (N, 4)`` (scalar first) and optional
``time (N,)``, ``demo (N,)``, ``joints (N, n)``, ``name`` (a string) and ``time_origin``
(a number), as written by ``numpy.savez``.

A damaged archive is a ``ValueError`` naming the file and the array, decided
in a fixed order: the zip directory, then for each array (in the order above)
its ``.npy`` header (dtype and shape, before any data is read, so that a header
claiming more data than the entry holds never allocates it), then its data.
Pickled (object) arrays are refused without being unpickled.
"""

from __future__ import annotations

import tokenize
import zipfile
import zlib
from pathlib import Path
from typing import IO, Any

import numpy as np

from .poses import PoseData

__all__ = ["load_npz", "save_npz", "NPZ_ARRAYS"]

#: Arrays of a pose archive with their expected number of dimensions.
NPZ_ARRAYS = {"positions": 2, "quaternions": 2, "time": 1, "demo": 1, "joints": 2,
              "name": 0, "time_origin": 0}
#: What reading a damaged zip member or .npy header can raise (zipfile raises
#: RuntimeError for encrypted and NotImplementedError for unsupported members).
_ZIP_ERRORS = (OSError, EOFError, ValueError, zipfile.BadZipFile, zlib.error, RuntimeError,
               NotImplementedError, SyntaxError, tokenize.TokenError, RecursionError,
               UnicodeDecodeError)


def load_npz(file: Path | IO[bytes], source: str, name: str) -> PoseData:
    """Read a pose archive; every problem is a ``ValueError`` naming ``source``."""
    try:
        archive = zipfile.ZipFile(file)
    except (zipfile.BadZipFile, OSError, EOFError, ValueError, NotImplementedError,
            RuntimeError) as exc:
        raise ValueError(f"{source}: not a readable .npz archive ({_reason(exc)})") from None
    with archive:
        members: dict[str, zipfile.ZipInfo] = {}
        for info in archive.infolist():
            if info.filename.endswith(".npy"):
                members.setdefault(info.filename[:-4], info)  # the first of duplicates
        if "positions" not in members and "quaternions" not in members:
            found = sorted(members)
            raise ValueError(f"{source}: missing arrays 'positions' and 'quaternions' "
                             f"(found {found[:20]}{' ...' if len(found) > 20 else ''})")
        parts: dict[str, Any] = {}
        for key, ndim in NPZ_ARRAYS.items():
            if key in members:
                parts[key] = _read_member(archive, members[key], key, ndim, source)
    n_rows = {arr.shape[0] for k, arr in parts.items() if NPZ_ARRAYS[k] > 0}
    if n_rows == {0}:
        raise ValueError(f"{source}: no rows (the arrays are empty)")
    if "name" in parts:
        name = str(parts.pop("name")[()])
    origin = float(parts.pop("time_origin")[()]) if "time_origin" in parts else 0.0
    return PoseData.create(**parts, name=name, time_origin=origin, source=source,
                           row_label=lambda row: f"array row {row}", copy=False)


def _reason(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    return text if len(text) < 200 else text[:200] + "..."


def _read_member(archive: zipfile.ZipFile, info: zipfile.ZipInfo, key: str, ndim: int,
                 source: str) -> np.ndarray:
    what = f"{source}: array {key!r}"
    try:
        with archive.open(info) as fh:
            version = np.lib.format.read_magic(fh)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
            elif version in ((2, 0), (3, 0)):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
            else:
                raise ValueError(f"unsupported .npy version {version}")
            header_size = fh.tell()
    except _ZIP_ERRORS as exc:
        raise ValueError(f"{what} is damaged ({_reason(exc)})") from None
    if dtype.hasobject or dtype.fields is not None:
        raise ValueError(f"{what} has dtype {dtype}, expected numbers (object and structured "
                         f"arrays are not read)")
    if key == "name":
        if dtype.kind not in "US" or shape != ():
            raise ValueError(f"{what} must be a string, got dtype {dtype} and shape {shape}")
    elif dtype.kind not in "fiub":
        raise ValueError(f"{what} has dtype {dtype}, expected numbers")
    elif len(shape) != ndim and not (key == "time" and len(shape) == 2 and shape[1:] == (1,)):
        want = {0: "a scalar", 1: "shape (N,)", 2: "shape (N, k)"}[ndim]
        raise ValueError(f"{what} must have {want}, got shape {shape}")
    size = int(np.prod(shape, dtype=np.float64)) * dtype.itemsize
    if size > info.file_size - header_size:
        raise ValueError(f"{what} is damaged: its header claims {size} bytes of data, the "
                         f"archive entry holds {max(0, info.file_size - header_size)}")
    try:
        with archive.open(info) as fh:
            arr = np.lib.format.read_array(fh, allow_pickle=False)
    except _ZIP_ERRORS as exc:
        raise ValueError(f"{what} is damaged ({_reason(exc)})") from None
    if arr.shape != tuple(shape) or arr.dtype != dtype:
        raise ValueError(f"{what} is damaged (read {arr.shape} {arr.dtype}, header says "
                         f"{shape} {dtype})")
    return arr


def save_npz(path: Path, data: PoseData) -> None:
    """Write the arrays of ``data`` (those present), ``name`` and ``time_origin``, compressed."""
    arrays = {k: getattr(data, k) for k in ("positions", "quaternions", "time", "demo", "joints")
              if getattr(data, k) is not None}
    with open(path, "wb") as fh:  # a file object: numpy would append ".npz" to a path
        np.savez_compressed(fh, **arrays, name=np.array(data.name),
                            time_origin=np.array(data.time_origin))
