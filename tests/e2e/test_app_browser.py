"""End-to-end: the app in a real headless Chromium (Debian's), driven by Playwright.

Each test starts its own app on a free port (the small synthetic helix, K = 4),
opens the page and checks effects in the page *and* in the app's state.
Screenshots go to test-artifacts/.
"""

from __future__ import annotations

import re
import time

import numpy as np
import pytest

import qgmm
from app.tabs import ModelTab, QueryTab
from qgmm import quaternion

from .conftest import input_by_label, open_page, tab

pytestmark = pytest.mark.browser


def _wait_for(predicate, timeout: float = 20.0, what: str = "condition") -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def _close_toasts(page) -> None:
    """Close viser's 'Software WebGL rendering detected' toast (harmless under SwiftShader)."""
    for button in page.locator(".mantine-Notification-root button").all():
        try:
            button.click(timeout=1000, force=True)
        except Exception:  # noqa: BLE001 - already gone
            pass


def test_page_connects_and_shows_the_panels(browser, app_server, artifacts):
    server, app = app_server
    page = open_page(browser, server)
    body = page.locator("body")
    for name in ("Data", "Model", "View", "Query", "Export"):
        assert page.get_by_role("tab", name=name).is_visible()
    page.get_by_text("Upload data").wait_for()
    assert "K = 4" in body.inner_text() and "log-likelihood" in body.inner_text()
    tab(page, "Model")
    for label in ("Components", "Covariance", "Regularisation", "Max iterations", "Restarts",
                  "Auto refit"):
        assert page.locator(f"label:text-is('{label}')").first.is_visible(), label
    for button in ("Fit", "Stop", "Select K by BIC"):
        assert page.get_by_role("button", name=button).is_visible(), button
    assert page.locator(".uplot").count() >= 1
    tab(page, "View")
    for label in ("Data points", "Data frames", "Mean frames", "2σ ellipsoids",
                  "Orientation uncertainty"):
        assert page.locator(f"label:text-is('{label}')").first.is_visible(), label
    tab(page, "Export")
    for button in ("Export model", "Import model", "Export query", "Export data"):
        assert page.get_by_role("button", name=button).is_visible(), button
    tab(page, "Query")
    page.get_by_text("Quaternion [w, x, y, z]").wait_for()
    _close_toasts(page)
    time.sleep(1.0)
    page.screenshot(path=str(artifacts / "app-query.png"))
    page.context.close()


def test_components_and_fit_update_the_status(browser, app_server, artifacts):
    server, app = app_server
    page = open_page(browser, server)
    tab(page, "Model")
    page.locator("label:text-is('Auto refit')").first.click()  # off: only "Fit" fits
    _wait_for(lambda: app.tab(ModelTab).auto.value is False, what="auto refit off")
    box = input_by_label(page, "Components")
    box.fill("6")
    box.press("Enter")
    _wait_for(lambda: app.state.settings.n_components == 6, what="Components = 6")
    assert app.state.model.n_components == 4  # no refit without "Fit"
    page.get_by_role("button", name="Fit").click()
    page.wait_for_function("() => document.body.innerText.includes('K = 6 ·')", timeout=30_000)
    assert app.state.model.n_components == 6
    assert re.search(r"K = 6 · \d+ iterations · log-likelihood", page.locator("body").inner_text())
    _close_toasts(page)
    page.screenshot(path=str(artifacts / "app-model.png"))
    page.context.close()


def _project(camera, point, width: int, height: int) -> np.ndarray:
    """Pixel of a world point in a client's view (viser cameras: OpenCV axes, vertical fov)."""
    R = quaternion.to_matrix(np.asarray(camera.wxyz, dtype=float))
    p = R.T @ (np.asarray(point, dtype=float) - np.asarray(camera.position, dtype=float))
    f = (height / 2) / np.tan(camera.fov / 2)
    return np.array([width / 2 + f * p[0] / p[2], height / 2 + f * p[1] / p[2]])


def test_dragging_the_gizmo_changes_the_regressed_orientation(browser, app_server, artifacts):
    server, app = app_server
    page = open_page(browser, server)
    tab(page, "Query")
    page.get_by_text("Quaternion [w, x, y, z]").wait_for()
    _close_toasts(page)
    time.sleep(0.5)
    page.screenshot(path=str(artifacts / "app-gizmo-before.png"))
    before = app.tab(QueryTab).last
    start = np.array(app.state.query.position)
    client = next(iter(server.get_clients().values()))
    scale = float(app.tab(QueryTab)._gizmo.scale)
    view = page.viewport_size
    moved = False
    for fraction in (0.6, 0.45, 0.75, 0.3, 0.9):  # points along the gizmo's z arrow
        cam = client.camera
        centre = _project(cam, start, view["width"], view["height"])
        axis = quaternion.to_matrix(np.asarray(app.tab(QueryTab)._gizmo.wxyz, dtype=float))[:, 2]
        on_arrow = _project(cam, start + fraction * scale * axis, view["width"], view["height"])
        up = (on_arrow - centre) / max(np.linalg.norm(on_arrow - centre), 1e-9)
        page.mouse.move(*on_arrow)
        page.mouse.down()
        for step in range(1, 6):
            page.mouse.move(*(on_arrow + 8 * step * up))
        page.mouse.up()
        time.sleep(0.3)
        if not np.allclose(app.state.query.position, start):
            moved = True
            print(f"gizmo moved by a drag at {fraction} of its z arrow")
            break
    page.screenshot(path=str(artifacts / "app-gizmo-after.png"))
    assert moved, "no gizmo drag reached the app"
    moved_by = np.asarray(app.state.query.position) - start
    assert moved_by[2] > 0 and np.allclose(moved_by[:2], 0.0, atol=1e-6)  # up its z arrow
    _wait_for(lambda: app.tab(QueryTab).last is not before, what="a new query")
    after = app.tab(QueryTab).last
    assert not np.allclose(after.mean["orientation"], before.mean["orientation"])
    shown = "[" + ", ".join(f"{x:.3f}" for x in after.mean["orientation"]) + "]"
    page.wait_for_function(f"() => document.body.innerText.includes('{shown}')")
    page.context.close()


def test_export_model_downloads_a_loadable_file(browser, app_server, tmp_path):
    server, app = app_server
    page = open_page(browser, server)
    tab(page, "Export")
    with page.expect_download(timeout=20_000) as info:
        page.get_by_role("button", name="Export model").click()
    path = tmp_path / info.value.suggested_filename
    info.value.save_as(path)
    model = qgmm.load(path)
    assert model.n_components == app.state.model.n_components == 4
    np.testing.assert_allclose(model.means_, app.state.model.means_)
    page.context.close()


def test_bad_upload_shows_an_error_and_keeps_the_model(browser, app_server, tmp_path,
                                                       artifacts):
    server, app = app_server
    data, model = app.state.data, app.state.model
    page = open_page(browser, server)
    other = open_page(browser, server)  # a second tab stays consistent and error-free
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y,z,qw,qx,qy,qz\n0.1,0.2,0.3,1,0,0\n", encoding="utf-8")
    with page.expect_file_chooser(timeout=10_000) as chooser:
        page.get_by_role("button", name="Upload data").click()
    chooser.value.set_files(str(bad))
    page.get_by_text("Could not load data").wait_for(timeout=20_000)
    assert "bad.csv" in page.locator("body").inner_text()
    assert app.state.data is data and app.state.model is model
    assert "K = 4" in page.locator("body").inner_text()
    page.screenshot(path=str(artifacts / "app-bad-upload.png"))
    # the other tab shows the same model, no error, and follows a change made in the first
    assert "Could not load data" not in other.locator("body").inner_text()
    tab(page, "Model")
    box = input_by_label(page, "Components")
    box.fill("5")
    box.press("Enter")
    other.wait_for_function("() => document.body.innerText.includes('K = 5 ·')",
                            timeout=30_000)
    page.context.close()
    other.context.close()
