"""Bundled assets: found, documented, packaged, regenerable, and what they claim to be."""

import glob
import importlib.util
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from qgmm import quaternion as Q
from qgmm.assets import (
    asset_path,
    asset_root,
    default_dataset,
    default_robot,
    list_datasets,
    list_robots,
)
from qgmm.data import load_poses
from qgmm.robot import Robot

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover  (Python 3.10: the test extra installs tomli, the same parser)
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent


def _make_datasets():
    spec = importlib.util.spec_from_file_location("make_datasets",
                                                  asset_root() / "make_datasets.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_lookup_and_listing():
    root = asset_root()
    assert (root / "README.md").is_file()
    assert asset_path("datasets/full_turn.csv") == root / "datasets" / "full_turn.csv"
    assert default_robot() == root / "robots" / "panda" / "panda.urdf"
    assert default_dataset() == root / "datasets" / "demos.csv"
    robots, datasets = list_robots(), list_datasets()
    assert set(robots.values()) == {default_robot()}
    assert {p.name for p in datasets.values()} == {"full_turn.csv", "demos.csv",
                                                   "panda_reachable.npz", "mug_grasps.csv",
                                                   "box_grasps.csv", "bottle_grasps.csv"}
    with pytest.raises(FileNotFoundError, match="no asset 'datasets/nope.csv'.*demos.csv"):
        asset_path("datasets/nope.csv")
    with pytest.raises(ValueError, match="relative"):
        asset_path("../pyproject.toml")


def test_environment_variable_points_elsewhere(tmp_path, monkeypatch):
    copy = tmp_path / "assets"
    shutil.copytree(asset_root(), copy)
    (copy / "datasets" / "extra.csv").write_text("x,y,z\n1,2,3\n")
    monkeypatch.setenv("QGMM_ASSETS", str(copy))
    assert asset_root() == copy
    assert "extra" in list_datasets()
    assert load_poses(asset_path("datasets/extra.csv")).positions.tolist() == [[1, 2, 3]]
    monkeypatch.setenv("QGMM_ASSETS", str(tmp_path / "typo"))
    with pytest.raises(FileNotFoundError, match="QGMM_ASSETS=.*typo.* is not a folder"):
        asset_root()


def test_unrelated_assets_folders_are_ignored(tmp_path, monkeypatch):
    import qgmm.assets as module

    fake = tmp_path / "assets"
    fake.mkdir()
    (fake / "README.md").write_text("someone else's assets")
    real = asset_root()
    monkeypatch.delenv("QGMM_ASSETS", raising=False)
    monkeypatch.setattr(module, "_candidates", lambda: [fake, real])
    assert module.asset_root() == real


def test_every_asset_is_packaged_and_documented():
    """pyproject's data-files globs cover every asset, and the README names each one."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    data_files = config["tool"]["setuptools"]["data-files"]
    packaged = set()
    for target, patterns in data_files.items():
        assert target.startswith("share/qgmm/assets")
        for pattern in patterns:
            for f in glob.glob(str(ROOT / pattern)):
                rel = Path(f).relative_to(ROOT / "assets")
                assert Path(target, rel.name) == Path("share/qgmm/assets", rel), rel
                packaged.add(rel.as_posix())
    present = {p.relative_to(ROOT / "assets").as_posix() for p in (ROOT / "assets").rglob("*")
               if p.is_file() and "__pycache__" not in p.parts}
    assert present == packaged
    readme = (ROOT / "assets" / "README.md").read_text()
    for rel in present - {"README.md"}:
        assert rel in readme, rel


def test_sizes():
    for p in (ROOT / "assets").rglob("*"):
        if p.is_file():
            assert p.stat().st_size < 5_000_000, p


def test_full_turn_dataset():
    data = load_poses(asset_path("datasets/full_turn.csv"))
    assert len(data) == 1000 and data.positions is None and data.demo is None
    t = data.time
    assert np.all((t >= 0) & (t < 2 * np.pi)) and np.all(np.diff(t) >= 0)
    assert np.all(data.quaternions[:, 0] >= 0)
    clean = Q.from_rotvec(np.column_stack([np.zeros(1000), np.zeros(1000), t]))
    err = np.degrees(Q.angle(clean, data.quaternions))
    # world-frame rotation-vector noise, 2 deg per axis: rms angle 2 * sqrt(3)
    assert abs(np.sqrt(np.mean(err**2)) - 2 * np.sqrt(3)) < 0.25
    assert data.space().names == ("time", "orientation")


def test_demos_dataset():
    data = load_poses(default_dataset())
    assert len(data) == 800 and data.n_demos == 8
    assert data.space().names == ("time", "position", "orientation")
    for k in range(8):
        d = data.subset(data.demo == k)
        assert len(d) == 100
        assert np.allclose(d.time, np.arange(100) / 50.0, atol=1e-12)
        # point to point: starts near the start, ends near the goal
        assert np.linalg.norm(d.positions[0] - [0.40, -0.30, 0.30]) < 0.15
        assert np.linalg.norm(d.positions[-1] - [0.55, 0.25, 0.12]) < 0.05
        # the gripper points down throughout (z axis within 25 deg of -z)
        z_axis = Q.to_matrix(d.quaternions)[:, :, 2]
        assert np.all(np.degrees(np.arccos(np.clip(-z_axis[:, 2], -1, 1))) < 25)
        # and turns about 90 deg about the vertical from start to end
        turn = np.degrees(Q.angle(d.quaternions[0], d.quaternions[-1]))
        assert 75 < turn < 105
    # w ~ 0: the stored signs flip along the motions (on purpose)
    assert np.any(np.sign(data.quaternions[1:, 1]) != np.sign(data.quaternions[:-1, 1]))


def test_reachable_dataset_reproduces_with_the_bundled_arm():
    data = load_poses(asset_path("datasets/panda_reachable.npz"))
    robot = Robot.from_urdf(default_robot(), load_meshes=False)
    assert len(data) == 50_000 and data.joints.shape == (50_000, 7)
    lo, hi = robot.joint_limits.T
    assert np.all(data.joints >= lo) and np.all(data.joints <= hi)
    assert np.array_equal(data.joints, data.joints.astype(np.float32))
    p, q = robot.fk(data.joints, "panda_hand_tcp")
    assert np.abs(p - data.positions).max() < 1e-12
    assert np.abs(q - data.quaternions).max() < 1e-12


def test_datasets_regenerate(tmp_path):
    """The generating script gives the committed files (to rounding)."""
    make = _make_datasets()
    for fn, name in [(make.full_turn, "full_turn.csv"), (make.demos, "demos.csv")]:
        fresh, stored = fn(), load_poses(asset_path(f"datasets/{name}"))
        for key in ("positions", "quaternions", "time", "demo"):
            a, b = getattr(fresh, key), getattr(stored, key)
            assert (a is None) == (b is None), key
            if a is not None:
                assert np.allclose(a, b, rtol=0, atol=1e-12), key
    arrays, _ = make.reachable()
    stored = np.load(asset_path("datasets/panda_reachable.npz"))
    assert np.array_equal(arrays["joints"], stored["joints"])
    assert np.allclose(arrays["positions"], stored["positions"], rtol=0, atol=1e-12)


def test_bundled_urdf_is_the_generated_one():
    spec = importlib.util.spec_from_file_location(
        "make_panda", asset_root() / "robots" / "panda" / "make_panda.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.build() == default_robot().read_text()
    robot = Robot.from_urdf(default_robot())
    # primitive geometry only, one or more shapes on every moving link
    for i in range(1, 8):
        link = robot.urdf.link_map[f"panda_link{i}"]
        assert link.visuals and all(v.geometry.mesh is None for v in link.visuals)
    assert len(robot.urdf.scene.geometry) >= 15
