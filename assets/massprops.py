"""Mass, centre of mass and inertia of an object made of watertight solid parts.

Mass is never sampled: it is the sum over parts of (watertight volume x material density). Each
part's inertia about its own centre of mass comes from trimesh's exact polyhedral integrals and is
moved to the object's centre of mass with the parallel-axis theorem.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh


@dataclass(frozen=True)
class SolidPart:
    """A watertight mesh of one material. Containers' contents (water, ...) are parts too."""

    name: str
    mesh: trimesh.Trimesh
    material: str
    density_kg_m3: float


@dataclass(frozen=True)
class MassProperties:
    mass_kg: float
    com_m: np.ndarray  # (3,)
    inertia_kgm2: np.ndarray  # (3, 3) about com_m
    volume_m3: float
    part_volumes_m3: tuple[float, ...]
    part_masses_kg: tuple[float, ...]


def check_solid(mesh: trimesh.Trimesh, what: str) -> float:
    """Return the mesh volume, or raise a ValueError saying why it cannot carry mass."""
    if len(mesh.faces) < 4 or not np.all(np.isfinite(mesh.vertices)):
        raise ValueError(f"{what}: degenerate mesh ({len(mesh.faces)} faces)")
    if not mesh.is_watertight:
        raise ValueError(f"{what}: mesh is not watertight, its volume is undefined")
    volume = float(mesh.volume)
    if not np.isfinite(volume) or volume <= 0:
        raise ValueError(f"{what}: mesh volume is {volume:g} m^3 (inverted or degenerate)")
    return volume


def mass_properties(parts: list[SolidPart]) -> MassProperties:
    if not parts:
        raise ValueError("an object needs at least one solid part")
    masses, coms, inertias, volumes = [], [], [], []
    for part in parts:
        volume = check_solid(part.mesh, f"part {part.name!r}")
        if not (np.isfinite(part.density_kg_m3) and part.density_kg_m3 > 0):
            raise ValueError(
                f"part {part.name!r}: density {part.density_kg_m3!r} kg/m^3 is not positive"
            )
        props = part.mesh.mass_properties
        # trimesh integrates with unit density unless told otherwise; scale explicitly.
        masses.append(volume * part.density_kg_m3)
        coms.append(np.asarray(props["center_mass"], dtype=float))
        inertias.append(np.asarray(props["inertia"], dtype=float) / props["mass"] * masses[-1])
        volumes.append(volume)
    mass = float(sum(masses))
    com = np.asarray(sum(m * c for m, c in zip(masses, coms, strict=True))) / mass
    inertia = np.zeros((3, 3))
    for m, c, i_c in zip(masses, coms, inertias, strict=True):
        r = c - com
        # (r * r).sum(), not np.dot: a BLAS dot's last bits depend on the machine's kernel.
        inertia += i_c + m * ((r * r).sum() * np.eye(3) - np.outer(r, r))
    inertia = 0.5 * (inertia + inertia.T)
    return MassProperties(
        mass_kg=mass,
        com_m=com,
        inertia_kgm2=inertia,
        volume_m3=float(sum(volumes)),
        part_volumes_m3=tuple(volumes),
        part_masses_kg=tuple(masses),
    )


def check_inertia(inertia_kgm2: np.ndarray, what: str, rtol: float = 1e-9) -> np.ndarray:
    """Principal moments, after checking positive definiteness and the triangle inequality."""
    inertia = np.asarray(inertia_kgm2, dtype=float)
    if inertia.shape != (3, 3) or not np.allclose(inertia, inertia.T, rtol=1e-9, atol=1e-15):
        raise ValueError(f"{what}: inertia must be a symmetric 3x3 matrix")
    principal = np.linalg.eigvalsh(inertia)
    if principal[0] <= 0:
        raise ValueError(f"{what}: inertia is not positive definite (principal {principal})")
    a, b, c = principal
    if a + b < c * (1 - rtol):
        raise ValueError(f"{what}: principal moments {principal} violate the triangle inequality")
    return principal
