"""The Grasp tab: place an object near the robot and see which of its grasps the arm can reach,
which one IK verifies, and where the robot should stand.

An object (a bundled mug, box or bottle, or an uploaded STL/OBJ/PLY mesh) is drawn with a
gizmo and typed pose inputs (one :class:`~app.pose_widget.PoseWidget`). Its grasp model (a
QGMM of antipodal grasps of the chosen gripper, in the object frame, ``GRASP_K``
components) is drawn at the object's pose as thin gripper glyphs coloured by each
component's **calibrated** P(reachable): a :class:`qgmm.reach_model.ReachModel` of the
robot's link (or of a tool frame typed as an offset from it). For the bundled Panda's TCP
link it is the pre-fitted bundled one (:func:`qgmm.reach_model.bundled_reach_model`, used
only while the robot's kinematics hash matches it); for any other robot, link or tool frame
it is fitted against IK labels on the app's worker the first time the object is shown.
Until it is ready (and for data that is not a robot's) the colours come from the
density-threshold rule on the app's current model, and the readout says so.

The best grasp is the one of the object's grasps (its grasp set for the chosen gripper, passed
as ``candidates``) that :func:`qgmm.reachable_grasps` verified by IK; the robot is drawn
at its joint vector and the readout says what IK measured against which tolerance. "Place
the robot" scores floor bases around the object with :func:`qgmm.place_base`, draws the
heat map and moves the robot to the best verified base; from then on the object's pose is
taken in that base's frame.

Threads: the handlers only record the pose or a choice and ask for a redraw; every
computation runs on the app's worker (:class:`app.fitting.Worker`). Redraws coalesce: a
request while one runs marks the pose as changed and the running redraw job does one more,
for the latest pose. While another job runs (a fit, a load, the calibration, the
placement), requests wait: the calibration and the placement serve them between their
chunks, a fit's end (``on_model``, ``on_fit``) serves them on the worker.
"""

from __future__ import annotations

import contextlib
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import viser

from qgmm import QGMM, Space
from qgmm import quaternion as quat

from ..grasp_readout import IKCheck, grasp_lines, placement_lines
from ..grasp_scene import (
    LEGEND,
    GraspScene,
    compose,
    focus_camera,
    glyph_instances,
    glyph_scale,
    heat_cells,
    in_base,
)
from ..pose_widget import PoseWidget, finite_vector
from ..state import display_subset
from .base import Tab

GRASP_K = 8
LEVEL = 0.01
N_SAMPLES = 1000            # Monte Carlo draws per update
VERIFY = 32                 # best-ranked grasps solved by IK per update, at most
IK_STARTS = 4
UPLOAD_GRASPS = 600         # grasps sampled for an uploaded mesh or another gripper
THRESHOLD_ROWS = 5000       # data rows of the threshold rule
START_POSITION = (0.5, 0.0, 0.1)
SPACE = Space(position=3, orientation="quaternion")
MESH_SUFFIXES = (".stl", ".obj", ".ply")
#: The app's reach model: FK samples, IK-labelled candidates, components (about 15-30 s
#: on two shared cores; ``ReachModel.fit``'s defaults take a minute or more).
REACH_SAMPLES, REACH_CANDIDATES, REACH_COMPONENTS, REACH_FK_COMPONENTS = 20_000, 6000, 16, 8
#: Base placement: the square around the object (half side, m), its grid step, headings.
PLACE_HALF, PLACE_STEP, PLACE_YAWS = 1.2, 0.1, 12
REDRAW = "grasp: redraw"
STAGES = {"sampling": (0.0, 0.2), "labelling": (0.2, 0.9), "fitting": (0.9, 1.0)}


@dataclass
class GraspSet:
    """An object's mesh, its grasps ``poses (G, 7)`` (object frame) for one gripper, their
    QGMM and the mesh's largest extent (m)."""

    mesh: Any
    poses: np.ndarray
    model: QGMM
    extent: float


class _PoseHost:
    """What :class:`PoseWidget` needs, with the object's own gizmo (``/grasp/gizmo``)."""

    def __init__(self, app: Any, scene: GraspScene) -> None:
        self.app, self.scene = app, scene

    def quietly(self) -> contextlib.AbstractContextManager[None]:
        return self.app.quietly()

    def is_quiet(self) -> bool:
        return self.app.is_quiet()

    def notify(self, title: str, body: str, client: Any = None, error: bool = True) -> None:
        self.app.notify(title, body, client, error)


class GraspTab(Tab):
    title = "Grasp"

    def build(self, gui: Any) -> None:
        from qgmm.assets import list_objects
        from qgmm.grippers import GRIPPERS

        self.objects: dict[str, Path] = dict(list_objects())
        self.draw = GraspScene(self.app.scene)
        self.show = gui.add_checkbox(
            "Show the object", False,
            hint="Draw the object, its grasps and the gizmo; drag the gizmo to move it")
        self.show.on_update(lambda _e: self._on_show())
        self.choice = gui.add_dropdown("Object", list(self.objects), initial_value="mug")
        self.choice.on_update(lambda _e: self.request_update())
        self.upload = gui.add_upload_button(
            "Upload mesh", icon=viser.Icon.UPLOAD, mime_type="*/*",
            hint="An STL, OBJ or PLY mesh in metres; its grasps are sampled on the worker")
        self.upload.on_upload(self._on_upload)
        self.gripper = gui.add_dropdown(
            "Gripper", list(GRIPPERS), initial_value="panda",
            hint="The parallel gripper whose antipodal grasps are sampled (qgmm.grippers)")
        self.gripper.on_update(lambda _e: self.request_update())
        self.pose = PoseWidget(_PoseHost(self.app, self.draw), gui, "Object",
                               lambda _p, _q: self.request_update(), position=START_POSITION)
        with gui.add_folder("Tool frame (TCP)", expand_by_default=False):
            self.tcp_offset = gui.add_vector3(
                "TCP offset (m)", (0.0, 0.0, 0.0), step=0.001,
                hint="The tool frame's position in the frame of the robot's end-effector "
                     "link (Data tab); zero: the link itself")
            self.tcp_rpy = gui.add_vector3(
                "TCP roll, pitch, yaw (°)", (0.0, 0.0, 0.0), step=1.0,
                hint="The tool frame's orientation in the link's frame (URDF's convention)")
            self.tcp_offset.on_update(lambda e: self._on_tcp(getattr(e, "client", None)))
            self.tcp_rpy.on_update(lambda e: self._on_tcp(getattr(e, "client", None)))
        self.follow = gui.add_checkbox("Robot reaches the best grasp", True,
                                       hint="Pose the robot at the verified best grasp's "
                                            "joint vector")
        self.follow.on_update(lambda _e: self.request_update())
        self.hide_layers = gui.add_checkbox(
            "Hide query, model and points", True,
            hint="While the object is shown, hide the query's answer, modes and gizmo, the "
                 "components' frames and ellipsoids, and the data points")
        self.hide_layers.on_update(lambda _e: self._apply_layers())
        self.focus = gui.add_button("Focus camera on the object", icon=viser.Icon.FOCUS_CENTERED,
                                    hint="Look at the object; the wheel then zooms toward it")
        self.focus.on_click(lambda e: self.focus_camera(e.client))
        self.place = gui.add_button(
            "Place the robot", icon=viser.Icon.MAP_PIN,
            hint="Score floor bases around the object by the probability that a grasp is "
                 "reachable, draw the heat map and move the robot to the best verified base")
        self.place.on_click(lambda e: self.request_placement(e.client))
        self.home = gui.add_button("Robot back to the origin", icon=viser.Icon.HOME)
        self.home.on_click(lambda _e: self.reset_base())
        self.stop = gui.add_button("Cancel calibration or placement",
                                   icon=viser.Icon.PLAYER_STOP,
                                   hint="Stop the reach model's calibration or the placement")
        self.stop.on_click(lambda _e: self.stop_work())
        self.progress = gui.add_progress_bar(0.0, visible=False)
        self.legend = gui.add_html(LEGEND)
        self.readout = gui.add_markdown("Tick *Show the object* to place it near the robot.")
        self._lock = threading.Lock()        # the redraw flags
        self._redrawing = False              # a redraw job is queued or running
        self._again = False                  # a redraw is asked for
        self._want_reach = False             # calibrate when the worker is free
        self._calibrating = False            # a calibration job runs
        self._reach_stopped = False          # Stop cancelled it: no restart on a redraw
        self.sets: dict[tuple[str, str], GraspSet] = {}
        self.reach: dict[Any, Any] = {}      # (robot id, link or tool frame) -> ReachModel
        self.use_bundled = True              # the bundled Panda model where it fits
        self._not_bundled: set[int] = set()  # robot ids the bundled model was refused for
        self.base = np.zeros(3)
        self.placement: Any = None
        self._placement_lines: list[str] = []
        self.last: Any = None
        self.last_check: IKCheck | None = None
        self.last_joints: np.ndarray | None = None
        self.last_pose: tuple[np.ndarray, np.ndarray] | None = None
        self.last_calibrated = False
        self.last_glyphs: dict[str, np.ndarray] | None = None
        self._drawn_object: tuple[str, str] | None = None
        self._threshold: tuple[Any, float] | None = None

    # ------------------------------------------------------------ requests
    def request_update(self) -> None:
        """Ask for a redraw for the current pose (coalesced; see the module docstring)."""
        with self._lock:
            self._again = True
            if self._redrawing or not self.show.value:
                return
            worker = self.app.worker
            if not worker.idle(timeout=0):
                return  # served by the job that runs (or by the fit's end)
            self._redrawing = True
        self.app.worker.submit(self._redraw_job, REDRAW)

    def _redraw_job(self, ctx: Any) -> None:
        self._serve(ctx)

    def _serve(self, ctx: Any = None) -> None:
        """Redraw while redraws are asked for (on the worker); a newer job stops the loop
        (its own end serves what is left)."""
        while True:
            with self._lock:
                if not self._again or (ctx is not None and ctx.label == REDRAW
                                       and ctx.cancelled()):
                    self._redrawing = False
                    return
                self._again = False
            self._redraw_now()

    def _take_over(self) -> None:
        """A job on the worker: no redraw job runs or waits now (the worker runs one job)."""
        with self._lock:
            self._redrawing = False

    def _submit(self, label: str, work: Any, client: Any = None) -> None:
        """Run ``work(ctx)`` on the worker with the progress bar, then serve redraws."""
        def job(ctx: Any) -> None:
            from qgmm.reach_model import Cancelled as ReachCancelled

            from ..fitting import Cancelled

            self._take_over()
            self.progress.value, self.progress.visible = 0.0, True
            try:
                work(ctx)
            except (Cancelled, ReachCancelled):
                self.readout.content = "Stopped."
            except (ValueError, OSError) as exc:
                self.app.notify(f"{label.removeprefix('grasp: ').capitalize()} failed",
                                str(exc), client)
            finally:
                self.progress.visible = False
                self.app.set_activity("")
            if not ctx.cancelled():
                with self._lock:
                    self._again = True
                self._serve(ctx)
        self.app.worker.submit(job, label)

    def _progress(self, ctx: Any, text: str, fraction: float) -> bool:
        """Show progress, serve waiting redraws; True when the job should stop."""
        self.progress.value = float(np.clip(100.0 * fraction, 0.0, 100.0))
        self.app.set_activity(text)
        if not ctx.cancelled():
            self._serve(ctx)
        return bool(ctx.cancelled())

    def stop_work(self) -> None:
        """Cancel the calibration or the placement (other jobs are the Model tab's)."""
        running = self.app.worker.running
        if running is not None and running.startswith("grasp:") and running != REDRAW:
            self._reach_stopped = self._calibrating
            self.app.worker.stop()

    # ------------------------------------------------------------ showing
    def _on_show(self) -> None:
        if self.show.value:
            self.pose.show_gizmo("both")
            self._apply_layers()
            self.ensure_reach_model()
            self.request_update()
            return
        self.pose.remove_gizmo()
        self.draw.clear()
        self._drawn_object = None
        self.draw.hide_layers(False)
        self.reset_base()  # the other tabs draw the robot in its own frame, at the origin
        self.readout.content = "Tick *Show the object* to place it near the robot."

    def _apply_layers(self) -> None:
        self.draw.hide_layers(bool(self.show.value and self.hide_layers.value))

    def focus_camera(self, client: Any) -> None:
        """Point ``client``'s camera (all clients for None) at the object."""
        world, _ = self.pose.pose()  # the object's pose is in the world frame
        found = self.sets.get(self._set_key())
        extent = found.extent if found is not None else 0.1
        clients = [client] if client is not None else list(self.app.server.get_clients().values())
        for c in clients:
            cam_position, look_at = focus_camera(np.asarray(c.camera.position),
                                                 np.asarray(c.camera.look_at), world, extent)
            with c.atomic():  # position first: setting it shifts the look-at point along
                c.camera.position = tuple(float(v) for v in cam_position)
                c.camera.look_at = tuple(float(v) for v in look_at)

    # ------------------------------------------------------------ objects
    def _set_key(self) -> tuple[str, str]:
        return (str(self.choice.value), str(self.gripper.value))

    def grasp_set(self, ctx: Any = None) -> GraspSet:
        """The current object's grasps for the current gripper (sampled on first use: on the
        worker)."""
        from qgmm.assets import object_grasps
        from qgmm.data import load_poses
        from qgmm.grasps import antipodal_grasps, load_mesh

        key = self._set_key()
        found = self.sets.get(key)
        if found is not None:
            return found
        name, gripper = key
        mesh, _ = load_mesh(self.objects[name])
        grasps = None
        if gripper == "panda" and name in dict(_bundled()):
            grasps = load_poses(object_grasps(name))   # the bundled Panda-hand grasps
        if grasps is None:
            self.app.set_activity(f"Sampling {UPLOAD_GRASPS} grasps of {name} ({gripper})…")

            def callback(found: int, n: int) -> bool:
                return ctx is not None and bool(ctx.cancelled())
            grasps = antipodal_grasps(mesh, UPLOAD_GRASPS, random_state=0, gripper=gripper,
                                      callback=callback)
            self.app.set_activity("")
        poses = grasps.to_array(SPACE)
        model = QGMM(SPACE, min(GRASP_K, len(poses)), random_state=0).fit(poses)
        extent = float(np.max(np.ptp(np.asarray(mesh.vertices, float), axis=0)))
        found = GraspSet(mesh, poses, model, extent)
        if ctx is None or not ctx.cancelled():
            self.sets[key] = found
        return found

    def _on_upload(self, event: Any) -> None:
        upload = self.upload.value
        name = Path(upload.name).name
        if Path(name).suffix.lower() not in MESH_SUFFIXES:
            self.app.notify("Not a mesh", f"{name}: upload an STL, OBJ or PLY file",
                            event.client)
            return
        path = self.app.upload_dir / name
        path.write_bytes(upload.content)
        label = f"{Path(name).stem} (upload)"
        self.objects[label] = path
        for key in [k for k in self.sets if k[0] == label]:
            del self.sets[key]  # a new file under an old name
        with self.app.quietly():
            self.choice.options = list(self.objects)
            self.choice.value = label
        self.request_update()

    # ------------------------------------------------------------ the reach model
    def tool_frame(self) -> Any:
        """The typed tool frame (a ``ToolFrame`` on the robot's link), or ``None`` for a zero
        offset or no robot. Raises ValueError for values that are not finite."""
        from qgmm.kinematics import ToolFrame

        src = self.app.robot
        offset = finite_vector(self.tcp_offset.value, 3, "TCP offset (m)")
        rpy = finite_vector(self.tcp_rpy.value, 3, "TCP roll, pitch, yaw (°)")
        if src is None or (not offset.any() and not rpy.any()):
            return None
        return ToolFrame.from_rpy(src.link, offset.tolist(), np.radians(rpy).tolist())

    def _reach_key(self) -> Any:
        src = self.app.robot
        if src is None:
            return None
        try:
            tcp = self.tool_frame()
        except ValueError:
            tcp = None
        return (id(src.robot), src.link if tcp is None else tcp)

    def reach_model(self) -> Any:
        """The calibrated reach model for the robot and tool frame: fitted, or the bundled
        one where it fits (see the module docstring); ``None`` if neither."""
        key = self._reach_key()
        if key is None:
            return None
        if key not in self.reach and self.use_bundled:
            bundled = self._bundled_reach(key)
            if bundled is not None:
                self.reach[key] = bundled
        return self.reach.get(key)

    def _bundled_reach(self, key: Any) -> Any:
        """The bundled reach model if ``key`` is its robot (same kinematics hash) and link
        without a tool frame offset, else ``None`` (a refusal is remembered per robot)."""
        from qgmm.reach_model import BUNDLED_LINK, bundled_reach_model

        src = self.app.robot
        robot_id, frame = key
        if src is None or frame != BUNDLED_LINK or robot_id in self._not_bundled:
            return None
        try:
            return bundled_reach_model(src.robot)
        except (ValueError, OSError):   # other kinematics, or no bundled file
            self._not_bundled.add(robot_id)
            return None

    def ensure_reach_model(self, automatic: bool = False) -> None:
        """Fit the reach model on the worker if it is missing (now if the worker is free or
        only redrawing; else when the running fit ends). ``automatic`` (a redraw found it
        missing): not after Stop cancelled it, until the object is shown again or the tool
        frame changes."""
        key = self._reach_key()
        if key is None or self.reach_model() is not None or not self.show.value \
                or self._calibrating:
            return
        if automatic and self._reach_stopped:
            return
        self._reach_stopped = False
        worker = self.app.worker
        if worker.idle(timeout=0) or worker.running == REDRAW:
            self._want_reach = False
            self._submit("grasp: calibration", self._calibrate)
        else:
            self._want_reach = True

    def _on_tcp(self, client: Any) -> None:
        if self.app.is_quiet():
            return
        try:
            self.tool_frame()
        except ValueError as exc:
            self.app.notify("Tool frame not usable", str(exc), client)
            return
        self.ensure_reach_model()
        self.request_update()

    def _calibrate(self, ctx: Any) -> None:
        src = self.app.robot
        key = self._reach_key()
        if src is None or self.reach_model() is not None:
            return
        tcp = self.tool_frame()
        self._calibrating = True
        with self._lock:
            self._again = True
        try:
            self._serve(ctx)  # the uncalibrated answer first
            self._fit_reach(ctx, src, key, tcp)
        finally:
            self._calibrating = False

    def _fit_reach(self, ctx: Any, src: Any, key: Any, tcp: Any) -> None:
        from qgmm.reach_model import ReachModel

        def callback(stage: str, done: int, total: int) -> bool:
            lo, hi = STAGES.get(stage, (0.0, 1.0))
            return self._progress(ctx, f"Calibrating the reach model against IK: {stage} "
                                       f"{done}/{total}", lo + (hi - lo) * done / max(total, 1))
        model = ReachModel.fit(src.robot, link=None if tcp is not None else src.link, tcp=tcp,
                               n_samples=REACH_SAMPLES, n_candidates=REACH_CANDIDATES,
                               n_components=REACH_COMPONENTS,
                               fk_components=REACH_FK_COMPONENTS, random_state=0,
                               callback=callback)
        ctx.check()
        self.reach[key] = model

    # ------------------------------------------------------------ base placement
    def request_placement(self, client: Any = None) -> None:
        """Score bases around the object on the worker (calibrating first if needed)."""
        if self.app.robot is None:
            self.app.notify("No robot", "Place the robot needs a robot's reachable space "
                            "(Data tab)", client)
            return
        if not self.show.value:
            with self.app.quietly():
                self.show.value = True
            self._on_show()
        self._submit("grasp: placement", self._place, client)

    def _place(self, ctx: Any) -> None:
        from qgmm.placement import place_base

        src = self.app.robot
        if src is None:
            return
        if self.reach_model() is None:
            self._calibrate(ctx)
        reach = self.reach_model()
        gs = self.grasp_set(ctx)
        ctx.check()
        position, wxyz = self.pose.pose()
        region = (position[0] - PLACE_HALF, position[0] + PLACE_HALF,
                  position[1] - PLACE_HALF, position[1] + PLACE_HALF)

        def callback(done: int, total: int) -> bool:
            return self._progress(ctx, f"Placing the robot: {done}/{total} grid rows",
                                  done / max(total, 1))
        placement = place_base(reach, gs.poses, np.concatenate([position, wxyz]), region,
                               robot=src.robot, resolution=PLACE_STEP, n_yaw=PLACE_YAWS,
                               random_state=0, callback=callback)
        ctx.check()
        self.placement = placement
        self.draw.draw_heat(heat_cells(placement.xs, placement.ys, placement.heat))
        tolerance = tuple(reach.meta.get("tolerance", (0.002, 2.0)))
        self._placement_lines = placement_lines(placement, tolerance)
        if placement.verified and placement.base is not None:
            self.base = np.asarray(placement.base, float).copy()
            self.draw.place_robot(self.base)
            if placement.joints is not None:
                self.app.scene.robot.pose(placement.joints)

    def reset_base(self) -> None:
        """The robot back at the world origin; the heat map goes."""
        self.base = np.zeros(3)
        self.placement = None
        self._placement_lines = []
        self.draw.place_robot(self.base)
        self.draw.draw_heat(None)
        self.request_update()

    # ------------------------------------------------------------ the answer
    def _threshold_for(self, model: Any, version: int) -> float:
        from qgmm.reach import reach_threshold

        if self._threshold is not None and self._threshold[0] == version:
            return self._threshold[1]
        data = self.app.state.data
        if data is not None and {"position", "orientation"} <= set(data.variables):
            rows = display_subset(len(data), THRESHOLD_ROWS, seed=5)
            tau = reach_threshold(model, LEVEL,
                                  data=data.array(("position", "orientation"), rows))
        else:
            tau = reach_threshold(model, LEVEL)
        self._threshold = (version, tau)
        return tau

    def _redraw_now(self) -> None:
        """Compute and draw the answer for the current pose (on the worker)."""
        if not self.show.value:
            return
        try:
            self._answer()
        except (ValueError, OSError) as exc:
            self.readout.content = f"Could not answer for {self.choice.value}: {exc}"

    def _answer(self) -> None:
        from qgmm.reach import reachable_grasps

        app = self.app
        gs = self.grasp_set()
        position, wxyz = self.pose.pose()
        key = self._set_key()
        if self._drawn_object != key:
            self.draw.draw_object(gs.mesh, position, wxyz)
            self._drawn_object = key
        else:
            self.draw.move_object(position, wxyz)
        from qgmm.grippers import gripper_from

        gripper = gripper_from(key[1])
        scale = glyph_scale(gripper, gs.extent)
        moved = gs.model.transform(wxyz, position)
        means = np.asarray(moved.means_, float)
        src = app.robot
        reach = self.reach_model()
        p_base, q_base = in_base(self.base, position, wxyz)
        if reach is not None and src is not None:
            res = reachable_grasps(reach, gs.model, p_base, q_base, n_samples=N_SAMPLES,
                                   random_state=0, robot=src.robot, verify=VERIFY,
                                   ik_starts=IK_STARTS, candidates=gs.poses)
            frame = reach.ik_frame()
            tolerance = tuple(float(v) for v in reach.meta.get("tolerance", (0.002, 2.0)))
        else:
            st = app.state
            with st.lock:
                model, version = st.model, st.model_version
            if model is None or model.space != SPACE:
                self.last_glyphs = glyph_instances(means[:, :3], means[:, 3:],
                                                   np.zeros(len(means)), gripper, scale)
                self.draw.draw_glyphs(self.last_glyphs)
                self.draw.draw_best(None)
                self.readout.content = (
                    "Fit a model over **position and orientation** (the reachable space of a "
                    "robot, from the Data tab) to see which grasps are reachable.")
                return
            kw: dict[str, Any] = {} if src is None else {"robot": src.robot, "link": src.link,
                                                         "verify": VERIFY,
                                                         "ik_starts": IK_STARTS}
            res = reachable_grasps(model, gs.model, p_base, q_base, n_samples=N_SAMPLES,
                                   threshold=self._threshold_for(model, version),
                                   random_state=0, refine_steps=0, **kw)
            frame = {} if src is None else {"link": src.link}
            tolerance = (0.002, 2.0)
        self.last_glyphs = glyph_instances(means[:, :3], means[:, 3:], res.per_component,
                                           gripper, scale)
        self.draw.draw_glyphs(self.last_glyphs)
        check, joints = (None, None) if src is None else \
            ik_check(src.robot, res, frame, tolerance)
        best_p, best_q = compose(self.base, res.best_position, res.best_quaternion)
        if check is not None and check.reached:
            p = res.best_probability if np.isfinite(res.best_probability) else 1.0
            self.draw.draw_best(glyph_instances(best_p[None], best_q[None], np.array([p]),
                                                gripper, scale, thickness=0.008))
            if self.follow.value and joints is not None:
                app.scene.robot.pose(joints)
        else:
            self.draw.draw_best(None)
        lines = grasp_lines(res, check, reach is not None, max(res.n_verified, 1),
                            None if src is None else src.robot.name, (best_p, best_q))
        if reach is None and src is not None:
            self.ensure_reach_model(automatic=True)
            lines.append("*The reach model is being calibrated against IK on the worker; until "
                         "it is ready the colours follow the density-threshold rule.*"
                         if self._calibrating or self._want_reach else
                         "*Not calibrated against IK (stopped): the colours follow the "
                         "density-threshold rule; tick Show the object again to calibrate.*")
        self.readout.content = "  \n".join([*lines, *self._placement_lines])
        self.last, self.last_check, self.last_joints = res, check, joints
        self.last_calibrated = reach is not None
        self.last_pose = (position, wxyz)

    # ------------------------------------------------------------ hooks
    def on_data(self, data: Any) -> None:
        self._threshold = None
        self.base = np.zeros(3)
        self.placement = None
        self._placement_lines = []
        self.draw.place_robot(self.base)
        self.draw.draw_heat(None)
        self._want_reach = data.robot is not None and bool(self.show.value)
        with self._lock:
            self._again = True

    def on_model(self, model: QGMM | None, record: Any) -> None:
        self._threshold = None
        self._take_over()
        with self._lock:
            self._again = True
        self._serve()

    def on_fit(self, event: Any) -> None:
        from ..workflow import FINISHED

        if event.kind != FINISHED:
            return
        if self._want_reach:
            self._want_reach = False
            self.ensure_reach_model()
        elif self.show.value:
            self.request_update()


def ik_check(robot: Any, res: Any, frame: dict[str, Any], tolerance: tuple[float, float]
             ) -> tuple[IKCheck, np.ndarray | None]:
    """What IK measured for ``res``'s best grasp (pose in the robot's root frame): for a
    verified grasp, the errors of forward kinematics at its joint vector; otherwise one more
    IK solve of the best-ranked grasp (if that one reaches it, it counts). Returns the check
    and the joint vector to pose the robot at (``None`` if IK did not reach it)."""
    if res.best_verified and res.best_joints is not None:
        p, q = robot.fk(np.asarray(res.best_joints, float), **frame)
        err = float(np.linalg.norm(np.asarray(p, float).reshape(3) - res.best_position))
        ang = float(np.degrees(quat.angle(np.asarray(q, float).reshape(4),
                                          res.best_quaternion)))
        return IKCheck(True, err, ang, tolerance), np.asarray(res.best_joints, float)
    ik = robot.ik(res.best_position, res.best_quaternion, n_starts=IK_STARTS, random_state=0,
                  position_tol=tolerance[0], angle_tol=tolerance[1], **frame)
    reached = bool(ik.success)
    return (IKCheck(reached, float(ik.position_error), float(ik.angle_error), tolerance),
            np.asarray(ik.q, float) if reached else None)


def _bundled() -> dict[str, Path]:
    from qgmm.assets import list_objects

    return dict(list_objects())
