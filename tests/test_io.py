"""Model files round trip exactly; damaged files give clear errors."""

import io
import json

import numpy as np
import pytest

from qgmm import QGMM, Space, load
from qgmm.io import model_to_dict


@pytest.fixture(params=["full", "diag"])
def fitted(request, pose_truth):
    X, _ = pose_truth.sample(600, random_state=0)
    return QGMM(pose_truth.space, 3, covariance_type=request.param, random_state=0).fit(X), X


def test_round_trip_is_bit_identical(fitted, tmp_path):
    model, X = fitted
    path = tmp_path / "model.json"
    model.save(path)
    back = load(path)
    assert back.space == model.space and back.n_components == 3
    assert back.covariance_type == model.covariance_type
    for attr in ("weights_", "means_", "covariances_"):
        assert np.array_equal(getattr(back, attr), getattr(model, attr))
    assert back.history_ == model.history_ and back.n_iter_ == model.n_iter_
    assert np.array_equal(back.score_samples(X), model.score_samples(X))
    P = X[:5, :3]
    assert np.array_equal(back.regress({"position": P}, "orientation").mean,
                          model.regress({"position": P}, "orientation").mean)


def test_load_from_bytes_and_file_objects(fitted):
    model, _ = fitted
    buf = io.StringIO()
    model.save(buf)
    text = buf.getvalue()
    assert np.array_equal(load(text.encode()).means_, model.means_)
    assert np.array_equal(load(io.StringIO(text)).means_, model.means_)


def corrupt(model, change):
    doc = model_to_dict(model)
    change(doc)
    return json.dumps(doc).encode()


@pytest.mark.parametrize("change, message", [
    (lambda d: d.update(version=2), "version 2 is not supported"),
    (lambda d: d.update(format="other"), "not a qgmm model file"),
    (lambda d: d.pop("means"), "missing \\['means'\\]"),
    (lambda d: d.update(means=[[0.0] * 7] * 2), "means has shape"),
    (lambda d: d["covariances"].__setitem__(0, "x"), "not a numeric array"),
    (lambda d: d["means"][0].__setitem__(3, 2.0), "not a unit quaternion"),
    (lambda d: d.update(weights=[0.5, 0.5, 0.5]), "sum to 1"),
    (lambda d: d.update(space=[["position", 0]]), "bad space"),
    (lambda d: d["conventions"].update(quaternion="xyzw"), "other conventions"),
])
def test_damaged_files_raise_clear_errors(fitted, change, message):
    model, _ = fitted
    with pytest.raises(ValueError, match=message):
        load(corrupt(model, change))


def test_unreadable_and_non_json_files(tmp_path):
    with pytest.raises(ValueError, match="cannot read model file"):
        load(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match=r"bad.json: not a qgmm model file \(invalid JSON"):
        load(bad)


def test_unfitted_model_cannot_be_saved(tmp_path):
    with pytest.raises(ValueError, match="not fitted"):
        QGMM(Space(x=2), 2).save(tmp_path / "m.json")
