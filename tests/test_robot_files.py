"""Robot descriptions in zip archives, missing and unreadable meshes, the fallback skeleton."""

import io
import stat
import warnings
import zipfile

import numpy as np
import pytest
import trimesh

from qgmm.assets import default_robot
from qgmm.robot import Robot

ARM = """<?xml version="1.0"?>
<robot name="zipped">
  <link name="base">
    <visual><geometry><mesh filename="package://zipped_description/meshes/base.stl"/></geometry>
    </visual>
  </link>
  <link name="upper">
    <visual><geometry><mesh filename="../meshes/upper.stl" scale="0.5 0.5 0.5"/></geometry>
    </visual>
  </link>
  <link name="tip">
    <visual><geometry><mesh filename="package://zipped_description/meshes/{tip}"/></geometry>
    </visual>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="upper"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper"/><child link="tip"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/>
  </joint>
</robot>
"""


def stl(mesh) -> bytes:
    return mesh.export(file_type="stl")


def make_zip(members: dict[str, bytes], links: dict[str, str] | None = None) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
        for name, target in (links or {}).items():
            info = zipfile.ZipInfo(name)
            info.external_attr = (stat.S_IFLNK | 0o777) << 16
            zf.writestr(info, target)
    return buf.getvalue()


def description(tip="tip.stl", drop=()):
    members = {
        "zipped_description/urdf/zipped.urdf": ARM.format(tip=tip).encode(),
        "zipped_description/meshes/base.stl": stl(trimesh.creation.box((0.2, 0.2, 0.3))),
        "zipped_description/meshes/upper.stl": stl(trimesh.creation.cylinder(0.05, 0.4)),
        "zipped_description/meshes/tip.stl": stl(trimesh.creation.icosphere(radius=0.04)),
    }
    for d in drop:
        members.pop(d)
    return members


def test_zip_with_package_and_relative_meshes_loads_every_mesh(tmp_path):
    data = make_zip(description())
    path = tmp_path / "zipped.zip"
    path.write_bytes(data)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        robot = Robot.from_urdf(path)
        same = Robot.from_archive(data)  # bytes, as an upload gives them
    for r in (robot, same):
        assert r.missing_meshes == [] and r.unreadable_meshes == []
        assert r.joint_names == ["shoulder", "elbow"]
        assert len(r.urdf.scene.geometry) == 3
    # the geometry is the meshes' (scaled as the URDF says): the cylinder is 0.2 m long
    extents = sorted(np.ptp(g.vertices, axis=0).max() for g in robot.urdf.scene.geometry.values())
    assert np.allclose(extents, [0.08, 0.2, 0.3], atol=0.01)
    # kinematics as from the extracted URDF file
    (tmp_path / "plain.urdf").write_text(ARM.format(tip="tip.stl"))
    plain = Robot.from_urdf(tmp_path / "plain.urdf", load_meshes=False)
    q = plain.random_configurations(20, rng=0)
    assert np.array_equal(robot.fk(q)[0], plain.fk(q)[0])
    assert robot.source.endswith("zipped.zip:zipped_description/urdf/zipped.urdf")


def test_zip_with_missing_meshes_lists_them(tmp_path):
    data = make_zip(description(tip="gone.stl", drop=["zipped_description/meshes/upper.stl"]))
    with pytest.warns(UserWarning, match="2 of 3 mesh files not found"):
        robot = Robot.from_archive(data)
    assert robot.missing_meshes == ["../meshes/upper.stl",
                                    "package://zipped_description/meshes/gone.stl"]
    assert len(robot.urdf.scene.geometry) == 1  # the base still loads


def test_unreadable_mesh_is_listed(tmp_path):
    members = description(tip="tip.ply")
    members["zipped_description/meshes/tip.ply"] = (b"ply\nformat ascii 1.0\nelement vertex "
                                                    b"1000\nend_header\n1 2 3\n")
    with pytest.warns(UserWarning, match="mesh package://zipped_description/meshes/tip.ply "
                                         "cannot be read"):
        robot = Robot.from_archive(make_zip(members))
    assert robot.unreadable_meshes == ["package://zipped_description/meshes/tip.ply"]
    assert robot.missing_meshes == []
    assert len(robot.urdf.scene.geometry) == 2  # the other two still load


def test_extracted_files_are_removed_after_loading(tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    Robot.from_archive(make_zip(description()))
    assert list(tmp_path.iterdir()) == []


def test_meshes_outside_the_archive_are_never_read(tmp_path):
    secret = tmp_path / "secret.stl"
    secret.write_bytes(stl(trimesh.creation.box()))
    text = ARM.format(tip="tip.stl").replace("../meshes/upper.stl", str(secret)).replace(
        "package://zipped_description/meshes/base.stl",
        "package://zipped_description/../../../../../../" + str(secret))
    members = description()
    members["zipped_description/urdf/zipped.urdf"] = text.encode()
    with pytest.warns(UserWarning, match="2 of 3 mesh files not found"):
        robot = Robot.from_archive(make_zip(members))
    assert len(robot.missing_meshes) == 2


@pytest.mark.parametrize("members, links, message", [
    ({"../evil.urdf": b"x"}, None, "points outside the archive"),
    ({"/abs/evil.urdf": b"x"}, None, "points outside the archive"),
    ({"a/../../evil.urdf": b"x"}, None, "points outside the archive"),
    ({"r.urdf": ARM.format(tip="t").encode()}, {"link.stl": "/etc/passwd"}, "symbolic link"),
    ({"readme.txt": b"hello"}, None, "has no .urdf file"),
    ({"a.urdf": ARM.format(tip="t").encode(), "b.urdf": ARM.format(tip="t").encode()}, None,
     r"several URDF files \['a.urdf', 'b.urdf'\]"),
    ({"r.urdf": b"<robot name='r'><link/></robot>"}, None, r"<archive>:r.urdf, line 1: a <link>"),
])
def test_bad_archives_are_clear_value_errors(members, links, message):
    with pytest.raises(ValueError, match=message):
        Robot.from_archive(make_zip(members, links))


def test_damaged_and_non_zip_archives(tmp_path):
    data = make_zip(description())
    with pytest.raises(ValueError, match="not a readable zip archive"):
        Robot.from_archive(data[: len(data) // 2])
    with pytest.raises(ValueError, match="not a readable zip archive"):
        Robot.from_archive(b"this is not a zip")
    # a flipped byte inside a compressed member: the member is named
    broken = bytearray(data)
    broken[200] ^= 0xFF
    with pytest.raises(ValueError, match="member|not a readable zip"):
        Robot.from_archive(bytes(broken))
    with pytest.raises(ValueError, match="source must be a file name or the archive's bytes"):
        Robot.from_archive(5)
    with pytest.raises(ValueError, match="no such file"):
        Robot.from_archive(tmp_path / "none.zip")


def test_choosing_a_urdf_in_the_archive():
    members = {"a.urdf": ARM.format(tip="t").encode(),
               "sub/b.urdf": ARM.format(tip="t").replace('"zipped"', '"other"').encode()}
    data = make_zip(members)
    # the shallowest one by default; any one by name
    assert Robot.from_archive(data, load_meshes=False).name == "zipped"
    assert Robot.from_archive(data, urdf="b.urdf", load_meshes=False).name == "other"
    with pytest.raises(ValueError, match="no URDF named 'c.urdf'"):
        Robot.from_archive(data, urdf="c.urdf")


def test_skeleton_joints_and_segments():
    robot = Robot.from_urdf(default_robot(), load_meshes=False)
    q = robot.random_configurations(1, rng=4)[0]
    points, segments = robot.skeleton(q)
    joints = robot.urdf.robot.joints
    assert points.shape == (len(joints), 3)
    poses = robot.link_poses(q)
    for point, j in zip(points, joints, strict=True):
        assert np.array_equal(point, poses[j.child][0])
    # segments join parent and child origins, every one of non-zero length, end to end
    assert segments.ndim == 3 and segments.shape[1:] == (2, 3) and len(segments) >= 7
    assert np.all(np.linalg.norm(segments[:, 1] - segments[:, 0], axis=1) > 0)
    origins = {tuple(p) for p, _ in poses.values()}
    assert all(tuple(s) in origins for s in segments.reshape(-1, 3))
    # the chain reaches the TCP
    tcp = poses["panda_hand_tcp"][0]
    assert np.any(np.all(segments[:, 1] == tcp, axis=1))
    # default configuration, and a clear error for a batch
    assert robot.skeleton()[0].shape == points.shape
    with pytest.raises(ValueError, match="skeleton takes one joint vector"):
        robot.skeleton(np.zeros((2, 7)))


def test_from_urdf_accepts_the_bytes_of_a_urdf_or_of_a_zip(tmp_path):
    data = make_zip(description())
    assert Robot.from_urdf(data).missing_meshes == []
    text = ARM.format(tip="tip.stl").encode()
    with pytest.warns(UserWarning, match="3 of 3 mesh files not found"):
        robot = Robot.from_urdf(text)
    assert robot.joint_names == ["shoulder", "elbow"] and robot.source == "<urdf>"
    (tmp_path / "meshes").mkdir()
    (tmp_path / "urdf").mkdir()
    (tmp_path / "meshes" / "upper.stl").write_bytes(stl(trimesh.creation.box()))
    with pytest.warns(UserWarning, match="2 of 3 mesh files not found"):
        robot = Robot.from_urdf(text, mesh_dir=tmp_path / "urdf")
    assert robot.missing_meshes == ["package://zipped_description/meshes/base.stl",
                                    "package://zipped_description/meshes/tip.stl"]
