"""Query logic: modes, agreement with QGMM.regress, sign invariance, 'outside the data'."""

import json

import numpy as np
import pytest

from app import query
from app.sources import synthetic_helix
from qgmm import QGMM, Space


@pytest.fixture(scope="module")
def fitted():
    data = synthetic_helix(2000)
    names = ("time", "position", "orientation")
    space = Space(time=1, position=3, orientation="quaternion")
    model = QGMM(space, 6, random_state=0).fit(data.array(names))
    return data, model


def test_modes_depend_on_the_variables():
    assert query.available_modes(("position", "orientation")) == [
        query.POS_TO_ORI, query.ORI_TO_POS, query.DENSITY]
    assert query.TIME_TO_POSE in query.available_modes(("time", "orientation"))
    assert query.available_modes(("position",)) == [query.DENSITY]
    assert query.mode_variables(query.POS_TO_ORI, ("time", "position", "orientation")) == (
        ("time", "position"), ("orientation",))
    assert query.mode_variables(query.TIME_TO_POSE, ("time", "position", "orientation")) == (
        ("time",), ("position", "orientation"))
    with pytest.raises(ValueError, match="unknown query mode"):
        query.mode_variables("sideways", ("position",))


def test_position_query_equals_regress_and_reports_sigma(fitted):
    data, model = fitted
    i = 700
    p, q, t = data.positions[i], data.quaternions[i], data.time[i]
    ref = query.reference_log_density(model, ("time", "position"),
                                      data.array(("time", "position")))
    res = query.run_query(model, query.POS_TO_ORI, p, q, t, ref)
    direct = model.regress({"time": t, "position": p}, output="orientation")
    np.testing.assert_allclose(res.mean["orientation"], direct.mean)
    np.testing.assert_allclose(res.cov_rotation, direct.covariance)
    assert res.draw_wxyz is not None and res.draw_position.tolist() == list(p)
    assert not res.outside and res.percentile > 5
    text = query.readout(res)
    assert "Quaternion [w, x, y, z]" in text and "1σ angle" in text and "Responsibilities" in text
    sigma = np.degrees(np.sqrt(np.linalg.eigvalsh(direct.covariance)[-1]))
    assert f"{sigma:.2f}°" in text


def test_far_query_is_outside_the_data(fitted):
    data, model = fitted
    ins = ("time", "position")
    ref = query.reference_log_density(model, ins, data.array(ins))
    res = query.run_query(model, query.POS_TO_ORI, np.array([3.0, 3.0, 3.0]),
                          np.array([1.0, 0, 0, 0]), 0.5, ref)
    assert res.outside and res.percentile == 0.0
    assert "**outside the reachable space**" in query.readout(res, "the reachable space")


def test_orientation_query_does_not_depend_on_the_quaternion_sign(fitted):
    data, model = fitted
    q, t = data.quaternions[300], data.time[300]
    a = query.run_query(model, query.ORI_TO_POS, np.zeros(3), q, t)
    b = query.run_query(model, query.ORI_TO_POS, np.zeros(3), -q, t)
    np.testing.assert_allclose(a.mean["position"], b.mean["position"], atol=1e-12)
    np.testing.assert_allclose(a.cov_position, b.cov_position, atol=1e-14)
    assert a.log_density == pytest.approx(b.log_density)
    assert "1σ length" in query.readout(a)


def test_time_and_density_modes(fitted):
    data, model = fitted
    res = query.run_query(model, query.TIME_TO_POSE, np.zeros(3), np.array([1.0, 0, 0, 0]), 0.25)
    direct = model.regress({"time": 0.25}, output=["position", "orientation"])
    np.testing.assert_allclose(res.mean["position"], direct["position"])
    np.testing.assert_allclose(res.draw_wxyz, direct["orientation"])
    p, q, t = data.positions[5], data.quaternions[5], data.time[5]
    dens = query.run_query(model, query.DENSITY, p, q, t)
    X = np.concatenate([[t], p, q])[None]
    assert dens.log_density == pytest.approx(model.score_samples(X)[0])
    np.testing.assert_allclose(dens.responsibilities, model.predict_proba(X)[0])
    doc = json.loads(dens.to_json())
    assert doc["format"] == "qgmm-query" and doc["outputs"] == {}
    doc = json.loads(res.to_json())
    assert len(doc["outputs"]["orientation"]) == 4 and len(doc["covariance"]) == 6


def test_time_origin_wording_says_first_sample_only_when_it_is(fitted):
    data, model = fitted
    args = (model, query.POS_TO_ORI, data.positions[5], data.quaternions[5], 0.2)
    first = query.readout(query.run_query(*args, time_origin=1.7e9, origin_is_first=True))
    assert "t = 0 is the first sample, absolute 1700000000.000 s" in first
    later = query.readout(query.run_query(*args, time_origin=1.7e9, origin_is_first=False))
    assert "first sample" not in later and "t = 0 is absolute 1700000000.000 s" in later


def test_density_wording_is_about_the_model_at_the_data(fitted):
    data, model = fitted
    ref = query.reference_log_density(model, ("time", "position"),
                                      data.array(("time", "position")))
    inside = query.run_query(model, query.POS_TO_ORI, data.positions[9], data.quaternions[9],
                             data.time[9], ref)
    line = query.density_line(inside)
    assert line.startswith("- Model density of the inputs: log p =")
    assert f"higher than at {inside.percentile:.0f}% of the data's points" in line
    assert "inside the data as modelled" in line


def test_density_percentile_counts_ties_half():
    ref = np.array([1.0, 2.0, 2.0, 3.0])
    assert query.density_percentile(ref, 2.0) == 50.0
    assert query.density_percentile(ref, 2.0 * (1 - 1e-13)) == 50.0  # round-off is a tie
    assert query.density_percentile(ref, 2.5) == 75.0
    assert query.density_percentile(ref, 0.0) == 0.0 and query.density_percentile(ref, 5.0) == 100.0


def test_a_query_at_the_pose_of_a_link_that_never_moves_is_inside_its_reachable_space():
    """panda_link0 is fixed to the root: its samples are one pose, so every data point has
    the same density; a query at exactly that pose (forward kinematics at any joints) is
    inside, the readout says the link does not move, and a query elsewhere is outside."""
    from app.sources import RobotSource, fixed_link_note, load_robot, sample_robot
    from qgmm.assets import default_robot

    path = default_robot()
    robot = load_robot(path)
    source = RobotSource(robot, path, "panda_link0", 500)
    with pytest.warns(UserWarning, match="panda_link0 does not move"):
        data = sample_robot(source)
    assert np.ptp(data.positions, axis=0).max() == 0.0
    names = ("position", "orientation")
    model = QGMM(Space(position=3, orientation="quaternion"), 2, random_state=0).fit(
        data.array(names))
    ref = query.reference_log_density(model, ("position",), data.array(("position",)))
    p, wxyz = robot.fk(robot.random_configurations(1, rng=1)[0], "panda_link0")
    res = query.run_query(model, query.POS_TO_ORI, np.asarray(p).reshape(3),
                          np.asarray(wxyz).reshape(4), 0.0, ref)
    assert not res.outside and res.percentile == 50.0
    text = query.readout(res, "the reachable space")
    assert "outside" not in text and "inside the reachable space" in text
    far = query.run_query(model, query.POS_TO_ORI, np.asarray(p).reshape(3) + 0.05,
                          np.asarray(wxyz).reshape(4), 0.0, ref)
    assert far.outside and far.percentile == 0.0
    note = fixed_link_note(source)
    assert note is not None and "panda_link0 does not move" in note and "single pose" in note
    assert fixed_link_note(RobotSource(robot, path, robot.default_link, 500)) is None
