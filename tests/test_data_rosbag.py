"""ROS 1 bags, ROS 2 bags (SQLite and MCAP, folders and zips) and bare MCAP files, written
with rosbags' own writers: every pose-carrying message type, topic and frame selection, errors."""

import builtins
import io
import shutil

import numpy as np
import pytest

from qgmm import quaternion as Q
from qgmm.data import PoseTopic, list_pose_topics, load_poses

rosbags = pytest.importorskip("rosbags")
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402

N = 12
T0 = 1_700_000_000_000_000_000  # ns


class Messages:
    """Messages of each pose type built from one set of poses, for a typestore."""

    def __init__(self, store, ros1):
        self.ts = get_typestore(store)
        if "tf2_msgs/msg/TFMessage" not in self.ts.types:  # not in rosbags' ROS 1 store
            self.ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                                "tf2_msgs/msg/TFMessage"))
        self.T = self.ts.types
        self.ros1 = ros1
        rng = np.random.default_rng(0)
        self.p = rng.normal(size=(N, 3))
        self.q = Q.random(N, rng)
        self.q[::3] *= -1  # either sign on disk
        self.stamps = T0 + 33_333_333 * np.arange(N, dtype=np.int64) + 7  # odd nanoseconds

    def header(self, i, frame):
        T = self.T
        stamp = T["builtin_interfaces/msg/Time"](sec=int(self.stamps[i] // 10**9),
                                                 nanosec=int(self.stamps[i] % 10**9))
        extra = {"seq": i} if self.ros1 else {}
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame, **extra)

    def pose(self, i, offset=0.0):
        T = self.T
        w, x, y, z = self.q[i].tolist()
        return T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](*(self.p[i] + offset).tolist()),
            orientation=T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w))

    def transform(self, i, parent, child, offset=0.0):
        T = self.T
        w, x, y, z = self.q[i].tolist()
        return T["geometry_msgs/msg/TransformStamped"](
            header=self.header(i, parent), child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](*(self.p[i] + offset).tolist()),
                rotation=T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)))

    def topics(self):
        """{topic: (msgtype, [message per row])}."""
        T = self.T
        cov = np.zeros(36)
        pose_stamped = [T["geometry_msgs/msg/PoseStamped"](header=self.header(i, "map"),
                                                           pose=self.pose(i)) for i in range(N)]
        with_cov = [T["geometry_msgs/msg/PoseWithCovarianceStamped"](
            header=self.header(i, "map"),
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=self.pose(i, 1.0),
                                                           covariance=cov)) for i in range(N)]
        twist = T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](0, 0, 0),
                                               angular=T["geometry_msgs/msg/Vector3"](0, 0, 0)),
            covariance=cov)
        odom = [T["nav_msgs/msg/Odometry"](
            header=self.header(i, "odom"), child_frame_id="base_link",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=self.pose(i, 2.0),
                                                           covariance=cov),
            twist=twist) for i in range(N)]
        single = [self.transform(i, "world", "camera", 3.0) for i in range(N)]
        tf = [T["tf2_msgs/msg/TFMessage"](transforms=[
            self.transform(i, "/world", "base", 4.0), self.transform(i, "base", "tool", 5.0)])
            for i in range(N)]
        return {"/pose": ("geometry_msgs/msg/PoseStamped", pose_stamped),
                "/amcl_pose": ("geometry_msgs/msg/PoseWithCovarianceStamped", with_cov),
                "/odom": ("nav_msgs/msg/Odometry", odom),
                "/camera": ("geometry_msgs/msg/TransformStamped", single),
                "/tf": ("tf2_msgs/msg/TFMessage", tf)}

    def serialize(self, msg, msgtype):
        if self.ros1:
            return self.ts.serialize_ros1(msg, msgtype)
        return self.ts.serialize_cdr(msg, msgtype)

    def write(self, writer, only=None):
        for topic, (msgtype, msgs) in self.topics().items():
            if only is not None and topic not in only:
                continue
            conn = writer.add_connection(topic, msgtype, typestore=self.ts)
            for i, msg in enumerate(msgs):
                writer.write(conn, int(self.stamps[i]) + 1000, self.serialize(msg, msgtype))


def write_ros2(path, storage=StoragePlugin.SQLITE3, only=None):
    m = Messages(Stores.ROS2_HUMBLE, ros1=False)
    with Writer(path, version=9, storage_plugin=storage) as w:
        m.write(w, only)
    return m


def write_ros1(path, only=None):
    m = Messages(Stores.ROS1_NOETIC, ros1=True)
    with Writer1(path) as w:
        m.write(w, only)
    return m


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("bags")
    out = {"ros1": root / "run.bag", "ros2": root / "run_db3", "mcap_dir": root / "run_mcap"}
    m = write_ros1(out["ros1"])
    write_ros2(out["ros2"])
    write_ros2(out["mcap_dir"], StoragePlugin.MCAP)
    out["mcap"] = next(out["mcap_dir"].glob("*.mcap"))
    shutil.make_archive(str(root / "run_db3"), "zip", root, "run_db3")  # folder inside the zip
    out["zip"] = root / "run_db3.zip"
    return out, m


KINDS = ["ros1", "ros2", "mcap_dir", "mcap", "zip"]


def check(data, m, offset):
    assert len(data) == N
    assert np.array_equal(data.positions, m.p + offset)
    assert np.allclose(np.abs(np.sum(data.quaternions * m.q, axis=1)), 1, rtol=0, atol=1e-15)
    assert np.all(data.quaternions[:, 0] >= 0)
    # header stamps, exactly to the nanosecond
    assert data.time_origin == float(T0 // 10**9)
    ns = np.round(data.time * 1e9).astype(np.int64) + int(data.time_origin) * 10**9
    assert np.array_equal(ns, m.stamps)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("topic, offset", [("/pose", 0.0), ("/amcl_pose", 1.0), ("/odom", 2.0),
                                           ("/camera", 3.0)])
def test_each_message_type_in_each_container(bags, kind, topic, offset):
    paths, m = bags
    check(load_poses(paths[kind], topic=topic), m, offset)


@pytest.mark.parametrize("kind", KINDS)
def test_tf_frame_pairs(bags, kind):
    paths, m = bags
    check(load_poses(paths[kind], topic="/tf", parent_frame="world", child_frame="base"), m, 4.0)
    check(load_poses(paths[kind], topic="/tf", child_frame="tool"), m, 5.0)
    with pytest.raises(ValueError, match=r"several frame pairs \(base -> tool, world -> base\)"):
        load_poses(paths[kind], topic="/tf")
    with pytest.raises(ValueError, match=r"no poses for parent frame 'map'.*world -> base"):
        load_poses(paths[kind], topic="/tf", parent_frame="map")


def test_list_pose_topics_and_ambiguous_or_missing_topics(bags):
    paths, _ = bags
    expected = [PoseTopic("/amcl_pose", "geometry_msgs/msg/PoseWithCovarianceStamped", N),
                PoseTopic("/camera", "geometry_msgs/msg/TransformStamped", N),
                PoseTopic("/odom", "nav_msgs/msg/Odometry", N),
                PoseTopic("/pose", "geometry_msgs/msg/PoseStamped", N),
                PoseTopic("/tf", "tf2_msgs/msg/TFMessage", N)]
    for kind in KINDS:
        assert list_pose_topics(paths[kind]) == expected
    with pytest.raises(ValueError, match=r"several pose topics; choose one with topic=.*"
                       r"/odom \(nav_msgs/Odometry, 12 messages\)"):
        load_poses(paths["ros1"])
    with pytest.raises(ValueError, match=r"no pose topic '/nope'; pose topics: /amcl_pose"):
        load_poses(paths["ros2"], topic="/nope")


def test_a_single_pose_topic_needs_no_topic(tmp_path):
    m = write_ros2(tmp_path / "one", only={"/odom"})
    check(load_poses(tmp_path / "one"), m, 2.0)
    m = write_ros1(tmp_path / "one.bag", only={"/pose"})
    check(load_poses(tmp_path / "one.bag"), m, 0.0)


def test_uploads_as_file_objects(bags):
    """The app hands over bytes: a .bag, a .mcap and a zipped ROS 2 folder."""
    paths, m = bags
    for kind in ("ros1", "mcap", "zip"):
        raw = paths[kind].read_bytes()
        check(load_poses(io.BytesIO(raw), topic="/pose"), m, 0.0)  # by content
        named = io.BytesIO(raw)
        named.name = paths[kind].name
        check(load_poses(named, topic="/odom"), m, 2.0)
        assert len(list_pose_topics(io.BytesIO(raw))) == 5


def test_not_a_bag(tmp_path):
    (tmp_path / "fake.bag").write_bytes(b"#ROSBAG V2.0\nthis is not a bag")
    with pytest.raises(ValueError, match="fake.bag: not a readable ROS bag"):
        load_poses(tmp_path / "fake.bag")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="not a file"):
        load_poses(tmp_path / "empty")


def test_missing_rosbags_names_the_extra(bags, monkeypatch):
    paths, _ = bags
    real_import = builtins.__import__

    def no_rosbags(name, *args, **kwargs):
        if name.startswith("rosbags"):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_rosbags)
    with pytest.raises(ValueError, match=r"pip install 'qgmm\[ros\]'") as info:
        load_poses(paths["ros1"], topic="/pose")
    assert isinstance(info.value, ImportError)


def test_cli_fit_and_info_on_a_bag(bags, tmp_path, capsys):
    from qgmm.cli import main

    paths, _ = bags
    assert main(["fit", str(paths["ros1"]), "--topic", "/pose", "-k", "2",
                 "-o", str(tmp_path / "m.json"), "-q"]) == 0
    assert (tmp_path / "m.json").is_file()
    capsys.readouterr()
    assert main(["info", str(paths["ros2"]), "--topic", "/tf", "--parent-frame", "world",
                 "--child-frame", "base"]) == 0
    out = capsys.readouterr().out
    assert "12 poses" in out and "time_origin 1700000000.0" in out
    assert main(["fit", str(paths["ros1"]), "-k", "2", "-o", str(tmp_path / "n.json")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("qgmm: error:") and "several pose topics" in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "n.json").exists()


@pytest.mark.parametrize("ros1", [False, True])
def test_numpy_decoder_agrees_with_rosbags_deserialisation(tmp_path, monkeypatch, ros1):
    """Fixed-layout types are decoded from the raw bytes with numpy; the result must be the
    one rosbags' own deserialiser gives, with frame ids of different lengths (CDR padding)."""
    from qgmm.data import rosbag as rb

    m = Messages(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE, ros1=ros1)
    T = m.T
    frames = ["a", "abcde", "ab", "abcdefgh"]
    cov = np.zeros(36)
    twist = T["geometry_msgs/msg/TwistWithCovariance"](
        twist=T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](1, 2, 3),
                                           angular=T["geometry_msgs/msg/Vector3"](4, 5, 6)),
        covariance=np.arange(36.0))
    topics = {
        "/pose": ("geometry_msgs/msg/PoseStamped",
                  [T["geometry_msgs/msg/PoseStamped"](header=m.header(i, frames[i % 4]),
                                                      pose=m.pose(i)) for i in range(N)]),
        "/cov": ("geometry_msgs/msg/PoseWithCovarianceStamped",
                 [T["geometry_msgs/msg/PoseWithCovarianceStamped"](
                     header=m.header(i, frames[i % 4]),
                     pose=T["geometry_msgs/msg/PoseWithCovariance"](
                         pose=m.pose(i), covariance=np.arange(36.0))) for i in range(N)]),
        "/odom": ("nav_msgs/msg/Odometry",
                  [T["nav_msgs/msg/Odometry"](
                      header=m.header(i, frames[i % 4]), child_frame_id=frames[(i + 1) % 4],
                      pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=m.pose(i),
                                                                     covariance=cov),
                      twist=twist) for i in range(N)]),
        "/tf1": ("geometry_msgs/msg/TransformStamped",
                 [m.transform(i, frames[i % 4], frames[(i + 2) % 4]) for i in range(N)]),
    }
    path = tmp_path / ("mixed.bag" if ros1 else "mixed")
    with (Writer1(path) if ros1 else Writer(path, version=9)) as w:
        for topic, (msgtype, msgs) in topics.items():
            conn = w.add_connection(topic, msgtype, typestore=m.ts)
            for i, msg in enumerate(msgs):
                w.write(conn, int(m.stamps[i]), m.serialize(msg, msgtype))
    decoded = []
    real = rb._decode_fixed
    monkeypatch.setattr(rb, "_decode_fixed", lambda *a, **k: decoded.append(real(*a, **k))
                        or decoded[-1])
    for topic in topics:
        fast = load_poses(path, topic=topic, parent_frame="abcde")
        assert decoded[-1] is not None, topic  # the numpy decoder did the work
        with monkeypatch.context() as patch:
            patch.setattr(rb, "_FIXED_TAIL", {})
            slow = load_poses(path, topic=topic, parent_frame="abcde")
        rows = np.arange(1, N, 4)
        for data in (fast, slow):
            assert np.array_equal(data.positions, m.p[rows]), topic
            ns = np.round(data.time * 1e9).astype(np.int64) + int(data.time_origin) * 10**9
            assert np.array_equal(ns, m.stamps[rows]), topic
        assert np.array_equal(fast.quaternions, slow.quaternions), topic
    child = load_poses(path, topic="/odom", parent_frame="abcde", child_frame="ab")
    assert len(child) == len(rows)
