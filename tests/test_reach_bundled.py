"""The bundled pre-fitted reach model of the bundled Panda: its file matches the bundled
URDF's kinematics, is refused for other kinematics, and its probabilities agree with fresh
IK labels as well as its stored held-out quality says."""

import numpy as np
import pytest

from qgmm.assets import asset_path, default_robot
from qgmm.reach_model import (
    BUNDLED,
    BUNDLED_LINK,
    bundled_reach_model,
    candidates,
    kinematics_hash,
)
from qgmm.robot import Robot
from qgmm.space import Space

SPACE = Space(position=3, orientation="quaternion")


@pytest.fixture(scope="module")
def panda():
    return Robot.from_urdf(default_robot(), load_meshes=False)


def test_the_bundled_model_is_of_the_bundled_urdf(panda):
    model = bundled_reach_model()
    assert model.meta["kinematics_sha256"] == kinematics_hash(panda)
    assert model.meta["robot"] == panda.name and model.meta["link"] == BUNDLED_LINK
    assert model.meta["tolerance"] == [0.002, 2.0] and model.meta["tcp"] is None
    assert asset_path(BUNDLED).stat().st_size <= 100_000
    model.check_robot(panda, BUNDLED_LINK)


def test_the_bundled_model_is_refused_for_other_kinematics(tmp_path):
    """The same URDF with joint 4's upper limit moved by 0.1 rad has another hash."""
    text = default_robot().read_text()
    edited = text.replace('upper="-0.0698"', 'upper="-0.1698"', 1)
    assert edited != text
    path = tmp_path / "panda.urdf"
    path.write_text(edited)
    other = Robot.from_urdf(path, load_meshes=False)
    with pytest.raises(ValueError, match="kinematics hash .* differ.*make_reach_model.py"):
        bundled_reach_model(other)


def test_probabilities_agree_with_fresh_ik_labels(panda):
    """400 fresh candidates from the distribution its quality was measured on (half box x
    SO(3), half near the FK poses), labelled by IK at the model's tolerance: the accuracy is
    within 4 binomial standard errors of the stored held-out accuracy, and the mean
    probability within 4 standard errors of the reachable share."""
    model = bundled_reach_model(panda)
    rng = np.random.default_rng(2024)
    FK = panda.sample_reachable(8000, link=BUNDLED_LINK, rng=rng).to_array(SPACE)
    X = candidates(FK, 400, rng, box=tuple(np.asarray(v) for v in model.meta["box"]))
    tol = model.meta["tolerance"]
    y = np.asarray(panda.ik(X[:, :3], X[:, 3:], link=BUNDLED_LINK, n_starts=4, random_state=7,
                            position_tol=tol[0], angle_tol=tol[1]).success)
    p = model.probability(X[:, :3], X[:, 3:])
    n = len(y)
    acc = model.quality["accuracy"]
    assert np.mean((p > 0.5) == y) >= acc - 4 * np.sqrt(acc * (1 - acc) / n)
    assert abs(p.mean() - y.mean()) <= 4 * np.sqrt(y.mean() * (1 - y.mean()) / n)
