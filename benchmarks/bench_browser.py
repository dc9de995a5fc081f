"""Browser: how fast the app's default scene answers in headless Chromium (software WebGL).

Issue 9 item 11: on the default start (the bundled Panda, K = 8), an "Export model" click must
download in under 2 s, and a dataset switch with two tabs open must complete in under 5 s.
Each figure is the median of ``--repeats`` runs, measured with Playwright in Debian's
/usr/bin/chromium, for the light default view and, in the same process on the same data, for
the heavy view the app had before (all 20 000 points, 100 data frames, 2σ shells, sampled
orientation-uncertainty frames): the ratio heavy / light is the figure to compare across
machines; the absolute times depend on the load (reported).

    python benchmarks/bench_browser.py
    python benchmarks/bench_browser.py --quick --out benchmarks/results/browser.md

"Switch" is the time from choosing the synthetic helix in tab 1 until both tabs show its
status (the fit included), then the same back to the robot. The fits use qgmm's compute
backend as configured: set ``QGMM_BACKEND=numpy`` to keep a slow numba path out of the scene
figures (the results file says which was used).
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

from common import base_parser, emit, environment_report, load_average, markdown_table

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def heavy_view(app) -> None:
    """The app's old default view (before item 11)."""
    from app.tabs import ViewTab

    v = app.tab(ViewTab)
    v.max_points.value = 100_000
    v.data_frames.value = True
    v.sigmas[1].value = False
    v.sigmas[2].value = True
    v.uncertainty.value = True
    app.worker.idle(60)


def measure(browser, view: str, repeats: int) -> dict[str, list[float]]:
    from app import create_app
    from app.sources import SYNTHETIC_NAME
    from tests.e2e.conftest import close_toasts, input_by_label, open_page, tab

    server, app = create_app(port=0)
    app.start()
    assert app.worker.idle(300), "the default fit did not finish"
    print(f"  {view}: app ready", flush=True)
    robot_label = app.tab(__import__("app.tabs", fromlist=["DataTab"]).DataTab).dataset.value
    if view == "heavy":
        heavy_view(app)
    out: dict[str, list[float]] = {"export": [], "switch to helix": [], "switch to robot": []}
    try:
        one, two = open_page(browser, server, 240_000), open_page(browser, server, 240_000)
        for page in (one, two):
            close_toasts(page)
        print(f"  {view}: two pages open", flush=True)
        time.sleep(2.0)
        tab(one, "Export")
        for _ in range(repeats):
            start = time.perf_counter()
            with one.expect_download(timeout=240_000):
                one.get_by_role("button", name="Export model").click()
            out["export"].append(time.perf_counter() - start)
            print(f"  {view}: export {out['export'][-1]:.2f} s", flush=True)
            time.sleep(0.5)
        for _ in range(repeats):
            for label, key in ((SYNTHETIC_NAME, "switch to helix"),
                               (robot_label, "switch to robot")):
                tab(one, "Data")
                start = time.perf_counter()
                input_by_label(one, "Dataset").click()
                one.get_by_role("option", name=label).click()
                name = "synthetic: helix" if label == SYNTHETIC_NAME else "reachable space"
                for page in (one, two):
                    page.wait_for_function(
                        "([n]) => { const t = document.body.innerText; return t.includes(n) "
                        "&& t.includes('converged') && !t.includes('Fitting') "
                        "&& !t.includes('Loading'); }", arg=[name], timeout=240_000)
                out[key].append(time.perf_counter() - start)
                print(f"  {view}: {key} {out[key][-1]:.2f} s", flush=True)
                if view == "heavy" and label != SYNTHETIC_NAME:
                    heavy_view(app)
        one.context.close()
        two.context.close()
    finally:
        app.close()
        server.stop()
    return out


def main() -> None:
    parser = base_parser(__doc__.splitlines()[0])
    args = parser.parse_args()
    repeats = 2 if args.quick else max(int(args.repeats or 3), 1)
    from playwright.sync_api import sync_playwright

    from tests.e2e.conftest import CHROMIUM, FLAGS

    text = environment_report("Browser: default scene in headless Chromium")
    results = {}
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        for view in ("light", "heavy"):
            results[view] = measure(browser, view, repeats)
            print(view, {k: [round(x, 2) for x in v] for k, v in results[view].items()},
                  flush=True)
        browser.close()
    rows = []
    for key in results["light"]:
        light = statistics.median(results["light"][key])
        heavy = statistics.median(results["heavy"][key])
        target = "< 2 s" if key == "export" else "< 5 s"
        rows.append([key, f"{light:.2f} s", f"{heavy:.2f} s", f"{heavy / light:.1f}", target])
    text += markdown_table(["action", "light default view", "old heavy view",
                            "heavy / light", "target (light)"], rows)
    import os

    text += (f"\n\nMedian of {repeats} runs each; QGMM_BACKEND="
             f"{os.environ.get('QGMM_BACKEND', 'unset (auto)')}. Load average at the end "
             f"(1/5/15 min): {load_average()}.\n")
    emit(text, args.out)


if __name__ == "__main__":
    main()
