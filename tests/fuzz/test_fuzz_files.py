"""Mutated pose files (CSV, TUM, NPZ), model files (JSON) and URDFs.

Each case writes one mutated file, loads it with the public loader and, when the
loader accepts it, uses the result (to_array, scoring, sampling, regression, FK):
the outcome must be a clean error naming the file or finite output.
"""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
import pytest
from fuzzlib import case_params, classify
from mutate import BINARY_MUTATORS, deep_nesting, mutate_bytes, mutate_json, mutate_urdf

import qgmm
from qgmm import QGMM, Space
from qgmm.assets import default_robot
from qgmm.data import PoseData, load_poses, save_poses
from qgmm.robot import Robot

N_ROWS = 12

# Seeds still failing for a fix owned elsewhere: {seed: reason}, xfail(strict=True).
# (The issue-13 classes themselves are fixed; these are further long-form finds.)
PENDING_CSV: dict[int, str] = {}
PENDING_TUM: dict[int, str] = {}
PENDING_URDF: dict[int, str] = {}
PENDING_NPZ_ARRAYS: dict[int, str] = {}


def _poses(n=N_ROWS, seed=0) -> PoseData:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return PoseData(positions=rng.normal(size=(n, 3)), quaternions=q,
                    time=np.arange(n) * 0.1, demo=np.repeat([0, 1], [n // 2, n - n // 2]))


@pytest.fixture(scope="module")
def base_files(tmp_path_factory) -> dict[str, bytes]:
    folder = tmp_path_factory.mktemp("base")
    out = {}
    data = _poses()
    for ext in ("csv", "npz"):
        save_poses(folder / f"p.{ext}", data)
        out[ext] = (folder / f"p.{ext}").read_bytes()
    tum = PoseData(positions=data.positions, quaternions=data.quaternions, time=data.time)
    save_poses(folder / "p.tum", tum)
    out["tum"] = (folder / "p.tum").read_bytes()
    return out


@pytest.fixture(scope="module")
def base_model() -> dict:
    space = Space(position=3, orientation="quaternion")
    data = _poses(60, 3)
    X = data.to_array(space)
    X[:30, :3] += 3.0
    model = QGMM(space, 2, random_state=0).fit(X)
    buf = io.StringIO()
    model.save(buf)
    return json.loads(buf.getvalue())


def _use_poses(data: PoseData) -> None:
    X = data.to_array(data.space())
    assert X.shape[0] == len(data) >= 1
    assert np.all(np.isfinite(X))


def _load_and_use(path, fmt=None):
    data = load_poses(path, format=fmt)
    _use_poses(data)
    return data


# ----------------------------------------------------------------- pose files
@pytest.mark.parametrize("seed", case_params(70, 700, pending=PENDING_CSV))
def test_csv_mutations(seed, base_files, tmp_path):
    rng = np.random.default_rng([1, seed])
    path = tmp_path / f"case{seed}.csv"
    path.write_bytes(mutate_bytes(base_files["csv"], rng))
    classify(lambda: _load_and_use(path), [path.name], what=f"csv seed {seed}")


@pytest.mark.parametrize("seed", case_params(45, 450, pending=PENDING_TUM))
def test_tum_mutations(seed, base_files, tmp_path):
    rng = np.random.default_rng([2, seed])
    path = tmp_path / f"case{seed}.tum"
    path.write_bytes(mutate_bytes(base_files["tum"], rng))
    classify(lambda: _load_and_use(path), [path.name], what=f"tum seed {seed}")


@pytest.mark.parametrize("seed", case_params(35, 350))
def test_npz_byte_mutations(seed, base_files, tmp_path):
    rng = np.random.default_rng([3, seed])
    path = tmp_path / f"case{seed}.npz"
    path.write_bytes(mutate_bytes(base_files["npz"], rng, BINARY_MUTATORS))
    classify(lambda: _load_and_use(path), [path.name], what=f"npz seed {seed}")


_NPZ_VALUES = [np.zeros((0, 3)), np.zeros((0, 4)), np.full((12, 3), np.nan),
               np.full((12, 4), 1e308), np.full((12, 4), 1e160), np.zeros((12, 4)),
               np.ones((12, 5)), np.ones(12), np.array("text"), np.array(["a"] * 12),
               np.ones((12, 3), dtype=np.complex128), np.ones((12, 3), dtype=np.int8),
               np.ones((12, 4), dtype=bool), np.full((12, 3), np.inf), np.ones((3, 3)),
               np.arange(12, dtype=np.uint64) * 2**62, np.ones((12, 3, 1)), np.float16(1.0),
               np.full(12, -1), np.ones((12, 4)) * 1e-320]
_NPZ_KEYS = ["positions", "quaternions", "time", "demo", "joints", "name", "extra"]


@pytest.mark.parametrize("seed", case_params(35, 350, pending=PENDING_NPZ_ARRAYS))
def test_npz_array_mutations(seed, tmp_path):
    """Well-formed archives with badly shaped, typed or valued arrays."""
    rng = np.random.default_rng([4, seed])
    data = _poses()
    arrays = {"positions": data.positions, "quaternions": data.quaternions, "time": data.time,
              "demo": data.demo}
    for _ in range(int(rng.integers(1, 4))):
        key = _NPZ_KEYS[int(rng.integers(len(_NPZ_KEYS)))]
        if rng.random() < 0.2:
            arrays.pop(key, None)
        else:
            arrays[key] = _NPZ_VALUES[int(rng.integers(len(_NPZ_VALUES)))]
    path = tmp_path / f"case{seed}.npz"
    np.savez(path, **arrays)
    classify(lambda: _load_and_use(path), [path.name], what=f"npz arrays seed {seed}")


def test_npz_object_array_is_never_unpickled(tmp_path):
    """An object array (a pickle) must be refused, never run."""
    path = tmp_path / "pickle.npz"
    marker = tmp_path / "ran"
    payload = np.array([_Boom(str(marker))], dtype=object)
    np.savez(path, positions=payload, quaternions=payload)
    classify(lambda: load_poses(path), [path.name], what="pickle npz")
    assert not marker.exists()


class _Boom:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


@pytest.mark.parametrize("fmt", ["csv", "tum", "npz"])
@pytest.mark.parametrize("content", [b"", b"\n", b"\xef\xbb\xbf", b"\x00" * 64,
                                     b"PK\x03\x04" + b"\x00" * 40, "é,ü\n1,2\n".encode("latin-1")])
def test_degenerate_contents(fmt, content, tmp_path):
    path = tmp_path / f"tiny.{fmt}"
    path.write_bytes(content)
    # empty, BOM-only, NUL, a truncated zip and latin-1 text: no poses in any format
    assert classify(lambda: _load_and_use(path), [path.name],
                    what=f"{fmt} {content[:8]!r}") == "error"


def test_zip_bomb_like_npz_is_bounded(tmp_path):
    """A small archive whose member claims a huge size: an error, not a MemoryError."""
    path = tmp_path / "bomb.npz"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        header = b"\x93NUMPY\x01\x00v\x00{'descr': '<f8', 'fortran_order': False, 'shape': " \
                 b"(1000000000000, 3), }"
        header = header.ljust(128 - 1) + b"\n"
        zf.writestr("positions.npy", header + b"\x00" * 1000)
    assert classify(lambda: _load_and_use(path), [path.name], what="npz huge shape") == "error"


# ---------------------------------------------------------------- model files
def _use_model(model: QGMM) -> tuple:
    space = model.space
    rng = np.random.default_rng(0)
    X, labels = model.sample(5, random_state=0)
    scores = model.score_samples(X)
    proba = model.predict_proba(X)
    assert np.allclose(proba.sum(axis=1), 1.0)
    out = [X, scores, proba]
    if "position" in space.names and len(space.names) > 1:
        others = [n for n in space.names if n != "position"]
        out.append(model.regress({"position": rng.normal(size=(3, 3))}, others))
    return tuple(out)


@pytest.mark.parametrize("seed", case_params(70, 700))
def test_model_json_mutations(seed, base_model, tmp_path):
    rng = np.random.default_rng([5, seed])
    path = tmp_path / f"case{seed}.json"
    if seed % 4 == 3:  # byte-level damage of the written text
        text = json.dumps(base_model, indent=1).encode("utf-8")
        path.write_bytes(mutate_bytes(text, rng))
    else:
        doc = mutate_json(base_model, rng)
        path.write_text(json.dumps(doc, allow_nan=True), encoding="utf-8")
    classify(lambda: _use_model(qgmm.load(path)), [path.name], what=f"model seed {seed}")


@pytest.mark.parametrize("text", [deep_nesting(100_000), deep_nesting(100_000, "dict"),
                                  "1" * 5000, '{"format": "qgmm-model", "version": ' + "9" * 5000
                                  + "}", "\ufeff{}", '"qgmm-model"', "[]", "null", "NaN"])
def test_model_json_pathological_documents(text, tmp_path):
    path = tmp_path / "odd.json"
    path.write_text(text, encoding="utf-8")
    # none of them is a model document
    assert classify(lambda: qgmm.load(path), [path.name], what=f"model {text[:20]!r}") == "error"


@pytest.mark.parametrize("raw", [b"\xff\xfe\x00{", b"{\"format\": \"\xe9\"}", b"\x80" * 10])
def test_model_non_utf8(raw, tmp_path):
    path = tmp_path / "latin.json"
    path.write_bytes(raw)
    classify(lambda: qgmm.load(path), [path.name], what=f"model bytes {raw!r}")
    classify(lambda: qgmm.load(raw), ["<bytes>"], what=f"model bytes {raw!r}")


# ---------------------------------------------------------------------- URDFs
@pytest.fixture(scope="module")
def panda_urdf() -> bytes:
    return default_robot().read_bytes()


def _use_robot(path) -> tuple:
    robot = Robot.from_urdf(path, load_meshes=False)
    q = robot.random_configurations(4, rng=0)
    out = [robot.fk(q)]
    out.append(robot.sample_reachable(8, rng=0))
    return tuple(out)


@pytest.mark.parametrize("seed", case_params(40, 400, pending=PENDING_URDF))
def test_urdf_mutations(seed, panda_urdf, tmp_path):
    rng = np.random.default_rng([6, seed])
    path = tmp_path / f"case{seed}.urdf"
    path.write_bytes(mutate_urdf(panda_urdf, rng))
    classify(lambda: _use_robot(path), [path.name], what=f"urdf seed {seed}", timeout=10)
