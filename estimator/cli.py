"""``masslift train``, ``masslift eval``, ``masslift fit-density``, ``masslift bench infer|train``.

Only argparse at import time; torch and the rest load inside the handlers.
"""

from __future__ import annotations

import argparse
import os
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from masslift.estimator.train_config import TrainOptions

VARIANT_CHOICES = (
    "densenet",
    "densenet+pointnet",
    "densenet+dgcnn",
    "densenet+pointtransformer",
    "densenet+pointnet+foldingnet",
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train a mass estimator variant (torchrun-ready)")
    add_train_arguments(p)
    p.set_defaults(func=run_train)

    p = sub.add_parser("eval", help="evaluate a trained run on a dataset split")
    add_eval_arguments(p, "masslift train")
    p.add_argument(
        "--depth-source",
        default=None,
        help="'true' or 'predicted:RUN' instead of the run's own (report eval_SPLIT_depth-...)",
    )
    p.add_argument("--workers", type=int, default=0, help="DataLoader workers reading the views")
    p.set_defaults(func=run_eval)

    p = sub.add_parser("fit-density", help="fit the density activation to a dataset's densities")
    p.add_argument("data", help="dataset root (datagen output)")
    p.add_argument("--split", default="train", choices=("train", "test", "all"))
    p.add_argument(
        "--volume",
        default="solid",
        choices=("solid", "bbox"),
        help="density = mass / solid volume (default) or / bounding-box volume",
    )
    p.add_argument("--out", default=None, help="write the fit as JSON (for `train --density FILE`)")
    p.set_defaults(func=run_fit_density)


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("infer", help="ms per object of MassEstimator.predict (batch 1)")
    p.add_argument(
        "--run",
        default=None,
        help="run folder or checkpoint; omitted: random weights (timing only)",
    )
    p.add_argument(
        "--model",
        default="densenet+pointnet",
        choices=VARIANT_CHOICES,
        help="variant for random weights (ignored with --run)",
    )
    p.add_argument("--preset", default="cpu", choices=("paper", "cpu", "standard"))
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument(
        "--depth-source",
        default=None,
        help="'predicted:RUN': time depth + mass from the RGB alone (default: the run's own)",
    )
    p.set_defaults(func=run_bench_infer)

    p = sub.add_parser("train", help="training samples/s per variant at a preset")
    p.add_argument("--models", nargs="+", default=list(VARIANT_CHOICES), choices=VARIANT_CHOICES)
    p.add_argument("--preset", default="cpu", choices=("paper", "cpu", "standard"))
    p.add_argument("--steps", type=int, default=3, help="timed steps per variant (after 1 warm-up)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument(
        "--views",
        type=int,
        default=3780,
        help="training views to project epoch time for (300 objects x 14 views x 0.9)",
    )
    add_set_argument(p, "a field of the preset (model.rgb.precision=fp32) before timing it")
    p.set_defaults(func=run_bench_train)


def add_set_argument(p: argparse.ArgumentParser, what: str) -> None:
    """--set FIELD=VALUE (repeatable, into ``args.overrides``; see :func:`parse_overrides`)."""
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help=f"override {what}; VALUE is JSON (true, 0.5, [1, 2]) or else a string; repeatable",
    )


def add_eval_arguments(p: argparse.ArgumentParser, trained_by: str) -> None:
    """--run, --data, --split, --checkpoint: a run of ``trained_by`` on a dataset split."""
    p.add_argument("--run", required=True, help=f"run folder written by `{trained_by}`")
    p.add_argument("--data", required=True, help="dataset root (datagen output)")
    p.add_argument("--split", default="test", choices=("train", "test", "all"))
    p.add_argument(
        "--checkpoint", default=None, help="file in RUN (default final.pt, else checkpoint.pt)"
    )


def add_train_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``masslift train`` (shared with ``python -m masslift.estimator.train``)."""
    p.add_argument(
        "--data",
        required=True,
        nargs="+",
        help="dataset roots with complete clouds (datagen output), e.g. object-scene and "
        "tabletop renders of the same objects; their batches are interleaved at random and the "
        "first one's test split is the run's test set",
    )
    p.add_argument(
        "--data-partial",
        default=None,
        help="optional second dataset without complete clouds (mass loss only), "
        "its batches interleaved at random with --data's",
    )
    p.add_argument(
        "--data-rgb",
        default=None,
        help="optional RGB-only set (a folder with labels.csv, or image2mass files: see "
        "--rgb-format) trained on the predicted depth of --depth-source, mass loss only",
    )
    p.add_argument("--rgb-format", choices=("csv", "image2mass"), default="csv")
    p.add_argument(
        "--depth-source",
        default=None,
        help="'true' (the views' depth, default) or 'predicted:RUN': clouds from a metric "
        "`masslift depth train` run on the RGB, in training and at inference (RGB-only)",
    )
    p.add_argument("--model", required=True, choices=VARIANT_CHOICES)
    p.add_argument(
        "--preset",
        default="cpu",
        choices=("paper", "cpu", "standard"),
        help="paper: 224 px, 25 epochs, seed schedule; cpu: sized for 2 cores, ~10 minutes "
        "(default); standard: cpu trained 6x longer, <= 60 minutes on 2 cores",
    )
    p.add_argument("--out", required=True, help="run folder; an existing one is resumed")
    p.add_argument("--epochs", type=int, default=None)
    p.add_argument(
        "--max-steps", type=int, default=None, help="step budget (0: none; cpu preset: per variant)"
    )
    p.add_argument("--batch-size", type=int, default=None)
    p.add_argument("--image-size", type=int, default=None)
    p.add_argument("--n-points", type=int, default=None)
    p.add_argument("--lr-max", type=float, default=None)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument(
        "--density",
        default=None,
        help="'paper' (image2mass constants), 'data' (refit on the training split) or a "
        "JSON file from `masslift fit-density`; default: the preset's",
    )
    p.add_argument(
        "--rgb-weights",
        default=None,
        help="'imagenet' (torchvision's cached file, never downloaded) or a state-dict file",
    )
    p.add_argument(
        "--eval-every", type=int, default=None, help="epochs between test evaluations (0: end only)"
    )
    p.add_argument(
        "--checkpoint-every", type=int, default=None, help="also checkpoint every N steps"
    )
    p.add_argument(
        "--workers", type=int, default=0, help="DataLoader workers reading the views once"
    )
    p.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch threads per process (default: CPU cores / local processes)",
    )
    p.add_argument(
        "--exclude-categories",
        nargs="+",
        default=None,
        metavar="CATEGORY",
        help="leave these categories out of training (the transfer check reports them)",
    )
    add_set_argument(p, "any TrainConfig field, nested with dots (model.heads.uncertainty=laplace)")
    p.add_argument("--no-progress", action="store_true")


def _set_threads(threads: int | None) -> None:
    """Torch threads of this process (a command's, never a library call's): ``threads``, or the
    CPU cores shared among the processes torchrun started on this node."""
    import torch

    local = int(os.environ.get("LOCAL_WORLD_SIZE", "1"))
    torch.set_num_threads(threads or max(1, (os.cpu_count() or 1) // local))


def parse_overrides(items: list[str]) -> dict:
    """``["a.b=1", "c=x"]`` to ``{"a.b": 1, "c": "x"}`` (JSON values, else strings)."""
    import json

    out = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--set {item!r}: expected FIELD=VALUE")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        out[key.strip()] = tuple(value) if isinstance(value, list) else value
    return out


def train_options(args: argparse.Namespace) -> TrainOptions:
    """The parsed ``masslift train`` options as ``train_config``'s keywords."""
    return {
        "epochs": args.epochs,
        "max_steps": args.max_steps,
        "batch_size": args.batch_size,
        "image_size": args.image_size,
        "n_points": args.n_points,
        "lr_max": args.lr_max,
        "seed": args.seed,
        "density": args.density,
        "rgb_weights": args.rgb_weights,
        "depth_source": args.depth_source,
        "eval_every": args.eval_every,
        "checkpoint_every_steps": args.checkpoint_every,
        "exclude_categories": args.exclude_categories,
        "overrides": parse_overrides(args.overrides),
    }


def run_train(args: argparse.Namespace) -> int:
    from masslift.estimator.metrics import format_table
    from masslift.estimator.train import train_run

    _set_threads(args.threads)
    result = train_run(
        args.data,
        args.model,
        args.out,
        preset=args.preset,
        data_partial=args.data_partial,
        data_rgb=args.data_rgb,
        rgb_format=args.rgb_format,
        workers=args.workers,
        progress=not args.no_progress,
        **train_options(args),
    )
    if result["metrics"] is not None:
        print(format_table({args.model: result["metrics"]}), end="")
    return 0


def run_eval(args: argparse.Namespace) -> int:
    from masslift.estimator.evaluate import evaluate_run
    from masslift.estimator.metrics import format_table

    _set_threads(None)
    done = evaluate_run(
        args.run,
        args.data,
        args.split,
        checkpoint=args.checkpoint,
        depth_source=args.depth_source,
        workers=args.workers,
    )
    if done.skipped:
        print(
            f"eval: skipped {len(done.skipped)} unusable views, first: {done.skipped[0]['error']}"
        )
    print(format_table({done.variant: done.metrics}), end="")
    folder, name = done.checkpoint.parent, done.name
    print(f"wrote {folder}/eval_{name}.json, .md and predictions_{name}.csv")
    return 0


def run_fit_density(args: argparse.Namespace) -> int:
    from masslift.estimator.density_fit import fit_dataset_density

    fit = fit_dataset_density(args.data, args.split, args.volume, args.out)
    q, act = fit.quantiles_kg_m3, fit.activation
    print(
        f"{fit.n_objects} objects, density kg/m^3: min {q[0]:.1f}, p10 {q[1]:.1f}, "
        f"median {q[2]:.1f}, p90 {q[3]:.1f}, max {q[4]:.1f}"
    )
    print(f"rho = exp(b (x - c)) / a with a={act.a:.6g}, b={act.b:.6g}, c={act.c:.6g}")
    if args.out:
        print(f"wrote {args.out}")
    return 0


def run_bench_infer(args: argparse.Namespace) -> int:
    from masslift.estimator.bench import bench_infer
    from masslift.estimator.datasets import absolute_depth_source
    from masslift.estimator.runs import resolve_checkpoint

    _set_threads(args.threads)
    path = None if args.run is None else resolve_checkpoint(args.run)
    depth = absolute_depth_source(args.depth_source)
    print(bench_infer(path, args.model, args.preset, args.repeats, depth))
    return 0


def run_bench_train(args: argparse.Namespace) -> int:
    from masslift.estimator.bench import bench_train, train_row, train_table

    _set_threads(args.threads)
    overrides = parse_overrides(args.overrides)
    print("\n".join(train_table(args.preset, args.views)), flush=True)
    for record in bench_train(args.models, args.preset, args.steps, args.views, overrides):
        print(train_row(record), flush=True)
    return 0
