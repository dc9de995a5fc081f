"""Regression tests for the data failure classes of issue 13, one test per class: every bad
input is a ValueError naming the file (or argument), deterministically."""

import io
import os
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from qgmm import quaternion as Q
from qgmm.data import PoseData, load_poses, save_poses


def good_npz(tmp_path, n=20, name="good.npz"):
    rng = np.random.default_rng(0)
    data = PoseData(rng.normal(size=(n, 3)), Q.random(n, rng), time=np.arange(n) * 0.1)
    path = tmp_path / name
    save_poses(path, data)
    return path, data


def damaged_variants(raw: bytes):
    """Deterministic damage: truncations, flipped bytes in the compressed data, in the
    headers and in the central directory."""
    out = {"truncated_half": raw[: len(raw) // 2], "truncated_tail": raw[:-30],
           "empty": b"", "zip_magic_only": b"PK\x03\x04"}
    rng = np.random.default_rng(1)
    for i in range(40):
        b = bytearray(raw)
        for pos in rng.integers(0, len(b), size=1 + i % 4):
            b[pos] ^= int(rng.integers(1, 256))
        out[f"flip{i}"] = bytes(b)
    return out


def test_damaged_npz_raises_value_error_naming_the_file(tmp_path):
    """zlib.error, NotImplementedError, RuntimeError, TokenError, MemoryError and
    AttributeError must not leak from the NPZ loader."""
    path, data = good_npz(tmp_path)
    for label, raw in damaged_variants(path.read_bytes()).items():
        bad = tmp_path / f"{label}.npz"
        bad.write_bytes(raw)
        try:
            back = load_poses(bad)
        except ValueError as exc:
            assert str(bad) in str(exc), (label, exc)
        else:  # a flip in an unused byte (e.g. a timestamp) may leave the data intact
            assert len(back) == len(data) and np.isfinite(back.positions).all(), label


def test_damaged_npz_error_does_not_depend_on_the_hash_seed(tmp_path):
    path, _ = good_npz(tmp_path)
    variants = damaged_variants(path.read_bytes())
    for label in ("truncated_half", "flip3", "flip7"):
        (tmp_path / f"{label}.npz").write_bytes(variants[label])
    code = ("import sys; from qgmm.data import load_poses\n"
            "for p in sys.argv[1:]:\n"
            "    try:\n        load_poses(p); print('ok')\n"
            "    except ValueError as e:\n        print(e)\n")
    outputs = set()
    for seed in ("0", "1", "12345"):
        env = dict(os.environ, PYTHONHASHSEED=seed)
        run = subprocess.run([sys.executable, "-c", code,
                              *(str(tmp_path / f"{x}.npz") for x in
                                ("truncated_half", "flip3", "flip7"))],
                             capture_output=True, text=True, env=env)
        assert run.returncode == 0, run.stderr
        outputs.add(run.stdout)
    assert len(outputs) == 1


def _npz_with_header(tmp_path, header: bytes, payload: bytes = b"", name="h.npz"):
    path = tmp_path / name
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("positions.npy", b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little")
                   + header + payload)
    return path


@pytest.mark.parametrize("header, pattern", [
    (b"{'descr': '<f8', 'fortran_order': False, 'shape': (10000000000, 3), }   \n",
     r"header claims 240000000000 bytes"),  # would be a MemoryError
    (b"{'descr': '<f8', 'fortran_order': False, 'shape': (3, 3), '\n", r"damaged"),  # TokenError
    (b"{'descr': 'O', 'fortran_order': False, 'shape': (3, 3), }     \n", r"damaged|dtype"),
    (b"{'descr': '<c16', 'fortran_order': False, 'shape': (2, 3), }  \n", r"expected numbers"),
    (b"{'descr': '<f8', 'fortran_order': False, 'shape': (2, 3, 1), }\n", r"shape \(N, k\)"),
])
def test_npz_headers_are_checked_before_reading_data(tmp_path, header, pattern):
    path = _npz_with_header(tmp_path, header, b"\x00" * 48)
    with pytest.raises(ValueError, match=pattern) as info:
        load_poses(path)
    assert str(path) in str(info.value)


def test_pickled_npz_arrays_are_refused_unopened(tmp_path):
    path = tmp_path / "pickle.npz"
    np.savez(path, positions=np.array([object(), 1], dtype=object))
    with pytest.raises(ValueError, match=r"array 'positions' has dtype object"):
        load_poses(path)


def test_encrypted_or_unsupported_zip_members(tmp_path):
    """zipfile raises RuntimeError (encrypted) / NotImplementedError (method): both named."""
    path, _ = good_npz(tmp_path)
    raw = bytearray(path.read_bytes())
    # set the 'encrypted' flag of every member (local and central headers)
    for sig, off in ((b"PK\x03\x04", 6), (b"PK\x01\x02", 8)):
        start = 0
        while (i := raw.find(sig, start)) >= 0:
            raw[i + off] |= 0x01
            start = i + 4
    (tmp_path / "enc.npz").write_bytes(bytes(raw))
    with pytest.raises(ValueError, match=r"enc.npz: .*(damaged|not a readable)"):
        load_poses(tmp_path / "enc.npz")
    raw = bytearray(path.read_bytes())
    for sig, off in ((b"PK\x03\x04", 8), (b"PK\x01\x02", 10)):
        start = 0
        while (i := raw.find(sig, start)) >= 0:
            raw[i + off] = 99  # compression method 99 (AES): not supported
            start = i + 4
    (tmp_path / "method.npz").write_bytes(bytes(raw))
    with pytest.raises(ValueError, match=r"method.npz: .*(damaged|not a readable)"):
        load_poses(tmp_path / "method.npz")


def test_zero_row_npz_is_an_error_like_an_empty_csv(tmp_path):
    np.savez(tmp_path / "empty.npz", positions=np.zeros((0, 3)), quaternions=np.zeros((0, 4)))
    with pytest.raises(ValueError, match=r"empty.npz: no rows"):
        load_poses(tmp_path / "empty.npz")
    (tmp_path / "empty.csv").write_text("x,y,z\n")
    with pytest.raises(ValueError, match=r"empty.csv: no data rows"):
        load_poses(tmp_path / "empty.csv")


def test_csv_cell_longer_than_the_csv_field_limit(tmp_path):
    """A cell over 131072 characters made csv.reader raise _csv.Error."""
    long = "7" * 200_000
    for text, message in [
        (f"x,y,z\n1,2,3\n4,{long},6\n", "line 3: column 'y' is inf"),  # a huge number
        (f"x,y,z\n1,2,3\n4,\"{long}a\",6\n", "line 3: cannot split into fields (field larger"),
        (f"x,y,\"{long}\"\n1,2,3\n", "line 1: cannot split into fields (field larger"),
    ]:
        path = tmp_path / "long.csv"
        path.write_text(text)
        with pytest.raises(ValueError) as info:
            load_poses(path)
        assert f"{path}, {message}" in str(info.value)


def test_quaternion_components_above_1e154_do_not_overflow_the_norm():
    q = np.array([[1e300, 0, 0, 0], [0, 3e200, -4e200, 0], [1e-300, 0, 1e-300, 0],
                  [5e-324, 0, 0, 0]])
    data = PoseData(quaternions=q)
    expected = np.array([[1, 0, 0, 0], [0, 0.6, -0.8, 0], [np.sqrt(0.5), 0, np.sqrt(0.5), 0],
                         [1, 0, 0, 0]])
    assert np.allclose(data.quaternions, expected, rtol=0, atol=1e-15)
    assert np.allclose(np.linalg.norm(data.quaternions, axis=1), 1, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="zero quaternion"):
        PoseData(quaternions=[[0.0, 0.0, 0.0, 0.0]])
    # unit quaternions are still kept bit for bit
    u = Q.random(100, 0)
    assert np.array_equal(PoseData(quaternions=u).quaternions, u)


def test_load_poses_argument_types():
    for bad in (None, 5, 3.5, ["a.csv"], object()):
        with pytest.raises(ValueError, match="expects a path or a binary file object"):
            load_poses(bad)
    with pytest.raises(ValueError, match="unknown pose format"):
        load_poses(io.BytesIO(b"x,y,z\n1,2,3\n"), format="xls")


def test_subset_index_holes():
    data = PoseData(quaternions=Q.random(5, 0))
    with pytest.raises(ValueError, match=r"index 1000000000 is out of range for 5 rows"):
        data.subset([10**9])
    with pytest.raises(ValueError, match=r"index -6 is out of range"):
        data.subset([-6])
    with pytest.raises(ValueError, match="no rows"):
        data.subset([])
    with pytest.raises(ValueError, match=r"1-D array of integers"):
        data.subset([0.5, 1.0])
    with pytest.raises(ValueError, match=r"boolean index has shape"):
        data.subset([True, False])
    assert len(data.subset([-1, 0])) == 2


def test_from_array_without_a_space():
    with pytest.raises(ValueError, match="space must be a qgmm.Space, got NoneType"):
        PoseData.from_array(np.zeros((3, 7)), None)


def test_save_poses_argument_types(tmp_path):
    with pytest.raises(ValueError, match="expects a PoseData"):
        save_poses(tmp_path / "a.csv", None)
    with pytest.raises(ValueError, match="expects a path"):
        save_poses(None, PoseData(quaternions=Q.random(2, 0)))
