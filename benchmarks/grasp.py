"""``masslift bench grasp``: grasp success of the scripted controller under each mass prior.

Every prior runs the *same* episodes, planned by ``masslift.envs.rollout.episode_plan``:
episode ``k`` uses object ``k mod n_objects`` (objects sorted by id) and a seed derived from
``(seed, k)`` that fixes the object's pose, the friction and the gripper's start, exactly as
``masslift rollout --seed S`` would run it. Only the prior (and so the grip force) differs, so
differences between priors are paired comparisons on identical episodes.

Objects are split into training and test objects: with ``--data`` the dataset's split (what
an estimator trained on it has seen), without it a seeded object-level split of ``--objects``
(``test_fraction``). Every prior is evaluated on the test objects; the constant prior is the
median mass of the training objects (its sigma: their spread, ``mass_spread_log``), and
``fixed:best`` is the fixed grip force (a controller that ignores the prior) with the highest
success on the training objects, chosen from ``FIXED_FORCE_GRID_N``. The report's headroom
table gives the oracle's success minus the best fixed force's and the constant's on the same
episodes: what a mass prior can gain here.

The risk-aware grip (``ControllerConfig.grip_z``: F from m exp(z sigma)) runs every prior at
one z (``ControllerParams.grip_z``), or with ``tune_grip_z`` at the z of ``GRIP_Z_GRID`` that
does best on the training objects for that prior, tuned like ``fixed:best`` (a crush is a
failure); priors whose grip cannot depend on sigma (``GRIP_Z_KINDS`` lists those that can) are
left as they are.

Episodes run in ``workers`` processes; each prior's episodes are stored in
``<out>/episodes/<prior>.json`` as soon as they are complete, with a fingerprint of everything
that determines them, so an interrupted run resumes with the priors it had not finished.
Outputs: ``grasp.json``, ``grasp.md``, ``success_vs_prior_alde.png``.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from masslift.benchmarks.grasp_table import (
    by_group,
    failure_table,
    grasp_table,
    group_table,
    summarize_episodes,
)
from masslift.benchmarks.plots import PriorPoint, plot_success_vs_alde
from masslift.benchmarks.report import to_jsonable, write_report
from masslift.core.split import ObjectSplit
from masslift.core.stats import bootstrap_ci
from masslift.datagen.split import select_objects
from masslift.envs.rollout import TASKS
from masslift.fileio import atomic_write_json, derive_seed, read_json, sha256_file

DEFAULT_PRIORS = (
    "oracle", "noisy:0.1", "noisy:0.3", "noisy:0.5", "noisy:1.0", "constant", "fixed:best", "none",
)  # fmt: skip
# Candidate forces of fixed:best: ~1.6x apart (finer than the controller's own 2x margin) from
# what holds a few grams to the gripper's 150 N maximum.
FIXED_FORCE_GRID_N = (1.5, 3.0, 5.0, 8.0, 12.0, 20.0, 30.0, 50.0, 80.0, 150.0)
# The carry's fixed baseline also picks its acceleration: slower needs less grip but must still
# make the time limit (the carry controller's own is 2.5 m/s^2).
FIXED_ACCEL_GRID_M_S2 = {"lift": (None,), "carry": (1.5, 2.5)}
# Candidate z of the risk-aware grip: up to 2.5 standard deviations (the 99.4% quantile).
GRIP_Z_GRID = (0.0, 0.5, 1.0, 1.5, 2.0, 2.5)
# Priors whose grip can depend on their sigma (oracle: always 0; fixed and none: no mass).
GRIP_Z_KINDS = ("noisy", "constant", "estimator", "python", "csv")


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
class PriorSpec:
    """One prior of the benchmark: the env's spec string plus a label and a kind for tables."""

    label: str
    kind: str  # oracle, noisy, estimator, constant, fixed, fixed-best (before tuning), none
    env_spec: str  # what masslift.envs.priors.make_prior understands
    fingerprint: str  # changes whenever the prior's answers could change
    # Controller overrides of this prior alone (the fixed-force baseline sets its force).
    controller: tuple[tuple[str, float], ...] = ()
    # A masslift rl train run folder: its policy acts instead of the scripted controller.
    policy: str | None = None
    # A policy's env id and training seed: runs that share it differ only in their prior.
    policy_group: str | None = None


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
    task: str = "lift"  # "lift" (MassLift-v0) or "carry" (MassCarry-v0)
    # Without --data: the share of the library's objects held out for evaluation.
    test_fraction: float = 0.5
    tune_episodes: int = 0  # per candidate force of fixed:best, on training objects; 0: episodes
    # Pick each prior's grip z from GRIP_Z_GRID on the training objects (``--grip-z best``).
    tune_grip_z: bool = False
    # Robot views a view-based prior fuses (the env's prior_views; others ignore it).
    prior_views: int = 1
    workers: int = 2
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

    def env_options(self) -> dict[str, int]:
        """Env config fields of this run; empty at the defaults (old fingerprints hold)."""
        return {} if self.prior_views == 1 else {"prior_views": self.prior_views}


def _slug(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9._+-]+", "_", label).strip("_") or "prior"


def parse_priors(
    specs: Sequence[str],
    runs: Sequence[Path],
    constant_kg: float,
    policies: Sequence[Path] = (),
    task: str = "lift",
    constant_sigma_log: float | None = None,
) -> list[PriorSpec]:
    """Expand the CLI's prior list: ``constant`` alone means the median (with
    ``constant_sigma_log`` as its sigma, if given), ``constant:KG[:SIGMA_LOG]`` a mass of your
    own, ``estimator:RUN`` accepts a run folder, each ``--runs`` entry adds an estimator prior
    and each ``--policies`` entry a learned policy (with the prior it was trained with)."""
    from masslift.envs.priors import ConstantPrior
    from masslift.envs.rollout import fixed_baseline
    from masslift.estimator.runs import resolve_checkpoint

    out: list[PriorSpec] = []
    all_specs = list(specs) + [f"estimator:{r}" for r in runs]
    for spec in all_specs:
        kind, _, arg = spec.strip().partition(":")
        kind = kind.lower()
        if kind == "oracle" and not arg:
            out.append(PriorSpec("oracle", "oracle", "oracle", "oracle"))
        elif kind == "none" and not arg:
            out.append(PriorSpec("none (max force)", "none", "none", "none"))
        elif kind == "noisy":
            sigma = _float(spec, arg)
            out.append(
                PriorSpec(f"noisy σ={sigma:g}", "noisy", f"noisy:{sigma!r}", f"noisy:{sigma!r}")
            )
        elif kind == "constant":
            mass_text, _, sigma_text = arg.partition(":")
            if arg:
                mass = _float(spec, mass_text)
                sigma = _float(spec, sigma_text) if sigma_text else None
                label = f"constant {mass:.3g} kg" + ("" if sigma is None else f" σ={sigma:g}")
            else:
                mass, sigma = constant_kg, constant_sigma_log
                label = f"constant {mass:.3g} kg (median)"
            env_spec = ConstantPrior(mass, sigma).spec()
            out.append(PriorSpec(label, "constant", env_spec, env_spec))
        elif kind == "fixed" and arg.strip().lower() == "best":
            out.append(PriorSpec("best fixed force", "fixed-best", "none", "fixed:best"))
        elif kind == "fixed":
            overrides = fixed_baseline(spec)
            out.append(_fixed(overrides["fixed_grip_force_n"], overrides.get("lift_accel_m_s2")))
        elif kind == "python" and arg:
            from masslift.envs.priors import PluginPrior

            prior = PluginPrior(arg)  # imports and calls the factory: a bad plug-in fails here
            out.append(PriorSpec(f"python {arg}", "python", prior.spec(), _plugin_digest(arg)))
        elif kind == "csv" and arg:
            from masslift.envs.priors import CsvPrior

            prior = CsvPrior(arg)
            out.append(
                PriorSpec(f"csv {Path(arg).name}", "csv", prior.spec(), f"csv:{prior.sha256}")
            )
        elif kind == "estimator" and arg:
            ckpt = resolve_checkpoint(arg)
            label = f"estimator {_checkpoint_variant(ckpt)}"
            if any(p.label == label for p in out):  # two runs of one variant: add the folder
                label = f"{label} ({ckpt.parent.name})"
            out.append(
                PriorSpec(
                    label,
                    "estimator",
                    f"estimator:{ckpt}",
                    f"estimator:{sha256_file(ckpt)}",
                )
            )
        else:
            raise ValueError(
                f"prior {spec!r} not understood; use oracle, noisy:SIGMA_LOG, "
                "constant[:KG[:SIGMA_LOG]], "
                "fixed:N, fixed:best, none, estimator:RUN, python:MODULE:FACTORY or csv:PATH"
            )
    out += [_policy(Path(run), task) for run in policies]
    labels = [p.label for p in out]
    for p in out:
        if labels.count(p.label) > 1:
            raise ValueError(f"bench grasp: prior {p.label!r} given twice")
    return out


POLICY_ENVS = {
    "lift": (
        "MassLiftGrip-v1",
        "MassLiftGripAdjust-v1",
        "MassLift-v1",
        "MassLiftGrip-v0",
        "MassLift-v0",
    ),
    "carry": (),
}


def _policy(run: Path, task: str) -> PriorSpec:
    """A learned policy of ``masslift rl train``: it runs on the benchmark's episodes of its own
    env (the grip task resets like the lift, so the episodes stay paired)."""
    from masslift.rl.evaluate import env_label, run_info

    info = run_info(run)
    if info["env_id"] not in POLICY_ENVS[task]:
        raise ValueError(
            f"bench grasp: the policy {run} acts in {info['env_id']}, not in the {task} task "
            f"({', '.join(POLICY_ENVS[task]) or 'no learned policies yet'})"
        )
    model = run / "final_model.zip"
    if not model.exists():
        raise FileNotFoundError(f"{model}: no finished policy (is training done?)")
    return PriorSpec(
        f"policy {run.name} ({info['prior']})",
        "policy",
        info["prior"],
        f"policy:{sha256_file(model)}:{info['prior']}",
        policy=str(run),
        policy_group=f"{env_label(info)} seed {info['seed']}",
    )


def _plugin_digest(target: str) -> str:
    """Fingerprint of a python: prior: its target and the bytes of the module's source file,
    so that editing the plug-in reruns its episodes."""
    import importlib.util

    module_name = target.rpartition(":")[0]
    if module_name.endswith(".py"):
        source = Path(module_name)
    else:
        spec = importlib.util.find_spec(module_name)
        source = Path(spec.origin) if spec is not None and spec.origin else None
    digest = sha256_file(source) if source is not None and source.is_file() else "unknown"
    return f"python:{target}:{digest}"


def _fixed(force_n: float, accel_m_s2: float | None = None, prefix: str = "fixed") -> PriorSpec:
    """The fixed-force baseline: no prior in the observation, a controller squeezing N (and
    moving at A m/s^2 if given, else at the task controller's acceleration)."""
    label = f"{prefix} {force_n:g} N" + ("" if accel_m_s2 is None else f" @ {accel_m_s2:g} m/s²")
    spec = f"fixed:{force_n!r}" + ("" if accel_m_s2 is None else f"@{accel_m_s2!r}")
    controller = (("fixed_grip_force_n", force_n),)
    if accel_m_s2 is not None:
        controller += (("lift_accel_m_s2", accel_m_s2),)
    return PriorSpec(label, "fixed", "none", spec, controller)


def _float(spec: str, arg: str) -> float:
    try:
        value = float(arg)
    except ValueError:
        raise ValueError(f"prior {spec!r}: {arg!r} is not a number") from None
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"prior {spec!r}: needs a finite non-negative number")
    return value


def _checkpoint_variant(path: Path) -> str:
    from masslift.estimator.checkpoint import load_checkpoint

    return str(load_checkpoint(path)["variant"])


def run_episodes(
    object_dirs: Sequence[str],
    env_spec: str,
    episodes: Sequence[tuple[int, int, str]],
    controller: dict[str, float],
    task: str = "lift",
    policy: str | None = None,
    env_options: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """Worker: ``masslift.envs.rollout.run_chunk`` for ``(k, seed, object_id)`` episodes of
    ``task`` with one prior (an episode that raises becomes a record with its error), or the
    learned ``policy``'s episodes, as plain JSON types."""
    from masslift.envs.rollout import run_chunk

    if policy is None:
        records = run_chunk(object_dirs, env_spec, episodes, controller, None, task, env_options)
    else:
        from masslift.rl.evaluate import policy_records

        records = policy_records(Path(policy), list(object_dirs), env_spec, list(episodes))
    # Plain JSON types (NaN -> None), so fresh and reloaded records compare equal.
    return [to_jsonable(r) for r in records]


def _fingerprint(
    prior: PriorSpec,
    plan: list,
    assets: Sequence[Any],
    controller: dict,
    task: str,
    env_options: dict | None = None,
) -> str:
    payload = {
        "task": task,
        "prior": prior.fingerprint,
        "plan": plan,
        "objects": {a.id: sha256_file(a.folder / "object.json") for a in assets},
        "controller": controller,
    }
    if env_options:
        payload["env"] = env_options
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def _paired_gap(records: list[dict], oracle: list[dict], seed: int, label: str) -> dict[str, float]:
    """Success rate minus the oracle's on the same episodes, with a 95% bootstrap interval."""
    ref = {r["episode"]: float(r["success"]) for r in oracle if "error" not in r}
    diffs = [
        float(r["success"]) - ref[r["episode"]]
        for r in records
        if "error" not in r and r["episode"] in ref
    ]
    if not diffs:
        return {"diff": math.nan, "lo": math.nan, "hi": math.nan, "n": 0}
    rng = np.random.default_rng(derive_seed(seed, "grasp-gap", label))
    lo, hi = bootstrap_ci(diffs, rng)
    return {"diff": float(np.mean(diffs)), "lo": lo, "hi": hi, "n": len(diffs)}


def _run_priors(
    cfg: GraspBenchConfig,
    priors: Sequence[PriorSpec],
    plan: list,
    assets: Sequence[Any],
    store: Path,
    desc: str,
) -> dict[str, list[dict[str, Any]]]:
    """Every prior's records on ``plan``: loaded from ``store`` where the fingerprint matches,
    else run (in ``cfg.workers`` processes) and stored as each prior completes."""
    from tqdm import tqdm

    from masslift.envs.rollout import CHUNK

    base = cfg.controller.overrides()
    object_dirs = [str(a.folder) for a in assets]
    episodes: dict[str, list[dict[str, Any]]] = {}
    todo: list[tuple[PriorSpec, str, dict[str, float]]] = []
    for p in priors:
        controller = base | dict(p.controller)
        fp = _fingerprint(p, plan, assets, controller, cfg.task, cfg.env_options())
        path = store / f"{_slug(p.label)}.json"
        if path.is_file():
            saved = read_json(path)
            if saved.get("fingerprint") == fp:
                episodes[p.label] = saved["records"]
                continue
        todo.append((p, fp, controller))

    pending = {p.label: [] for p, _, _ in todo}
    needed = {p.label: math.ceil(len(plan) / CHUNK) for p, _, _ in todo}
    bar = tqdm(total=len(todo) * len(plan), desc=desc, disable=not cfg.progress)
    chunks = [
        (p, fp, controller, plan[start : start + CHUNK])
        for p, fp, controller in todo
        for start in range(0, len(plan), CHUNK)
    ]

    def finish(p: PriorSpec, fp: str, recs: list[dict[str, Any]]) -> None:
        pending[p.label].append(recs)
        bar.update(len(recs))
        needed[p.label] -= 1
        if needed[p.label] == 0:
            done = sorted((r for c in pending[p.label] for r in c), key=lambda r: r["episode"])
            atomic_write_json(
                store / f"{_slug(p.label)}.json",
                {"prior": asdict(p), "fingerprint": fp, "records": done},
            )
            episodes[p.label] = done

    if cfg.workers == 1 or len(chunks) == 1:
        for p, fp, controller, chunk in chunks:  # in-process: no start-up cost, same records
            recs = run_episodes(
                object_dirs, p.env_spec, chunk, controller, cfg.task, p.policy, cfg.env_options()
            )
            finish(p, fp, recs)
    elif chunks:
        # spawn, not fork: forked children would inherit the parent's OpenGL/EGL and torch
        # thread state, which neither library supports.
        with ProcessPoolExecutor(max_workers=cfg.workers, mp_context=get_context("spawn")) as pool:
            futures = {
                pool.submit(
                    run_episodes,
                    object_dirs,
                    p.env_spec,
                    chunk,
                    controller,
                    cfg.task,
                    p.policy,
                    cfg.env_options(),
                ): (p, fp)
                for p, fp, controller, chunk in chunks
            }
            for fut in as_completed(futures):
                finish(*futures[fut], fut.result())
    bar.close()
    return episodes


def _train_rates(
    cfg: GraspBenchConfig, split: ObjectSplit, candidates: Sequence[PriorSpec], what: str
) -> list[dict[str, Any]]:
    """Each candidate's episodes, success and crush rates on the training objects, in order.
    Every tuning runs the same training episodes (stored under ``tuning/``); a crushed episode
    is a failure like any other."""
    from masslift.envs.rollout import episode_plan

    if not split.train:
        raise ValueError(f"bench grasp: {what} needs training objects ({split.source})")
    n = cfg.tune_episodes or cfg.episodes
    plan = episode_plan([a.id for a in split.train], n, derive_seed(cfg.seed, "tune-fixed"))
    runs = _run_priors(cfg, candidates, plan, split.train, Path(cfg.out) / "tuning", f"tune {what}")
    rows = []
    for p in candidates:
        ok = [r for r in runs[p.label] if "error" not in r]
        rows.append(
            {
                "episodes": len(ok),
                "success": sum(bool(r["success"]) for r in ok) / max(len(ok), 1),
                "crushed": sum(bool(r["crushed"]) for r in ok) / max(len(ok), 1),
            }
        )
    return rows


def _most_successful(rows: Sequence[dict[str, Any]], smaller: str) -> dict[str, Any]:
    """The row with the highest success; ties: fewer crushes, then the smaller ``smaller``."""
    return max(rows, key=lambda r: (r["success"], -r["crushed"], -r[smaller]))


def tune_fixed_force(cfg: GraspBenchConfig, split: ObjectSplit) -> dict[str, Any]:
    """The force of ``FIXED_FORCE_GRID_N`` with the most successes on the training objects
    (ties: fewer crushes, then the smaller force), with every candidate's training rate."""
    grid = [(f, a) for a in FIXED_ACCEL_GRID_M_S2[cfg.task] for f in FIXED_FORCE_GRID_N]
    rates = _train_rates(cfg, split, [_fixed(f, a) for f, a in grid], "fixed:best")
    rows = [
        {"force_n": force, "accel_m_s2": accel} | rate
        for (force, accel), rate in zip(grid, rates, strict=True)
    ]
    best = _most_successful(rows, "force_n")
    return {
        "force_n": best["force_n"],
        "accel_m_s2": best["accel_m_s2"],
        "train_objects": len(split.train),
        "candidates": rows,
    }


def with_grip_z(prior: PriorSpec, z: float) -> PriorSpec:
    """``prior`` gripping from its quantile ``m exp(z sigma)``, labelled with its z."""
    return replace(
        prior, label=f"{prior.label}, z={z:g}", controller=(*prior.controller, ("grip_z", z))
    )


def tune_grip_z(
    cfg: GraspBenchConfig, split: ObjectSplit, priors: Sequence[PriorSpec]
) -> dict[str, dict[str, Any]]:
    """For each prior of a ``GRIP_Z_KINDS`` kind (by label), the z of ``GRIP_Z_GRID`` with the
    most successes on the training objects (ties: fewer crushes, then the smaller z), with
    every candidate's training rates. A prior whose training episodes all fail keeps z = 0."""
    tunable = [p for p in priors if p.kind in GRIP_Z_KINDS]
    if not tunable:
        return {}
    candidates = [with_grip_z(p, z) for p in tunable for z in GRIP_Z_GRID]
    rates = _train_rates(cfg, split, candidates, "grip z")
    out = {}
    for i, p in enumerate(tunable):
        mine = rates[i * len(GRIP_Z_GRID) : (i + 1) * len(GRIP_Z_GRID)]
        rows = [{"z": z} | rate for z, rate in zip(GRIP_Z_GRID, mine, strict=True)]
        best = _most_successful(rows, "z")
        out[p.label] = {"z": best["z"], "train_objects": len(split.train), "candidates": rows}
    return out


def run_grasp_bench(cfg: GraspBenchConfig) -> dict[str, Any]:
    """Run (or resume) every prior's episodes, then write the table, JSON and plot."""
    from masslift.envs.rollout import episode_plan

    t0 = time.perf_counter()
    split = select_objects(Path(cfg.objects), cfg.data, cfg.seed, cfg.test_fraction)
    priors = parse_priors(
        cfg.priors, cfg.runs, split.constant_kg, cfg.policies, cfg.task, split.constant_sigma_log
    )
    tuning = None
    if any(p.kind == "fixed-best" for p in priors):
        tuning = tune_fixed_force(cfg, split)
        best = _fixed(tuning["force_n"], tuning["accel_m_s2"], prefix="best fixed")
        priors = [best if p.kind == "fixed-best" else p for p in priors]
    z_tuning = None
    if cfg.tune_grip_z:
        z_tuning = tune_grip_z(cfg, split, priors)
        priors = [
            with_grip_z(p, z_tuning[p.label]["z"]) if p.label in z_tuning else p for p in priors
        ]
    plan = episode_plan([a.id for a in split.test], cfg.episodes, cfg.seed)
    episodes = _run_priors(cfg, priors, plan, split.test, Path(cfg.out) / "episodes", "bench grasp")
    return _write_outputs(cfg, priors, episodes, split, tuning, z_tuning, t0)


def _headroom(summaries: dict[str, Any], priors: Sequence[PriorSpec]) -> dict[str, Any]:
    """Oracle success minus each fixed-force and constant baseline's, paired (95% bootstrap)."""
    out = {}
    for p in priors:
        gap = summaries[p.label].get("success_gap_to_oracle")
        if p.kind in ("fixed", "constant") and gap is not None and gap["n"]:
            out[p.label] = {"diff": -gap["diff"], "lo": -gap["hi"], "hi": -gap["lo"], "n": gap["n"]}
    return out


def _prior_gains(cfg, priors: Sequence[PriorSpec], episodes) -> dict[str, dict[str, Any]]:
    """Each learned policy trained with a prior minus the policy of the same env and seed
    trained without one (prior ``none``), on the same episodes: what the prior is worth."""
    without = {p.policy_group: p for p in priors if p.policy and p.env_spec == "none"}
    out = {}
    for p in priors:
        base = without.get(p.policy_group)
        if p.policy and p.env_spec != "none" and base is not None:
            gap = _paired_gap(episodes[p.label], episodes[base.label], cfg.seed, p.label)
            out[p.label] = gap | {"without": base.label}
    return out


def _entries(summaries: dict[str, Any], key: str) -> list[tuple[str, Any]]:
    return [(label, s[key]) for label, s in summaries.items() if key in s]


def _write_outputs(cfg, priors, episodes, split: ObjectSplit, tuning, z_tuning, t0):
    assets, controller = split.test, cfg.controller.overrides()
    records, errors = [], {}
    for p in priors:
        good = [
            r | {"prior": p.label, "prior_kind": p.kind}
            for r in episodes[p.label]
            if "error" not in r
        ]
        bad = [r for r in episodes[p.label] if "error" in r]
        if bad:
            errors[p.label] = bad
        if not good:
            raise RuntimeError(
                f"bench grasp: every episode of prior {p.label!r} failed: {bad[0]['error']}"
            )
        records += good
    summaries = summarize_episodes(records)
    oracle = next((p.label for p in priors if p.kind == "oracle"), None)
    for p in priors:
        summaries[p.label]["n_errors"] = len(errors.get(p.label, []))
        if oracle is not None and p.label != oracle:
            summaries[p.label]["success_gap_to_oracle"] = _paired_gap(
                episodes[p.label], episodes[oracle], cfg.seed, p.label
            )
    for label, gain in _prior_gains(cfg, priors, episodes).items():
        summaries[label]["success_gain_over_no_prior"] = gain
    points = [
        PriorPoint(
            label=label,
            kind=s["kind"],
            prior_alde=None if s["prior_alde"] is None else s["prior_alde"]["mean"],
            success=s["success"]["rate"],
            success_lo=s["success"]["lo"],
            success_hi=s["success"]["hi"],
        )
        for label, s in summaries.items()
    ]
    out = Path(cfg.out)
    plot_success_vs_alde(out / "success_vs_prior_alde.png", points)
    md = [
        f"### {cfg.task.capitalize()} success by mass prior ({cfg.episodes} episodes per prior "
        f"over {len(assets)} objects)\n",
        grasp_table(summaries),
        "\nRates: 95% Wilson intervals; force: 95% t-interval. The same episodes (object, pose, "
        f"friction) for every prior, on the test objects of {split.source}; the constant prior "
        f"is the median mass of its {len(split.train)} training objects (σ: their spread, "
        f"{split.constant_sigma_log:.2f} in ln kg).\n",
    ]
    if cfg.controller.grip_z is not None:
        md.append(
            f"\nRisk-aware grip: every prior grips for m exp(z σ), z = {cfg.controller.grip_z:g}"
            " (σ: the prior's mass_prior_sigma).\n"
        )
    if z_tuning:
        md.append(
            "\nRisk-aware grip: each prior grips for m exp(z σ) (σ: its mass_prior_sigma) with "
            "the z of " + ", ".join(f"{z:g}" for z in GRIP_Z_GRID) + " that does best on "
            f"{next(iter(z_tuning.values()))['candidates'][0]['episodes']} episodes over the "
            f"{len(split.train)} training objects (a crush is a failure): "
            + "; ".join(
                f"{label}: z = {t['z']:g} ("
                + ", ".join(f"{c['success']:.2f}" for c in t["candidates"])
                + ")"
                for label, t in z_tuning.items()
            )
            + ".\n"
        )
    if tuning is not None:
        md.append(
            f"\nBest fixed force: {tuning['force_n']:g} N"
            + ("" if tuning["accel_m_s2"] is None else f" at {tuning['accel_m_s2']:g} m/s²")
            + ", the most successes of "
            + ", ".join(
                f"{c['force_n']:g} N"
                + ("" if c["accel_m_s2"] is None else f"@{c['accel_m_s2']:g}")
                + f" ({c['success']:.2f})"
                for c in tuning["candidates"]
            )
            + f" on {tuning['candidates'][0]['episodes']} episodes over the "
            f"{tuning['train_objects']} training objects.\n"
        )
    headroom = _headroom(summaries, priors)
    if headroom:
        md.append("\n### Headroom: oracle success minus the baseline's (95% paired bootstrap)\n\n")
        md.append("| baseline | oracle minus baseline | episodes |\n|---|---:|---:|\n")
        md.extend(
            f"| {k} | {h['diff']:+.3f} [{h['lo']:+.3f}, {h['hi']:+.3f}] | {h['n']} |\n"
            for k, h in headroom.items()
        )
    gaps = _entries(summaries, "success_gap_to_oracle")
    if gaps:
        md.append("\nSuccess minus the oracle's on the same episodes (95% paired bootstrap): ")
        md.append(
            ", ".join(f"{k}: {g['diff']:+.3f} [{g['lo']:+.3f}, {g['hi']:+.3f}]" for k, g in gaps)
            + "\n"
        )
    gains = _entries(summaries, "success_gain_over_no_prior")
    if gains:
        md.append("\n### Learned policies: with the prior minus without (same env and seed)\n\n")
        md.append(
            "| policy | without the prior | success gain [95% paired bootstrap] | episodes |\n"
        )
        md.append("|---|---|---:|---:|\n")
        md.extend(
            f"| {k} | {g['without']} | {g['diff']:+.3f} [{g['lo']:+.3f}, {g['hi']:+.3f}] "
            f"| {g['n']} |\n"
            for k, g in gains
        )
    md.append("\n### Failed episodes by cause (and where the prior mass was)\n\n")
    md.append(failure_table({k: s["failures"] for k, s in summaries.items()}))
    # By material: what a visual estimator finds hard (glass: the Kinect sees through it) and
    # what a grip force breaks (paper, thin plastic) show up here rather than in the averages.
    material = {a.id: a.material for a in assets}
    by_material = {
        label: by_group([r for r in records if r["prior"] == label], material)
        for label in summaries
    }
    md.append("\n### Success (and prior ALDE) by object material\n\n")
    md.append(group_table(by_material, "material"))
    if errors:
        md.append("\nEpisodes that raised (left out of the rates): ")
        md.append(
            ", ".join(f"{k}: {len(v)} (first: {v[0]['error']})" for k, v in errors.items()) + "\n"
        )
    settings = {
        "objects": str(cfg.objects),
        "data": None if cfg.data is None else str(cfg.data),
        "object_ids": [a.id for a in assets],
        "train_object_ids": [a.id for a in split.train],
        "split_source": split.source,
        "task": cfg.task,
        "episodes_per_prior": cfg.episodes,
        "seed": cfg.seed,
        "priors": [asdict(p) for p in priors],
        "constant_prior_kg": split.constant_kg,
        "constant_prior_sigma_log": split.constant_sigma_log,
        "tune_grip_z": cfg.tune_grip_z,
        "controller_overrides": controller,
    }
    results = {
        "summary": summaries,
        "errors": errors,
        "by_material": by_material,
        "headroom": headroom,
        "fixed_force_tuning": tuning,
        "grip_z_tuning": z_tuning,
    }
    markdown = "".join(md)
    write_report(
        out,
        "grasp",
        settings=settings,
        results=results,
        markdown=markdown,
        wall_s=time.perf_counter() - t0,
        command=cfg.command,
    )
    return {"results": results, "markdown": markdown, "out": out, "episodes": episodes}
