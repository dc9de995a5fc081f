"""Readouts (roll/pitch/yaw, axis-angle), the conditional's modes and warnings, the component
table, the BIC series and the status line: plain Python, no viser."""

import numpy as np
import pytest

from app import modes, query, readouts
from app.component_table import component_rows, table_html
from app.drawing import component_glyphs
from app.state import FitRecord
from app.tabs.plots import bic_series
from qgmm import QGMM, Space
from qgmm import quaternion as quat


def _rpy_quaternion(roll, pitch, yaw):
    """Closed form of Rz(yaw) Ry(pitch) Rx(roll) as [w, x, y, z] (angles in degrees)."""
    r, p, y = np.radians([roll, pitch, yaw]) / 2
    qx = np.array([np.cos(r), np.sin(r), 0, 0])
    qy = np.array([np.cos(p), 0, np.sin(p), 0])
    qz = np.array([np.cos(y), 0, 0, np.sin(y)])
    return quat.multiply(qz, quat.multiply(qy, qx))


@pytest.mark.parametrize("angles", [(0, 0, 90), (30, -20, 10), (-170, 45, -60)])
def test_roll_pitch_yaw_inverts_the_closed_form_and_ignores_the_sign(angles):
    q = _rpy_quaternion(*angles)
    np.testing.assert_allclose(readouts.rpy_deg(q), angles, atol=1e-9)
    np.testing.assert_allclose(readouts.rpy_deg(-q), angles, atol=1e-9)


@pytest.mark.parametrize("angles", [(0, 0, 90), (30, -20, 10), (-170, 45, -60)])
def test_quaternion_from_roll_pitch_yaw_is_the_closed_form_canonical(angles):
    q = readouts.wxyz_from_rpy_deg(np.array(angles, float))
    np.testing.assert_allclose(q, quat.canonical(_rpy_quaternion(*angles)), atol=1e-12)
    assert q[0] >= 0
    batch = readouts.wxyz_from_rpy_deg(np.array([angles, angles], float))
    assert batch.shape == (2, 4)
    np.testing.assert_allclose(readouts.rpy_deg(batch), [angles, angles], atol=1e-9)


def test_axis_angle_in_degrees():
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    q = quat.from_rotvec(np.radians(120.0) * axis)
    for sign in (1, -1):
        a, angle = readouts.axis_angle_deg(sign * q)
        np.testing.assert_allclose(a, axis, atol=1e-12)
        assert angle == pytest.approx(120.0)
    assert readouts.axis_angle_deg(np.array([1.0, 0, 0, 0]))[1] == 0.0
    text = "\n".join(readouts.orientation_lines(_rpy_quaternion(0, 0, 90)))
    assert "0.0°, 0.0°, 90.0°" in text and "Axis-angle: 90.0° about (0.000, 0.000, 1.000)" in text


def _two_mode_model():
    """Two components at the same positions with orientations 120° apart, equal weights."""
    rng = np.random.default_rng(0)
    n = 1500
    P = rng.uniform(-0.2, 0.2, size=(n, 3))
    base = np.array([[1.0, 0, 0, 0], [np.cos(np.pi / 3), 0, 0, np.sin(np.pi / 3)]])
    which = rng.integers(0, 2, n)
    Q = quat.exp_map(base[which], 0.03 * rng.normal(size=(n, 3)))
    model = QGMM(Space(position=3, orientation="quaternion"), 2, random_state=0)
    return model.fit(np.hstack([P, Q])), base


def test_two_modes_are_found_and_the_blend_is_flagged():
    model, base = _two_mode_model()
    res = query.run_query(model, query.POS_TO_ORI, np.zeros(3), np.array([1.0, 0, 0, 0]), 0.0)
    m = res.modes
    assert len(m.weights) == 2 and m.weights.sum() == pytest.approx(1.0, abs=1e-6)
    assert m.weights[1] > 0.3
    found = sorted(np.degrees(quat.angle(m.wxyz, base[0])))
    np.testing.assert_allclose(found, [0.0, 120.0], atol=5.0)
    assert np.all(m.sigma_deg < 5.0)
    warning = modes.mode_warning(res)
    assert warning is not None and "second mode" in warning
    text = query.readout(res)
    assert "not representative" in text and "Modes (weight, orientation, 1σ)" in text
    assert "(multimodal)" in res.label


def test_one_mode_is_not_flagged_and_close_modes_merge():
    model, _ = _two_mode_model()
    means = model.means_.copy()
    means[1, 3:] = quat.exp_map(means[0, 3:], np.radians([5.0, 0, 0]))  # 5° apart: one mode
    one = QGMM.from_parameters(model.space, model.weights_, means, model.covariances_)
    res = query.run_query(one, query.POS_TO_ORI, np.zeros(3), np.array([1.0, 0, 0, 0]), 0.0)
    assert len(res.modes.weights) == 1 and res.modes.weights[0] == pytest.approx(1.0, abs=1e-6)
    assert modes.mode_warning(res) is None


def test_component_table_rows():
    model, _ = _two_mode_model()
    g = component_glyphs(model)
    rows = component_rows(g)
    assert len(rows) == 2
    for k, row in enumerate(rows):
        cov = model.covariances_[k][:3, :3]
        assert row["sigma_mm"] == pytest.approx(1000 * np.sqrt(np.linalg.eigvalsh(cov)[-1]))
        np.testing.assert_allclose(row["rpy"], readouts.rpy_deg(g.wxyz[k]))
        assert row["weight"] == pytest.approx(model.weights_[k])
    html = table_html(g, highlight=1)
    assert html.count("font-weight:bold") == 1 and html.count("<tr") == 3


def test_bic_series_is_finite():
    k, b, best = bic_series([(1, 10.0), (2, 7.0), (3, float("nan")), (4, 8.0)])
    assert np.all(np.isfinite(k)) and np.all(np.isfinite(b)) and np.all(np.isfinite(best))
    np.testing.assert_array_equal(k, [1, 2, 4])
    assert np.all(best == 7.0)
    k, b, best = bic_series([(5, 3.0)])
    assert len(k) == 2 and np.all(b == 3.0)


def test_status_line():
    imported = FitRecord(4, 0, -1.5, False, 100, None, note="imported m.json")
    assert "0.0 s" not in imported.status() and "imported m.json" in imported.status()
    stopped = FitRecord(4, 100, -1.5, False, 100, 1.2)
    assert "stopped before converging" in stopped.status() and "Continue" in stopped.status()
