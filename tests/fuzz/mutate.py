"""Deterministic mutations of file contents: bytes, text tokens, JSON trees, XML attributes.

Each mutator takes ``(data, rng)`` and returns new data; :func:`mutate_bytes` and
friends pick one (or a few) by the seeded ``numpy.random.Generator``, so a case is
reproduced by its seed alone.
"""

from __future__ import annotations

import copy
import re
from typing import Any

import numpy as np

#: Replacement values for a number in a text file or a JSON document.
HUGE_TOKENS = ["1e309", "-1e309", "1e308", "-1.7976931348623157e308", "1e-320", "nan", "NaN",
               "inf", "-inf", "Infinity", "", " ", "abc", "0x1F", "1_000", "1e", "--1", "+",
               "1" * 400, "9" * 5000, "1e99999", "٣", "１", "1,5", "\x00", "🙂", "\u202e1",
               "true", "null", "[]", "{}", "-0", "1e154", "3e160", "1e-12", "1e12"]

#: Byte strings to splice into a file.
SPLICES = [b"\x00", b"\xff\xfe", b"\xef\xbb\xbf", b"\r", b"\r\n", b"\n\n", b",", b"\t", b" ",
           b"#", b'"', b"'", b"\xc3\xa9", b"\xed\xa0\x80", b"\xe2\x80\xae", b"%s%n",
           b"x" * 140_000, b"\n" + b"1," * 40 + b"\n", b"\\", b"<", b"]]>", b"&amp;"]

_NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def truncate(data: bytes, rng: np.random.Generator) -> bytes:
    return data[: int(rng.integers(0, max(len(data), 1)))]


def flip_bytes(data: bytes, rng: np.random.Generator) -> bytes:
    if not data:
        return b"\xff"
    buf = bytearray(data)
    for _ in range(int(rng.integers(1, 9))):
        i = int(rng.integers(len(buf)))
        buf[i] ^= 1 << int(rng.integers(8))
    return bytes(buf)


def random_bytes(data: bytes, rng: np.random.Generator) -> bytes:
    if not data:
        return bytes(rng.integers(0, 256, 16, dtype=np.uint8))
    buf = bytearray(data)
    i = int(rng.integers(len(buf)))
    n = int(rng.integers(1, 64))
    buf[i:i + n] = bytes(rng.integers(0, 256, n, dtype=np.uint8))
    return bytes(buf)


def splice(data: bytes, rng: np.random.Generator) -> bytes:
    i = int(rng.integers(0, len(data) + 1))
    return data[:i] + SPLICES[int(rng.integers(len(SPLICES)))] + data[i:]


def replace_number(data: bytes, rng: np.random.Generator) -> bytes:
    found = list(_NUMBER.finditer(data))
    if not found:
        return splice(data, rng)
    out = data
    for _ in range(int(rng.integers(1, 4))):
        found = list(_NUMBER.finditer(out))
        m = found[int(rng.integers(len(found)))]
        token = HUGE_TOKENS[int(rng.integers(len(HUGE_TOKENS)))].encode("utf-8")
        out = out[: m.start()] + token + out[m.end():]
    return out


def drop_line(data: bytes, rng: np.random.Generator) -> bytes:
    lines = data.split(b"\n")
    if len(lines) > 1:
        del lines[int(rng.integers(len(lines)))]
    return b"\n".join(lines)


def duplicate_line(data: bytes, rng: np.random.Generator) -> bytes:
    lines = data.split(b"\n")
    i = int(rng.integers(len(lines)))
    lines.insert(i, lines[i])
    return b"\n".join(lines)


def shuffle_fields(data: bytes, rng: np.random.Generator) -> bytes:
    lines = data.split(b"\n")
    i = int(rng.integers(len(lines)))
    sep = b"," if b"," in lines[i] else b" "
    fields = lines[i].split(sep)
    rng.shuffle(fields)
    cut = int(rng.integers(0, len(fields) + 1))
    lines[i] = sep.join(fields[:cut] if rng.random() < 0.3 else fields)
    return b"\n".join(lines)


def empty(data: bytes, rng: np.random.Generator) -> bytes:
    return [b"", b"\n", b" ", b"\xef\xbb\xbf", b"\x00" * 10][int(rng.integers(5))]


def first_line_only(data: bytes, rng: np.random.Generator) -> bytes:
    return data.split(b"\n")[0] + b"\n"


def crlf(data: bytes, rng: np.random.Generator) -> bytes:
    return data.replace(b"\n", b"\r\n")


BYTE_MUTATORS = [truncate, flip_bytes, random_bytes, splice, replace_number, replace_number,
                 drop_line, duplicate_line, shuffle_fields, empty, first_line_only, crlf]
#: Mutators that keep a binary container (zip) meaningful rarely; used for NPZ bytes.
BINARY_MUTATORS = [truncate, flip_bytes, random_bytes, splice, empty]


def mutate_bytes(data: bytes, rng: np.random.Generator, mutators=BYTE_MUTATORS) -> bytes:
    for _ in range(int(rng.integers(1, 3))):
        data = mutators[int(rng.integers(len(mutators)))](data, rng)
    return data


# --------------------------------------------------------------------- JSON trees
WEIRD_VALUES: list[Any] = [None, True, False, 0, -1, 1, 2, 10**30, 10**400, -(10**400), 1e308,
                           -1e308, 1e-320, 0.5, "", "a", "full", "quaternion", [], [[]], [None],
                           {}, {"a": 1}, [1, 2, 3], [[1, 0], [0, 1]], "NaN", float("nan"),
                           float("inf"), [float("nan")], "\udcff"[:0] + "é", [[[[[[1]]]]]]]


def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list) and node:
        for i in sorted({0, len(node) - 1}):
            out += _paths(node[i], (*prefix, i))
    return out


def _set(root: Any, path: tuple, value: Any) -> Any:
    if not path:
        return value
    parent = root
    for key in path[:-1]:
        parent = parent[key]
    parent[path[-1]] = value
    return root


def mutate_json(doc: Any, rng: np.random.Generator) -> Any:
    """A deep copy of ``doc`` with one to three nodes replaced, deleted or scaled."""
    doc = copy.deepcopy(doc)
    for _ in range(int(rng.integers(1, 4))):
        paths = _paths(doc)[1:]
        if not paths:
            break
        path = paths[int(rng.integers(len(paths)))]
        action = int(rng.integers(6))
        parent = doc
        for key in path[:-1]:
            parent = parent[key]
        if action == 0 and isinstance(parent, dict):
            del parent[path[-1]]
        elif action == 1:  # scale numbers below this node
            factor = [1e300, -1.0, 0.0, 1e-300, 1e160, -1e160][int(rng.integers(6))]
            parent[path[-1]] = _scale(parent[path[-1]], factor)
        elif action == 2 and isinstance(parent[path[-1]], list) and parent[path[-1]]:
            parent[path[-1]] = parent[path[-1]][:-1]  # drop an element: wrong shape
        else:
            _set(doc, path, copy.deepcopy(WEIRD_VALUES[int(rng.integers(len(WEIRD_VALUES)))]))
    return doc


def _scale(node: Any, factor: float) -> Any:
    if isinstance(node, bool):
        return node
    if isinstance(node, (int, float)):
        return node * factor
    if isinstance(node, list):
        return [_scale(v, factor) for v in node]
    if isinstance(node, dict):
        return {k: _scale(v, factor) for k, v in node.items()}
    return node


def deep_nesting(depth: int, kind: str = "list") -> str:
    return ("[" * depth + "]" * depth) if kind == "list" else ('{"a":' * depth + "1" +
                                                                 "}" * depth)


# ---------------------------------------------------------------------- XML (URDF)
URDF_VALUES = ["nan", "inf", "-inf", "1e308", "-1e308", "1e309", "", "a", "0 0", "1 0 0 0",
               "0 0 0", "1e-320 0 0", "nan 0 0", "0 0 inf", "1e308 1e308 1e308",
               "prismatic", "continuous", "fixed", "revolute", "floating", "planar", "spherical",
               "screw", "panda_link0", "panda_link1", "panda_link8", "panda_joint1",
               "panda_joint8", "-1", "0", "1e12", "é", "\u202e", "1 2 3 4 5 6"]

_ATTRIBUTE = re.compile(rb'(\s[a-z_]+=")([^"]*)(")')


def mutate_urdf(data: bytes, rng: np.random.Generator) -> bytes:
    """Replace one to three XML attribute values, delete or duplicate an element line,
    or fall back to a byte mutation."""
    out = data
    choice = rng.random()
    if choice < 0.7:
        for _ in range(int(rng.integers(1, 4))):
            found = list(_ATTRIBUTE.finditer(out))
            joints = [m for m in found if _in_joint(out, m.start())]
            if joints and rng.random() < 0.85:  # kinematics live in the joints
                found = joints
            m = found[int(rng.integers(len(found)))]
            value = URDF_VALUES[int(rng.integers(len(URDF_VALUES)))].encode("utf-8")
            out = out[: m.start(2)] + value + out[m.end(2):]
        return out
    if choice < 0.85:
        return [drop_line, duplicate_line][int(rng.integers(2))](out, rng)
    return mutate_bytes(out, rng, [truncate, flip_bytes, splice, random_bytes])


def _in_joint(data: bytes, pos: int) -> bool:
    """Whether byte ``pos`` lies inside a ``<joint ...> ... </joint>`` element."""
    start = data.rfind(b"<joint", 0, pos)
    return start >= 0 and data.rfind(b"</joint>", 0, pos) < start
