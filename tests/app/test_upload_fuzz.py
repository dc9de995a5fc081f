"""Malformed uploads of every kind through the app's upload handling, without a browser.

Each case feeds one damaged upload (pose CSV, TUM, NPZ, model JSON, URDF, robot zip) to
the running app exactly as the upload buttons do (``App.upload_data`` and
``ExportTab.open_model``) and checks the promise: a "Could not ..." notification naming
the file, and the data and the model kept as they were. A damaged file the loaders
accept anyway must give finite data (then the app is put back on the original data).
Uses the fuzz suite's mutators (tests/fuzz/mutate.py) with fixed seeds.
"""

from __future__ import annotations

import importlib.util
import io
import json
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import qgmm
from app import create_app
from app.sources import SYNTHETIC_NAME
from app.tabs import ExportTab
from qgmm.assets import default_robot
from qgmm.data import PoseData, save_poses

_spec = importlib.util.spec_from_file_location(
    "qgmm_fuzz_mutate", Path(__file__).resolve().parents[1] / "fuzz" / "mutate.py")
mutate = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("qgmm_fuzz_mutate", mutate)
_spec.loader.exec_module(mutate)

N_RANDOM = 4  # random mutations per kind, on top of the fixed malformed files


@pytest.fixture(scope="module")
def running():
    server, app = create_app(port=0, n_components=2)
    app.start(choice=SYNTHETIC_NAME)
    assert app.worker.idle(60)
    yield app
    app.close()
    server.stop()


@pytest.fixture(scope="module")
def originals(tmp_path_factory) -> dict[str, bytes]:
    folder = tmp_path_factory.mktemp("uploads")
    rng = np.random.default_rng(0)
    n = 30
    data = PoseData(positions=rng.normal(size=(n, 3)), quaternions=qgmm.quaternion.random(n, rng),
                    time=np.arange(n) * 0.1)
    out = {}
    for ext in ("csv", "tum", "npz"):
        save_poses(folder / f"p.{ext}", data)
        out[ext] = (folder / f"p.{ext}").read_bytes()
    out["urdf"] = default_robot().read_bytes()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("bot/robot.urdf", out["urdf"])
    out["zip"] = buf.getvalue()
    return out


def _zip(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, content in members.items():
            zf.writestr(name, content)
    return buf.getvalue()


FIXED = {
    "csv": [b"", b"x,y,z,qw,qx,qy,qz\n", b"x,y,z\n1,2,nan\n", b"\xff\xfe\x00garbage",
            b"qw,qx,qy,qz\n0,0,0,0\n", b"x,y,z\n" + b"1" * 200_000 + b",2,3\nx,1,2\n"],
    "tum": [b"1 2 3\n", b"0 0 0 0 0 0 0 inf\n", b"a b c d e f g h\n"],
    "npz": [b"PK\x03\x04broken", b"\x93NUMPY garbage", _zip({"positions.npy": b"junk"})],
    "urdf": [b"<robot name='r'>", b"<robot name='r'></robot>",
             b"<robot name='r'><link name='a'/><joint name='j' type='hinge'><parent link='a'/>"
             b"<child link='b'/></joint><link name='b'/></robot>"],
    "zip": [b"PK\x05\x06" + b"\x00" * 18, _zip({"readme.txt": b"no robot here"}),
            _zip({"a.urdf": b"<robot name='x'>", "b.urdf": b"<robot name='y'/>"}),
            _zip({"../../escape.urdf": b"<robot name='r'><link name='a'/></robot>"})],
}


def _cases():
    out = []
    for kind, contents in FIXED.items():
        out += [pytest.param(kind, i, id=f"{kind}-fixed{i}") for i in range(len(contents))]
        out += [pytest.param(kind, 100 + s, id=f"{kind}-random{s}") for s in range(N_RANDOM)]
    return out


def _content(kind: str, case: int, originals) -> bytes:
    if case < 100:
        return FIXED[kind][case]
    rng = np.random.default_rng([9, case, len(kind)])
    if kind == "urdf":
        return mutate.mutate_urdf(originals["urdf"], rng)
    if kind in ("npz", "zip"):
        return mutate.mutate_bytes(originals[kind], rng, mutate.BINARY_MUTATORS)
    return mutate.mutate_bytes(originals[kind], rng)


def _check_outcome(app, before, name, title):
    data, model, n_messages = before
    assert app.worker.idle(60), f"{name}: the app did not finish handling the upload"
    if app.state.data is data and app.state.model is model:
        new = app.state.messages[n_messages:]
        assert new, f"{name}: rejected without a notification"
        got_title, body = new[-1]
        assert got_title == title, (got_title, body)
        assert name in body, f"notification does not name {name}: {body}"
        return "error"
    # accepted: finite data and model, then back to the original data for the next case
    d = app.state.data
    for arr in (d.positions, d.quaternions):
        assert arr is None or np.all(np.isfinite(arr))
    m = app.state.model
    assert m is None or (np.all(np.isfinite(m.means_)) and np.all(np.isfinite(m.covariances_)))
    app.choose(SYNTHETIC_NAME)
    assert app.worker.idle(60)
    return "accepted"


@pytest.mark.parametrize("kind,case", _cases())
def test_malformed_upload_keeps_data_and_model(running, originals, kind, case, tmp_path):
    app = running
    content = _content(kind, case, originals)
    name = f"upload{case}.{kind}"
    before = (app.state.data, app.state.model, len(app.state.messages))
    escape = Path(app.upload_dir).parent.parent / "escape.urdf" if app.upload_dir else None
    app.upload_data(name, content)
    outcome = _check_outcome(app, before, name, "Could not load data")
    if case < 100:
        assert outcome == "error", f"{name}: a malformed upload was accepted"
    if escape is not None:
        assert not escape.exists(), "a zip member escaped the upload folder"


MODEL_FIXED = [b"", b"{not json", b"\xff\xfe", b"[" * 50_000, b'{"format": "qgmm-model"}',
               b"null", b'{"format": "qgmm-model", "version": 1e400}']


@pytest.mark.parametrize("case", list(range(len(MODEL_FIXED))) + [100 + s for s in range(6)])
def test_malformed_model_import_keeps_the_model(running, case):
    app = running
    name = f"model{case}.json"
    if case < 100:
        content = MODEL_FIXED[case]
    else:
        rng = np.random.default_rng([10, case])
        exported = json.loads(app.tab(ExportTab).model_file()[1])
        content = json.dumps(mutate.mutate_json(exported, rng)).encode()
    before = (app.state.data, app.state.model, len(app.state.messages))
    app.tab(ExportTab).open_model(name, content)
    assert app.worker.idle(60)
    if app.state.model is before[1]:
        new = app.state.messages[before[2]:]
        assert new and name in new[-1][1], new
        assert app.state.data is before[0]
        if case < 100:
            assert new[-1][0] == "Could not import model", new
    else:  # a mutation that is still a valid model: finite, then restore
        m = app.state.model
        assert np.all(np.isfinite(m.means_)) and np.all(np.isfinite(m.covariances_))
        app.choose(SYNTHETIC_NAME)
        assert app.worker.idle(60)
