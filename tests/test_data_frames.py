"""DataFrames and scipy Rotations: conversions both ways, and QGMM.fit on a DataFrame."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from qgmm import QGMM, Space
from qgmm import quaternion as Q
from qgmm.data import PoseData, samples_from_dataframe

pd = pytest.importorskip("pandas")


def make(n=60, seed=0):
    rng = np.random.default_rng(seed)
    return PoseData(rng.normal(size=(n, 3)), Q.random(n, rng), time=np.arange(n) * 0.5,
                    demo=np.arange(n) // 20, joints=rng.normal(size=(n, 2)), name="d",
                    time_origin=1700000000.0)


def test_dataframe_round_trip_is_exact():
    data = make()
    frame = data.to_dataframe()
    assert list(frame.columns) == ["t", "x", "y", "z", "qw", "qx", "qy", "qz", "demo",
                                   "joint0", "joint1"]
    assert frame.attrs["time_origin"] == 1700000000.0
    back = PoseData.from_dataframe(frame, name="d")
    for key in ("positions", "quaternions", "time", "demo", "joints"):
        assert np.array_equal(getattr(back, key), getattr(data, key)), key
    assert back.time_origin == data.time_origin


def test_dataframe_columns_by_name_in_any_scheme_and_order():
    data = make(n=10)
    q = data.quaternions
    frame = pd.DataFrame({"q_RS_z": q[:, 3], "p_RS_R_y": data.positions[:, 1],
                          "label": ["a"] * 10, "q_RS_w": -q[:, 0], "p_RS_R_x": data.positions[:, 0],
                          "q_RS_x": -q[:, 1], "p_RS_R_z": data.positions[:, 2],
                          "q_RS_y": -q[:, 2]})
    frame["q_RS_z"] *= -1  # the whole quaternion negated: the same orientation
    back = PoseData.from_dataframe(frame)
    assert np.array_equal(back.positions, data.positions)
    assert np.array_equal(back.quaternions, data.quaternions)
    with pytest.raises(ValueError, match="no pose columns"):
        PoseData.from_dataframe(pd.DataFrame({"a": [1.0]}))
    with pytest.raises(ValueError, match="expected a pandas DataFrame"):
        PoseData.from_dataframe({"x": [1.0]})


def test_datetime_column_becomes_seconds_with_an_origin():
    stamps = pd.to_datetime([1403636580838555648, 1403636580843555648], unit="ns")
    frame = pd.DataFrame({"timestamp": stamps, "x": [0.0, 1.0], "y": [0.0, 0.0],
                          "z": [0.0, 0.0]})
    data = PoseData.from_dataframe(frame)
    assert data.time_origin == 1403636580.0
    assert data.time.tolist() == [0.838555648, 0.843555648]


def test_rotations_agree_with_scipy_both_ways():
    data = make()
    rot = data.rotations()
    assert len(rot) == len(data)
    # scipy's scalar-last quaternions are ours reordered (up to sign)
    ref = rot.as_quat()[:, [3, 0, 1, 2]]
    assert np.allclose(np.abs(np.sum(ref * data.quaternions, axis=1)), 1, rtol=0, atol=1e-15)
    # and the matrices agree with ours
    assert np.allclose(rot.as_matrix(), Q.to_matrix(data.quaternions), atol=1e-15)
    R = Rotation.from_euler("xyz", [[0, 0, 90], [180, 0, 0]], degrees=True)
    back = PoseData.from_rotations(R, positions=np.zeros((2, 3)))
    assert np.allclose(back.quaternions, [[np.sqrt(0.5), 0, 0, np.sqrt(0.5)], [0, 1, 0, 0]],
                       atol=1e-15)
    one = PoseData.from_rotations(Rotation.from_rotvec([0, 0.1, 0]))
    assert one.quaternions.shape == (1, 4)
    # round trip through scipy: scipy renormalises, so equal to rounding
    assert np.allclose(PoseData.from_rotations(rot).quaternions, data.quaternions, rtol=0,
                       atol=4e-16)
    with pytest.raises(ValueError, match="expected a scipy Rotation"):
        PoseData.from_rotations(data.quaternions)
    with pytest.raises(ValueError, match="no orientations"):
        PoseData(positions=np.zeros((2, 3))).rotations()


def test_qgmm_fit_accepts_a_dataframe_by_column_names():
    data = make(n=300, seed=3)
    space = Space(position=3, orientation="quaternion")
    frame = data.to_dataframe()[["qz", "demo", "y", "qw", "x", "qx", "z", "qy"]]  # shuffled
    a = QGMM(space, 3, random_state=0, max_iter=20).fit(frame)
    b = QGMM(space, 3, random_state=0, max_iter=20).fit(data.to_array(space))
    assert np.array_equal(a.means_, b.means_)
    assert np.array_equal(a.score_samples(frame), b.score_samples(data.to_array(space)))
    # a general space: its own column names
    general = Space(speed=1, position=2)
    X = np.random.default_rng(0).normal(size=(50, 3))
    frame = pd.DataFrame(X, columns=general.column_names())
    assert np.array_equal(samples_from_dataframe(frame, general), X)
    with pytest.raises(ValueError, match=r"missing columns \['speed'\]"):
        QGMM(general, 2).fit(frame.drop(columns="speed"))
