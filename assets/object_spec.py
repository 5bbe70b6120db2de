"""Read an object folder's MJCF as an ``mujoco.MjSpec``, to compose scenes from it.

Kept apart from the writer so that readers (datagen workers, environments) do not import the
mesh libraries the writer needs (importing trimesh and scipy is a large share of a worker's
start-up).
"""

from __future__ import annotations

from pathlib import Path
from xml.etree import ElementTree as ET

import mujoco

from masslift.assets.object_asset import ObjectAsset
from masslift.assets.visual_spec import spec_from_tree

VISUAL_GROUP = 2  # rendered geoms: no collision, no mass
COLLISION_GROUP = 3  # convex hulls: collide, no mass (the body's <inertial> carries it)


def load_object_spec(asset: ObjectAsset, *, visual_only: bool = False) -> mujoco.MjSpec:
    """The object's MjSpec with absolute file paths, ready for ``MjSpec.attach`` into a scene.

    ``visual_only`` leaves out the collision geoms and their hull meshes, which a render scene
    never uses: they are cut from the parsed tree (:func:`visual_tree`) and the spec is built
    from it (:func:`spec_from_tree`), or by MuJoCo's parser if the file is not the writer's
    subset. Mesh and texture files are MuJoCo's to read, at the absolute paths set here.
    """
    if visual_only:
        root = visual_tree(asset.mjcf_path)
        spec = spec_from_tree(root)  # None: not the writer's subset
        if spec is None:
            spec = mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
    else:
        spec = mujoco.MjSpec.from_file(str(asset.mjcf_path))
    # resolve(): MuJoCo reads a relative file name against the spec's own folder, so a library
    # given as a relative path (``--objects objects/``) would have it prefixed twice.
    folder = asset.folder.resolve()
    for mesh in spec.meshes:
        mesh.file = str(folder / mesh.file)
    for tex in spec.textures:
        if tex.file:
            tex.file = str(folder / tex.file)
    return spec


def visual_tree(mjcf_path: Path) -> ET.Element:
    """The object MJCF's tree without geoms of the collision group and the meshes only they
    used; a file that cannot be read or parsed is a ValueError naming it."""
    try:
        root = ET.parse(mjcf_path).getroot()
    except (OSError, ET.ParseError) as e:
        raise ValueError(f"{mjcf_path}: {e}") from None
    for parent in root.iter():
        for geom in parent.findall("geom"):
            if geom.get("group") == str(COLLISION_GROUP):
                parent.remove(geom)
    used = {g.get("mesh") for g in root.iter("geom")}
    for asset_el in root.iter("asset"):
        for mesh in asset_el.findall("mesh"):
            if mesh.get("name") not in used:
                asset_el.remove(mesh)
    return root
