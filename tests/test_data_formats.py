"""Pose files from the robotics ecosystem: EuRoC and rostopic CSV, column naming schemes,
nanosecond time stamps, TUM and KITTI files (read and written)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from qgmm import quaternion as Q
from qgmm.data import PoseData, load_poses, save_poses
from qgmm.data.columns import plan_columns, to_relative_seconds

EUROC_HEADER = ("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], "
                "q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], "
                "b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], "
                "b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]")


def euroc_like(n=200, seed=0):
    """An EuRoC MAV state_groundtruth_estimate0/data.csv: its real header, ns stamps at 200 Hz."""
    rng = np.random.default_rng(seed)
    stamps = 1403636580838555648 + 5_000_000 * np.arange(n, dtype=np.int64)
    pos = rng.normal(size=(n, 3))
    q = Q.random(n, rng) * np.where(rng.random(n) < 0.5, -1.0, 1.0)[:, None]  # either sign
    rest = rng.normal(size=(n, 9))
    lines = [EUROC_HEADER]
    for i in range(n):
        values = [*pos[i].tolist(), *q[i].tolist(), *rest[i].tolist()]
        lines.append(",".join([str(stamps[i]), *map(repr, values)]))
    return "\n".join(lines) + "\n", stamps, pos, q


@pytest.mark.parametrize("engine", ["pandas", "numpy"])
def test_euroc_ground_truth_loads_by_name_with_exact_nanoseconds(tmp_path, monkeypatch, engine):
    if engine == "numpy":  # without pandas: numpy.loadtxt, int64 stamps read again
        monkeypatch.setattr("qgmm.data.text._read_pandas", lambda *a, **k: None)
    text, stamps, pos, q = euroc_like()
    path = tmp_path / "data.csv"
    path.write_text(text)
    data = load_poses(path)
    assert np.array_equal(data.positions, pos)
    assert np.allclose(np.abs(np.sum(data.quaternions * q, axis=1)), 1, rtol=0, atol=1e-15)
    assert np.all(data.quaternions[:, 0] >= 0)
    # t = 0 is the first whole second; no nanosecond is lost
    assert data.time_origin == 1403636580.0
    ns_back = (data.time * 1e9).round().astype(np.int64) + int(data.time_origin) * 10**9
    assert np.array_equal(ns_back, stamps)
    assert data.time[0] == 0.838555648
    assert np.allclose(np.diff(data.time), 0.005, rtol=0, atol=1e-15)
    # and the origin survives CSV and NPZ round trips
    for ext in ("csv", "npz"):
        save_poses(tmp_path / f"back.{ext}", data)
        back = load_poses(tmp_path / f"back.{ext}")
        assert back.time_origin == data.time_origin
        assert np.array_equal(back.time, data.time)


def test_rostopic_csv(tmp_path):
    """`rostopic echo -p /pose > pose.csv`: %time, field.header.stamp (ns), text columns."""
    rng = np.random.default_rng(4)
    q = Q.random(5, rng)
    lines = ["%time,field.header.seq,field.header.stamp,field.header.frame_id,"
             "field.pose.position.x,field.pose.position.y,field.pose.position.z,"
             "field.pose.orientation.x,field.pose.orientation.y,field.pose.orientation.z,"
             "field.pose.orientation.w"]
    for i in range(5):
        w, x, y, z = q[i].tolist()
        lines.append(f"{1600000000500000000 + i * 10**8},{i},{1600000000000000000 + i * 10**8},"
                     f"map,{i}.5,2,3,{x!r},{y!r},{z!r},{w!r}")
    (tmp_path / "pose.csv").write_text("\n".join(lines) + "\n")
    data = load_poses(tmp_path / "pose.csv")
    # the message stamp wins over %time (receipt time)
    assert data.time_origin == 1600000000.0
    assert np.allclose(data.time, np.arange(5) * 0.1, rtol=0, atol=1e-15)
    assert np.array_equal(data.positions[:, 0], np.arange(5) + 0.5)
    assert np.allclose(np.abs(np.sum(data.quaternions * q, axis=1)), 1, rtol=0, atol=1e-15)


@pytest.mark.parametrize("pos_names, quat_names, time_name", [
    ("x y z", "qw qx qy qz", "t"),
    ("tx ty tz", "q_w q_x q_y q_z", "time"),
    ("p_x p_y p_z", "quat_w quat_x quat_y quat_z", "timestamp"),
    ("pos_x pos_y pos_z", "orientation.w orientation.x orientation.y orientation.z", "stamp"),
    ("position.x position.y position.z", "rot_w rot_x rot_y rot_z", "#timestamp"),
    ("p_RS_R_x p_RS_R_y p_RS_R_z", "q_RS_w q_RS_x q_RS_y q_RS_z", "field.header.stamp"),
    ("POS_X [m] POS_Y [m] POS_Z [m]", "Q_W [] Q_X [] Q_Y [] Q_Z []", "Time [s]"),
])
def test_naming_schemes_matched_by_name_never_by_position(tmp_path, pos_names, quat_names,
                                                          time_name):
    rng = np.random.default_rng(7)
    p, q, t = rng.normal(size=(4, 3)), Q.random(4, rng), np.arange(4) * 0.25

    def split(s):  # names separated by spaces, a unit "[m]" stays with its name
        return s.replace(" [", "\x00[").split(" ")

    names = [n.replace("\x00", " ") for n in split(pos_names) + split(quat_names)]
    names = [time_name, *names]
    values = np.column_stack([t, p, q])
    order = [5, 0, 7, 2, 6, 4, 1, 3]  # scrambled column order on disk
    header = ",".join(names[i] for i in order)
    body = [",".join(repr(values[r, i].item()) for i in order) for r in range(4)]
    (tmp_path / "p.csv").write_text("\n".join([header, *body]) + "\n")
    data = load_poses(tmp_path / "p.csv")
    assert np.array_equal(data.positions, p)
    assert np.array_equal(data.time, t)
    assert np.allclose(np.abs(np.sum(data.quaternions * q, axis=1)), 1, rtol=0, atol=1e-15)


@pytest.mark.parametrize("header, pattern", [
    ("x,y,z,p_x,p_y,p_z,qw,qx,qy,qz", r"position columns given twice \(x/y/z and p_x/p_y/p_z\)"),
    ("x,y,z,qw,qx,qy,qz,q_RS_w,q_RS_x,q_RS_y,q_RS_z", r"quaternion columns given twice"),
    ("t,timestamp,x,y,z", r"more than one time column \('t', 'timestamp'\)"),
    ("x,y,z,q_w,q_x,q_y", r"quaternion columns incomplete: missing \['q_z'\]"),
    ("t [furlong],x,y,z", r"time column 't \[furlong\]' has unit 'furlong'"),
    ("joint0,joint2,x,y,z", r"joint columns must be numbered consecutively"),
])
def test_ambiguous_or_incomplete_headers_list_the_candidates(tmp_path, header, pattern):
    n = len(header.split(","))
    (tmp_path / "h.csv").write_text(header + "\n" + ",".join(["0.5"] * n) + "\n")
    with pytest.raises(ValueError, match=pattern):
        load_poses(tmp_path / "h.csv")


def test_rotation_without_w_is_not_a_quaternion_and_other_columns_are_ignored():
    plan = plan_columns(["x", "y", "z", "rot_x", "rot_y", "rot_z", "index", "max", "w"], "h")
    assert plan.positions == [0, 1, 2] and plan.quaternions is None


def test_time_unit_rule():
    ns = np.array([1403636580838555648, 1403636580843555648], dtype=np.int64)
    t, origin = to_relative_seconds(ns, None, "t", "f")  # magnitude: nanoseconds
    assert origin == 1403636580.0 and t.tolist() == [0.838555648, 0.843555648]
    t, origin = to_relative_seconds(np.array([1500, 2500]), "ms", "t", "f")
    assert origin == 1.0 and t.tolist() == [0.5, 1.5]
    t, origin = to_relative_seconds(np.array([3, 4]), None, "t", "f")  # small integers: seconds
    assert origin == 0.0 and t.tolist() == [3.0, 4.0]
    with pytest.raises(ValueError, match=r"cannot tell the unit of time column 't'.*\[ns\]"):
        to_relative_seconds(np.array([1_600_000_000_000]), None, "t", "f")  # ms? us? ns?
    # absolute float seconds get a whole-second origin; the subtraction is exact
    stamps = np.array([1305031102.175304, 1305031102.211214])
    t, origin = to_relative_seconds(stamps, None, "t", "f")
    assert origin == 1305031102.0 and np.array_equal(t + origin, stamps)
    t, origin = to_relative_seconds(np.array([2.0e9, 3.5e9]), "ns", "t", "f")  # float ns
    assert origin == 0.0 and t.tolist() == [2.0, 3.5]


# ------------------------------------------------------------------ TUM
def tum_like(n=30, seed=1):
    rng = np.random.default_rng(seed)
    t = 1305031102.175304 + np.cumsum(rng.uniform(0.03, 0.04, n))
    return PoseData(rng.normal(size=(n, 3)), Q.random(n, rng), time=t)


def test_tum_round_trip_and_scalar_last_on_disk(tmp_path):
    data = tum_like()
    save_poses(tmp_path / "groundtruth.txt", data, format="tum")
    rows = [r for r in (tmp_path / "groundtruth.txt").read_text().splitlines()
            if not r.startswith("#")]
    first = np.array(rows[0].split(), dtype=float)
    assert np.array_equal(first[4:], data.quaternions[0, [1, 2, 3, 0]])  # qx qy qz qw
    back = load_poses(tmp_path / "groundtruth.txt")  # a .txt of 8 numbers a line: TUM
    assert back.time_origin == 1305031102.0
    assert np.array_equal(back.time + back.time_origin, data.time)  # absolute stamps exact
    assert np.array_equal(back.positions, data.positions)
    assert np.array_equal(back.quaternions, data.quaternions)
    save_poses(tmp_path / "again.tum", back)
    assert (tmp_path / "again.tum").read_text() == (tmp_path / "groundtruth.txt").read_text()


# ---------------------------------------------------------------- KITTI
def kitti_like(n=40, seed=2, digits=None):
    rng = np.random.default_rng(seed)
    R = Rotation.random(n, random_state=seed).as_matrix()
    t = np.cumsum(rng.normal(size=(n, 3)), axis=0)
    M = np.concatenate([R, t[:, :, None]], axis=2).reshape(n, 12)
    fmt = (lambda v: f"{v:.{digits}e}") if digits else repr
    return "\n".join(" ".join(fmt(v) for v in row) for row in M.tolist()) + "\n", R, t


def test_kitti_poses_as_published(tmp_path):
    """KITTI files print 6 digits (%e): rotations are slightly off and get projected."""
    text, R, t = kitti_like(digits=6)
    (tmp_path / "00.txt").write_text(text)
    data = load_poses(tmp_path / "00.txt")  # 12 numbers a line: KITTI
    assert data.time is None
    assert np.allclose(data.positions, t, rtol=1e-6, atol=1e-6)
    assert np.allclose(Q.to_matrix(data.quaternions), R, atol=2e-6)
    # agreement with scipy on the same (projected) matrices
    ref = Rotation.from_matrix(R).as_quat()[:, [3, 0, 1, 2]]
    assert np.allclose(np.abs(np.sum(ref * data.quaternions, axis=1)), 1, atol=1e-11)


def test_kitti_with_times_file_and_exact_positions(tmp_path):
    text, R, t = kitti_like()
    (tmp_path / "05.txt").write_text(text)
    times = np.arange(40) * 0.103
    (tmp_path / "times.txt").write_text("\n".join(f"{v:e}" for v in times) + "\n")
    data = load_poses(tmp_path / "05.txt", format="kitti")
    assert np.array_equal(data.positions, t)
    assert np.allclose(data.time, times, rtol=1e-6)
    assert np.allclose(Q.to_matrix(data.quaternions), R, atol=1e-15)
    (tmp_path / "times.txt").write_text("0.0\n0.1\n")
    with pytest.raises(ValueError, match=r"times.txt: 2 time stamps for 40 poses"):
        load_poses(tmp_path / "05.txt", format="kitti")


def test_kitti_round_trip(tmp_path):
    data = tum_like(n=25)
    save_poses(tmp_path / "traj.kitti", data)
    assert (tmp_path / "traj_times.txt").is_file()
    back = load_poses(tmp_path / "traj.kitti")
    assert np.array_equal(back.positions, data.positions)
    assert np.array_equal(back.time, data.time - 1305031102.0)
    assert back.time_origin == 1305031102.0
    assert np.max(np.abs(back.quaternions - data.quaternions)) < 4e-16  # via 3x3 matrices
    save_poses(tmp_path / "again.kitti", back)
    again = load_poses(tmp_path / "again.kitti")
    assert np.array_equal(again.positions, back.positions)
    assert np.max(np.abs(again.quaternions - back.quaternions)) < 4e-16


def test_nearest_rotation_is_the_polar_factor():
    """Agrees with the SVD polar decomposition U V^T on perturbed rotations."""
    from qgmm.data.kitti import nearest_rotations

    rng = np.random.default_rng(3)
    R = Rotation.random(500, random_state=3).as_matrix() + rng.normal(size=(500, 3, 3)) * 1e-4
    U, _, Vt = np.linalg.svd(R)
    X = nearest_rotations(R)
    # both are backward stable: they agree to a few tens of ulps (the SVD's own error)
    assert np.allclose(X, U @ Vt, rtol=0, atol=1e-14)
    gram = np.matmul(X.transpose(0, 2, 1), X)
    assert np.allclose(gram, np.eye(3), rtol=0, atol=5e-16)  # orthonormal to rounding
    assert np.all(np.linalg.det(X) > 0)
    exact = Rotation.random(5, random_state=4).as_matrix()
    assert np.array_equal(nearest_rotations(exact), exact)  # orthonormal already: untouched


@pytest.mark.parametrize("row, pattern", [
    ("2 0 0 1 0 1 0 2 0 0 1 3",
     r"line 3: the 3x3 part is not a rotation matrix \(\|\|R\^T R - I\|\| = 3"),
    ("-1 0 0 1 0 1 0 2 0 0 1 3", r"line 3: .*a reflection"),
    ("1 0 0 1 0 1 0 2 0 0 1", r"line 3: 11 fields, expected 12"),
    ("1 0 0 1 0 1 0 nan 0 0 1 3", r"line 3: field 8 \(ty\) is nan"),
])
def test_bad_kitti_rows_are_named(tmp_path, row, pattern):
    good = "1 0 0 0 0 1 0 0 0 0 1 0"
    (tmp_path / "bad.kitti").write_text(f"{good}\n{good}\n{row}\n")
    with pytest.raises(ValueError, match=pattern):
        load_poses(tmp_path / "bad.kitti")


def test_writers_refuse_what_the_format_cannot_hold(tmp_path):
    data = PoseData(quaternions=Q.random(3, 0))
    with pytest.raises(ValueError, match="KITTI needs positions and quaternions"):
        save_poses(tmp_path / "a.kitti", data)
    with pytest.raises(ValueError, match="unknown pose format 'bag' to write"):
        save_poses(tmp_path / "a.bag", data, format="bag")
    with pytest.raises(ValueError, match=r"unknown extension '.txt'.*format="):
        save_poses(tmp_path / "a.txt", data)


@pytest.mark.parametrize("arrow", [True, False], ids=["pyarrow", "pure"])
@pytest.mark.parametrize("fmt", ["csv", "tum", "kitti"])
def test_both_text_writers_round_trip_exactly(tmp_path, monkeypatch, arrow, fmt):
    """pyarrow's writer (the fast extra) and the pure one give the same numbers back, bit
    for bit, including extreme magnitudes, negative zero and integer demo labels."""
    from qgmm.data import text

    if arrow:
        pytest.importorskip("pyarrow")
    monkeypatch.setattr(text, "USE_PYARROW", arrow)
    rng = np.random.default_rng(3)
    n = 200
    positions = rng.normal(size=(n, 3)) * np.array([1e-300, 1.0, 1e300])
    positions[0] = [-0.0, 0.1, 1e-5]
    demo = np.arange(n) // 50 if fmt == "csv" else None  # only CSV holds demo labels
    data = PoseData(positions=positions, quaternions=Q.random(n, rng),
                    time=np.arange(n) * 0.1 + 0.123456789, demo=demo)
    path = tmp_path / f"poses.{fmt}"
    save_poses(path, data, format=fmt)
    back = load_poses(path, format=fmt)
    assert np.array_equal(back.positions, data.positions)
    assert np.array_equal(np.signbit(back.positions), np.signbit(data.positions))
    if fmt == "kitti":  # a rotation matrix on disk: the quaternion comes back to rounding
        dots = np.abs(np.sum(back.quaternions * data.quaternions, axis=1))
        assert np.allclose(dots, 1, atol=1e-15)
    else:
        assert np.array_equal(back.quaternions, data.quaternions)
        assert np.array_equal(back.time, data.time)
    if fmt == "csv":
        assert np.array_equal(back.demo, data.demo)
