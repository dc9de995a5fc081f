"""reachable_grasps' verification: rank order by P(reachable), IK in growing batches until
one candidate is reached (bounded in candidates and time), the object's own grasps as
candidates, and IK's errors and tolerance in the result (UR3, small reach model)."""

import numpy as np
import pytest
from reach_robots import TOL, ur3_pair

from qgmm import QGMM, Space, reachable_grasps
from qgmm import quaternion as Q
from qgmm.assets import object_grasps
from qgmm.data import load_poses
from qgmm.experiments.grasping import move
from qgmm.reach import _verify

SPACE = Space(position=3, orientation="quaternion")


@pytest.fixture(scope="module")
def ur3():
    return ur3_pair()


@pytest.fixture(scope="module")
def box():
    data = load_poses(object_grasps("box"))
    own = np.column_stack([data.positions, data.quaternions])
    return QGMM(SPACE, 4, random_state=0).fit(data.to_array(SPACE)), own


def _reachable_pose(robot, seed):
    p, q = robot.fk(robot.random_configurations(1, rng=seed)[0])
    return np.concatenate([p, q])


def test_verification_goes_on_past_unreachable_batches(ur3):
    """Twenty unreachable rows (5 m away) then a reachable one: found at row 20 after the
    batches of 8 and 16 (24 rows tried), FK of its joints on it; with no time budget only
    the first batch is tried; with every row unreachable nothing is returned."""
    robot, model = ur3
    far = np.tile([5.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], (20, 1))
    target = _reachable_pose(robot, 3)
    rows = np.vstack([far, target, far[:10]])
    check = _verify(robot, model, rows, None, 4, np.random.default_rng(0), None, None, 60.0)
    assert check.hit == 20 and check.tried == 24 and check.tolerance == TOL
    assert check.joints is not None
    p, q = robot.fk(check.joints)
    assert np.linalg.norm(p - target[:3]) * 1000 == pytest.approx(check.error_mm, abs=1e-6)
    assert check.error_mm <= TOL[0] * 1000 and check.error_deg <= TOL[1]
    assert np.degrees(Q.angle(q, target[3:])) == pytest.approx(check.error_deg, abs=1e-5)
    short = _verify(robot, model, rows, None, 4, np.random.default_rng(0), None, None, 0.0)
    assert short.hit is None and short.joints is None and short.tried == 8
    none = _verify(robot, model, far, None, 4, np.random.default_rng(0), None, None, 60.0)
    assert none.hit is None and none.tried == 20
    assert none.error_mm > 1000   # the first row's best attempt: metres away


def test_candidates_rank_by_probability_and_the_best_is_one_of_them(ur3, box):
    """Without a robot the best candidate is the one of highest P(reachable) (the grasp
    density breaking ties) and it is that candidate moved to the object's pose."""
    robot, model = ur3
    gm, own = box
    t, r = np.array([0.25, 0.1, 0.15]), Q.from_rotvec([0.0, 0.4, 0.2])
    res = reachable_grasps(model, gm, t, r, n_samples=200, random_state=0, candidates=own)
    world = move(own[:, :3], own[:, 3:], t, r)
    prob = model.probability_ambient(world)
    i = res.best_index
    assert res.from_candidates and prob[i] == pytest.approx(prob.max())
    assert np.allclose(res.best_position, world[i, :3])
    assert Q.angle(res.best_quaternion, world[i, 3:]) < 1e-9
    assert res.tolerance is None and res.n_verified == 0 and np.isnan(res.best_position_error_mm)
    assert "not checked by IK" in res.summary()
    tied = np.flatnonzero(prob == prob[i])
    dens = gm.transform(r, t).score_samples(world[tied])
    assert dens.max() == pytest.approx(dens[list(tied).index(i)])


def test_verified_grasp_carries_ik_errors_and_tolerance(ur3, box):
    """Where one is reached, the best grasp is a candidate, FK of its joint vector is on it
    within the tolerance and the errors stored are FK's; the summary says so. Out of reach,
    nothing is claimed and every candidate up to ``verify`` was tried."""
    robot, model = ur3
    gm, own = box
    rng = np.random.default_rng(5)
    found = 0
    for _ in range(8):
        t = np.concatenate([rng.uniform(-0.35, 0.35, 2), rng.uniform(0.0, 0.4, 1)])
        r = Q.from_rotvec(rng.normal(0, 1.0, 3))
        res = reachable_grasps(model, gm, t, r, n_samples=200, random_state=0, robot=robot,
                               candidates=own[::10])
        assert res.tolerance == TOL and res.n_verified >= 1
        if not res.best_verified:
            continue
        found += 1
        p, q = robot.fk(res.best_joints)
        err_mm = np.linalg.norm(p - res.best_position) * 1000
        err_deg = np.degrees(Q.angle(q, res.best_quaternion))
        assert err_mm == pytest.approx(res.best_position_error_mm, abs=1e-6)
        assert err_deg == pytest.approx(res.best_angle_error_deg, abs=1e-5)
        assert err_mm <= TOL[0] * 1000 and err_deg <= TOL[1]
        world = move(own[::10][[res.best_index], :3], own[::10][[res.best_index], 3:], t, r)
        assert np.allclose(world[0, :3], res.best_position)
        text = res.summary()
        assert "reached by IK" in text and "tolerance 2 mm / 2 deg" in text
    assert found > 0
    far = reachable_grasps(model, gm, [4.0, 0, 0], [1, 0, 0, 0], n_samples=200, random_state=0,
                           robot=robot, candidates=own[:40], verify=30)
    assert not far.best_verified and not far.best_reachable and far.best_joints is None
    assert far.n_verified == 0 and "beyond the reach model's reach limit" in far.summary()
    # a plain mixture has no reach limit: every candidate up to `verify` is tried
    plain = reachable_grasps(model.fk, gm, [4.0, 0, 0], [1, 0, 0, 0], n_samples=200,
                             random_state=0, robot=robot, candidates=own[:40], verify=30)
    assert not plain.best_verified and plain.best_joints is None and plain.n_verified == 30


def test_candidates_are_checked(ur3, box):
    _, model = ur3
    gm, _ = box
    for bad, what in ((np.zeros((3, 6)), "G, 7"), (np.zeros((0, 7)), "G, 7"),
                      (np.zeros((2, 7)), "must not be zero"),
                      (np.array([[np.nan, 0, 0, 1, 0, 0, 0]]), "candidates")):
        with pytest.raises(ValueError, match=what):
            reachable_grasps(model, gm, [0.3, 0, 0.2], [1, 0, 0, 0], candidates=bad)
    with pytest.raises(ValueError, match="verify_seconds"):
        reachable_grasps(model, gm, [0.3, 0, 0.2], [1, 0, 0, 0], verify_seconds=-1)


def test_nothing_is_reachable_beyond_the_reach_limit(ur3):
    """Beyond ``reach_limit()`` P(reachable) is 0 and IK (16 starts) reaches none of 300
    poses there; inside it, P is the calibrated score, as without the limit."""
    from qgmm.reach_model import haar_quaternions

    robot, model = ur3
    rng = np.random.default_rng(8)
    n = 300
    d = rng.standard_normal((n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    limit = model.reach_limit()
    far = np.column_stack([model.shoulder + d * rng.uniform(limit, limit + 0.1, (n, 1)),
                           haar_quaternions(n, rng)])
    assert np.all(model.probability_ambient(far) == 0.0)
    ik = robot.ik(far[:, :3], far[:, 3:], n_starts=16, random_state=0, position_tol=TOL[0],
                  angle_tol=TOL[1])
    assert not np.any(ik.success)
    near = np.column_stack([model.shoulder + d * rng.uniform(0.0, limit, (n, 1)),
                            haar_quaternions(n, rng)])
    np.testing.assert_array_equal(model.probability_ambient(near),
                                  np.interp(model.score(near), *model.knots))
