"""The wired app without a browser: robot uploads (URDF with missing meshes, robot
.zip), Continue, Stop, the time origin, highlighting, the joint-driven query, Reset camera."""

import time

import numpy as np
import pytest
from tinybot_files import urdf_bytes, zip_bytes

from app import create_app
from app.sources import SYNTHETIC_NAME, from_poses
from app.tabs import DataTab, ModelTab, QueryTab, ViewTab
from app.uploads import read_upload
from qgmm.data import PoseData


@pytest.fixture(scope="module")
def running():
    server, app = create_app(port=0, n_components=3)
    app.start(choice=SYNTHETIC_NAME)
    assert app.worker.idle(30)
    yield app
    app.close()
    server.stop()


def test_urdf_with_package_meshes_draws_a_skeleton_and_says_which_are_missing(running):
    app = running
    app.robot_samples = 500
    app.upload_data("tinybot.urdf", urdf_bytes())
    assert app.worker.idle(30)
    assert app.robot is not None and app.robot.robot.name == "tinybot"
    scene = app.server.scene
    assert app.scene.robot.uses_skeleton
    links = scene.get_handle_by_name("/robot/links")
    joints = scene.get_handle_by_name("/robot/joints")
    assert links is not None and len(links.batched_positions) == 2  # base->arm, arm->tool
    assert joints is not None and len(joints.batched_positions) == 2  # j1, j2
    q0 = app.tab(QueryTab).joint_values()
    expect, _ = app.robot.robot.skeleton(q0)
    np.testing.assert_allclose(joints.batched_positions, expect, atol=1e-6)
    text = app.tab(DataTab).meshes.content
    assert "mesh file(s) not found" in text and "package://tinybot/meshes/box.stl" in text
    # moving a joint moves the skeleton and (driving the query) the query pose
    query = app.tab(QueryTab)
    before = np.array(joints.batched_positions)
    query.set_joints(np.array([1.0, 0.5]))
    after = np.array(scene.get_handle_by_name("/robot/joints").batched_positions)
    assert not np.allclose(before, after)
    p, _ = app.robot.robot.fk(np.array([1.0, 0.5]), app.robot.link)
    np.testing.assert_allclose(app.state.query.position, np.asarray(p).reshape(3))
    assert "at these joints" in query.fk.content


def test_robot_zip_resolves_package_meshes(running):
    app = running
    app.robot_samples = 500
    app.upload_data("tinybot.zip", zip_bytes())
    assert app.worker.idle(30)
    assert app.robot.robot.name == "tinybot" and not app.scene.robot.uses_skeleton
    assert app.tab(DataTab).meshes.content == ""
    assert app.server.scene.get_handle_by_name("/robot/links") is None


def test_read_upload_errors_name_the_file(tmp_path):
    for name, content, message in [
        ("empty.csv", b"", "empty.csv: the file is empty"),
        ("robot.zip", b"PK\x03\x04 not really", "robot.zip"),
        ("bad.urdf", b"<robot name='x'><link name='a'/><joint", "bad.urdf"),
    ]:
        with pytest.raises(ValueError, match=message.replace(".", r"\.")):
            read_upload(name, content, tmp_path)


def test_stop_is_disabled_when_idle_and_says_what_happened(running):
    app = running
    model_tab = app.tab(ModelTab)
    assert model_tab.stop.disabled  # nothing runs
    app.choose(SYNTHETIC_NAME)
    assert app.worker.idle(30) and model_tab.stop.disabled
    fitting = app.fitting
    version = app.state.model_version
    fitting._started_version = version - 1  # a fit that finished before Stop
    app.worker._running = "fit"
    try:
        fitting.stop()
    finally:
        app.worker._running = None
    assert "already finished" in app.activity
    fitting._started_version = app.state.model_version
    app.worker._running = "fit"
    try:
        fitting.stop()
    finally:
        app.worker._running = None
    assert "previous model is kept" in app.activity and model_tab.stop.disabled


def test_after_stop_the_model_tab_shows_the_kept_model_not_the_aborted_run(running):
    app = running
    model_tab = app.tab(ModelTab)
    kept = app.state.record
    with app.quietly():
        model_tab.auto.value = False
    app.state.auto_refit = False
    app.state.update_settings(n_components=9, max_iter=2000, tol=0.0, n_init=3)
    app.fitting.request_fit()
    wait = time.monotonic() + 30
    while "Fitting K = 9: iteration" not in model_tab.progress_text.content \
            and time.monotonic() < wait:
        time.sleep(0.02)
    assert "Fitting K = 9: iteration" in model_tab.progress_text.content
    assert not model_tab.stop.disabled
    app.fitting.stop()
    assert app.worker.idle(30)
    assert app.state.record is kept
    text = model_tab.progress_text.content
    assert "Stopped" in text and "Fitting" not in text
    assert "Last fit: " + kept.status() in text and model_tab.progress.value == 100.0
    np.testing.assert_allclose(model_tab.ll_plot.data[1], kept.history)
    assert model_tab.stop.disabled
    app.state.update_settings(n_components=3, max_iter=500, tol=1e-4, n_init=1)
    app.state.auto_refit = True
    with app.quietly():
        model_tab.auto.value = True


def test_continue_runs_more_em_from_the_current_model(running):
    app = running
    model_tab = app.tab(ModelTab)
    with app.quietly():
        model_tab.auto.value = False
    app.state.auto_refit = False
    app.state.update_settings(max_iter=5, tol=0.0)
    app.fitting.request_fit()
    assert app.worker.idle(30)
    first = app.state.model
    assert not first.converged_ and "press Continue" in app.status.content
    app.fitting.request_fit(resume=True)
    assert app.worker.idle(30)
    second = app.state.model
    assert second is not first and second.n_components == first.n_components
    assert second.lower_bound_ >= first.lower_bound_ - 1e-9 and "continued" in app.status.content
    # the status counts every iteration of this model, the first fit's 5 and Continue's
    record = app.state.record
    assert record.n_iter == 5 + second.n_iter_ and f"{record.n_iter} iterations" in \
        app.status.content
    assert len(record.history) == record.n_iter
    app.state.update_settings(max_iter=500, tol=1e-4)
    app.state.auto_refit = True
    with app.quietly():
        model_tab.auto.value = True


def test_highlighting_a_component_greys_the_other_points(running):
    app = running
    app.choose(SYNTHETIC_NAME)
    assert app.worker.idle(30)
    view = app.tab(ViewTab)
    K = app.state.model.n_components
    assert list(view.highlight.options) == ["none"] + [f"#{k}" for k in range(K)]
    assert "<table" in view.table.content and view.table.content.count("<tr") == K + 1
    view.highlight.value = "#1"
    points = app.server.scene.get_handle_by_name("/data/points")
    labels = app.state.model.predict(view.display().X(app.state.data,
                                                       app.state.model.space.names))
    grey = np.all(points.colors == np.array([200, 200, 205]), axis=1)
    np.testing.assert_array_equal(grey, labels != 1)
    assert "font-weight:bold" in view.table.content
    assert app.server.scene.get_handle_by_name("/model/label") is not None
    view.highlight.value = "none"
    assert app.server.scene.get_handle_by_name("/model/label") is None


def test_absolute_time_stamps_become_relative_with_an_origin():
    t = 1_700_000_000.0 + np.linspace(0.0, 16.0, 50)
    rng = np.random.default_rng(0)
    poses = PoseData(positions=rng.normal(size=(50, 3)), quaternions=np.tile([1.0, 0, 0, 0],
                                                                             (50, 1)), time=t)
    data = from_poses(poses)
    assert data.time_origin == pytest.approx(1_700_000_000.0)
    np.testing.assert_allclose(data.time, np.linspace(0.0, 16.0, 50), atol=1e-6)
    small = from_poses(PoseData(positions=poses.positions, quaternions=poses.quaternions,
                                time=np.linspace(0, 1, 50)))
    assert small.time_origin is None and small.time[-1] == 1.0


def test_close_deletes_the_uploaded_files_and_start_prints_no_banner(capfd):
    server, app = create_app(port=0, n_components=2)
    assert "http://" not in capfd.readouterr().out  # viser's banner is swallowed
    app.robot_samples = 200
    app.upload_data("tinybot.urdf", urdf_bytes())
    assert app.worker.idle(30) and app.robot is not None
    folder = app.upload_dir
    assert any(folder.rglob("tinybot.urdf"))
    app.close()
    server.stop()
    assert not folder.exists()


def test_k_range_shows_the_values_it_will_fit(running):
    model_tab = running.tab(ModelTab)
    model_tab.k_range.value = (3, 6)
    assert model_tab.k_range_text.content.startswith("K = 3, 4, 5, 6 (4 fits")
    model_tab.k_range.value = (1, 12)
    assert model_tab.k_range_text.content.startswith("K = 1, 2, 3, ..., 12 (12 fits")


@pytest.mark.filterwarnings("ignore:.*does not move")
def test_a_link_that_never_moves_is_said_and_a_query_at_its_pose_is_inside(running):
    """tinybot's base is fixed to the root: the Data tab and the query readout say it does
    not move, and the query at its pose (the sliders drive it) is not called outside."""
    app = running
    app.robot_samples = 300
    app.upload_data("tinybot.urdf", urdf_bytes())
    assert app.worker.idle(30) and app.robot is not None
    data_tab, query = app.tab(DataTab), app.tab(QueryTab)
    data_tab.link.value = "base"
    assert app.worker.idle(60) and app.robot.link == "base" and app.state.model is not None
    assert np.ptp(app.state.data.positions, axis=0).max() == 0.0
    assert "**base does not move**" in data_tab.info.content
    query.drive.value = True
    query.set_joints(np.array([0.7, -0.4]))
    text = query.readout.content
    assert "base does not move" in text and "single pose" in text
    assert app.state.query_result is not None and not app.state.query_result.outside
    assert "outside" not in text and "inside the reachable space" in text
