"""The app: the server, the state, the worker, the scene, the status line and the tabs.

Threads: viser runs plain callbacks on its thread pool; the tabs' handlers only record intent
in :class:`~app.state.AppState` and submit jobs. One worker thread
(:class:`~app.fitting.Worker`) loads data, samples robots, fits and selects K; it is the only
thread that changes the data or the model. Each tab (``app/tabs/``) builds its own widgets and
hears about new data and models through its ``on_*`` hooks.
"""

from __future__ import annotations

import contextlib
import shutil
import sys
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import viser

from qgmm import QGMM

from . import sources
from .fitting import Cancelled, JobContext, Worker
from .scene import SceneView
from .sources import Dataset, RobotSource
from .state import AppState, FitRecord, FitSettings, record_of
from .tabs import TABS
from .tabs.base import Tab
from .uploads import read_upload

T = TypeVar("T", bound=Tab)
UPLOAD_PREFIX = "upload: "


def _warm_up_kernels() -> None:
    """Compile the optional numba kernels in the background (when qgmm has them)."""
    try:
        from qgmm import kernels
    except ImportError:
        return
    warm_up = getattr(kernels, "warm_up", None)
    if warm_up is None:
        return

    def run() -> None:
        try:
            warm_up()
        except Exception as exc:  # noqa: BLE001 - said once; the kernels compile on first use
            print(f"qgmm-app: warning: compiling the numba kernels at start failed "
                  f"({type(exc).__name__}: {exc}); they compile on first use", file=sys.stderr)
    threading.Thread(target=run, name="qgmm-warm-up", daemon=True).start()


class App:
    """One app per viser server; every browser tab shares its state."""

    def __init__(self, server: viser.ViserServer, settings: FitSettings | None = None,
                 robot_samples: int = 20000) -> None:
        from .blas import limit_blas_threads

        limit_blas_threads()
        _warm_up_kernels()
        self.server = server
        self.state = AppState(settings)
        self.robot_samples = int(robot_samples)
        self.worker = Worker(on_error=self._unexpected_error)
        self.scene = SceneView(server)
        self.catalog = sources.catalogue()
        self.uploads: dict[str, Dataset | RobotSource] = {}
        self.upload_dir = Path(tempfile.mkdtemp(prefix="qgmm-app-"))
        self.activity = "starting"
        self._quiet = threading.local()
        gui = server.gui
        gui.configure_theme(show_share_button=False, control_width="large",
                            titlebar_content=None, brand_color=(30, 110, 200))
        self.status = gui.add_markdown("**qgmm** · loading…")
        self.tabs: list[Tab] = [kind(self) for kind in TABS]
        group = gui.add_tab_group()
        for t in self.tabs:
            with group.add_tab(t.title):
                t.build(gui)
        server.on_client_connect(self._on_connect)

    # --------------------------------------------------------- the context
    @property
    def model(self) -> QGMM | None:
        return self.state.model

    @property
    def data(self) -> Dataset | None:
        return self.state.data

    @property
    def robot(self) -> RobotSource | None:
        data = self.state.data
        return None if data is None else data.robot

    def tab(self, kind: type[T]) -> T:
        for t in self.tabs:
            if isinstance(t, kind):
                return t
        raise KeyError(f"no {kind.__name__} tab")

    @contextlib.contextmanager
    def quietly(self):
        old = getattr(self._quiet, "on", False)
        self._quiet.on = True
        try:
            yield
        finally:
            self._quiet.on = old

    def is_quiet(self) -> bool:
        return getattr(self._quiet, "on", False)

    def notify(self, title: str, body: str, client: Any = None, error: bool = True) -> None:
        self.state.note(title, body)
        targets = [client] if client is not None else list(self.server.get_clients().values())
        for c in targets:
            with contextlib.suppress(Exception):  # a client that just left
                c.add_notification(title, body, color="red" if error else "green",
                                   auto_close_seconds=None if error else 6.0)

    def set_activity(self, text: str) -> None:
        self.activity = text
        st = self.state
        with st.lock:
            data, record = st.data, st.record
        lines = []
        if data is not None:
            lines.append(f"**{data.name}** · {len(data)} poses · {', '.join(data.variables)}")
        lines.append(f"Model: {record.status()}" if record is not None else "Model: none yet")
        if self.activity:
            lines.append(f"*{self.activity}*")
        self.status.content = "  \n".join(lines)

    def redraw(self, model: QGMM | None = None) -> None:
        from .tabs.view import ViewTab

        self.tab(ViewTab).redraw(model)

    def request_fit(self, client: Any = None) -> None:
        from .tabs.model import ModelTab

        self.tab(ModelTab).request_fit(client)

    def change_settings(self, event: Any, **changes: Any) -> None:
        from .tabs.model import ModelTab

        if self.is_quiet():
            return
        client = getattr(event, "client", None)
        try:
            self.state.update_settings(**changes)
        except ValueError as exc:
            self.notify("Bad setting", str(exc), client)
            return
        if self.tab(ModelTab).auto_refit:
            self.request_fit(client)

    def _unexpected_error(self, label: str, exc: BaseException) -> None:
        self.notify(f"{label} failed", f"{type(exc).__name__}: {exc}")
        self.set_activity("")

    def _on_connect(self, client: viser.ClientHandle) -> None:
        self.scene.frame_camera(client)
        for t in self.tabs:
            t.on_connect(client)

    # ------------------------------------------------------------ opening
    def start(self, choice: str | None = None, data: Dataset | None = None,
              robot: RobotSource | None = None, model: QGMM | None = None,
              model_name: str = "model") -> None:
        """Open something at start-up: a catalogue label, data, a robot, and/or a model."""
        if robot is not None:
            label = self.remember(Path(robot.path).name, robot)
            self.load(lambda ctx: sources.sample_robot(robot, cancelled=ctx.cancelled),
                      label=label, model=model)
        elif data is not None:
            self.load(lambda ctx: data, label=self.remember(data.name, data), model=model)
        elif model is not None:
            samples = sources.model_samples(model, name=model_name)
            self.load(lambda ctx: samples, label=self.remember(samples.name, samples),
                      model=model)
        else:
            self.choose(choice or sources.default_choice(self.catalog))

    def choose(self, label: str, client: Any = None) -> None:
        """Open a Dataset entry (bundled robot or dataset, the helix, or an earlier upload)."""
        from .tabs.data import DataTab

        self.tab(DataTab).show_choice(label)
        if label in self.uploads:
            entry = self.uploads[label]
            if isinstance(entry, RobotSource):
                self.load(lambda ctx: sources.sample_robot(entry, cancelled=ctx.cancelled),
                          label=label, client=client)
            else:
                self.load(lambda ctx: entry, label=label, client=client)
            return
        kind, path = self.catalog[label]
        if kind == "synthetic":
            self.load(lambda ctx: sources.synthetic_helix(), label=label, client=client)
        elif kind == "dataset":
            self.load(lambda ctx: sources.load_pose_file(path), label=label, client=client)
        else:
            def load(ctx: JobContext) -> Dataset:
                robot = sources.load_robot(path)
                ctx.check()
                src = RobotSource(robot, path, robot.default_link, self.robot_samples)
                return sources.sample_robot(src, cancelled=ctx.cancelled)
            self.load(load, label=label, client=client)

    def upload_data(self, name: str, content: bytes, client: Any = None) -> None:
        """Open uploaded bytes in the worker: a URDF or robot .zip (sample its reachable
        space) or a pose file. A bad file gives a "Could not load data" notification (also
        in ``state.messages``); the data and the model stay."""
        def load(ctx: JobContext) -> Dataset:
            entry = read_upload(name, content, self.upload_dir, self.robot_samples)
            ctx.check()
            if isinstance(entry, RobotSource):
                data = sources.sample_robot(entry, cancelled=ctx.cancelled)
            else:
                data = entry
            ctx.check()
            self.remember(name, entry)
            return data
        self.load(load, label=name, client=client)

    def remember(self, name: str, entry: Dataset | RobotSource) -> str:
        """Add an upload to the Dataset dropdown (and select it); returns its label."""
        from .tabs.data import DataTab

        label = UPLOAD_PREFIX + name
        self.uploads[label] = entry
        self.tab(DataTab).add_choice(label)
        return label

    def load(self, loader: Callable[[JobContext], Dataset], label: str, client: Any = None,
             model: QGMM | None = None) -> None:
        """Load data in the worker; on success it replaces the data (and ``model``, if
        given, becomes the model; else a fit follows when Auto refit is on)."""
        from .tabs.data import DataTab
        from .tabs.model import ModelTab

        data_tab, model_tab = self.tab(DataTab), self.tab(ModelTab)
        previous = data_tab.current_choice()

        def job(ctx: JobContext) -> None:
            self.set_activity(f"Loading {label}…")
            try:
                data = loader(ctx)
            except Cancelled:
                raise
            except (ValueError, OSError) as exc:  # a bad file: say so, keep what we have
                text = str(exc)
                self.notify("Could not load data",
                            text if text.startswith(label) else f"{label}: {text}", client)
                data_tab.show_choice(previous)
                self.set_activity("")
                return
            ctx.check()
            if model is not None and not set(model.space.names) <= set(data.variables):
                self.notify("Model does not fit the data",
                            f"the model has {list(model.space.names)}, the data "
                            f"{list(data.variables)}", client)
                self.set_activity("")
                return
            if not self.worker.commit(ctx, lambda: self.state.set_data(data)):
                return
            for t in self.tabs:
                t.on_data(data)
            if model is not None:
                self.adopt_model(model, record_of(model, len(data), "imported"))
            elif model_tab.auto_refit or self.state.model is None:
                model_tab.fit_job(ctx, client)
            else:
                self.model_changed()
        self.worker.submit(job, "load")

    # ------------------------------------------------------------- models
    def adopt_model(self, model: QGMM, record: FitRecord) -> None:
        """Make an imported or opened model the current one."""
        self.state.set_model(model, record)
        self.model_changed()

    def model_changed(self) -> None:
        """Tell every tab about the current model (after a commit)."""
        st = self.state
        with st.lock:
            model, record = st.model, st.record
        for t in self.tabs:
            t.on_model(model, record)
        self.set_activity("")

    def close(self) -> None:
        """Stop the worker and delete the uploaded files."""
        self.worker.close()
        shutil.rmtree(self.upload_dir, ignore_errors=True)
