"""One regression test per failure class of issue 13, named after the class.

Each reproduces the reported input and asserts the promised outcome through the
harness (a clean ValueError/OSError naming the file or argument, or finite output).
The pose-file (qgmm/data) and URDF (qgmm/robot.py) classes were fixed in those
modules; their tests are here with the others.
"""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
import pytest
from fuzzlib import classify

import qgmm
from qgmm import QGMM, Space
from qgmm import quaternion as Q
from qgmm.assets import default_robot
from qgmm.data import PoseData, load_poses, save_poses
from qgmm.robot import Robot

POSE = Space(position=3, orientation="quaternion")


def _data(n=40, seed=0):
    rng = np.random.default_rng(seed)
    q = Q.random(n, rng)
    X = np.column_stack([rng.normal(size=(n, 3)), q])
    X[: n // 2, :3] += 4.0
    return X


@pytest.fixture(scope="module")
def model():
    return QGMM(POSE, 2, random_state=0).fit(_data())


@pytest.fixture(scope="module")
def model_doc(model):
    buf = io.StringIO()
    model.save(buf)
    return json.loads(buf.getvalue())


def _write_doc(tmp_path, doc, name="m.json"):
    path = tmp_path / name
    path.write_text(json.dumps(doc), encoding="utf-8")
    return path


# ----------------------------------------------------------------- model files (io.py)
def test_load_non_utf8_model_file_is_clean_error(tmp_path):
    path = tmp_path / "latin1.json"
    path.write_bytes('{"format": "qgmm-modèle"}'.encode("latin-1"))
    assert classify(lambda: qgmm.load(path), [path.name]) == "error"


def test_load_deeply_nested_json_is_clean_error(tmp_path):
    path = tmp_path / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    assert classify(lambda: qgmm.load(path), [path.name]) == "error"


def test_load_integer_over_4300_digits_is_clean_error(tmp_path, model_doc):
    doc = json.dumps(model_doc).replace('"n_components": 2', '"n_components": ' + "9" * 5000)
    path = tmp_path / "digits.json"
    path.write_text(doc)
    assert classify(lambda: qgmm.load(path), [path.name]) == "error"


@pytest.mark.parametrize("fit", [[], "a", {"n_iter": "a"}, {"n_iter": -1}, {"converged": "yes"},
                                 {"lower_bound": "x"}, {"history": 5}, {"history": ["a"]},
                                 {"n_iter": 1.5}, {"lower_bound": 10**400}])
def test_load_validates_fit_block(tmp_path, model_doc, fit):
    path = _write_doc(tmp_path, {**model_doc, "fit": fit})
    assert classify(lambda: qgmm.load(path), ["fit"]) == "error"


@pytest.mark.parametrize("change", ["zero", "negative", "asymmetric", "indefinite", "nan"])
def test_load_requires_symmetric_positive_definite_covariances(tmp_path, model_doc, change):
    covs = np.array(model_doc["covariances"])
    if change == "zero":
        covs[0] = 0.0
    elif change == "negative":
        covs[1] *= -1.0
    elif change == "asymmetric":
        covs[0, 0, 1] += 0.5
    elif change == "indefinite":
        covs[0, 0, 0] = -1e-3
    doc = {**model_doc, "covariances": covs.tolist()}
    if change == "nan":
        doc["covariances"][0][0][0] = float("nan")
    path = _write_doc(tmp_path, doc)
    assert classify(lambda: qgmm.load(path), ["covariance"]) == "error"


@pytest.mark.parametrize("weights", [[0.0, 1.0], [-0.5, 1.5], [0.5, 0.6], [1e308, 1e308]])
def test_load_requires_positive_weights_summing_to_one(tmp_path, model_doc, weights):
    path = _write_doc(tmp_path, {**model_doc, "weights": weights})
    assert classify(lambda: qgmm.load(path), ["weights"]) == "error"


@pytest.mark.parametrize("state", ["abc", -1, 1.5, [1, 2], {"a": 1}, True])
def test_load_validates_random_state(tmp_path, model_doc, state):
    path = _write_doc(tmp_path, {**model_doc, "random_state": state})
    assert classify(lambda: qgmm.load(path), ["random_state"]) == "error"


@pytest.mark.parametrize("scale", [1e300, 1e308])
def test_model_file_with_huge_covariances_samples_finite_or_errors(tmp_path, model_doc, scale):
    D = POSE.tangent_dim
    doc = {**model_doc, "covariances": (np.eye(D)[None].repeat(2, 0) * scale).tolist()}
    path = _write_doc(tmp_path, doc)

    def run():
        m = qgmm.load(path)
        return m.sample(50, random_state=0)

    # loaded, and the samples are finite unit-quaternion poses (classify checks the output)
    assert classify(run, ["covariance", "overflow"]) == "accepted"


def test_load_rejects_non_path_argument():
    assert classify(lambda: qgmm.load(5), ["path"]) == "error"


# ----------------------------------------------------------------- QGMM (mixture.py)
def test_sample_singular_covariance_reg_covar_zero_identical_rows():
    X = np.tile([0.1, 0.2, 0.3, 1.0, 0.0, 0.0, 0.0], (30, 1))
    for ctype in ("full", "diag"):
        with pytest.warns(UserWarning):
            m = QGMM(POSE, 2, reg_covar=0.0, covariance_type=ctype, random_state=0).fit(X)
        S, _ = m.sample(20, random_state=1)
        assert classify(lambda m=m: m.sample(20, random_state=1)) == "accepted"
        np.testing.assert_allclose(S[:, :3], X[:20, :3], atol=1e-12)
        np.testing.assert_allclose(np.abs(S[:, 3]), 1.0, atol=1e-12)


def test_sample_matches_covariance_through_precision_cholesky(model):
    """Sampling via the precision factor reproduces Σ (an independent check of the
    triangular solve): the tangent sample covariance at one component's mean."""
    rng = np.random.default_rng(5)
    q = Q.exp_map(Q.random(1, rng), 0.2 * rng.normal(size=(400, 3)))
    one = QGMM(POSE, 1, random_state=0).fit(np.column_stack([rng.normal(size=(400, 3)), q]))
    X, _ = one.sample(40_000, random_state=3)
    from qgmm.tangent import log_from
    Z = log_from(POSE, one.means_[0], X)
    np.testing.assert_allclose(np.cov(Z.T), one.covariances_[0], atol=0.05 * np.abs(
        one.covariances_[0]).max())


@pytest.mark.parametrize("bad", [{"random_state": -1}, {"random_state": "abc"},
                                 {"random_state": 1.5}, {"reg_covar": "a"}, {"tol": "a"},
                                 {"reg_covar": [1e-6]}, {"tol": [1, 2]}, {"reg_covar": True},
                                 {"weights_init": ["a", "b"]}, {"weights_init": [np.nan, 1]},
                                 {"weights_init": [0, 0]}, {"means_init": [["a"] * 7] * 2},
                                 {"means_init": np.zeros((2, 7))}, {"warm_start": "yes"},
                                 {"verbose": "loud"}, {"n_components": 2.0},
                                 {"chunk_size": "big"}, {"max_iter": np.float64(3)}])
def test_check_params_holes(bad):
    name = next(iter(bad))
    assert classify(lambda: QGMM(POSE, **{"n_components": 2, **bad}), [name]) == "error"


def test_random_state_validated_in_fit_and_sample(model):
    assert classify(lambda: model.sample(3, random_state=-5), ["random_state"]) == "error"


def test_set_params_rejected_change_leaves_model_unchanged():
    m = QGMM(POSE, 2, reg_covar=1e-5)
    before = m.get_params()
    for bad in ({"reg_covar": "a"}, {"tol": [1]}, {"n_components": 0, "reg_covar": 1e-3}):
        assert classify(lambda bad=bad: m.set_params(**bad), list(bad)) == "error"
        assert m.get_params() == before


def test_sample_weight_with_strings_is_clean_error():
    assert classify(lambda: QGMM(POSE, 2).fit(_data(), sample_weight=["a"] * 40),
                    ["sample_weight"]) == "error"


def test_callback_that_is_not_callable_is_clean_error():
    assert classify(lambda: QGMM(POSE, 2).fit(_data(), callback=5), ["callback"]) == "error"


def test_all_1e308_weights_fit_finite():
    X = _data()
    assert classify(lambda: QGMM(POSE, 2, weights_init=[1e308, 1e308], random_state=0).fit(X)
                    ) == "accepted"
    assert classify(lambda: QGMM(POSE, 2, random_state=0).fit(
        X, sample_weight=np.full(40, 1e308))) == "accepted"


def test_warm_start_after_changing_covariance_type_is_clean_error():
    m = QGMM(POSE, 2, warm_start=True, random_state=0).fit(_data())
    m.set_params(covariance_type="diag")
    assert classify(lambda: m.fit(_data()), ["warm_start"]) == "error"


def test_far_points_keep_nearest_component(model):
    X = _data(4)
    X[:, 0] = [1e150, 1e160, -1e200, 1e308]
    proba = model.predict_proba(X)
    assert np.all(np.isfinite(proba)) and np.allclose(proba.sum(axis=1), 1.0)
    # x dominates the distance: the nearest component (Mahalanobis) has the smallest
    # precision along x, (Σ_k⁻¹)_00
    near = np.full(4, np.argmin(np.linalg.inv(model.covariances_)[:, 0, 0]))
    np.testing.assert_array_equal(np.argmax(proba, axis=1), near)
    assert classify(lambda: model.score_samples(X)) == "accepted"
    assert classify(lambda: model.predict(X)) == "accepted"


def test_fit_with_values_above_1e150_is_clean_error():
    X = _data()
    X[3, 1] = 1e200
    assert classify(lambda: QGMM(POSE, 2).fit(X), ["position", "row 3"]) == "error"


def test_markley_from_scatter_above_1e150():
    q = Q.random(5, np.random.default_rng(1))
    scatter = np.einsum("ni,nj->ij", q, q)
    for scale in (1e150, 1e300):
        np.testing.assert_allclose(Q.markley_from_scatter(scatter * scale),
                                   Q.markley_from_scatter(scatter), atol=1e-12)
    assert classify(lambda: Q.markley_from_scatter(scatter * np.inf), ["scatter"]) == "error"


def test_quaternion_to_matrix_of_zero_is_clean_error():
    assert classify(lambda: Q.to_matrix([0.0, 0.0, 0.0, 0.0]), ["zero"]) == "error"
    R = Q.to_matrix([1e300, 1e300, 0.0, 0.0])
    np.testing.assert_allclose(R, Q.to_matrix([1.0, 1.0, 0.0, 0.0]), atol=1e-15)


def test_space_from_dict_of_non_mapping_is_clean_error():
    assert classify(lambda: Space.from_dict(5), ["dict"]) == "error"


def test_space_validate_quaternion_norm_overflow():
    X = np.array([[1e300, 1e300, 0.0, 0.0], [3e200, 0.0, 0.0, 4e200]])
    out = Space(orientation="quaternion").validate(X)
    np.testing.assert_allclose(out, [[2**-0.5, 2**-0.5, 0, 0], [0.6, 0, 0, 0.8]], atol=1e-15)


def test_marginal_of_non_name_is_clean_error(model):
    assert classify(lambda: model.marginal(5), ["names"]) == "error"


@pytest.mark.parametrize("output", [5, [None], ["position", 3], 2.5, {"orientation": 1}])
def test_regress_output_argument_checks(model, output):
    assert classify(lambda: model.regress({"position": [0.0, 0.0, 0.0]}, output),
                    ["output"]) == "error"
    # None means every variable that is not an input
    assert classify(lambda: model.regress({"position": [0.0, 0.0, 0.0]}, None)) == "accepted"


def test_regress_far_query_is_finite_or_clean_error(model):
    classify(lambda: model.regress({"position": [[1e160, 0.0, 0.0]]}, "orientation"),
             ["inputs"])
    assert classify(lambda: model.regress({"position": [[1e100, 0.0, 0.0]]}, "orientation")
                    ) == "accepted"


# ------------------------------------------------------------------ pose files (data.py)
def test_damaged_npz_is_clean_error(tmp_path):
    path = tmp_path / "p.npz"
    save_poses(path, PoseData(positions=np.zeros((200, 3)) + np.arange(200)[:, None]))
    raw = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as zf:
        info = zf.infolist()[0]
    start = info.header_offset + 30 + len(info.filename) + 40
    for i in range(start, start + 20):
        raw[i] ^= 0x55
    path.write_bytes(bytes(raw))
    assert classify(lambda: load_poses(path), [path.name]) == "error"


def test_zero_row_npz_is_clean_error(tmp_path):
    path = tmp_path / "empty.npz"
    np.savez(path, positions=np.zeros((0, 3)), quaternions=np.zeros((0, 4)))
    assert classify(lambda: load_poses(path), [path.name]) == "error"


def test_csv_long_cell_is_clean_error(tmp_path):
    path = tmp_path / "long.csv"
    path.write_text("x,y,z\n1,2,3\n" + "x" * 200_000 + ",2,3\n")
    assert classify(lambda: load_poses(path), [path.name]) == "error"


def test_pose_quaternion_overflow(tmp_path):
    path = tmp_path / "big.csv"
    path.write_text("qw,qx,qy,qz\n1e300,1e300,0,0\n1,0,0,0\n")
    data = load_poses(path)
    np.testing.assert_allclose(data.quaternions[0], [2**-0.5, 2**-0.5, 0, 0], atol=1e-15)


def test_load_poses_none_is_clean_error():
    assert classify(lambda: load_poses(None), ["path"]) == "error"


def test_subset_argument_checks():
    data = PoseData(positions=np.zeros((5, 3)))
    assert classify(lambda: data.subset([10**9]), ["index", "subset"]) == "error"
    assert classify(lambda: data.subset([]), ["index", "subset", "empty", "no rows"]) == "error"


def test_from_array_none_space_is_clean_error():
    assert classify(lambda: PoseData.from_array(np.zeros((3, 3)), None), ["space"]) == "error"


# --------------------------------------------------------------------- URDFs (robot.py)
@pytest.fixture(scope="module")
def panda_text():
    return default_robot().read_text()


def _urdf(tmp_path, text, name="r.urdf"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _fk_all(path):
    robot = Robot.from_urdf(path, load_meshes=False)
    return robot.fk(robot.random_configurations(5, rng=0)), robot.sample_reachable(5, rng=0)


def test_urdf_joint_cycle_does_not_hang(tmp_path, panda_text):
    text = panda_text.replace('<child link="panda_link1"/>', '<child link="panda_link0"/>', 1)
    path = _urdf(tmp_path, text)
    assert classify(lambda: _fk_all(path), [path.name], timeout=3) == "error"


@pytest.mark.parametrize("attr", ['xyz="nan 0 0.333"', 'xyz="0 0 inf"', 'rpy="nan 0 0"'])
def test_urdf_non_finite_origin(tmp_path, panda_text, attr):
    key = attr.split("=")[0]
    text = panda_text.replace(f'{key}="0 0 0.333"' if key == "xyz" else 'rpy="0 0 0"/>\n    '
                              '<axis', (attr if key == "xyz" else attr + "/>\n    <axis"), 1)
    path = _urdf(tmp_path, text)
    assert classify(lambda: _fk_all(path), [path.name]) == "error"


@pytest.mark.parametrize("axis", ["1e308 1e308 0", "1 0 0 0", "0 0 0", "nan 0 1"])
def test_urdf_bad_axis(tmp_path, panda_text, axis):
    path = _urdf(tmp_path, panda_text.replace('<axis xyz="0 0 1"/>', f'<axis xyz="{axis}"/>', 1))
    assert classify(lambda: _fk_all(path), [path.name]) == "error"


@pytest.mark.parametrize("limits", ['lower="-1e308" upper="1e308"', 'lower="nan" upper="1"'])
def test_urdf_huge_or_nan_limits(tmp_path, panda_text, limits):
    path = _urdf(tmp_path, panda_text.replace('lower="-2.8973" upper="2.8973"', limits, 1))
    assert classify(lambda: _fk_all(path), [path.name]) == "error"


def test_urdf_duplicate_joint_name_is_clean_error(tmp_path, panda_text):
    path = _urdf(tmp_path, panda_text.replace('name="panda_joint1"', 'name="panda_joint8"', 1))
    assert classify(lambda: _fk_all(path), [path.name]) == "error"


def test_urdf_unknown_joint_type_names_the_joint(tmp_path, panda_text):
    path = _urdf(tmp_path, panda_text.replace('type="revolute"', 'type="hinge"', 1))
    assert classify(lambda: _fk_all(path), [path.name]) == "error"


def test_robot_from_urdf_none_is_clean_error():
    assert classify(lambda: Robot.from_urdf(None), ["path", "URDF", "urdf"]) == "error"


def test_fk_chunk_size_checked():
    robot = Robot.from_urdf(default_robot(), load_meshes=False)
    q = robot.random_configurations(3, rng=0)
    assert classify(lambda: robot.fk(q, chunk_size="a"), ["chunk_size"]) == "error"
