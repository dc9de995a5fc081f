"""The app in a browser: how fast it answers in headless Chromium, starts, and redraws a grasp.

Three sections (``--section``, default all three), each with its own table:

``browser``: the default start (the bundled Panda's task region, K = 8) in Debian's
/usr/bin/chromium, driven by Playwright, with software WebGL (no GPU). Targets: a panel tab
switch and a typed number + Enter each under 1 s (median), an "Export model" click
downloaded in under 2 s. Measured for the default view and, in the same process on the same
data, for a heavy view (all 20 000 points, 100 data frames, 2σ shells, sampled
orientation-uncertainty frames): the ratio heavy / default is the figure to compare across
machines. Every figure runs from the action until the page shows its result and has drawn
the frame after it (two animation frames), so it includes the wait for the 3-D canvas:

- *tab switch*: a click on a panel tab until a widget of that tab is visible (Model, View,
  Query, Data in turn, ``--repeats`` rounds after one round that is reported on its own as
  "first tab switch after the page connected");
- *typed number + Enter*: typing the query's x into "Query position (m)" and Enter until the
  page's readout shows the answer at that x;
- *export*: the click until the download starts;
- *canvas frame*: how long one frame of the 3-D scene takes to draw (Chromium's trace of the
  page at rest: the median time the page waits for the canvas's pixels, ``GLES2::ReadPixels``).

``startup``: the time from launching ``python -m app --port 0`` (what ``qgmm-app`` runs) to the
page showing the fitted default model, in fresh processes: ``QGMM_BACKEND=numpy`` (the peer),
then the numba backend with an empty ``NUMBA_CACHE_DIR`` (cold: the kernels compile in the
background while the numpy path answers; the run waits until the terminal says they are
ready) and with that cache again (warm). The ratio to the numpy start is the figure to
compare.

``grasp``: the Grasp tab's redraw on the server: the bundled Panda (K components, default 16),
the mug's grasp model and the calibrated reach model; each measurement is one
``GraspTab.pose.set(p)`` along a drag path (what a gizmo update does) until the app's worker
is idle again. The peer, in the same process at the same poses, is ``qgmm.reachable_grasps``
alone with the same arguments, so the ratio is the cost of the tab around it (drawing, the
readout's IK check, the worker hand-off). The browser's render time is not included.

    python benchmarks/bench_browser.py --out benchmarks/results/browser.md
    python benchmarks/bench_browser.py --section browser --repeats 5
    python benchmarks/bench_browser.py --quick   # default view, numpy start, K = 4 grasp tab

The fits use qgmm's compute backend as configured (the table says which).
"""

from __future__ import annotations

import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from common import (
    apply_thread_limit,
    base_parser,
    emit,
    environment_report,
    fmt_time,
    load1,
    load_average,
    markdown_table,
)

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SECTIONS = ("browser", "startup", "grasp")
#: (tab, a label inside it) visited in turn by the tab-switch figure.
TABS = (("Model", "Max iterations"), ("View", "Point size"), ("Query", "Query mode"),
        ("Data", "Fit samples"))
#: Resolves after the frame that follows the current page state has been drawn.
NEXT_FRAME = "() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))"
#: The status line of a fitted default model.
FITTED = re.compile(r"K = 8 · \d+ iterations · log-likelihood [-0-9.e]+ · converged")


# ------------------------------------------------------------------ browser
def heavy_view(app) -> None:
    """A heavy view: every point, data frames, 2σ shells, sampled uncertainty frames."""
    from app.tabs import ViewTab

    v = app.tab(ViewTab)
    v.max_points.value = 100_000
    v.data_frames.value = True
    v.sigmas[1].value = False
    v.sigmas[2].value = True
    v.uncertainty.value = True
    app.worker.idle(60)


def wait_ready(app, timeout: float = 300.0) -> None:
    """Until the default fit is on screen and the background kernel compilation (which
    would share the CPU with the measurements) is over."""
    if not app.worker.idle(timeout):
        raise SystemExit("the default fit did not finish")
    end = time.monotonic() + timeout
    while app.kernels and time.monotonic() < end:
        time.sleep(0.2)
    app.worker.idle(timeout)


def canvas_frame_ms(browser, page, seconds: float = 4.0) -> float:
    """Median time (ms) the page waited for the 3-D canvas's pixels while at rest (viser
    redraws the scene once a second), from a Chromium trace."""
    path = Path(tempfile.mkdtemp(prefix="qgmm-trace-")) / "trace.json"
    browser.start_tracing(page=page, path=str(path), categories=["gpu", "cc"])
    time.sleep(seconds)
    browser.stop_tracing()
    events = json.loads(path.read_text())["traceEvents"]
    path.unlink()
    waits = [e["dur"] / 1000 for e in events
             if e.get("name") == "GLES2::ReadPixels" and e.get("ph") == "X"]
    return statistics.median(waits) if waits else float("nan")


def timed(page, action) -> float:
    """Seconds from ``action()`` (which returns once the page shows its result) to the
    frame after it."""
    start = time.perf_counter()
    action()
    page.evaluate(NEXT_FRAME)
    return time.perf_counter() - start


def measure(browser, view: str, repeats: int) -> dict[str, list[float]]:
    from app import create_app
    from app.tabs import QueryTab
    from tests.e2e.conftest import close_toasts, input_by_label, open_page, tab

    server, app = create_app(port=0)
    app.start()
    wait_ready(app)
    if view == "heavy":
        heavy_view(app)
    print(f"  {view}: app ready", flush=True)
    out: dict[str, list[float]] = {"first tab switch after the page connected": [],
                                   "tab switch": [], "typed number + Enter": [],
                                   "export": [], "canvas frame": [], "load": []}
    query = app.tab(QueryTab)
    query.drive.value = False  # the typed pose drives the query
    app.worker.idle(60)

    def switch(name: str, label: str) -> None:
        tab(page, name)
        page.locator(f"label:text-is('{label}')").first.wait_for(timeout=240_000)

    try:
        page = open_page(browser, server, 240_000)
        close_toasts(page)
        for i, (name, label) in enumerate(TABS):  # the first round: the scene still arrives
            t = timed(page, lambda n=name, lb=label: switch(n, lb))
            if i == 0:
                out["first tab switch after the page connected"].append(t)
        page.wait_for_timeout(1000)
        out["canvas frame"].append(canvas_frame_ms(browser, page))
        for _ in range(repeats):
            for name, label in TABS:
                out["tab switch"].append(timed(page, lambda n=name, lb=label: switch(n, lb)))
                out["load"].append(load1())
                page.wait_for_timeout(300)
            print(f"  {view}: tab switches {[round(x, 2) for x in out['tab switch'][-4:]]}",
                  flush=True)
        tab(page, "Query")
        box = input_by_label(page, "Query position (m)")
        x0 = float(app.state.query.position[0])
        for i in range(2 * repeats):
            x = round(x0 + 0.01 * (i + 1), 3)

            def typed(x: float = x) -> None:
                box.fill(f"{x:.3f}")
                box.press("Enter")
                page.wait_for_function("([t]) => document.body.innerText.includes(t)",
                                       arg=[f"position ({x:.3f},"], timeout=240_000)
            out["typed number + Enter"].append(timed(page, typed))
            out["load"].append(load1())
            page.wait_for_timeout(300)
        print(f"  {view}: typed {[round(x, 2) for x in out['typed number + Enter']]}",
              flush=True)
        tab(page, "Export")
        for _ in range(repeats):
            start = time.perf_counter()
            with page.expect_download(timeout=240_000):
                page.get_by_role("button", name="Export model").click()
            out["export"].append(time.perf_counter() - start)
            page.wait_for_timeout(500)
        out["canvas frame"].append(canvas_frame_ms(browser, page))
        page.context.close()
    finally:
        app.close()
        server.stop()
    return out


def browser_section(repeats: int, quick: bool) -> str:
    from playwright.sync_api import sync_playwright

    from tests.e2e.conftest import CHROMIUM, FLAGS

    views = ("default",) if quick else ("default", "heavy")
    results = {}
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        for view in views:
            results[view] = measure(browser, view, repeats)
        browser.close()
    targets = {"tab switch": "< 1 s", "typed number + Enter": "< 1 s", "export": "< 2 s"}
    rows = []
    for key in results["default"]:
        if key == "load":
            continue
        unit = (lambda v: f"{v:.0f} ms") if key == "canvas frame" else (lambda v: f"{v:.2f} s")
        cells = [key]
        medians = [statistics.median(results[v][key]) for v in views]
        cells += [unit(m) for m in medians]
        if len(views) == 2:
            cells.append(f"{medians[1] / medians[0]:.1f}")
        cells.append(targets.get(key, ""))
        rows.append(cells)
    headers = ["action", *(f"{v} view" for v in views)]
    headers += ["heavy / default"] if len(views) == 2 else []
    n_tab, n_typed = len(results["default"]["tab switch"]), \
        len(results["default"]["typed number + Enter"])
    loads = [x for v in views for x in results[v]["load"]]
    return ("### Responsiveness in headless Chromium (software WebGL)\n\n"
            + markdown_table([*headers, "target (default)"], rows)
            + f"\nMedians of {n_tab} tab switches, {n_typed} typed numbers and {repeats} exports "
              f"per view (the first tab switch: one); the canvas frame is the median over two "
              f"4 s traces. QGMM_BACKEND={os.environ.get('QGMM_BACKEND', 'unset (auto)')}; "
              f"1-minute load during the measurements {min(loads):.1f}-{max(loads):.1f}. "
              f"Chromium paints a panel change together with the 3-D canvas's next frame (it "
              f"waits for the canvas's pixels), so the tab switch and the typed number follow "
              f"the canvas frame time.\n")


# ------------------------------------------------------------------ startup
def start_app(env: dict[str, str]) -> tuple[subprocess.Popen, float, str, list[str]]:
    """Launch the app; returns the process, its start time, its URL and its stderr lines
    (filled by a reader thread)."""
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "app", "--port", "0"], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stderr is not None
    line = proc.stdout.readline()
    match = re.search(r"http://\S+", line)
    if match is None:
        proc.kill()
        raise RuntimeError(f"qgmm-app did not print its URL: {line!r} "
                           f"{proc.stderr.read()[-2000:]!r}")
    errors: list[str] = []

    def read() -> None:
        for err in proc.stderr:  # type: ignore[union-attr]
            errors.append(f"{time.perf_counter() - start:.1f} s {err.rstrip()}")
    threading.Thread(target=read, daemon=True).start()
    return proc, start, match.group(0), errors


def one_start(browser, env: dict[str, str], wait_kernels: bool) -> dict:
    proc, start, url, errors = start_app(env)
    try:
        context = browser.new_context(viewport={"width": 1280, "height": 720})
        page = context.new_page()
        page.goto(url, timeout=600_000)
        page.wait_for_function(
            "([re]) => new RegExp(re).test(document.body.innerText)", arg=[FITTED.pattern],
            timeout=900_000, polling=100)
        fitted = time.perf_counter() - start
        said = "compiling fast kernels" in page.locator("body").inner_text()
        context.close()
        ready = None
        if wait_kernels:
            end = time.monotonic() + 1200
            while time.monotonic() < end and not any("kernels ready" in e or "failed" in e
                                                     for e in errors):
                time.sleep(0.5)
            hit = [e for e in errors if "kernels ready" in e]
            ready = float(hit[0].split(" s ")[0]) if hit else None
        return {"fitted": fitted, "said compiling": said, "kernels ready": ready,
                "stderr": list(errors), "load": load1()}
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()


def startup_section(quick: bool) -> str:
    from playwright.sync_api import sync_playwright

    from tests.e2e.conftest import CHROMIUM, FLAGS

    cache = Path(tempfile.mkdtemp(prefix="qgmm-bench-numba-"))
    base = {k: v for k, v in os.environ.items() if k not in ("QGMM_BACKEND", "NUMBA_CACHE_DIR")}
    runs = [("numpy", {**base, "QGMM_BACKEND": "numpy"}, False)]
    if not quick:
        numba = {**base, "QGMM_BACKEND": "auto", "NUMBA_CACHE_DIR": str(cache)}
        runs += [("numba, cold cache", numba, True), ("numba, warm cache", numba, True)]
    results = {}
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        for name, env, wait in runs:
            results[name] = r = one_start(browser, env, wait)
            print(f"  {name}: fitted model on screen after {r['fitted']:.1f} s; kernels ready "
                  f"{r['kernels ready']}", flush=True)
        browser.close()
    peer = results["numpy"]["fitted"]
    rows = []
    for name, r in results.items():
        ready = "-" if r["kernels ready"] is None else f"{r['kernels ready']:.0f} s"
        rows.append([name, f"{r['fitted']:.1f} s", f"{r['fitted'] / peer:.2f}",
                     "yes" if r["said compiling"] else "no", ready, f"{r['load']:.1f}"])
    text = ("### Start-up: `qgmm-app` to a fitted model on screen\n\n"
            + markdown_table(["start", "fitted model on screen", "/ numpy start",
                              "page said 'compiling'", "kernels ready (terminal)", "load"],
                             rows)
            + "\nOne start each, in this order; the clock runs from launching the process to "
              "the page showing the fitted K = 8 model (Chromium's own start excluded, the "
              "page load included).\n")
    if "numba, cold cache" in results:
        text += ("\nTerminal lines of the cold start:\n\n"
                 + "".join(f"    {e}\n" for e in results["numba, cold cache"]["stderr"]))
    return text


# ------------------------------------------------------------------ grasp
def grasp_section(quick: bool, components: int | None) -> str:
    from app import create_app
    from app.sources import default_choice
    from app.tabs import GraspTab
    from app.tabs.grasp import IK_STARTS, N_SAMPLES, VERIFY
    from qgmm import reachable_grasps

    K = components or (4 if quick else 16)
    n = 8 if quick else 40
    server, app = create_app(port=0, n_components=K)
    app.robot_samples = 5000 if quick else 20_000
    try:
        app.start(choice=default_choice(app.catalog))
        end = time.monotonic() + 600
        while time.monotonic() < end and not (
                app.model is not None and app.model.n_components == K and app.robot is not None):
            time.sleep(0.2)
        if app.model is None or app.model.n_components != K:
            raise SystemExit("the app did not fit its model in time")
        app.worker.idle(120)
        tab = app.tab(GraspTab)
        tab.show.value = True
        t0 = time.perf_counter()
        tab._on_show()  # draws the object and calibrates the reach model on the worker
        if not app.worker.idle(900) or tab.reach_model() is None or tab.last is None:
            raise SystemExit("the Grasp tab did not calibrate its reach model in time")
        calibration = time.perf_counter() - t0
        reach, robot = tab.reach_model(), app.robot.robot
        path = [(0.35 + 0.4 * s, 0.25 * np.sin(4 * s), 0.1 + 0.1 * s)
                for s in np.linspace(0.0, 1.0, n)]
        drag, alone, loads = [], [], []
        grasp = tab.grasp_set().model
        wxyz = tab.pose.pose()[1]
        tab.pose.set(path[0])  # warm-up
        app.worker.idle(60)
        for p in path:
            t0 = time.perf_counter()
            tab.pose.set(p)
            if not app.worker.idle(60):
                raise SystemExit("a redraw did not finish in 60 s")
            drag.append(time.perf_counter() - t0)
            if tab.last_pose is None or not np.allclose(tab.last_pose[0], p):
                raise SystemExit(f"the update for {p} was not drawn")
            t0 = time.perf_counter()
            reachable_grasps(reach, grasp, np.array(p), wxyz, n_samples=N_SAMPLES,
                             random_state=0, robot=robot, verify=VERIFY, ik_starts=IK_STARTS)
            alone.append(time.perf_counter() - t0)
            loads.append(load1())
        fraction = tab.last.fraction
        verified = tab.last_check is not None and tab.last_check.reached
    finally:
        app.close()
        server.stop()
    med_d, med_a = (statistics.median(v) for v in (drag, alone))

    def row(what: str, v: list[float], ratio: str) -> list[str]:
        return [what, fmt_time(statistics.median(v)), f"{min(v):.3g}-{max(v):.3g}",
                fmt_time(float(np.percentile(v, 90))), ratio, f"{max(loads):.1f}"]

    rows = [row(f"pose change -> redrawn scene (calibrated reach model, robot K={K}, "
                "grasp K=8)", drag, f"{med_d / med_a:.1f}x peer"),
            row(f"  peer: reachable_grasps alone (n_samples={N_SAMPLES}, IK on {VERIFY})",
                alone, "1x")]
    return ("### Grasp tab: a pose change to the redrawn scene (server side)\n\n"
            + markdown_table(["what", "median", "spread (s)", "p90", "ratio", "load (max)"],
                             rows)
            + f"\n{n} updates along a drag path; last calibrated reachable fraction "
              f"{fraction:.2f}, its best grasp verified by IK: {verified}. Reach model "
              f"calibration on the worker: {calibration:.1f} s.\n")


def main() -> None:
    parser = base_parser(__doc__.splitlines()[0])
    parser.add_argument("--section", choices=SECTIONS, action="append",
                        help="what to measure (repeatable; default: all three)")
    parser.add_argument("--components", type=int, default=None,
                        help="the grasp section's robot model K (default 16, --quick 4)")
    args = parser.parse_args()
    sections = args.section or list(SECTIONS)
    apply_thread_limit(args.blas_threads)
    text = environment_report("The app in a browser: responsiveness, start-up, Grasp tab")
    print(text, flush=True)
    parts = []
    from tests.e2e.conftest import _why_no_browser

    missing = _why_no_browser()
    if missing is not None and sections != ["grasp"]:
        parts.append(f"The browser and start-up sections need Chromium and Playwright: "
                     f"{missing}; skipped.\n")
        print(parts[-1], flush=True)
        sections = [s for s in sections if s == "grasp"]
    if "browser" in sections:
        repeats = 1 if args.quick else max(int(args.repeats or 3), 1)
        parts.append(browser_section(repeats, args.quick))
        print(parts[-1], flush=True)
    if "startup" in sections:
        parts.append(startup_section(args.quick))
        print(parts[-1], flush=True)
    if "grasp" in sections:
        parts.append(grasp_section(args.quick, args.components))
        print(parts[-1], flush=True)
    emit(text + "\n" + "\n".join(parts)
         + f"\nLoad average at the end (1/5/15 min): {load_average()}.\n", args.out)


if __name__ == "__main__":
    main()
