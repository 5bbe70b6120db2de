"""Materials of household objects: density, friction, appearance and strength.

Sources of the table (typical room-temperature values; ranges are what a household object of the
material plausibly has, the nominal value sits inside the range):

- Densities: Engineering ToolBox, "Densities of Solids" and "Liquids - Densities"
  (engineeringtoolbox.com); CRC Handbook of Chemistry and Physics, 97th ed., section 15 (water,
  soda-lime glass, steel, aluminium, paraffin); Forest Products Laboratory, Wood Handbook
  (FPL-GTR-190, 2010), table 5-3 (pine, oak at 12 % moisture); MatWeb ranges for PP, HDPE, ABS,
  PET, PVC, melamine-formaldehyde, EPS/PU foam; Kirwan (ed.), Handbook of Paper and Paperboard
  Packaging Technology, 2nd ed. (2013) for paperboard and corrugated board (effective density of
  single-wall board, 3-5 mm, about 500-700 g/m^2); bulk densities of rice and breakfast cereal from
  Engineering ToolBox "Bulk Density - Food Products".
- Strength: yield or flexural strength of polymers and metals from MatWeb (PP 30-35 MPa, HDPE
  25 MPa, ABS 40-45 MPa, PET 55 MPa, PVC 45-50 MPa, can-body aluminium 3004-H19 about 250 MPa,
  tinplate 300-350 MPa); modulus of rupture and compression perpendicular to grain of wood from
  the Wood Handbook; practical (flaw-limited) bending strength of annealed glass 30-50 MPa and of
  glazed ceramics 30-80 MPa; paperboard bending/tensile strength 30-60 MPa; EPS compressive
  strength at 10 % strain 0.07-0.3 MPa.
- Contents: brewed coffee 1000-1010 kg/m^3, whole milk 1026-1036, vegetable oil 910-930, honey
  1380-1450 (Engineering ToolBox "Liquids - Densities").
- Friction against rubber finger pads (dry sliding mu): Engineering ToolBox "Friction and Friction
  Coefficients" (rubber on glass/steel/wood/cardboard), rounded; about 0.3 for glass and steel up
  to 1.0 for rubber on rubber.

The crush model is documented on :func:`crush_force_n`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

MPA = 1e6
# Force range reported by crush_force_n: nothing in a household is crushed by < 2 N, and above
# ~500 N the gripper, not the object, is the limit.
CRUSH_MIN_N = 2.0
CRUSH_MAX_N = 500.0
# Two finger pads, about 1 cm^2 each, press a solid object: F = compressive strength x pad area.
PAD_AREA_M2 = 1e-4

TEXTURES = ("none", "plain", "wood", "kraft", "print", "speckle", "brushed", "pages", "granular")


@dataclass(frozen=True)
class Appearance:
    """How a material looks: HSV colour box, Phong-like MuJoCo material values, texture kind."""

    hsv_lo: tuple[float, float, float]
    hsv_hi: tuple[float, float, float]
    alpha: tuple[float, float] = (1.0, 1.0)
    specular: tuple[float, float] = (0.2, 0.4)
    shininess: tuple[float, float] = (0.2, 0.4)
    reflectance: tuple[float, float] = (0.0, 0.0)
    texture: str = "plain"  # one of TEXTURES

    def __post_init__(self) -> None:
        for name in ("hsv_lo", "hsv_hi"):
            v = getattr(self, name)
            if len(v) != 3 or not all(0.0 <= x <= 1.0 for x in v):
                raise ValueError(f"appearance {name} must be 3 values in [0, 1], got {v!r}")
        for name in ("alpha", "specular", "shininess", "reflectance"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo <= hi <= 1.0:
                raise ValueError(f"appearance {name} must be 0 <= lo <= hi <= 1, got {(lo, hi)!r}")
        if self.texture not in TEXTURES:
            raise ValueError(f"appearance texture {self.texture!r} not in {TEXTURES}")


@dataclass(frozen=True)
class Material:
    """One material: physical data (SI units) and appearance. See the module docstring."""

    name: str
    density_kg_m3: float  # nominal
    density_range_kg_m3: tuple[float, float]  # per-object densities are drawn from this range
    friction: float  # dry sliding mu against rubber finger pads
    appearance: Appearance
    flexural_strength_pa: float  # bending strength of a thin wall (0 for contents)
    compressive_strength_pa: float  # crushing strength of a solid piece (0 for contents)
    typical_wall_m: float  # wall of a container of this material when the thickness is unknown
    contents: bool = False  # a liquid or granular filling, not a body material

    def __post_init__(self) -> None:
        lo, hi = self.density_range_kg_m3
        if not 0 < lo <= self.density_kg_m3 <= hi:
            raise ValueError(
                f"material {self.name!r}: density {self.density_kg_m3} kg/m^3 outside its range "
                f"{self.density_range_kg_m3}"
            )
        if not 0 < self.friction <= 2:
            raise ValueError(f"material {self.name!r}: friction {self.friction} not in (0, 2]")
        if not self.contents and (
            self.flexural_strength_pa <= 0 or self.compressive_strength_pa <= 0
        ):
            raise ValueError(f"material {self.name!r}: body materials need positive strengths")
        if self.typical_wall_m <= 0:
            raise ValueError(f"material {self.name!r}: typical_wall_m must be positive")


def _m(
    name: str,
    density: float,
    density_range: tuple[float, float],
    friction: float,
    appearance: Appearance,
    flexural_mpa: float,
    compressive_mpa: float,
    wall_mm: float,
    contents: bool = False,
) -> Material:
    return Material(
        name=name,
        density_kg_m3=density,
        density_range_kg_m3=density_range,
        friction=friction,
        appearance=appearance,
        flexural_strength_pa=flexural_mpa * MPA,
        compressive_strength_pa=compressive_mpa * MPA,
        typical_wall_m=wall_mm * 1e-3,
        contents=contents,
    )


def _look(
    hsv_lo: tuple[float, float, float],
    hsv_hi: tuple[float, float, float],
    texture: str = "plain",
    alpha: tuple[float, float] = (1.0, 1.0),
    spec: tuple[float, float] = (0.2, 0.4),
    shin: tuple[float, float] = (0.2, 0.4),
    refl: tuple[float, float] = (0.0, 0.0),
) -> Appearance:
    return Appearance(hsv_lo, hsv_hi, alpha, spec, shin, refl, texture)


# fmt: off
_PLASTIC_LOOK = _look((0.0, 0.45, 0.45), (1.0, 0.95, 0.95), "plain", spec=(0.3, 0.6), shin=(0.3, 0.6))
_TABLE = (
    # name, nominal density, range, friction, appearance, flexural MPa, compressive MPa, wall mm
    _m("wood_pine", 500, (350, 600), 0.6,
       _look((0.07, 0.30, 0.65), (0.11, 0.55, 0.90), "wood", spec=(0.05, 0.2), shin=(0.1, 0.3)),
       80, 4, 6),
    _m("wood_oak", 750, (600, 900), 0.6,
       _look((0.05, 0.40, 0.35), (0.09, 0.70, 0.65), "wood", spec=(0.1, 0.3), shin=(0.2, 0.4)),
       100, 7, 6),
    _m("plastic_pp", 905, (895, 915), 0.45, _PLASTIC_LOOK, 32, 40, 0.8),
    _m("plastic_hdpe", 955, (940, 970), 0.4,
       _look((0.0, 0.0, 0.75), (1.0, 0.6, 0.98), "plain", spec=(0.2, 0.4), shin=(0.2, 0.4)),
       25, 25, 1.0),
    _m("plastic_abs", 1050, (1020, 1080), 0.5, _PLASTIC_LOOK, 42, 60, 2.0),
    _m("plastic_pet", 1380, (1330, 1400), 0.4,
       _look((0.25, 0.0, 0.80), (0.60, 0.25, 1.0), "plain", alpha=(0.35, 0.6), spec=(0.6, 0.9),
             shin=(0.7, 0.9), refl=(0.0, 0.1)),
       55, 70, 0.3),
    _m("plastic_pvc", 1380, (1300, 1450), 0.5,
       _look((0.0, 0.0, 0.55), (1.0, 0.5, 0.95), "plain", spec=(0.2, 0.4), shin=(0.3, 0.5)),
       48, 60, 2.5),
    _m("melamine", 1500, (1480, 1520), 0.45,
       _look((0.0, 0.0, 0.70), (1.0, 0.6, 1.0), "print", spec=(0.5, 0.7), shin=(0.5, 0.7)),
       80, 250, 3.0),
    _m("glass", 2500, (2400, 2600), 0.3,
       _look((0.20, 0.0, 0.55), (0.45, 0.55, 0.95), "none", alpha=(0.3, 0.55), spec=(0.8, 1.0),
             shin=(0.8, 1.0), refl=(0.05, 0.2)),
       40, 1000, 3.0),
    _m("ceramic", 2300, (1900, 2500), 0.4,
       _look((0.0, 0.0, 0.55), (1.0, 0.45, 1.0), "speckle", spec=(0.5, 0.8), shin=(0.6, 0.9),
             refl=(0.0, 0.08)),
       40, 300, 5.0),
    _m("steel", 7850, (7750, 8050), 0.35,
       _look((0.55, 0.0, 0.55), (0.65, 0.08, 0.85), "brushed", spec=(0.8, 1.0), shin=(0.6, 0.9),
             refl=(0.2, 0.4)),
       300, 300, 0.25),
    _m("cast_iron", 7200, (7000, 7400), 0.4,
       _look((0.55, 0.0, 0.10), (0.65, 0.10, 0.25), "speckle", spec=(0.2, 0.4), shin=(0.2, 0.4)),
       350, 700, 4.5),
    _m("aluminium", 2700, (2660, 2720), 0.4,
       _look((0.55, 0.0, 0.70), (0.65, 0.06, 0.92), "brushed", spec=(0.8, 1.0), shin=(0.6, 0.9),
             refl=(0.15, 0.35)),
       250, 250, 0.12),
    _m("cardboard", 700, (600, 850), 0.6,
       _look((0.0, 0.0, 0.55), (1.0, 0.8, 0.98), "print", spec=(0.02, 0.1), shin=(0.05, 0.15)),
       40, 5, 0.5),
    _m("corrugated", 150, (100, 200), 0.6,
       _look((0.07, 0.40, 0.55), (0.10, 0.60, 0.78), "kraft", spec=(0.0, 0.05), shin=(0.0, 0.1)),
       3, 1, 4.0),
    _m("paper", 800, (700, 1150), 0.5,
       _look((0.0, 0.0, 0.85), (1.0, 0.25, 1.0), "print", spec=(0.02, 0.1), shin=(0.05, 0.15)),
       40, 20, 0.4),
    _m("rubber", 1100, (920, 1250), 1.0,
       _look((0.0, 0.3, 0.15), (1.0, 0.9, 0.8), "plain", spec=(0.02, 0.1), shin=(0.05, 0.15)),
       15, 50, 3.0),
    _m("foam", 35, (20, 100), 0.8,
       _look((0.0, 0.2, 0.7), (1.0, 0.8, 1.0), "speckle", spec=(0.0, 0.03), shin=(0.0, 0.05)),
       0.3, 0.15, 10.0),
    _m("wax", 900, (880, 920), 0.35,
       _look((0.0, 0.0, 0.80), (1.0, 0.45, 1.0), "plain", spec=(0.2, 0.4), shin=(0.3, 0.5)),
       1.5, 2, 5.0),
    # Produce, eaten whole: densities of whole eggs and fruit; the sampler sets their measured
    # crush forces (procedural_hard), the strengths here give the same order for imports.
    _m("egg", 1075, (1050, 1100), 0.45,
       _look((0.06, 0.05, 0.75), (0.10, 0.45, 0.98), "speckle", spec=(0.2, 0.4), shin=(0.3, 0.5)),
       10, 0.35, 0.35),
    _m("tomato", 980, (950, 1010), 0.5,
       _look((0.98, 0.70, 0.55), (1.0, 0.95, 0.90), "plain", spec=(0.5, 0.8), shin=(0.6, 0.8)),
       0.2, 0.2, 5.0),
    _m("apple", 830, (780, 880), 0.55,
       _look((0.0, 0.55, 0.45), (0.28, 0.90, 0.90), "speckle", spec=(0.4, 0.7), shin=(0.5, 0.7)),
       0.6, 0.6, 5.0),
    _m("orange", 900, (850, 950), 0.6,
       _look((0.06, 0.75, 0.75), (0.10, 0.95, 0.98), "speckle", spec=(0.3, 0.5), shin=(0.3, 0.5)),
       0.7, 0.7, 5.0),
    # Ripe soft fruit (procedural_household sets their measured bruise forces): fresh peaches
    # and pears are 950-1040 kg/m^3 (Mohsenin 1986, Physical Properties of Plant and Animal
    # Materials).
    _m("peach", 970, (950, 1000), 0.55,
       _look((0.02, 0.55, 0.70), (0.09, 0.85, 0.95), "speckle", spec=(0.1, 0.3), shin=(0.2, 0.4)),
       0.15, 0.15, 5.0),
    _m("nectarine", 980, (950, 1010), 0.5,
       _look((0.97, 0.65, 0.55), (0.06, 0.95, 0.85), "speckle", spec=(0.4, 0.6), shin=(0.4, 0.6)),
       0.15, 0.15, 5.0),
    _m("pear", 1000, (970, 1040), 0.5,
       _look((0.14, 0.45, 0.60), (0.22, 0.80, 0.90), "speckle", spec=(0.2, 0.4), shin=(0.3, 0.5)),
       0.2, 0.2, 5.0),
    # Contents: liquids and granular fillings of containers.
    _m("water", 998, (997, 999), 0.3,
       _look((0.52, 0.15, 0.70), (0.60, 0.40, 0.95), "none", alpha=(0.35, 0.55), spec=(0.8, 1.0),
             shin=(0.8, 1.0)),
       0, 0, 1, contents=True),
    _m("milk", 1030, (1026, 1036), 0.3,
       _look((0.10, 0.0, 0.93), (0.14, 0.08, 1.0), "none", spec=(0.3, 0.5), shin=(0.3, 0.5)),
       0, 0, 1, contents=True),
    _m("coffee", 1005, (1000, 1010), 0.3,
       _look((0.05, 0.6, 0.15), (0.08, 0.9, 0.35), "none", spec=(0.6, 0.9), shin=(0.7, 0.9)),
       0, 0, 1, contents=True),
    _m("oil", 920, (910, 930), 0.2,
       _look((0.12, 0.6, 0.75), (0.16, 0.95, 0.95), "none", alpha=(0.6, 0.8), spec=(0.8, 1.0),
             shin=(0.8, 1.0)),
       0, 0, 1, contents=True),
    _m("honey", 1420, (1380, 1450), 0.3,
       _look((0.07, 0.75, 0.55), (0.11, 0.95, 0.85), "none", alpha=(0.75, 0.9), spec=(0.7, 0.9),
             shin=(0.7, 0.9)),
       0, 0, 1, contents=True),
    _m("rice", 800, (750, 900), 0.5,
       _look((0.10, 0.02, 0.85), (0.14, 0.15, 0.98), "granular", spec=(0.05, 0.15)),
       0, 0, 1, contents=True),
    _m("cereal", 200, (100, 300), 0.5,
       _look((0.07, 0.45, 0.60), (0.11, 0.80, 0.90), "granular", spec=(0.05, 0.15)),
       0, 0, 1, contents=True),
    # Imported meshes whose material nobody recorded: a generic plastic-like solid.
    _m("unknown", 1000, (100, 8000), 0.5,
       _look((0.0, 0.0, 0.4), (1.0, 0.2, 0.8), "plain"),
       30, 30, 2.0),
)
# fmt: on

MATERIALS: Mapping[str, Material] = MappingProxyType({m.name: m for m in _TABLE})
BODY_MATERIALS: tuple[str, ...] = tuple(
    m.name for m in _TABLE if not m.contents and m.name != "unknown"
)
CONTENTS_MATERIALS: tuple[str, ...] = tuple(m.name for m in _TABLE if m.contents)

# Structural factor G of F = G * flexural_strength * t^2 for thin-walled categories (see
# crush_force_n). An open cup or tube is the reference (1); curvature in two directions (bowls,
# vases, balls), rims, shoulders, seams and sealed ends stiffen a shell against a two-finger pinch.
# Names are matched case-insensitively by suffix, so ShapeNetSem's "WineBottle" is a bottle and
# "SodaCan" a can, but a "Candle" is not a can.
WALL_FACTORS: Mapping[str, float] = MappingProxyType(
    {
        "cup": 1.0,
        "mug": 1.0,
        "tube": 1.5,
        "bowl": 1.5,
        "vase": 2.0,
        "plate": 3.0,
        "jar": 4.0,
        "box": 4.0,
        "carton": 4.0,
        "bottle": 6.0,
        "jug": 6.0,
        "ball": 8.0,
        "can": 20.0,
    }
)
# Sealed containers (bottle, jar, can, box) full of liquid cannot collapse without stretching the
# wall, which multiplies their resistance by up to 1 + FILL_STIFFENING at fill fraction 1.
SEALED = ("bottle", "jug", "jar", "can", "box", "carton")
FILL_STIFFENING = 4.0


def get_material(name: str) -> Material:
    """The material called ``name``, or a ValueError listing the known names."""
    try:
        return MATERIALS[name]
    except KeyError:
        raise ValueError(f"unknown material {name!r}; known: {', '.join(MATERIALS)}") from None


def wall_category(category: str) -> str | None:
    """The WALL_FACTORS key a category name ends with (case-insensitive), or None."""
    lowered = category.strip().lower()
    # Longest keys first: "carton" must not be read as a shorter key it happens to end with.
    for key in sorted(WALL_FACTORS, key=len, reverse=True):
        if lowered.endswith(key):
            return key
    return None


def crush_force_n(
    material: str,
    category: str,
    wall_thickness_m: float | None = None,
    *,
    fill_fraction: float = 0.0,
    hollow: bool | None = None,
) -> float:
    """Largest safe two-finger squeeze force (N) before the object counts as crushed.

    A simple model, clipped to [CRUSH_MIN_N, CRUSH_MAX_N]:

    - thin-walled objects (``hollow``; by default a WALL_FACTORS category or any object given a
      wall thickness): a wall of thickness t pinched between two pads fails in bending,
      F = G * sigma_f * t^2 (the ring/plate bending load scales with sigma_f t^2; G is the
      structural factor of the category, 1 for an unknown one). Without a thickness, the
      material's typical container wall is used. Sealed containers filled with liquid are
      stiffened by (1 + FILL_STIFFENING * fill_fraction^2).
    - solid objects (``hollow=False``, or a category outside WALL_FACTORS without a thickness:
      block, book, tool, candle, ...): the pads crush the material, F = sigma_c * PAD_AREA_M2.

    Anchors: a paper cup (0.4 mm) gives ~6 N, an empty 0.3 mm PET bottle ~30 N (a full one more),
    a tinplate food can hundreds of N, a solid pine block ~400 N, a foam block ~15 N.
    """
    mat = get_material(material)
    if mat.contents:
        raise ValueError(f"material {material!r} is a container's contents, not a body material")
    if wall_thickness_m is not None and not (0 < wall_thickness_m < 1):
        raise ValueError(f"wall_thickness_m must be in (0, 1) m, got {wall_thickness_m!r}")
    if not 0.0 <= fill_fraction <= 1.0:
        raise ValueError(f"fill_fraction must be in [0, 1], got {fill_fraction!r}")
    key = wall_category(category)
    if hollow is None:
        hollow = key is not None or wall_thickness_m is not None
    if not hollow:
        force = mat.compressive_strength_pa * PAD_AREA_M2
    else:
        t = mat.typical_wall_m if wall_thickness_m is None else wall_thickness_m
        factor = WALL_FACTORS[key] if key is not None else 1.0
        if key in SEALED:
            factor *= 1.0 + FILL_STIFFENING * fill_fraction**2
        force = factor * mat.flexural_strength_pa * t**2
    return float(min(max(force, CRUSH_MIN_N), CRUSH_MAX_N))
