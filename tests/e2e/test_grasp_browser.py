"""End-to-end, the Grasp tab next to the bundled Panda: the object is shown (and visible
between its glyphs) with the query, model and point layers hidden, the focus button points the
camera at it, and a typed far position plus "Place the robot" draws the floor heat map and
moves the robot to the best base.

One app and one page for the module; the reach model is calibrated once (on the app's
worker) when the object is first shown. The camera is read from the server (what the
browser reports), so the object's pixel is known.
"""

from __future__ import annotations

import io

import numpy as np
import pytest

from app.tabs import GraspTab
from qgmm import quaternion

from .conftest import close_toasts, first_client, input_by_label, open_page, tab, wait_for

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def grasp_page(browser):
    from app import create_app
    from app.sources import default_choice

    server, app = create_app(port=0, n_components=8)
    app.robot_samples = 5000
    app.start(choice=default_choice(app.catalog))
    wait_for(lambda: app.model is not None and app.robot is not None and app.worker.idle(0),
             timeout=180, what="a fitted model of the Panda's reachable space")
    page = open_page(browser, server, timeout=90_000)
    close_toasts(page)
    grasp = app.tab(GraspTab)
    tab(page, "Grasp")
    input_by_label(page, "Show the object").check()
    wait_for(lambda: grasp.reach_model() is not None and grasp.last is not None
             and grasp.last_calibrated and app.worker.idle(0),
             timeout=400, what="the calibrated reach model and its first answer")
    # the bundled reach model answers at once: wait for the readout to reach the page
    page.get_by_text("tolerance 2 mm, 2°").first.wait_for(timeout=60_000)
    yield server, app, page
    page.context.close()
    app.close()
    server.stop()


def _pixel(camera, point: np.ndarray, width: int, height: int) -> np.ndarray:
    """Pixel of a world point in a client's view (viser cameras: OpenCV axes, vertical fov)."""
    R = quaternion.to_matrix(np.asarray(camera.wxyz, dtype=float))
    p = R.T @ (np.asarray(point, dtype=float) - np.asarray(camera.position, dtype=float))
    f = (height / 2) / np.tan(camera.fov / 2)
    return np.array([width / 2 + f * p[0] / p[2], height / 2 + f * p[1] / p[2]])


def _pixels(page) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB"), dtype=int)


def test_object_visible_layers_hidden_and_focus(grasp_page, artifacts):
    server, app, page = grasp_page
    grasp = app.tab(GraspTab)
    scene = server.scene
    for name in ("/query", "/model", "/data"):
        assert scene.get_handle_by_name(name).visible is False, name
    body = page.locator("body").inner_text()
    assert "P(reachable)" in body and "IK reached it" in body, body[-1500:]
    assert "tolerance 2 mm, 2°" in body

    page.get_by_role("button", name="Focus camera on the object").click()
    position = grasp.pose.pose()[0]
    client = first_client(server)
    wait_for(lambda: np.allclose(client.camera.look_at, position, atol=1e-3),
             timeout=60, what="the camera looking at the object")
    page.wait_for_timeout(500)
    close_toasts(page)
    page.screenshot(path=str(artifacts / "app-grasp-focus.png"))

    # The object is visible between its glyphs: hiding it changes most pixels where it is
    # (the gizmo, drawn over everything, and the robot's hand above the object are hidden
    # for both pictures: only the glyphs may stand between the camera and the object).
    others = [scene.get_handle_by_name(name) for name in ("/grasp/gizmo", "/robot")]
    for other in others:
        other.visible = False
    mesh = grasp.sets[grasp._set_key()].mesh
    centre = position + quaternion.to_matrix(grasp.pose.pose()[1]) @ mesh.bounds.mean(axis=0)
    view = page.viewport_size
    u, v = np.round(_pixel(client.camera, centre, view["width"], view["height"])).astype(int)
    window = (slice(v - 12, v + 13), slice(u - 12, u + 13))
    page.wait_for_timeout(800)
    shown = _pixels(page)[window]
    handle = scene.get_handle_by_name("/grasp/object")
    handle.visible = False
    try:
        page.wait_for_timeout(800)
        hidden = _pixels(page)[window]
    finally:
        handle.visible = True
        for other in others:
            other.visible = True
    changed = np.mean(np.abs(shown - hidden).sum(axis=2) > 30)
    assert changed > 0.5, f"only {changed:.0%} of the object's pixels show the object"


def _type_position(page, xyz) -> None:
    """Type a position (m) into the tab's three position inputs, as a user would."""
    fields = page.locator(
        "xpath=//label[normalize-space(.)='Object position (m)']/ancestor::div[contains(@class,"
        "'Flex-root')][1]//input[not(@type='hidden')]")
    assert fields.count() == 3
    for i, value in enumerate(xyz):
        field = fields.nth(i)
        field.fill(str(value))
        field.press("Enter")


def test_place_the_robot_draws_a_heat_map_and_moves_the_robot(grasp_page, artifacts):
    server, app, page = grasp_page
    grasp = app.tab(GraspTab)
    far = (1.5, 0.4, 0.3)                    # out of the Panda's reach from the origin
    _type_position(page, far)
    wait_for(lambda: np.array_equal(grasp.pose.pose()[0], far), what="the typed position")
    wait_for(lambda: app.worker.idle(0) and grasp.last_pose is not None
             and np.array_equal(grasp.last_pose[0], far), timeout=60,
             what="the answer at the typed position")
    assert not grasp.last_check.reached
    page.get_by_text("No grasp reachable here").first.wait_for()

    page.get_by_role("button", name="Place the robot").click()
    page.get_by_text("Robot placed at").first.wait_for(timeout=120_000)
    heat = server.scene.get_handle_by_name("/grasp/heat")
    assert heat is not None and len(heat.batched_positions) > 100
    placement = grasp.placement
    assert placement.verified
    root = server.scene.get_handle_by_name("/robot")
    np.testing.assert_allclose(root.position, (*placement.base[:2], 0.0), atol=1e-6)
    wait_for(lambda: app.worker.idle(0), timeout=60, what="the redraw from the new base")
    assert grasp.last_check.reached, grasp.readout.content
    page.get_by_text("IK reached it").first.wait_for()
    page.get_by_role("button", name="Focus camera on the object").click()
    page.wait_for_timeout(800)
    close_toasts(page)
    page.screenshot(path=str(artifacts / "app-grasp-placed.png"))
