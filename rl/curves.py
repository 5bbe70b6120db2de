"""``masslift rl curves``: held-out success against env steps, mean and 95% t-interval over the
seeds of each condition (runs grouped by env id and prior), as a PNG and a JSON of the points.

The points are the runs' EvalCallback evaluations (``train.eval_history``): deterministic
actions on the held-out objects. A condition's curve uses the steps that all its seeds
evaluated at; one seed gives a line without a band.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from masslift.fileio import atomic_write_json, read_json


def condition_curves(runs: list[Path]) -> dict[str, list[dict[str, Any]]]:
    """``{"<env id>, prior <prior>": [{"timesteps", "mean", "lo", "hi", "seeds"}, ...]}``."""
    from masslift.benchmarks.stats import t_interval
    from masslift.rl.train import eval_history

    groups: dict[str, dict[int, dict[int, float]]] = {}
    for run in runs:
        info = read_json(Path(run) / "run.json")
        label = f"{info['env_id']}, prior {info['prior']}"
        history = {e["timesteps"]: e["success_rate"] for e in eval_history(Path(run))}
        if not history:
            raise ValueError(f"{run}: no held-out evaluations yet")
        seeds = groups.setdefault(label, {})
        if info["seed"] in seeds:
            raise ValueError(f"{run}: a second run of {label} with seed {info['seed']}")
        seeds[info["seed"]] = history
    curves = {}
    for label, seeds in sorted(groups.items()):
        steps = sorted(set.intersection(*(set(h) for h in seeds.values())))
        points = []
        for t in steps:
            mean, lo, hi = t_interval([h[t] for h in seeds.values()])
            points.append({"timesteps": t, "mean": mean, "lo": None if math.isnan(lo) else lo,
                           "hi": None if math.isnan(hi) else hi, "seeds": len(seeds)})  # fmt: skip
        curves[label] = points
    return curves


def write_curves(runs: list[Path], out: Path) -> Path:
    """``out`` (a PNG) and ``out`` with ``.json``: the curves of :func:`condition_curves`."""
    from matplotlib.figure import Figure

    from masslift.benchmarks.plots import save_figure

    curves = condition_curves(runs)
    fig = Figure(figsize=(6.4, 4.2))
    ax = fig.add_subplot()
    for label, points in curves.items():
        x = [p["timesteps"] for p in points]
        n = points[0]["seeds"] if points else 0
        (line,) = ax.plot(x, [p["mean"] for p in points], marker="o", ms=3,
                          label=f"{label} ({n} seed{'s' if n > 1 else ''})")  # fmt: skip
        if n > 1:
            ax.fill_between(x, [p["lo"] for p in points], [p["hi"] for p in points],
                            color=line.get_color(), alpha=0.2)  # fmt: skip
    ax.set_xlabel("env steps")
    ax.set_ylabel("held-out success (deterministic)")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("Learning curves: mean and 95% t-interval over seeds", fontsize=10)
    out = save_figure(fig, out)
    atomic_write_json(out.with_suffix(".json"), curves)
    return out
