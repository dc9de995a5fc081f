"""Batched forward kinematics against yourdfpy; reachable-space sampling; the bundled Panda;
malformed URDF files (a ValueError naming the file, the line and the joint or link, never a
hang or another exception)."""

import re
import signal
import subprocess
import sys
import tracemalloc
import warnings
from contextlib import contextmanager
from importlib.metadata import distribution
from pathlib import Path

import numpy as np
import pytest

from qgmm import quaternion as Q
from qgmm.assets import default_robot
from qgmm.robot import Robot

TOL = 1e-9
PANDA = Path(default_robot()).read_text()


def erd(rel: str) -> Path:
    """A URDF shipped by the example-robot-data package (a test dependency)."""
    root = Path(str(distribution("example-robot-data").locate_file(
        "cmeel.prefix/share/example-robot-data/robots")))
    path = root / rel
    assert path.is_file(), f"example-robot-data is installed but {path} is missing"
    return path


SYNTHETIC = """<?xml version="1.0"?>
<robot name="synthetic">
  <link name="base"/>
  <link name="a"/><link name="b"/><link name="c"/><link name="d"/><link name="e"/>
  <link name="f"/><link name="g"/><link name="h"/><link name="tool"/>
  <joint name="slide" type="prismatic">
    <parent link="base"/><child link="a"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0.3 -0.7 1.9"/>
    <axis xyz="0.6 0.0 0.8"/>
    <limit lower="-0.5" upper="0.25" effort="1" velocity="1"/>
  </joint>
  <joint name="spin" type="continuous">
    <parent link="a"/><child link="b"/>
    <origin xyz="0 0 0.4" rpy="1.2 0.1 -0.4"/>
    <axis xyz="1 2 -2"/>
  </joint>
  <joint name="bend" type="revolute">
    <parent link="b"/><child link="c"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="2.0" effort="1" velocity="1"/>
  </joint>
  <joint name="bolt" type="fixed">
    <parent link="c"/><child link="d"/>
    <origin xyz="0.05 0.02 -0.01" rpy="0 0 2.5"/>
  </joint>
  <joint name="follow" type="revolute">
    <parent link="d"/><child link="e"/>
    <origin xyz="0 0.3 0" rpy="-0.5 0.2 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
    <mimic joint="bend" multiplier="-1.7" offset="0.3"/>
  </joint>
  <joint name="finger" type="prismatic">
    <parent link="e"/><child link="f"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.1" effort="1" velocity="1"/>
    <mimic joint="slide" multiplier="0.5"/>
  </joint>
  <joint name="twist" type="revolute">
    <parent link="e"/><child link="g"/>
    <origin xyz="0 0 0.15" rpy="0.4 0.4 0.4"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/>
  </joint>
  <joint name="branch" type="revolute">
    <parent link="a"/><child link="h"/>
    <origin xyz="0.3 0 0" rpy="0 1.0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <joint name="tool_mount" type="fixed">
    <parent link="g"/><child link="tool"/>
    <origin xyz="0 0 0.07" rpy="3.0 0 0"/>
  </joint>
</robot>
"""


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "synthetic.urdf"
    path.write_text(SYNTHETIC)
    return Robot.from_urdf(path)


def assert_agrees_with_yourdfpy(robot, n=25, seed=0, links=None):
    rng = np.random.default_rng(seed)
    # beyond the limits too: fk does not clip, and neither does yourdfpy
    lo, hi = robot.joint_limits[:, 0] - 0.5, robot.joint_limits[:, 1] + 0.5
    qs = lo + (hi - lo) * rng.random((n, robot.n_joints))
    links = links or [name for name in robot.link_names if robot._connected(name)]
    ours = {link: robot.fk_matrices(qs, link) for link in links}
    pos_quat = {link: robot.fk(qs, link) for link in links}
    worst = 0.0
    for i, q in enumerate(qs):
        robot.urdf.update_cfg(q)
        for link in links:
            T = robot.urdf.get_transform(link)
            worst = max(worst, np.abs(T - ours[link][i]).max())
            p, quat = pos_quat[link][0][i], pos_quat[link][1][i]
            assert np.abs(p - T[:3, 3]).max() < TOL
            assert np.degrees(Q.angle(quat, Q.from_matrix(T[:3, :3]))) < 1e-7
    assert worst < TOL, worst
    return worst


# --------------------------------------------------------- agreement
def test_fk_agrees_with_yourdfpy_on_the_bundled_arm():
    robot = Robot.from_urdf(default_robot())
    assert robot.n_joints == 7
    assert robot.joint_names == [f"panda_joint{i}" for i in range(1, 8)]
    assert robot.default_link == "panda_hand_tcp"
    assert_agrees_with_yourdfpy(robot)


def test_fk_agrees_with_yourdfpy_on_the_real_panda_with_prismatic_and_mimic_fingers():
    robot = Robot.from_urdf(erd("panda_description/urdf/panda.urdf"), load_meshes=False)
    # the second finger mimics the first: not in the joint vector
    assert robot.joint_names[-1] == "panda_finger_joint1"
    assert "panda_finger_joint2" not in robot.joint_names and robot.n_joints == 8
    assert robot.urdf.joint_map["panda_finger_joint2"].mimic is not None
    assert robot.default_link == "panda_hand_tcp"
    assert_agrees_with_yourdfpy(robot, links=["panda_leftfinger", "panda_rightfinger",
                                               "panda_hand_tcp", "panda_link4"])


def test_fk_agrees_with_yourdfpy_on_ur5():
    robot = Robot.from_urdf(erd("ur_description/urdf/ur5_robot.urdf"), load_meshes=False)
    assert robot.n_joints == 6
    assert_agrees_with_yourdfpy(robot)


def test_fk_agrees_with_yourdfpy_on_every_joint_kind(synthetic):
    robot = synthetic
    assert robot.joint_names == ["slide", "spin", "bend", "twist", "branch"]
    assert np.array_equal(robot.joint_limits[1], [-np.pi, np.pi])  # continuous
    assert np.array_equal(robot.joint_limits[0], [-0.5, 0.25])
    assert robot.default_link == "tool"
    assert_agrees_with_yourdfpy(robot, n=40)


def test_mimic_and_prismatic_by_hand(synthetic):
    """Independent of yourdfpy: a mimic joint moves with its leader, a prismatic one slides."""
    robot = synthetic
    q = np.zeros(robot.n_joints)
    q[robot.joint_names.index("bend")] = 0.4
    T_d = robot.fk_matrices(q, "d")
    T_e = robot.fk_matrices(q, "e")
    angle = -1.7 * 0.4 + 0.3
    c, s = np.cos(angle), np.sin(angle)
    origin = np.eye(4)
    origin[:3, :3] = Q.to_matrix(Q.multiply(Q.multiply(Q.from_rotvec([0, 0, 0.0]),
                                                        Q.from_rotvec([0, 0.2, 0])),
                                             Q.from_rotvec([-0.5, 0, 0])))
    origin[:3, 3] = [0, 0.3, 0]
    Rz = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    assert np.allclose(T_e, T_d @ origin @ Rz, rtol=0, atol=1e-12)
    # slide 0.2 along (0.6, 0, 0.8) in the joint frame: the position moves by exactly that
    q2 = q.copy()
    q2[0] = 0.2
    p0, _ = robot.fk(q, "a")
    p1, _ = robot.fk(q2, "a")
    R_origin = robot.fk_matrices(q, "a")[:3, :3]
    assert np.allclose(p1 - p0, R_origin @ (0.2 * np.array([0.6, 0, 0.8])), atol=1e-15)


def test_bundled_arm_matches_the_real_panda_flange_and_tcp():
    ours = Robot.from_urdf(default_robot(), load_meshes=False)
    real = Robot.from_urdf(erd("panda_description/urdf/panda.urdf"), load_meshes=False)
    qs = ours.random_configurations(2000, rng=7)
    q_real = np.column_stack([qs, np.zeros(len(qs))])  # fingers closed
    assert np.array_equal(ours.joint_limits, real.joint_limits[:7])
    for link in ("panda_link8", "panda_hand", "panda_hand_tcp"):
        T_ours = ours.fk_matrices(qs, link)
        T_real = real.fk_matrices(q_real, link)
        assert np.abs(T_ours - T_real).max() < TOL, link
    # the published "ready" pose: TCP 0.307 m ahead, 0.487 m up, pointing down
    ready = np.array([0, -np.pi / 4, 0, -3 * np.pi / 4, 0, np.pi / 2, np.pi / 4])
    p, q = ours.fk(ready)
    assert np.allclose(p, [0.30689, 0.0, 0.48688], atol=1e-5)
    assert np.degrees(Q.angle(q, [0.0, 1.0, 0.0, 0.0])) < 1e-6


# ------------------------------------------------------------ the API
def test_fk_shapes_and_errors(synthetic):
    robot = synthetic
    q = robot.random_configurations(5, rng=1)
    p, quat = robot.fk(q)
    assert p.shape == (5, 3) and quat.shape == (5, 4)
    assert np.allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-15)
    assert np.all(quat[:, 0] >= 0)
    p1, q1 = robot.fk(q[2])
    assert p1.shape == (3,) and q1.shape == (4,)
    # one vector takes the scalar fast path: the same result to rounding
    assert np.abs(p1 - p[2]).max() < 1e-15 and np.abs(q1 - quat[2]).max() < 1e-15
    # chunking does not change the result
    p_small, q_small = robot.fk(q, chunk_size=2)
    assert np.array_equal(p_small, p) and np.array_equal(q_small, quat)
    # the root link is the identity
    p_root, q_root = robot.fk(q, "base")
    assert np.array_equal(p_root, np.zeros((5, 3)))
    assert np.array_equal(q_root, np.tile([1.0, 0, 0, 0], (5, 1)))
    with pytest.raises(ValueError, match=r"shape \(N, 5\)"):
        robot.fk(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="unknown link 'nope'"):
        robot.fk(q, "nope")
    bad = q.copy()
    bad[3, 2] = np.nan
    with pytest.raises(ValueError, match="joint vector 3: bend is nan"):
        robot.fk(bad)
    poses = robot.link_poses(q[0])
    assert set(poses) == set(robot.link_names)


def test_bad_urdf_files(tmp_path):
    with pytest.raises(ValueError, match="no such file"):
        Robot.from_urdf(tmp_path / "none.urdf")
    (tmp_path / "junk.urdf").write_text("this is not xml <<<")
    with pytest.raises(ValueError, match="junk.urdf"):
        Robot.from_urdf(tmp_path / "junk.urdf")
    (tmp_path / "limits.urdf").write_text(
        '<robot name="r"><link name="a"/><link name="b"/>'
        '<joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
        '<axis xyz="0 0 1"/><limit lower="1" upper="-1" effort="1" velocity="1"/></joint>'
        '</robot>')
    with pytest.raises(ValueError, match="joint 'j' has limits lower=1.0, upper=-1.0"):
        Robot.from_urdf(tmp_path / "limits.urdf")


def test_missing_meshes_warn_but_kinematics_work(tmp_path):
    text = SYNTHETIC.replace(
        '<link name="c"/>',
        '<link name="c"><visual><geometry><mesh filename="package://gone/meshes/c.stl"/>'
        '</geometry></visual></link>')
    path = tmp_path / "meshless.urdf"
    path.write_text(text)
    with pytest.warns(UserWarning, match="1 of 1 mesh files not found"):
        robot = Robot.from_urdf(path)
    assert_agrees_with_yourdfpy(robot, n=5)


def test_real_meshes_load_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        robot = Robot.from_urdf(erd("ur_description/urdf/ur5_robot.urdf"), load_meshes=True)
    assert len(robot.urdf.scene.geometry) > 0


# ------------------------------------------------------------ sampling
def test_sample_reachable(synthetic):
    robot = Robot.from_urdf(default_robot(), load_meshes=False)
    data = robot.sample_reachable(5000, rng=3, chunk_size=1000)
    assert len(data) == 5000 and data.joints.shape == (5000, 7)
    lo, hi = robot.joint_limits.T
    assert np.all(data.joints >= lo) and np.all(data.joints <= hi)
    # uniform within the limits: the mean of each joint is near the middle
    se = (hi - lo) / np.sqrt(12 * 5000)
    assert np.all(np.abs(data.joints.mean(axis=0) - (lo + hi) / 2) < 5 * se)
    p, q = robot.fk(data.joints)
    assert np.array_equal(p, data.positions) and np.array_equal(q, data.quaternions)
    # the same seed gives the same samples whatever the chunk size
    again = robot.sample_reachable(5000, rng=3, chunk_size=777)
    assert np.array_equal(again.joints, data.joints)
    assert np.array_equal(again.positions, data.positions)
    # the Panda's TCP stays within its published reach (0.855 m + hand from the shoulder)
    shoulder = np.array([0, 0, 0.333])
    assert np.linalg.norm(data.positions - shoulder, axis=1).max() < 0.316 + 0.384 + 0.0825 \
        + 0.088 + 0.107 + 0.1034 + 0.01
    assert data.space().names == ("position", "orientation")


def test_sample_reachable_progress_and_cancel():
    robot = Robot.from_urdf(default_robot(), load_meshes=False)
    seen = []
    data = robot.sample_reachable(1000, rng=0, chunk_size=300,
                                  callback=lambda done, total: seen.append((done, total)))
    assert seen == [(300, 1000), (600, 1000), (900, 1000), (1000, 1000)]
    assert len(data) == 1000
    partial = robot.sample_reachable(1000, rng=0, chunk_size=300,
                                     callback=lambda done, total: done >= 600)
    assert len(partial) == 600
    assert np.array_equal(partial.joints, data.joints[:600])
    with pytest.raises(ValueError, match="n must be an integer >= 1"):
        robot.sample_reachable(0)


def test_sampling_memory_stays_bounded():
    # Speed (10^6 samples, the speed-up over yourdfpy) is measured in
    # benchmarks/bench_kinematics.py, never as a timed unit test; memory beyond the output
    # arrays is checked here (chunked).
    robot = Robot.from_urdf(default_robot(), load_meshes=False)
    n = 300_000
    tracemalloc.start()
    data = robot.sample_reachable(n, rng=0)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert len(data) == n
    output = data.positions.nbytes + data.quaternions.nbytes + data.joints.nbytes
    assert peak - output < 80e6, (peak - output) / 1e6


def test_matrix_to_quaternion_conversion_against_scipy():
    """The FK's own Shepperd conversion agrees with scipy's on every branch, signs included."""
    from qgmm.kinematics import soa_to_quaternions

    rng = np.random.default_rng(11)
    q = Q.random(5000, rng)
    special = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1],  # half turns
                        [0, 1, 1, 0], [0, 0, -1, 1], [1e-9, 1, 0, 0], [1, 1e-9, 0, 0],
                        [0.5, 0.5, 0.5, 0.5], [0, 0.6, -0.8, 0]], dtype=float)
    q = np.vstack([q, special / np.linalg.norm(special, axis=1, keepdims=True)])
    M = Q.to_matrix(q)
    ours = soa_to_quaternions(np.moveaxis(M, 0, 2))
    ref = Q.from_matrix(M)
    assert np.abs(ours - ref).max() < 1e-15
    assert np.all(ours[:, 0] >= 0)
    assert np.allclose(np.linalg.norm(ours, axis=1), 1.0, atol=1e-15)


def test_single_vector_fast_path_equals_the_batched_path(synthetic):
    """The numpy backend's scalar path for one joint vector, on every link and joint kind."""
    import qgmm

    ur5 = Robot.from_urdf(erd("ur_description/urdf/ur5_robot.urdf"), load_meshes=False)
    for robot in (synthetic, Robot.from_urdf(default_robot(), load_meshes=False), ur5):
        rng = np.random.default_rng(2)
        lo, hi = robot.joint_limits[:, 0] - 0.5, robot.joint_limits[:, 1] + 0.5
        qs = lo + (hi - lo) * rng.random((20, robot.n_joints))
        qs[0] = 0.0
        with qgmm.set_backend("numpy"):
            for link in (n for n in robot.link_names if robot._connected(n)):
                P, R = robot.fk(qs, link)
                for i in range(len(qs)):
                    p, r = robot.fk(qs[i], link)
                    assert p.shape == (3,) and r.shape == (4,) and r[0] >= 0
                    assert np.abs(p - P[i]).max() < 1e-15 and np.abs(r - R[i]).max() < 1e-15


# ------------------------------------------------ malformed URDF files: clear errors
def write(tmp_path, text, name="bad.urdf"):
    path = tmp_path / name
    path.write_text(text)
    return path


def load(tmp_path, text):
    return Robot.from_urdf(write(tmp_path, text), load_meshes=False)


def first_limit_pair(text, lower, upper):
    text = re.sub(r'lower="[^"]*"', f'lower="{lower}"', text, count=1)
    return re.sub(r'upper="[^"]*"', f'upper="{upper}"', text, count=1)


@contextmanager
def time_limit(seconds):
    """Fail instead of hanging (the loop this guards against never returned)."""
    def stop(*_):
        raise TimeoutError(f"still running after {seconds} s")
    old = signal.signal(signal.SIGALRM, stop)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def test_joint_cycle_not_through_the_root_is_an_error_not_a_hang(tmp_path):
    text = PANDA.replace('<child link="panda_link1"/>', '<child link="panda_link0"/>', 1)
    # a longer cycle: link3 -> link1 closes link1 -> link2 -> link3
    longer = PANDA.replace('<parent link="panda_link0"/>\n    <child link="panda_link1"/>',
                           '<parent link="panda_link3"/>\n    <child link="panda_link1"/>', 1)
    assert longer != PANDA
    with time_limit(30):
        with pytest.raises(ValueError,
                           match=r"bad.urdf: the joints \['panda_joint1'\] form a cycle"):
            load(tmp_path, text)
        with pytest.raises(ValueError, match="form a cycle through the links"):
            load(tmp_path, longer)


def test_qgmm_reachable_on_a_cyclic_urdf_exits_2_without_hanging(tmp_path):
    path = write(tmp_path, PANDA.replace('<child link="panda_link1"/>',
                                         '<child link="panda_link0"/>', 1))
    proc = subprocess.run([sys.executable, "-m", "qgmm", "reachable", str(path), "100", "--out",
                           str(tmp_path / "out.npz")], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "form a cycle" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "out.npz").exists()


@pytest.mark.parametrize("old, new, message", [
    ('xyz="0 0 0.333"', 'xyz="0 nan 0.333"', r"line 17: joint 'panda_joint1': <origin xyz="),
    ('xyz="0 0 0.333"', 'xyz="0 inf 0.333"', "inf is not a finite number"),
    ('rpy="-1.5707963267948966 0 0"', 'rpy="-inf 0 0"', "joint 'panda_joint2'"),
    ('<axis xyz="0 0 1"/>', '<axis xyz="0 0 1e308"/>', "1e\\+308 is not a finite number"),
])
def test_nan_or_inf_origin_and_huge_axis_are_errors_naming_the_joint(tmp_path, old, new, message):
    assert old in PANDA
    with pytest.raises(ValueError, match=message):
        load(tmp_path, PANDA.replace(old, new, 1))


def test_nan_mimic_multiplier_is_an_error(tmp_path):
    text = PANDA.replace('<joint name="panda_joint2" type="revolute">',
                         '<joint name="panda_joint2" type="revolute">'
                         '<mimic joint="panda_joint1" multiplier="nan"/>', 1)
    with pytest.raises(ValueError, match="joint 'panda_joint2': <mimic multiplier='nan'>"):
        load(tmp_path, text)


@pytest.mark.parametrize("lower, upper", [("-1e308", "1e308"), ("-inf", "0"), ("0", "nan")])
def test_limits_of_1e308_or_non_finite_are_errors(tmp_path, lower, upper):
    with pytest.raises(ValueError, match="joint 'panda_joint1': <limit"):
        load(tmp_path, first_limit_pair(PANDA, lower, upper))


def test_revolute_joint_renamed_to_a_later_fixed_joints_name(tmp_path):
    fixed = re.findall(r'<joint name="([^"]+)" type="fixed"', PANDA)[-1]
    text = PANDA.replace('name="panda_joint1"', f'name="{fixed}"', 1)
    with pytest.raises(ValueError, match=f"joint '{fixed}' is defined twice \\(first on line "
                                         f"14\\)"):
        load(tmp_path, text)


def test_duplicate_link_names(tmp_path):
    with pytest.raises(ValueError, match="link 'panda_link0' is defined twice"):
        load(tmp_path, PANDA.replace('<link name="panda_link1"', '<link name="panda_link0"', 1))


def test_axis_with_four_components(tmp_path):
    with pytest.raises(ValueError, match=r"joint 'panda_joint1': <axis xyz='1 0 0 0'> has 4 "
                                         r"values, expected 3"):
        load(tmp_path, PANDA.replace('<axis xyz="0 0 1"/>', '<axis xyz="1 0 0 0"/>', 1))


@pytest.mark.parametrize("axis", ["0 0 0", "0 -0 0.0", "1e-320 0 0"])
def test_zero_axis(tmp_path, axis):
    with pytest.raises(ValueError, match="joint 'panda_joint1' has the zero axis"):
        load(tmp_path, PANDA.replace('<axis xyz="0 0 1"/>', f'<axis xyz="{axis}"/>', 1))


@pytest.mark.parametrize("old, new, message", [
    ('type="revolute"', 'type="wobbly"', "joint 'panda_joint1' has type 'wobbly'; expected one "
                                         "of revolute"),
    ('type="revolute"', '', "joint 'panda_joint1' has no type"),
    ('<parent link="panda_link0"/>', '', r"joint 'panda_joint1' has no <parent link=...>"),
    ('<child link="panda_link1"/>', '<child/>', "joint 'panda_joint1' has a <child> without a "
                                                "link attribute"),
    ('<child link="panda_link1"/>', '<child link="nowhere"/>', "joint 'panda_joint1': its child "
                                                              "'nowhere' is not a link"),
    ('<joint name="panda_joint1"', '<joint', "line 14: a <joint> has no name"),
    ('<link name="panda_link1"', '<link', "line 21: a <link> has no name"),
    ('lower="-2.8973"', 'lower="x"', "joint 'panda_joint1': <limit lower='x'> is not numeric"),
    ('xyz="0 0 0.333"', 'xyz="0 0"', "<origin xyz='0 0'> has 2 values, expected 3"),
    ('<cylinder radius="0.06" length="0.333"/>', '<cylinder radius="0.06"/>',
     "link 'panda_link0': <cylinder> has no length attribute"),
    ('<color rgba="0.92 0.92 0.92 1"/>', '<color rgba="1 1"/>',
     "material 'white': <color rgba='1 1'> has 2 values, expected 4"),
    ('<child link="panda_link1"/>', '<child link="panda_link1"/><child link="panda_link2"/>',
     "joint 'panda_joint1' has 2 <child> elements"),
    ('<child link="panda_link2"/>', '<child link="panda_link1"/>',
     "link 'panda_link1' is already the child of joint 'panda_joint1'"),
])
def test_urdf_errors_say_what_is_wrong_with_which_joint_or_link(tmp_path, old, new, message):
    assert old in PANDA
    with pytest.raises(ValueError, match=re.escape(message)) as info:
        load(tmp_path, PANDA.replace(old, new, 1))
    text = str(info.value)
    assert text.startswith(str(tmp_path / "bad.urdf"))
    assert "IndexError" not in text and "KeyError" not in text and "AttributeError" not in text


@pytest.mark.parametrize("text, message", [
    ("", "the file is empty"),
    ("   \n", "the file is empty"),
    ("this is not xml <<<", "not well-formed XML"),
    ("<foo/>", "the root element is <foo>, expected <robot>"),
    ("<robot name='r'/>", "the URDF has no links"),
    ('<?xml version="1.0"?><!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]>'
     '<robot name="&x;"><link name="a"/></robot>', "not well-formed XML"),
])
def test_unreadable_documents(tmp_path, text, message):
    with pytest.raises(ValueError, match=message):
        load(tmp_path, text)


def test_robot_without_a_name_is_named_after_the_file(tmp_path):
    robot = load(tmp_path, PANDA.replace('<robot name="panda">', "<robot>", 1))
    assert robot.name == "bad" and robot.n_joints == 7


@pytest.mark.parametrize("value", [None, 5, 3.5, ["a.urdf"]])
def test_from_urdf_of_none_or_a_non_path(value):
    with pytest.raises(ValueError, match="path must be a file name"):
        Robot.from_urdf(value)


def test_a_chain_of_thousands_of_joints_is_refused_quickly(tmp_path):
    """yourdfpy's set-up is quadratic in the joints (20 s for 5000): refused before it."""
    n = 5000
    links = "".join(f'<link name="l{i}"/>' for i in range(n + 1))
    joints = "".join(f'<joint name="j{i}" type="fixed"><parent link="l{i}"/>'
                     f'<child link="l{i + 1}"/></joint>' for i in range(n))
    with time_limit(30), pytest.raises(ValueError, match="5000 joints; at most 2000"):
        load(tmp_path, f'<robot name="long">{links}{joints}</robot>')
