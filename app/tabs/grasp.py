"""The Grasp tab: drag an object around the robot and see which of its grasps the arm can reach.

An object (a bundled mug, box or bottle, or an uploaded STL/OBJ/PLY mesh) is drawn with a
transform gizmo; its pose can also be typed (position in m, roll/pitch/yaw in degrees), and the
inputs follow the gizmo. Its grasp model (a QGMM of antipodal Panda-hand grasps in the object frame,
``GRASP_K`` components) is drawn at the object's pose as small gripper glyphs (palm and two
fingers, one batched mesh), coloured from red (unreachable) to green (reachable) by each
component's reachable probability from :func:`qgmm.reachable_grasps` against the app's current
model. The readout gives the overall fraction and the best grasp, and the robot is drawn at the
IK solution of the best grasp (seeded from the last solution, so it follows the drag smoothly).
While the gizmo is dragged the best grasp is the best Monte Carlo draw (the fast path); when it
is released, one more update refines it on the product density.
When the data is not a robot's reachable space, the readout says so: the fraction is then
relative to whatever the current model describes.

Threads: the gizmo handler is ``async`` so that viser runs it in message order (a plain handler
runs on a thread pool, out of order, and a late "update" could undo the "end" of a drag); it
only records the pose and hands the redraw to a thread. Redraws coalesce: a redraw asked for
while one runs is done once, after it, for the latest pose.
"""

from __future__ import annotations

import asyncio
import threading
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
import viser

from qgmm import QGMM, Space
from qgmm.grasps import PANDA_HAND, antipodal_grasps, load_mesh
from qgmm.reach import reach_threshold, reachable_grasps

from ..readouts import orientation_text, position_text, rpy_deg, wxyz_from_rpy_deg
from ..state import display_subset
from .base import Tab

GRASP_K = 8
LEVEL = 0.01
N_SAMPLES = 1000            # Monte Carlo draws per update (live drag)
REFINE_STEPS = 3            # product-density refinement of the best grasp, when not dragging
UPLOAD_GRASPS = 600         # grasps sampled for an uploaded mesh
THRESHOLD_ROWS = 5000       # data rows of the threshold rule
START_POSITION = (0.5, 0.0, 0.1)
POSITION_DIGITS, RPY_DIGITS = 4, 2  # decimals of the pose inputs (0.1 mm, 0.01°)
SPACE = Space(position=3, orientation="quaternion")
MESH_SUFFIXES = (".stl", ".obj", ".ply")
_BOX = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
_BOX_V, _BOX_F = np.asarray(_BOX.vertices, np.float32), np.asarray(_BOX.faces, np.uint32)
_RED, _GREEN = np.array([220.0, 50.0, 40.0]), np.array([40.0, 190.0, 70.0])


def glyph_instances(positions: np.ndarray, wxyz: np.ndarray, probability: np.ndarray
                    ) -> dict[str, np.ndarray]:
    """Batched box instances (3 per grasp: two fingers and the palm) of gripper glyphs at TCP
    poses ``positions (K, 3)``, ``wxyz (K, 4)``, coloured red -> green by ``probability``."""
    from qgmm import quaternion as quat

    centres, sizes = PANDA_HAND.boxes(0.04)                       # (3, 3) each, TCP frame
    R = quat.to_matrix(wxyz)                                      # (K, 3, 3)
    world = positions[:, None, :] + np.einsum("kij,bj->kbi", R, centres)
    p = np.clip(np.asarray(probability, float), 0.0, 1.0)[:, None]
    rgb = ((1.0 - p) * _RED + p * _GREEN).astype(np.uint8)
    K = positions.shape[0]
    return {"positions": world.reshape(-1, 3).astype(np.float32),
            "wxyzs": np.repeat(wxyz, 3, axis=0).astype(np.float32),
            "scales": np.tile(sizes, (K, 1)).astype(np.float32),
            "colors": np.repeat(rgb, 3, axis=0)}


class GraspTab(Tab):
    title = "Grasp"

    def build(self, gui: Any) -> None:
        from qgmm.assets import list_objects

        self.objects: dict[str, Path] = dict(list_objects())
        self.show = gui.add_checkbox(
            "Show the object", False,
            hint="Draw the object, its grasps and the gizmo; drag the gizmo to move it")
        self.show.on_update(lambda _e: self._on_show())
        self.choice = gui.add_dropdown("Object", list(self.objects), initial_value="mug")
        self.choice.on_update(lambda _e: self._load_object())
        self.upload = gui.add_upload_button(
            "Upload mesh", icon=viser.Icon.UPLOAD, mime_type="*/*",
            hint="An STL, OBJ or PLY mesh in metres; its grasps are sampled here")
        self.upload.on_upload(self._on_upload)
        self.position_input = gui.add_vector3(
            "Object position (m)", START_POSITION, step=0.001,
            hint="The object's position in the robot's base frame (x, y, z in metres); "
                 "follows the gizmo")
        self.position_input.on_update(lambda e: self._on_pose_input(e.client))
        self.rpy_input = gui.add_vector3(
            "Object roll, pitch, yaw (°)", (0.0, 0.0, 0.0), step=1.0,
            hint="The object's orientation: extrinsic x-y-z angles in degrees; follows the gizmo")
        self.rpy_input.on_update(lambda e: self._on_pose_input(e.client))
        self.follow = gui.add_checkbox("Robot reaches the best grasp", True)
        self.readout = gui.add_markdown("Tick *Show the object* to place it near the robot.")
        self.lock = threading.RLock()       # the grasp models
        self._pose_lock = threading.Lock()  # position, wxyz, _dragging
        self._redraw_lock = threading.Lock()
        self._input_lock = threading.Lock()
        self.models: dict[str, tuple[Any, QGMM]] = {}   # name -> (mesh, grasp model)
        self.position = np.array(START_POSITION, float)
        self.wxyz = np.array([1.0, 0.0, 0.0, 0.0])
        self.last = None
        self.last_pose: tuple[np.ndarray, np.ndarray] | None = None  # the pose ``last`` is for
        self.last_q: np.ndarray | None = None
        self.last_seconds = float("nan")
        self._threshold: tuple[Any, float] | None = None
        self._pending = False
        self._dragging = False
        self._gizmo = None
        self._object = None
        self._glyphs = None

    # ------------------------------------------------------------- objects
    def _grasp_model(self, name: str) -> tuple[Any, QGMM]:
        with self.lock:
            if name not in self.models:
                from qgmm.assets import object_grasps
                from qgmm.data import load_poses

                mesh, _ = load_mesh(self.objects[name])
                try:
                    grasps = load_poses(object_grasps(name))
                except ValueError:  # an uploaded mesh: sample its grasps
                    grasps = antipodal_grasps(mesh, UPLOAD_GRASPS, random_state=0)
                model = QGMM(SPACE, min(GRASP_K, len(grasps)), random_state=0).fit(
                    grasps.to_array(SPACE))
                self.models[name] = (mesh, model)
            return self.models[name]

    def _on_upload(self, event: Any) -> None:
        upload = self.upload.value
        name = Path(upload.name).name
        if Path(name).suffix.lower() not in MESH_SUFFIXES:
            self.app.notify("Not a mesh", f"{name}: upload an STL, OBJ or PLY file",
                            event.client)
            return
        path = self.app.upload_dir / name
        path.write_bytes(upload.content)

        def work() -> None:
            self.app.set_activity(f"Sampling grasps of {name}…")
            try:
                mesh, _ = load_mesh(path)
                grasps = antipodal_grasps(mesh, UPLOAD_GRASPS, random_state=0)
                model = QGMM(SPACE, min(GRASP_K, len(grasps)), random_state=0).fit(
                    grasps.to_array(SPACE))
            except (ValueError, OSError) as exc:
                self.app.notify("Mesh not usable", f"{name}: {exc}", event.client)
                return
            finally:
                self.app.set_activity("")
            label = f"{Path(name).stem} (upload)"
            with self.lock:
                self.objects[label] = path
                self.models[label] = (mesh, model)
            with self.app.quietly():
                self.choice.options = list(self.objects)
                self.choice.value = label
            self._load_object()

        threading.Thread(target=work, daemon=True).start()

    def _load_object(self) -> None:
        if not self.show.value:
            return
        try:
            mesh, _ = self._grasp_model(self.choice.value)
        except (ValueError, OSError) as exc:
            self.readout.content = f"Could not load {self.choice.value}: {exc}"
            return
        scene = self.app.server.scene
        self._object = scene.add_mesh_simple(
            "/grasp/object", np.asarray(mesh.vertices, np.float32),
            np.asarray(mesh.faces, np.uint32), color=(150, 160, 185), opacity=0.85,
            position=tuple(self.position), wxyz=tuple(self.wxyz))
        if self._gizmo is None:
            self._gizmo = scene.add_transform_controls(
                "/grasp/gizmo", scale=0.2, line_width=2.0, opacity=0.9, depth_test=False,
                position=tuple(self.position), wxyz=tuple(self.wxyz))
            self._gizmo.on_update(self._on_gizmo)
        self.update()

    def _on_show(self) -> None:
        if self.show.value:
            self._load_object()
            return
        scene = self.app.server.scene
        for name in ("/grasp/object", "/grasp/glyphs", "/grasp/gizmo", "/grasp/best"):
            if scene.get_handle_by_name(name) is not None:
                scene.remove_by_name(name)
        self._gizmo = self._object = self._glyphs = None
        self.readout.content = "Tick *Show the object* to place it near the robot."

    # ---------------------------------------------------------------- pose
    async def _on_gizmo(self, event: Any) -> None:
        """A gizmo message (phase start / update / end), in message order: record, then redraw
        in a thread. While dragging, the fast path (no refinement); on release, refined."""
        handle = event.target
        self._record(handle.position, handle.wxyz, dragging=event.phase != "end")
        future = asyncio.get_running_loop().run_in_executor(None, self._after_gizmo)
        future.add_done_callback(_report_error)

    def _after_gizmo(self) -> None:
        self._show_pose_in_inputs()
        self.update()

    def _record(self, position: Any, wxyz: Any, dragging: bool) -> None:
        with self._pose_lock:
            self.position = np.array(position, float).reshape(3)
            self.wxyz = np.array(wxyz, float).reshape(4)
            self._dragging = dragging

    def _show_pose_in_inputs(self) -> None:
        with self._pose_lock:
            position, wxyz = self.position.copy(), self.wxyz.copy()
        with self.app.quietly():
            self.position_input.value = _shown(position, POSITION_DIGITS)
            self.rpy_input.value = _shown(rpy_deg(wxyz), RPY_DIGITS)

    def _typed_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The pose in the inputs; what still shows the current pose (rounded) keeps its exact
        value, so typing x does not round y, z or the orientation."""
        with self._pose_lock:
            position, wxyz = self.position.copy(), self.wxyz.copy()
        typed = _finite_vector(self.position_input.value, 3, "object position (m)")
        keep = np.array(_shown(position, POSITION_DIGITS)) == typed
        rpy = _finite_vector(self.rpy_input.value, 3, "object roll, pitch, yaw (°)")
        same_rpy = _shown(rpy_deg(wxyz), RPY_DIGITS) == tuple(float(v) for v in rpy)
        return (np.where(keep, position, typed),
                wxyz if same_rpy else wxyz_from_rpy_deg(rpy))

    def _on_pose_input(self, client: Any = None) -> None:
        if self.app.is_quiet():  # the inputs following the gizmo
            return
        # Handlers run on a thread pool, out of order: reading the inputs and recording the
        # pose at once makes the handler that runs last (it reads the latest values) win.
        with self._input_lock:
            try:
                self._place(*self._typed_pose(), dragging=False)
            except ValueError as exc:
                self.app.notify("Pose not usable", str(exc), client)
                self._show_pose_in_inputs()  # back to the last good pose
                return
        self.update()

    def set_pose(self, position: Any, wxyz: Any | None = None, *, dragging: bool = False
                 ) -> None:
        """Move the object to ``position`` (3,) m and ``wxyz`` (4,) (None: keep the
        orientation) in the robot's base frame, as a gizmo drag or typed pose would, and redraw
        (``dragging``: the fast path, no refinement of the best grasp). The gizmo and the pose
        inputs follow. Raises ValueError for a position that is not 3 finite numbers or a
        quaternion that is not 4 finite numbers of non-zero norm."""
        self._place(position, wxyz, dragging)
        self._show_pose_in_inputs()
        self.update()

    def _place(self, position: Any, wxyz: Any | None, dragging: bool) -> None:
        """Check and record a pose, and move the gizmo there (no redraw)."""
        p = _finite_vector(position, 3, "object position (m)")
        q = (self.wxyz if wxyz is None
             else _finite_vector(wxyz, 4, "object orientation [w, x, y, z]"))
        if np.linalg.norm(q) < 1e-9:
            raise ValueError(f"object orientation [w, x, y, z]: a zero quaternion {wxyz!r}")
        self._record(p, q / np.linalg.norm(q), dragging)
        if self._gizmo is not None:  # setting the pose from Python fires no gizmo callback
            with self._pose_lock:
                self._gizmo.position = tuple(float(v) for v in self.position)
                self._gizmo.wxyz = tuple(float(v) for v in self.wxyz)

    # ------------------------------------------------------------- update
    def _threshold_for(self, model: Any, version: int) -> float:
        if self._threshold is not None and self._threshold[0] == version:
            return self._threshold[1]
        data = self.app.state.data
        if data is not None and {"position", "orientation"} <= set(data.variables):
            rows = display_subset(len(data), THRESHOLD_ROWS, seed=5)
            tau = reach_threshold(model, LEVEL, data=data.array(("position", "orientation"),
                                                                  rows))
        else:
            tau = reach_threshold(model, LEVEL)
        self._threshold = (version, tau)
        return tau

    def update(self) -> None:
        """Recompute and redraw for the current object pose. Coalesces: while another thread
        redraws, this only marks the pose as changed, and that thread redraws once more (for
        the latest pose) before it returns."""
        self._pending = True
        while self._pending:  # re-checked after the release: no request is lost
            if not self._redraw_lock.acquire(blocking=False):
                return  # the thread that holds it sees _pending
            try:
                while self._pending:
                    self._pending = False
                    self._update_once()
            finally:
                self._redraw_lock.release()

    def _update_once(self) -> None:
        if not self.show.value or self._object is None:
            return
        t0 = time.perf_counter()
        app = self.app
        st = app.state
        with st.lock:
            model, version = st.model, st.model_version
        with self._pose_lock:
            position, wxyz = self.position.copy(), self.wxyz.copy()
            dragging = self._dragging
        self._object.position, self._object.wxyz = tuple(position), tuple(wxyz)
        _, grasp = self._grasp_model(self.choice.value)
        if model is None or model.space != SPACE:
            self.readout.content = (
                "Fit a model over **position and orientation** (the reachable space of a "
                "robot, from the Data tab) to see which grasps are reachable.")
            self._draw(grasp.transform(wxyz, position), np.zeros(grasp.n_components))
            return
        tau = self._threshold_for(model, version)
        res = reachable_grasps(model, grasp, position, wxyz, n_samples=N_SAMPLES,
                               threshold=tau, random_state=0,
                               refine_steps=0 if dragging else REFINE_STEPS)
        self._draw(res.grasp_model, res.per_component)
        lines = [f"**Reachable grasps: {100 * res.fraction:.1f} %** "
                 f"(± {100 * res.fraction_error:.1f}; {res.n_samples} draws per component)"]
        robot = app.robot
        if res.best_reachable:
            lines.append(f"Best grasp (component {res.best_component}): "
                         f"{position_text(res.best_position)}; "
                         f"{orientation_text(res.best_quaternion)}")
        else:
            lines.append("No grasp is in the reachable space here.")
        if robot is None:
            lines.append("*The current data is not a robot's reachable space: the fraction is "
                         "relative to the fitted model of the data, and there is no robot to "
                         "show.*")
        elif res.best_reachable and self.follow.value:
            ik = robot.robot.ik(res.best_position, res.best_quaternion, link=robot.link,
                                q0=self.last_q, n_starts=4, random_state=0,
                                position_tol=2e-3, angle_tol=2.0, max_iter=60)
            if bool(ik.success):
                self.last_q = np.asarray(ik.q, float)
                app.scene.robot.pose(self.last_q)
                lines.append(f"The arm reaches it by IK ({robot.link}).")
            else:
                lines.append(f"IK did not reach it ({float(ik.position_error) * 1000:.0f} mm, "
                             f"{float(ik.angle_error):.0f}° off).")
        self.readout.content = "  \n".join(lines)
        self.last, self.last_pose = res, (position, wxyz)
        self.last_seconds = time.perf_counter() - t0

    def _draw(self, moved: QGMM, probability: np.ndarray) -> None:
        """Draw the glyphs: the first time (or for another count) a new batched mesh; then only
        its instance arrays change (the browser keeps its geometry, no new scene node)."""
        means = np.asarray(moved.means_, float)
        c = glyph_instances(means[:, :3], means[:, 3:], probability)
        scene = self.app.server.scene
        handle = self._glyphs
        if (handle is None or scene.get_handle_by_name("/grasp/glyphs") is not handle
                or len(handle.batched_positions) != len(c["positions"])):
            self._glyphs = scene.add_batched_meshes_simple(
                "/grasp/glyphs", _BOX_V, _BOX_F, batched_wxyzs=c["wxyzs"],
                batched_positions=c["positions"], batched_scales=c["scales"],
                batched_colors=c["colors"], lod="off", cast_shadow=False)
            return
        with self.app.server.atomic():
            handle.batched_positions = c["positions"]
            handle.batched_wxyzs = c["wxyzs"]
            handle.batched_scales = c["scales"]
            handle.batched_colors = c["colors"]

    # ---------------------------------------------------------------- hooks
    def on_model(self, model: QGMM | None, record: Any) -> None:
        self._threshold = None
        self.update()


def _shown(values: Any, digits: int) -> tuple[float, ...]:
    """``values`` rounded as the pose inputs show them."""
    return tuple(round(float(v), digits) for v in np.asarray(values, float))


def _finite_vector(value: Any, n: int, what: str) -> np.ndarray:
    """``value`` as ``n`` finite floats, or a ValueError naming ``what``."""
    try:
        v = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: expected {n} numbers, got {value!r}") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{what}: expected {n} finite numbers, got {value!r}")
    return v


def _report_error(future: Any) -> None:
    """Print an exception of a redraw run in a thread (viser prints those of its handlers)."""
    exc = future.exception()
    if exc is not None:
        traceback.print_exception(exc)
