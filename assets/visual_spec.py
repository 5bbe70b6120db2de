"""The visual part of an object MJCF, built straight into an ``mujoco.MjSpec``.

A render scene needs the object's visual meshes, textures, materials and geoms only. Building
the spec straight from the parsed tree skips writing the tree out again for MuJoCo's parser to
read, which datagen would otherwise pay on every object. Only the elements and attributes that
assets/writer.py writes are read here: for anything else :func:`spec_from_tree` returns None
and the caller hands MuJoCo's parser the tree. The tests check that both give the same
compiled model.
"""

from __future__ import annotations

from xml.etree import ElementTree as ET

import mujoco


def _floats(n: int):
    def parse(text: str) -> list[float]:
        values = [float(v) for v in text.split()]
        if len(values) != n:
            raise ValueError(f"{n} numbers expected, got {text!r}")
        return values

    return parse


def _float(text: str) -> float:
    return float(text)


def _enum(**values):
    return lambda text: values[text]


_MESH_INERTIA = _enum(
    convex=mujoco.mjtMeshInertia.mjMESH_INERTIA_CONVEX,
    exact=mujoco.mjtMeshInertia.mjMESH_INERTIA_EXACT,
    legacy=mujoco.mjtMeshInertia.mjMESH_INERTIA_LEGACY,
    shell=mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL,
)
_GEOM_TYPE = _enum(
    mesh=mujoco.mjtGeom.mjGEOM_MESH, box=mujoco.mjtGeom.mjGEOM_BOX,
    sphere=mujoco.mjtGeom.mjGEOM_SPHERE, cylinder=mujoco.mjtGeom.mjGEOM_CYLINDER,
    capsule=mujoco.mjtGeom.mjGEOM_CAPSULE, ellipsoid=mujoco.mjtGeom.mjGEOM_ELLIPSOID,
)  # fmt: skip
# MJCF attribute -> (spec attribute, parser), per element.
_MESH = {"name": ("name", str), "file": ("file", str), "inertia": ("inertia", _MESH_INERTIA)}
_TEXTURE = {"name": ("name", str), "file": ("file", str),
            "type": ("type", _enum(**{"2d": mujoco.mjtTexture.mjTEXTURE_2D}))}  # fmt: skip
_MATERIAL = {"name": ("name", str), "rgba": ("rgba", _floats(4)),
             "specular": ("specular", _float), "shininess": ("shininess", _float),
             "reflectance": ("reflectance", _float), "emission": ("emission", _float)}  # fmt: skip
_GEOM = {"name": ("name", str), "type": ("type", _GEOM_TYPE), "mesh": ("meshname", str),
         "material": ("material", str), "group": ("group", int), "contype": ("contype", int),
         "conaffinity": ("conaffinity", int), "density": ("density", _float),
         "rgba": ("rgba", _floats(4)), "friction": ("friction", _floats(3)),
         "pos": ("pos", _floats(3)), "quat": ("quat", _floats(4))}  # fmt: skip
_BODY = {"name": ("name", str), "pos": ("pos", _floats(3)), "quat": ("quat", _floats(4))}
_INERTIAL = {"pos": ("ipos", _floats(3)), "quat": ("iquat", _floats(4)),
             "mass": ("mass", _float), "fullinertia": ("fullinertia", _floats(6)),
             "diaginertia": ("inertia", _floats(3))}  # fmt: skip


class _Unsupported(Exception):
    """Something this reader does not build: MuJoCo's parser takes the file."""


def _set(target, element: ET.Element, table: dict, skip: tuple[str, ...] = ()) -> None:
    for key, text in element.attrib.items():
        if key in skip:
            continue
        if key not in table:
            raise _Unsupported(f"<{element.tag} {key}>")
        name, parse = table[key]
        try:
            setattr(target, name, parse(text))
        except (KeyError, ValueError) as e:
            raise _Unsupported(f"<{element.tag} {key}={text!r}>: {e}") from None


def spec_from_tree(root: ET.Element) -> mujoco.MjSpec | None:
    """The spec of the MJCF tree ``root``, or None if it holds anything but what the writer
    writes (the caller then hands MuJoCo's parser the same tree)."""
    try:
        return _build(root)
    except _Unsupported:
        return None


def _build(root: ET.Element) -> mujoco.MjSpec:
    if root.tag != "mujoco" or set(root.attrib) - {"model"}:
        raise _Unsupported("root")
    spec = mujoco.MjSpec()
    spec.modelname = root.get("model", "MuJoCo Model")
    sections = {child.tag: child for child in root}
    if len(sections) != len(root) or set(sections) - {"compiler", "asset", "worldbody"}:
        raise _Unsupported("sections")
    compiler = sections.get("compiler")
    if compiler is not None:
        if dict(compiler.attrib) not in ({}, {"angle": "radian"}, {"angle": "degree"}) or len(
            compiler
        ):
            raise _Unsupported("compiler")
        spec.compiler.degree = compiler.get("angle", "degree") == "degree"
    world = sections.get("worldbody")
    bodies = [] if world is None else list(world)
    if any(b.tag != "body" for b in bodies) or (world is not None and world.attrib):
        raise _Unsupported("worldbody")
    for body_el in bodies:
        _add_body(spec.worldbody, body_el)
    _add_assets(spec, sections.get("asset"))
    return spec


def _add_body(parent, body_el: ET.Element) -> None:
    body = parent.add_body()
    _set(body, body_el, _BODY)
    for child in body_el:
        if child.tag == "freejoint":
            if set(child.attrib) - {"name"} or len(child):
                raise _Unsupported("freejoint")
            body.add_freejoint(name=child.get("name", ""))
        elif child.tag == "inertial":
            _set(body, child, _INERTIAL)
            body.explicitinertial = True
        elif child.tag == "geom":
            _set(body.add_geom(), child, _GEOM)
        elif child.tag == "body":
            _add_body(body, child)
        else:
            raise _Unsupported(child.tag)


def _add_assets(spec: mujoco.MjSpec, assets: ET.Element | None) -> None:
    for el in [] if assets is None else assets:
        if el.tag == "mesh":
            _set(spec.add_mesh(), el, _MESH)
        elif el.tag == "texture":
            _set(spec.add_texture(), el, _TEXTURE)
        elif el.tag == "material":
            material = spec.add_material()
            _set(material, el, _MATERIAL, skip=("texture",))
            if el.get("texture"):
                material.textures[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = el.get("texture")
        else:
            raise _Unsupported(el.tag)
