"""``masslift bench mass|grasp|speed`` and ``masslift demo``.

Only argparse at import time; the benchmark modules (numpy, matplotlib, torch, mujoco) load
inside the handlers so that ``masslift --help`` stays fast.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from masslift.core.executor import add_executor_args

if TYPE_CHECKING:
    from masslift.benchmarks.grasp import GraspBenchConfig
    from masslift.benchmarks.mass import MassBenchConfig


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="end to end: objects, dataset, estimator, mass table, grasp table, plots",
        description="Build procedural household objects, render the dataset, train the "
        "estimator, benchmark mass estimation and grasping (its prior against the best fixed "
        "force, with the paired 95%% interval), write tables and plots. Rerunning reuses "
        "finished stages.",
    )
    p.add_argument("--out", type=Path, default=Path("results/demo"), help="results folder")
    p.add_argument(
        "--profile",
        choices=("default", "classic", "large", "full"),
        default="default",
        help="default: 400 household objects, densenet+pointnet on their turntable and robot "
        "views, <= 15 min on 2 cores; classic: the default library's 120 objects, 2 variants; "
        "large: 440 objects "
        "(>= 300 train, >= 100 held out), all five variants, cpu preset, ~75 min; full: the "
        "paper's sizes (1000 objects, paper preset), for a GPU",
    )
    p.add_argument("--full", action="store_true", help="same as --profile full")
    p.add_argument("--seed", type=int, default=0, help="objects, split, training and episodes")
    p.add_argument("--workers", type=int, default=0, help="parallel processes (0: all cores)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_run_demo)


def _protocol_option(p: argparse.ArgumentParser, what: str) -> None:
    # The versions are masslift.benchmarks.protocol.PROTOCOLS; run_protocol names them on a typo.
    p.add_argument(
        "--protocol",
        metavar="VERSION",
        help=f"a frozen benchmark, e.g. v3: {what}; no headline if versions or libraries drift",
    )


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("mass", help="mass metrics of trained runs and baselines (Table II)")
    p.add_argument("--data", type=Path, help="dataset (datagen output; not with --protocol)")
    _protocol_option(p, "its libraries rendered from the robot's rig under --out, the runs "
                     "scored on their test views, one headline per model")  # fmt: skip
    p.add_argument("--workers", type=int, default=0, help="with --protocol: processes (0: all)")
    p.add_argument(
        "--runs", type=Path, nargs="*", default=[], help="run folders or checkpoints to evaluate"
    )
    p.add_argument(
        "--predicted-depth",
        type=Path,
        default=None,
        metavar="DEPTH_RUN",
        help="a metric `masslift depth train` run: also score each true-depth run on its "
        "predicted depth (RGB only)",
    )
    p.add_argument("--out", type=Path, default=Path("results/bench-mass"))
    p.add_argument("--no-baselines", action="store_true", help="skip median-mass and bbox-density")
    p.add_argument("--seed", type=int, default=0, help="bootstrap and baseline-fit seed")
    p.add_argument("--batch-size", type=int, default=16, help="views per predict() call")
    p.add_argument(
        "--fit-views", type=int, default=1500, help="training views for the fitted baselines"
    )
    p.add_argument("--bootstrap", type=int, default=2000, help="bootstrap resamples for the CIs")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: all cores)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_run_bench_mass)

    p = sub.add_parser("grasp", help="grasp success under each mass prior (scripted controller)")
    p.add_argument("--objects", type=Path, help="object library folder (not with --protocol)")
    _protocol_option(p, "its libraries (built under --out), tasks, episodes and baselines, "
                     "one headline per prior")  # fmt: skip
    p.add_argument(
        "--data",
        type=Path,
        default=None,
        help="dataset rendered from --objects: evaluate on its test-split objects; the constant "
        "prior and fixed:best come from its training objects",
    )
    p.add_argument(
        "--task",
        choices=("lift", "carry"),
        default="lift",
        help="lift (MassLift-v1: lift 10 cm, hold 2 s) or carry (MassCarry-v1: carry 30 cm and "
        "set down within 5 s)",
    )
    p.add_argument(
        "--test-fraction",
        type=float,
        default=0.5,
        help="without --data: the share of --objects held out for evaluation (seeded split)",
    )
    p.add_argument(
        "--priors",
        nargs="*",
        default=None,
        help="oracle, noisy:SIGMA_LOG, constant[:KG[:SIGMA_LOG]] (alone: the training median, "
        "their spread as sigma), fixed:N[@A] (squeeze N newtons, move at A "
        "m/s^2, no prior), "
        "fixed:best (the fixed force that does best on the training objects), none, "
        "estimator:RUN, python:MODULE:FACTORY, csv:PATH; probes scale:K:SPEC, shuffle:SPEC, "
        "invalid:SPEC; weigh:SPEC (weigh after lift-off and re-grip; weigh:fixed:best is "
        "weigh-only) (default: oracle, noisy 0.1/0.3/0.5/1.0, constant, fixed:best, none)",
    )
    p.add_argument(
        "--tune-episodes",
        type=int,
        default=0,
        help="episodes per candidate force of fixed:best on the training objects (0: --episodes)",
    )
    p.add_argument("--runs", type=Path, nargs="*", default=[], help="add an estimator prior each")
    p.add_argument(
        "--policies", type=Path, nargs="*", default=[],
        help="masslift rl train runs: add a learned policy each (with its training prior)",
    )  # fmt: skip
    p.add_argument("--episodes", type=int, default=100, help="episodes per prior")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=0, help="processes (0: all cores)")
    add_executor_args(p)
    p.add_argument("--out", type=Path, default=Path("results/bench-grasp"))
    p.add_argument("--safety-factor", type=float, default=None, help="controller s (default 2)")
    p.add_argument("--friction-guess", type=float, default=None, help="controller mu_hat")
    p.add_argument("--lift-accel", type=float, default=None, help="controller a, m/s^2")
    p.add_argument(
        "--grip-z",
        metavar="Z|best",
        help="risk-aware grip: F from m exp(z sigma), sigma the prior's mass_prior_sigma; "
        "a number for every prior, or best: each prior's z of 0, 0.5, ..., 2.5 with the most "
        "successes on the training objects (crushes count as failures; --tune-episodes each)",
    )
    p.add_argument(
        "--prior-views",
        type=int,
        default=1,
        metavar="K",
        help="robot views an estimator prior fuses (the rig, then swung +-30, +-60 deg)",
    )
    p.add_argument(
        "--prior-noise",
        default="none",
        metavar="none|kinect_v1",
        help="depth noise on those views: kinect_v1 is datagen's default sensor, seeded per "
        "episode (default none: clean, as the protocols measured)",
    )
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_run_bench_grasp)

    p = sub.add_parser(
        "export-views",
        help="the robot's view of each bench grasp test object, for models that run elsewhere",
        description="Writes rgb.png, depth_mm.png and mask.png per test object and views.csv; "
        "score the masses your model predicts from them with bench grasp --priors csv:FILE.",
    )
    p.add_argument("--objects", type=Path, required=True, help="object library folder")
    p.add_argument("--data", type=Path, default=None, help="dataset whose split to use")
    p.add_argument("--seed", type=int, default=0, help="the bench grasp seed")
    p.add_argument("--test-fraction", type=float, default=0.5)
    p.add_argument("--out", type=Path, required=True, help="folder for the views")
    p.set_defaults(func=_run_export_views)

    p = sub.add_parser(
        "scaling",
        help="held-out ALDE of finished train runs against training objects, steps, image size",
        description="Reads finished `masslift train` runs on one dataset that differ from a base "
        "run in one axis each (--set max_train_objects=N, --max-steps N, --image-size N) and "
        "writes scaling.json, scaling.md and scaling.png.",
    )
    p.add_argument("--runs", type=Path, nargs="+", required=True, help="run folders")
    p.add_argument("--out", type=Path, default=Path("results/bench-scaling"))
    p.set_defaults(func=_run_bench_scaling)

    p = sub.add_parser(
        "mass-size",
        help="procedural mass given size (box volume, effective density) against ShapeNetSem",
        description="Per mapped category: the effective density (mass / bounding-box volume) of "
        "each library's objects against ShapeNetSem's weighted rows; writes mass_size.json, "
        "mass_size.md and mass_size.png.",
    )
    p.add_argument(
        "--objects", type=Path, nargs="+", required=True,
        help="object library folders, labelled by folder name (e.g. before and after)",
    )  # fmt: skip
    p.add_argument(
        "--metadata", type=Path, required=True, help="ShapeNetSem metadata.csv (with weight)"
    )
    p.add_argument("--out", type=Path, default=Path("results/bench-mass-size"))
    p.set_defaults(func=_run_bench_mass_size)

    p = sub.add_parser(
        "frontier",
        help="held-out ALDE of finished train runs against training minutes, per RGB encoder",
        description="Reads finished `masslift train` runs on one dataset that differ in the RGB "
        "encoder (--set model.rgb.arch=...), --image-size and --max-steps, and writes "
        "frontier.json, frontier.md and frontier.png: ALDE [95% CI over objects] against "
        "training minutes, and the lowest ALDE within each preset's budget.",
    )
    p.add_argument("--runs", type=Path, nargs="+", required=True, help="run folders")
    p.add_argument("--seed", type=int, default=0, help="seed of the bootstrap intervals")
    p.add_argument("--out", type=Path, default=Path("results/bench-frontier"))
    p.set_defaults(func=_run_bench_frontier)

    p = sub.add_parser(
        "speed", help="datagen views/s, env steps/s, inference ms, training samples/s, one table"
    )
    p.add_argument("--out", type=Path, default=Path("results/bench-speed"))
    p.add_argument("--run", type=Path, default=None, help="checkpoint for inference timing")
    p.add_argument("--objects", type=int, default=4, help="objects for the datagen timing")
    p.add_argument("--env-steps", type=int, default=400, help="env steps per timing")
    p.add_argument("--train-steps", type=int, default=3, help="timed training steps per variant")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_run_bench_speed)


def _workers(n: int) -> int:
    import os

    return n if n > 0 else max(1, len(os.sched_getaffinity(0)))


def _command() -> tuple[str, ...]:
    return ("masslift", *sys.argv[1:])


def _run_bench_mass(args: argparse.Namespace) -> int:
    if args.protocol:
        from masslift.benchmarks.protocol import run_mass_protocol

        if args.data is not None:
            raise ValueError("--protocol fixes the data: leave out --data")
        result = run_mass_protocol(
            args.protocol, args.runs, args.out, _workers(args.workers), not args.no_progress
        )
        print(result["markdown"])
        print(f"wrote {args.out}/protocol_mass.json, protocol_mass.md")
        return 0
    if args.data is None:
        raise ValueError("bench mass needs --data (or --protocol)")
    import torch

    from masslift.benchmarks.mass import run_mass_bench

    torch.set_num_threads(_workers(args.threads))
    cfg = mass_config(args)
    result = run_mass_bench(cfg)
    print(result["markdown"])
    print(
        f"wrote {args.out}/mass.json, mass.md, predictions.csv, pred_vs_true.png, cumulative_alde.png"
    )
    return 0


def _run_bench_grasp(args: argparse.Namespace) -> int:
    if args.protocol:
        from masslift.benchmarks.protocol import run_protocol

        if args.objects is not None or args.data is not None:
            raise ValueError("--protocol fixes the objects: leave out --objects and --data")
        if args.grip_z is not None or args.prior_views != 1 or args.prior_noise != "none":
            raise ValueError(
                "--protocol fixes the task: leave out --grip-z, --prior-views and --prior-noise"
            )
        result = run_protocol(
            args.protocol,
            priors=[] if args.priors is None else args.priors,
            runs=args.runs,
            out=args.out,
            workers=_workers(args.workers),
            progress=not args.no_progress,
            executor=args.executor,
            ray_address=args.ray_address,
        )
        print(result["markdown"])
        print(f"wrote {args.out}/protocol.json, protocol.md")
        return 0
    if args.objects is None:
        raise ValueError("bench grasp needs --objects (or --protocol)")
    from masslift.benchmarks.grasp import run_grasp_bench

    cfg = grasp_config(args)
    result = run_grasp_bench(cfg)
    print(result["markdown"])
    print(f"wrote {args.out}/grasp.json, grasp.md, success_vs_prior_alde.png, episodes/")
    return 0


def _run_bench_frontier(args: argparse.Namespace) -> int:
    from masslift.benchmarks.frontier import run_frontier

    print(run_frontier(args.runs, args.out, args.seed, _command())["markdown"])
    return 0


def _run_bench_scaling(args: argparse.Namespace) -> int:
    from masslift.benchmarks.scaling import run_scaling

    print(run_scaling(args.runs, args.out, _command())["markdown"])
    return 0


def _run_bench_mass_size(args: argparse.Namespace) -> int:
    from masslift.benchmarks.mass_size import run_mass_size

    print(run_mass_size(args.objects, args.metadata, args.out, _command())["markdown"])
    return 0


def _run_export_views(args: argparse.Namespace) -> int:
    from masslift.benchmarks.export_views import export_views

    result = export_views(args.objects, args.out, args.data, args.seed, args.test_fraction)
    print(f"wrote {result['objects']} views of the test objects of {result['source']}: "
          f"{result['csv']}")  # fmt: skip
    return 0


def _run_bench_speed(args: argparse.Namespace) -> int:
    from masslift.benchmarks.speed import SpeedBenchConfig, run_speed_bench

    cfg = SpeedBenchConfig(
        out=args.out,
        run=args.run,
        n_objects=args.objects,
        env_steps=args.env_steps,
        train_steps=args.train_steps,
        progress=not args.no_progress,
        command=_command(),
    )
    result = run_speed_bench(cfg)
    print(result["markdown"])
    print(f"wrote {args.out}/speed.json, speed.md")
    return 0


def _run_demo(args: argparse.Namespace) -> int:
    from masslift.benchmarks.demo import PROFILES, run_demo

    profile = PROFILES["full" if args.full else args.profile]
    run_demo(
        profile,
        out=args.out,
        seed=args.seed,
        workers=_workers(args.workers),
        progress=not args.no_progress,
    )
    return 0


def mass_config(args: argparse.Namespace) -> MassBenchConfig:
    """The ``MassBenchConfig`` of parsed ``masslift bench mass`` arguments."""
    from masslift.benchmarks.mass import MassBenchConfig

    return MassBenchConfig(
        data=args.data,
        out=args.out,
        runs=tuple(args.runs),
        predicted_depth=args.predicted_depth,
        baselines=not args.no_baselines,
        seed=args.seed,
        batch_size=args.batch_size,
        fit_views=args.fit_views,
        n_resamples=args.bootstrap,
        progress=not args.no_progress,
        command=_command(),
    )


def grasp_config(args: argparse.Namespace) -> GraspBenchConfig:
    """The ``GraspBenchConfig`` of parsed ``masslift bench grasp`` arguments (not --protocol)."""
    tune_grip_z = args.grip_z is not None and args.grip_z.strip().lower() == "best"
    grip_z = None
    if args.grip_z is not None and not tune_grip_z:
        try:
            grip_z = float(args.grip_z)
        except ValueError:
            raise ValueError(f"--grip-z must be a number or best, got {args.grip_z!r}") from None
    from masslift.benchmarks.grasp import (
        DEFAULT_PRIORS,
        ControllerParams,
        GraspBenchConfig,
    )

    return GraspBenchConfig(
        objects=args.objects,
        out=args.out,
        priors=tuple(DEFAULT_PRIORS if args.priors is None else args.priors),
        runs=tuple(args.runs),
        policies=tuple(args.policies),
        data=args.data,
        episodes=args.episodes,
        seed=args.seed,
        task=args.task,
        test_fraction=args.test_fraction,
        tune_episodes=args.tune_episodes,
        tune_grip_z=tune_grip_z,
        prior_views=args.prior_views,
        prior_noise=args.prior_noise,
        workers=_workers(args.workers),
        executor=args.executor,
        ray_address=args.ray_address,
        controller=ControllerParams(
            args.safety_factor, args.friction_guess, args.lift_accel, grip_z
        ),
        progress=not args.no_progress,
        command=_command(),
    )
