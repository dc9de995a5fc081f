"""qgmm.reach_model.ReachModel: calibrated P(reachable) checked against IK labels, its model
file, and reachable_grasps' IK-verified best grasp (Panda and UR3)."""

import numpy as np
import pytest
import reach_robots
from reach_robots import TOL, small_model, ur3_pair

from qgmm import QGMM, Space, reachable_grasps
from qgmm import quaternion as Q
from qgmm.assets import object_grasps
from qgmm.data import load_poses
from qgmm.reach_model import (
    Cancelled,
    ReachModel,
    candidates,
    haar_quaternions,
    isotonic_fit,
    load_reach_model,
    logistic_fit,
    quality,
    roc_auc,
)

SPACE = Space(position=3, orientation="quaternion")


@pytest.fixture(scope="module")
def panda():
    arm = reach_robots.robot("panda")
    return arm, small_model(arm)


@pytest.fixture(scope="module")
def ur3():
    return ur3_pair()


@pytest.fixture(scope="module")
def grasp_model():
    X = load_poses(object_grasps("box")).to_array(SPACE)
    return QGMM(SPACE, 4, random_state=0).fit(X)


def test_isotonic_fit_is_the_least_squares_monotone_fit():
    """Against the closed form on a small case and monotonicity on a random one."""
    x = np.array([0.0, 1.0, 2.0, 3.0])
    y = np.array([0.0, 1.0, 0.0, 1.0])
    kx, ky = isotonic_fit(x, y)
    assert np.allclose(np.interp(x, kx, ky), [0.0, 0.5, 0.5, 1.0])
    rng = np.random.default_rng(0)
    x = rng.standard_normal(3000)
    y = (rng.random(3000) < 1 / (1 + np.exp(-2 * x))).astype(float)
    kx, ky = isotonic_fit(x, y)
    assert np.all(np.diff(ky) >= 0) and np.all(np.diff(kx) >= 0)
    # pooled blocks keep the mean of the labels (a property of the L2 projection)
    full = isotonic_fit(x, y, max_knots=10**6)
    assert np.mean(np.interp(x, *full)) == pytest.approx(y.mean(), abs=1e-9)


def test_logistic_fit_recovers_known_weights():
    rng = np.random.default_rng(1)
    F = rng.standard_normal((40_000, 2)) * [1.0, 3.0] + [0.5, -1.0]
    true = np.array([1.5, -0.7, 0.3])
    y = (rng.random(40_000) < 1 / (1 + np.exp(-(F @ true[:2] + true[2])))).astype(float)
    assert np.allclose(logistic_fit(F, y, l2=0.0), true, atol=0.06)


def test_quality_measures_against_hand_counts():
    p = np.array([0.9, 0.8, 0.3, 0.6, 0.1])
    y = np.array([True, False, True, False, False])
    q = quality(p, y)
    assert q["accuracy"] == pytest.approx(2 / 5)
    assert q["precision"] == pytest.approx(1 / 3) and q["recall"] == pytest.approx(1 / 2)
    assert q["fpr"] == pytest.approx(2 / 3)
    assert roc_auc(np.array([0.9, 0.3]), np.array([0.8, 0.6, 0.1])) == pytest.approx(4 / 6)


def test_calibrated_against_fresh_ik_labels(ur3):
    """On fresh candidates of the fitting distribution, labelled by IK: the calibrated
    probability matches the IK frequency within each probability bin (ECE), it ranks well,
    and the stored quality agrees with the fresh measurement."""
    robot, model = ur3
    rng = np.random.default_rng(7)
    fk = robot.sample_reachable(5000, rng=8).to_array(SPACE)
    C = candidates(fk, 3000, rng, box=tuple(np.asarray(b) for b in model.meta["box"]))
    y = np.asarray(robot.ik(C[:, :3], C[:, 3:], n_starts=4, random_state=9,
                            position_tol=TOL[0], angle_tol=TOL[1]).success)
    p = model.probability(C[:, :3], C[:, 3:])
    q = quality(p, y)
    assert 0.2 < y.mean() < 0.8
    assert q["ece"] < 0.05, q
    assert q["auc"] > 0.85, q   # a small model (K = 8 from 2800 labels) still ranks
    assert abs(q["accuracy"] - model.quality["accuracy"]) < 0.05
    # the mean probability is the reachable share (calibration in the large)
    assert abs(p.mean() - y.mean()) < 0.03


def test_far_poses_are_unreachable_and_quaternion_sign_is_irrelevant(ur3):
    _, model = ur3
    rng = np.random.default_rng(3)
    q = haar_quaternions(50, rng)
    far = model.probability(np.full((50, 3), 5.0), q)
    assert np.all(far < 0.05)
    P = rng.uniform(-0.3, 0.3, (50, 3))
    assert np.array_equal(model.probability(P, q), model.probability(P, -q))
    assert model.probability(P[0], q[0]).shape == ()


def test_model_file_round_trip_and_plain_files(ur3, tmp_path):
    robot, model = ur3
    path = tmp_path / "ur3.reach.json"
    model.save(path)
    back = ReachModel.load(path)
    X = candidates(robot.sample_reachable(500, rng=1).to_array(SPACE), 500,
                   np.random.default_rng(2))
    assert np.array_equal(back.probability_ambient(X), model.probability_ambient(X))
    assert back.meta == model.meta and back.quality == model.quality
    assert back.meta["robot"] == robot.name and back.meta["link"] == robot.default_link
    assert back.meta["tolerance"] == list(TOL) and len(back.meta["kinematics_sha256"]) == 64
    back.check_robot(robot)
    with pytest.raises(ValueError, match="other kinematics"):
        back.check_robot(reach_robots.robot("panda"))
    assert model.size_bytes() == len(path.read_bytes())
    plain = tmp_path / "plain.json"
    model.fk.save(plain)
    assert isinstance(load_reach_model(plain), QGMM)   # old files still load
    with pytest.raises(ValueError, match="plain model file"):
        ReachModel.load(plain)
    bad = tmp_path / "bad.json"
    doc = model.to_dict()
    doc["calibration"]["knots_y"] = doc["calibration"]["knots_y"][::-1]
    import json

    bad.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="bad.json: calibration knots"):
        ReachModel.load(bad)
    del doc["mixtures"]
    bad.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="missing key 'mixtures'"):
        ReachModel.load(bad)
    for part, key, value, message in (
            ("axis", "direction", [0.0, 0.0, 2.0], "axis.direction must be a unit vector"),
            ("wrist_circle", "radius", -0.1, "wrist_circle.radius"),
            ("wrist_circle", "centre", [0.0, float("nan"), 0.0], "wrist_circle.centre"),
            ("wrist_range", "distance_max", "far", "wrist_range.distance_max")):
        doc = model.to_dict()
        doc[part][key] = value
        bad.write_text(json.dumps(doc))
        with pytest.raises(ValueError, match=f"bad.json: {message}"):
            ReachModel.load(bad)


def test_fit_checks_and_cancels():
    robot = reach_robots.robot("ur3")
    with pytest.raises(ValueError, match="n_candidates"):
        ReachModel.fit(robot, n_candidates=10)
    with pytest.raises(ValueError, match="tolerance"):
        ReachModel.fit(robot, tolerance=(0.002,))
    with pytest.raises(Cancelled):
        ReachModel.fit(robot, n_samples=1000, n_candidates=500,
                       callback=lambda stage, done, total: stage == "labelling")


def _object_poses(n, rng):
    P = np.column_stack([rng.uniform(-0.9, 0.9, n), rng.uniform(-0.9, 0.9, n),
                         rng.uniform(-0.3, 1.0, n)])
    return P, haar_quaternions(n, rng)


@pytest.mark.parametrize("which", ["panda", "ur3"])
def test_best_grasp_is_never_unverified(which, request, grasp_model):
    """At random object poses (many out of reach), the best grasp reported with a robot
    is reached by the robot: FK of its joint vector is on it within the tolerance; where
    none is reported, none of the IK-checked draws was reachable."""
    robot, model = request.getfixturevalue(which)
    rng = np.random.default_rng(11)
    P, R = _object_poses(12, rng)
    found = 0
    for t, r in zip(P, R, strict=True):
        res = reachable_grasps(model, grasp_model, t, r, n_samples=400, random_state=0,
                               robot=robot, verify=8)
        assert res.best_reachable == res.best_verified
        if res.best_reachable:
            found += 1
            assert res.best_joints is not None
            p, q = robot.fk(res.best_joints)
            assert np.linalg.norm(p - res.best_position) <= TOL[0] + 1e-9
            assert np.degrees(Q.angle(q, res.best_quaternion)) <= TOL[1] + 1e-6
        else:
            assert res.best_joints is None
    assert 0 < found < len(P)   # both cases occur


def test_best_grasp_verified_with_a_plain_mixture(ur3, grasp_model):
    robot, model = ur3
    res = reachable_grasps(model.fk, grasp_model, [0.3, 0.1, 0.2], [1, 0, 0, 0],
                           n_samples=400, random_state=0, robot=robot, verify=16)
    if res.best_reachable:
        p, _ = robot.fk(res.best_joints)
        assert np.linalg.norm(p - res.best_position) <= TOL[0] + 1e-9
    far = reachable_grasps(model.fk, grasp_model, [4.0, 0.0, 0.0], [1, 0, 0, 0],
                           n_samples=200, random_state=0, robot=robot)
    assert not far.best_reachable and far.best_joints is None


def test_calibrated_fraction_is_the_mean_probability(ur3, grasp_model):
    _, model = ur3
    res = reachable_grasps(model, grasp_model, [0.3, 0.1, 0.2], Q.from_rotvec([0, 1.0, 0]),
                           n_samples=800, random_state=4)
    assert np.isnan(res.threshold) and not res.best_verified
    assert res.fraction == pytest.approx(grasp_model.weights_ @ res.per_component)
    assert 0.0 <= res.fraction <= 1.0


def test_a_tool_frame_is_fitted_stored_and_verified(grasp_model, tmp_path):
    """A reach model of a TCP 0.1 m beyond the UR3's flange: stored in the file, used by
    the IK check, and the best grasp is where FK puts that tool frame."""
    from qgmm.kinematics import ToolFrame

    arm = reach_robots.robot("ur3")
    tcp = ToolFrame.from_rpy(arm.default_link, [0.1, 0.0, 0.0], [0.0, 0.3, 0.0])
    model = ReachModel.fit(arm, tcp=tcp, n_samples=4000, n_candidates=2000, n_components=6,
                           fk_components=4, random_state=1)
    model.save(tmp_path / "tcp.json")
    back = ReachModel.load(tmp_path / "tcp.json")
    assert back.tool_frame == tcp and back.meta["link"] == tcp.link
    with pytest.raises(ValueError, match="differ"):
        ReachModel.fit(arm, link="base_link", tcp=tcp)
    found = 0
    rng = np.random.default_rng(2)
    for t, r in zip(*_object_poses(6, rng), strict=True):
        res = reachable_grasps(back, grasp_model, t, r, n_samples=300, random_state=0,
                               robot=arm, verify=8)
        if res.best_verified:
            found += 1
            p, q = arm.fk(res.best_joints, tcp=tcp)
            assert np.linalg.norm(p - res.best_position) <= TOL[0] + 1e-9
            assert np.degrees(Q.angle(q, res.best_quaternion)) <= TOL[1] + 1e-6
    assert found > 0


def test_a_model_of_another_robot_is_refused(ur3, grasp_model):
    from qgmm import place_base

    _, model = ur3
    panda = reach_robots.robot("panda")
    with pytest.raises(ValueError, match="other kinematics"):
        reachable_grasps(model, grasp_model, [0.3, 0, 0.2], [1, 0, 0, 0], robot=panda)
    with pytest.raises(ValueError, match="other kinematics"):
        place_base(model, np.zeros((1, 7)) + [0, 0, 0, 1, 0, 0, 0], None, (0, 1, 0, 1), panda)


def test_direction_features_against_scipy(ur3):
    """The stack's direction features: the unit vector from the shoulder in the hand frame
    (scipy's inverse rotation applied to it), times the distance, squared, and its height."""
    from scipy.spatial.transform import Rotation

    from qgmm.reach_model import FEATURES

    _, model = ur3
    rng = np.random.default_rng(4)
    X = np.column_stack([rng.uniform(-0.5, 0.5, (50, 3)), haar_quaternions(50, rng)])
    F = model.features(X)
    assert F.shape == (50, len(FEATURES)) and model.n_features == len(FEATURES)
    d = X[:, :3] - model.shoulder
    r = np.linalg.norm(d, axis=1)
    u = d / r[:, None]
    v = Rotation.from_quat(X[:, [4, 5, 6, 3]]).inv().apply(u)
    np.testing.assert_allclose(F[:, 2], r)
    np.testing.assert_allclose(F[:, 4:7], v, atol=1e-12)
    np.testing.assert_allclose(F[:, 7:10], v * r[:, None], atol=1e-12)
    np.testing.assert_allclose(F[:, 10:13], v * v, atol=1e-12)
    np.testing.assert_allclose(F[:, 13:15], np.column_stack([u[:, 2], u[:, 2] * r]),
                               atol=1e-12)


def test_wrist_features_against_forward_kinematics(ur3):
    """The UR3's last two axes cross at the origin of its wrist_3_link: the wrist point that
    the hand pose places (scipy's rotation of the stored offset) is that link's FK position;
    the base axis is the vertical through the shoulder, so the axis radii are hypot(x, y)."""
    from scipy.spatial.transform import Rotation

    from qgmm.reach_model import base_axis, shoulder_point, wrist_point

    arm, model = ur3
    link = model.meta["link"]
    np.testing.assert_allclose(model.axis[0][:2], 0.0, atol=1e-12)
    np.testing.assert_allclose(model.axis[1], [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(model.shoulder[:2], 0.0, atol=1e-12)  # on the base axis
    np.testing.assert_allclose(model.shoulder, shoulder_point(arm, link))
    np.testing.assert_allclose(model.axis[0], base_axis(arm, link)[0])
    rng = np.random.default_rng(5)
    q = rng.uniform(arm.joint_limits[:, 0], arm.joint_limits[:, 1], (40, arm.n_joints))
    T = arm.fk_matrices(q, link)
    X = np.column_stack([T[:, :3, 3], Q.from_matrix(T[:, :3, :3])])
    W = X[:, :3] + Rotation.from_quat(X[:, [4, 5, 6, 3]]).apply(model.wrist)
    np.testing.assert_allclose(W, arm.fk_matrices(q, "wrist_3_link")[:, :3, 3], atol=1e-9)
    np.testing.assert_allclose(model.wrist, wrist_point(arm, link))
    F = model.features(X)
    rho = np.hypot(X[:, 0], X[:, 1])
    r_w = np.linalg.norm(W - model.shoulder, axis=1)
    rho_w = np.hypot(W[:, 0], W[:, 1])
    np.testing.assert_allclose(F[:, 15:21], np.column_stack(
        [rho, rho ** 2, r_w, r_w ** 2, rho_w, rho_w ** 2]), atol=1e-9)


def test_wrist_circle_features_against_forward_kinematics(ur3):
    """The UR3's wrist circle: centred on the wrist point about the last axis, through the
    origin of wrist_2_link at every configuration; its nearest and farthest shoulder
    distances against 3600 points placed on it with scipy's rotation about its axis."""
    from scipy.spatial.transform import Rotation

    from qgmm.reach_model import wrist_circle

    arm, model = ur3
    link = model.meta["link"]
    centre, normal, radius = model.circle
    np.testing.assert_allclose(centre, model.wrist, atol=1e-12)
    for got, want in zip(wrist_circle(arm, link), model.circle, strict=True):
        np.testing.assert_allclose(got, want)
    rng = np.random.default_rng(6)
    q = rng.uniform(arm.joint_limits[:, 0], arm.joint_limits[:, 1], (30, arm.n_joints))
    T = arm.fk_matrices(q, link)
    X = np.column_stack([T[:, :3, 3], Q.from_matrix(T[:, :3, :3])])
    hand = Rotation.from_quat(X[:, [4, 5, 6, 3]])
    C, A = X[:, :3] + hand.apply(centre), hand.apply(normal)
    elbow_side = arm.fk_matrices(q, "wrist_2_link")[:, :3, 3] - C
    np.testing.assert_allclose(np.linalg.norm(elbow_side, axis=1), radius, atol=1e-9)
    np.testing.assert_allclose(np.einsum("ij,ij->i", elbow_side, A), 0.0, atol=1e-9)
    F = model.features(X)
    for i in range(len(X)):
        start = np.cross(A[i], [1.0, 0.0, 0.0])
        start = radius * start / np.linalg.norm(start)
        turn = Rotation.from_rotvec(np.outer(np.linspace(0, 2 * np.pi, 3600), A[i]))
        d = np.linalg.norm(C[i] + turn.apply(start) - model.shoulder, axis=1)
        np.testing.assert_allclose(F[i, 21:23], [d.min(), d.max()], atol=1e-5)
        np.testing.assert_allclose(F[i, 23:25], [d.min() ** 2, d.max() ** 2], atol=1e-5)


def test_wrist_range_hinges_and_the_ur_shoulder_offset(ur3):
    """The wrist point of a UR stays at least its shoulder offset d4 from the base axis (the
    offsets along its parallel shoulder, elbow and wrist_1 axes: of the shoulder_lift, elbow
    and wrist_2 joints): the smallest axis radius among the fitted FK poses is d4 (to the
    sampling), and the hinge features are zero inside the stored range and grow linearly
    outside it."""
    arm, model = ur3
    joints = {j.name: j for j in arm.urdf.robot.joints}
    d4 = sum(np.asarray(joints[n].origin)[1, 3]
             for n in ("shoulder_lift_joint", "elbow_joint", "wrist_2_joint"))
    rho_min, r_max = model.wrist_range
    assert d4 - 1e-9 <= rho_min <= d4 + 0.005, (rho_min, d4)
    assert model.meta["max_radius"] - 0.2 < r_max <= model.meta["max_radius"] + 1e-9
    rng = np.random.default_rng(9)
    X = np.column_stack([rng.uniform(-0.8, 0.8, (200, 3)), haar_quaternions(200, rng)])
    F = model.features(X)
    r_w, rho_w = F[:, 17], F[:, 19]
    np.testing.assert_allclose(F[:, 25], np.where(rho_w < rho_min, rho_min - rho_w, 0.0))
    np.testing.assert_allclose(F[:, 26], np.where(r_w > r_max, r_w - r_max, 0.0))
    assert (F[:, 25] > 0).any() and (F[:, 26] > 0).any()


def test_version_2_files_with_fifteen_features_still_load(ur3, tmp_path):
    import json

    _, model = ur3
    doc = model.to_dict()
    assert doc["version"] == 3 and len(doc["calibration"]["coef"]) == 28
    doc["version"] = 2
    del doc["axis"], doc["wrist"], doc["wrist_circle"], doc["wrist_range"]
    doc["calibration"]["coef"] = doc["calibration"]["coef"][:15] + [0.5]
    doc["calibration"]["features"] = doc["calibration"]["features"][:15]
    (tmp_path / "v2.json").write_text(json.dumps(doc))
    old = ReachModel.load(tmp_path / "v2.json")
    X = np.column_stack([np.full((20, 3), 0.2), haar_quaternions(20, np.random.default_rng(0))])
    assert old.n_features == 15 and old.axis is None and old.wrist is None \
        and old.circle is None and old.wrist_range is None
    np.testing.assert_allclose(old.score(X), model.features(X)[:, :15] @ old.coef[:15] + 0.5)
    again = old.to_dict()
    assert again["version"] == 2 and "wrist" not in again and "wrist_circle" not in again
    assert again["calibration"] == doc["calibration"]
    doc["version"] = 3   # fifteen coefficients and no wrist are not a version 3 model
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="bad.json: .*calibration.coef"):
        ReachModel.load(tmp_path / "bad.json")
    doc["calibration"]["coef"] = model.to_dict()["calibration"]["coef"]
    doc["calibration"]["features"] = model.to_dict()["calibration"]["features"]
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="bad.json: missing key 'axis'"):
        ReachModel.load(tmp_path / "bad.json")


def test_version_1_files_with_four_features_still_load(ur3, tmp_path):
    import json

    _, model = ur3
    doc = model.to_dict()
    assert doc["version"] == 3 and len(doc["calibration"]["coef"]) == 28
    doc["version"] = 1
    del doc["axis"], doc["wrist"], doc["wrist_circle"], doc["wrist_range"]
    doc["calibration"]["coef"] = doc["calibration"]["coef"][:4] + [0.5]
    doc["calibration"]["features"] = doc["calibration"]["features"][:4]
    (tmp_path / "v1.json").write_text(json.dumps(doc))
    old = ReachModel.load(tmp_path / "v1.json")
    X = np.column_stack([np.full((20, 3), 0.2), haar_quaternions(20, np.random.default_rng(0))])
    assert old.n_features == 4 and old.features(X).shape == (20, 4)
    np.testing.assert_allclose(old.score(X), model.features(X)[:, :4] @ old.coef[:4] + 0.5)
    again = old.to_dict()
    assert again["version"] == 1 and again["calibration"] == doc["calibration"]
    (tmp_path / "again.json").write_text(json.dumps(again))
    assert ReachModel.load(tmp_path / "again.json").n_features == 4
    doc["version"] = 2   # four coefficients are not a version 2 model
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="bad.json: .*calibration.coef"):
        ReachModel.load(tmp_path / "bad.json")


def test_wrist_point_and_circle_of_the_panda_follow_its_last_axes():
    """On the Panda (last two axes 88 mm apart, a TCP 0.21 m beyond the wrist), at random
    configurations: the wrist point the hand pose places lies on the last joint's axis, at
    the foot of the common perpendicular to the second-last's; that joint's point nearest the
    third-last's axis lies on the wrist circle (joint axes from the URDF by FK)."""
    from scipy.spatial.transform import Rotation

    from qgmm.reach_model import wrist_circle, wrist_point

    arm = reach_robots.robot("panda")
    link = arm.default_link
    joints = {j.child: j for j in arm.urdf.robot.joints}
    names = [f"panda_link{i}" for i in (5, 6, 7)]
    wrist, (centre, normal, radius) = wrist_point(arm, link), wrist_circle(arm, link)
    rng = np.random.default_rng(8)
    for q in rng.uniform(arm.joint_limits[:, 0], arm.joint_limits[:, 1], (10, arm.n_joints)):
        lines = []
        for name in names:
            j = joints[name]
            W = arm.fk_matrices(q, j.parent) @ np.asarray(j.origin)
            lines.append((W[:3, 3], W[:3, :3] @ np.asarray(j.axis)))
        (p5, a5), (p6, a6), (p7, a7) = lines
        T = arm.fk_matrices(q, link)
        hand = Rotation.from_matrix(T[:3, :3])
        w = T[:3, 3] + hand.apply(wrist)
        off = w - p7
        np.testing.assert_allclose(off - (off @ a7) * a7, 0.0, atol=1e-9)   # on the last axis
        # the 6th axis is perpendicular to the 7th, so its points all project onto the 7th
        # at one point: the wrist point, nearest to the 6th axis
        assert abs(a6 @ a7) < 1e-9
        np.testing.assert_allclose((p6 - w) @ a7, 0.0, atol=1e-9)
        # the second-last axis's point nearest the third-last's: the Panda's 5th and 6th
        # axes cross, at the origin of link 6's joint
        off = p6 - p5
        np.testing.assert_allclose(off - (off @ a5) * a5, 0.0, atol=1e-9)
        c, n = T[:3, 3] + hand.apply(centre), hand.apply(normal)
        d = p6 - c
        np.testing.assert_allclose(d @ n, 0.0, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(d), radius, atol=1e-9)
    assert radius == pytest.approx(0.088, abs=1e-9)
