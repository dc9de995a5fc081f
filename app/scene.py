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
from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh
import viser

from . import drawing
from .drawing import ComponentGlyphs, Extent
from .query import QueryResult
from .robot_view import RobotView

#: The fill light that replaces viser's environment map (sky colour, ground colour, intensity):
#: with the default key lights it keeps every side of a matte surface readable.
FILL_LIGHT = ((255, 255, 255), (140, 140, 150), 1.0)

_SPHERE = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
_SPHERE_V = np.asarray(_SPHERE.vertices, dtype=np.float32)
_SPHERE_F = np.asarray(_SPHERE.faces, dtype=np.uint32)


@dataclass(frozen=True)
class ViewSettings:
    """View tab toggles and sizes (sizes are factors on the defaults from :class:`Extent`).
    The defaults keep the scene light: few small points, 1σ shells, no per-point frames."""

    show_points: bool = True
    point_size: float = 1.0
    show_data_frames: bool = False
    data_frames: int = 100
    show_means: bool = True
    mean_size: float = 1.0
    sigmas: tuple[int, ...] = (1,)
    show_orientation_uncertainty: bool = False
    uncertainty_samples: int = 12
    show_robot: bool = True
    highlight: int | None = None


def light_without_shadows(scene: Any) -> None:
    """viser's two key lights without shadows, no environment map, and a hemisphere fill
    light instead of it. In a browser without a GPU (software WebGL) the three cascaded
    shadow maps and the environment map's per-pixel lookups take about two thirds of each
    frame of the default scene, and every panel change waits for the canvas's next frame."""
    scene.configure_default_lights(enabled=True, cast_shadow=False)
    scene.configure_environment_map(None)
    sky, ground, intensity = FILL_LIGHT
    scene.add_light_hemisphere("/lights/fill", sky_color=sky, ground_color=ground,
                               intensity=intensity)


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
        self.robot = RobotView(server)
        self.scene.set_up_direction("+z")
        light_without_shadows(self.scene)
        self.scene.add_grid("/grid", width=2.0, height=2.0, cell_size=0.1,
                            plane="xy", section_size=0.5, shadow_opacity=0.0)

    # -------------------------------------------------------------- framing
    def set_extent(self, extent: Extent) -> None:
        with self.lock:
            self.extent = extent
            size = 2.0 * extent.size
            cell = float(10 ** np.floor(np.log10(max(extent.size / 4, 1e-3))))
            self.scene.add_grid("/grid", width=size, height=size, cell_size=cell,
                                section_size=5 * cell, plane="xy", shadow_opacity=0.0,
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
    def mean_length(self, k: int) -> float:
        """Mean-frame axis length (m): a tenth of the data's size at K <= 8, shrinking as
        1/sqrt(K) above, so K = 25 frames still stand apart."""
        return self.extent.mean_axes * self.view.mean_size * float(np.sqrt(8.0 / max(k, 8)))

    def draw_model(self, glyphs: ComponentGlyphs | None) -> None:
        """Component means (frames and a ball in the component's colour), position
        ellipsoids, faint sampled frames; the highlighted component stands out."""
        with self.server.atomic(), self.lock:
            if glyphs is None:
                for name in ("/model/means", "/model/markers", "/model/ellipsoids",
                             "/model/uncertainty", "/model/label"):
                    self._remove(name)
                return
            view = self.view
            K = len(glyphs.weights)
            hl = view.highlight if view.highlight is not None and view.highlight < K else None
            length = self.mean_length(K)
            if glyphs.wxyz is not None and view.show_means:
                # each frame in its component's colour (x: the colour, y: paler, z: darker)
                grow = np.ones(K)
                if hl is not None:
                    grow[hl] = 1.8
                a = drawing.axes_instances(glyphs.centers, glyphs.wxyz, grow * length,
                                           0.06 * length * grow)
                self.scene.add_batched_meshes_simple(
                    "/model/means", drawing.CYLINDER_V, drawing.CYLINDER_F,
                    batched_wxyzs=a["wxyzs"], batched_positions=a["positions"],
                    batched_scales=a["scales"],
                    batched_colors=drawing.shaded_axes_colors(glyphs.colors),
                    cast_shadow=False, receive_shadow=False, lod="off")
            else:
                self._remove("/model/means")
            ball = np.full((K, 3), 0.16 * length, np.float32)
            if hl is not None:
                ball[hl] *= 1.8
            self.scene.add_batched_meshes_simple(
                "/model/markers", _SPHERE_V, _SPHERE_F,
                batched_wxyzs=np.tile(np.array([1, 0, 0, 0], np.float32), (K, 1)),
                batched_positions=glyphs.centers.astype(np.float32), batched_scales=ball,
                batched_colors=glyphs.colors, cast_shadow=False, receive_shadow=False,
                lod="off")
            if glyphs.cov_position is not None and view.sigmas:
                e = drawing.ellipsoids(glyphs.centers, glyphs.cov_position, view.sigmas,
                                       glyphs.colors)
                if hl is not None:
                    mine = np.tile(np.arange(K) == hl, len(view.sigmas))
                    e["opacities"] = np.where(mine, 0.55, 0.04)
                self.scene.add_batched_meshes_simple(
                    "/model/ellipsoids", _SPHERE_V, _SPHERE_F, batched_wxyzs=e["wxyzs"],
                    batched_positions=e["positions"], batched_scales=e["scales"],
                    batched_colors=e["colors"], batched_opacities=e["opacities"],
                    cast_shadow=False, receive_shadow=False, lod="off")
            else:
                self._remove("/model/ellipsoids")
            if hl is not None:
                self.scene.add_label("/model/label", f"component #{hl}",
                                     position=tuple(float(v) for v in glyphs.centers[hl]),
                                     anchor="bottom-left")
            else:
                self._remove("/model/label")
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
        """The query gizmo: ``kind`` "translate", "rotate" or "both" (thin, so the answer
        drawn at the same place stays visible)."""
        with self.lock:
            return self.scene.add_transform_controls(
                "/query/gizmo", scale=max(0.12 * self.extent.size, 0.02),
                disable_rotations=kind == "translate",
                disable_axes=kind == "rotate", disable_sliders=kind == "rotate",
                depth_test=False, line_width=2.0, opacity=0.8,
                position=tuple(float(v) for v in position),
                wxyz=tuple(float(v) for v in wxyz))

    def draw_query(self, result: QueryResult | None) -> None:
        """The answer, the most prominent thing in the scene: thick axes (tubes) with a
        label, its 1σ ellipsoid, the conditional's modes as frames whose opacity follows
        their weight, and faint sampled frames."""
        names = ("/query/result", "/query/marker", "/query/label", "/query/ellipsoid",
                 "/query/uncertainty", "/query/modes")
        with self.server.atomic(), self.lock:
            if result is None:
                for name in names:
                    self._remove(name)
                return
            length = self.extent.query_axes
            pos = np.asarray(result.draw_position, float)
            color = (255, 60, 60) if result.outside else (250, 190, 0)
            if result.draw_wxyz is not None:
                # viser's axes (saturated, unlit colours) thicker than the mean frames'
                self.scene.add_batched_axes(
                    "/query/result", batched_wxyzs=np.asarray(result.draw_wxyz, float)[None],
                    batched_positions=pos[None], axes_length=length,
                    axes_radius=0.08 * length)
            else:
                self._remove("/query/result")
            self.scene.add_icosphere("/query/marker", radius=0.09 * length, color=color,
                                     position=tuple(pos))
            self.scene.add_label("/query/label", result.label,
                                 position=tuple(pos + np.array([0, 0, 1.15 * length])),
                                 anchor="bottom-center", font_screen_scale=1.2)
            if result.cov_position is not None:
                wxyz, sd = drawing.rotation_of_covariance(result.cov_position[None])
                self.scene.add_icosphere("/query/ellipsoid", radius=1.0, color=color,
                                         opacity=0.35, wxyz=tuple(float(v) for v in wxyz[0]),
                                         position=tuple(pos), scale=tuple(float(max(v, 1e-6))
                                                                          for v in sd[0]))
            else:
                self._remove("/query/ellipsoid")
            self._draw_modes(result, pos, length)
            if result.cov_rotation is not None and result.draw_wxyz is not None:
                segs, cols = drawing.sampled_frames(pos[None], result.draw_wxyz[None],
                                                    result.cov_rotation[None], 0.9 * length, 30,
                                                    seed=1)
                self.scene.add_line_segments("/query/uncertainty", segs.astype(np.float32),
                                             cols, thickness=1.0, thickness_units="screen")
            else:
                self._remove("/query/uncertainty")

    def _draw_modes(self, result: QueryResult, pos: np.ndarray, length: float) -> None:
        modes = result.modes
        if modes is None or len(modes.weights) < 2 or modes.wxyz is None:
            self._remove("/query/modes")
            return
        M = len(modes.weights)
        where = modes.positions if modes.positions is not None else np.tile(pos, (M, 1))
        a = drawing.axes_instances(where, modes.wxyz, 0.8 * length, 0.02 * length)
        opacity = np.repeat(0.15 + 0.85 * modes.weights / modes.weights.max(), 3)
        self.scene.add_batched_meshes_simple(
            "/query/modes", drawing.CYLINDER_V, drawing.CYLINDER_F, batched_wxyzs=a["wxyzs"],
            batched_positions=a["positions"], batched_scales=a["scales"],
            batched_colors=a["colors"], batched_opacities=opacity, lod="off",
            cast_shadow=False, receive_shadow=False)

    # -------------------------------------------------------------- helpers
    def _remove(self, name: str) -> None:
        if self.scene.get_handle_by_name(name) is not None:
            self.scene.remove_by_name(name)
