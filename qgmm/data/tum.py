"""TUM RGB-D trajectories: ``timestamp tx ty tz qx qy qz qw`` a line (scalar **last** on disk).

Whitespace separated, no header, ``#`` comments. Time stamps are seconds (an
integer column of UNIX nanoseconds is recognised by the rule of
:mod:`.columns`); absolute stamps are stored relative to ``time_origin``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .columns import to_relative_seconds
from .poses import PoseData
from .text import Lines, Text, read_table, write_table

__all__ = ["load_tum", "save_tum", "TUM_FIELDS"]

TUM_FIELDS = ("timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw")


def load_tum(text: Text, name: str) -> PoseData:
    """Read a TUM trajectory; errors name the file, line and field."""
    source = text.source
    if not any(line.strip() and not line.lstrip().startswith("#") for _, line in text.head()):
        raise ValueError(f"{source}: empty file (no data rows)")
    block, ints = read_table(text, None, 0, TUM_FIELDS, range(8), integer=0,
                              layout="TUM")
    if block.shape[0] == 0:
        raise ValueError(f"{source}: empty file (no data rows)")
    time, origin = block[:, 0], 0.0
    if np.isfinite(time).all():
        time, origin = to_relative_seconds(ints if ints is not None else time, None,
                                           "timestamp", source)
    return PoseData.create(time=time, positions=block[:, 1:4],
                           quaternions=block[:, [7, 4, 5, 6]], name=name, time_origin=origin,
                           source=source, row_label=Lines(text, 1),
                           columns={"time": ["timestamp"], "positions": ["tx", "ty", "tz"],
                                    "quaternions": ["qw", "qx", "qy", "qz"]}, copy=False)


def save_tum(path: Path, data: PoseData) -> None:
    """Write ``data`` (time, positions and quaternions needed) as a TUM trajectory.

    Stamps are absolute: ``time_origin + time`` in float64 seconds (exact when
    the data came from a TUM file or has origin 0).
    """
    if data.time is None or data.positions is None or data.quaternions is None:
        raise ValueError(f"{path}: TUM needs time, positions and quaternions")
    if data.demo is not None or data.joints is not None:
        raise ValueError(f"{path}: TUM cannot hold demo labels or joints; save as .csv or .npz")
    q = data.quaternions
    stamps = data.time + data.time_origin if data.time_origin else data.time
    write_table(path, None, [stamps, *data.positions.T, q[:, 1], q[:, 2], q[:, 3], q[:, 0]],
                sep=" ", comments=[" ".join(TUM_FIELDS)])
