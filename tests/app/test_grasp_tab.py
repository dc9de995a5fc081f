"""The Grasp tab without a browser: its colours, glyphs, frames and wording as plain functions,
and the wired tab on a real viser server next to the bundled Panda (calibrated reach model,
verified best grasp, hidden layers, base placement against ``qgmm.place_base``)."""

import threading

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from app.grasp_readout import IKCheck, grasp_lines, ik_text
from app.grasp_scene import (
    GLYPH_SHARE,
    STOPS,
    compose,
    focus_camera,
    glyph_boxes,
    glyph_instances,
    glyph_scale,
    heat_cells,
    in_base,
    probability_rgb,
)
from qgmm.grippers import GRIPPERS, PANDA_HAND, ROBOTIQ_2F_85

# ------------------------------------------------------------------ colours and glyphs


def test_probability_colours_run_red_yellow_green_and_clip():
    rgb = probability_rgb([0.0, 0.5, 1.0, -3.0, 7.0, np.nan])
    np.testing.assert_array_equal(rgb[:3], STOPS.astype(np.uint8))
    np.testing.assert_array_equal(rgb[3], rgb[0])     # below 0: red
    np.testing.assert_array_equal(rgb[4], rgb[2])     # above 1: green
    np.testing.assert_array_equal(rgb[5], rgb[0])     # NaN: drawn as 0
    # halfway between two stops is their mean
    np.testing.assert_array_equal(probability_rgb([0.25])[0],
                                  np.rint((STOPS[0] + STOPS[1]) / 2).astype(np.uint8))
    red = probability_rgb(np.linspace(0, 1, 50))[:, 0].astype(int)
    assert np.all(np.diff(red[25:]) <= 0)             # less red as P rises above 0.5


def test_glyph_colours_follow_each_components_probability():
    K = 3
    p = np.array([0.0, 0.5, 1.0])
    c = glyph_instances(np.zeros((K, 3)), np.tile([1.0, 0, 0, 0], (K, 1)), p, PANDA_HAND)
    n_box = len(glyph_boxes(PANDA_HAND)[0])
    assert c["colors"].shape == (K * n_box, 3)
    for k in range(K):
        np.testing.assert_array_equal(c["colors"][k * n_box:(k + 1) * n_box],
                                      np.repeat(probability_rgb(p[k:k + 1]), n_box, axis=0))


@pytest.mark.parametrize("name", ["mug", "box", "bottle"])
@pytest.mark.parametrize("gripper", sorted(GRIPPERS))
def test_glyphs_are_at_most_half_the_object(name, gripper):
    """The object stays visible: a glyph's bounding box is at most GLYPH_SHARE of the
    object's largest extent, and its bars are thinner than the gripper's fingers."""
    from qgmm.assets import object_mesh
    from qgmm.grasps import load_mesh

    g = GRIPPERS[gripper]
    mesh, _ = load_mesh(object_mesh(name))
    extent = float(np.max(np.ptp(np.asarray(mesh.vertices), axis=0)))
    scale = glyph_scale(g, extent)
    c = glyph_instances(np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]), np.ones(1), g, scale)
    lo = (c["positions"] - c["scales"] / 2).min(axis=0)
    hi = (c["positions"] + c["scales"] / 2).max(axis=0)
    assert np.max(hi - lo) <= GLYPH_SHARE * extent + 1e-6
    assert np.all(c["scales"].min(axis=1) < min(g.finger_width, g.finger_depth))


def test_glyph_fingers_straddle_the_tcp_at_the_opening():
    for g in (PANDA_HAND, ROBOTIQ_2F_85):
        centres, sizes = glyph_boxes(g)
        np.testing.assert_allclose(centres[0, 1] - sizes[0, 1] / 2, g.max_opening / 2)
        np.testing.assert_allclose(centres[1, 1] + sizes[1, 1] / 2, -g.max_opening / 2)
        np.testing.assert_allclose(centres[:2, 2] + sizes[:2, 2] / 2, g.finger_tip)


# ------------------------------------------------------------------ frames and camera


def test_base_frame_round_trip_and_against_scipy():
    rng = np.random.default_rng(0)
    for _ in range(10):
        base = np.array([rng.normal(), rng.normal(), rng.uniform(-np.pi, np.pi)])
        p = rng.normal(size=3)
        q = Rotation.random(random_state=rng.integers(1000)).as_quat()[[3, 0, 1, 2]]
        wp, wq = compose(base, p, q)
        turn = Rotation.from_euler("z", base[2])
        np.testing.assert_allclose(wp, turn.apply(p) + [base[0], base[1], 0.0], atol=1e-12)
        expected = (turn * Rotation.from_quat(q[[1, 2, 3, 0]])).as_quat()[[3, 0, 1, 2]]
        assert abs(abs(np.dot(wq, expected)) - 1.0) < 1e-12      # q and -q: the same turn
        bp, bq = in_base(base, wp, wq)
        np.testing.assert_allclose(bp, p, atol=1e-12)
        assert abs(abs(np.dot(bq, q)) - 1.0) < 1e-12


def test_focus_keeps_the_viewing_direction_and_looks_at_the_object():
    position, look_at = np.array([2.0, -2.0, 1.0]), np.zeros(3)
    target = np.array([0.5, 0.1, 0.1])
    cam, look = focus_camera(position, look_at, target, 0.12)
    np.testing.assert_array_equal(look, target)
    np.testing.assert_allclose(np.linalg.norm(cam - target), 0.48)
    np.testing.assert_allclose((cam - target) / 0.48, position / np.linalg.norm(position))


def test_heat_cells_leave_out_unscored_cells():
    xs, ys = np.array([0.0, 0.1, 0.2]), np.array([1.0, 1.1])
    heat = np.array([[0.0, np.nan, 1.0], [0.5, 0.25, np.nan]])
    cells = heat_cells(xs, ys, heat)
    np.testing.assert_array_equal(cells["values"], [0.0, 1.0, 0.5, 0.25])
    np.testing.assert_allclose(cells["positions"][:, :2],
                               [[0.0, 1.0], [0.2, 1.0], [0.0, 1.1], [0.1, 1.1]], atol=1e-7)
    np.testing.assert_array_equal(cells["colors"], probability_rgb(cells["values"]))


# ------------------------------------------------------------------ wording


class _Result:
    fraction, fraction_error, n_samples = 0.896, 0.004, 125
    best_position = np.array([0.5, 0.0, 0.2])
    best_quaternion = np.array([1.0, 0.0, 0.0, 0.0])
    best_component, best_probability = 2, 0.93


def test_ik_wording_says_what_was_measured_against_which_tolerance():
    assert ik_text(IKCheck(True, 0.0012, 0.4, (0.002, 2.0))) == \
        "IK reached it: 1.2 mm, 0.4° off (tolerance 2 mm, 2°)"
    assert ik_text(IKCheck(False, 0.052, 7.0, (0.002, 2.0))) == \
        "IK did not reach it: 52.0 mm, 7.0° off (tolerance 2 mm, 2°)"


def test_no_reachable_share_headline_beside_an_unreached_best_grasp():
    reached = "  \n".join(grasp_lines(_Result(), IKCheck(True, 1e-4, 0.1, (0.002, 2.0)),
                                      True, 8, "panda"))
    assert reached.startswith("**Best grasp") and "IK reached it" in reached
    assert "Reachable grasps: 89.6 %" in reached
    missed = "  \n".join(grasp_lines(_Result(), IKCheck(False, 0.052, 7.0, (0.002, 2.0)),
                                     True, 8, "panda"))
    assert missed.startswith("**No grasp reachable here:**")
    assert "Reachable grasps" not in missed and "Best grasp" not in missed
    assert "IK did not reach it: 52.0 mm, 7.0° off (tolerance 2 mm, 2°)" in missed


def test_without_a_robot_the_share_is_said_to_be_relative_to_the_data_model():
    text = "  \n".join(grasp_lines(_Result(), None, False, 8, None))
    assert text.startswith("**Reachable grasps: 89.6 %")
    assert "density threshold, not calibrated against IK" in text
    assert "not a robot's reachable space" in text and "IK" not in text.split("(")[0]


# ------------------------------------------------------------------ the wired tab


@pytest.fixture(scope="module")
def grasp_app():
    """The app on the bundled Panda with the object shown and the reach model calibrated."""
    from app import create_app
    from app.sources import default_choice
    from app.tabs import GraspTab

    server, app = create_app(port=0, n_components=8)
    app.robot_samples = 5000
    app.start(choice=default_choice(app.catalog))
    assert app.worker.idle(180)
    grasp = app.tab(GraspTab)
    grasp.show.value = True          # the handler runs on viser's thread pool: call it here
    grasp._on_show()
    assert app.worker.idle(300)
    assert grasp.reach_model() is not None, "the reach model was not calibrated"
    yield app, grasp
    app.close()
    server.stop()


def test_the_bundled_panda_gets_the_bundled_reach_model_without_calibrating(grasp_app):
    from qgmm.reach_model import bundled_reach_model

    _, grasp = grasp_app
    assert grasp.reach_model().to_dict() == bundled_reach_model().to_dict()


def test_showing_the_object_hides_the_layers_and_calibrates(grasp_app):
    app, grasp = grasp_app
    scene = app.server.scene
    for name in ("/query", "/model", "/data"):
        assert scene.get_handle_by_name(name).visible is False, name
    assert scene.get_handle_by_name("/query/gizmo") is not None   # drawn, under the hidden frame
    assert grasp.last_calibrated
    q = grasp.reach_model().quality
    assert q["accuracy"] > 0.8 and q["ece"] < 0.1, q
    # glyph colours are the calibrated per-component probabilities
    glyphs = scene.get_handle_by_name("/grasp/glyphs")
    n_box = len(glyph_boxes(PANDA_HAND)[0])
    np.testing.assert_array_equal(np.asarray(glyphs.batched_colors),
                                  np.repeat(probability_rgb(grasp.last.per_component), n_box,
                                            axis=0))
    grasp.hide_layers.value = False
    grasp._apply_layers()
    assert scene.get_handle_by_name("/query").visible is True
    grasp.hide_layers.value = True
    grasp._apply_layers()


def test_the_best_grasp_is_shown_and_posed_only_when_ik_reached_it(grasp_app):
    app, grasp = grasp_app
    scene = app.server.scene
    grasp.pose.set([0.45, 0.1, 0.2], [1.0, 0.0, 0.0, 0.0])
    assert app.worker.idle(60)
    check = grasp.last_check
    assert check is not None and check.reached and grasp.last.best_verified
    assert check.position_error <= 0.002 and check.angle_error <= 2.0
    # independent check: forward kinematics of the joint vector the robot is drawn at
    robot = app.robot.robot
    p, q = robot.fk(app.scene.robot.q, app.robot.link)
    np.testing.assert_allclose(app.scene.robot.q, grasp.last_joints)
    assert np.linalg.norm(np.asarray(p) - grasp.last.best_position) <= 0.002
    assert scene.get_handle_by_name("/grasp/best") is not None
    assert "IK reached it" in grasp.readout.content

    grasp.pose.set([2.0, 0.5, 1.5])
    assert app.worker.idle(60)
    assert not grasp.last_check.reached and grasp.last_joints is None
    assert scene.get_handle_by_name("/grasp/best") is None
    assert grasp.readout.content.startswith("**No grasp reachable here:**")
    assert "IK did not reach it" in grasp.readout.content


def test_a_burst_of_pose_changes_ends_with_the_latest_pose_drawn(grasp_app):
    app, grasp = grasp_app
    poses = [np.array([0.4 + 0.01 * i, 0.0, 0.2]) for i in range(16)]
    threads = [threading.Thread(target=grasp.pose.set, args=(p,)) for p in poses]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert app.worker.idle(60)
    np.testing.assert_array_equal(grasp.last_pose[0], grasp.pose.pose()[0])


def test_place_the_robot_draws_place_bases_heat_and_moves_the_robot(grasp_app):
    from app.tabs.grasp import PLACE_HALF, PLACE_STEP, PLACE_YAWS
    from qgmm.placement import place_base

    app, grasp = grasp_app
    scene = app.server.scene
    grasp.pose.set([1.5, 0.4, 0.3], [1.0, 0.0, 0.0, 0.0])
    assert app.worker.idle(60)
    grasp.request_placement()
    assert app.worker.idle(120)
    pl = grasp.placement
    assert pl is not None and pl.verified
    gs = grasp.sets[grasp._set_key()]
    position, wxyz = grasp.pose.pose()
    half = PLACE_HALF
    region = (position[0] - half, position[0] + half, position[1] - half, position[1] + half)
    again = place_base(grasp.reach_model(), gs.poses, np.concatenate([position, wxyz]),
                       region, resolution=PLACE_STEP, n_yaw=PLACE_YAWS)
    np.testing.assert_allclose(pl.heat, again.heat)
    heat = scene.get_handle_by_name("/grasp/heat")
    finite = again.heat[np.isfinite(again.heat)]
    np.testing.assert_array_equal(np.asarray(heat.batched_colors), probability_rgb(finite))
    # the robot's root frame is at the best base, and the object is reached from there
    np.testing.assert_allclose(grasp.base, pl.base)
    root = scene.get_handle_by_name("/robot")
    np.testing.assert_allclose(root.position, (pl.base[0], pl.base[1], 0.0), atol=1e-6)
    assert grasp.last_check.reached, grasp.readout.content
    assert "Robot placed at" in grasp.readout.content
    grasp.reset_base()
    assert app.worker.idle(60)
    assert scene.get_handle_by_name("/grasp/heat") is None
    np.testing.assert_allclose(scene.get_handle_by_name("/robot").position, 0.0)


def test_stop_cancels_the_calibration_and_a_redraw_does_not_restart_it(grasp_app):
    import time

    app, grasp = grasp_app
    saved = dict(grasp.reach)
    grasp.reach.clear()
    grasp.use_bundled = False    # calibrate, as for a robot without a bundled model
    try:
        grasp.ensure_reach_model()
        end = time.monotonic() + 60
        while not grasp._calibrating and time.monotonic() < end:
            time.sleep(0.01)
        assert grasp._calibrating
        grasp.stop_work()
        assert app.worker.idle(60)
        assert grasp.reach_model() is None and not grasp._calibrating
        grasp.pose.set([0.45, 0.0, 0.2])        # a redraw: the threshold rule, no new fit
        assert app.worker.idle(60)
        assert not grasp.last_calibrated and grasp.reach_model() is None
        assert "Not calibrated against IK (stopped)" in grasp.readout.content
    finally:
        grasp.use_bundled = True
        grasp.reach.update(saved)


def _settle(app) -> None:
    """Wait for the worker, then once more for what a widget callback submitted late."""
    import time

    assert app.worker.idle(300)
    time.sleep(0.3)
    assert app.worker.idle(300)


def test_another_gripper_samples_its_own_grasps_and_glyphs(grasp_app):
    app, grasp = grasp_app
    grasp.pose.set([0.45, 0.0, 0.2], [1.0, 0.0, 0.0, 0.0])
    grasp.gripper.value = "robotiq-2f-85"
    grasp.request_update()
    _settle(app)
    try:
        gs = grasp.sets[("mug", "robotiq-2f-85")]
        assert len(gs.poses) > 100
        means = np.asarray(gs.model.transform(*grasp.pose.pose()[::-1]).means_)
        expected = glyph_instances(means[:, :3], means[:, 3:], grasp.last.per_component,
                                   ROBOTIQ_2F_85, glyph_scale(ROBOTIQ_2F_85, gs.extent))
        glyphs = app.server.scene.get_handle_by_name("/grasp/glyphs")
        np.testing.assert_allclose(glyphs.batched_positions, expected["positions"], atol=1e-6)
    finally:
        grasp.gripper.value = "panda"
        grasp.request_update()
        _settle(app)


def test_a_typed_tool_frame_gets_its_own_reach_model_and_ik_places_it(grasp_app):
    from qgmm.kinematics import ToolFrame

    app, grasp = grasp_app
    grasp.pose.set([0.45, 0.0, 0.2], [1.0, 0.0, 0.0, 0.0])
    _settle(app)
    grasp.tcp_offset.value = (0.0, 0.0, 0.05)
    grasp._on_tcp(None)
    _settle(app)
    try:
        tcp = grasp.tool_frame()
        assert tcp == ToolFrame(app.robot.link, (0.0, 0.0, 0.05))
        assert grasp.reach_model().tool_frame == tcp
        assert grasp.last_calibrated and grasp.last_check.reached, grasp.readout.content
        p, q = app.robot.robot.fk(grasp.last_joints, tcp=tcp)
        assert np.linalg.norm(np.asarray(p) - grasp.last.best_position) <= 0.002
    finally:
        grasp.tcp_offset.value = (0.0, 0.0, 0.0)
        grasp._on_tcp(None)
        _settle(app)
    assert grasp.reach_model().tool_frame is None


def test_hiding_the_object_gives_the_scene_back(grasp_app):
    app, grasp = grasp_app
    scene = app.server.scene
    grasp.base = np.array([0.5, 0.5, 1.0])
    grasp.draw.place_robot(grasp.base)
    grasp.show.value = False
    grasp._on_show()
    for name in ("/query", "/model", "/data"):
        assert scene.get_handle_by_name(name).visible is True, name
    for name in ("/grasp/object", "/grasp/glyphs", "/grasp/gizmo", "/grasp/best"):
        assert scene.get_handle_by_name(name) is None, name
    np.testing.assert_allclose(scene.get_handle_by_name("/robot").position, 0.0)
    np.testing.assert_array_equal(grasp.base, 0.0)
