"""The scene's lighting (key lights without shadows, a fill light, no environment map) and
the robot's meshes, which reach the browser matte: glTF materials with metallic factor 0 in
the mesh's own colours (there is no environment map for a metal to reflect)."""

import json
import struct

import numpy as np
import trimesh
from trimesh.visual import ColorVisuals, TextureVisuals
from trimesh.visual.material import SimpleMaterial

from app.robot_view import ROUGHNESS, matte
from app.scene import FILL_LIGHT, light_without_shadows


def test_the_scene_has_no_shadows_no_environment_map_and_a_fill_light():
    calls = []

    class Scene:  # records what the app asks of viser's scene
        def __getattr__(self, name):
            return lambda *args, **kwargs: calls.append((name, args, kwargs))

    light_without_shadows(Scene())
    assert ("configure_default_lights", (), {"enabled": True, "cast_shadow": False}) in calls
    assert ("configure_environment_map", (None,), {}) in calls
    sky, ground, intensity = FILL_LIGHT
    assert ("add_light_hemisphere", ("/lights/fill",),
            {"sky_color": sky, "ground_color": ground, "intensity": intensity}) in calls


def gltf_materials(mesh: trimesh.Trimesh) -> list[dict]:
    """The materials of ``mesh`` exported as GLB (what viser sends), from its JSON chunk."""
    glb = mesh.export(file_type="glb")
    length = struct.unpack("<I", glb[12:16])[0]
    return json.loads(glb[20:20 + length]).get("materials", [])


def box(visual=None) -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=(0.1, 0.2, 0.3))
    if visual is not None:
        mesh.visual = visual
    return mesh


def test_a_coloured_mesh_without_material_becomes_matte_in_its_colour():
    mesh = box()
    mesh.visual.face_colors = (200, 30, 30, 255)
    assert gltf_materials(mesh) == []  # glTF's default material: fully metallic
    matte(mesh)
    (material,) = gltf_materials(mesh)
    pbr = material["pbrMetallicRoughness"]
    assert pbr["metallicFactor"] == 0.0 and pbr["roughnessFactor"] == ROUGHNESS
    np.testing.assert_allclose(pbr["baseColorFactor"], [200 / 255, 30 / 255, 30 / 255, 1.0],
                               atol=1e-6)


def test_a_simple_material_keeps_its_colour_and_loses_its_metal():
    mesh = box(TextureVisuals(material=SimpleMaterial(diffuse=(10, 200, 10, 255))))
    (before,) = gltf_materials(mesh)
    assert "metallicFactor" not in before.get("pbrMetallicRoughness", {})  # default 1
    matte(mesh)
    (material,) = gltf_materials(mesh)
    pbr = material["pbrMetallicRoughness"]
    assert pbr["metallicFactor"] == 0.0
    np.testing.assert_allclose(pbr["baseColorFactor"], [10 / 255, 200 / 255, 10 / 255, 1.0],
                               atol=1e-6)


def test_a_mesh_of_several_colours_keeps_them_in_a_texture():
    mesh = box()
    colors = np.tile(np.array([[255, 0, 0, 255]], np.uint8), (len(mesh.faces), 1))
    colors[: len(colors) // 2] = (0, 0, 255, 255)
    mesh.visual = ColorVisuals(mesh, face_colors=colors)
    matte(mesh)
    (material,) = gltf_materials(mesh)
    pbr = material["pbrMetallicRoughness"]
    assert pbr["metallicFactor"] == 0.0 and "baseColorTexture" in pbr
    image = np.asarray(mesh.visual.material.baseColorTexture.convert("RGB"))
    seen = {tuple(c) for c in image.reshape(-1, 3)}
    assert (255, 0, 0) in seen and (0, 0, 255) in seen
