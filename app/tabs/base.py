"""What a tab sees of the app, and what the app asks of a tab.

A tab is one module in ``app/tabs/`` with one :class:`Tab` subclass, registered by one line in
``app/tabs/__init__.py``. It builds its widgets in :meth:`Tab.build` (each label next to its
handler) and reacts to the app's events through the ``on_*`` hooks. It talks to the rest of
the app only through :class:`AppContext`.
"""

from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, TypeVar

if TYPE_CHECKING:
    import viser

    from qgmm import QGMM

    from ..fitting import Worker
    from ..scene import SceneView
    from ..sources import Dataset, RobotSource
    from ..state import AppState, FitRecord

T = TypeVar("T", bound="Tab")


class AppContext(Protocol):
    """The app as a tab sees it (implemented by :class:`app.controller.App`)."""

    server: viser.ViserServer
    state: AppState
    worker: Worker
    scene: SceneView

    @property
    def model(self) -> QGMM | None:
        """The current (last good) model."""

    @property
    def data(self) -> Dataset | None:
        """The current data."""

    @property
    def robot(self) -> RobotSource | None:
        """The robot whose reachable space is the data, if any."""

    def set_activity(self, text: str) -> None:
        """The italic activity line under the status ("Fitting K = 8…"; "" clears it)."""

    def notify(self, title: str, body: str, client: Any = None, error: bool = True) -> None:
        """A notification to one client (or all)."""

    def quietly(self) -> contextlib.AbstractContextManager[None]:
        """Set widget values from Python without their handlers acting."""

    def is_quiet(self) -> bool:
        """True inside :meth:`quietly`."""

    def redraw(self, model: QGMM | None = None) -> None:
        """Redraw data and model (``model``: a model to draw instead of the current one)."""

    def request_fit(self, client: Any = None) -> None:
        """Fit with the current settings in the worker (cancels a running job)."""

    def change_settings(self, event: Any, **changes: Any) -> None:
        """A fit setting changed in the GUI (``event``: viser's): apply ``changes``, refit
        when Auto refit is on; a bad value is a notification and changes nothing."""

    def tab(self, kind: type[T]) -> T:
        """Another tab, by its class."""


class Tab:
    """One tab of the panel. Subclasses set :attr:`title` and override what they need."""

    title: ClassVar[str] = "Tab"

    def __init__(self, app: AppContext) -> None:
        self.app = app

    def build(self, gui: Any) -> None:
        """Create the widgets (inside the tab, already entered) and register their handlers."""

    def on_data(self, data: Dataset) -> None:
        """New data was committed (in the worker thread)."""

    def on_model(self, model: QGMM | None, record: FitRecord | None) -> None:
        """A new model was committed (fit, selection, import) or the model was dropped."""

    def on_connect(self, client: viser.ClientHandle) -> None:
        """A browser tab connected."""
