"""Poses from ROS bags: ROS 1 ``.bag``, ROS 2 folders (``metadata.yaml`` + ``.db3`` or
``.mcap``), a zip of such a folder, and bare ``.mcap``/``.db3`` files.

Read with the pure-Python ``rosbags`` package (no ROS installation), the
optional extra ``pip install 'qgmm[ros]'``. Message types carrying poses, with
where the pose and the frames (parent -> child) are taken from:

- geometry_msgs/PoseStamped: ``pose``; ``header.frame_id``;
- geometry_msgs/PoseWithCovarianceStamped: ``pose.pose``; ``header.frame_id``;
- nav_msgs/Odometry: ``pose.pose``; ``header.frame_id`` -> ``child_frame_id``;
- geometry_msgs/TransformStamped: ``transform``; ``header.frame_id`` -> ``child_frame_id``;
- tf2_msgs/TFMessage: each of ``transforms`` (TransformStamped).

Time is ``header.stamp`` (nanoseconds, kept exactly as seconds relative to
``time_origin``). ``parent_frame``/``child_frame`` select messages (a
``TFMessage`` topic carrying several frame pairs needs them); a leading ``/``
of a frame id is ignored.
"""

from __future__ import annotations

import tempfile
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any, NamedTuple

import numpy as np

from .columns import to_relative_seconds
from .poses import PoseData

__all__ = ["PoseTopic", "list_pose_topics", "load_bag", "is_bag", "OptionalDependencyError",
           "POSE_MESSAGE_TYPES"]

#: ROS message types (rosbags' names) that carry poses.
POSE_MESSAGE_TYPES = ("geometry_msgs/msg/PoseStamped",
                      "geometry_msgs/msg/PoseWithCovarianceStamped",
                      "nav_msgs/msg/Odometry",
                      "geometry_msgs/msg/TransformStamped",
                      "tf2_msgs/msg/TFMessage")
_ROS1_MAGIC = b"#ROSBAG V2.0"
_MCAP_MAGIC = b"\x89MCAP0\r\n"
_SQLITE_MAGIC = b"SQLite format 3\x00"


class OptionalDependencyError(ImportError, ValueError):
    """An optional extra is needed (a ``ValueError`` too, so that callers reporting bad
    input report it in one line)."""


class PoseTopic(NamedTuple):
    """A pose-carrying topic of a bag: name, ROS message type (rosbags' spelling,
    ``geometry_msgs/msg/PoseStamped``) and number of messages."""

    topic: str
    msgtype: str
    message_count: int


def _rosbags():
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise OptionalDependencyError(
            "reading ROS bags needs the optional extra: pip install 'qgmm[ros]' (the "
            "'rosbags' package)", name="rosbags") from None
    return AnyReader, Stores, get_typestore


def is_bag(head: bytes, path: Path | None) -> bool:
    """Whether a file (its first bytes, or a folder ``path``) is a ROS bag."""
    if path is not None and path.is_dir():
        return (path / "metadata.yaml").is_file()
    if head.startswith((_ROS1_MAGIC, _MCAP_MAGIC)):
        return True
    if path is not None and path.suffix.lower() in (".bag", ".mcap", ".db3"):
        return True
    return False


def zip_is_bag(file: Path | IO[bytes]) -> bool:
    """Whether a zip archive holds a ROS 2 bag (a ``metadata.yaml``)."""
    try:
        with zipfile.ZipFile(file) as z:
            return any(Path(n).name == "metadata.yaml" for n in z.namelist())
    except (zipfile.BadZipFile, OSError, EOFError, ValueError):
        return False
    finally:
        if hasattr(file, "seek"):
            file.seek(0)


@contextmanager
def _bag_path(path: Path | None, raw: bytes | None, source: str) -> Iterator[Path]:
    """A path rosbags can open: the bag itself, or an unpacked temporary copy."""
    if path is not None and path.is_dir():
        if not (path / "metadata.yaml").is_file():
            raise ValueError(f"{source}: a folder without metadata.yaml is not a ROS 2 bag")
        yield path
        return
    if raw is None:
        assert path is not None
        head = _head(path)
    else:
        head = raw[:16]
    if head.startswith(b"PK\x03\x04"):
        with tempfile.TemporaryDirectory(prefix="qgmm-bag-") as tmp:
            yield _unzip(path if raw is None else _bytes_io(raw), Path(tmp), source)
        return
    if path is not None and raw is None:
        if path.suffix.lower() == ".db3" and (path.parent / "metadata.yaml").is_file():
            yield path.parent
            return
        yield path
        return
    suffix = ".bag" if head.startswith(_ROS1_MAGIC) else ".mcap" if head.startswith(
        _MCAP_MAGIC) else ".db3" if head.startswith(_SQLITE_MAGIC) else None
    if suffix is None:
        raise ValueError(f"{source}: not a ROS bag (no ROS 1, MCAP or SQLite signature)")
    with tempfile.TemporaryDirectory(prefix="qgmm-bag-") as tmp:
        target = Path(tmp) / f"upload{suffix}"
        target.write_bytes(raw or b"")
        yield target


def _bytes_io(raw: bytes):
    import io

    return io.BytesIO(raw)


def _head(path: Path) -> bytes:
    try:
        with open(path, "rb") as fh:
            return fh.read(16)
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ({exc.strerror})") from None


def _unzip(file, tmp: Path, source: str) -> Path:
    try:
        with zipfile.ZipFile(file) as z:
            metas = [n for n in z.namelist() if Path(n).name == "metadata.yaml"]
            if len(metas) != 1:
                raise ValueError(f"{source}: a zip of a ROS 2 bag must hold one metadata.yaml, "
                                 f"found {len(metas)}")
            folder = str(Path(metas[0]).parent)
            prefix = "" if folder == "." else folder + "/"
            for info in z.infolist():
                if info.filename.startswith(prefix) and not info.is_dir():
                    z.extract(info, tmp)  # zipfile drops absolute parts and '..'
    except (zipfile.BadZipFile, OSError, EOFError, RuntimeError, NotImplementedError) as exc:
        raise ValueError(f"{source}: cannot unpack the zip ({exc})") from None
    return tmp / prefix if prefix else tmp


@contextmanager
def _open(path: Path | None, raw: bytes | None, source: str):
    AnyReader, Stores, get_typestore = _rosbags()
    from rosbags.highlevel import AnyReaderError

    with _bag_path(path, raw, source) as bag:
        store = Stores.ROS1_NOETIC if bag.suffix == ".bag" else Stores.ROS2_HUMBLE
        reader = AnyReader([bag], default_typestore=get_typestore(store))
        try:
            reader.open()
        except (AnyReaderError, OSError, ValueError, KeyError, EOFError) as exc:
            raise ValueError(f"{source}: not a readable ROS bag ({exc})") from None
        try:
            yield reader
        finally:
            reader.close()


def _pose_topics(reader) -> list[PoseTopic]:
    out = []
    for topic, info in sorted(reader.topics.items()):
        if info.msgtype in POSE_MESSAGE_TYPES:
            out.append(PoseTopic(topic, info.msgtype, int(info.msgcount)))
    return out


def list_pose_topics(path_or_file: str | Path | IO[bytes]) -> list[PoseTopic]:
    """The pose-carrying topics of a bag (``PoseTopic(topic, msgtype, message_count)``), sorted
    by topic name.

    ``path_or_file``: a ``.bag``/``.mcap``/``.db3`` file, a ROS 2 bag folder or a
    zip of one, or a binary file object holding one of those files.
    """
    path, raw, source = _source(path_or_file)
    with _open(path, raw, source) as reader:
        return _pose_topics(reader)


def _source(path_or_file) -> tuple[Path | None, bytes | None, str]:
    if hasattr(path_or_file, "read"):
        raw = path_or_file.read()
        return None, raw, str(getattr(path_or_file, "name", "<bag>"))
    if not isinstance(path_or_file, (str, Path)):
        raise ValueError(f"expected a path or a file object, got {type(path_or_file).__name__}")
    path = Path(path_or_file)
    if not path.exists():
        raise ValueError(f"{path}: no such file or folder")
    return path, None, str(path)


def _describe(topics: list[PoseTopic]) -> str:
    if not topics:
        return "the bag has no pose topics (types: " + ", ".join(
            t.split("/")[-1] for t in POSE_MESSAGE_TYPES) + ")"
    return "pose topics: " + "; ".join(f"{t.topic} ({t.msgtype.replace('/msg/', '/')}, "
                                       f"{t.message_count} messages)" for t in topics)


def _frame(name: str) -> str:
    return str(name).lstrip("/")


def load_bag(path: Path | None, raw: bytes | None, source: str, name: str,
             topic: str | None = None, parent_frame: str | None = None,
             child_frame: str | None = None) -> PoseData:
    """Poses of one topic of a bag (see the module text); errors list the pose topics."""
    with _open(path, raw, source) as reader:
        topics = _pose_topics(reader)
        if topic is None:
            candidates = [t for t in topics if t.message_count > 0] or topics
            if len(candidates) != 1:
                why = "several pose topics" if candidates else "no pose topic"
                raise ValueError(f"{source}: {why}; choose one with topic= (--topic): "
                                 f"{_describe(topics)}")
            chosen = candidates[0]
        else:
            match = [t for t in topics if t.topic == topic]
            if not match:
                raise ValueError(f"{source}: no pose topic {topic!r}; {_describe(topics)}")
            chosen = match[0]
        connections = [c for c in reader.connections if c.topic == chosen.topic]
        rows = None
        if chosen.msgtype in _FIXED_TAIL:
            raws = [data for _, _, data in reader.messages(connections=connections)]
            rows = _decode_fixed(raws, chosen.msgtype, ros2=bool(reader.is2))
        if rows is None:
            rows = _collect(reader, connections, chosen.msgtype)
    stamps, values, pairs = rows
    want = (None if parent_frame is None else _frame(parent_frame),
            None if child_frame is None else _frame(child_frame))
    keep = np.array([(want[0] is None or p == want[0]) and (want[1] is None or c == want[1])
                     for p, c in pairs], dtype=bool)
    seen = sorted(set(pairs))
    if not keep.any():
        raise ValueError(f"{source}: topic {chosen.topic!r} has no poses for "
                         f"{_pair_text(want)}; it has {_pairs_text(seen)}")
    chosen_pairs = sorted({pair for pair, k in zip(pairs, keep, strict=True) if k})
    if len(chosen_pairs) > 1:
        raise ValueError(f"{source}: topic {chosen.topic!r} carries several frame pairs "
                         f"({_pairs_text(chosen_pairs)}); choose one with parent_frame= and "
                         f"child_frame= (--parent-frame, --child-frame)")
    stamps, values = stamps[keep], values[keep]
    if not len(stamps):
        raise ValueError(f"{source}: topic {chosen.topic!r} has no messages")
    time, origin = to_relative_seconds(stamps, "ns", "header.stamp", source)
    label = name or chosen.topic.strip("/").replace("/", "_")
    return PoseData.create(time=time, positions=values[:, :3], quaternions=values[:, 3:],
                           time_origin=origin, name=label,
                           source=f"{source}, topic {chosen.topic}",
                           row_label=lambda i: f"message {i}", copy=False)


def _pair_text(pair: tuple[str | None, str | None]) -> str:
    parent, child = pair
    return f"parent frame {parent or '*'!r} and child frame {child or '*'!r}"


def _pairs_text(pairs: list[tuple[str, str]]) -> str:
    shown = ", ".join(f"{p or '?'} -> {c or '?'}" for p, c in pairs[:20])
    return shown + (f" ... ({len(pairs)} pairs)" if len(pairs) > 20 else "")


def _collect(reader, connections, msgtype: str):
    """Stamps (int64 ns), values (n, 7: x y z qw qx qy qz) and frame pairs of the messages."""
    stamps: list[int] = []
    values: list[tuple[float, ...]] = []
    pairs: list[tuple[str, str]] = []

    def add(header: Any, pose_position: Any, pose_orientation: Any, child: str) -> None:
        stamps.append(int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec))
        p, q = pose_position, pose_orientation
        values.append((p.x, p.y, p.z, q.w, q.x, q.y, q.z))
        pairs.append((_frame(header.frame_id), child))

    from rosbags.highlevel import AnyReaderError

    for connection, _, data in reader.messages(connections=connections):
        try:
            msg = reader.deserialize(data, connection.msgtype)
        except (AnyReaderError, ValueError, IndexError, KeyError) as exc:
            raise ValueError(f"{connection.topic}: message {len(stamps)} cannot be decoded "
                             f"({exc})") from None
        if msgtype == "geometry_msgs/msg/PoseStamped":
            add(msg.header, msg.pose.position, msg.pose.orientation, "")
        elif msgtype in ("geometry_msgs/msg/PoseWithCovarianceStamped",):
            add(msg.header, msg.pose.pose.position, msg.pose.pose.orientation, "")
        elif msgtype == "nav_msgs/msg/Odometry":
            add(msg.header, msg.pose.pose.position, msg.pose.pose.orientation,
                _frame(msg.child_frame_id))
        elif msgtype == "geometry_msgs/msg/TransformStamped":
            add(msg.header, msg.transform.translation, msg.transform.rotation,
                _frame(msg.child_frame_id))
        else:  # tf2_msgs/msg/TFMessage
            for tf in msg.transforms:
                add(tf.header, tf.transform.translation, tf.transform.rotation,
                    _frame(tf.child_frame_id))
    return (np.array(stamps, dtype=np.int64), np.array(values, dtype=np.float64).reshape(-1, 7),
            pairs)


#: Types whose pose is at a fixed distance from the end of the serialised message
#: (everything after it is float64): (start, stop) of the 7 pose doubles counted
#: from the end, and whether a child_frame_id string follows the header.
_FIXED_TAIL = {"geometry_msgs/msg/PoseStamped": (56, 0, False),
               "geometry_msgs/msg/PoseWithCovarianceStamped": (344, 288, False),
               "nav_msgs/msg/Odometry": (680, 624, True),
               "geometry_msgs/msg/TransformStamped": (56, 0, True)}


def _decode_fixed(raws: list, msgtype: str, ros2: bool):
    """Decode the messages of a fixed-tail type with numpy (no per-message deserialisation).

    Both ROS 1 and little-endian CDR put the header stamp at bytes 4-12 and the
    frame id's length at 12. Returns ``None`` (the caller then deserialises each
    message) for big-endian CDR or any message whose layout does not add up.
    """
    n = len(raws)
    if n == 0:
        return None
    lens = np.fromiter((len(r) for r in raws), dtype=np.int64, count=n)
    if lens.min() < 16:
        return None
    buf = np.frombuffer(b"".join(raws), dtype=np.uint8)
    starts = np.concatenate([[0], np.cumsum(lens)[:-1]])
    if ros2 and not (np.all(buf[starts] == 0) and np.all(buf[starts + 1] == 1)):
        return None  # not CDR little endian

    def u32(offsets):
        return buf[offsets[:, None] + np.arange(4)].copy().view("<u4")[:, 0].astype(np.int64)

    sec = u32(starts + 4)
    if ros2:
        sec = sec.astype(np.uint32).view(np.int32).astype(np.int64)  # builtin_interfaces: int32
    nsec = u32(starts + 8)
    flen = u32(starts + 12)
    head, tail, has_child = _FIXED_TAIL[msgtype]
    end = 16 + flen
    child_pos = end
    if ros2:  # CDR aligns the next uint32 to 4 bytes counted after the 4-byte encapsulation
        child_pos = 4 + -(-(end - 4) // 4) * 4
    clen = np.zeros(n, dtype=np.int64)
    if has_child:
        if np.any(child_pos + 4 > lens):
            return None
        clen = u32(starts + child_pos)
        end = child_pos + 4 + clen
    if np.any(end + head > lens) or np.any(nsec >= 1_000_000_000):
        return None
    offsets = starts + lens - head
    values = buf[offsets[:, None] + np.arange(56)].copy().view("<f8")  # x y z, qx qy qz qw
    values = values[:, [0, 1, 2, 6, 3, 4, 5]]
    stamps = sec * 1_000_000_000 + nsec
    frames = _strings(buf, starts + 16, flen, ros2)
    children = _strings(buf, starts + child_pos, clen, ros2, skip=4) if has_child \
        else [""] * n
    return stamps, values, list(zip(frames, children, strict=True))


def _strings(buf: np.ndarray, offsets: np.ndarray, lengths: np.ndarray, ros2: bool,
             skip: int = 0) -> list[str]:
    """The strings at ``offsets + skip`` of the given lengths, decoded once per distinct value
    (frame ids repeat: a topic usually has one or two)."""
    out = np.empty(len(offsets), dtype=object)
    for length in np.unique(lengths).tolist():
        rows = np.flatnonzero(lengths == length)
        if length == 0:
            out[rows] = ""
            continue
        block = buf[(offsets[rows] + skip)[:, None] + np.arange(length)]
        if (block == block[0]).all():  # the usual case: one frame id
            unique, inverse = block[:1], np.zeros(len(rows), dtype=np.intp)
        else:
            keys = np.ascontiguousarray(block).view(f"V{length}")[:, 0]
            unique_keys, inverse = np.unique(keys, return_inverse=True)
            unique = unique_keys.view(np.uint8).reshape(-1, length)
        text = [_frame(bytes(u).rstrip(b"\x00").decode("utf-8", "replace") if ros2
                       else bytes(u).decode("utf-8", "replace")) for u in unique]
        out[rows] = np.array(text, dtype=object)[inverse.reshape(-1)]
    return out.tolist()
