"""The ``masslift`` console script: one subcommand per job.

Each package owns its subcommands in its ``cli`` module, which exposes ``register(subparsers)``
and optionally ``register_bench(bench_subparsers)``. Those modules import only ``argparse`` at
module level so that ``masslift --help`` stays fast; heavy imports happen inside handlers.
"""

from __future__ import annotations

import argparse
import importlib
import sys

import masslift

# Order is the order in `masslift --help`.
_COMMAND_MODULES = (
    "masslift.assets.cli",
    "masslift.datagen.cli",
    "masslift.estimator.cli",
    "masslift.estimator.depth.cli",
    "masslift.envs.cli",
    "masslift.rl.cli",
    "masslift.benchmarks.cli",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="masslift",
        description="Visual mass estimation and mass-aware grasping, simulated in MuJoCo.",
    )
    parser.add_argument("--version", action="version", version=f"masslift {masslift.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    bench = sub.add_parser("bench", help="benchmarks: speed, mass metrics, grasp success")
    bench_sub = bench.add_subparsers(dest="bench_command", metavar="TARGET", required=True)
    for name in _COMMAND_MODULES:
        module = importlib.import_module(name)
        module.register(sub)
        if hasattr(module, "register_bench"):
            module.register_bench(bench_sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = args.func(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (ValueError, FileNotFoundError, RuntimeError) as e:
        # User-facing errors carry the file/field/value in their message; no traceback needed.
        print(f"masslift {args.command}: error: {e}", file=sys.stderr)
        return 2
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
