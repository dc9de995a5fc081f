"""Numba forward kinematics against the numpy path (single and batched, every link)."""

import numpy as np
import pytest
from numba_threads import numba_threads
from test_robot import SYNTHETIC, erd

import qgmm
from qgmm import kernels
from qgmm.assets import default_robot
from qgmm.robot import Robot

pytest.importorskip("numba", reason="numba kernels need the optional extra qgmm[fast]")


@pytest.fixture(scope="module")
def robots(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "synthetic.urdf"
    path.write_text(SYNTHETIC)  # prismatic, mimic (with offset), fixed and branched joints
    return [Robot.from_urdf(path), Robot.from_urdf(default_robot(), load_meshes=False),
            Robot.from_urdf(erd("ur_description/urdf/ur5_robot.urdf"), load_meshes=False)]


def _fk_both(robot, q, link):
    out = {}
    for backend in ("numpy", "numba"):
        with qgmm.set_backend(backend):
            out[backend] = robot.fk(q, link)
    return out["numpy"], out["numba"]


def test_fk_of_every_link_equals_the_numpy_path(robots):
    for robot in robots:
        rng = np.random.default_rng(0)
        lo, hi = robot.joint_limits[:, 0] - 0.5, robot.joint_limits[:, 1] + 0.5
        qs = lo + (hi - lo) * rng.random((300, robot.n_joints))  # batched kernel (> 64)
        qs[0] = 0.0  # identity rotations: Shepperd's first branch, w ties
        for link in (n for n in robot.link_names if robot._connected(n)):
            (p0, r0), (p1, r1) = _fk_both(robot, qs, link)
            np.testing.assert_allclose(p1, p0, rtol=0, atol=1e-12)
            np.testing.assert_allclose(r1, r0, rtol=0, atol=1e-12)
            (p0, r0), (p1, r1) = _fk_both(robot, qs[7], link)  # one configuration
            assert p1.shape == (3,) and r1.shape == (4,)
            np.testing.assert_allclose(p1, p0, rtol=0, atol=1e-12)
            np.testing.assert_allclose(r1, r0, rtol=0, atol=1e-12)


def test_sample_reachable_equals_the_numpy_path_and_still_cancels(robots):
    robot = robots[1]
    out = {}
    for backend in ("numpy", "numba"):
        with qgmm.set_backend(backend):
            out[backend] = robot.sample_reachable(5000, rng=3, chunk_size=1000)
    np.testing.assert_array_equal(out["numba"].joints, out["numpy"].joints)
    np.testing.assert_allclose(out["numba"].positions, out["numpy"].positions, atol=1e-12)
    np.testing.assert_allclose(out["numba"].quaternions, out["numpy"].quaternions, atol=1e-12)
    with qgmm.set_backend("numba"):
        part = robot.sample_reachable(5000, rng=3, chunk_size=1000,
                                      callback=lambda done, total: done >= 2000)
    assert len(part.positions) == 2000
    np.testing.assert_array_equal(part.positions, out["numba"].positions[:2000])


def test_bad_joint_vectors_are_still_rejected(robots):
    with qgmm.set_backend("numba"):
        with pytest.raises(ValueError, match="shape"):
            robots[1].fk(np.zeros(3))
        with pytest.raises(ValueError, match="nan"):
            robots[1].fk(np.full(robots[1].n_joints, np.nan))
    assert kernels.get_backend() in ("numba", "numpy")


def test_fk_does_not_depend_on_the_thread_count(robots, monkeypatch):
    import numba

    from qgmm.kernels import _numba_kernels

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs 2 numba threads")
    monkeypatch.setattr(_numba_kernels, "PARALLEL_MIN_CONFIGURATIONS", 0)
    robot = robots[0]
    qs = robot.random_configurations(1000, 1)
    out = []
    for threads in (1, 2):
        with numba_threads(threads):
            out.append(robot.fk(qs))
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])
