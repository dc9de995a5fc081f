"""The Query tab: drag the gizmo (or move the robot's joints) and read what the model says
there: the regressed orientation or position, its modes, and the density."""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
import viser

from qgmm import QGMM
from qgmm import quaternion as quat

from ..drawing import component_glyphs
from ..pose_widget import PoseWidget
from ..query import (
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
from ..readouts import orientation_text, position_text
from ..sources import Dataset, RobotSource, fixed_link_note
from ..state import FitRecord, display_subset
from .base import Tab

#: Data rows whose density the query is compared with.
REFERENCE_ROWS = 2000


class QueryTab(Tab):
    title = "Query"

    def build(self, gui: Any) -> None:
        self.mode = gui.add_dropdown("Query mode", [POS_TO_ORI], initial_value=POS_TO_ORI,
                                     hint="Drag the gizmo or type the pose to move the query")

        @self.mode.on_update
        def _(_event: Any) -> None:
            if not self.app.is_quiet():
                self.place_gizmo()
                self.refresh()

        self.time = gui.add_slider("Query time (s)", 0.0, 1.0, 0.001, 0.5, visible=False,
                                   hint="Seconds after t = 0 (see the Data tab)")

        @self.time.on_update
        def _(_event: Any) -> None:
            self.app.state.query.time = float(self.time.value)
            self.refresh()

        self.pose = PoseWidget(self.app, gui, "Query", self._on_pose)
        self.readout = gui.add_markdown("Fit a model to query it.")
        self.reset = gui.add_button(
            "Reset gizmo", icon=viser.Icon.FOCUS_CENTERED,
            hint="Put the query at the heaviest component (for a robot: at the end-effector "
                 "pose of the middle of the joint ranges)")

        @self.reset.on_click
        def _(_event: Any) -> None:
            self.reset_query()

        with gui.add_folder("Robot joints", expand_by_default=True) as self.joints_folder:
            self.drive = gui.add_checkbox(
                "Drive the query", True,
                hint="The end-effector pose of these joint values becomes the query pose")
            self.drive.on_update(lambda _e: self._on_joints())
            self.fk = gui.add_markdown("")
        self.joints_folder.visible = False
        self.joint_sliders: list[Any] = []
        self._lock = threading.RLock()
        self._reference: tuple[Any, np.ndarray] | None = None
        self._reset_pending = True
        self._gui = gui
        self._fk_pose: tuple[np.ndarray, np.ndarray] | None = None  # FK at the sliders
        self.last: QueryResult | None = None

    @property
    def _gizmo_kind(self) -> str | None:
        return self.pose.kind

    # ---------------------------------------------------------------- robot
    def set_robot(self, source: RobotSource | None) -> None:
        """One slider per actuated joint of the new robot (radians or metres), at the
        middle of its range."""
        for s in self.joint_sliders:
            s.remove()
        self.joint_sliders = []
        self._fk_pose = None
        self.joints_folder.visible = source is not None
        if source is None:
            return
        robot = source.robot
        with self.joints_folder:
            for name, (lo, hi) in zip(robot.joint_names, np.asarray(robot.joint_limits, float),
                                      strict=True):
                if not np.isfinite(lo) or not np.isfinite(hi) or hi <= lo:
                    lo, hi = -np.pi, np.pi
                s = self._gui.add_slider(name, float(lo), float(hi), (hi - lo) / 200,
                                         float((lo + hi) / 2))
                s.on_update(lambda _e: self._on_joints())
                self.joint_sliders.append(s)
        self.fk.content = ""

    def joint_values(self) -> np.ndarray:
        return np.array([s.value for s in self.joint_sliders], dtype=float)

    def set_joints(self, q: np.ndarray) -> None:
        """Move the sliders (and so the robot and, when driving, the query) to ``q``."""
        with self.app.quietly():
            for s, v in zip(self.joint_sliders, q, strict=True):
                s.value = float(np.clip(v, s.min, s.max))
        self._on_joints()

    def _on_joints(self) -> None:
        src = self.app.robot
        if src is None or not self.joint_sliders:
            return
        q = self.joint_values()
        self.app.scene.robot.pose(q)
        p, wxyz = src.robot.fk(q, src.link)
        p, wxyz = np.asarray(p, float).reshape(3), np.asarray(wxyz, float).reshape(4)
        self._fk_pose = (p, wxyz)
        self.fk.content = (f"**{src.link}** at these joints: position {position_text(p)}; "
                           f"{orientation_text(wxyz)}")
        if self.drive.value:
            self.pose.set(p, wxyz)  # refreshes through _on_pose
        else:
            self.refresh()

    def driving(self) -> bool:
        """Whether the joint sliders drive the query (a robot, and "Drive the query")."""
        return self.app.robot is not None and bool(self.joint_sliders) and \
            bool(self.drive.value)

    # ---------------------------------------------------------------- gizmo
    def _kind(self, mode: str, names: tuple[str, ...]) -> str:
        if mode == POS_TO_ORI:
            return "translate"
        if mode == ORI_TO_POS:
            return "rotate"
        if mode == TIME_TO_POSE:
            return "none"
        if "position" in names:
            return "translate" if "orientation" not in names else "both"
        return "rotate"

    def place_gizmo(self) -> None:
        """The gizmo for the current mode (at the current query pose)."""
        model = self.app.state.model
        names = tuple(model.space.names) if model is not None else ("position",)
        self.pose.show_gizmo(self._kind(self.mode.value, names))

    def reset_query(self) -> None:
        """Put the query where it says something: for a robot, the sliders go to the middle
        of the joint ranges and the query to their end-effector pose (in front of the base,
        never inside it); otherwise the heaviest component's mean."""
        if self.app.robot is not None and self.joint_sliders:
            with self.app.quietly():
                for s in self.joint_sliders:
                    s.value = float((s.min + s.max) / 2)
            if self.drive.value:
                self._on_joints()
                return
            self._on_joints()
            if self._fk_pose is not None:
                self.pose.set(*self._fk_pose)
                return
        self._reset_to_heaviest()

    def _reset_to_heaviest(self) -> None:
        app = self.app
        model = app.state.model
        position = np.asarray(app.scene.extent.center, dtype=float).copy()
        wxyz = np.array([1.0, 0.0, 0.0, 0.0])
        if model is not None:
            names = tuple(model.space.names)
            k = int(np.argmax(model.weights_))
            g = component_glyphs(model)
            if "position" in names:
                position = np.asarray(g.centers[k], float).copy()
            if g.wxyz is not None:
                wxyz = g.wxyz[k].copy()
            if "time" in names:
                t = float(model.means_[k, model.space.columns("time")][0])
                app.state.query.time = t
                with app.quietly():
                    self.time.value = float(np.clip(t, self.time.min, self.time.max))
        self.pose.set(position, wxyz)

    def _on_pose(self, position: np.ndarray, wxyz: np.ndarray) -> None:
        st = self.app.state
        with st.lock:
            st.query.position, st.query.wxyz = position.copy(), wxyz.copy()
        self.refresh()

    # ---------------------------------------------------------------- query
    def refresh(self) -> QueryResult | None:
        """Answer the query with the current model and draw it."""
        app = self.app
        with self._lock:
            st = app.state
            with st.lock:
                model, version, data = st.model, st.model_version, st.data
                position, wxyz, t = st.query.position.copy(), st.query.wxyz.copy(), st.query.time
            if model is None:
                app.scene.draw_query(None)
                self.readout.content = "Fit a model to query it."
                self.last = st.query_result = None
                return None
            names = tuple(model.space.names)
            mode = self.mode.value if self.mode.value in available_modes(names) \
                else available_modes(names)[0]
            try:
                ins, _ = mode_variables(mode, names)
                reference = self._reference_for(model, version, ins, data)
                result = run_query(model, mode, position, wxyz, float(t), reference,
                                   None if data is None else data.time_origin,
                                   data is not None and data.origin_is_first_sample)
            except ValueError as exc:
                self.readout.content = f"Query failed: {exc}"
                app.scene.draw_query(None)
                return None
            region = "the reachable space" if data is not None and data.robot is not None \
                else "the data"
            self.last = st.query_result = result
            app.scene.draw_query(result)
            text = readout(result, region)
            actual = self._fk_pose if self.driving() else None
            if actual is not None and "orientation" in result.mean:
                text += "\n" + fk_comparison(actual[1], result.mean["orientation"])
            note = fixed_link_note(None if data is None else data.robot)
            if note is not None:
                text += "\n- " + note
            self.readout.content = text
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

    # ---------------------------------------------------------------- hooks
    def on_data(self, data: Dataset) -> None:
        self._reference = None
        self.set_robot(data.robot)
        if data.time is not None:
            lo, hi = float(np.min(data.time)), float(np.max(data.time))
            hi = hi if hi > lo else lo + 1.0
            with self.app.quietly():
                self.time.min, self.time.max = lo, hi
                self.time.step = (hi - lo) / 500
                self.time.value = (lo + hi) / 2
            self.app.state.query.time = (lo + hi) / 2
        self._reset_pending = True
        if data.robot is not None and self.joint_sliders:
            self.app.scene.robot.pose(self.joint_values())

    def on_model(self, model: QGMM | None, record: FitRecord | None) -> None:
        self._reference = None
        if model is not None:
            modes = available_modes(tuple(model.space.names))
            with self.app.quietly():
                self.mode.options = modes
                if self.mode.value not in modes:
                    self.mode.value = modes[0]
                self.time.visible = "time" in model.space.names
            self.place_gizmo()
            if self._reset_pending:
                self._reset_pending = False
                if self.driving():
                    self._on_joints()  # the query at the sliders' end-effector pose
                    return
                self._reset_to_heaviest()
                return
        self.refresh()


def fk_comparison(actual_wxyz: np.ndarray, regressed_wxyz: np.ndarray) -> str:
    """A readout line: the angle (degrees) between the arm's orientation at the sliders
    (forward kinematics) and the regressed one."""
    angle = float(np.degrees(quat.angle(np.asarray(actual_wxyz, float).reshape(4),
                                        np.asarray(regressed_wxyz, float).reshape(4))))
    return (f"- The arm's orientation at these joints is **{angle:.1f}°** from the regressed "
            "one (forward kinematics against the model)")
