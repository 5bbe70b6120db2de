"""``masslift demo``: the whole pipeline in one command, resumable, with stage timings.

Stages (each one a library call, printed as the ``masslift`` command that does the same, so
that a newcomer sees the commands a researcher would type):

1. ``assets build``: procedural objects (nothing downloaded);
2. ``datagen``: the simulated-Kinect RGB-D dataset with an object-level train/test split, and
   (``tabletop``) the same objects standing on the table seen from robot-mounted cameras;
3. ``train`` for each variant (``densenet+pointnet`` and ``densenet``, the RGB-only row) on
   both renders, so the estimator has seen the kind of view the robot will give it;
4. ``bench mass``: the mass table on the held-out objects, with baselines and plots;
5. ``bench grasp``: grasp success with oracle, noisy-oracle, estimator, constant, the best
   fixed grip force (chosen on the training objects) and no prior, on the held-out objects,
   the headroom table and the success-vs-prior-error plot (``grip_z="best"``: risk-aware, as
   in stage 7; the default profile's);
6. ``bench grasp --safety-factor S`` for each of the profile's ``safety_factors``: the same
   episodes for oracle, estimators and constant with a larger grip margin (the controller's
   default s = 2 is tuned for an exact mass; an estimator's under-estimates need more);
7. ``bench grasp --grip-z best`` (``risk_aware``): the same episodes with the risk-aware grip,
   F from m exp(z sigma) at the z each prior does best with on the training objects, next to
   the best fixed force and no prior: the comparison a user of the estimator's sigma makes.

``<out>/demo_state.json`` records each finished stage with its exact command; rerunning skips
a stage whose command is unchanged (and every stage resumes its own partial work, so an
interrupted stage continues rather than restarts). The tables are rendered from the stages'
JSON results; ``<out>/summary.md`` gathers them and the stage times at the end.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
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
    max_steps: int | None = None  # None: the preset's own step budget
    # The procedural preset of the objects (masslift.assets.procedural.PRESETS).
    library: str = "default"
    # Extra grasp runs with these controller safety factors (oracle, estimators, constant).
    safety_factors: tuple[float, ...] = ()
    budget_min: float | None = None  # printed next to the measured wall time
    # Also render the objects on the table from robot-mounted cameras and train on both sets:
    # the grasp benchmark runs the estimator on the robot's view, not on turntable views.
    tabletop: bool = True
    # Also run the risk-aware grip study (stage 7). At s = 2 alone the demo's estimator slips
    # where its mass is low and falls below maximum force; its sigma is what fixes that.
    risk_aware: bool = True
    # "best": the main grasp stage itself grips risk-aware, each sigma-carrying prior at the z
    # it does best with on the training objects (one stage instead of stages 5 and 7).
    grip_z: str | None = None

    def __post_init__(self) -> None:
        if self.n_objects < 4:
            raise ValueError(f"DemoProfile {self.name}: need at least 4 objects")
        if not (0.0 < self.test_fraction < 1.0):
            raise ValueError(f"DemoProfile {self.name}: test_fraction must be in (0, 1)")
        if not self.variants or self.grasp_episodes < 1:
            raise ValueError(f"DemoProfile {self.name}: need variants and grasp episodes")


PROFILES = {
    # The household library, where the grip force that suits one object crushes or drops
    # another (the best fixed force lifts ~0.75 where the oracle lifts ~0.97): 400 objects with
    # a quarter held out, so the estimator trains on ~300 objects' turntable and robot views
    # and the grasp benchmark's 100 paired episodes per prior put a paired interval on its
    # margin over the best fixed force. One variant at the cpu preset, whose epoch cap ends the
    # run on this many views; the stage times are in benchmarks/RESULTS.md.
    "default": DemoProfile(
        name="default",
        n_objects=400,
        test_fraction=0.25,
        variants=("densenet+pointnet",),
        preset="cpu",
        grasp_episodes=100,
        noisy_sigmas=(0.3, 1.0),
        budget_min=15.0,
        library="household",
        risk_aware=False,
        # At z = 0 its slips on boxes and bottles whose contents it cannot see (prior < half
        # the mass) tie it with the best fixed force; its sigma covers them.
        grip_z="best",
    ),
    # The earlier demo: the default library's 120 objects, two variants, the s = 3 and
    # risk-aware studies (there the estimator needs its sigma to beat maximum force).
    "classic": DemoProfile(
        name="classic",
        n_objects=120,
        test_fraction=0.2,
        variants=("densenet+pointnet", "densenet"),
        preset="cpu",
        grasp_episodes=80,
        noisy_sigmas=(0.1, 0.3, 0.5, 1.0),
        safety_factors=(3.0,),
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


@dataclass(frozen=True)
class Stage:
    """One step of the demo: the library call, and the ``masslift`` command that does the same
    (argv without the leading ``masslift``: printed, and the key a rerun reuses it by)."""

    name: str
    argv: list[str]
    run: Callable[[], Any]


def _build_objects(n: int, seed: int, library: str, out: Path, workers: int, progress: bool) -> Any:
    from masslift.assets.build import BuildConfig, ProceduralJob, build_library
    from masslift.assets.mesh_import import ImportSettings

    jobs = [ProceduralJob(i, seed, preset=library) for i in range(n)]
    return build_library(jobs, BuildConfig(out, ImportSettings(), workers, progress=progress))


def _datagen(objects: Path, out: Path, config: Any, workers: int, progress: bool) -> Any:
    from masslift.datagen.run import RunOptions, generate_dataset

    options = RunOptions(workers=workers or None, progress=progress)
    return generate_dataset(objects, out, config, options)


def _train(data: list[Path], model: str, out: Path, **options: Any) -> Any:
    import torch

    from masslift.estimator.train import train_run

    torch.set_num_threads(max(1, os.cpu_count() or 1))  # a command's threads: every core
    return train_run(data, model, out, **options)


def _bench(fn_name: str, config: Any) -> Any:
    import torch

    if fn_name == "mass":
        from masslift.benchmarks.mass import run_mass_bench

        torch.set_num_threads(len(os.sched_getaffinity(0)))
        return run_mass_bench(config)
    from masslift.benchmarks.grasp import run_grasp_bench

    return run_grasp_bench(config)


def demo_stages(
    profile: DemoProfile, out: Path, seed: int, workers: int, progress: bool
) -> list[Stage]:
    """The whole demo, stage by stage."""
    from masslift.benchmarks.grasp import ControllerParams, GraspBenchConfig
    from masslift.benchmarks.mass import MassBenchConfig
    from masslift.datagen.generate import DatagenConfig

    objects, data = out / "objects", out / "data"
    runs = [out / "runs" / _slug(v) for v in profile.variants]
    quiet = not progress
    stages = [
        Stage("objects", _cmd("assets build", source="procedural", preset=profile.library,
                              count=profile.n_objects, seed=seed, out=objects, workers=workers,
                              no_progress=quiet),
              partial(_build_objects, profile.n_objects, seed, profile.library, objects,
                      workers, progress)),
        Stage("dataset", _cmd("datagen", objects=objects, out=data, seed=seed,
                              test_fraction=profile.test_fraction, workers=workers,
                              no_progress=quiet),
              partial(_datagen, objects, data, DatagenConfig(seed=seed,
                      test_fraction=profile.test_fraction), workers, progress)),
    ]  # fmt: skip
    train_data = [data]
    if profile.tabletop:
        table = out / "table"
        train_data.append(table)
        config = DatagenConfig(scene="tabletop", seed=seed, test_fraction=profile.test_fraction)
        stages.append(
            Stage("tabletop dataset", _cmd("datagen", objects=objects, out=table,
                                           scene="tabletop", seed=seed,
                                           test_fraction=profile.test_fraction, workers=workers,
                                           no_progress=quiet),
                  partial(_datagen, objects, table, config, workers, progress))
        )  # fmt: skip
    for variant, run in zip(profile.variants, runs, strict=True):
        stages.append(
            Stage(f"train {variant}", _cmd("train", data=train_data, model=variant,
                                           preset=profile.preset, out=run, seed=seed,
                                           epochs=profile.epochs, max_steps=profile.max_steps,
                                           no_progress=quiet),
                  partial(_train, list(train_data), variant, run, preset=profile.preset,
                          seed=seed, epochs=profile.epochs, max_steps=profile.max_steps,
                          progress=progress))
        )  # fmt: skip
    argv = _cmd("bench mass", data=data, runs=runs, out=out / "mass", seed=seed,
                no_progress=quiet)  # fmt: skip
    mass = MassBenchConfig(data=data, out=out / "mass", runs=tuple(runs), seed=seed,
                           progress=progress, command=("masslift", *argv))  # fmt: skip
    stages.append(Stage("bench mass", argv, partial(_bench, "mass", mass)))

    def grasp(name: str, folder: str, priors: list[str], **options: Any) -> Stage:
        words = {"tune_episodes": options.get("tune_episodes"), "grip_z": options.get("grip_z"),
                 "safety_factor": options.get("safety_factor")}  # fmt: skip
        argv = _cmd("bench grasp", objects=objects, data=data, priors=priors, runs=runs,
                    episodes=profile.grasp_episodes, seed=seed, workers=workers,
                    safety_factor=words["safety_factor"], tune_episodes=words["tune_episodes"],
                    grip_z=words["grip_z"], out=out / folder, no_progress=quiet)  # fmt: skip
        config = GraspBenchConfig(
            objects=objects, out=out / folder, priors=tuple(priors), runs=tuple(runs), data=data,
            episodes=profile.grasp_episodes, seed=seed, tune_episodes=options.get("tune_episodes")
            or 0, tune_grip_z=options.get("grip_z") == "best", workers=workers,
            controller=ControllerParams(safety_factor=options.get("safety_factor")),
            progress=progress, command=("masslift", *argv),
        )  # fmt: skip
        return Stage(name, argv, partial(_bench, "grasp", config))

    priors = ["oracle", *(f"noisy:{s!r}" for s in profile.noisy_sigmas), "constant",
              "fixed:best", "none"]  # fmt: skip
    stages.append(grasp("bench grasp", "grasp", priors, tune_episodes=profile.grasp_tune_episodes,
                        grip_z=profile.grip_z))  # fmt: skip
    for factor in profile.safety_factors:
        stages.append(grasp(f"bench grasp s={factor:g}", f"grasp_s{factor:g}",
                            ["oracle", "constant"], safety_factor=factor))  # fmt: skip
    if profile.risk_aware:
        stages.append(grasp("bench grasp z=best", "grasp_zbest",
                            ["oracle", "constant", "fixed:best", "none"], grip_z="best",
                            tune_episodes=profile.grasp_tune_episodes))  # fmt: skip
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
        variant = label.removeprefix("estimator ").split(", z=")[0]  # risk-aware: ", z=1"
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


def estimator_headline(grasp_json: dict[str, Any]) -> str:
    """One line per estimator prior: its success minus the best fixed force's on the same
    episodes, with the paired 95% bootstrap interval (the demo's point: does vision pay?)."""
    lines = []
    for label, g in grasp_json["results"]["summary"].items():
        gap = g.get("success_gap_to_best_fixed")
        if g.get("kind") != "estimator" or not gap:
            continue
        verdict = "beats" if gap["lo"] > 0 else "loses to" if gap["hi"] < 0 else "ties"
        lines.append(
            f"{label} {verdict} the best fixed force: {gap['diff']:+.3f} "
            f"[{gap['lo']:+.3f}, {gap['hi']:+.3f}] (success {g['success']['rate']:.3f}, "
            "paired 95% CI)"
        )
    return "\n".join(lines)


def _first_table(grasp_json: dict[str, Any]) -> str:
    """A grasp run's main table and its paired gap-to-oracle line."""
    from masslift.benchmarks.grasp_report import gap_line
    from masslift.benchmarks.grasp_table import grasp_table
    from masslift.benchmarks.report import in_order

    order = [p["label"] for p in grasp_json["settings"]["priors"]]
    summaries = in_order(grasp_json["results"]["summary"], order) or {}
    return grasp_table(summaries) + "\n" + gap_line(summaries) + "\n"


def _markdown(folder: Path, name: str) -> str:
    """The report of a finished ``bench mass`` or ``bench grasp`` stage, from its JSON."""
    from masslift.benchmarks.grasp_report import grasp_markdown
    from masslift.benchmarks.mass import mass_markdown

    stored = read_json(folder / f"{name}.json")
    render = mass_markdown if name == "mass" else grasp_markdown
    return render(stored["results"], stored["settings"])


def _run_stage(stage: Stage) -> None:
    try:
        stage.run()
    except Exception as e:
        raise RuntimeError(
            f"stage `masslift {' '.join(stage.argv)}` failed ({type(e).__name__}: {e}); fix it "
            "and rerun the demo: finished stages are reused"
        ) from e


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
    for stage in demo_stages(profile, out, seed, workers, progress):
        name, argv = stage.name, stage.argv
        done = state["stages"].get(name)
        if done is not None and done.get("argv") == argv:
            print(f"[demo] {name}: done before ({done['wall_s']:.0f} s), reused")
            timings.append((name, done["wall_s"], "reused"))
            continue
        print(f"\n[demo] {name}: masslift {' '.join(argv)}", flush=True)
        t0 = time.perf_counter()
        _run_stage(stage)
        wall = time.perf_counter() - t0
        state["stages"][name] = {"argv": argv, "wall_s": wall}
        atomic_write_json(state_path, state)
        timings.append((name, wall, "ran"))
        print(f"[demo] {name}: {wall:.0f} s", flush=True)
    total = time.perf_counter() - t_start
    ran = sum(w for _, w, how in timings if how == "ran")
    all_stages = sum(w for _, w, _ in timings)

    mass_md = _markdown(out / "mass", "mass")
    grasp_md = _markdown(out / "grasp", "grasp")
    grasp_json = read_json(out / "grasp" / "grasp.json")
    story = estimator_story(read_json(out / "mass" / "mass.json"), grasp_json)
    headline = estimator_headline(grasp_json)
    studies = "".join(
        f"## Grasp success with safety factor s = {f:g}\n\n"
        + _first_table(read_json(out / f"grasp_s{f:g}" / "grasp.json"))
        for f in profile.safety_factors
    )
    if profile.risk_aware:
        studies += "## Grasp success with the risk-aware grip (z tuned on the training objects)\n\n"
        studies += _first_table(read_json(out / "grasp_zbest" / "grasp.json"))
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
        f"## Grasp success\n\n{grasp_md}\n{headline}\n\n"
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
    if headline:
        print(f"\n{headline}")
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
