"""``masslift assets build``, ``masslift assets export`` and ``masslift bench assets``.

Only argparse is imported at module level (``masslift --help`` stays fast); handlers import the
builders.
"""

from __future__ import annotations

import sys
from pathlib import Path


def register(subparsers) -> None:
    """Add ``masslift assets build``."""
    assets = subparsers.add_parser("assets", help="build object libraries (procedural, imports)")
    sub = assets.add_subparsers(dest="assets_command", metavar="ACTION", required=True)
    p = sub.add_parser(
        "build",
        help="build one folder per object, in parallel, reusing earlier results",
        description="Build an object library: one folder per object (object.xml, meshes, hulls, "
        "object.json), plus index.csv, library.json and build_report.json in --out. Re-running "
        "with the same arguments reuses finished objects.",
    )
    p.add_argument("--source", choices=("procedural", "shapenetsem", "folder"), required=True)
    p.add_argument("--out", type=Path, required=True, help="library folder")
    p.add_argument("--workers", type=int, default=0, help="parallel workers (0: all cores)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    g = p.add_argument_group("procedural")
    g.add_argument("--count", type=int, help="number of objects")
    g.add_argument("--seed", type=int, default=0, help="library seed")
    g.add_argument("--category", help="only this procedural category")
    g.add_argument(
        "--preset",
        default="default",
        help="category mix: default (15 household categories), hard (flat objects, tools with "
        "heavy heads, produce and eggs, full paper cups) or household (hard plus ripe soft fruit "
        "and full 1-4 kg jugs); masslift.assets.procedural.PRESETS",
    )
    g = p.add_argument_group("shapenetsem")
    g.add_argument("--root", type=Path, help="ShapeNetSem folder (models-OBJ/models/<hash>.obj)")
    g.add_argument("--metadata", type=Path, help="metadata.csv (default: ROOT/metadata.csv)")
    g.add_argument("--categories", help="comma-separated category filter, e.g. Bottle,Book")
    g.add_argument(
        "--min-mass-kg",
        type=float,
        default=0.005,
        help="lightest object kept (procedural: designs are redrawn; e.g. 0.02 with "
        "--max-mass-kg 1.2 for household masses)",
    )
    g.add_argument("--max-mass-kg", type=float, default=5.0, help="heaviest object kept")
    g.add_argument("--limit", type=int, help="import at most this many rows")
    g = p.add_argument_group("folder")
    g.add_argument("--csv", type=Path, help="CSV of name,mesh,mass_kg[,unit,up,category,material]")
    g = p.add_argument_group("imports (shapenetsem, folder)")
    g.add_argument(
        "--open-meshes",
        choices=("hulls", "reject"),
        help="non-watertight meshes: spread the mass over the convex pieces, or skip them "
        "(default: hulls for shapenetsem, reject for folder)",
    )
    g.add_argument(
        "--cache", type=Path, help="CoACD cache folder (default ~/.cache/masslift/coacd)"
    )
    g.add_argument("--coacd-timeout-s", type=float, default=300.0)
    g.add_argument("--coacd-threshold", type=float, default=0.05)
    g.add_argument("--coacd-max-hulls", type=int, default=-1, help="-1: no limit")
    g.add_argument("--coacd-resolution", type=int, default=2000)
    g.add_argument("--coacd-preprocess", choices=("auto", "on", "off"), default="auto")
    g.add_argument("--coacd-preprocess-resolution", type=int, default=50)
    g.add_argument("--coacd-mcts-iterations", type=int, default=150)
    g.add_argument("--coacd-mcts-nodes", type=int, default=20)
    g.add_argument("--coacd-mcts-depth", type=int, default=3)
    g.add_argument("--coacd-seed", type=int, default=0)
    p.set_defaults(func=_build)

    p = sub.add_parser(
        "export",
        help="a library as OBJ meshes plus masses.csv, for the folder importer",
        description="Write each object's visual meshes, merged, as OUT/<id>.obj and its mass, "
        "labels, crush force and friction as a row of OUT/masses.csv; `assets build --source "
        "folder --csv OUT/masses.csv` imports them again under the same ids.",
    )
    p.add_argument("--objects", type=Path, required=True, help="object library folder")
    p.add_argument("--out", type=Path, required=True, help="folder for the meshes and masses.csv")
    p.add_argument("--categories", nargs="*", help="only these categories (default: all)")
    p.set_defaults(func=_export)


def register_bench(bench_subparsers) -> None:
    """Add ``masslift bench assets``."""
    p = bench_subparsers.add_parser(
        "assets",
        help="seconds per object: procedural build, cached rebuild, CoACD on a non-convex mesh",
    )
    p.add_argument("--count", type=int, default=20, help="procedural objects to build")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, help="write the figures as JSON here")
    p.set_defaults(func=_bench)


def _settings(args):
    from masslift.assets.decompose import DEFAULT_CACHE_DIR, CoacdParams, DecomposeConfig
    from masslift.assets.mesh_import import ImportSettings

    coacd = CoacdParams(
        threshold=args.coacd_threshold,
        max_convex_hull=args.coacd_max_hulls,
        preprocess_mode=args.coacd_preprocess,
        preprocess_resolution=args.coacd_preprocess_resolution,
        resolution=args.coacd_resolution,
        mcts_nodes=args.coacd_mcts_nodes,
        mcts_iterations=args.coacd_mcts_iterations,
        mcts_max_depth=args.coacd_mcts_depth,
        seed=args.coacd_seed,
    )
    return ImportSettings(
        decompose=DecomposeConfig(
            coacd=coacd, timeout_s=args.coacd_timeout_s, cache_dir=args.cache or DEFAULT_CACHE_DIR
        ),
        open_meshes=args.open_meshes,
    )


def _require(args, source: str, *names: str) -> None:
    missing = [f"--{n.replace('_', '-')}" for n in names if getattr(args, n) is None]
    if missing:
        raise ValueError(f"--source {source} needs {' and '.join(missing)}")


def plan_jobs(args) -> tuple[list, dict]:
    """The jobs and the scan report for the chosen --source."""
    from masslift.assets.build import ImportJob, ProceduralJob

    if args.source == "procedural":
        _require(args, "procedural", "count")
        if args.count < 1:
            raise ValueError(f"--count must be >= 1, got {args.count}")
        from masslift.assets.procedural import MASS_RANGE_KG, PRESETS

        if args.preset not in PRESETS:
            raise ValueError(f"--preset {args.preset!r}: choose from {', '.join(PRESETS)}")
        masses: tuple[float, float] | None = (args.min_mass_kg, args.max_mass_kg)
        masses = None if masses == MASS_RANGE_KG else masses  # default: the job key of no range
        jobs = [
            ProceduralJob(i, args.seed, args.category, args.preset, masses)
            for i in range(args.count)
        ]
        report = {"source": "procedural", "count": args.count, "seed": args.seed}
        return jobs, report | {"preset": args.preset, "mass_range_kg": masses}
    if args.source == "shapenetsem":
        from masslift.assets.shapenetsem import ShapeNetSemFilter, scan_shapenetsem

        _require(args, "shapenetsem", "root")
        cats = tuple(c.strip() for c in (args.categories or "").split(",") if c.strip())
        filt = ShapeNetSemFilter(cats, (args.min_mass_kg, args.max_mass_kg), args.limit)
        items, report = scan_shapenetsem(args.root, args.metadata, filt)
    else:
        from masslift.assets.folder_import import scan_folder

        _require(args, "folder", "csv")
        items, report = scan_folder(args.csv)
    return [ImportJob(item) for item in items], report


def format_summary(report: dict) -> str:
    """The printed end-of-build summary: counts, skipped items, per-category table."""
    lines = [
        f"{report['jobs']} jobs: {report['built']} built, {report['reused']} reused, "
        f"{report['failed']} skipped in {report['seconds']:.1f} s -> {report['out']}"
    ]
    scan = report.get("scan", {})
    if scan.get("dropped"):
        lines.append(
            f"input rows: {scan.get('rows_total')} total, {scan.get('kept')} kept; dropped:"
        )
        lines += [f"  {n:6d}  {reason}" for reason, n in scan["dropped"].items()]
    rows = scan.get("skipped_rows", [])
    lines += [f"skipped line {r['line']} ({r['name'] or '?'}): {r['reason']}" for r in rows[:20]]
    failed = report["failed_items"]
    lines += [f"skipped {item['job']}: {item['reason']}" for item in failed[:20]]
    if len(rows) > 20 or len(failed) > 20:
        lines.append(f"(all skipped rows and objects: {report['out']}/build_report.json)")
    if report["categories"]:
        lines.append(
            f"{'category':<20} {'n':>4}  {'mass_kg min/median/max':>26}  "
            f"{'longest side_m min/median/max':>30}"
        )
        for cat, row in report["categories"].items():
            m, s = row["mass_kg"], row["longest_side_m"]
            lines.append(
                f"{cat[:20]:<20} {row['count']:>4}  {m[0]:8.3f} {m[1]:8.3f} {m[2]:8.3f}  "
                f"{s[0]:9.3f} {s[1]:9.3f} {s[2]:9.3f}"
            )
    return "\n".join(lines)


def _build(args) -> int:
    from masslift.assets.build import BuildConfig, build_library

    settings = _settings(args)
    jobs, scan = plan_jobs(args)
    config = BuildConfig(args.out, settings, args.workers, progress=not args.no_progress)
    report = build_library(jobs, config, scan)
    print(format_summary(report))
    return 0 if report["built"] + report["reused"] > 0 or not jobs else 1


def _export(args) -> int:
    from masslift.assets.export import export_library

    report = export_library(args.objects, args.out, args.categories)
    print(f"exported {report['exported']} objects to {args.out}/ (masses.csv), "
          f"skipped {len(report['skipped'])}")  # fmt: skip
    for s in report["skipped"]:
        print(f"  skipped {s['id']}: {s['reason']}", file=sys.stderr)
    return 0


def mug_mesh():
    """A watertight, non-convex mug (cup with a bottom and a handle), 728 triangles."""
    import numpy as np
    import trimesh

    outer = trimesh.creation.cylinder(radius=0.04, height=0.1, sections=32)
    inner = trimesh.creation.cylinder(radius=0.035, height=0.1, sections=32)
    inner.apply_translation((0, 0, 0.006))
    cup = trimesh.boolean.difference([outer, inner], engine="manifold")
    handle = trimesh.creation.torus(
        major_radius=0.025, minor_radius=0.006, major_sections=24, minor_sections=8
    )
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (1, 0, 0)))
    handle.apply_translation((0.045, 0, 0))
    return trimesh.boolean.union([cup, handle], engine="manifold")


def run_bench(count: int, seed: int, coacd=None) -> dict:
    """Procedural build (1 worker), its cached rebuild, and CoACD on a mug.

    ``coacd`` (CoacdParams) defaults to CoACD's default parameters, which the command reports.
    """
    import tempfile
    import time

    from masslift.assets.build import BuildConfig, ProceduralJob, build_library
    from masslift.assets.decompose import CoacdParams, DecomposeConfig, decompose

    if count < 1:
        raise ValueError(f"--count must be >= 1, got {count}")
    result: dict = {"count": count, "seed": seed}
    with tempfile.TemporaryDirectory(prefix="masslift-bench-assets-") as tmp:
        jobs = [ProceduralJob(i, seed) for i in range(count)]
        config = BuildConfig(Path(tmp) / "lib", workers=1, progress=False)
        t0 = time.perf_counter()
        first = build_library(jobs, config)
        t1 = time.perf_counter()
        second = build_library(jobs, config)
        t2 = time.perf_counter()
        if first["failed"] or second["reused"] != count:
            raise RuntimeError(
                f"bench build went wrong: {first['failed']} failed, {second['reused']} reused "
                f"of {count}: {first['failed_items'][:3]}"
            )
        result["procedural_s_per_object"] = (t1 - t0) / count
        result["procedural_total_s"] = t1 - t0
        result["rebuild_total_s"] = t2 - t1
        result["rebuild_speedup"] = (t1 - t0) / (t2 - t1)
        mug = mug_mesh()
        cfg = DecomposeConfig(coacd or CoacdParams(), cache_dir=Path(tmp) / "coacd")
        t0 = time.perf_counter()
        dec = decompose(mug, cfg, "bench mug")
        t1 = time.perf_counter()
        cached = decompose(mug, cfg, "bench mug")
        t2 = time.perf_counter()
        if dec.method != "coacd" or not cached.cached:
            raise RuntimeError(f"CoACD bench fell back to the convex hull: {dec.reason}")
        result["coacd_mesh_faces"] = int(len(mug.faces))
        result["coacd_s_per_mesh"] = t1 - t0
        result["coacd_pieces"] = len(dec.hulls)
        result["coacd_cached_s"] = t2 - t1
    return result


def format_bench(r: dict) -> str:
    """The bench figures as a two-column table."""
    rows = [
        ("procedural build, 1 worker (s/object)", f"{r['procedural_s_per_object']:.3f}"),
        (f"procedural build, {r['count']} objects (s)", f"{r['procedural_total_s']:.2f}"),
        ("cached rebuild, same arguments (s)", f"{r['rebuild_total_s']:.3f}"),
        ("cached rebuild speedup (x)", f"{r['rebuild_speedup']:.1f}"),
        (
            f"CoACD default params, mug {r['coacd_mesh_faces']} tris (s)",
            f"{r['coacd_s_per_mesh']:.2f}",
        ),
        ("CoACD pieces", f"{r['coacd_pieces']}"),
        ("CoACD cache hit (s)", f"{r['coacd_cached_s']:.3f}"),
    ]
    return "\n".join(f"{label:<46} {value:>10}" for label, value in [("figure", "value"), *rows])


def _bench(args) -> int:
    from masslift.fileio import atomic_write_json

    result = run_bench(args.count, args.seed)
    print(format_bench(result))
    if args.out:
        atomic_write_json(args.out, result)
        print(f"wrote {args.out}", file=sys.stderr)
    return 0
