"""The app's Grasp tab: time from a gizmo update to the redrawn scene (server side).

The app opens the bundled Panda (its sampled reachable space, a K-component model, default 16)
and the Grasp tab shows the mug (an 8-component grasp model). Each measurement is one
``GraspTab.set_pose(p, dragging=True)`` along a drag path: what the tab does for a gizmo
"update" message (the gizmo handler only records the pose and hands this to a thread). It runs
``qgmm.reachable_grasps``, moves the object, updates the batched gripper glyphs in place and
the readout, solves IK for the best grasp and poses the robot: everything the server does
between the browser's gizmo message and the scene messages it sends back (the browser's own
render time and the network are not included). While dragging the tab takes the fast path (no
refinement of the best grasp); the release ("end") refines once, timed separately. The peer,
in the same process at the same poses, is ``reachable_grasps`` alone, so the ratio is the cost
of drawing and IK.

    python benchmarks/bench_grasp_drag.py              # K = 16, 40 updates
    python benchmarks/bench_grasp_drag.py --quick      # K = 4, 8 updates
    python benchmarks/bench_grasp_drag.py --out benchmarks/results/grasp_drag.md
"""

from __future__ import annotations

import statistics
import time

import numpy as np
from common import (
    apply_thread_limit,
    base_parser,
    emit,
    environment_report,
    fmt_time,
    load1,
    markdown_table,
)


def main() -> None:
    parser = base_parser(__doc__.splitlines()[0])
    parser.add_argument("--components", type=int, default=None)
    args = parser.parse_args()
    K = args.components or (4 if args.quick else 16)
    n = args.repeats or (8 if args.quick else 40)
    apply_thread_limit(args.blas_threads)
    header = environment_report("Grasp tab: gizmo update to redrawn scene")
    print(header, flush=True)

    from app import create_app
    from app.sources import default_choice
    from app.tabs import GraspTab
    from qgmm import reachable_grasps

    server, app = create_app(port=0, n_components=K)
    app.robot_samples = 5000 if args.quick else 20_000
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
        tab.show.value = True  # draws the object, the glyphs and the robot once
        if tab.last is None:
            raise SystemExit("the Grasp tab gave no answer")
        path = [(0.35 + 0.4 * s, 0.25 * np.sin(4 * s), 0.1 + 0.1 * s)
                for s in np.linspace(0.0, 1.0, n)]
        drag, alone, release, loads = [], [], [], []
        _, grasp = tab._grasp_model(tab.choice.value)
        tau = tab._threshold_for(app.model, app.state.model_version)
        tab.set_pose(path[0], dragging=True)  # warm-up
        for i, p in enumerate(path):
            t0 = time.perf_counter()
            tab.set_pose(p, dragging=True)
            drag.append(time.perf_counter() - t0)
            if tab.last_pose is None or not np.allclose(tab.last_pose[0], p):
                raise SystemExit(f"the update for {p} was not drawn in the call (coalesced "
                                 "into another thread's redraw): the timing would be empty")
            t0 = time.perf_counter()
            reachable_grasps(app.model, grasp, np.array(p), tab.wxyz, n_samples=1000,
                             threshold=tau, random_state=0, refine_steps=0)
            alone.append(time.perf_counter() - t0)
            if i % 4 == 3:  # a release now and then: the refined update
                t0 = time.perf_counter()
                tab.set_pose(p, dragging=False)
                release.append(time.perf_counter() - t0)
            loads.append(load1())
        fraction = tab.last.fraction
    finally:
        app.close()
        server.stop()
    med_d, med_a, med_r = (statistics.median(v) for v in (drag, alone, release))

    def row(what: str, v: list[float], ratio: str) -> list[str]:
        return [what, fmt_time(statistics.median(v)), f"{min(v):.3g}-{max(v):.3g}",
                fmt_time(float(np.percentile(v, 90))), ratio, f"{max(loads):.1f}"]

    rows = [row(f"gizmo update -> redrawn scene (reach K={K}, grasp K=8), dragging", drag,
                f"{med_d / med_a:.1f}x peer"),
            row("  release: refined update (product density, 3 steps)", release,
                f"{med_r / med_a:.1f}x peer"),
            row("  peer: reachable_grasps alone (n_samples=1000, no refinement)", alone, "1x")]
    table = markdown_table(["what", "median", "spread (s)", "p90", "ratio", "load (max)"],
                           rows)
    emit(header + "\n" + table + f"\n\n{n} updates along a drag path; last reachable fraction "
         f"{fraction:.2f}.\n", args.out)


if __name__ == "__main__":
    main()
