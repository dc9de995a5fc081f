"""The app: wires the panels and the scene to the state and the fit worker.

Threads: viser runs plain callbacks on its thread pool; here they only record
intent in :class:`~app.state.AppState` and submit jobs. One worker thread
(:class:`~app.fitting.Worker`) loads data, samples robots, fits and selects K;
it is the only thread that changes the data or the model, and it draws the
model as EM iterates. The query is answered in the callback thread (a
regression costs about a millisecond), serialised by a lock.
"""

from __future__ import annotations

import contextlib
import io
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import viser

import qgmm
from qgmm import QGMM

from . import panels as panels_mod
from . import sources
from .drawing import Extent, component_glyphs, point_colors
from .fitting import Cancelled, JobContext, Worker, run_fit, select_components
from .query import (
    ORI_TO_POS,
    POS_TO_ORI,
    TIME_TO_POSE,
    QueryResult,
    available_modes,
    mode_variables,
    readout,
    reference_log_density,
    run_query,
)
from .scene import SceneView, ViewSettings
from .sources import Dataset, RobotSource
from .state import AppState, FitRecord, FitSettings, display_subset, model_from_params

#: Data rows whose density the query is compared with.
REFERENCE_ROWS = 2000
#: Scene updates while EM runs: glyphs at most this often (s), colours less often.
PROGRESS_INTERVAL = 0.1
COLOR_INTERVAL = 0.7
UPLOAD_PREFIX = "upload: "


@dataclass
class Display:
    """Rows of the current data that are drawn: point subsample and frame subsample."""

    data_version: int
    index: np.ndarray
    positions: np.ndarray | None
    frame_index: np.ndarray
    cache: dict

    def X(self, data: Dataset, names: tuple[str, ...]) -> np.ndarray:
        key = tuple(names)
        if key not in self.cache:
            self.cache[key] = data.array(names, self.index)
        return self.cache[key]


class App:
    """One app per viser server; every browser tab shares its state."""

    def __init__(self, server: viser.ViserServer, settings: FitSettings | None = None,
                 robot_samples: int = 20000) -> None:
        from .blas import limit_blas_threads

        limit_blas_threads()
        self.server = server
        self.state = AppState(settings)
        self.robot_samples = int(robot_samples)
        self.worker = Worker(on_error=self._unexpected_error)
        self.scene = SceneView(server)
        self.catalog = sources.catalogue()
        self.uploads: dict[str, Dataset | RobotSource] = {}
        self._quiet = threading.local()
        self._query_lock = threading.RLock()
        self._reference: tuple[Any, np.ndarray] | None = None
        self._display: Display | None = None
        self._gizmo: Any = None
        self._gizmo_kind: str | None = None
        self._gizmo_reset_pending = True
        self.last_query: QueryResult | None = None
        self.activity = "starting"
        first = sources.default_choice(self.catalog)
        self.panels = panels_mod.build(server, self.state.settings, list(self.catalog), first)
        self._wire()
        server.on_client_connect(self._on_connect)

    # ============================================================ starting
    def start(self, choice: str | None = None, data: Dataset | None = None,
              robot: RobotSource | None = None, model: QGMM | None = None,
              model_name: str = "model") -> None:
        """Open something at start-up: a catalogue label, data, a robot, and/or a model."""
        if robot is not None:
            label = self._remember_upload(f"{Path(robot.path).name}", robot)
            self._submit_load(lambda ctx: sources.sample_robot(robot, cancelled=ctx.cancelled),
                              label=label, model=model)
        elif data is not None:
            label = self._remember_upload(data.name, data)
            self._submit_load(lambda ctx: data, label=label, model=model)
        elif model is not None:
            samples = sources.model_samples(model, name=model_name)
            label = self._remember_upload(samples.name, samples)
            self._submit_load(lambda ctx: samples, label=label, model=model)
        else:
            self.choose(choice or self.panels.dataset.value)

    def choose(self, label: str, client: Any = None) -> None:
        """Open a Data dropdown entry (bundled robot or dataset, or an earlier upload)."""
        if label in self.uploads:
            entry = self.uploads[label]
            if isinstance(entry, RobotSource):
                self._submit_load(lambda ctx: sources.sample_robot(entry, cancelled=ctx.cancelled),
                                  label=label, client=client)
            else:
                self._submit_load(lambda ctx: entry, label=label, client=client)
            return
        with self.quietly():
            if label in self.panels.dataset.options:
                self.panels.dataset.value = label
        kind, path = self.catalog[label]
        if kind == "synthetic":
            self._submit_load(lambda ctx: sources.synthetic_helix(), label=label, client=client)
        elif kind == "dataset":
            self._submit_load(lambda ctx: sources.load_pose_file(path), label=label,
                              client=client)
        else:
            def load(ctx: JobContext) -> Dataset:
                robot = sources.load_robot(path)
                ctx.check()
                src = RobotSource(robot, path, robot.default_link, self.robot_samples)
                return sources.sample_robot(src, cancelled=ctx.cancelled)
            self._submit_load(load, label=label, client=client)

    def close(self) -> None:
        self.worker.close()

    # =========================================================== helpers
    @contextlib.contextmanager
    def quietly(self):
        """Set GUI values from Python without their callbacks acting on them."""
        old = getattr(self._quiet, "on", False)
        self._quiet.on = True
        try:
            yield
        finally:
            self._quiet.on = old

    def _is_quiet(self) -> bool:
        return getattr(self._quiet, "on", False)

    def notify(self, title: str, body: str, client: Any = None, error: bool = True) -> None:
        """A notification to one client (or all), recorded in ``state.messages``."""
        self.state.note(title, body)
        targets = [client] if client is not None else list(self.server.get_clients().values())
        for c in targets:
            try:
                c.add_notification(title, body, color="red" if error else "green",
                                   auto_close_seconds=None if error else 6.0)
            except Exception:  # noqa: BLE001 - a client that just left
                pass

    def _unexpected_error(self, label: str, exc: BaseException) -> None:
        self.notify(f"{label} failed", f"{type(exc).__name__}: {exc}")
        self._set_activity("")

    def _set_activity(self, text: str) -> None:
        self.activity = text
        self._update_status()

    def _update_status(self) -> None:
        st = self.state
        with st.lock:
            data, record = st.data, st.record
        lines = []
        if data is not None:
            lines.append(f"**{data.name}** · {len(data)} poses · "
                         f"{', '.join(data.variables)}")
        lines.append(f"Model: {record.status()}" if record is not None else "Model: none yet")
        if self.activity:
            lines.append(f"*{self.activity}*")
        self.panels.status.content = "  \n".join(lines)

    def _remember_upload(self, name: str, entry: Dataset | RobotSource) -> str:
        label = UPLOAD_PREFIX + name
        self.uploads[label] = entry
        with self.quietly():
            options = list(self.panels.dataset.options)
            if label not in options:
                self.panels.dataset.options = options + [label]
            self.panels.dataset.value = label
        return label

    # ======================================================== data loading
    def _submit_load(self, loader, label: str, client: Any = None, model: QGMM | None = None,
                     on_fail_restore: bool = True) -> None:
        previous = self.panels.dataset.value

        def job(ctx: JobContext) -> None:
            self._set_activity(f"Loading {label}…")
            try:
                data = loader(ctx)
            except Cancelled:
                raise
            except Exception as exc:  # noqa: BLE001 - any bad file: say so, keep what we have
                text = str(exc)
                self.notify("Could not load data",
                            text if text.startswith(label) else f"{label}: {text}", client)
                if on_fail_restore:
                    self._restore_dataset_choice(previous)
                self._set_activity("")
                return
            ctx.check()
            if model is not None and not set(model.space.names) <= set(data.variables):
                self.notify("Model does not fit the data",
                            f"the model has {list(model.space.names)}, the data "
                            f"{list(data.variables)}", client)
                self._set_activity("")
                return
            if not self.worker.commit(ctx, lambda: self.state.set_data(data)):
                return
            self._after_data(data)
            if model is not None:
                self._adopt_model(model, FitRecord(
                    model.n_components, int(getattr(model, "n_iter_", 0)),
                    float(getattr(model, "lower_bound_", float("nan"))),
                    bool(getattr(model, "converged_", False)), len(data), 0.0,
                    tuple(getattr(model, "history_", ())), note="imported"))
            elif self.panels.auto_refit.value or self.state.model is None:
                self._fit(ctx, client)
            else:
                self._draw_model_now()
                self._set_activity("")

        self.worker.submit(job, "load")

    def _restore_dataset_choice(self, label: str) -> None:
        with self.quietly():
            if label in self.panels.dataset.options:
                self.panels.dataset.value = label

    def _after_data(self, data: Dataset) -> None:
        """Sync the Data panel with new data, frame cameras, draw points and the robot."""
        p, st = self.panels, self.state
        with self.quietly():
            have = data.variables
            for name, box in (("time", p.var_time), ("position", p.var_position),
                              ("orientation", p.var_orientation)):
                box.disabled = name not in have
                box.value = name in st.settings.variables
            if data.time is not None:
                lo, hi = float(np.min(data.time)), float(np.max(data.time))
                if hi <= lo:
                    hi = lo + 1.0
                p.query_time.min, p.query_time.max = lo, hi
                p.query_time.step = (hi - lo) / 500
                p.query_time.value = (lo + hi) / 2
                st.query.time = (lo + hi) / 2
        info = [f"{len(data)} poses ({data.source})"]
        if data.demo is not None:
            info.append(f"{np.unique(data.demo).size} demonstrations")
        if len(data) > st.settings.max_fit_samples:
            info.append(f"fitted on a random {st.settings.max_fit_samples} of them")
        if len(data) > st.display_points:
            info.append(f"{st.display_points} drawn")
        p.data_info.content = " · ".join(info)
        self._setup_robot(data.robot)
        self._display = None
        self._reference = None
        self.scene.set_extent(Extent.of(data.positions))
        self._draw_data()
        self._gizmo_reset_pending = True
        self._place_gizmo(reset=True)

    def _setup_robot(self, source: RobotSource | None) -> None:
        p = self.panels
        if source is None:
            p.robot_folder.visible = False
            self.scene.show_robot(None)
            panels_mod.rebuild_joint_sliders(self.server, p, [], np.zeros((0, 2)), None)
            return
        robot = source.robot
        with self.quietly():
            links = list(robot.link_names)
            p.link.options = links
            p.link.value = source.link if source.link in links else links[-1]
            p.samples.value = int(source.samples)
        p.robot_folder.visible = True
        urdf = self.scene.show_robot(robot.urdf)
        names = list(robot.joint_names)
        limits = np.asarray(robot.joint_limits, dtype=float)

        def on_joint(_event: Any) -> None:
            q = np.array([s.value for s in p.joint_sliders], dtype=float)
            if urdf is not None:
                with contextlib.suppress(Exception):
                    urdf.update_cfg(q)
        panels_mod.rebuild_joint_sliders(self.server, p, names, limits, on_joint)
        if urdf is not None and names:
            with contextlib.suppress(Exception):
                urdf.update_cfg(np.array([s.value for s in p.joint_sliders]))
        self.scene.set_robot_visible(p.show_robot.value)

    def _display_rows(self) -> Display | None:
        st = self.state
        with st.lock:
            data, version = st.data, st.data_version
        if data is None:
            return None
        d = self._display
        if d is None or d.data_version != version:
            idx = display_subset(len(data), st.display_points)
            frames = display_subset(len(data), max(int(self.panels.data_frames.value), 1),
                                    seed=2)
            d = Display(version, idx, None if data.positions is None else data.positions[idx],
                        frames, {})
            self._display = d
        return d

    # ============================================================== drawing
    def _view(self) -> ViewSettings:
        p = self.panels
        return ViewSettings(
            show_points=p.show_points.value, point_size=float(p.point_size.value),
            show_data_frames=p.show_data_frames.value, data_frames=int(p.data_frames.value),
            show_means=p.show_means.value, mean_size=float(p.mean_size.value),
            sigmas=tuple(s for s, box in ((1, p.sigma1), (2, p.sigma2), (3, p.sigma3))
                         if box.value),
            show_orientation_uncertainty=p.show_uncertainty.value,
            uncertainty_samples=int(p.uncertainty_samples.value),
            show_robot=p.show_robot.value)

    def _draw_data(self, model: QGMM | None = None) -> None:
        """Points (coloured by component if there is a model) and data frames."""
        d = self._display_rows()
        data = self.state.data
        if d is None or data is None:
            return
        self.scene.view = self._view()
        model = model if model is not None else self.state.model
        self._color_points(model, d, data)
        if data.positions is not None and data.quaternions is not None:
            fi = d.frame_index
            self.scene.draw_data_frames(data.positions[fi], data.quaternions[fi])
        else:
            self.scene.draw_data_frames(None, None)

    def _color_points(self, model: QGMM | None, d: Display, data: Dataset) -> None:
        if d.positions is None:
            self.scene.draw_points(None, np.zeros((0, 3), np.uint8), None)
            return
        if model is None or not set(model.space.names) <= set(data.variables):
            colors = np.tile(np.array([120, 120, 130], np.uint8), (len(d.index), 1))
        else:
            labels = model.predict(d.X(data, model.space.names))
            colors = point_colors(labels, model.n_components)
        self.scene.draw_points(d.positions, colors, key=d.data_version)

    def _glyphs(self, model: QGMM):
        data, d = self.state.data, self._display_rows()
        resp = None
        positions = None
        if "position" not in model.space.names and d is not None and d.positions is not None:
            positions = d.positions
            resp = model.predict_proba(d.X(data, model.space.names))
        return component_glyphs(model, positions, resp)

    def _draw_model_now(self) -> None:
        """Redraw the committed model (after a view change or a commit)."""
        model = self.state.model
        self.scene.view = self._view()
        self.scene.draw_model(None if model is None else self._glyphs(model))

    def _redraw_view(self, _event: Any = None) -> None:
        self.scene.view = self._view()
        self._draw_data()
        self._draw_model_now()
        self.scene.set_robot_visible(self.panels.show_robot.value)

    # =============================================================== fitting
    def request_fit(self, client: Any = None) -> None:
        """Fit with the current settings (cancels a running job)."""
        self.worker.submit(lambda ctx: self._fit(ctx, client), "fit")

    def _fit(self, ctx: JobContext, client: Any) -> None:
        try:
            settings, space, X, _version = self.state.fit_snapshot()
        except ValueError as exc:
            self.notify("Cannot fit", str(exc), client)
            self._set_activity("")
            return
        p = self.panels
        history: list[float] = []
        clock = {"draw": 0.0, "color": time.monotonic(), "init": 0}
        d = self._display_rows()
        data = self.state.data
        K = settings.n_components
        self._set_activity(f"Fitting K = {K} on {X.shape[0]} samples…")
        p.progress.value = 0.0
        p.progress.animated = True

        def on_progress(progress, model: QGMM) -> None:
            if progress.init != clock["init"]:
                history.clear()
                clock["init"] = progress.init
            history.append(float(progress.log_likelihood))
            now = time.monotonic()
            if now - clock["draw"] < PROGRESS_INTERVAL:
                return
            clock["draw"] = now

            def draw() -> None:
                total = settings.max_iter * settings.n_init
                done = progress.init * settings.max_iter + progress.iteration
                p.progress.value = float(min(99.0, 100.0 * done / total))
                restart = (f" · restart {progress.init + 1}/{settings.n_init}"
                           if settings.n_init > 1 else "")
                p.progress_text.content = (f"Fitting K = {K}: iteration {progress.iteration} · "
                                           f"log-likelihood {progress.log_likelihood:.4g}"
                                           f"{restart}")
                panels_mod.set_ll_plot(p.ll_plot, history)
                try:
                    tmp = model_from_params(space, settings.covariance_type, progress.weights,
                                            progress.means, progress.covariances, model)
                except ValueError:
                    return
                self.scene.view = self._view()
                self.scene.draw_model(self._glyphs(tmp))
                if d is not None and data is not None and now - clock["color"] > COLOR_INTERVAL \
                        and len(d.index) * K <= 2_000_000:
                    clock["color"] = now
                    self._color_points(tmp, d, data)
            self.worker.commit(ctx, draw)

        try:
            model, record = run_fit(settings, space, X, ctx, on_progress)
        except Cancelled:
            raise
        except ValueError as exc:
            self._fit_failed(ctx, str(exc), client)
            return
        self._commit_fit(ctx, model, record, _version)

    def _fit_failed(self, ctx: JobContext, message: str, client: Any) -> None:
        def restore() -> None:
            self.notify("Fit failed", f"{message}. The previous model is kept.", client)
            self.panels.progress.animated = False
            self.panels.progress.value = 0.0
            self.panels.progress_text.content = f"Fit failed: {message}"
            self._draw_model_now()
            self._draw_data()
        self.worker.commit(ctx, restore)
        self._set_activity("")

    def _commit_fit(self, ctx: JobContext, model: QGMM, record: FitRecord, version: int) -> bool:
        ok = self.worker.commit(ctx, lambda: self.state.commit_model(model, record, version))
        if ok:
            self._model_changed(record)
        return ok

    def _adopt_model(self, model: QGMM, record: FitRecord) -> None:
        self.state.set_model(model, record)
        self._sync_model_panel(model)
        self._model_changed(record)

    def _sync_model_panel(self, model: QGMM) -> None:
        p = self.panels
        with self.quietly():
            p.components.value = int(model.n_components)
            p.covariance.value = model.covariance_type
            names = model.space.names
            p.var_time.value = "time" in names
            p.var_position.value = "position" in names
            p.var_orientation.value = "orientation" in names

    def _model_changed(self, record: FitRecord) -> None:
        p = self.panels
        p.progress.animated = False
        p.progress.value = 100.0
        p.progress_text.content = ("Last fit: " + record.status())
        panels_mod.set_ll_plot(p.ll_plot, record.history)
        self._reference = None
        self._draw_data()
        self._draw_model_now()
        self._sync_query_modes()
        self._set_activity("")
        self.refresh_query()

    # ========================================================= model selection
    def request_selection(self, client: Any = None) -> None:
        lo, hi = (int(v) for v in self.panels.k_range.value)
        self.worker.submit(lambda ctx: self._select(ctx, range(lo, hi + 1), client), "select")

    def _select(self, ctx: JobContext, ks: range, client: Any) -> None:
        try:
            settings, space, X, version = self.state.fit_snapshot()
        except ValueError as exc:
            self.notify("Cannot select K", str(exc), client)
            return
        p = self.panels
        self._set_activity(f"Selecting K in {ks.start}..{ks.stop - 1} by BIC…")
        p.progress.animated = True

        def on_result(k: int, bic: float, scores: list[tuple[int, float]]) -> None:
            def draw() -> None:
                p.progress.value = 100.0 * len(scores) / len(ks)
                panels_mod.set_bic_plot(p.bic_plot, scores)
                best = min(scores, key=lambda s: s[1])
                p.bic_text.content = f"K = {k}: BIC {bic:.6g} · best so far K = {best[0]}"
            self.worker.commit(ctx, draw)

        try:
            scores, model, record = select_components(settings, space, X, ks, ctx, on_result)
        except Cancelled:
            raise
        except ValueError as exc:
            self._fit_failed(ctx, str(exc), client)
            return
        best = min(scores, key=lambda s: s[1])
        self.state.selection = scores
        record = FitRecord(record.n_components, record.n_iter, record.log_likelihood,
                           record.converged, record.n_samples, record.seconds, record.history,
                           note=f"best of K {ks.start}..{ks.stop - 1} by BIC")

        def finish() -> None:
            p.bic_text.content = (f"**Best K = {best[0]}** (BIC {best[1]:.6g}); "
                                  "it is now the model.")
            self.state.update_settings(n_components=best[0])
            with self.quietly():
                p.components.value = best[0]
        if self.worker.commit(ctx, finish):
            self._commit_fit(ctx, model, record, version)
            self.notify("Model selection", f"Best K = {best[0]} by BIC", client, error=False)

    # ================================================================= query
    def _sync_query_modes(self) -> None:
        model = self.state.model
        if model is None:
            return
        modes = available_modes(tuple(model.space.names))
        p = self.panels
        with self.quietly():
            p.query_mode.options = modes
            if p.query_mode.value not in modes:
                p.query_mode.value = modes[0]
            p.query_time.visible = "time" in model.space.names
        reset = self._gizmo is None or self._gizmo_reset_pending
        self._gizmo_reset_pending = False
        self._place_gizmo(reset=reset)

    def _gizmo_kind_for(self, mode: str, names: tuple[str, ...]) -> str:
        if mode == POS_TO_ORI:
            return "translate"
        if mode == ORI_TO_POS:
            return "rotate"
        if mode == TIME_TO_POSE:
            return "none"
        if "position" in names:
            return "translate" if "orientation" not in names else "both"
        return "rotate"

    def _place_gizmo(self, reset: bool = False) -> None:
        """(Re)create the query gizmo for the current mode; ``reset`` moves it to the
        heaviest component's centre (or the data centre)."""
        model = self.state.model
        names = tuple(model.space.names) if model is not None else ("position",)
        kind = self._gizmo_kind_for(self.panels.query_mode.value, names)
        q = self.state.query
        if reset:
            center = self.scene.extent.center
            if model is not None:
                g = self._glyphs(model)
                center = g.centers[int(np.argmax(g.weights))]
            q.position = np.asarray(center, dtype=float).copy()
            q.wxyz = np.array([1.0, 0.0, 0.0, 0.0])
            if model is not None and "orientation" in names:
                q.wxyz = self._glyphs(model).wxyz[int(np.argmax(model.weights_))].copy()
            if model is not None and "time" in names:
                t = float(model.means_[int(np.argmax(model.weights_)),
                                       model.space.columns("time")][0])
                q.time = t
                with self.quietly():
                    self.panels.query_time.value = float(np.clip(
                        t, self.panels.query_time.min, self.panels.query_time.max))
        if kind == "none":
            if self._gizmo is not None:
                self._gizmo.remove()
                self._gizmo, self._gizmo_kind = None, None
            return
        if self._gizmo is None or kind != self._gizmo_kind or reset:
            # translating moves along the world axes; rotating starts at the query orientation
            wxyz = np.array([1.0, 0.0, 0.0, 0.0]) if kind == "translate" else q.wxyz
            handle = self.scene.add_gizmo(kind, q.position, wxyz)
            handle.on_update(self._on_gizmo)
            self._gizmo, self._gizmo_kind = handle, kind

    def _on_gizmo(self, event: Any) -> None:
        handle = event.target
        with self.state.lock:
            self.state.query.position = np.array(handle.position, dtype=float)
            if self._gizmo_kind != "translate":
                self.state.query.wxyz = np.array(handle.wxyz, dtype=float)
        self.refresh_query()

    def refresh_query(self) -> QueryResult | None:
        """Answer the query at the gizmo with the current model and draw it."""
        with self._query_lock:
            st = self.state
            with st.lock:
                model, version, data = st.model, st.model_version, st.data
                q = st.query
                position, wxyz, t = q.position.copy(), q.wxyz.copy(), float(q.time)
            p = self.panels
            if model is None:
                self.scene.draw_query(None)
                p.readout.content = "Fit a model to query it."
                self.last_query = None
                return None
            names = tuple(model.space.names)
            mode = p.query_mode.value
            if mode not in available_modes(names):
                mode = available_modes(names)[0]
            try:
                ins, _ = mode_variables(mode, names)
                reference = self._reference_for(model, version, ins, data)
                result = run_query(model, mode, position, wxyz, t, reference)
            except ValueError as exc:
                p.readout.content = f"Query failed: {exc}"
                self.scene.draw_query(None)
                return None
            region = "the reachable space" if data is not None and data.robot is not None \
                else "the data"
            self.last_query = result
            self.scene.draw_query(result)
            p.readout.content = readout(result, region)
            return result

    def _reference_for(self, model: QGMM, version: int, ins: tuple[str, ...],
                       data: Dataset | None) -> np.ndarray | None:
        key = (version, ins)
        if self._reference is not None and self._reference[0] == key:
            return self._reference[1]
        if data is None or not set(ins) <= set(data.variables):
            return None
        rows = display_subset(len(data), REFERENCE_ROWS, seed=3)
        ref = reference_log_density(model, ins, data.array(ins, rows))
        self._reference = (key, ref)
        return ref

    # ================================================================ wiring
    def _wire(self) -> None:
        p = self.panels

        def setting(**kw_from_values):
            def handler(event: Any) -> None:
                if self._is_quiet():
                    return
                try:
                    self.state.update_settings(**{k: f() for k, f in kw_from_values.items()})
                except ValueError as exc:
                    self.notify("Bad setting", str(exc), getattr(event, "client", None))
                    return
                if p.auto_refit.value:
                    self.request_fit(getattr(event, "client", None))
            return handler

        p.components.on_update(setting(n_components=lambda: int(p.components.value)))
        p.covariance.on_update(setting(covariance_type=lambda: p.covariance.value))
        p.regularisation.on_update(setting(reg_covar=lambda: float(p.regularisation.value)))
        p.max_iter.on_update(setting(max_iter=lambda: int(p.max_iter.value)))
        p.restarts.on_update(setting(n_init=lambda: int(p.restarts.value)))
        p.fit_samples.on_update(setting(max_fit_samples=lambda: max(int(p.fit_samples.value),
                                                                     1)))

        def on_variables(event: Any) -> None:
            if self._is_quiet():
                return
            chosen = tuple(n for n, box in (("time", p.var_time), ("position", p.var_position),
                                            ("orientation", p.var_orientation))
                           if box.value and not box.disabled)
            if not chosen:
                self.notify("Choose a variable", "at least one variable must be modelled",
                            event.client)
                with self.quietly():
                    event.target.value = True
                return
            self.state.update_settings(variables=chosen)
            if p.auto_refit.value:
                self.request_fit(event.client)
        for box in (p.var_time, p.var_position, p.var_orientation):
            box.on_update(on_variables)

        p.fit.on_click(lambda event: self.request_fit(event.client))

        def on_stop(_event: Any) -> None:
            self.worker.stop()
            p.progress.animated = False
            self._set_activity("Stopped; the last model is kept.")
        p.stop.on_click(on_stop)
        p.select.on_click(lambda event: self.request_selection(event.client))

        def on_dataset(event: Any) -> None:
            if not self._is_quiet():
                self.choose(p.dataset.value, event.client)
        p.dataset.on_update(on_dataset)
        p.upload.on_upload(self._on_upload)

        def on_robot_change(event: Any) -> None:
            if self._is_quiet():
                return
            data = self.state.data
            if data is None or data.robot is None:
                return
            src = RobotSource(data.robot.robot, data.robot.path, p.link.value,
                              max(int(p.samples.value), 10))
            label = p.dataset.value
            if label in self.uploads:
                self.uploads[label] = src
            self._submit_load(lambda ctx: sources.sample_robot(src, cancelled=ctx.cancelled),
                              label=label, client=event.client)
        p.link.on_update(on_robot_change)
        p.samples.on_update(on_robot_change)

        for handle in (p.show_points, p.point_size, p.show_data_frames, p.show_means,
                       p.mean_size, p.sigma1, p.sigma2, p.sigma3, p.show_uncertainty,
                       p.uncertainty_samples, p.show_robot):
            handle.on_update(self._redraw_view)

        def on_frames(_event: Any) -> None:
            self._display = None
            self._redraw_view()
        p.data_frames.on_update(on_frames)

        def on_max_points(_event: Any) -> None:
            self.state.display_points = max(int(p.max_points.value), 100)
            self._display = None
            self._redraw_view()
        p.max_points.on_update(on_max_points)

        def on_mode(_event: Any) -> None:
            if self._is_quiet():
                return
            self._place_gizmo()
            self.refresh_query()
        p.query_mode.on_update(on_mode)

        def on_time(_event: Any) -> None:
            self.state.query.time = float(p.query_time.value)
            self.refresh_query()
        p.query_time.on_update(on_time)

        def on_reset(_event: Any) -> None:
            self._place_gizmo(reset=True)
            self.refresh_query()
        p.reset_gizmo.on_click(on_reset)

        p.export_model.on_click(self._on_export_model)
        p.import_model.on_upload(self._on_import_model)
        p.export_query.on_click(self._on_export_query)
        p.export_data.on_click(self._on_export_data)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        self.scene.frame_camera(client)

    # ============================================================ uploads
    def _on_upload(self, event: Any) -> None:
        upload = self.panels.upload.value
        self.upload_data(upload.name, upload.content, event.client)

    def upload_data(self, name: str, content: bytes, client: Any = None) -> None:
        """Open uploaded bytes: a URDF (sample its reachable space) or a pose file. A bad
        file gives a notification; the data and model stay."""
        if sources.is_urdf(name, content):
            def load(ctx: JobContext) -> Dataset:
                path = sources.save_upload(name, content)
                robot = sources.load_robot(path)
                ctx.check()
                src = RobotSource(robot, path, robot.default_link, self.robot_samples)
                data = sources.sample_robot(src, cancelled=ctx.cancelled)
                ctx.check()
                self._remember_upload(name, src)
                return data
        else:
            def load(ctx: JobContext) -> Dataset:
                data = sources.load_pose_bytes(name, content)
                self._remember_upload(name, data)
                return data
        self._submit_load(load, label=name, client=client)

    def _on_import_model(self, event: Any) -> None:
        upload = self.panels.import_model.value
        self.import_model(upload.name, upload.content, event.client)

    def import_model(self, name: str, content: bytes, client: Any = None) -> None:
        """Open an uploaded model file. Over the current data's variables it becomes the
        model; otherwise the data becomes samples of the model."""
        def job(ctx: JobContext) -> None:
            try:
                model = qgmm.load(content)
                sources.check_model_space(model.space)
            except ValueError as exc:
                self.notify("Could not import model",
                            f"{name}: {str(exc).replace('<bytes>: ', '')}", client)
                return
            data = self.state.data
            record = FitRecord(model.n_components, int(getattr(model, "n_iter_", 0)),
                               float(getattr(model, "lower_bound_", float("nan"))),
                               bool(getattr(model, "converged_", False)),
                               0 if data is None else len(data), 0.0,
                               tuple(getattr(model, "history_", ())), note=f"imported {name}")
            if data is not None and set(model.space.names) <= set(data.variables):
                if self.worker.commit(ctx, lambda: self.state.set_model(model, record)):
                    self._sync_model_panel(model)
                    self._model_changed(record)
                    self.notify("Model imported", f"{name}: K = {model.n_components}", client,
                                error=False)
                return
            samples = sources.model_samples(model, name=name)
            self.notify("Model imported",
                        f"{name} has {list(model.space.names)}, which the data lacks; "
                        "showing samples of the model instead", client, error=False)
            label = self._remember_upload(samples.name, samples)
            self._submit_load(lambda c: samples, label=label, client=client, model=model)
        self.worker.submit(job, "import")

    # ============================================================ exports
    def model_file(self) -> tuple[str, bytes] | None:
        """``(file name, JSON bytes)`` of the current model, or None."""
        model = self.state.model
        if model is None:
            return None
        buffer = io.StringIO()
        model.save(buffer)
        return f"qgmm-model-K{model.n_components}.json", buffer.getvalue().encode("utf-8")

    def data_file(self) -> tuple[str, bytes] | None:
        """``(file name, CSV bytes)`` of the current data, or None."""
        data = self.state.data
        if data is None:
            return None
        stem = "".join(c if c.isalnum() or c in "-_" else "_" for c in data.name)[:60]
        return f"{stem or 'data'}.csv", sources.export_csv(data)

    def _send(self, event: Any, what: str, make) -> None:
        try:
            out = make()
        except (ValueError, ImportError, OSError) as exc:
            self.notify(f"Could not export {what}", str(exc), event.client)
            return
        if out is None:
            self.notify("Nothing to export", f"there is no {what} yet", event.client)
            return
        event.client.send_file_download(out[0], out[1], save_immediately=True)

    def _on_export_model(self, event: Any) -> None:
        self._send(event, "model", self.model_file)

    def _on_export_query(self, event: Any) -> None:
        def make():
            result = self.refresh_query()
            return None if result is None else ("qgmm-query.json", result.to_json())
        self._send(event, "query", make)

    def _on_export_data(self, event: Any) -> None:
        self._send(event, "data", self.data_file)
