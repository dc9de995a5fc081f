"""The Model tab: EM settings, Fit / Continue / Stop, live progress, model selection by BIC."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import viser

from qgmm import QGMM

from ..fitting import Cancelled, JobContext, run_fit, select_components
from ..state import COVARIANCE_TYPES, MAX_COMPONENTS, REG_CHOICES, FitRecord, model_from_params
from . import plots
from .base import Tab

#: Scene updates while EM runs: glyphs at most this often (s), point colours less often.
PROGRESS_INTERVAL = 0.1
COLOR_INTERVAL = 0.7


def _reg_label(value: float) -> str:
    return min(REG_CHOICES, key=lambda s: abs(np.log10(float(s)) - np.log10(max(value, 1e-12))))


class ModelTab(Tab):
    title = "Model"

    def build(self, gui: Any) -> None:
        s = self.app.state.settings
        change = self.app.change_settings
        self.components = gui.add_slider("Components", 1, MAX_COMPONENTS, 1, s.n_components)
        self.components.on_update(lambda e: change(e, n_components=int(
            self.components.value)))
        self.covariance = gui.add_dropdown("Covariance", COVARIANCE_TYPES,
                                           initial_value=s.covariance_type)
        self.covariance.on_update(lambda e: change(e, covariance_type=str(
            self.covariance.value)))
        self.regularisation = gui.add_dropdown(
            "Regularisation", REG_CHOICES, initial_value=_reg_label(s.reg_covar),
            hint="reg_covar added to every covariance (m², rad²)")
        self.regularisation.on_update(lambda e: change(e, reg_covar=float(
            self.regularisation.value)))
        self.max_iter = gui.add_slider("Max iterations", 5, 2000, 5, s.max_iter,
                                       hint="EM stops here if it has not converged; Continue "
                                            "runs that many more")
        self.max_iter.on_update(lambda e: change(e, max_iter=int(self.max_iter.value)))
        self.restarts = gui.add_slider("Restarts", 1, 10, 1, s.n_init)
        self.restarts.on_update(lambda e: change(e, n_init=int(self.restarts.value)))
        self.fit = gui.add_button("Fit", icon=viser.Icon.PLAYER_PLAY, color="blue")
        self.fit.on_click(lambda e: self.request_fit(e.client))
        self.resume = gui.add_button("Continue", icon=viser.Icon.PLAYER_TRACK_NEXT,
                                     hint="Run more EM iterations from the current model")
        self.resume.on_click(lambda e: self.request_fit(e.client, resume=True))
        self.stop = gui.add_button("Stop", icon=viser.Icon.PLAYER_STOP, color="red",
                                   disabled=True, hint="Cancel the running fit")
        self.stop.on_click(self._on_stop)
        self.auto = gui.add_checkbox("Auto refit", True,
                                     hint="Refit whenever a setting or the data changes")
        self.progress = gui.add_progress_bar(0.0, animated=False)
        self.progress_text = gui.add_markdown("No fit yet.")
        self.ll_plot = plots.add_ll_plot(gui)
        with gui.add_folder("Model selection", expand_by_default=True):
            self.k_range = gui.add_multi_slider("K range", 1, MAX_COMPONENTS, 1, (1, 12),
                                                min_range=1)
            self.select = gui.add_button(
                "Select K by BIC", icon=viser.Icon.CHART_LINE,
                hint="Fit every K in the range (and beyond, while BIC still falls at its top)")
            self.select.on_click(lambda e: self.request_selection(e.client))
            self.bic_plot = plots.add_bic_plot(gui)
            self.bic_text = gui.add_markdown("")
        self._fit_started_version = -1

    @property
    def auto_refit(self) -> bool:
        return bool(self.auto.value)

    # ----------------------------------------------------------- handlers
    def _on_stop(self, event: Any) -> None:
        app = self.app
        running = app.worker.running
        app.worker.stop()
        self.progress.animated = False
        self.stop.disabled = True
        if running is None:
            return
        with app.state.lock:
            replaced = app.state.model_version != self._fit_started_version
        app.set_activity("The fit had already finished; its model is the current one."
                         if replaced else "Stopped; the previous model is kept.")

    def request_fit(self, client: Any = None, resume: bool = False) -> None:
        """Fit with the current settings (cancels a running job); ``resume``: continue EM
        from the current model."""
        start = self.app.model if resume else None
        if resume and start is None:
            self.app.notify("Nothing to continue", "fit a model first", client)
            return
        self.stop.disabled = False
        self.app.worker.submit(lambda ctx: self.fit_job(ctx, client, start), "fit")

    def request_selection(self, client: Any = None) -> None:
        lo, hi = (int(v) for v in self.k_range.value)
        self.stop.disabled = False
        self.app.worker.submit(lambda ctx: self._select(ctx, range(lo, hi + 1), client),
                               "select")

    # --------------------------------------------------------------- jobs
    def fit_job(self, ctx: JobContext, client: Any, start: QGMM | None = None) -> None:
        """Fit in the worker, drawing EM's progress; commits the model when done."""
        self.stop.disabled = False
        try:
            self._fit(ctx, client, start)
        finally:
            if not ctx.cancelled() or ctx.worker.stop_requested(ctx):
                self.stop.disabled = True

    def _fit(self, ctx: JobContext, client: Any, start: QGMM | None) -> None:
        app = self.app
        try:
            settings, space, X, version = app.state.fit_snapshot()
        except ValueError as exc:
            app.notify("Cannot fit", str(exc), client)
            app.set_activity("")
            return
        with app.state.lock:
            self._fit_started_version = app.state.model_version
        history: list[float] = []
        clock = {"draw": 0.0, "color": time.monotonic(), "init": 0}
        K = settings.n_components if start is None else start.n_components
        app.set_activity(f"Fitting K = {K} on {X.shape[0]} samples…")
        self.progress.value, self.progress.animated = 0.0, True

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
                n_init = 1 if start is not None else settings.n_init
                done = progress.init * settings.max_iter + progress.iteration
                self.progress.value = float(min(99.0, 100.0 * done / (settings.max_iter
                                                                       * n_init)))
                restart = f" · restart {progress.init + 1}/{n_init}" if n_init > 1 else ""
                self.progress_text.content = (
                    f"Fitting K = {K}: iteration {progress.iteration} · log-likelihood "
                    f"{progress.log_likelihood:.4g}{restart}")
                plots.set_ll_plot(self.ll_plot, history)
                try:
                    now_model = model_from_params(space, settings.covariance_type,
                                                  progress.weights, progress.means,
                                                  progress.covariances, model)
                except (ValueError, np.linalg.LinAlgError):
                    return
                recolor = now - clock["color"] > COLOR_INTERVAL
                if recolor:
                    clock["color"] = now
                from .view import ViewTab

                app.tab(ViewTab).draw_progress(now_model, recolor)
            app.worker.commit(ctx, draw)

        try:
            model, record = run_fit(settings, space, X, ctx, on_progress, start=start)
        except Cancelled:
            raise
        except ValueError as exc:
            self._failed(ctx, str(exc), client)
            return
        if start is not None:
            record = FitRecord(record.n_components, record.n_iter, record.log_likelihood,
                               record.converged, record.n_samples, record.seconds,
                               record.history, note="continued")
        self._commit(ctx, model, record, version)

    def _failed(self, ctx: JobContext, message: str, client: Any) -> None:
        def restore() -> None:
            self.app.notify("Fit failed", f"{message}. The previous model is kept.", client)
            self.progress.animated, self.progress.value = False, 0.0
            self.progress_text.content = f"Fit failed: {message}"
            self.app.redraw()
        self.app.worker.commit(ctx, restore)
        self.app.set_activity("")

    def _commit(self, ctx: JobContext, model: QGMM, record: FitRecord, version: int) -> bool:
        st = self.app.state
        ok = self.app.worker.commit(ctx, lambda: st.commit_model(model, record, version))
        if ok:
            self.app.model_changed()
        return ok

    def _select(self, ctx: JobContext, ks: range, client: Any) -> None:
        app = self.app
        self.stop.disabled = False
        try:
            settings, space, X, version = app.state.fit_snapshot()
        except ValueError as exc:
            app.notify("Cannot select K", str(exc), client)
            self.stop.disabled = True
            return
        with app.state.lock:
            self._fit_started_version = app.state.model_version
        app.set_activity(f"Selecting K from {ks.start} by BIC…")
        self.progress.animated = True

        def on_result(k: int, bic: float, scores: list[tuple[int, float]]) -> None:
            def draw() -> None:
                self.progress.value = min(99.0, 100.0 * len(scores) / len(ks))
                plots.set_bic_plot(self.bic_plot, scores)
                best = min(scores, key=lambda s: s[1])
                self.bic_text.content = f"K = {k}: BIC {bic:.6g} · best so far K = {best[0]}"
            app.worker.commit(ctx, draw)

        try:
            sel = select_components(settings, space, X, ks, ctx, on_result,
                                    extend_to=MAX_COMPONENTS)
        except Cancelled:
            raise
        except ValueError as exc:
            self._failed(ctx, str(exc), client)
            self.stop.disabled = True
            return
        best = sel.best
        app.state.selection = sel.scores
        r = sel.record
        record = FitRecord(r.n_components, r.n_iter, r.log_likelihood, r.converged,
                           r.n_samples, r.seconds, r.history, note="best K by BIC")

        def finish() -> None:
            plots.set_bic_plot(self.bic_plot, sel.scores)
            self.bic_text.content = sel.summary() + "; it is now the model."
            app.state.update_settings(n_components=best[0])
            with app.quietly():
                self.components.value = best[0]
        if app.worker.commit(ctx, finish):
            self._commit(ctx, sel.model, record, version)
            app.notify("Model selection", sel.summary().replace("**", ""), client, error=False)
        self.stop.disabled = True

    # -------------------------------------------------------------- hooks
    def on_model(self, model: QGMM | None, record: FitRecord | None) -> None:
        self.progress.animated = False
        if model is None or record is None:
            self.progress.value = 0.0
            self.progress_text.content = "No model."
            return
        self.progress.value = 100.0
        self.progress_text.content = "Last fit: " + record.status()
        plots.set_ll_plot(self.ll_plot, record.history)
        with self.app.quietly():
            self.components.value = int(model.n_components)
            self.covariance.value = model.covariance_type
