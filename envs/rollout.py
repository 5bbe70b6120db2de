"""Run the scripted controller over an object library and count what happened.

``masslift rollout --objects DIR --prior oracle --episodes 200`` ends here. Episode ``k`` uses
object ``k mod n`` (objects sorted by id) and the seed ``derive_seed(seed, "rollout", k)``, so
two priors run the very same episodes (pose, friction, gripper start) and any episode can be
rerun alone. Episodes run in chunks, in worker processes if asked; with ``out`` every finished
chunk is written at once (atomically) with a fingerprint of everything that determines it, so
an interrupted run resumes where it stopped and the result is the same as an uninterrupted run.
An episode that raises (a broken asset, a prior that cannot see the object) is recorded with its
error and the run goes on.
"""

from __future__ import annotations

import json
import math
import statistics
import time
from collections import Counter
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from masslift.envs.controller import ControllerConfig
from masslift.fileio import atomic_write_json, derive_seed, read_json, sha256_bytes

# evaluate() entries kept per episode.
EPISODE_FIELDS = (
    "success",
    "grasped",
    "lifted",
    "lifted_off",
    "slipped",
    "crushed",
    "fell",
    "peak_grip_force_n",
    "max_object_height_m",
    "hold_time_s",
    "object_id",
    "object_category",
    "object_mass_kg",
    "crush_force_n",
    "object_friction",
    "mass_prior_kg",
    "mass_prior_sigma_log",
)
# Entries of the carry task's evaluate() kept as well.
TASK_FIELDS = ("placed", "dropped", "time_to_place_s")
CHUNK = 10  # episodes per task: balances two workers, amortises compiling each object's scene


@dataclass(frozen=True)
class RolloutConfig:
    """One ``masslift rollout`` run (the CLI fills it)."""

    objects: Path  # library folder
    task: str = "lift"  # "lift" (MassLift-v0) or "carry" (MassCarry-v0)
    # A make_prior spec; "constant" alone = the objects' median mass (with their spread as its
    # sigma); "fixed:N" = no prior and
    # a controller that squeezes N newtons (the fixed-force baseline).
    prior: str = "oracle"
    episodes: int = 0  # 0: one per object
    seed: int = 0
    workers: int = 1
    out: Path | None = None  # folder for episodes/ and rollout.json; None: nothing written
    controller: ControllerConfig | None = None  # None: the task's defaults
    max_steps: int | None = None  # None: the task's registered time limit
    chunk: int = CHUNK  # episodes per task and per stored file
    # A .mp4 or .gif of the first video_episodes episodes (run again, rendered: video.py).
    video: Path | None = None
    video_episodes: int = 3

    def __post_init__(self) -> None:
        if self.episodes < 0:
            raise ValueError(f"rollout: episodes must be >= 0, got {self.episodes}")
        if self.workers < 1:
            raise ValueError(f"rollout: workers must be >= 1, got {self.workers}")
        if (self.max_steps is not None and self.max_steps < 1) or self.chunk < 1:
            raise ValueError(f"rollout: max_steps and chunk must be >= 1, got {self}")
        if self.task not in TASKS:
            raise ValueError(f"rollout: task {self.task!r} not in {TASKS}")
        if self.video_episodes < 1:
            raise ValueError(f"rollout: video_episodes must be >= 1, got {self.video_episodes}")
        if self.video is not None:
            from masslift.envs.video import check_video_path

            check_video_path(self.video)  # before the first episode, not after the last


def episode_plan(object_ids: Sequence[str], episodes: int, seed: int) -> list[tuple[int, int, str]]:
    """``(k, seed_k, object_id)`` for every episode; object ``k mod n`` of the sorted ids."""
    ids = sorted(object_ids)
    n = episodes or len(ids)
    return [(k, derive_seed(seed, "rollout", k), ids[k % len(ids)]) for k in range(n)]


def resolve_prior(spec: str, masses_kg: Sequence[float]) -> str:
    """``constant`` without a mass becomes the median of ``masses_kg`` with their spread
    (``mass_spread_log``) as its sigma; others pass through."""
    if spec.strip().lower() == "constant":
        from masslift.core.split import mass_spread_log

        return f"constant:{statistics.median(masses_kg)!r}:{mass_spread_log(masses_kg)!r}"
    return spec


def fixed_baseline(spec: str) -> dict[str, float] | None:
    """Controller overrides of a ``fixed:N`` or ``fixed:N@A`` baseline (squeeze N newtons, move
    at A m/s^2, no prior); None for every other spec."""
    kind, _, arg = spec.strip().partition(":")
    if kind.lower() != "fixed":
        return None
    force_text, at, accel_text = arg.partition("@")
    try:
        force = float(force_text)
        accel = float(accel_text) if at else None
    except ValueError:
        raise ValueError(
            f"prior {spec!r}: fixed needs a force in newtons and optionally an acceleration in "
            "m/s^2, e.g. fixed:20 or fixed:20@2.5"
        ) from None
    if not (math.isfinite(force) and force > 0) or (
        accel is not None and not (math.isfinite(accel) and accel > 0)
    ):
        raise ValueError(f"prior {spec!r}: the fixed force and acceleration must be positive")
    return {"fixed_grip_force_n": force} | ({} if accel is None else {"lift_accel_m_s2": accel})


def controller_for(spec: str, controller: ControllerConfig) -> tuple[str, ControllerConfig]:
    """(env prior spec, controller) for a CLI prior: ``fixed:N[@A]`` runs with no prior at all
    and a controller that squeezes N newtons; every other spec keeps ``controller``."""
    overrides = fixed_baseline(spec)
    if overrides is None:
        return spec, controller
    return "none", replace(controller, **overrides)


TASKS = ("lift", "carry")


def task_parts(task: str):
    """(env class, controller class, controller defaults factory, time limit in steps)."""
    from masslift.envs import registration
    from masslift.envs.controller import (
        ScriptedCarryController,
        ScriptedLiftController,
        carry_controller_config,
    )

    if task == "lift":
        from masslift.envs.lift import MassLiftEnv

        return MassLiftEnv, ScriptedLiftController, ControllerConfig, registration.MAX_EPISODE_STEPS
    if task == "carry":
        from masslift.envs.carry import MassCarryEnv

        return (
            MassCarryEnv,
            ScriptedCarryController,
            carry_controller_config,
            registration.CARRY_MAX_EPISODE_STEPS,
        )
    raise ValueError(f"task {task!r} not in {TASKS}")


def run_episode(
    env, policy, seed: int, object_id: str, max_steps: int, plan_pinch: bool = True
) -> dict[str, Any]:
    """One scripted episode; its ``evaluate()`` fields plus steps and the commanded force.
    ``plan_pinch=False`` withholds the object's model: the controller pinches at the centre of
    mass."""
    obs, _ = env.reset(seed=seed, options={"object_id": object_id})
    policy.reset(env.unwrapped.asset if plan_pinch else None)
    steps = 0
    for steps in range(1, max_steps + 1):  # noqa: B007 - steps is reported
        obs, _, terminated, _, _ = env.step(policy(obs))
        if terminated:
            break
    ev = env.evaluate()
    record = {name: ev[name] for name in EPISODE_FIELDS + TASK_FIELDS if name in ev}
    for name in ("mass_prior_kg", "mass_prior_sigma_log"):
        if math.isnan(record[name]):
            record[name] = None  # no prior (or no sigma); strict JSON has no NaN
    record.update(steps=steps, grip_command_n=policy.grip_force_n)
    return record


def task_setup(
    object_dirs: Sequence[str],
    prior: str,
    controller: dict[str, Any],
    task: str = "lift",
    env_options: dict[str, Any] | None = None,
):
    """(env, scripted controller, the task's time limit in steps) for ``task`` on
    ``object_dirs`` with ``prior`` (``controller``: overrides of the task's controller defaults;
    ``env_options``: env keyword arguments such as ``prior_views`` or ``render_mode``)."""
    env_cls, policy_cls, defaults, limit = task_parts(task)
    if prior.startswith("estimator:"):
        import torch

        torch.set_num_threads(1)  # one process per core; inference must not oversubscribe
    env = env_cls(objects=list(object_dirs), prior=prior, **(env_options or {}))
    return env, policy_cls(env.config, defaults(**controller)), limit


def run_chunk(
    object_dirs: Sequence[str],
    prior: str,
    episodes: Sequence[tuple[int, int, str]],
    controller: dict[str, Any],
    max_steps: int | None = None,
    task: str = "lift",
    env_options: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """Worker: run ``episodes`` of ``task`` with one env (``task_setup``; ``max_steps``: the
    task's time limit if None); failures become records with an ``error``."""
    env, policy, limit = task_setup(object_dirs, prior, controller, task, env_options)
    return run_plan(env, policy, episodes, limit if max_steps is None else max_steps)


def run_plan(env, policy, episodes, max_steps: int) -> list[dict[str, Any]]:
    """``policy`` on ``(k, seed, object_id)`` episodes of ``env`` (closed at the end); an
    episode that raises becomes a record with its ``error``."""
    records = []
    try:
        for k, seed, object_id in episodes:
            try:
                record = run_episode(env, policy, seed, object_id, max_steps)
            except (ValueError, RuntimeError, OSError) as e:
                record = {"object_id": object_id, "error": f"{type(e).__name__}: {e}"}
            records.append({"episode": k, "seed": seed, **record})
    finally:
        env.close()
    return records


def outcome(record: dict[str, Any]) -> str:
    """What an episode (an ``evaluate()`` dict or its record) came to, the first that holds of
    success, crushed, slipped, fell; "other" for none of them."""
    for key in ("success", "crushed", "slipped", "fell"):
        if record[key]:
            return key
    return "other"


def summarize(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Counts and rates over episodes (failed episodes counted apart), overall and per category."""
    ok = [r for r in records if "error" not in r]
    n = len(ok)

    def rate(key: str, rows: Sequence[dict[str, Any]]) -> float:
        return sum(bool(r[key]) for r in rows) / len(rows) if rows else math.nan

    categories: dict[str, Any] = {}
    for cat in sorted({r["object_category"] for r in ok}):
        rows = [r for r in ok if r["object_category"] == cat]
        categories[cat] = {"episodes": len(rows)} | {
            k: rate(k, rows) for k in ("success", "slipped", "crushed")
        }
    outcomes = Counter(outcome(r) for r in ok)
    return {
        "episodes": n,
        "errors": len(records) - n,
        "success_rate": rate("success", ok),
        "slipped_rate": rate("slipped", ok),
        "crushed_rate": rate("crushed", ok),
        "outcomes": dict(sorted(outcomes.items())),
        "per_category": categories,
    }


def _fingerprint(cfg: RolloutConfig, prior: str, chunk, digests: dict[str, str]) -> str:
    payload = {
        "task": cfg.task,
        "prior": prior,
        "controller": asdict(cfg.controller),
        "max_steps": cfg.max_steps,
        "episodes": [list(e) for e in chunk],
        "objects": {oid: digests[oid] for _, _, oid in chunk},
    }
    return sha256_bytes(json.dumps(payload, sort_keys=True).encode())


def run_rollouts(
    cfg: RolloutConfig, progress: Callable[[int, int], None] | None = None
) -> dict[str, Any]:
    """Run (or resume) every episode of ``cfg``; returns the summary with all records."""
    from masslift.assets.object_asset import load_library

    t0 = time.perf_counter()
    assets = {a.id: a for a in load_library(cfg.objects)}
    prior = resolve_prior(cfg.prior, [a.mass_kg for a in assets.values()])
    _, _, defaults, limit = task_parts(cfg.task)
    env_prior, controller_cfg = controller_for(prior, cfg.controller or defaults())
    cfg = replace(cfg, controller=controller_cfg, max_steps=cfg.max_steps or limit)
    plan = episode_plan(list(assets), cfg.episodes, cfg.seed)
    digests = {
        oid: sha256_bytes((a.folder / "object.json").read_bytes()) for oid, a in assets.items()
    }
    dirs = [str(a.folder) for a in assets.values()]
    chunks = [plan[i : i + cfg.chunk] for i in range(0, len(plan), cfg.chunk)]
    results: dict[int, list[dict[str, Any]]] = {}
    todo = []
    for i, chunk in enumerate(chunks):
        fp = _fingerprint(cfg, env_prior, chunk, digests)
        path = None if cfg.out is None else cfg.out / "episodes" / f"chunk_{i:05d}.json"
        if path is not None and path.is_file():
            try:
                stored = read_json(path)
            except ValueError:
                stored = {}  # a corrupt file is redone, not trusted
            if stored.get("fingerprint") == fp:
                results[i] = stored["records"]
                continue
        todo.append((i, chunk, fp, path))
    done = sum(len(r) for r in results.values())

    def finish(i: int, fp: str, path: Path | None, records: list[dict[str, Any]]) -> None:
        nonlocal done
        results[i] = records
        if path is not None:
            atomic_write_json(path, {"fingerprint": fp, "records": records})
        done += len(records)
        if progress is not None:
            progress(done, len(plan))

    controller = asdict(cfg.controller)
    if cfg.workers == 1 or len(todo) <= 1:
        for i, chunk, fp, path in todo:
            finish(
                i, fp, path, run_chunk(dirs, env_prior, chunk, controller, cfg.max_steps, cfg.task)
            )
    else:
        with ProcessPoolExecutor(cfg.workers, mp_context=get_context("spawn")) as pool:
            futures = [
                (
                    i,
                    fp,
                    path,
                    pool.submit(run_chunk, dirs, env_prior, c, controller, cfg.max_steps, cfg.task),
                )
                for i, c, fp, path in todo
            ]
            for i, fp, path, future in futures:
                finish(i, fp, path, future.result())
    records = [r for i in sorted(results) for r in results[i]]
    summary = {
        "task": cfg.task,
        "prior": prior,
        "objects": str(cfg.objects),
        "seed": cfg.seed,
        "controller": controller,
        **summarize(records),
        "wall_time_s": time.perf_counter() - t0,
        "records": records,
    }
    if cfg.video is not None:
        from masslift.envs.video import RENDER_OPTIONS, record_plan

        env, policy, _ = task_setup(dirs, env_prior, controller, cfg.task, RENDER_OPTIONS)
        record_plan(env, policy, plan[: cfg.video_episodes], cfg.max_steps, cfg.video)
        summary["video"] = str(cfg.video)
    if cfg.out is not None:
        atomic_write_json(cfg.out / "rollout.json", summary)
    return summary
