"""State -> viser scene nodes. Only this module and :mod:`app.panels` call viser.

Everything many is batched into one node: all data points in one point cloud,
all data frames in one ``add_batched_axes``, all component means in another,
every covariance ellipsoid (K components x 1-3 sigma shells) in one
``add_batched_meshes_simple``, and all faint orientation-uncertainty frames in
one ``add_line_segments``. Nodes live on ``server.scene``, so every browser tab
sees the same scene (and a new tab gets it on connect).
"""

from __future__ import annotations

import threading
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh
import viser

from . import drawing
from .drawing import ComponentGlyphs, Extent
from .query import QueryResult

_SPHERE = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
_SPHERE_V = np.asarray(_SPHERE.vertices, dtype=np.float32)
_SPHERE_F = np.asarray(_SPHERE.faces, dtype=np.uint32)


@dataclass(frozen=True)
class ViewSettings:
    """View panel toggles and sizes (sizes are factors on the defaults from :class:`Extent`)."""

    show_points: bool = True
    point_size: float = 1.0
    show_data_frames: bool = True
    data_frames: int = 100
    show_means: bool = True
    mean_size: float = 1.0
    sigmas: tuple[int, ...] = (2,)
    show_orientation_uncertainty: bool = True
    uncertainty_samples: int = 12
    show_robot: bool = True


class SceneView:
    """Draws the app's state into ``server.scene``; thread-safe (one lock for all updates)."""

    def __init__(self, server: viser.ViserServer) -> None:
        self.server = server
        self.scene = server.scene
        self.lock = threading.RLock()
        self.extent = Extent(np.zeros(3), 1.0)
        self.view = ViewSettings()
        self._points: Any = None
        self._points_key: Any = None
        self.urdf: Any = None
        self.scene.set_up_direction("+z")
        self.scene.add_grid("/grid", width=2.0, height=2.0, cell_size=0.1,
                            plane="xy", section_size=0.5)

    # -------------------------------------------------------------- framing
    def set_extent(self, extent: Extent) -> None:
        with self.lock:
            self.extent = extent
            size = 2.0 * extent.size
            cell = float(10 ** np.floor(np.log10(max(extent.size / 4, 1e-3))))
            self.scene.add_grid("/grid", width=size, height=size, cell_size=cell,
                                section_size=5 * cell, plane="xy",
                                position=(float(extent.center[0]), float(extent.center[1]), 0.0))
        position, look_at = extent.camera()
        cam = self.server.initial_camera
        cam.position = tuple(float(v) for v in position)
        cam.look_at = tuple(float(v) for v in look_at)
        cam.up = (0.0, 0.0, 1.0)
        for client in self.server.get_clients().values():
            self.frame_camera(client)

    def frame_camera(self, client: viser.ClientHandle) -> None:
        """Point ``client``'s camera at the data from a distance that shows all of it."""
        position, look_at = self.extent.camera()
        with client.atomic():
            client.camera.up_direction = (0.0, 0.0, 1.0)
            client.camera.position = tuple(float(v) for v in position)
            client.camera.look_at = tuple(float(v) for v in look_at)

    # ----------------------------------------------------------------- data
    def draw_points(self, positions: np.ndarray | None, colors: np.ndarray, key: Any) -> None:
        """Data points ``(N, 3)`` m with colours ``(N, 3)`` uint8; ``key`` identifies the
        positions, so only the colours are sent when they did not change."""
        with self.lock:
            if positions is None or not self.view.show_points:
                self._remove_points()
                return
            # dense clouds get smaller points (about constant screen coverage)
            density = float(np.clip((5000.0 / max(len(positions), 1)) ** (1 / 3), 0.35, 1.0))
            size = self.extent.point_size * self.view.point_size * density
            if self._points is not None and self._points_key == (key, size):
                self._points.colors = colors
                return
            self._points = self.scene.add_point_cloud(
                "/data/points", points=positions.astype(np.float32), colors=colors,
                point_size=size, point_shape="circle", precision="float32")
            self._points_key = (key, size)

    def _remove_points(self) -> None:
        if self._points is not None:
            self._points.remove()
            self._points, self._points_key = None, None

    def draw_data_frames(self, positions: np.ndarray | None, wxyz: np.ndarray | None) -> None:
        """Small frames for a subsample of the data orientations (one batched node)."""
        with self.lock:
            if positions is None or wxyz is None or not self.view.show_data_frames \
                    or len(positions) == 0:
                self._remove("/data/frames")
                return
            length = self.extent.data_axes
            self.scene.add_batched_axes(
                "/data/frames", batched_wxyzs=wxyz, batched_positions=positions,
                axes_length=length, axes_radius=0.04 * length)

    # ---------------------------------------------------------------- model
    def draw_model(self, glyphs: ComponentGlyphs | None) -> None:
        """Component means as frames, position ellipsoids, faint sampled frames."""
        with self.server.atomic(), self.lock:
            if glyphs is None:
                for name in ("/model/means", "/model/ellipsoids", "/model/uncertainty"):
                    self._remove(name)
                return
            view, ext = self.view, self.extent
            length = ext.mean_axes * view.mean_size
            if glyphs.wxyz is not None and view.show_means:
                self.scene.add_batched_axes(
                    "/model/means", batched_wxyzs=glyphs.wxyz, batched_positions=glyphs.centers,
                    axes_length=length, axes_radius=0.07 * length)
            else:
                self._remove("/model/means")
            if glyphs.cov_position is not None and view.sigmas:
                e = drawing.ellipsoids(glyphs.centers, glyphs.cov_position, view.sigmas,
                                       glyphs.colors)
                self.scene.add_batched_meshes_simple(
                    "/model/ellipsoids", _SPHERE_V, _SPHERE_F, batched_wxyzs=e["wxyzs"],
                    batched_positions=e["positions"], batched_scales=e["scales"],
                    batched_colors=e["colors"], batched_opacities=e["opacities"],
                    cast_shadow=False, receive_shadow=False, lod="off")
            else:
                self._remove("/model/ellipsoids")
            if glyphs.wxyz is not None and glyphs.cov_rotation is not None \
                    and view.show_orientation_uncertainty and view.uncertainty_samples > 0:
                segs, cols = drawing.sampled_frames(glyphs.centers, glyphs.wxyz,
                                                    glyphs.cov_rotation, 0.8 * length,
                                                    view.uncertainty_samples)
                self.scene.add_line_segments("/model/uncertainty", segs.astype(np.float32),
                                             cols, thickness=1.0, thickness_units="screen")
            else:
                self._remove("/model/uncertainty")

    # ---------------------------------------------------------------- query
    def add_gizmo(self, kind: str, position: np.ndarray, wxyz: np.ndarray
                  ) -> viser.TransformControlsHandle:
        """The query gizmo: ``kind`` "translate", "rotate" or "both"."""
        with self.lock:
            return self.scene.add_transform_controls(
                "/query/gizmo", scale=max(0.25 * self.extent.size, 0.02),
                disable_rotations=kind == "translate",
                disable_axes=kind == "rotate", disable_sliders=kind == "rotate",
                depth_test=False, line_width=3.0,
                position=tuple(float(v) for v in position),
                wxyz=tuple(float(v) for v in wxyz))

    def draw_query(self, result: QueryResult | None) -> None:
        """The regressed frame at the query, its 1-sigma ellipsoid and faint sampled frames."""
        with self.server.atomic(), self.lock:
            if result is None:
                for name in ("/query/result", "/query/ellipsoid", "/query/uncertainty",
                             "/query/link"):
                    self._remove(name)
                return
            length = self.extent.query_axes
            pos = tuple(float(v) for v in result.draw_position)
            if result.draw_wxyz is not None:
                self.scene.add_frame("/query/result", wxyz=tuple(float(v) for v in
                                                                 result.draw_wxyz),
                                     position=pos, axes_length=length, axes_radius=0.05 * length,
                                     origin_radius=0.08 * length,
                                     origin_color=(255, 60, 60) if result.outside
                                     else (240, 200, 0))
            else:
                self.scene.add_icosphere("/query/result", radius=0.05 * length,
                                         color=(255, 60, 60) if result.outside
                                         else (240, 200, 0), position=pos)
            if result.cov_position is not None:
                wxyz, sd = drawing.rotation_of_covariance(result.cov_position[None])
                self.scene.add_icosphere("/query/ellipsoid", radius=1.0, color=(240, 200, 0),
                                         opacity=0.35, wxyz=tuple(float(v) for v in wxyz[0]),
                                         position=pos, scale=tuple(float(max(v, 1e-6))
                                                                   for v in sd[0]))
            else:
                self._remove("/query/ellipsoid")
            if result.cov_rotation is not None and result.draw_wxyz is not None:
                segs, cols = drawing.sampled_frames(result.draw_position[None],
                                                    result.draw_wxyz[None],
                                                    result.cov_rotation[None], 0.9 * length, 40,
                                                    seed=1)
                self.scene.add_line_segments("/query/uncertainty", segs.astype(np.float32),
                                             cols, thickness=1.5, thickness_units="screen")
            else:
                self._remove("/query/uncertainty")

    # ---------------------------------------------------------------- robot
    def show_robot(self, urdf: Any | None) -> Any:
        """Draw a ``yourdfpy.URDF`` with ``ViserUrdf`` (meshes if they load), or remove it."""
        from viser.extras import ViserUrdf

        with self.lock:
            if self.urdf is not None:
                with warnings.catch_warnings():  # ViserUrdf removes children twice
                    warnings.simplefilter("ignore", UserWarning)
                    self.urdf.remove()
                self.urdf = None
            if urdf is None:
                return None
            try:
                self.urdf = ViserUrdf(self.server, urdf, root_node_name="/robot")
            except Exception:  # noqa: BLE001 - meshes that do not load: draw the frames only
                self.urdf = ViserUrdf(self.server, urdf, root_node_name="/robot",
                                      load_meshes=False)
            return self.urdf

    def set_robot_visible(self, visible: bool) -> None:
        with self.lock:
            handle = self.scene.get_handle_by_name("/robot")
            if handle is not None:
                handle.visible = visible

    # -------------------------------------------------------------- helpers
    def _remove(self, name: str) -> None:
        if self.scene.get_handle_by_name(name) is not None:
            self.scene.remove_by_name(name)
