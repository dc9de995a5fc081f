"""Browser tests: an in-process app on port 0 and Debian's Chromium driven by Playwright.

Without ``/usr/bin/chromium`` the tests skip with a reason, except under
``CI=true``, where they fail. Never ``playwright install``.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

CHROMIUM = os.environ.get("QGMM_CHROMIUM", "/usr/bin/chromium")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage"]
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"
VIEWPORT = {"width": 1280, "height": 720}


def _why_no_browser() -> str | None:
    if not (Path(CHROMIUM).is_file() or shutil.which(CHROMIUM)):
        return f"{CHROMIUM} not found (install Debian's chromium package)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright is not installed (pip install playwright; never playwright install)"
    return None


@pytest.fixture(scope="session")
def browser():
    reason = _why_no_browser()
    if reason is not None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"browser tests need Chromium under CI=true: {reason}")
        pytest.skip(reason)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=FLAGS, headless=True,
                               timeout=30_000)
        yield b
        b.close()


@pytest.fixture(scope="session")
def artifacts() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


@pytest.fixture()
def app_server():
    """A fresh app on a free port with the small synthetic helix, fitted (K = 4)."""
    from app import create_app
    from app.sources import SYNTHETIC_NAME

    server, app = create_app(port=0, n_components=4)
    app.start(choice=SYNTHETIC_NAME)
    assert app.worker.idle(30), "the first fit did not finish"
    yield server, app
    app.close()
    server.stop()


def open_page(browser, server, timeout: float = 20_000):
    """A new page on the app, connected (canvas present, no "Connecting...")."""
    context = browser.new_context(viewport=VIEWPORT, accept_downloads=True)
    page = context.new_page()
    page.set_default_timeout(timeout)
    page.goto(f"http://127.0.0.1:{server.get_port()}/")
    page.wait_for_selector("canvas", state="attached", timeout=timeout)
    page.wait_for_function("() => !document.body.innerText.includes('Connecting...')",
                           timeout=timeout)
    return page


def input_by_label(page, label: str):
    """The visible input next to a viser label (the label's nearest Flex-root ancestor)."""
    return page.locator(
        f"xpath=//label[normalize-space(.)='{label}']/ancestor::div[contains(@class,"
        f"'Flex-root')][1]//input[not(@type='hidden')]").first


def tab(page, name: str) -> None:
    page.get_by_role("tab", name=name).click()
