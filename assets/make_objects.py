"""Regenerate the bundled objects (``assets/objects/``) and their grasp sets (deterministic).

    python assets/make_objects.py            # meshes and grasp sets of all three objects
    python assets/make_objects.py mug        # one of: mug box bottle

Objects (metres, object frame: standing on z = 0, centred on the z axis), made with
trimesh's primitives and written as binary PLY:

- ``mug.ply``: a cup, outer radius 38 mm, 5 mm wall, 100 mm high, 8 mm bottom, with a
  handle (a torus of tube radius 7 mm bent 30 mm out from the wall, its centre 55 mm
  up), united into one watertight solid (manifold3d, through trimesh.boolean).
- ``box.ply``: a box 60 x 90 x 140 mm.
- ``bottle.ply``: a solid of revolution: body radius 33 mm up to 150 mm, shoulder to a
  neck of radius 13 mm at 190 mm, neck up to 230 mm.

Grasp sets ``datasets/<object>_grasps.csv``: 1000 antipodal grasps of the Panda hand per
object from :func:`qgmm.grasps.antipodal_grasps` (max width 0.08 m, 15° friction cone,
seed 0 for the mug, 1 for the box, 2 for the bottle), TCP poses in the object frame
(z = approach, y = closing). ``x y z qw qx qy qz``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import trimesh

from qgmm.data import save_poses
from qgmm.grasps import antipodal_grasps

HERE = Path(__file__).resolve().parent
OBJECTS = HERE / "objects"
DATASETS = HERE / "datasets"
N_GRASPS = 1000
SEEDS = {"mug": 0, "box": 1, "bottle": 2}


def mug() -> trimesh.Trimesh:
    outer = trimesh.creation.cylinder(radius=0.038, height=0.1, sections=48)
    outer.apply_translation([0.0, 0.0, 0.05])
    cavity = trimesh.creation.cylinder(radius=0.033, height=0.1, sections=48)
    cavity.apply_translation([0.0, 0.0, 0.008 + 0.05])
    cup = trimesh.boolean.difference([outer, cavity], engine="manifold")
    handle = trimesh.creation.torus(major_radius=0.03, minor_radius=0.007,
                                    major_sections=32, minor_sections=12)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.038, 0.0, 0.055])
    return trimesh.boolean.union([cup, handle], engine="manifold")


def box() -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=(0.06, 0.09, 0.14))
    mesh.apply_translation([0.0, 0.0, 0.07])
    return mesh


def bottle() -> trimesh.Trimesh:
    profile = np.array([[0.0, 0.0], [0.033, 0.0], [0.033, 0.15], [0.028, 0.17], [0.018, 0.185],
                        [0.013, 0.19], [0.013, 0.23], [0.0, 0.23]])
    return trimesh.creation.revolve(profile, sections=48)


MAKERS = {"mug": mug, "box": box, "bottle": bottle}


def build(name: str) -> trimesh.Trimesh:
    """The mesh of object ``name``, watertight, outward normals."""
    mesh = MAKERS[name]()
    mesh.merge_vertices()
    mesh.fix_normals()
    if not mesh.is_watertight:
        raise RuntimeError(f"{name}: the mesh is not watertight")
    return mesh


def grasp_set(name: str, mesh_path: Path):
    """The bundled grasp set of object ``name`` from its (stored) mesh file."""
    grasps = antipodal_grasps(mesh_path, N_GRASPS, random_state=SEEDS[name])
    grasps.name = f"{name}_grasps"
    return grasps


def make(name: str) -> None:
    mesh = build(name)
    OBJECTS.mkdir(exist_ok=True)
    path = OBJECTS / f"{name}.ply"
    mesh.export(path, encoding="binary")
    grasps = grasp_set(name, path)
    save_poses(DATASETS / f"{name}_grasps.csv", grasps)
    print(f"{path.relative_to(HERE)}: {len(mesh.faces)} faces; "
          f"datasets/{name}_grasps.csv: {len(grasps)} grasps")


def main(which: list[str]) -> None:
    for name in which:
        if name not in MAKERS:
            raise SystemExit(f"unknown object {name!r}; choose from {list(MAKERS)}")
        make(name)


if __name__ == "__main__":
    main(sys.argv[1:] or list(MAKERS))
