"""Convex decomposition of imported meshes with CoACD, cached on disk, with a hull fallback.

CoACD is native code that can hang or crash on bad input, so it never runs in the caller's
process: each call starts ``python -m masslift.assets.decompose IN OUT`` with a timeout, and the
mesh and the pieces travel through ``.npz`` files. (trimesh is imported lazily so that this child,
which needs only numpy and coacd, starts quickly.) When CoACD fails, times out or returns no
usable piece, the mesh's convex hull is used instead and the reason is recorded.

Results are cached under ``cache_dir`` keyed by SHA-256 of the mesh arrays, the CoACD parameters
and the CoACD version; only CoACD successes are cached (a fallback is cheap to redo, and a
timeout depends on the machine, not on the input).
"""

from __future__ import annotations

import io
import json
import math
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from importlib.metadata import version
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from masslift.fileio import atomic_write_bytes, sha256_bytes

if TYPE_CHECKING:
    import trimesh

DEFAULT_CACHE_DIR = Path("~/.cache/masslift/coacd").expanduser()
PREPROCESS_MODES = ("auto", "on", "off")
APPROXIMATION_MODES = ("ch", "box")
# Pieces smaller than this share of the total hull volume are CoACD debris; MuJoCo would also
# reject near-zero-volume meshes.
MIN_PIECE_VOLUME_FRACTION = 1e-6
CACHE_FORMAT = "masslift-coacd-cache-v1"


@dataclass(frozen=True)
class CoacdParams:
    """The arguments of ``coacd.run_coacd`` (same names, same defaults, validated)."""

    threshold: float = 0.05  # concavity threshold; smaller gives more, tighter pieces
    max_convex_hull: int = -1  # -1: no limit
    preprocess_mode: str = "auto"  # manifold remeshing: "auto" (if needed), "on", "off"
    preprocess_resolution: int = 50
    resolution: int = 2000  # surface samples per cut evaluation
    mcts_nodes: int = 20
    mcts_iterations: int = 150
    mcts_max_depth: int = 3
    pca: bool = False
    merge: bool = True
    decimate: bool = False
    max_ch_vertex: int = 256
    extrude: bool = False
    extrude_margin: float = 0.01
    apx_mode: str = "ch"
    seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.threshold) and 0.01 <= self.threshold <= 1.0):
            raise ValueError(f"CoACD threshold must be in [0.01, 1], got {self.threshold!r}")
        if self.max_convex_hull != -1 and self.max_convex_hull < 1:
            raise ValueError(
                f"CoACD max_convex_hull must be -1 (no limit) or >= 1, got {self.max_convex_hull}"
            )
        if self.preprocess_mode not in PREPROCESS_MODES:
            raise ValueError(
                f"CoACD preprocess_mode {self.preprocess_mode!r} not in {PREPROCESS_MODES}"
            )
        if self.apx_mode not in APPROXIMATION_MODES:
            raise ValueError(f"CoACD apx_mode {self.apx_mode!r} not in {APPROXIMATION_MODES}")
        for name in (
            "preprocess_resolution",
            "resolution",
            "mcts_nodes",
            "mcts_iterations",
            "mcts_max_depth",
            "max_ch_vertex",
        ):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"CoACD {name} must be a positive integer, got {value!r}")
        if not (math.isfinite(self.extrude_margin) and self.extrude_margin >= 0):
            raise ValueError(f"CoACD extrude_margin must be >= 0, got {self.extrude_margin!r}")
        if not (isinstance(self.seed, int) and 0 <= self.seed < 2**32):
            raise ValueError(f"CoACD seed must be an integer in [0, 2^32), got {self.seed!r}")


@dataclass(frozen=True)
class DecomposeConfig:
    """CoACD parameters plus how to run it: per-mesh timeout and cache location."""

    coacd: CoacdParams = field(default_factory=CoacdParams)
    timeout_s: float = 300.0
    cache_dir: Path | None = DEFAULT_CACHE_DIR  # None: no cache

    def __post_init__(self) -> None:
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise ValueError(f"CoACD timeout_s must be positive, got {self.timeout_s!r}")


@dataclass(frozen=True)
class Decomposition:
    """Convex collision pieces of one mesh and how they were obtained."""

    hulls: tuple[trimesh.Trimesh, ...]
    method: str  # "coacd" or "convex-hull-fallback" (ObjectAsset.decomposition values)
    reason: str | None  # why the fallback was used; None for CoACD results
    seconds: float  # time spent here (near zero on a cache hit)
    cached: bool
    cache_key: str

    def provenance(self) -> dict:
        # No timing or cache-hit flag: an object's files must not depend on the cache state.
        return {
            "method": self.method,
            "fallback_reason": self.reason,
            "pieces": len(self.hulls),
            "cache_key": self.cache_key,
        }


class DecompositionError(RuntimeError):
    """CoACD failed (crash, timeout, bad output); the message says how."""


# (vertices (V, 3) float64, faces (F, 3) int64, params, timeout_s) -> pieces [(v, f), ...]
Runner = Callable[[np.ndarray, np.ndarray, CoacdParams, float], list[tuple[np.ndarray, np.ndarray]]]


def cache_key(vertices: np.ndarray, faces: np.ndarray, params: CoacdParams) -> str:
    """SHA-256 over the mesh arrays (fixed dtypes), the parameters and the CoACD version."""
    v = np.ascontiguousarray(vertices, dtype="<f8")
    f = np.ascontiguousarray(faces, dtype="<i8")
    header = json.dumps(
        {
            "format": CACHE_FORMAT,
            "coacd": version("coacd"),
            "params": asdict(params),
            "shapes": [list(v.shape), list(f.shape)],
        },
        sort_keys=True,
    ).encode()
    return sha256_bytes(header + b"\0" + v.tobytes() + f.tobytes())


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, allow_pickle=False, **arrays)  # numeric arrays only
    return buf.getvalue()


def _pack_pieces(pieces: Sequence[tuple[np.ndarray, np.ndarray]]) -> dict[str, np.ndarray]:
    out = {"count": np.array(len(pieces))}
    for i, (v, f) in enumerate(pieces):
        out[f"v{i}"] = np.asarray(v, dtype=np.float64)
        out[f"f{i}"] = np.asarray(f, dtype=np.int64)
    return out


def _unpack_pieces(data) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(data[f"v{i}"], data[f"f{i}"]) for i in range(int(data["count"]))]


def _worker_command() -> list[str]:
    return [sys.executable, "-m", "masslift.assets.decompose"]


def run_coacd_subprocess(
    vertices: np.ndarray, faces: np.ndarray, params: CoacdParams, timeout_s: float
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Run CoACD in a child process; raise DecompositionError on crash, timeout or bad output."""
    with tempfile.TemporaryDirectory(prefix="masslift-coacd-") as tmp:
        src, dst = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        src.write_bytes(
            _npz_bytes(
                {
                    "vertices": np.asarray(vertices, dtype=np.float64),
                    "faces": np.asarray(faces, dtype=np.int64),
                    "params": np.array(json.dumps(asdict(params))),
                }
            )
        )
        try:
            proc = subprocess.run(
                [*_worker_command(), str(src), str(dst)],
                capture_output=True,
                text=True,
                timeout=timeout_s,
            )
        except subprocess.TimeoutExpired:
            raise DecompositionError(f"CoACD timed out after {timeout_s:g} s") from None
        if proc.returncode != 0:
            tail = (proc.stderr or "").strip().splitlines()[-3:]
            how = (
                f"killed by signal {-proc.returncode}"
                if proc.returncode < 0
                else f"exit code {proc.returncode}"
            )
            detail = f": {' | '.join(tail)}" if tail else ""
            raise DecompositionError(f"CoACD process failed ({how}){detail}")
        try:
            with np.load(dst) as data:
                return _unpack_pieces(data)
        except (OSError, ValueError, KeyError) as e:
            raise DecompositionError(f"CoACD process wrote no readable result ({e})") from None


def _clean_pieces(
    pieces: Sequence[tuple[np.ndarray, np.ndarray]], rehull: bool = True
) -> list[trimesh.Trimesh]:
    """Closed convex pieces with volume; ``rehull=False`` for pieces cleaned before (cache)."""
    import trimesh  # not at module level: the CoACD child process must start fast

    hulls = []
    for v, f in pieces:
        v = np.asarray(v, dtype=np.float64)
        if len(v) < 4 or not np.all(np.isfinite(v)):
            continue
        try:
            # Re-hulling guarantees closed, outward-wound, convex pieces whatever CoACD returned;
            # trimesh divides by the volume of flat input while orienting it, hence errstate.
            with np.errstate(invalid="ignore", divide="ignore"):
                hull = trimesh.Trimesh(v, np.asarray(f, dtype=np.int64), process=rehull)
                hull = hull.convex_hull if rehull else hull
        except Exception:  # qhull rejects flat or degenerate point sets
            continue
        if _volume(hull) > 0:
            hulls.append(hull)
    total = sum(h.volume for h in hulls)
    return [h for h in hulls if h.volume >= MIN_PIECE_VOLUME_FRACTION * total]


def _volume(mesh: trimesh.Trimesh) -> float:
    """Enclosed volume, 0 for open or flat meshes (trimesh divides by it, hence errstate)."""
    if not mesh.is_watertight:
        return 0.0
    with np.errstate(invalid="ignore", divide="ignore"):
        volume = float(mesh.volume)
    return volume if np.isfinite(volume) else 0.0


def convex_hull_fallback(mesh: trimesh.Trimesh, what: str) -> trimesh.Trimesh:
    """The mesh's convex hull, or a ValueError when the mesh is flat or degenerate."""
    try:
        with np.errstate(invalid="ignore", divide="ignore"):
            hull = mesh.convex_hull
    except Exception as e:
        raise ValueError(f"{what}: cannot build a convex hull (degenerate mesh: {e})") from None
    if not _volume(hull) > 0:
        raise ValueError(f"{what}: convex hull has zero volume (flat or degenerate mesh)")
    return hull


def decompose(
    mesh: trimesh.Trimesh,
    config: DecomposeConfig,
    what: str = "mesh",
    *,
    runner: Runner = run_coacd_subprocess,
) -> Decomposition:
    """Convex pieces of ``mesh`` (its frame): cached CoACD, else the convex hull with a reason."""
    start = time.perf_counter()
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    key = cache_key(vertices, faces, config.coacd)
    cache_file = (
        None if config.cache_dir is None else Path(config.cache_dir) / key[:2] / f"{key}.npz"
    )
    if cache_file is not None and cache_file.is_file():
        try:
            with np.load(cache_file) as data:
                hulls = _clean_pieces(_unpack_pieces(data), rehull=False)
        except (OSError, ValueError, KeyError):
            hulls = []  # unreadable cache entry: recompute and overwrite it
        if hulls:
            return Decomposition(
                tuple(hulls), "coacd", None, time.perf_counter() - start, True, key
            )
    reason = None
    try:
        pieces = runner(vertices, faces, config.coacd, config.timeout_s)
        hulls = _clean_pieces(pieces)
        if not hulls:
            reason = f"CoACD returned no usable convex piece ({len(pieces)} raw pieces)"
    except DecompositionError as e:
        reason = str(e)
    if reason is None:
        if cache_file is not None:
            atomic_write_bytes(
                cache_file, _npz_bytes(_pack_pieces([(h.vertices, h.faces) for h in hulls]))
            )
        return Decomposition(tuple(hulls), "coacd", None, time.perf_counter() - start, False, key)
    hull = convex_hull_fallback(mesh, what)
    return Decomposition(
        (hull,), "convex-hull-fallback", reason, time.perf_counter() - start, False, key
    )


def _main(argv: list[str]) -> int:
    """Child-process entry: read mesh + params from argv[0], write pieces to argv[1]."""
    import coacd

    src, dst = argv
    with np.load(src) as data:
        vertices, faces = data["vertices"], data["faces"]
        params = CoacdParams(**json.loads(str(data["params"])))
    coacd.set_log_level("error")
    pieces = coacd.run_coacd(coacd.Mesh(vertices, faces.astype(np.int32)), **asdict(params))
    atomic_write_bytes(dst, _npz_bytes(_pack_pieces(pieces)))
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
