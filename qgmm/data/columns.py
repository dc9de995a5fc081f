"""Which columns of a table are poses: recognising column names and time units.

Used for CSV headers and DataFrame columns alike. A name is matched
case-insensitively after removing quotes, a leading ``#`` or ``%`` and a unit in
brackets (``p_RS_R_x [m]`` is ``p_rs_r_x`` with unit ``m``):

- **position** ``x y z``, ``px py pz``, ``tx ty tz``, ``p_x``, ``pos_x``,
  ``position.x``, ``trans_x``, ``translation.x``, ``p_<frames>_x`` (EuRoC's
  ``p_RS_R_x``), and any dotted name ending in ``.position.x`` or
  ``.translation.x`` (ROS's ``field.pose.position.x``);
- **orientation** (all four components needed) ``qw qx qy qz``, ``q_w``,
  ``quat_w``, ``orientation.w``, ``rot_w``, ``rotation.w``, ``q_<frames>_w``
  (EuRoC's ``q_RS_w``), and dotted names ending in ``.orientation.w`` or
  ``.rotation.w``;
- **time** ``t``, ``time``, ``timestamp``, ``stamp``, ``times``, ``header.stamp``
  and any dotted name ending in ``.stamp`` (ROS's ``field.header.stamp``);
  ``%time`` (rostopic's receipt time) only when no other time column exists;
- **demo** ``demo``; **joints** ``joint0 joint1 ...``, ``joint_0 ...`` or ``j0 j1 ...``.

Columns are matched by name, never by position; other columns are ignored.
Two complete candidate sets for the same variable (``x y z`` and ``p_x p_y p_z``)
are an error listing both.

Time units
----------
A unit in the header wins: ``[s]``, ``[ms]``, ``[us]`` (or ``[µs]``) and ``[ns]``.
Without one, a time column of integers is in nanoseconds when its largest value
is at least ``1e17`` (UNIX time in ns, as in EuRoC and ROS; no trajectory lasts
1e17 s), in seconds below ``1e10``, and an error asking for a unit in between
(integers of 1e10 to 1e17 could be ms, µs or ns). Decimal numbers are seconds.

Time is stored as float64 seconds relative to ``time_origin``: for integer
stamps in ms/µs/ns the origin is the earliest stamp's whole second and the
subtraction is done in integers (no nanosecond is lost); for seconds of at least
``1e6`` (absolute time) it is the earliest stamp rounded down to a whole second
(an exact float subtraction); smaller times are kept as they are (origin 0).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = ["ColumnPlan", "plan_columns", "split_name", "to_relative_seconds",
           "TIME_UNITS", "ORIGIN_THRESHOLD"]

#: Time units accepted in a header, as powers of ten below one second.
TIME_UNITS = {"s": 0, "sec": 0, "secs": 0, "second": 0, "seconds": 0, "ms": 3, "us": 6,
              "µs": 6, "μs": 6, "usec": 6, "ns": 9, "nsec": 9}
#: Float seconds at least this large are absolute times and get an origin.
ORIGIN_THRESHOLD = 1e6
_NS_MAGNITUDE = 1e17
_SECONDS_MAGNITUDE = 1e10

_UNIT_RE = re.compile(r"^(.*?)\s*[\[(]([^\])]*)[\])]\s*$")
_AXIS_RE = re.compile(r"^(.*?)[._\s-]?([xyzw])$")
_JOINT_RE = re.compile(r"^(?:joint[._]?|j)(\d+)$")
_POSITION_STEMS = {"", "p", "pos", "position", "t", "trans", "translation"}
_QUATERNION_STEMS = {"q", "quat", "quaternion", "orientation"}
_ROTATION_STEMS = {"rot", "rotation"}  # quaternion only with all four of w, x, y, z
_TIME_NAMES = {"t", "time", "timestamp", "stamp", "times", "header.stamp", "time_stamp"}


def split_name(name: str) -> tuple[str, str | None, bool]:
    """``(key, unit, low_priority)`` of a column name: lower case, no quotes, no leading
    ``#``/``%``, unit from trailing brackets; ``low_priority`` for ``%``-prefixed names."""
    text = str(name).strip().strip("\"'").strip()
    low = text.startswith("%")
    text = text.lstrip("#%").strip()
    unit = None
    m = _UNIT_RE.match(text)
    if m:
        text, unit = m.group(1), m.group(2).strip()
    return text.lower(), unit, low


def _kind(key: str) -> tuple[str, str | None, str]:
    """(kind, axis, stem): kind among position, quaternion, rotation, time, demo, joint, ''."""
    if key in _TIME_NAMES or key.endswith(".stamp"):
        return "time", None, key
    if key == "demo":
        return "demo", None, key
    m = _JOINT_RE.match(key)
    if m:
        return "joint", m.group(1), key
    m = _AXIS_RE.match(key)
    if not m:
        return "", None, key
    stem, axis = m.group(1), m.group(2)
    last = stem.rsplit(".", 1)[-1]
    if stem in _QUATERNION_STEMS or stem.startswith("q_") or (
            "." in stem and last in ("orientation", "quaternion")):
        return "quaternion", axis, stem
    if stem in _ROTATION_STEMS or ("." in stem and last == "rotation"):
        return "rotation", axis, stem
    if axis != "w" and (stem in _POSITION_STEMS or stem.startswith("p_") or (
            "." in stem and last in ("position", "translation"))):
        return "position", axis, stem
    return "", None, key


@dataclass
class ColumnPlan:
    """Where each pose field is among the columns ``names`` (indices into them)."""

    names: list[str]
    positions: list[int] | None = None
    quaternions: list[int] | None = None  # w, x, y, z
    time: int | None = None
    time_unit: str | None = None
    demo: int | None = None
    joints: list[int] | None = None
    units: dict[int, str] = field(default_factory=dict)

    def fields(self) -> dict[str, list[int]]:
        """``{field: [column indices]}`` for the fields found (time and demo have one)."""
        out: dict[str, list[int]] = {}
        for key in ("positions", "quaternions", "joints"):
            if getattr(self, key) is not None:
                out[key] = list(getattr(self, key))
        for key in ("time", "demo"):
            if getattr(self, key) is not None:
                out[key] = [getattr(self, key)]
        return out

    def used(self) -> list[int]:
        """Sorted indices of every recognised column."""
        return sorted({i for idx in self.fields().values() for i in idx})

    def column_names(self) -> dict[str, list[str]]:
        return {k: [self.names[i] for i in idx] for k, idx in self.fields().items()}


def plan_columns(names: Sequence[str], where: str) -> ColumnPlan:
    """Recognise the pose columns among ``names``; errors start with ``where``.

    Raises ``ValueError`` for a repeated recognised name, an incomplete or
    ambiguous set of position/orientation/time columns, joint columns that are
    not numbered consecutively, an unknown time unit, or no pose columns at all.
    """
    plan = ColumnPlan(names=[str(n).strip().strip("\"'").strip() for n in names])
    groups: dict[tuple[str, str], dict[str, int]] = {}
    times: list[tuple[bool, int]] = []
    joints: list[tuple[int, int]] = []
    seen: dict[str, int] = {}
    for i, name in enumerate(names):
        key, unit, low = split_name(name)
        kind, axis, stem = _kind(key)
        if not kind:
            continue
        if key in seen:
            raise ValueError(f"{where}: column {plan.names[i]!r} appears twice "
                             f"(columns {seen[key] + 1} and {i + 1})")
        seen[key] = i
        if unit:
            plan.units[i] = unit
        if kind == "time":
            times.append((low, i))
        elif kind == "demo":
            plan.demo = i
        elif kind == "joint":
            joints.append((int(str(axis)), i))
        else:
            group = groups.setdefault(("quaternion" if kind == "rotation" else kind, stem), {})
            group[str(axis)] = i
            if kind == "rotation":
                group.setdefault("_optional", -1)
    plan.positions = _pick(groups, "position", "xyz", where, plan.names)
    plan.quaternions = _pick(groups, "quaternion", "wxyz", where, plan.names)
    main = [i for low, i in times if not low]
    times_left = main or [i for low, i in times if low]
    if len(times_left) > 1:
        raise ValueError(f"{where}: more than one time column "
                         f"({', '.join(repr(plan.names[i]) for i in times_left)}); keep one")
    if times_left:
        plan.time = times_left[0]
        unit = plan.units.get(plan.time)
        if unit is not None:
            if unit.lower() not in TIME_UNITS and unit not in TIME_UNITS:
                raise ValueError(f"{where}: time column {plan.names[plan.time]!r} has unit "
                                 f"{unit!r}; expected one of s, ms, us, ns")
            plan.time_unit = unit if unit in TIME_UNITS else unit.lower()
    if joints:
        joints.sort()
        numbers = [j for j, _ in joints]
        if numbers != list(range(numbers[0], numbers[0] + len(numbers))):
            raise ValueError(f"{where}: joint columns must be numbered consecutively, "
                             f"got {numbers}")
        plan.joints = [i for _, i in joints]
    if plan.positions is None and plan.quaternions is None:
        raise ValueError(f"{where}: no pose columns; expected x,y,z (or tx,ty,tz, p_x, "
                         f"position.x, ...) and/or qw,qx,qy,qz (or q_w, orientation.w, ...), "
                         f"found {list(plan.names)}")
    return plan


def _pick(groups: dict[tuple[str, str], dict[str, int]], kind: str, axes: str, where: str,
          names: list[str]) -> list[int] | None:
    complete, partial = [], []
    for (k, stem), group in groups.items():
        if k != kind:
            continue
        optional = group.get("_optional") is not None
        have = [a for a in axes if a in group]
        if len(have) == len(axes):
            complete.append([group[a] for a in axes])
        elif not optional:
            partial.append((stem, group, have))
    label = "position" if kind == "position" else "quaternion"
    if len(complete) > 1:
        sets = " and ".join("/".join(names[i] for i in idx) for idx in complete)
        raise ValueError(f"{where}: {label} columns given twice ({sets}); keep one set")
    if not complete and partial:
        stem, group, have = partial[0]
        missing = [_axis_name(kind, stem, a, names, group) for a in axes if a not in group]
        raise ValueError(f"{where}: {label} columns incomplete: missing {missing} "
                         f"(have {[names[group[a]] for a in have]})")
    return complete[0] if complete else None


def _axis_name(kind: str, stem: str, axis: str, names: list[str], group: dict[str, int]) -> str:
    """The name a missing column would have, spelled like a sibling (for messages)."""
    sibling = names[next(i for a, i in group.items() if a != "_optional")]
    m = _UNIT_RE.match(sibling)
    bare = (m.group(1) if m else sibling).strip()
    return bare[:-1] + (axis.upper() if bare[-1:].isupper() else axis)


def to_relative_seconds(raw: NDArray, unit: str | None, column: str,
                        where: str) -> tuple[NDArray[np.float64], float]:
    """Time stamps ``raw`` (int64 or float64, in ``unit`` or by the magnitude rule) as
    ``(seconds relative to the origin, origin in absolute seconds)``; see the module text."""
    raw = np.asarray(raw)
    exponent = None if unit is None else TIME_UNITS[unit]
    integer = raw.dtype.kind in "iu"
    if exponent is None:
        biggest = float(np.max(np.abs(raw))) if raw.size else 0.0
        if integer and biggest >= _NS_MAGNITUDE:
            exponent = 9
        elif integer and biggest >= _SECONDS_MAGNITUDE:
            raise ValueError(f"{where}: cannot tell the unit of time column {column!r} "
                             f"(integers up to {biggest:.3g}: seconds, ms, us or ns?); put it "
                             f"in the header, e.g. '{column} [ns]'")
        else:
            exponent = 0
    if integer and exponent:
        raw = raw.astype(np.int64)
        per_second = 10 ** exponent
        whole = int(raw.min()) // per_second
        rel = raw - np.int64(whole * per_second)  # exact integers
        return rel / float(per_second), float(whole)
    seconds = raw.astype(np.float64)
    if exponent:
        seconds = seconds / float(10 ** exponent)
    if seconds.size and np.isfinite(seconds).all():
        first = float(seconds.min())
        if first >= ORIGIN_THRESHOLD:
            origin = float(np.floor(first))
            return seconds - origin, origin
    return seconds, 0.0
