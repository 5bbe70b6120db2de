"""``masslift bench scaling``: held-out ALDE against training objects, steps and image size.

The runs are ordinary ``masslift train`` runs (resumable, one per budget: the learning-rate
schedule depends on the total steps), trained on the same dataset and differing in one axis
at a time from a base run, e.g. ``--set max_train_objects=100``, ``--max-steps 1200`` or
``--image-size 96``. This command reads their finished checkpoints, finds the base (the run
whose settings the others share most) and plots each axis through it. ALDE is the run's own
test-split figure (all runs share the dataset, so its test objects).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from masslift.benchmarks.report import markdown_table, write_report

AXES = ("train_objects", "steps", "image_px")


def run_point(run: Path) -> dict[str, Any]:
    """One run's position on the three axes, its test ALDE and its training wall time."""
    from masslift.estimator.checkpoint import load_checkpoint
    from masslift.estimator.runs import resolve_checkpoint

    path = resolve_checkpoint(run)
    state = load_checkpoint(path)
    metrics = state.get("metrics") or {}
    if path.name != "final.pt" or "alde" not in metrics or "train_objects" not in metrics:
        raise ValueError(f"{path}: not a finished run with test metrics (train it to the end)")
    history = state["history"]
    return {
        "run": str(run),
        "variant": state["config"].model.variant,
        "train_objects": int(metrics["train_objects"]),
        "steps": int(metrics["steps"]),
        "image_px": int(state["config"].preprocess.image_size),
        "alde": float(metrics["alde"]),
        "q": float(metrics["q"]),
        "train_s": train_seconds(history),
    }


def train_seconds(history: list[dict[str, Any]]) -> float | None:
    """The run's training seconds: its last epoch's ``elapsed_s``, which continues across
    resumes; None for a history without epochs."""
    return float(history[-1]["elapsed_s"]) if history else None


def axes_through_base(points: Sequence[dict[str, Any]]) -> tuple[dict, dict[str, list]]:
    """The base run (sharing the most axis values with the others) and, per axis, the runs
    that differ from it in that axis only (base included), sorted by the axis value."""

    def shared(p: dict[str, Any]) -> int:
        return sum(p[a] == q[a] for q in points for a in AXES)

    base = max(points, key=shared)
    lines = {}
    for axis in AXES:
        same_rest = [p for p in points if all(p[a] == base[a] for a in AXES if a != axis)]
        if len({p[axis] for p in same_rest}) > 1:
            lines[axis] = sorted(same_rest, key=lambda p: p[axis])
    return base, lines


def run_scaling(runs: Sequence[Path], out: Path, command: Sequence[str] | None = None) -> dict:
    """Read the runs, write ``scaling.json``, ``scaling.md`` and ``scaling.png`` under ``out``."""
    t0 = time.perf_counter()
    if len(runs) < 2:
        raise ValueError("bench scaling: give at least two runs that differ in one axis")
    points = [run_point(Path(r)) for r in runs]
    if len({p["variant"] for p in points}) != 1:
        raise ValueError(
            f"bench scaling: runs of different variants {[p['variant'] for p in points]}"
        )
    base, lines = axes_through_base(points)
    if not lines:
        raise ValueError("bench scaling: no two runs differ in exactly one axis")
    _plot(out / "scaling.png", lines)
    header = ["run", "training objects", "steps", "image px", "ALDE", "q", "train min"]
    rows = [
        [
            p["run"],
            p["train_objects"],
            p["steps"],
            p["image_px"],
            p["alde"],
            p["q"],
            None if p["train_s"] is None else p["train_s"] / 60,
        ]
        for p in points
    ]
    markdown = (
        f"### Scaling: held-out ALDE, base run {base['run']}\n\n"
        + markdown_table(header, rows)
        + "\nAxes varied through the base: "
        + ", ".join(f"{a} ({len(v)} runs)" for a, v in lines.items())
        + ". Plot: scaling.png.\n"
    )
    results = {
        "points": points,
        "base": base["run"],
        "axes": {a: [p["run"] for p in v] for a, v in lines.items()},
    }
    write_report(
        out,
        "scaling",
        settings={"runs": [str(r) for r in runs]},
        results=results,
        markdown=markdown,
        wall_s=time.perf_counter() - t0,
        command=command,
    )
    return {"results": results, "markdown": markdown}


def _plot(path: Path, lines: dict[str, list]) -> None:
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullFormatter

    from masslift.fileio import save_figure

    labels = {
        "train_objects": "training objects",
        "steps": "optimiser steps",
        "image_px": "image size (px)",
    }
    fig = Figure(figsize=(3.6 * len(lines), 3.4), layout="constrained")
    # One y range for every axis: the panels compare how much each budget moves the error.
    axes = fig.subplots(1, len(lines), squeeze=False, sharey=True)[0]
    for ax, (axis, pts) in zip(axes, lines.items(), strict=True):
        ax.plot([p[axis] for p in pts], [p["alde"] for p in pts], marker="o")
        ax.set_xscale("log")
        # Ticks at the runs' own values: log-axis minor labels overlap at these spans.
        ax.set_xticks([p[axis] for p in pts], [f"{p[axis]:,}" for p in pts])
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel(labels[axis])
        ax.set_ylabel("held-out ALDE")
        ax.grid(True, alpha=0.3)
    fig.suptitle("Mass estimator scaling (one axis at a time)", fontsize=10)
    save_figure(fig, path)
