"""``masslift bench mass``: the paper's Table II on the held-out objects of a dataset.

Every trained run (its ``final.pt``, or ``checkpoint.pt`` of an unfinished run) is evaluated
through the same inference API the robot uses (``MassEstimator.predict``), next to two
baselines fitted on the training split (:mod:`masslift.benchmarks.baselines`). The RGB-only
row is the ``densenet`` run, when given. Outputs in ``--out``:

* ``mass.json`` / ``mass.md``: overall table (ALDE and q with 95% object-bootstrap intervals)
  and the per-category table, every row on the same views: those all predictors could handle
  (the others, e.g. views of glass without depth, are counted and listed); for each run, where
  its error is: per category and per material, ALDE, log bias and 90% coverage, worst first,
  with the shell floor of the categories whose contents are hidden
  (:mod:`masslift.estimator.mass_categories`);
* ``predictions.csv``: one row per test view with every predictor's mass (empty where a
  predictor failed on that view; the failures are listed in ``mass.json``);
* ``pred_vs_true.png``, ``cumulative_alde.png``, and ``reliability.png`` for runs that predict
  an uncertainty (their interval coverage and NLL are in the tables too).

The structured baseline (:class:`StructuredBaseline`) appears twice: with the views' true
category and material (the ceiling of a recogniser plus the measured box) and, for each run with
label heads, with the labels that run predicts. Runs trained with ``exclude_categories`` get a
transfer table: ALDE on the categories they trained on and on those they never saw.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from masslift.benchmarks.baselines import (
    BoxDensityBaseline,
    MedianMassBaseline,
    StructuredBaseline,
    visible_box,
)
from masslift.benchmarks.mass_table import (
    category_table,
    main_table,
    per_category,
    summarize_predictor,
    transfer_table,
    uncertainty_row,
    uncertainty_table,
)
from masslift.benchmarks.plots import plot_cumulative_alde, plot_pred_vs_true, plot_reliability
from masslift.benchmarks.report import write_report
from masslift.core.stats import DEFAULT_RESAMPLES
from masslift.estimator.mass_categories import (
    HIDDEN_CONTENTS,
    breakdown_markdown,
    dataset_floors,
    mass_breakdown,
)
from masslift.fileio import atomic_write_text, derive_seed, to_jsonable


@dataclass(frozen=True)
class MassBenchConfig:
    """Settings of one ``bench mass`` run (the CLI fills these)."""

    data: Path
    out: Path
    runs: tuple[Path, ...] = ()
    baselines: bool = True
    seed: int = 0
    # Views per predict() call; bigger batches amortise the per-call overhead of DenseNet.
    batch_size: int = 16
    # Training views used to fit the box-density and structured baselines (a seeded subset:
    # the fits are stable long before all views are read, and reading the views is the fit's
    # cost; the structured model has ~40 coefficients).
    fit_views: int = 1500
    n_resamples: int = DEFAULT_RESAMPLES
    # A metric `masslift depth train` run: every true-depth run is also scored on its
    # predicted depth (a row "VARIANT (predicted depth)").
    predicted_depth: Path | None = None
    progress: bool = True
    command: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if self.batch_size < 1 or self.fit_views < 1 or self.n_resamples < 1:
            raise ValueError(
                f"batch_size, fit_views and n_resamples must be >= 1, got {self.batch_size}, "
                f"{self.fit_views}, {self.n_resamples}"
            )
        if not self.runs and not self.baselines:
            raise ValueError("bench mass: nothing to evaluate (no --runs and baselines disabled)")


@dataclass
class _Predictor:
    name: str
    kind: str  # "estimator" or "baseline"
    predict_batch: Callable[[list[dict[str, Any]], Sequence[int]], np.ndarray]  # items, indices
    source: str  # checkpoint path or a description of the fit
    masses: dict[int, float] = field(default_factory=dict)  # view index -> kg
    failures: list[dict[str, str]] = field(default_factory=list)
    # view index -> {"sigma_log", "category", "material"}, for runs with those heads
    extras: dict[int, dict[str, Any]] = field(default_factory=dict)
    family: str = "none"  # the run's uncertainty head
    excluded: tuple[str, ...] = ()  # categories it never saw (a run's, or the baselines' fit)
    reads_depth: bool = True  # False for an estimator without a point encoder


def _estimator_predictor(run: Path, taken: set[str], depth_source: str | None = None) -> _Predictor:
    """A run's predictor; with ``depth_source`` ("predicted:RUN") it sees that depth instead
    of its own (a true-depth model on predicted depth: the RGB-only row)."""
    from masslift.estimator.inference import MassEstimator
    from masslift.estimator.runs import resolve_checkpoint

    ckpt = resolve_checkpoint(run)
    est = MassEstimator.from_checkpoint(ckpt, depth_source=depth_source)
    name = est.config.model.label  # the variant, named after a non-DenseNet encoder
    if est.config.depth_source != "true" or depth_source is not None:
        name += " (predicted depth)"
    if name in taken:  # two runs of one variant: tell them apart by folder
        name = f"{name} ({ckpt.parent.name})"

    predictor = _Predictor(
        name,
        "estimator",
        lambda items, indices: np.empty(0),  # replaced by predict below
        str(ckpt),
        family=est.config.model.heads.uncertainty,
        excluded=est.config.exclude_categories,
        reads_depth=est.model.points is not None,
    )

    def predict(items: list[dict[str, Any]], indices: Sequence[int]) -> np.ndarray:
        stack = [np.stack([it[k] for it in items]) for k in ("rgb", "depth_m", "K", "mask")]
        details = est.predict_details(*stack)
        for row, i in enumerate(indices):
            extra: dict[str, Any] = {
                k: details[k][row] for k in ("sigma_log", "category", "material") if k in details
            }
            if extra:
                predictor.extras[int(i)] = extra
        return np.asarray(details["mass_kg"], dtype=np.float64)  # (B,)

    predictor.predict_batch = predict
    return predictor


def _baseline_predictor(model: MedianMassBaseline | BoxDensityBaseline, source: str) -> _Predictor:
    def predict(items: list[dict[str, Any]], indices: Sequence[int]) -> np.ndarray:
        return np.array([model.predict(it["depth_m"], it["K"], it["mask"]) for it in items])

    return _Predictor(model.name, "baseline", predict, source)


STRUCTURED_TRUE = "structured (true labels)"


def _structured_predictor(model: StructuredBaseline, boxes: dict[int, Any]) -> _Predictor:
    """The structured model with the test views' true labels; keeps each view's box in
    ``boxes`` for the rows fed with a run's predicted labels."""

    def predict(items: list[dict[str, Any]], indices: Sequence[int]) -> np.ndarray:
        found = [visible_box(it["depth_m"], it["K"], it["mask"]) for it in items]
        boxes.update(zip((int(i) for i in indices), found, strict=True))
        labels = [(it["category"], it["material"]) for it in items]
        return model.predict_many(found, *zip(*labels, strict=True))

    source = (
        f"ridge fit on {model.n_fit_views} training views: ln m ~ ln box extents + "
        f"{len(model.categories)} categories + {len(model.materials)} materials"
    )
    return _Predictor(STRUCTURED_TRUE, "baseline", predict, source)


def fit_baselines(
    train, fit_views: int, seed: int, progress: bool, exclude: Sequence[str] = ()
) -> tuple[list[_Predictor], StructuredBaseline, dict[int, Any]]:
    """The median-mass, box-density and structured baselines fitted on the training split
    ``train`` (without the ``exclude``d categories, which the runs never saw either); returns
    the predictors, the structured model and the dict its predictor fills with test boxes."""
    from tqdm import tqdm

    objects = train.objects
    objects = objects[~objects["category"].isin(list(exclude))]
    median = MedianMassBaseline.fit(objects["mass_kg"].to_numpy())
    rng = np.random.default_rng(derive_seed(seed, "box-density-fit"))
    allowed = np.flatnonzero(~np.isin(train.views["category"].to_numpy(), list(exclude)))
    picks = np.sort(rng.choice(allowed, size=min(fit_views, len(allowed)), replace=False))
    fit = []
    for i in tqdm(picks, desc="fit baselines", disable=not progress):
        it = train[int(i)]
        try:
            box = visible_box(it["depth_m"], it["K"], it["mask"])
        except ValueError:
            continue  # too few object pixels: unpredictable at test time too
        fit.append((box, it["category"], it["material"], float(it["mass_kg"])))
    if not fit:
        raise ValueError("bench mass: no training view gave a usable box for the baselines")
    boxes_, cats, mats, masses = zip(*fit, strict=True)
    box_density = BoxDensityBaseline.from_boxes(boxes_, masses)
    structured = StructuredBaseline.fit(boxes_, cats, mats, masses)
    test_boxes: dict[int, Any] = {}
    predictors = [
        _baseline_predictor(
            median, f"median of {len(objects)} training objects: {median.mass_kg:.4g} kg"
        ),
        _baseline_predictor(
            box_density,
            f"{box_density.n_fit_views} training views: "
            f"{box_density.density_kg_m3:.4g} kg/m^3 x box volume",
        ),
        _structured_predictor(structured, test_boxes),
    ]
    return predictors, structured, test_boxes


def _with_predicted_labels(
    structured: StructuredBaseline, boxes: dict[int, Any], run: _Predictor
) -> _Predictor | None:
    """The structured baseline fed ``run``'s predicted labels (None if it predicts none)."""
    views = sorted(i for i, e in run.extras.items() if "category" in e and i in boxes)
    if not views:
        return None
    out = _Predictor(
        f"structured (labels of {run.name})",
        "baseline",
        lambda items, indices: np.empty(0),
        f"{STRUCTURED_TRUE} with the category and material {run.name} predicts",
        excluded=run.excluded,
    )
    masses = structured.predict_many(
        [boxes[i] for i in views],
        [run.extras[i]["category"] for i in views],
        [run.extras[i]["material"] for i in views],
    )
    out.masses = dict(zip(views, masses.tolist(), strict=True))
    return out


def _run_batch(pred: _Predictor, indices: Sequence[int], items: list[dict[str, Any]]) -> None:
    try:
        masses = pred.predict_batch(items, indices)
        results = list(zip(indices, items, masses, strict=True))
    except ValueError:
        # One bad view fails the whole batch call; retry view by view to isolate it.
        results = []
        for i, it in zip(indices, items, strict=True):
            try:
                results.append((i, it, float(pred.predict_batch([it], [i])[0])))
            except ValueError as e:
                pred.failures.append(
                    {"object_id": str(it["object_id"]), "view": str(it["view"]), "error": str(e)}
                )
    for i, it, m in results:
        if np.isfinite(m) and m > 0:
            pred.masses[int(i)] = float(m)
        else:
            pred.failures.append(
                {"object_id": str(it["object_id"]), "view": str(it["view"]), "error": f"mass {m}"}
            )


def _views_of(sub: pd.DataFrame, pred_col: str, p: _Predictor) -> pd.DataFrame:
    """``p``'s columns of the scored views, named as :func:`mass_breakdown` reads them."""
    views = sub[["object_id", "category", "material", "mass_kg"]].assign(pred_mass_kg=sub[pred_col])
    if p.family != "none":
        views["pred_sigma_log"] = sub[f"sigma_{p.name}"]
    return views


def run_mass_bench(cfg: MassBenchConfig) -> dict[str, Any]:
    """Evaluate every run and baseline on ``cfg.data``'s test split; write the outputs."""
    from tqdm import tqdm

    from masslift.datagen.reader import RGBDDataset

    t0 = time.perf_counter()
    test = RGBDDataset(cfg.data, split="test")
    if len(test) == 0:
        raise ValueError(f"{cfg.data}: the test split has no views")
    predictors: list[_Predictor] = []
    for run in cfg.runs:
        predictors.append(_estimator_predictor(Path(run), {p.name for p in predictors}))
        # Runs without a point encoder read no depth: the same numbers again, not a row.
        reads_depth = predictors[-1].reads_depth
        if (
            cfg.predicted_depth is not None
            and reads_depth
            and "(predicted" not in predictors[-1].name
        ):
            source = f"predicted:{cfg.predicted_depth.resolve()}"
            taken = {p.name for p in predictors}
            predictors.append(_estimator_predictor(Path(run), taken, source))
    excluded = sorted({c for p in predictors for c in p.excluded})
    structured = test_boxes = None
    if cfg.baselines:
        fitted, structured, test_boxes = fit_baselines(
            RGBDDataset(cfg.data, split="train"), cfg.fit_views, cfg.seed, cfg.progress, excluded
        )
        for p in fitted:
            p.excluded = tuple(excluded)
        predictors += fitted

    labels = []
    order = np.arange(len(test))
    for start in tqdm(
        range(0, len(test), cfg.batch_size), desc="bench mass", disable=not cfg.progress
    ):
        idx = order[start : start + cfg.batch_size].tolist()
        items = [test[i] for i in idx]
        labels += [
            {k: it[k] for k in ("object_id", "view", "category", "material")}
            | {"mass_kg": float(it["mass_kg"])}
            for it in items
        ]
        for p in predictors:
            _run_batch(p, idx, items)

    if structured is not None and test_boxes is not None:
        runs = [p for p in predictors if p.kind == "estimator"]
        predictors += [q for r in runs if (q := _with_predicted_labels(structured, test_boxes, r))]

    table = pd.DataFrame(labels)
    results: dict[str, Any] = {"summary": {}, "per_category": {}, "predictors": {}}
    series_pred, series_alde = {}, {}
    cols = {p.name: f"pred_{p.name}" for p in predictors}
    for p in predictors:
        table[cols[p.name]] = pd.Series(p.masses, dtype=np.float64).reindex(range(len(table)))
        results["predictors"][p.name] = {
            "kind": p.kind,
            "source": p.source,
            "n_failed": len(p.failures),
            "failures": p.failures,
        }
        if p.family != "none":
            sigma = {i: e["sigma_log"] for i, e in p.extras.items()}
            table[f"sigma_{p.name}"] = pd.Series(sigma, dtype=np.float64).reindex(range(len(table)))
    # Every row of the table is computed on the same views: those all predictors could handle
    # (a view without depth, e.g. of glass, defeats the depth-based models but not the median).
    common = table[list(cols.values())].notna().all(axis=1).to_numpy()
    if not common.any():
        raise RuntimeError("bench mass: no test view that every predictor could handle")
    sub = table[common]
    true, groups, cats = (
        sub["mass_kg"].to_numpy(),
        sub["object_id"].tolist(),
        sub["category"].tolist(),
    )
    for p in predictors:
        pred = sub[cols[p.name]].to_numpy()
        results["summary"][p.name] = summarize_predictor(
            true, pred, groups, cfg.seed, p.name, cfg.n_resamples
        )
        results["per_category"][p.name] = per_category(true, pred, cats, groups)
        series_pred[p.name] = (true, pred)
        series_alde[p.name] = np.abs(np.log(pred) - np.log(true))
    # Where each run's error is, from the dataset's own object records (shell floors).
    floors = dataset_floors(cfg.data, sub["object_id"].unique())
    results["hidden_contents"] = {c: h.reason for c, h in HIDDEN_CONTENTS.items()}
    results["breakdown"] = {
        p.name: mass_breakdown(_views_of(sub, cols[p.name], p), p.family, floors)
        for p in predictors
        if p.kind == "estimator"
    }
    results["n_common_views"] = int(common.sum())
    results["n_excluded_views"] = int((~common).sum())
    uncertain = [p for p in predictors if p.family != "none"]
    results["uncertainty"] = {
        p.name: uncertainty_row(sub, cols[p.name], f"sigma_{p.name}", p.family) for p in uncertain
    }
    results["transfer"] = {"excluded_categories": excluded}
    if excluded:
        unseen = sub["category"].isin(excluded).to_numpy()
        # Only predictors that never saw any of these categories: for a run trained on them
        # the "held-out" column would not be held out.
        for p in (p for p in predictors if set(excluded) <= set(p.excluded)):
            results["transfer"][p.name] = {
                part: summarize_predictor(
                    true[sel], sub[cols[p.name]].to_numpy()[sel], np.asarray(groups)[sel],
                    cfg.seed, f"{p.name}/{part}", cfg.n_resamples,
                ) if sel.any() else None
                for part, sel in (("seen", ~unseen), ("unseen", unseen))
            }  # fmt: skip

    out = Path(cfg.out)
    atomic_write_text(out / "predictions.csv", table.to_csv(index=False, float_format="%.6g"))
    plot_pred_vs_true(out / "pred_vs_true.png", series_pred)
    plot_cumulative_alde(out / "cumulative_alde.png", series_alde)
    if uncertain:
        plot_reliability(
            out / "reliability.png",
            {p.name: results["uncertainty"][p.name]["reliability"] for p in uncertain},
        )
    n_obj = sub["object_id"].nunique()
    for row in results["uncertainty"].values():
        row["reliability"] = [list(map(float, a)) for a in row["reliability"]]
    results["n_views_left_out"] = int((~common).sum())
    settings = {
        "data": str(cfg.data),
        "runs": [str(r) for r in cfg.runs],
        "baselines": cfg.baselines,
        "seed": cfg.seed,
        "fit_views": cfg.fit_views,
        "n_resamples": cfg.n_resamples,
        "n_test_views": len(table),
        "n_test_objects": int(n_obj),
        "n_scored_views": len(sub),
        "predictors": list(results["summary"]),  # the table's row order
    }
    markdown = mass_markdown(to_jsonable(results), settings)
    write_report(
        out,
        "mass",
        settings=settings,
        results=results,
        markdown=markdown,
        wall_s=time.perf_counter() - t0,
        command=cfg.command,
    )
    return {"results": results, "markdown": markdown, "out": out}


def mass_markdown(results: dict[str, Any], settings: dict[str, Any]) -> str:
    """mass.md from a run's results and settings (as mass.json stores them)."""
    from masslift.benchmarks.report import in_order

    order = settings["predictors"]
    results = results | {
        k: in_order(results[k], order)
        for k in ("summary", "per_category", "uncertainty", "predictors")
    }
    results["transfer"] = in_order(results["transfer"], ["excluded_categories", *order])
    markdown = (
        f"### Mass estimation on held-out objects ({settings['n_scored_views']} views of "
        f"{settings['n_test_objects']} objects)\n\n"
        + main_table(results["summary"])
        + "\nALDE and q intervals: 95% bootstrap over objects.\n\n"
        + "### Per category: ALDE (q)\n\n"
        + category_table(results["per_category"])
        # Reports written before the breakdown existed have none.
        + "".join(
            breakdown_markdown(b, name)
            for name, b in (in_order(results.get("breakdown"), order) or {}).items()
        )
        + uncertainty_table(results["uncertainty"])
        + transfer_table(results["transfer"])
    )
    failed = {n: r["n_failed"] for n, r in results["predictors"].items() if r["n_failed"]}
    if failed:
        first = next(r["failures"][0] for r in results["predictors"].values() if r["failures"])
        markdown += (
            f"\n{results['n_views_left_out']} of {settings['n_test_views']} test views are left "
            "out of every row because a predictor could not handle them ("
            + ", ".join(f"{n}: {k}" for n, k in failed.items())
            + f"; first: {first['object_id']}/{first['view']}: {first['error']}).\n"
        )
    return markdown
