"""``masslift bench frontier``: held-out ALDE against minutes of training, per RGB encoder and size.

The points are ordinary finished ``masslift train`` runs on one dataset that differ in the RGB
encoder (``--set model.rgb.arch=...``), the image size (``--image-size``), the points read
(``--set preprocess.n_points=...``) and the step budget
(``--max-steps``; one run per budget, since the learning-rate schedule spans the run). Per run:
the test split's ALDE with a 95% interval by bootstrap over objects (``predictions_test.csv``;
the views of one object are not independent), its 90% interval coverage, and its training
minutes (the epochs' ``elapsed_s``, which continues across resumes). Per training budget of
``PRESET_TRAIN_MINUTES`` the report names the run with the lowest ALDE trained within it: the
measured choice behind the ``cpu`` and ``standard`` presets.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from masslift.benchmarks.report import markdown_table, write_report
from masslift.benchmarks.scaling import train_seconds
from masslift.core.stats import bootstrap_ci
from masslift.estimator.config import PRESET_TRAIN_MINUTES


def object_errors(predictions: Path) -> dict[str, float]:
    """Per object of a run's ``predictions_test.csv``: the mean ALDE of its views."""
    import pandas as pd

    from masslift.estimator.metrics import alde

    try:
        table = pd.read_csv(predictions, usecols=["object_id", "mass_kg", "pred_mass_kg"])
    except ValueError as e:  # a column missing
        raise ValueError(f"{predictions}: {e}") from None
    if table.empty:
        raise ValueError(f"{predictions}: no predictions")
    try:
        mass = pd.to_numeric(table["mass_kg"]).to_numpy()
        errors = alde(mass, pd.to_numeric(table["pred_mass_kg"]).to_numpy())
    except ValueError as e:
        raise ValueError(f"{predictions}: unreadable row ({e})") from None
    per_object = pd.Series(errors).groupby(table["object_id"].to_numpy(), sort=False).mean()
    return {str(k): float(v) for k, v in per_object.items()}


def frontier_point(run: Path, seed: int = 0) -> dict[str, Any]:
    """One finished run: its encoder, image size, steps, training minutes and test ALDE [95%]."""
    from masslift.estimator.checkpoint import load_checkpoint
    from masslift.estimator.runs import resolve_checkpoint

    path = resolve_checkpoint(run)
    state = load_checkpoint(path)
    metrics = state.get("metrics") or {}
    predictions = Path(run) / "predictions_test.csv"
    if path.name != "final.pt" or "alde" not in metrics or not predictions.is_file():
        raise ValueError(f"{run}: not a finished run with test predictions (train it to the end)")
    per_object = object_errors(predictions)
    errors = np.array(list(per_object.values()))
    lo, hi = bootstrap_ci(errors, np.random.default_rng(seed))
    config = state["config"]
    seconds = train_seconds(state["history"])
    return {
        "run": str(run),
        "arch": config.model.rgb.arch,
        "image_px": int(config.preprocess.image_size),
        "n_points": int(config.preprocess.n_points),
        "steps": int(metrics["steps"]),
        "train_min": None if seconds is None else seconds / 60,
        # Views averaged per object first, so that the interval is over objects; the run's own
        # ALDE (over views) is within a few thousandths of it when objects have equal views.
        "alde": float(errors.mean()),
        "alde_ci": [lo, hi],
        "coverage_90": metrics.get("coverage_90"),
        "test_objects": sorted(per_object),
    }


def best_within(points: Sequence[Mapping[str, Any]], minutes: float) -> Mapping[str, Any] | None:
    """The point with the lowest ALDE among those trained in at most ``minutes``."""
    timed = [p for p in points if p["train_min"] is not None and p["train_min"] <= minutes]
    return min(timed, key=lambda p: p["alde"]) if timed else None


def run_frontier(
    runs: Sequence[Path], out: Path, seed: int = 0, command: Sequence[str] | None = None
) -> dict[str, Any]:
    """Read the runs, write ``frontier.json``, ``frontier.md`` and ``frontier.png`` under ``out``."""
    t0 = time.perf_counter()
    if len(runs) < 2:
        raise ValueError("bench frontier: give at least two finished runs")
    points = [frontier_point(Path(r), seed) for r in runs]
    for p in points[1:]:
        if p["test_objects"] != points[0]["test_objects"]:
            raise ValueError(
                f"bench frontier: {p['run']} was tested on other objects than {points[0]['run']}"
                " (train every run on the same dataset)"
            )
    points.sort(key=lambda p: (p["arch"], p["image_px"], p["n_points"], p["steps"]))
    _plot(out / "frontier.png", points)
    header = ["run", "RGB encoder", "image px", "points", "steps", "train min", "ALDE [95% CI]"]
    header.append("90% cov.")
    rows = [
        [
            p["run"],
            p["arch"],
            p["image_px"],
            p["n_points"],
            p["steps"],
            p["train_min"],
            f"{p['alde']:.3f} [{p['alde_ci'][0]:.3f}, {p['alde_ci'][1]:.3f}]",
            p["coverage_90"],
        ]
        for p in points
    ]
    best = {name: best_within(points, m) for name, m in PRESET_TRAIN_MINUTES.items()}
    lines = [
        f"- `{name}` (at most {PRESET_TRAIN_MINUTES[name]} min): "
        + (
            "no run"
            if p is None
            else f"{p['arch']} at {p['image_px']} px, {p['n_points']} points, {p['steps']} steps "
            f"({p['train_min']:.1f} min): ALDE {p['alde']:.3f}"
        )  # fmt: skip
        for name, p in best.items()
    ]
    markdown = (
        f"### Frontier: held-out ALDE against training minutes ({len(points[0]['test_objects'])}"
        " test objects)\n\n"
        + markdown_table(header, rows)
        + "\nLowest ALDE within each preset's budget:\n\n"
        + "\n".join(lines)
        + "\n\nPlot: frontier.png.\n"
    )
    for p in points:
        del p["test_objects"]
    results = {"points": points, "best_within": {k: v and v["run"] for k, v in best.items()}}
    write_report(
        out,
        "frontier",
        settings={"runs": [str(r) for r in runs], "seed": seed},
        results=results,
        markdown=markdown,
        wall_s=time.perf_counter() - t0,
        command=command,
    )
    return {"results": results, "markdown": markdown}


def _plot(path: Path, points: Sequence[Mapping[str, Any]]) -> None:
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    from masslift.fileio import save_figure

    fig = Figure(figsize=(6.4, 4.2), layout="constrained")
    ax = fig.subplots()
    lines: dict[tuple[str, int, int], list[Mapping[str, Any]]] = {}
    for p in points:
        if p["train_min"] is not None:
            lines.setdefault((p["arch"], p["image_px"], p["n_points"]), []).append(p)
    for (arch, px, n_points), pts in sorted(lines.items()):
        pts = sorted(pts, key=lambda p: p["train_min"])
        x = np.array([p["train_min"] for p in pts])
        y = np.array([p["alde"] for p in pts])
        err = np.abs(np.array([p["alde_ci"] for p in pts]).T - y)  # (2, K)
        ax.errorbar(
            x, y, yerr=err, marker="o", capsize=3, label=f"{arch}, {px} px, {n_points} points"
        )
    for name, minutes in PRESET_TRAIN_MINUTES.items():
        ax.axvline(minutes, color="grey", linestyle="--", linewidth=0.8)
        ax.annotate(name, (minutes, 1.0), xycoords=("data", "axes fraction"), fontsize=8,
                    ha="right", va="top", rotation=90)  # fmt: skip
    ax.set_xscale("log")
    # Plain minutes at round values: a log axis labels 4 x 10^0 otherwise.
    ax.set_xticks([t for t in (1, 2, 5, 10, 20, 30, 60, 120) if t <= 2 * max(PRESET_TRAIN_MINUTES.values())],
                  minor=False)  # fmt: skip
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("training minutes (2 cores)")
    ax.set_ylabel("held-out ALDE (95% CI over objects)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.suptitle("Mass estimator: accuracy per CPU minute", fontsize=10)
    save_figure(fig, path)
