"""``masslift datagen`` (render a dataset) and ``masslift bench datagen`` (rendering speed).

Only argparse is imported at module level so that ``masslift --help`` stays fast.
"""

from __future__ import annotations

import json
from pathlib import Path

# The DatagenConfig fields the command sets, under their names in argparse's namespace.
_CONFIG_ARGS = "view_set distance_mode distance_factor scene noise seed test_fraction".split()


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "datagen",
        help="render RGB-D views of an object library into a dataset (simulated Kinect)",
        description="Render every object of --objects (folders with object.json + object.xml) "
        "with the simulated Kinect and write DATA/objects/<id>/ (RGB, 16-bit depth in mm, "
        "float depth, mask, cameras), DATA/manifest.parquet, DATA/split.json and "
        "DATA/report.json. By default, for training sets that transfer to a real camera, "
        "the views are domain-randomised (the number, direction, colour temperature and "
        "intensity of the lights; object colours and textures jittered within their "
        "material; a few cm and degrees of camera pose jitter: the ranges are "
        "RandomizeConfig's in datagen/randomize.py, every draw is recorded in cameras.json) "
        "and the depth has Kinect v1 noise; --no-randomize --noise none renders the paper's "
        "clean views. A --seed gives the same bytes with any number of workers. Rerunning "
        "resumes: finished objects are skipped.",
    )
    p.add_argument("--objects", type=Path, required=True, help="object library folder")
    p.add_argument("--out", type=Path, required=True, help="dataset folder")
    p.add_argument(
        "--views",
        dest="view_set",
        choices=("paper", "turntable", "canonical"),
        default="paper",
        help="paper: 8 turntable views at 30 deg elevation + 6 canonical views (default)",
    )
    p.add_argument(
        "--distance",
        dest="distance_mode",
        choices=("bbox_diag", "max_dim"),
        default="bbox_diag",
        help="camera distance = factor x bounding-box diagonal (the paper, default) or x the "
        "largest dimension (the paper's published code)",
    )
    p.add_argument("--distance-factor", type=float, default=2.1)
    p.add_argument(
        "--scene",
        choices=("object", "tabletop"),
        default="object",
        help="object alone on white (default) or standing on the table, seen by the robot's "
        "own Kinect rig (the camera the envs render), swung about the object in 5 turns of the "
        "full circle (the envs turn objects anywhere on it)",
    )
    p.add_argument(
        "--noise",
        choices=("none", "kinect_v1"),
        default="kinect_v1",
        help="depth noise: kinect_v1 (default: a real sensor's axial and lateral noise, "
        "disparity steps and dropout) or none (the paper's clean depth)",
    )
    p.add_argument(
        "--no-randomize",
        dest="randomize",
        action="store_false",
        help="no domain randomisation: the fixed key and fill lights, the objects' own colours "
        "and the nominal camera poses",
    )
    p.add_argument(
        "--seed", type=int, default=0, help="randomisation, noise, surface samples and split"
    )
    p.add_argument("--test-fraction", type=float, default=0.1)
    p.add_argument("--workers", type=int, default=0, help="parallel processes (0: all cores)")
    p.add_argument("--executor", choices=("local", "ray"), default="local")
    p.add_argument(
        "--ray-address",
        help="address of an existing Ray cluster (with --executor ray; every node needs masslift "
        "and --objects/--out at the same paths); default: a local Ray with --workers CPUs",
    )
    p.add_argument("--preview", type=Path, help="also write a contact sheet PNG of one object")
    p.add_argument("--preview-object", help="object id for --preview (default: the first)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_datagen)


def register_bench(bench_subparsers) -> None:
    p = bench_subparsers.add_parser(
        "datagen", help="RGB-D views/s per process and wall (render + PNG + write), 1 vs 2 workers"
    )
    p.add_argument("--objects", type=Path, help="object library (default: build a few)")
    p.add_argument("--n-objects", type=int, default=24, help="objects to build without --objects")
    p.add_argument("--max-workers", type=int, default=2)
    p.add_argument("--out", type=Path, help="write the figures as JSON here")
    p.set_defaults(func=_bench)


def config_from_args(args):
    """The DatagenConfig of parsed ``masslift datagen`` arguments."""
    from masslift.datagen.generate import DatagenConfig

    options = {name: getattr(args, name) for name in _CONFIG_ARGS}
    if not args.randomize:
        options["randomize"] = None  # else DatagenConfig's default ranges
    return DatagenConfig(**options)


def _datagen(args) -> int:
    from masslift.datagen.run import RunOptions, generate_dataset

    config = config_from_args(args)
    options = RunOptions(
        workers=args.workers or None,
        executor=args.executor,
        ray_address=args.ray_address,
        progress=not args.no_progress,
    )
    report = generate_dataset(args.objects, args.out, config, options)
    print(
        f"datagen: {report['objects_done']} objects rendered, {report['objects_skipped']} already "
        f"done, {report['objects_failed']} failed; {report['views_written']} views in "
        f"{report['wall_s']:.1f} s ({report['views_per_s']:.1f} views/s); dataset: "
        f"{report['dataset_objects']} objects ({report['split']['train']} train / "
        f"{report['split']['test']} test), {report['dataset_views']} views"
    )
    for failure in report["failures"]:
        print(f"  failed {failure['object_id']}: {failure['error']}")
    if args.preview:
        from masslift.datagen.preview import write_contact_sheet

        print(f"preview: {write_contact_sheet(args.out, args.preview, args.preview_object)}")
    return 1 if report["failures"] else 0


def _bench(args) -> int:
    from masslift.datagen.bench import run_benchmark

    result = run_benchmark(args.objects, args.n_objects, args.max_workers)
    text = json.dumps(result, indent=2, sort_keys=True)
    if args.out:
        from masslift.fileio import atomic_write_text

        atomic_write_text(args.out, text + "\n")
    print(text)
    return 0
