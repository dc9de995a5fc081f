"""qgmm.place_base: base poses on a floor grid, checked against a brute-force IK grid."""

import numpy as np
import pytest
from reach_robots import TOL, ur3_pair
from scipy.spatial.transform import Rotation

from qgmm import Space
from qgmm.assets import object_grasps
from qgmm.data import load_poses
from qgmm.placement import place_base, to_base, world_grasps

SPACE = Space(position=3, orientation="quaternion")


@pytest.fixture(scope="module")
def ur3():
    return ur3_pair()


@pytest.fixture(scope="module")
def grasps():
    G = load_poses(object_grasps("box")).to_array(SPACE)
    return G[np.random.default_rng(0).choice(len(G), 16, replace=False)]


def _scipy_to_base(W, base, height):
    """The frame change by scipy's Rotation (an independent reference for to_base)."""
    R = Rotation.from_euler("z", base[2])
    P = R.inv().apply(W[:, :3] - [base[0], base[1], height])
    q = (R.inv() * Rotation.from_quat(np.roll(W[:, 3:], -1, axis=1))).as_quat()
    q = np.roll(q, 1, axis=1)
    return np.column_stack([P, np.where(q[:, :1] < 0, -q, q)])


def test_frames_against_scipy(grasps):
    r = Rotation.from_rotvec([0.3, 0.2, 1.0]).as_quat()[[3, 0, 1, 2]]
    pose = np.array([0.3, -0.2, 0.4, *r])
    W = world_grasps(grasps, pose)
    R = Rotation.from_quat(pose[[4, 5, 6, 3]])
    assert np.allclose(W[:, :3], R.apply(grasps[:, :3]) + pose[:3])
    base = np.array([0.5, 0.1, 2.0])
    assert np.allclose(to_base(W, base, 0.3), _scipy_to_base(W, base, 0.3), atol=1e-12)


def test_grid_scores_are_the_max_probability(ur3, grasps):
    """Each grid cell: the largest calibrated probability over the grasps in that base's
    frame, grasps beyond the arm's reach (shoulder distance) counting as 0."""
    from qgmm.reach_model import FAR_MARGIN as MARGIN

    _, model = ur3
    reach = model.meta["max_radius"] + TOL[0] + MARGIN
    pose = [0.6, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0]
    res = place_base(model, grasps, pose, (0.0, 0.6, -0.3, 0.3), resolution=0.3, n_yaw=4,
                     max_grasps=100)
    W = world_grasps(grasps, pose)
    for iy, y in enumerate(res.ys):
        for ix, x in enumerate(res.xs):
            for k, yaw in enumerate(res.yaws):
                Wb = _scipy_to_base(W, [x, y, yaw], 0.0)
                far = np.linalg.norm(Wb[:, :3] - model.shoulder, axis=1) > reach
                p = np.where(far, 0.0, model.probability_ambient(Wb))
                assert res.scores[iy, ix, k] == pytest.approx(p.max(), abs=1e-9)
    assert np.array_equal(res.heat, res.scores.max(axis=2))
    assert np.all(np.diff(res.ranked_scores) <= 0)
    assert (res.scores > 0).any() and (res.scores == 0).any()   # both cases occur


def test_against_a_brute_force_ik_grid(ur3, grasps):
    """Where IK reaches some grasp from some base of the grid, place_base returns a base
    and grasp that IK reaches (FK of its joint vector is on the grasp)."""
    robot, model = ur3
    rng = np.random.default_rng(4)
    region, res_m, n_yaw = (-0.6, 0.6, -0.6, 0.6), 0.3, 4
    works, found = 0, 0
    for scene in range(3):
        yaw = rng.uniform(-np.pi, np.pi)
        pose = [rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(0.0, 0.4),
                np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        W = world_grasps(grasps, pose)
        xs = np.arange(region[0], region[1] + 1e-9, res_m)
        ys = np.arange(region[2], region[3] + 1e-9, res_m)
        bases = np.array([[x, y, k * 2 * np.pi / n_yaw] for y in ys for x in xs
                          for k in range(n_yaw)])
        T = np.concatenate([_scipy_to_base(W, b, 0.0) for b in bases])
        ok = np.asarray(robot.ik(T[:, :3], T[:, 3:], n_starts=4, random_state=scene,
                                 position_tol=TOL[0], angle_tol=TOL[1]).success)
        any_ok = bool(ok.any())
        res = place_base(model, grasps, pose, region, robot, resolution=res_m, n_yaw=n_yaw,
                         random_state=scene)
        if res.verified:
            p, q = robot.fk(res.joints)
            assert np.linalg.norm(p - res.grasp[:3]) <= TOL[0] + 1e-9
            target = _scipy_to_base(W[[res.grasp_index]], res.base, 0.0)[0]
            assert np.allclose(res.grasp, target, atol=1e-12)
        works += any_ok
        found += any_ok and res.verified
    assert works >= 2        # the scenes are not trivially out of reach
    assert found == works


def test_bad_input_and_cancel(ur3, grasps):
    _, model = ur3
    with pytest.raises(ValueError, match="region"):
        place_base(model, grasps, None, (1.0, 0.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="grasps"):
        place_base(model, np.zeros((3, 6)), None, (0.0, 1.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="ReachModel"):
        place_base(model.fk, grasps, None, (0.0, 1.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="10\\^7"):
        place_base(model, grasps, None, (0.0, 100.0, 0.0, 100.0), resolution=0.01)
    res = place_base(model, grasps, [0.3, 0, 0.2, 1, 0, 0, 0], (-1.0, 1.0, -1.0, 1.0),
                     resolution=0.05, callback=lambda done, total: True)
    assert np.isnan(res.scores).any() and not np.isnan(res.scores[0]).any()
