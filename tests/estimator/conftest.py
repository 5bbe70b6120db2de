"""A small synthetic RGB-D dataset following the datagen contract, rendered by exact ray casting.

Boxes and cylinders of known size and material (density and colour), seen by a scaled-down
Kinect from 2.1 x their bounding-box diagonal, so estimator tests need no renderer. Mass is a
function of what the views show (size from depth, material from colour), so a model can learn it.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch
from torch.utils.data import Dataset

# Material -> (density kg/m^3, base colour).
MATERIALS = {
    "foam": (60.0, (230, 210, 60)),
    "wood": (600.0, (150, 95, 45)),
    "plastic": (1100.0, (40, 90, 210)),
    "steel": (7800.0, (150, 155, 165)),
}
VIEWS = ("turntable_000", "turntable_090", "turntable_180", "turntable_270", "top")


def look_at(eye: np.ndarray) -> np.ndarray:
    """Camera pose in the object frame (OpenCV axes) for a camera at ``eye`` looking at the origin."""
    z = -eye / np.linalg.norm(eye)
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.99 else np.array([0.0, 1.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T


def ray_cast(shape: str, size: np.ndarray, origin: np.ndarray, dirs: np.ndarray):
    """Nearest hit distance along ``dirs (P, 3)`` (inf if none) and the surface normal there."""
    p = dirs.shape[0]
    t_best = np.full(p, np.inf)
    normal = np.zeros((p, 3))
    with np.errstate(divide="ignore", invalid="ignore"):
        if shape == "box":
            half = size / 2
            t0 = (-half - origin) / dirs
            t1 = (half - origin) / dirs
            t_near = np.minimum(t0, t1)
            t_enter = t_near.max(axis=1)
            t_exit = np.maximum(t0, t1).min(axis=1)
            hit = (t_enter <= t_exit) & (t_enter > 0)
            t_best[hit] = t_enter[hit]
            axis = t_near.argmax(axis=1)
            normal[np.arange(p), axis] = -np.sign(dirs[np.arange(p), axis])
        else:  # cylinder along z: size = (2r, 2r, height)
            r, hz = size[0] / 2, size[2] / 2
            a = dirs[:, 0] ** 2 + dirs[:, 1] ** 2
            b = 2 * (origin[0] * dirs[:, 0] + origin[1] * dirs[:, 1])
            c = origin[0] ** 2 + origin[1] ** 2 - r**2
            disc = b**2 - 4 * a * c
            t_side = (-b - np.sqrt(np.where(disc > 0, disc, 0))) / (2 * a)
            z_side = origin[2] + t_side * dirs[:, 2]
            side = (disc > 0) & (t_side > 0) & (np.abs(z_side) <= hz)
            t_best[side] = t_side[side]
            pts = origin + t_side[:, None] * dirs
            normal[side] = np.stack([pts[side, 0], pts[side, 1], np.zeros(side.sum())], 1) / r
            for zc in (hz, -hz):
                t_cap = (zc - origin[2]) / dirs[:, 2]
                pc = origin + t_cap[:, None] * dirs
                cap = (t_cap > 0) & (pc[:, 0] ** 2 + pc[:, 1] ** 2 <= r**2) & (t_cap < t_best)
                t_best[cap] = t_cap[cap]
                normal[cap] = [0.0, 0.0, np.sign(zc)]
    return t_best, normal


def sample_surface(shape: str, size: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points uniform on the surface, object frame."""
    if shape == "box":
        half = size / 2
        areas = np.array([size[1] * size[2], size[0] * size[2], size[0] * size[1]] * 2)
        faces = rng.choice(6, size=n, p=areas / areas.sum())
        pts = rng.uniform(-half, half, size=(n, 3))
        axis, sign = faces % 3, np.where(faces < 3, 1.0, -1.0)
        pts[np.arange(n), axis] = sign * half[axis]
        return pts
    r, hz = size[0] / 2, size[2] / 2
    side, cap = 2 * np.pi * r * 2 * hz, np.pi * r**2
    kind = rng.choice(3, size=n, p=np.array([side, cap, cap]) / (side + 2 * cap))
    phi = rng.uniform(0, 2 * np.pi, n)
    rad = np.where(kind == 0, r, r * np.sqrt(rng.uniform(0, 1, n)))
    z = np.where(kind == 0, rng.uniform(-hz, hz, n), np.where(kind == 1, hz, -hz))
    return np.stack([rad * np.cos(phi), rad * np.sin(phi), z], axis=1)


def render_view(shape, size, colour, T_obj_cam, K, h, w):
    """rgb, depth_m, mask of one view."""
    v, u = np.mgrid[0:h, 0:w]
    d_cam = np.stack(
        [(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones((h, w))], -1
    ).reshape(-1, 3)
    R, eye = T_obj_cam[:3, :3], T_obj_cam[:3, 3]
    t, normal = ray_cast(shape, size, eye, d_cam @ R.T)
    mask = np.isfinite(t)
    depth = np.where(mask, t, 0.0).reshape(h, w).astype(np.float32)  # t is planar depth (d_z = 1)
    dirs = d_cam @ R.T
    shade = np.clip(-(normal * dirs / np.linalg.norm(dirs, axis=1, keepdims=True)).sum(1), 0, 1)
    rgb = np.full((h * w, 3), 255.0)
    rgb[mask] = np.asarray(colour) * (0.45 + 0.55 * shade[mask, None])
    return rgb.reshape(h, w, 3).round().astype(np.uint8), depth, mask.reshape(h, w)


class SyntheticRGBD(Dataset):
    """Views of random boxes and cylinders; ``ds[i]`` follows the datagen contract."""

    def __init__(
        self, n_objects=8, views=VIEWS, split="all", seed=0, hw=(48, 64), test_fraction=0.25
    ):
        rng = np.random.default_rng(seed)
        h, w = hw
        scale = w / 640.0
        self.K = np.array([[588.0 * scale, 0, w / 2], [0, 588.0 * scale, h / 2], [0, 0, 1]])
        self.split = split
        rows, self.items = [], []
        n_test = max(1, int(round(test_fraction * n_objects)))
        for i in range(n_objects):
            shape = ("box", "cylinder")[i % 2]
            material = list(MATERIALS)[(i // 2) % len(MATERIALS)]
            density, colour = MATERIALS[material]
            if shape == "box":
                size = rng.uniform(0.05, 0.3, 3)
                volume = float(np.prod(size))
            else:
                d, height = rng.uniform(0.05, 0.2), rng.uniform(0.05, 0.3)
                size = np.array([d, d, height])
                volume = float(np.pi * (d / 2) ** 2 * height)
            obj_split = "test" if i >= n_objects - n_test else "train"
            oid = f"obj{i:03d}"
            rows.append(
                dict(
                    object_id=oid,
                    category=shape,
                    material=material,
                    mass_kg=density * volume,
                    dim_x_m=size[0],
                    dim_y_m=size[1],
                    dim_z_m=size[2],
                    volume_m3=volume,
                    split=obj_split,
                )
            )
            if split != "all" and obj_split != split:
                continue
            surface = sample_surface(shape, size, 2048, rng).astype(np.float32)
            dist = 2.1 * float(np.linalg.norm(size))
            for view in views:
                if view == "top":
                    eye = np.array([0.0, 0.0, dist])
                else:
                    az, el = np.deg2rad(float(view.split("_")[1]) + 20.0), np.deg2rad(30.0)
                    eye = dist * np.array(
                        [np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]
                    )
                T = look_at(eye)
                rgb, depth, mask = render_view(shape, size, colour, T, self.K, h, w)
                self.items.append(
                    dict(
                        rgb=rgb,
                        depth_m=depth,
                        mask=mask,
                        K=self.K.copy(),
                        T_obj_cam=T,
                        surface_points_m=surface,
                        mass_kg=density * volume,
                        dims_m=size.copy(),
                        bbox_diag_m=float(np.linalg.norm(size)),
                        volume_m3=volume,
                        category=shape,
                        material=material,
                        object_id=oid,
                        view=view,
                    )
                )
        self.objects = pd.DataFrame(rows)

    def __len__(self):
        return len(self.items)

    def __getitem__(self, index):
        item = self.items[index]
        return {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in item.items()}


@pytest.fixture(autouse=True)
def _one_thread():
    # One thread: on a shared 2-core machine, two OpenMP threads that wait for each other make
    # DenseNet's thousands of small ops ~10x slower than one thread.
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(scope="session")
def synthetic():
    """Factory for synthetic datasets (cached per argument set)."""
    cache = {}

    def make(**kwargs):
        key = tuple(sorted(kwargs.items()))
        if key not in cache:
            cache[key] = SyntheticRGBD(**kwargs)
        return cache[key]

    return make


# Four primitives (3 train objects, 1 test object) x 6 canonical views, rendered by datagen.
DATAGEN_OBJECTS = (
    ("box_a", "box", (0.12, 0.08, 0.2), 700.0),
    ("cyl_a", "cylinder", (0.04, 0.15), 1200.0),
    ("box_b", "box", (0.05, 0.05, 0.1), 300.0),
    ("cyl_b", "cylinder", (0.06, 0.1), 2500.0),
)


@pytest.fixture(scope="session")
def datagen_dataset(tmp_path_factory):
    """A real (tiny) dataset written by ``masslift datagen``; tests only read it."""
    from masslift.assets.primitives import write_primitive
    from masslift.datagen.generate import DatagenConfig
    from masslift.datagen.run import RunOptions, generate_dataset

    root = tmp_path_factory.mktemp("datagen_dataset")
    for object_id, shape, size, density in DATAGEN_OBJECTS:
        write_primitive(root / "objects" / object_id, shape, size, density)
    config = DatagenConfig(view_set="canonical", test_fraction=0.25)
    generate_dataset(root / "objects", root / "data", config, RunOptions(workers=1, progress=False))
    return root / "data"
