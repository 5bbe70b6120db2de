"""``masslift bench grasp``: grasp success of the scripted controller under each mass prior.

Every prior runs the *same* episodes (``masslift.envs.episodes.episode_plan``): episode ``k``
uses object ``k mod n_objects`` (objects sorted by id) and a seed derived from ``(seed, k)``
that fixes the object's pose, the friction and the gripper's start, exactly as ``masslift
rollout --seed S`` would run it. Only the prior (and so the grip force) differs, so differences
between priors are paired comparisons on identical episodes.

Objects are split into training and test objects (``masslift.datagen.split.select_objects``):
with ``--data`` the dataset's split (what an estimator trained on it has seen), without it a
seeded object-level split of ``--objects`` (``test_fraction``). Every prior is evaluated on the
test objects; a bare ``constant`` is the median mass of the training objects (its sigma: their
spread), and ``fixed:best`` and the risk-aware grip's z are tuned on the training objects
(``grasp_tuning``). The report (``grasp_report``) gives the headroom: the oracle's success minus
the best fixed force's and the constant's on the same episodes, what a mass prior can gain here.

Weighing (``weigh:SPEC``, ``masslift.envs.priors``): the prior SPEC in the task's env with the
wrist sensor (``wrist_sensor=True``, the option MassLift-v3 and MassCarry-v2 add; the rest of the
benchmark's settings are kept, so the episodes stay paired with the plain ones up to lift-off),
and a controller that re-grips on the mass posterior after lift-off. ``weigh:fixed:best`` is
the weigh-only condition; its fixed force is tuned with weighing on (``grasp_tuning``). The
report pairs every weighing prior with the weigh-only one and with its plain SPEC.

Episodes run on the episode engine (``run_jobs``: ``workers`` local processes or Ray), stored
under ``<out>/episodes/`` and ``<out>/tuning/`` as they finish, so an interrupted run resumes.
Outputs: ``grasp.json``, ``grasp.md``, ``success_vs_prior_alde.png``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

from masslift.benchmarks.grasp_report import write_outputs
from masslift.benchmarks.grasp_tuning import resolve_fixed_best, tune_grip_z, with_grip_z
from masslift.core.executor import check_executor
from masslift.datagen.noise import NOISE_MODELS
from masslift.datagen.split import select_objects
from masslift.envs.episodes import TASKS, EpisodeJob, episode_plan, run_jobs, scripted_chunk
from masslift.envs.priors import PriorChoice, parse_priors
from masslift.fileio import sha256_file

DEFAULT_PRIORS = (
    "oracle", "noisy:0.1", "noisy:0.3", "noisy:0.5", "noisy:1.0", "constant", "fixed:best", "none",
)  # fmt: skip


@dataclass(frozen=True)
class ControllerParams:
    """The scripted controller's force parameters that a study may vary (the rest: defaults)."""

    safety_factor: float | None = None
    friction_guess: float | None = None
    lift_accel_m_s2: float | None = None
    grip_z: float | None = None  # the risk-aware grip's z, for every prior

    def overrides(self) -> dict[str, float]:
        return {k: v for k, v in asdict(self).items() if v is not None}


@dataclass(frozen=True)
class GraspBenchConfig:
    """Settings of one ``bench grasp`` run (the CLI fills these)."""

    objects: Path
    out: Path
    priors: tuple[str, ...] = DEFAULT_PRIORS
    runs: tuple[Path, ...] = ()  # each adds an estimator prior
    policies: tuple[Path, ...] = ()  # each adds a learned policy (masslift rl train runs)
    data: Path | None = None
    episodes: int = 100  # per prior
    seed: int = 0
    task: str = "lift"  # "lift" (MassLift-v1) or "carry" (MassCarry-v1)
    # Without --data: the share of the library's objects held out for evaluation.
    test_fraction: float = 0.5
    tune_episodes: int = 0  # per candidate force of fixed:best, on training objects; 0: episodes
    # Pick each prior's grip z from GRIP_Z_GRID on the training objects (``--grip-z best``).
    tune_grip_z: bool = False
    # Robot views a view-based prior fuses (the env's prior_views; others ignore it).
    prior_views: int = 1
    # Depth noise on those views (the env's prior_view_noise): "none" or "kinect_v1".
    prior_noise: str = "none"
    workers: int = 2
    executor: str = "local"  # or "ray" (masslift.core.executor)
    ray_address: str | None = None
    controller: ControllerParams = field(default_factory=ControllerParams)
    progress: bool = True
    command: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError(f"bench grasp: episodes must be >= 1, got {self.episodes}")
        if self.workers < 1:
            raise ValueError(f"bench grasp: workers must be >= 1, got {self.workers}")
        if not self.priors and not self.runs:
            raise ValueError("bench grasp: no priors given")
        if self.prior_views < 1:
            raise ValueError(f"bench grasp: prior_views must be >= 1, got {self.prior_views}")
        if self.prior_noise not in NOISE_MODELS:
            raise ValueError(
                f"bench grasp: prior_noise must be one of {NOISE_MODELS}, got {self.prior_noise!r}"
            )
        if not 0 < self.test_fraction < 1:
            raise ValueError(
                f"bench grasp: test_fraction must be in (0, 1), got {self.test_fraction}"
            )
        if self.task not in TASKS:
            raise ValueError(f"bench grasp: task {self.task!r} not in {TASKS}")
        if self.tune_episodes < 0:
            raise ValueError(f"bench grasp: tune_episodes must be >= 0, got {self.tune_episodes}")
        z = self.controller.grip_z
        if z is not None and not math.isfinite(z):
            raise ValueError(f"bench grasp: grip_z must be a finite number, got {z!r}")
        if z is not None and self.tune_grip_z:
            raise ValueError(f"bench grasp: grip_z {z!r} given and tune_grip_z: choose one")
        check_executor(self.executor, self.ray_address)

    def env_options(self, prior: PriorChoice | None = None) -> dict[str, Any]:
        """Env config fields of this run (empty at the defaults) and ``prior``'s own (weigh:
        the wrist sensor)."""
        run: dict[str, Any] = {} if self.prior_views == 1 else {"prior_views": self.prior_views}
        if self.prior_noise != "none":
            run["prior_view_noise"] = self.prior_noise
        return run | dict(prior.env_options if prior is not None else ())


POLICY_ENVS = {
    "lift": tuple(
        f"{name}-{v}"
        for v in ("v2", "v1")
        for name in ("MassLiftGrip", "MassLiftGripAdjust", "MassLift")
    ),  # fmt: skip
    "carry": (),
}


def policy_choice(run: Path, task: str) -> PriorChoice:
    """A learned policy of ``masslift rl train``: it runs on the benchmark's episodes of its own
    env (the grip task resets like the lift, so the episodes stay paired)."""
    from masslift.rl.evaluate import env_label
    from masslift.rl.runs import final_policy, run_info

    info = run_info(run)
    if info["env_id"] not in POLICY_ENVS[task]:
        raise ValueError(
            f"bench grasp: the policy {run} acts in {info['env_id']}, not in the {task} task "
            f"({', '.join(POLICY_ENVS[task]) or 'no learned policies yet'})"
        )
    model, _ = final_policy(run)
    return PriorChoice(
        f"policy {run.name} ({info['prior']})",
        "policy",
        info["prior"],
        f"policy:{sha256_file(model)}:{info['prior']}",
        policy=str(run),
        policy_group=f"{env_label(info)} seed {info['seed']}",
    )


def bench_priors(cfg: GraspBenchConfig, constant: tuple[float, float]) -> list[PriorChoice]:
    """The run's priors: ``cfg.priors``, an estimator prior per ``--runs`` entry and a learned
    policy per ``--policies`` entry (with the prior it was trained with)."""
    specs = [*cfg.priors, *(f"estimator:{r}" for r in cfg.runs)]
    priors = parse_priors(specs, constant) + [
        policy_choice(Path(r), cfg.task) for r in cfg.policies
    ]
    labels = [p.label for p in priors]
    for label in labels:
        if labels.count(label) > 1:
            raise ValueError(f"bench grasp: prior {label!r} given twice")
    return priors


def plain_counterparts(priors: Sequence[PriorChoice]) -> dict[int, int]:
    """``{i: j}``: each weighing prior ``priors[i]`` (``weigh:SPEC``) and the plain SPEC
    ``priors[j]`` of the same run, by fingerprint (taken before any tuning relabels them)."""
    plain = {p.fingerprint: j for j, p in enumerate(priors) if not p.weighs}
    return {
        i: plain[p.fingerprint.removeprefix("weigh:")]
        for i, p in enumerate(priors)
        if p.weighs and p.fingerprint.removeprefix("weigh:") in plain
    }


def run_priors(
    cfg: GraspBenchConfig,
    priors: Sequence[PriorChoice],
    plan: list[tuple[int, int, str]],
    assets: Sequence[Any],
    store: Path,
    desc: str,
) -> dict[str, list[dict[str, Any]]]:
    """Every prior's records on ``plan`` (the episode engine: stored under ``store``, resumed)."""
    from tqdm import tqdm

    from masslift.rl.evaluate import policy_chunk

    object_dirs = tuple(str(a.folder) for a in assets)
    jobs = []
    for p in priors:
        runner = scripted_chunk if p.policy is None else partial(policy_chunk, p.policy)
        controller = cfg.controller.overrides() | dict(p.controller)
        # The prior's env options enter the job's and so its chunks' fingerprints.
        jobs.append(EpisodeJob(p.label, p.env_spec, p.fingerprint, tuple(plan), object_dirs,
                               controller, cfg.task, cfg.env_options(p), runner))  # fmt: skip
    with tqdm(total=len(jobs) * len(plan), desc=desc, disable=not cfg.progress) as bar:
        return run_jobs(jobs, store, cfg.workers, cfg.executor, cfg.ray_address, bar.update)


def run_grasp_bench(cfg: GraspBenchConfig) -> dict[str, Any]:
    """Run (or resume) every prior's episodes, then write the table, JSON and plot."""
    t0 = time.perf_counter()
    split = select_objects(Path(cfg.objects), cfg.data, cfg.seed, cfg.test_fraction)
    priors = bench_priors(cfg, (split.constant_kg, split.constant_sigma_log))
    pairs = plain_counterparts(priors)
    priors, tunings = resolve_fixed_best(cfg, split, priors)
    z_tuning = None
    if cfg.tune_grip_z:
        z_tuning = tune_grip_z(cfg, split, priors)
        priors = [
            with_grip_z(p, z_tuning[p.label]["z"]) if p.label in z_tuning else p for p in priors
        ]
    plan = episode_plan([a.id for a in split.test], cfg.episodes, cfg.seed)
    episodes = run_priors(cfg, priors, plan, split.test, Path(cfg.out) / "episodes", "bench grasp")
    plain_of = {priors[i].label: priors[j].label for i, j in pairs.items()}
    return write_outputs(cfg, priors, episodes, split, tunings, z_tuning, t0, plain_of)
