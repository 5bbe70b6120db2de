"""``masslift depth train | eval | predict``: the monocular depth estimator (GLPDepth).

Only argparse at import time; torch and transformers load inside the handlers.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from masslift.estimator.cli import add_eval_arguments, add_set_argument


def register(sub: argparse._SubParsersAction) -> None:
    depth = sub.add_parser(
        "depth", help="monocular depth estimator (GLPDepth): train, eval, predict"
    )
    commands = depth.add_subparsers(dest="depth_command", metavar="COMMAND", required=True)

    p = commands.add_parser("train", help="train a depth run (an existing --out is resumed)")
    p.add_argument(
        "--data",
        required=True,
        nargs="+",
        action="extend",
        help="dataset roots (datagen output), repeatable; their train splits are pooled and "
        "the first one's test split is evaluated at the end",
    )
    p.add_argument(
        "--normalize",
        action="store_true",
        help="predict depth / bbox diagonal (the paper's variant; metres need the object's "
        "dimensions at inference); default: metric depth",
    )
    p.add_argument("--preset", default="cpu", choices=("cpu", "paper"))
    add_set_argument(p, "a DepthConfig field")
    p.add_argument(
        "--init",
        default=None,
        metavar="PATH_OR_HUB_ID",
        help="start from a GLPN model: a save_pretrained folder or a hub id (needs network "
        "unless cached); the paper fine-tuned vinvino02/glpn-nyu (default: random weights)",
    )
    p.add_argument("--out", required=True, help="run folder; an existing one is resumed")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument(
        "--max-steps",
        type=int,
        default=None,
        help="stop (checkpointed) at this global step; the schedule still spans the config's "
        "steps, and rerunning the command continues",
    )
    _add_common(p)
    p.set_defaults(func=run_train)

    p = commands.add_parser("eval", help="evaluate a depth run on a dataset split")
    add_eval_arguments(p, "masslift depth train")
    p.add_argument("--out", default=None, help="report path (default RUN/eval_SPLIT.json, .md)")
    _add_common(p)
    p.set_defaults(func=run_eval)

    p = commands.add_parser("predict", help="depth PNGs (uint16 mm) for a folder of RGB images")
    p.add_argument("--run", required=True, help="run folder or checkpoint file")
    p.add_argument("--images", required=True, help="folder of .png / .jpg RGB images")
    p.add_argument("--out", required=True, help="output folder (not the images folder)")
    p.add_argument(
        "--K",
        default=None,
        help="intrinsics: a 3x3 .npy or JSON, or JSON {image stem: 3x3}; default: the Kinect "
        "v1's (588 px, centred), with a warning",
    )
    scale = p.add_mutually_exclusive_group()
    scale.add_argument(
        "--bbox-diag-m", type=float, default=None, help="normalized runs: the objects' diagonal"
    )
    scale.add_argument(
        "--dims",
        default=None,
        help="normalized runs: JSON {image stem: [dx, dy, dz] m, or the diagonal}",
    )
    p.add_argument(
        "--true-depth",
        default=None,
        help="folder of <stem>.png (uint16 mm) or <stem>.npy (m) true depth for the preview",
    )
    p.add_argument("--checkpoint", default=None, help="file in RUN (default final.pt)")
    p.add_argument("--device", default="cpu", help="torch device (cpu, cuda, cuda:1)")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: all cores)")
    p.set_defaults(func=run_predict)


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", default="cpu", help="torch device (cpu, cuda, cuda:1)")
    p.add_argument("--workers", type=int, default=0, help="DataLoader workers reading the views")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: all cores)")
    p.add_argument("--no-progress", action="store_true")


def _set_threads(threads: int | None) -> None:
    import os

    import torch

    torch.set_num_threads(threads or os.cpu_count() or 1)


def build_config(args: argparse.Namespace):
    """The preset for the target, with ``--set``, ``--init`` and ``--seed`` applied."""
    from masslift.estimator.cli import parse_overrides
    from masslift.estimator.config import with_overrides
    from masslift.estimator.depth.config import preset

    config = preset(args.preset, "normalized" if args.normalize else "metric")
    config = with_overrides(config, **parse_overrides(args.overrides))
    return with_overrides(config, init=args.init, seed=args.seed)


def _open(root: str, split: str):
    from masslift.datagen.reader import RGBDDataset

    return RGBDDataset(root, split=split)


def run_train(args: argparse.Namespace) -> int:
    from masslift.estimator.depth.evaluate import metrics_line
    from masslift.estimator.depth.train import train

    _set_threads(args.threads)
    config = build_config(args)
    result = train(
        config,
        [_open(root, "train") for root in args.data],
        _open(args.data[0], "test"),
        args.out,
        max_steps=args.max_steps,
        workers=args.workers,
        progress=not args.no_progress,
        device=args.device,
    )
    if not result["finished"]:
        print(f"depth train: stopped at step {result['steps']} of {config.steps} (rerun to go on)")
    elif result["metrics"] is not None:
        print(metrics_line(result["metrics"]))
    return 0


def run_eval(args: argparse.Namespace) -> int:
    from pathlib import Path

    from masslift.estimator.depth.checkpoint import load_checkpoint, model_from_checkpoint
    from masslift.estimator.depth.evaluate import evaluate, metrics_line, write_report
    from masslift.estimator.runs import resolve_checkpoint

    _set_threads(args.threads)
    path = resolve_checkpoint(args.run, args.checkpoint)
    state = load_checkpoint(path)
    config = state["config"]
    rows, skipped = evaluate(
        model_from_checkpoint(state, args.device),
        config,
        _open(args.data, args.split),
        workers=args.workers,
        device=args.device,
    )
    record = write_report(path.parent, args.split, config, rows, skipped, out=args.out)
    if skipped:
        print(f"depth eval: skipped {len(skipped)} unusable views, first: {skipped[0]['error']}")
    print(metrics_line(record))
    where = Path(args.out).with_suffix("") if args.out else path.parent / f"eval_{args.split}"
    print(f"wrote {where}.json, .md and {where.name}_views.csv")
    return 0


def run_predict(args: argparse.Namespace) -> int:
    from masslift.estimator.depth.predict import predict_folder
    from masslift.fileio import read_json

    _set_threads(args.threads)
    records = predict_folder(
        args.run,
        args.images,
        args.out,
        K_path=args.K,
        bbox_diag_m=args.bbox_diag_m,
        dims_path=args.dims,
        true_dir=args.true_depth,
        checkpoint=args.checkpoint,
        device=args.device,
    )
    failures = read_json(Path(args.out) / "failures.json")
    print(f"wrote {len(records)} depth PNGs (uint16 mm) and preview.png to {args.out}")
    if failures:
        print(f"{len(failures)} image(s) failed: see {args.out}/failures.json", file=sys.stderr)
    return 1 if failures else 0
