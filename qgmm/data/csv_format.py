"""CSV pose files: a header of column names (matched by name, :mod:`.columns`), one row a pose.

Comma, tab, semicolon or whitespace separated (recognised from the header).
``#`` starts a comment; blank lines are skipped. A numeric first line under a
``#`` comment line with as many fields takes that comment as its header
(EuRoC). A comment ``# time_origin: <seconds>`` (written by :func:`save_csv`)
sets :attr:`PoseData.time_origin`.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .columns import plan_columns, to_relative_seconds
from .poses import PoseData
from .text import Lines, Text, find_header, read_table, write_table

__all__ = ["load_csv", "save_csv"]

_ORIGIN_RE = re.compile(r"^#\s*time_origin\s*[:=]\s*(\S+)")


def load_csv(text: Text, name: str) -> PoseData:
    """Read a CSV pose file (see the module text); errors name the file, line and column."""
    source = text.source
    found = find_header(text)
    if found is None:
        raise ValueError(f"{source}: empty file (no header row and no data rows)")
    header_idx, names, delim = found
    header_no = header_idx + 1
    try:
        [float(n) for n in names]
        numeric_header = True
    except ValueError:
        numeric_header = False
    if numeric_header:
        hint = " (8 numbers a line looks like TUM: pass format='tum')" if len(names) == 8 else (
            " (12 numbers a line looks like KITTI: pass format='kitti')" if len(names) == 12
            else "")
        raise ValueError(f"{source}, line {header_no}: no header row; a CSV pose file starts with "
                         f"column names such as t,x,y,z,qw,qx,qy,qz{hint}")
    plan = plan_columns(names, f"{source}, line {header_no}")
    used = plan.used()
    block, ints = read_table(text, delim, header_idx + 1, names, used, integer=plan.time,
                             field_names=plan.names)
    if block.shape[0] == 0:
        raise ValueError(f"{source}: no data rows after the header (line {header_no})")
    where = Lines(text, header_no + 1)
    column = {i: block[:, j] for j, i in enumerate(used)}
    parts: dict[str, np.ndarray] = {}
    for key, idx in plan.fields().items():
        parts[key] = column[idx[0]] if key in ("time", "demo") else \
            np.column_stack([column[i] for i in idx])
    origin = _stored_origin(text)
    if plan.time is not None:
        stamps = ints if ints is not None else parts["time"]
        if np.isfinite(parts["time"]).all():  # else PoseData names the bad line
            parts["time"], extra = to_relative_seconds(
                stamps, plan.time_unit, plan.names[plan.time], f"{source}, line {header_no}")
            origin += extra
    return PoseData.create(**parts, name=name, time_origin=origin, source=source,
                           row_label=where, columns=plan.column_names(), copy=False)


def _stored_origin(text: Text) -> float:
    for i, line in text.head(50):
        m = _ORIGIN_RE.match(line.strip())
        if m:
            try:
                value = float(m.group(1))
            except ValueError:
                raise ValueError(f"{text.source}, line {i + 1}: time_origin {m.group(1)!r} is "
                                 f"not a number") from None
            if not np.isfinite(value):
                raise ValueError(f"{text.source}, line {i + 1}: time_origin is {value}")
            return value
    return 0.0


def save_csv(path: Path, data: PoseData) -> None:
    """Columns ``t``, ``x y z``, ``qw qx qy qz``, ``demo``, ``joint0 ...`` (those present),
    floats as shortest round-trip text; a ``# time_origin:`` comment when it is not 0."""
    header: list[str] = []
    cols: list[np.ndarray] = []
    int_cols: list[int] = []
    if data.time is not None:
        header.append("t")
        cols.append(data.time)
    if data.positions is not None:
        header += ["x", "y", "z"]
        cols += list(data.positions.T)
    if data.quaternions is not None:
        header += ["qw", "qx", "qy", "qz"]
        cols += list(data.quaternions.T)
    if data.demo is not None:
        int_cols.append(len(cols))
        header.append("demo")
        cols.append(data.demo)
    if data.joints is not None:
        header += [f"joint{i}" for i in range(data.joints.shape[1])]
        cols += list(data.joints.T)
    comments = [] if data.time_origin == 0.0 else [
        f"time_origin: {data.time_origin!r} (seconds; absolute time = time_origin + t)"]
    write_table(path, header, cols, int_cols, ",", comments)
