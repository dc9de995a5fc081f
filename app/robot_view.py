"""The robot in the scene: its meshes through viser's ``ViserUrdf``, or, when mesh files are
missing, a skeleton (a cylinder per link between joint origins, a sphere at each joint), as
batched nodes that follow the joint sliders."""

from __future__ import annotations

import threading
import warnings
from typing import Any

import numpy as np
import trimesh
from trimesh.visual import ColorVisuals, TextureVisuals
from trimesh.visual.material import PBRMaterial, SimpleMaterial

from .drawing import CYLINDER_F as _CYL_F
from .drawing import CYLINDER_V as _CYL_V
from .drawing import cylinder_instances
from .uploads import missing_meshes

_BALL = trimesh.creation.icosphere(subdivisions=1, radius=1.0)
_BALL_V, _BALL_F = np.asarray(_BALL.vertices, np.float32), np.asarray(_BALL.faces, np.uint32)
SKELETON_RGB = (70, 75, 90)
#: Roughness of the robot's matte surfaces (glTF, 0 mirror-like to 1 fully diffuse).
ROUGHNESS = 0.8


def matte(mesh: trimesh.Trimesh) -> None:
    """Give ``mesh`` (in place; only its appearance) a non-metallic PBR material in its own
    colours.

    viser sends a robot's meshes as glTF. A mesh with colours but no material (URDF
    primitives, STL) arrives without a material, and glTF's default material is fully
    metallic; a simple material (OBJ, DAE) converts to one without a metallic factor, which
    also means metallic. A metal shows only the environment map's reflection, and the scene
    has none (:func:`app.scene.light_without_shadows`), so such a robot would look black.
    """
    visual = mesh.visual
    if isinstance(visual, ColorVisuals):
        colors = np.asarray(visual.face_colors)
        if len(colors) == 0 or np.all(colors == colors[0]):
            base = colors[0] if len(colors) else np.array([200, 200, 200, 255], np.uint8)
            mesh.visual = TextureVisuals(material=PBRMaterial(
                baseColorFactor=base, metallicFactor=0.0, roughnessFactor=ROUGHNESS))
            return
        if visual.kind == "face":  # one colour per face: vertices of their own, exact colours
            mesh.unmerge_vertices()
            visual = mesh.visual
        visual = mesh.visual = visual.to_texture()
    material = getattr(visual, "material", None)
    if isinstance(material, SimpleMaterial):
        material = visual.material = material.to_pbr()
    if isinstance(material, PBRMaterial):
        material.metallicFactor = 0.0


def skeleton(robot: Any, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(joint positions (J, 3), segments (S, 2, 3))`` in metres at joint vector ``q``
    (``qgmm.robot.Robot.skeleton``: a sphere per joint, a cylinder per offset link)."""
    joints, segments = robot.skeleton(q)
    return np.asarray(joints, float).reshape(-1, 3), np.asarray(segments, float).reshape(-1, 2, 3)


class RobotView:
    """Draws one robot under ``/robot``; ``pose(q)`` moves it."""

    def __init__(self, server: Any) -> None:
        self.server = server
        self.lock = threading.RLock()
        self.robot: Any = None
        self.urdf: Any = None
        self.missing: list[str] = []
        self.visible = True
        self.q: np.ndarray | None = None

    @property
    def uses_skeleton(self) -> bool:
        return self.robot is not None and self.urdf is None

    def show(self, robot: Any | None) -> list[str]:
        """Draw ``robot`` (a ``qgmm.robot.Robot``) or remove the robot; returns the mesh
        paths that were not found (then the skeleton is drawn)."""
        from viser.extras import ViserUrdf

        with self.lock:
            self._clear()
            self.robot = robot
            if robot is None:
                return []
            self.missing = missing_meshes(robot)
            if not self.missing:
                try:
                    for mesh in robot.urdf.scene.geometry.values():
                        if isinstance(mesh, trimesh.Trimesh):
                            matte(mesh)
                    self.urdf = ViserUrdf(self.server, robot.urdf, root_node_name="/robot")
                except (ValueError, OSError, AttributeError, IndexError):  # unreadable mesh
                    self.urdf = None
                    self.missing = ["(a mesh file could not be read)"]
            limits = np.asarray(robot.joint_limits, float)
            self.pose(limits.mean(axis=1) if len(limits) else np.zeros(0))
            return list(self.missing)

    def pose(self, q: np.ndarray) -> None:
        """Put the robot at joint vector ``q`` (radians or metres, yourdfpy's order)."""
        with self.lock:
            if self.robot is None:
                return
            self.q = np.asarray(q, float)
            if self.urdf is not None:
                self.urdf.update_cfg(self.q)
                return
            joints, segs = skeleton(self.robot, self.q)
            size = float(np.ptp(joints, axis=0).max()) if len(joints) > 1 else 0.5
            radius = max(0.012 * size, 0.004)
            scene = self.server.scene
            with self.server.atomic():
                if len(segs):
                    c = cylinder_instances(segs, radius)
                    scene.add_batched_meshes_simple(
                        "/robot/links", _CYL_V, _CYL_F, batched_wxyzs=c["wxyzs"],
                        batched_positions=c["positions"], batched_scales=c["scales"],
                        batched_colors=np.tile(np.array(SKELETON_RGB, np.uint8),
                                               (len(segs), 1)),
                        lod="off", visible=self.visible)
                n = len(joints)
                scene.add_batched_meshes_simple(
                    "/robot/joints", _BALL_V, _BALL_F,
                    batched_wxyzs=np.tile(np.array([1, 0, 0, 0], np.float32), (n, 1)),
                    batched_positions=joints.astype(np.float32),
                    batched_scales=np.full((n, 3), 1.8 * radius, np.float32),
                    batched_colors=np.tile(np.array((230, 140, 40), np.uint8), (n, 1)),
                    lod="off", visible=self.visible)

    def set_visible(self, visible: bool) -> None:
        with self.lock:
            self.visible = bool(visible)
            for name in ("/robot", "/robot/links", "/robot/joints"):
                handle = self.server.scene.get_handle_by_name(name)
                if handle is not None:
                    handle.visible = self.visible

    def _clear(self) -> None:
        if self.urdf is not None:
            with warnings.catch_warnings():  # ViserUrdf removes children twice
                warnings.simplefilter("ignore", UserWarning)
                self.urdf.remove()
            self.urdf = None
        for name in ("/robot/links", "/robot/joints"):
            if self.server.scene.get_handle_by_name(name) is not None:
                self.server.scene.remove_by_name(name)
        self.missing = []
