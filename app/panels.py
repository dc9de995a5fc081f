"""The viser GUI: one tab per concern (Data, Model, View, Query, Export) below a status line.

Only builds the widgets; :mod:`app.controller` wires them to the state. The
quoted labels ("Components", "Fit", "Upload data", "Export model", ...) are
part of the interface: tests and docs use them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import viser
import viser.uplot as uplot

from .query import POS_TO_ORI
from .state import COVARIANCE_TYPES, REG_CHOICES, FitSettings


def _reg_label(value: float) -> str:
    return min(REG_CHOICES, key=lambda s: abs(np.log10(float(s)) - np.log10(max(value, 1e-12))))


@dataclass
class Panels:
    """Handles of every widget (attributes named after their labels)."""

    status: Any
    # Data
    dataset: Any
    upload: Any
    data_info: Any
    robot_folder: Any
    link: Any
    samples: Any
    joints_folder: Any
    var_time: Any
    var_position: Any
    var_orientation: Any
    fit_samples: Any
    # Model
    components: Any
    covariance: Any
    regularisation: Any
    max_iter: Any
    restarts: Any
    fit: Any
    auto_refit: Any
    stop: Any
    progress: Any
    progress_text: Any
    ll_plot: Any
    k_range: Any
    select: Any
    bic_plot: Any
    bic_text: Any
    # View
    show_points: Any
    point_size: Any
    max_points: Any
    show_data_frames: Any
    data_frames: Any
    show_means: Any
    mean_size: Any
    sigma1: Any
    sigma2: Any
    sigma3: Any
    show_uncertainty: Any
    uncertainty_samples: Any
    show_robot: Any
    # Query
    query_mode: Any
    query_time: Any
    readout: Any
    reset_gizmo: Any
    # Export
    export_model: Any
    import_model: Any
    export_query: Any
    export_data: Any
    tabs: Any = None
    joint_sliders: list = field(default_factory=list)


def _xy_scales() -> dict:
    return {"x": uplot.Scale(time=False, auto=True), "y": uplot.Scale(auto=True)}


def _xy_axes() -> tuple[uplot.Axis, ...]:
    # a wide y axis: log-likelihood and BIC ticks have many digits (uPlot clips them)
    return (uplot.Axis(), uplot.Axis(size=80))


def _ll_series() -> tuple[uplot.Series, ...]:
    return (uplot.Series(label="iteration"),
            uplot.Series(label="log-likelihood", stroke="#1f77b4", width=2))


def build(server: viser.ViserServer, settings: FitSettings, choices: list[str],
          initial_choice: str) -> Panels:
    """Create every widget on ``server.gui`` (shared by all browser tabs)."""
    gui = server.gui
    gui.configure_theme(show_share_button=False, control_width="large",
                        titlebar_content=None, brand_color=(30, 110, 200))
    status = gui.add_markdown("**qgmm** · loading…")
    tabs = gui.add_tab_group()
    with tabs.add_tab("Data", icon=None):
        dataset = gui.add_dropdown("Dataset", choices, initial_value=initial_choice,
                                   hint="Bundled robots (reachable space) and pose datasets")
        upload = gui.add_upload_button("Upload data", icon=viser.Icon.UPLOAD,
                                       hint="A pose file (CSV, TUM, NPZ) or a URDF")
        data_info = gui.add_markdown("")
        with gui.add_folder("Robot") as robot_folder:
            link = gui.add_dropdown("End-effector link", ["-"], initial_value="-")
            samples = gui.add_number("Samples", 20000, min=100, max=1_000_000, step=1000)
            with gui.add_folder("Joints", expand_by_default=False) as joints_folder:
                pass
        robot_folder.visible = False
        gui.add_markdown("**Variables to model**")
        var_time = gui.add_checkbox("Time", "time" in settings.variables)
        var_position = gui.add_checkbox("Position", "position" in settings.variables)
        var_orientation = gui.add_checkbox("Orientation", "orientation" in settings.variables)
        fit_samples = gui.add_number("Fit samples", settings.max_fit_samples, min=100,
                                     max=2_000_000, step=1000,
                                     hint="Larger data is fitted on a fixed random subset")
    with tabs.add_tab("Model"):
        components = gui.add_slider("Components", 1, 50, 1, settings.n_components)
        covariance = gui.add_dropdown("Covariance", COVARIANCE_TYPES,
                                      initial_value=settings.covariance_type)
        regularisation = gui.add_dropdown("Regularisation", REG_CHOICES,
                                          initial_value=_reg_label(settings.reg_covar),
                                          hint="reg_covar added to every covariance (m², rad²)")
        max_iter = gui.add_slider("Max iterations", 5, 500, 5, settings.max_iter)
        restarts = gui.add_slider("Restarts", 1, 10, 1, settings.n_init)
        fit = gui.add_button("Fit", icon=viser.Icon.PLAYER_PLAY, color="blue")
        stop = gui.add_button("Stop", icon=viser.Icon.PLAYER_STOP, color="red")
        auto_refit = gui.add_checkbox("Auto refit", True,
                                      hint="Refit whenever a setting or the data changes")
        progress = gui.add_progress_bar(0.0, animated=False)
        progress_text = gui.add_markdown("No fit yet.")
        ll_plot = gui.add_uplot((np.array([0.0, 1.0]), np.array([0.0, 0.0])), _ll_series(),
                                title="log-likelihood per iteration", aspect=2.0,
                                scales=_xy_scales(), axes=_xy_axes())
        with gui.add_folder("Model selection", expand_by_default=True):
            k_range = gui.add_multi_slider("K range", 1, 50, 1, (1, 12), min_range=1)
            select = gui.add_button("Select K by BIC", icon=viser.Icon.CHART_LINE)
            bic_plot = gui.add_uplot(
                (np.array([0.0, 1.0]), np.array([0.0, 0.0]), np.array([np.nan, np.nan])),
                (uplot.Series(label="K"),
                 uplot.Series(label="BIC", stroke="#d62728", width=2),
                 uplot.Series(label="best", stroke="#2ca02c", width=0,
                              points=uplot.Series_Points(show=True, size=12, fill="#2ca02c"))),
                title="BIC against K (lower is better)", aspect=2.0, scales=_xy_scales(),
                axes=_xy_axes())
            bic_text = gui.add_markdown("")
    with tabs.add_tab("View"):
        show_points = gui.add_checkbox("Data points", True)
        point_size = gui.add_slider("Point size", 0.2, 5.0, 0.1, 1.0)
        max_points = gui.add_number("Max points", 100_000, min=1000, max=5_000_000, step=1000,
                                    hint="Larger data is drawn as a random subsample")
        show_data_frames = gui.add_checkbox("Data frames", True)
        data_frames = gui.add_slider("Frames shown", 10, 3000, 10, 100)
        show_means = gui.add_checkbox("Mean frames", True)
        mean_size = gui.add_slider("Frame size", 0.2, 4.0, 0.1, 1.0)
        sigma1 = gui.add_checkbox("1σ ellipsoids", False)
        sigma2 = gui.add_checkbox("2σ ellipsoids", True)
        sigma3 = gui.add_checkbox("3σ ellipsoids", False)
        show_uncertainty = gui.add_checkbox("Orientation uncertainty", True,
                                            hint="Faint frames sampled from each component's "
                                                 "rotation covariance")
        uncertainty_samples = gui.add_slider("Uncertainty samples", 1, 60, 1, 12)
        show_robot = gui.add_checkbox("Robot", True)
    with tabs.add_tab("Query"):
        query_mode = gui.add_dropdown("Query mode", [POS_TO_ORI], initial_value=POS_TO_ORI,
                                      hint="Drag the gizmo to move the query")
        query_time = gui.add_slider("Query time", 0.0, 1.0, 0.001, 0.5, visible=False)
        readout = gui.add_markdown("Fit a model to query it.")
        reset_gizmo = gui.add_button("Reset gizmo", icon=viser.Icon.FOCUS_CENTERED)
    with tabs.add_tab("Export"):
        export_model = gui.add_button("Export model", icon=viser.Icon.DOWNLOAD,
                                      hint="Download the model as JSON (qgmm.load reads it)")
        import_model = gui.add_upload_button("Import model", icon=viser.Icon.UPLOAD,
                                             mime_type="*/*")
        export_query = gui.add_button("Export query", icon=viser.Icon.DOWNLOAD)
        export_data = gui.add_button("Export data", icon=viser.Icon.DOWNLOAD,
                                     hint="The current data as CSV (qgmm.data.load_poses reads it)")
    return Panels(**{k: v for k, v in locals().items()
                     if k in Panels.__dataclass_fields__})


def set_ll_plot(handle: Any, history: list[float] | tuple[float, ...]) -> None:
    """Log-likelihood per iteration (uPlot needs two points at least)."""
    y = np.asarray(history, dtype=float)
    if y.size == 0:
        return
    if y.size == 1:
        y = np.repeat(y, 2)
    handle.data = (np.arange(1, y.size + 1, dtype=float), y)


def set_bic_plot(handle: Any, scores: list[tuple[int, float]]) -> None:
    """BIC against K with the best K marked (a second series that is NaN elsewhere)."""
    if not scores:
        return
    k = np.array([s[0] for s in scores], dtype=float)
    b = np.array([s[1] for s in scores], dtype=float)
    if k.size == 1:
        k, b = np.array([k[0], k[0] + 1e-9]), np.repeat(b, 2)
    best = np.full_like(b, np.nan)
    best[int(np.argmin(b))] = b.min()
    handle.data = (k, b, best)


def rebuild_joint_sliders(server: viser.ViserServer, panels: Panels, names: list[str],
                          limits: np.ndarray, on_change) -> list[Any]:
    """Replace the joint sliders in the Joints folder (one per actuated joint, radians or m)."""
    for s in panels.joint_sliders:
        s.remove()
    sliders = []
    with panels.joints_folder:
        for name, (lo, hi) in zip(names, limits, strict=True):
            lo, hi = float(lo), float(hi)
            if not np.isfinite(lo) or not np.isfinite(hi) or hi <= lo:
                lo, hi = -np.pi, np.pi
            s = server.gui.add_slider(name, lo, hi, (hi - lo) / 200, (lo + hi) / 2)
            s.on_update(on_change)
            sliders.append(s)
    panels.joint_sliders = sliders
    return sliders
