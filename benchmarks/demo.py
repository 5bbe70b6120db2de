"""``masslift demo``: the whole pipeline in one command, resumable, with stage timings.

Stages (each one is a ``masslift`` command run in-process, printed so that a newcomer sees the
commands a researcher would type):

1. ``assets build``: procedural objects (nothing downloaded);
2. ``datagen``: the simulated-Kinect RGB-D dataset with an object-level train/test split, and
   (``tabletop``) the same objects standing on the table seen from robot-mounted cameras;
3. ``train`` for each variant (``densenet+pointnet`` and ``densenet``, the RGB-only row) on
   both renders, so the estimator has seen the kind of view the robot will give it;
4. ``bench mass``: the mass table on the held-out objects, with baselines and plots;
5. ``bench grasp``: grasp success with oracle, noisy-oracle, estimator, constant, the best
   fixed grip force (chosen on the training objects) and no prior, on the held-out objects,
   the headroom table and the success-vs-prior-error plot;
6. ``bench grasp --safety-factor S`` for each of the profile's ``safety_factors``: the same
   episodes for oracle, estimators and constant with a larger grip margin (the controller's
   default s = 2 is tuned for an exact mass; an estimator's under-estimates need more);
7. ``bench grasp --grip-z best`` (``risk_aware``): the same episodes with the risk-aware grip,
   F from m exp(z sigma) at the z each prior does best with on the training objects, next to
   the best fixed force and no prior: the comparison a user of the estimator's sigma makes.

``<out>/demo_state.json`` records each finished stage with its exact command; rerunning skips
a stage whose command is unchanged (and every command resumes its own partial work, so an
interrupted stage continues rather than restarts). ``<out>/summary.md`` gathers the two tables
and the stage times at the end.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from masslift.fileio import atomic_write_json, atomic_write_text, read_json

STATE_FILE = "demo_state.json"


@dataclass(frozen=True)
class DemoProfile:
    """Sizes of one demo run; ``default`` fits 15 minutes on 2 CPU cores."""

    name: str
    n_objects: int
    test_fraction: float
    variants: tuple[str, ...]
    preset: str
    grasp_episodes: int  # per prior
    noisy_sigmas: tuple[float, ...]  # noisy-oracle priors that trace the success curve
    # Per candidate force of fixed:best, on the training objects: enough to rank forces ~1.6x
    # apart, a fraction of the evaluation's cost.
    grasp_tune_episodes: int = 40
    epochs: int | None = None  # None: the preset's own
    # Extra grasp runs with these controller safety factors (oracle, estimators, constant).
    safety_factors: tuple[float, ...] = ()
    budget_min: float | None = None  # printed next to the measured wall time
    # Also render the objects on the table from robot-mounted cameras and train on both sets:
    # the grasp benchmark runs the estimator on the robot's view, not on turntable views.
    tabletop: bool = True
    # Also run the risk-aware grip study (stage 7). At s = 2 alone the demo's estimator slips
    # where its mass is low and falls below maximum force; its sigma is what fixes that.
    risk_aware: bool = True

    def __post_init__(self) -> None:
        if self.n_objects < 4:
            raise ValueError(f"DemoProfile {self.name}: need at least 4 objects")
        if not (0.0 < self.test_fraction < 1.0):
            raise ValueError(f"DemoProfile {self.name}: test_fraction must be in (0, 1)")
        if not self.variants or self.grasp_episodes < 1:
            raise ValueError(f"DemoProfile {self.name}: need variants and grasp episodes")


PROFILES = {
    # 120 objects with 20% held out: 96 training objects train the cpu preset's models, and 24
    # held-out objects give the grasp benchmark distinct objects to fail on. 80 episodes per
    # prior keep the Wilson intervals near +-0.1; the stage times are in benchmarks/RESULTS.md.
    "default": DemoProfile(
        name="default",
        n_objects=120,
        test_fraction=0.2,
        variants=("densenet+pointnet", "densenet"),
        preset="cpu",
        grasp_episodes=80,
        noisy_sigmas=(0.1, 0.3, 0.5, 1.0),
        safety_factors=(3.0,),
        budget_min=15.0,
    ),
    # A larger run: at least 300 training and 100 held-out objects (440 objects, a quarter
    # held out, leaves margin for objects the renderer rejects), all five variants at the cpu
    # preset, 200 grasp episodes per prior, the s = 3 and risk-aware studies.
    "large": DemoProfile(
        name="large",
        n_objects=440,
        test_fraction=0.25,
        variants=(
            "densenet+pointnet",
            "densenet",
            "densenet+dgcnn",
            "densenet+pointtransformer",
            "densenet+pointnet+foldingnet",
        ),
        preset="cpu",
        grasp_episodes=200,
        noisy_sigmas=(0.1, 0.3, 0.5, 1.0),
        safety_factors=(3.0,),
    ),
    # The paper's sizes: every variant, 224 px, 25 epochs; about a thousand objects.
    "full": DemoProfile(
        name="full",
        n_objects=1000,
        test_fraction=0.1,
        variants=(
            "densenet+pointnet",
            "densenet",
            "densenet+dgcnn",
            "densenet+pointtransformer",
            "densenet+pointnet+foldingnet",
        ),
        preset="paper",
        grasp_episodes=200,
        noisy_sigmas=(0.1, 0.3, 0.5, 1.0),
    ),
}


def _slug(variant: str) -> str:
    return variant.replace("+", "_")


def _cmd(words: str, **options: Any) -> list[str]:
    """``_cmd("bench mass", data=p, runs=[a, b], no_progress=True)`` -> argv; paths may hold
    spaces (only ``words`` is split); ``True`` is a bare flag, ``False``/``None`` is left out."""
    argv = words.split()
    for key, value in options.items():
        flag = "--" + key.replace("_", "-")
        if value is True:
            argv.append(flag)
        elif isinstance(value, list | tuple):
            argv += [flag, *map(str, value)]
        elif value is not None and value is not False:
            argv += [flag, str(value)]
    return argv


def demo_stages(
    profile: DemoProfile, out: Path, seed: int, workers: int, progress: bool
) -> list[tuple[str, list[str]]]:
    """``[(stage name, argv)]`` of the whole demo (argv without the leading ``masslift``)."""
    objects, data = out / "objects", out / "data"
    runs = [out / "runs" / _slug(v) for v in profile.variants]
    quiet = not progress
    stages = [
        ("objects", _cmd("assets build", source="procedural", count=profile.n_objects, seed=seed,
                         out=objects, workers=workers, no_progress=quiet)),
        ("dataset", _cmd("datagen", objects=objects, out=data, seed=seed,
                         test_fraction=profile.test_fraction, workers=workers, no_progress=quiet)),
    ]  # fmt: skip
    train_data = [data]
    if profile.tabletop:
        table = out / "table"
        train_data.append(table)
        stages.append(
            ("tabletop dataset", _cmd("datagen", objects=objects, out=table, scene="tabletop",
                                      seed=seed, test_fraction=profile.test_fraction,
                                      workers=workers, no_progress=quiet))
        )  # fmt: skip
    for variant, run in zip(profile.variants, runs, strict=True):
        stages.append(
            (f"train {variant}", _cmd("train", data=train_data, model=variant, preset=profile.preset,
                                      out=run, seed=seed, epochs=profile.epochs, no_progress=quiet))
        )  # fmt: skip
    stages.append(
        ("bench mass", _cmd("bench mass", data=data, runs=runs, out=out / "mass", seed=seed,
                            no_progress=quiet))
    )  # fmt: skip
    priors = ["oracle", *(f"noisy:{s!r}" for s in profile.noisy_sigmas), "constant",
              "fixed:best", "none"]  # fmt: skip
    stages.append(
        ("bench grasp", _cmd("bench grasp", objects=objects, data=data, priors=priors, runs=runs,
                             episodes=profile.grasp_episodes, seed=seed, workers=workers,
                             tune_episodes=profile.grasp_tune_episodes, out=out / "grasp",
                             no_progress=quiet))
    )  # fmt: skip
    for factor in profile.safety_factors:
        stages.append(
            (f"bench grasp s={factor:g}", _cmd("bench grasp", objects=objects, data=data,
                                               priors=["oracle", "constant"], runs=runs,
                                               episodes=profile.grasp_episodes, seed=seed,
                                               workers=workers, safety_factor=factor,
                                               out=out / f"grasp_s{factor:g}", no_progress=quiet))
        )  # fmt: skip
    if profile.risk_aware:
        stages.append(
            ("bench grasp z=best", _cmd("bench grasp", objects=objects, data=data,
                                        priors=["oracle", "constant", "fixed:best", "none"],
                                        runs=runs, episodes=profile.grasp_episodes, seed=seed,
                                        workers=workers, grip_z="best",
                                        tune_episodes=profile.grasp_tune_episodes,
                                        out=out / "grasp_zbest", no_progress=quiet))
        )  # fmt: skip
    return stages


def estimator_story(mass_json: dict[str, Any], grasp_json: dict[str, Any]) -> str:
    """Markdown: each estimator's error on the dataset's views (bench mass) next to its error
    as a prior on the robot's own Kinect view (bench grasp), and what that does to grasping.

    A gap between the two ALDE columns is the domain gap between the training views and the
    robot's view (viewpoint, lighting, table); a gap in success to the oracle that the prior
    ALDE explains follows the noisy-oracle curve.
    """
    from masslift.benchmarks.report import format_ci, markdown_table

    mass = mass_json["results"]["summary"]
    grasp = grasp_json["results"]["summary"]
    rows = []
    for label, g in grasp.items():
        if g.get("kind") != "estimator":
            continue
        variant = label.removeprefix("estimator ")
        m = mass.get(variant, {})
        gap = g.get("success_gap_to_oracle", {})
        rows.append(
            [
                variant,
                m.get("alde"),
                m.get("q"),
                g["prior_alde"]["mean"],
                g["prior_within_2x"]["rate"],
                format_ci(g["success"]["rate"], g["success"]["lo"], g["success"]["hi"], 2),
                f"{gap['diff']:+.2f} [{gap['lo']:+.2f}, {gap['hi']:+.2f}]" if gap else "-",
            ]
        )
    if not rows:
        return ""
    header = [
        "estimator",
        "ALDE, dataset views",
        "q, dataset views",
        "ALDE, robot's view",
        "q, robot's view",
        "grasp success",
        "success - oracle's",
    ]
    return markdown_table(header, rows)


def _first_table(md_path: Path) -> str:
    """A grasp report's main table and its paired gap-to-oracle line."""
    lines = md_path.read_text().splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("|"))
    end = next((i for i in range(start, len(lines)) if not lines[i].startswith("|")), len(lines))
    gaps = [ln for ln in lines if ln.startswith("Success minus")]
    return "\n".join([*lines[start:end], "", *gaps]) + "\n\n"


def _run_stage(argv: Sequence[str]) -> None:
    from masslift.cli import main

    rc = main(list(argv))
    if rc != 0:
        raise RuntimeError(
            f"stage `masslift {' '.join(argv)}` failed (exit {rc}); fix the error above and "
            "rerun the demo: finished stages are reused"
        )


def run_demo(
    profile: DemoProfile, out: Path, seed: int = 0, workers: int = 2, progress: bool = True
) -> dict[str, Any]:
    """Run (or resume) every stage; print the tables and where the results are."""
    from masslift.benchmarks.report import markdown_table
    from masslift.core.machine import machine_info, machine_line

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    state_path = out / STATE_FILE
    state = read_json(state_path) if state_path.is_file() else {"stages": {}}
    t_start = time.perf_counter()
    timings = []
    for name, argv in demo_stages(profile, out, seed, workers, progress):
        done = state["stages"].get(name)
        if done is not None and done.get("argv") == argv:
            print(f"[demo] {name}: done before ({done['wall_s']:.0f} s), reused")
            timings.append((name, done["wall_s"], "reused"))
            continue
        print(f"\n[demo] {name}: masslift {' '.join(argv)}", flush=True)
        t0 = time.perf_counter()
        _run_stage(argv)
        wall = time.perf_counter() - t0
        state["stages"][name] = {"argv": argv, "wall_s": wall}
        atomic_write_json(state_path, state)
        timings.append((name, wall, "ran"))
        print(f"[demo] {name}: {wall:.0f} s", flush=True)
    total = time.perf_counter() - t_start
    ran = sum(w for _, w, how in timings if how == "ran")
    all_stages = sum(w for _, w, _ in timings)

    mass_md = (out / "mass" / "mass.md").read_text()
    grasp_md = (out / "grasp" / "grasp.md").read_text()
    story = estimator_story(
        read_json(out / "mass" / "mass.json"), read_json(out / "grasp" / "grasp.json")
    )
    studies = "".join(
        f"## Grasp success with safety factor s = {f:g}\n\n"
        + _first_table(out / f"grasp_s{f:g}" / "grasp.md")
        for f in profile.safety_factors
    )
    if profile.risk_aware:
        studies += "## Grasp success with the risk-aware grip (z tuned on the training objects)\n\n"
        studies += _first_table(out / "grasp_zbest" / "grasp.md")
    stage_table = markdown_table(
        ["stage", "wall s", ""], [[n, round(w, 1), how] for n, w, how in timings]
    )
    machine = machine_info()
    budget = f" (budget {profile.budget_min:.0f} min)" if profile.budget_min else ""
    summary = (
        f"# masslift demo ({profile.name} profile)\n\n"
        f"Machine: {machine_line(machine)}\n\n"
        f"All stages: {all_stages / 60:.1f} min{budget}; this invocation: {total / 60:.1f} min.\n\n"
        f"## Stage times\n\n{stage_table}\n## Mass estimation\n\n{mass_md}\n"
        f"## Grasp success\n\n{grasp_md}\n"
        f"## The estimators on the dataset and on the robot\n\n{story}\n"
        f"{studies}"
        "## Figures\n\n"
        "- mass/pred_vs_true.png, mass/cumulative_alde.png\n"
        "- grasp/success_vs_prior_alde.png\n"
    )
    atomic_write_text(out / "summary.md", summary)
    atomic_write_json(
        out / "demo.json",
        {
            "profile": profile.name,
            "seed": seed,
            "stages": [{"stage": n, "wall_s": w, "status": how} for n, w, how in timings],
            "all_stages_s": all_stages,
            "this_run_s": total,
            "ran_s": ran,
            "machine": machine,
        },
    )
    print("\n" + "=" * 78)
    print(f"## Mass estimation (held-out objects)\n\n{mass_md}")
    print(f"## Grasp success\n\n{grasp_md}")
    if story:
        print(f"## The estimators on the dataset views and on the robot's view\n\n{story}")
    if studies:
        print(studies)
    print(f"## Stage times\n\n{stage_table}")
    print(f"All stages: {all_stages / 60:.1f} min{budget}.")
    print(f"\nResults are in {out}/:")
    print(f"  {out}/summary.md           both tables and the stage times")
    print(
        f"  {out}/mass/                mass.md, mass.json, predictions.csv, pred_vs_true.png, cumulative_alde.png"
    )
    print(
        f"  {out}/grasp/               grasp.md, grasp.json, success_vs_prior_alde.png, episodes/"
    )
    print(f"  {out}/runs/<variant>/      trained checkpoints (final.pt) and training logs")
    print(f"  {out}/data/, {out}/objects/  the dataset and the object library")
    return {"timings": timings, "summary": summary, "out": out}
