"""Domain randomisation at datagen time: lights, object colours and textures, camera pose.

So that an estimator trained on rendered views keeps working under a real room's lights and a
real rig's calibration, each object and view gets its own draw (``RandomizeConfig`` holds the
ranges; ``DatagenConfig.randomize = None`` turns all of it off):

- per object, for each of its materials (generator ``derive_seed(seed, id, "appearance")``):
  a hue rotation, saturation and brightness factors and, for a textured material, a contrast
  factor. They jitter the colour within the material: the colour carries what the object is
  made of, so the jitter gives a shade of the same colour, never another colour, material or
  transparency (alpha is kept). An untextured material's rgba is transformed, a textured
  one's texture (its rgba is white; MuJoCo multiplies the two), before the renderer uploads
  it. One draw per object: a real object looks the same from every side;
- per view (``derive_seed(seed, id, view, "lights")``): 1 to 3 directional lights, each with a
  direction, a colour temperature and a share of the total diffuse intensity, and the ambient
  level. A light's colour is its temperature's, with the share ``white_balance`` of the cast
  removed, as the camera's auto white balance does;
- per view (``derive_seed(seed, id, view, "camera")``): the camera moved by an offset (uniform
  in a ball, reference frame) and turned about its centre by an angle (uniform up to the
  bound) about a uniform random axis of its own frame.

The seeds depend only on the dataset seed, the object id and the view name, so any worker
draws (and renders) the same. Every draw is written to cameras.json to audit it.

Colour temperature to RGB: Tanner Helland's fit (2012) to Mitchell Charity's table of
blackbody colours (CIE 1964 10-degree observer, sRGB primaries), valid from 1000 K to
40000 K, scaled so the largest channel is 1 (the light's intensity is drawn separately):
2700 K is (1, 0.65, 0.34), 6500 K about white.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import mujoco
import numpy as np

from masslift.datagen.scene import ObjectScene
from masslift.datagen.views import unit_direction
from masslift.fileio import derive_seed

MAX_LIGHTS = 8  # OpenGL's fixed-function limit, which MuJoCo's renderer uses
LIGHT_DISTANCE_M = 3.0  # where a directional light is placed (only its direction matters)
_GREY = np.full((3, 3), 1.0 / 3.0)  # projection onto the grey axis r = g = b


@dataclass(frozen=True)
class RandomizeConfig:
    """Ranges of the datagen randomisation (see the module docstring for what is drawn)."""

    # A lamp alone up to a room's ceiling lights and a window.
    light_count: tuple[int, int] = (1, 3)
    # A room lights the object from any side.
    light_azimuth_deg: tuple[float, float] = (0.0, 360.0)
    # Lamps and windows are above the table, none below it (and no grazing light).
    light_elevation_deg: tuple[float, float] = (15.0, 85.0)
    # Warm-white bulbs (2700 K) to daylight (D65, about 6500 K).
    light_temperature_k: tuple[float, float] = (2700.0, 6500.0)
    # All lights' diffuse together: dim to bright rooms about the fixed key light's 0.8.
    light_diffuse: tuple[float, float] = (0.6, 1.2)
    # All lights' ambient together, the room's bounce light: the fixed lights give 0.3 (and a
    # fill light from below); it keeps the unlit side visible.
    light_ambient: tuple[float, float] = (0.3, 0.5)
    # Specular per unit diffuse: the fixed key light's 0.1 / 0.8 (low, as the paper's renderer).
    light_specular_ratio: float = 0.125
    # Share of a light's colour cast that the camera's auto white balance removes: the full
    # cast of a 2700 K bulb would make steel look like copper, which no Kinect image shows.
    white_balance: float = 0.5
    # +- hue rotation: a shade of the material's colour, not another colour.
    hue_jitter_deg: float = 6.0
    # +- relative saturation: paint, dye and print vary from batch to batch.
    saturation_jitter: float = 0.1
    # +- relative brightness: the same surface slightly darker or lighter (wear, dirt, coating).
    brightness_jitter: float = 0.1
    # +- relative contrast of a texture about its mean: grain and print fade or stand out.
    texture_contrast_jitter: float = 0.2
    # Largest camera offset: a rig mount's position calibration error (2 cm).
    camera_offset_m: float = 0.02
    # Largest camera rotation about its centre: a rig mount's orientation error.
    camera_rotation_deg: float = 2.0

    def __post_init__(self) -> None:
        lo, hi = self.light_count
        if not (isinstance(lo, int) and isinstance(hi, int) and 1 <= lo <= hi <= MAX_LIGHTS):
            raise ValueError(
                f"RandomizeConfig.light_count must be ints 1 <= lo <= hi <= {MAX_LIGHTS}, "
                f"got {self.light_count!r}"
            )
        bounds = {
            "light_azimuth_deg": (-360.0, 360.0),
            "light_elevation_deg": (-90.0, 90.0),
            "light_temperature_k": (1000.0, 40000.0),  # the colour fit's range
            "light_diffuse": (0.0, math.inf),
            "light_ambient": (0.0, math.inf),
        }
        for name, (low, high) in bounds.items():
            lo, hi = getattr(self, name)
            if not low <= lo <= hi <= high:
                raise ValueError(
                    f"RandomizeConfig.{name} must be a range lo <= hi within [{low}, {high}], "
                    f"got {getattr(self, name)!r}"
                )
        limits = {
            "light_specular_ratio": math.inf,
            "white_balance": 1.0,
            "hue_jitter_deg": 180.0,
            "saturation_jitter": 1.0,  # a factor 1 +- jitter must stay >= 0
            "brightness_jitter": 1.0,
            "texture_contrast_jitter": 1.0,
            "camera_offset_m": math.inf,
            "camera_rotation_deg": 180.0,
        }
        for name, high in limits.items():
            value = getattr(self, name)
            if not 0.0 <= value <= high:
                raise ValueError(f"RandomizeConfig.{name} must lie in [0, {high}], got {value!r}")

    @property
    def light_slots(self) -> int:
        """How many lights a randomised scene needs: the largest count drawn."""
        return self.light_count[1]


@dataclass(frozen=True)
class LightDraw:
    azimuth_deg: float  # where the light comes from, the views' convention (views.py)
    elevation_deg: float
    temperature_k: float
    rgb: tuple[float, float, float]  # its colour after white balance, largest channel 1
    diffuse: float  # this light's share of the view's total diffuse intensity
    specular: float


@dataclass(frozen=True)
class ViewDraw:
    """One view's lights and camera jitter."""

    lights: tuple[LightDraw, ...]
    ambient: float  # the view's total ambient intensity, shared by its lights
    camera_offset_m: tuple[float, float, float]  # added to the position, reference frame
    camera_rotation_axis: tuple[float, float, float]  # unit, camera frame
    camera_rotation_deg: float

    def to_json(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class MaterialDraw:
    """One material's colour jitter (``contrast`` is used only on a texture)."""

    hue_deg: float
    saturation: float  # factors
    brightness: float
    contrast: float
    textured: bool


def kelvin_to_rgb(temperature_k: float) -> np.ndarray:
    """(3,) float64 RGB in [0, 1] of a blackbody at ``temperature_k`` (Helland's fit, see the
    module docstring), its largest channel 1."""
    if not 1000.0 <= temperature_k <= 40000.0:
        raise ValueError(f"colour temperature {temperature_k} K outside [1000, 40000] K")
    t = temperature_k / 100.0
    if t <= 66.0:
        red = 255.0
        green = 99.4708025861 * math.log(t) - 161.1195681661
    else:
        red = 329.698727446 * (t - 60.0) ** -0.1332047592
        green = 288.1221695283 * (t - 60.0) ** -0.0755148492
    if t >= 66.0:
        blue = 255.0
    elif t <= 19.0:
        blue = 0.0
    else:
        blue = 138.5177312231 * math.log(t - 10.0) - 305.0447927307
    rgb = np.clip(np.array([red, green, blue]), 0.0, 255.0) / 255.0
    return rgb / rgb.max()


def light_rgb(temperature_k: float, white_balance: float) -> np.ndarray:
    """(3,) colour of a light at ``temperature_k`` in an image whose white balance removed the
    share ``white_balance`` of its cast (a blend towards white), largest channel 1."""
    rgb = white_balance + (1.0 - white_balance) * kelvin_to_rgb(temperature_k)
    return rgb / rgb.max()


def rotation_about(axis, angle_deg: float) -> np.ndarray:
    """(3, 3) rotation by ``angle_deg`` about ``axis`` (3,), normalised here (Rodrigues)."""
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    a = math.radians(angle_deg)
    return np.eye(3) + math.sin(a) * K + (1.0 - math.cos(a)) * (K @ K)


def colour_matrix(draw: MaterialDraw) -> np.ndarray:
    """(3, 3) linear map of RGB: hue as a rotation about the grey axis (which keeps a colour's
    grey level), saturation as a scale of the distance from that axis, then brightness."""
    hue = rotation_about((1.0, 1.0, 1.0), draw.hue_deg)
    return draw.brightness * (_GREY + draw.saturation * (hue - _GREY))


def _uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(rng.uniform(bounds[0], bounds[1]))


def _symmetric(rng: np.random.Generator, half_width: float) -> float:
    return float(rng.uniform(-half_width, half_width))


def _unit_vector(rng: np.random.Generator) -> np.ndarray:
    # An isotropic normal vector, normalised: uniform on the sphere.
    while True:
        v = rng.standard_normal(3)
        norm = float(np.linalg.norm(v))
        if norm > 1e-9:
            return v / norm


def draw_view(config: RandomizeConfig, seed: int, object_id: str, view: str) -> ViewDraw:
    """The lights and camera jitter of view ``view`` of object ``object_id``."""
    rng = np.random.default_rng(derive_seed(seed, object_id, view, "lights"))
    n = int(rng.integers(config.light_count[0], config.light_count[1] + 1))
    total = _uniform(rng, config.light_diffuse)
    shares = rng.dirichlet(np.ones(n))  # some rooms have one dominant light, some even ones
    lights = []
    for share in shares:
        diffuse = total * float(share)
        azimuth = _uniform(rng, config.light_azimuth_deg)
        elevation = _uniform(rng, config.light_elevation_deg)
        temperature = _uniform(rng, config.light_temperature_k)
        rgb = light_rgb(temperature, config.white_balance)
        lights.append(
            LightDraw(
                azimuth_deg=azimuth,
                elevation_deg=elevation,
                temperature_k=temperature,
                rgb=(float(rgb[0]), float(rgb[1]), float(rgb[2])),
                diffuse=diffuse,
                specular=config.light_specular_ratio * diffuse,
            )
        )
    ambient = _uniform(rng, config.light_ambient)
    rng = np.random.default_rng(derive_seed(seed, object_id, view, "camera"))
    # Radius from the cube root: uniform in the ball's volume.
    offset = _unit_vector(rng) * config.camera_offset_m * float(rng.random()) ** (1.0 / 3.0)
    axis = _unit_vector(rng)
    angle = config.camera_rotation_deg * float(rng.random())
    return ViewDraw(
        lights=tuple(lights),
        ambient=ambient,
        camera_offset_m=(float(offset[0]), float(offset[1]), float(offset[2])),
        camera_rotation_axis=(float(axis[0]), float(axis[1]), float(axis[2])),
        camera_rotation_deg=angle,
    )


def jitter_pose(T_ref_cam: np.ndarray, draw: ViewDraw) -> np.ndarray:
    """(4, 4) camera-to-reference pose ``T_ref_cam`` moved and turned by ``draw``."""
    T = np.array(T_ref_cam, dtype=float)
    delta = rotation_about(draw.camera_rotation_axis, draw.camera_rotation_deg)
    T[:3, :3] = T[:3, :3] @ delta  # in the camera frame: it turns about its own centre
    T[:3, 3] += draw.camera_offset_m
    return T


def apply_lights(scene: ObjectScene, draw: ViewDraw) -> None:
    """Set the scene's light slots to ``draw``'s lights (the rest off), in its model and data:
    the renderer reads both at its next render."""
    model, data, slots = scene.model, scene.data, scene.light_slots
    n = len(draw.lights)
    if n > len(slots):
        raise ValueError(f"{n} lights drawn but the scene has {len(slots)} light slots")
    for i, light_id in enumerate(slots):
        model.light_active[light_id] = i < n
        if i >= n:
            continue
        light = draw.lights[i]
        rgb = np.asarray(light.rgb)
        travel = -unit_direction(light.azimuth_deg, light.elevation_deg)
        model.light_diffuse[light_id] = light.diffuse * rgb
        model.light_specular[light_id] = light.specular * rgb
        model.light_ambient[light_id] = draw.ambient / n * rgb
        # Directional lights attached to the world: data holds their world pose.
        data.light_xdir[light_id] = travel
        data.light_xpos[light_id] = -LIGHT_DISTANCE_M * travel


def object_materials(scene: ObjectScene) -> np.ndarray:
    """(M,) sorted ids of the materials of the object's visual geoms. Geoms without a material
    (assets/writer.py gives every visual part one) keep their colour."""
    ids = scene.model.geom_matid[scene.object_geoms]
    return np.unique(ids[ids >= 0])


def draw_materials(
    config: RandomizeConfig, seed: int, object_id: str, scene: ObjectScene
) -> dict[str, MaterialDraw]:
    """The colour jitter of each of the object's materials, by material name."""
    rng = np.random.default_rng(derive_seed(seed, object_id, "appearance"))
    model = scene.model
    draws = {}
    for mat_id in object_materials(scene):
        # All four drawn for every material, so adding a texture changes no other draw.
        draws[model.material(int(mat_id)).name] = MaterialDraw(
            hue_deg=_symmetric(rng, config.hue_jitter_deg),
            saturation=1.0 + _symmetric(rng, config.saturation_jitter),
            brightness=1.0 + _symmetric(rng, config.brightness_jitter),
            contrast=1.0 + _symmetric(rng, config.texture_contrast_jitter),
            textured=_rgb_texture(model, int(mat_id)) >= 0,
        )
    return draws


def _rgb_texture(model, mat_id: int) -> int:
    """The id of material ``mat_id``'s colour texture, -1 without one."""
    return int(model.mat_texid[mat_id, int(mujoco.mjtTextureRole.mjTEXROLE_RGB)])


def apply_materials(scene: ObjectScene, draws: dict[str, MaterialDraw]) -> None:
    """Jitter the object's material colours (untextured) or textures in the scene's model.
    Before the renderer is given the model: it uploads textures when it takes a model. Alpha
    is never changed (transparency is material information too)."""
    model = scene.model
    done_textures = set()
    for name, draw in draws.items():
        mat_id = model.material(name).id
        M = colour_matrix(draw)
        tex_id = _rgb_texture(model, mat_id)
        if tex_id < 0:
            rgb = model.mat_rgba[mat_id, :3].astype(np.float64)
            model.mat_rgba[mat_id, :3] = np.clip(M @ rgb, 0.0, 1.0)
        elif tex_id not in done_textures:  # a shared texture takes its first material's draw
            done_textures.add(tex_id)
            _jitter_texture(model, tex_id, M, draw.contrast)


def _jitter_texture(model, tex_id: int, M: np.ndarray, contrast: float) -> None:
    """Scale texture ``tex_id``'s contrast about its mean colour, then map it by ``M``."""
    h, w, c = (int(model.tex_height[tex_id]), int(model.tex_width[tex_id]),
               int(model.tex_nchannel[tex_id]))  # fmt: skip
    start = int(model.tex_adr[tex_id])
    texels = model.tex_data[start : start + h * w * c].reshape(h * w, c).copy()
    rgb = texels[:, :3].astype(np.float64) / 255.0
    mean = rgb.mean(axis=0)
    rgb = (mean + contrast * (rgb - mean)) @ M.T
    texels[:, :3] = np.clip(np.rint(rgb * 255.0), 0, 255).astype(np.uint8)  # alpha as it was
    model.tex_data[start : start + h * w * c] = texels.reshape(-1)
