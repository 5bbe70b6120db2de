"""``masslift rl train``: a Stable-Baselines3 policy on the training objects of a library.

A run folder holds ``run.json`` (what the run is: env id, prior, algorithm, hyperparameters,
the object split, versions), ``checkpoints/`` (policy and VecNormalize statistics every
``checkpoint_every_steps``), ``monitor/`` (one Monitor CSV per env, success included),
``logs/`` (CSV and TensorBoard; with every evaluation ``time/train_s``, the seconds this start
has trained, its evaluations left out) and ``eval/`` (EvalCallback's ``evaluations.npz``: the
held-out objects, deterministic actions), each one folder per start of the run (``from_<steps>``),
``best/`` and, when done,
``final_model.zip`` + ``vecnormalize.pkl`` + ``train.json``. Running the same command again
resumes from the latest complete checkpoint and continues its step count; a finished run is
left as it is. Observations are normalised (all but the 0/1 ``mass_prior_valid`` flag, as the
hyperparameters say) and so are rewards; the statistics are saved with the policy and frozen
at evaluation.
"""

from __future__ import annotations

import csv
import math
import os
import re
import time
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium.envs.registration import load_env_creator

from masslift.fileio import atomic_write_json, read_json
from masslift.rl.config import RLTrainConfig, algo_class, load_hyperparams
from masslift.rl.curriculum import MAX_PREFIX_STEPS, check_task

SUCCESS_KEY = "is_success"  # the info key SB3's Monitor and EvalCallback read
_CHECKPOINT = re.compile(r"model_(\d+)_steps\.zip")
# Compiled scenes kept per env: every training object's, up to this many (a reset that misses
# the cache compiles the scene again, which costs about as much as the grip episode itself).
MODEL_CACHE_MAX = 256


class SuccessInfo(gymnasium.Wrapper):
    """Copies the task's ``success`` into ``info["is_success"]``, the key SB3 reads."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, info | {SUCCESS_KEY: bool(info["success"])}


def timed_eval_callback(*args, **kwargs):
    """SB3's EvalCallback that also logs ``time/train_s`` with each evaluation (progress.csv):
    seconds since this start's ``learn()`` began, less the evaluations' own time, so that a
    curve over wall-clock time does not depend on how often or how long one evaluates."""
    from stable_baselines3.common.callbacks import EvalCallback

    class TimedEvalCallback(EvalCallback):
        def _on_training_start(self) -> None:
            super()._on_training_start()
            self._t0_s, self._eval_s = time.perf_counter(), 0.0

        def _on_step(self) -> bool:
            if not (self.eval_freq > 0 and self.n_calls % self.eval_freq == 0):
                return super()._on_step()  # EvalCallback's own test: no evaluation now
            start = time.perf_counter()
            # Recorded before EvalCallback dumps its row, so it lands in that row.
            self.logger.record("time/train_s", start - self._t0_s - self._eval_s)
            try:
                return super()._on_step()
            finally:
                self._eval_s += time.perf_counter() - start

    return TimedEvalCallback(*args, **kwargs)


def _env_maker(
    env_id: str,
    object_dirs: list[str],
    prior: str,
    monitor_file: str | None,
    env_kwargs,
    scripted_start: float,
):
    def make():
        import multiprocessing
        import signal

        from stable_baselines3.common.monitor import Monitor

        if multiprocessing.parent_process() is not None:
            # A SubprocVecEnv worker: Ctrl-C is the parent's to handle (it saves the policy
            # and closes the workers); a worker that took it would die mid-send with a
            # traceback.
            signal.signal(signal.SIGINT, signal.SIG_IGN)

        import masslift.envs  # noqa: F401 - registers the ids in a fresh worker process
        from masslift.rl.curriculum import ScriptedStart

        env = gymnasium.make(env_id, objects=object_dirs, prior=prior, disable_env_checker=True,
                             model_cache_size=min(len(object_dirs), MODEL_CACHE_MAX),
                             **env_kwargs)  # fmt: skip
        if scripted_start > 0:
            env = ScriptedStart(env, scripted_start)
        return Monitor(SuccessInfo(env), filename=monitor_file, info_keywords=(SUCCESS_KEY,))

    return make


def make_vec_env(
    env_id: str,
    object_dirs: list[str],
    prior: str,
    n_envs: int,
    seed: int,
    monitor_dir: Path | None = None,
    env_kwargs: dict[str, Any] | None = None,
    scripted_start: float = 0.0,
):
    """``n_envs`` envs (subprocesses when more than one), env ``i`` seeded ``seed + i``; with
    ``scripted_start`` > 0 that share of their episodes starts from a scripted state."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    makers = [
        _env_maker(
            env_id,
            object_dirs,
            prior,
            None if monitor_dir is None else str(monitor_dir / f"env{i}"),
            dict(env_kwargs or {}),
            scripted_start,
        )
        for i in range(n_envs)
    ]
    # spawn: a forked copy of a parent holding torch threads or a GL context is unsafe.
    vec = SubprocVecEnv(makers, start_method="spawn") if n_envs > 1 else DummyVecEnv(makers)
    vec.seed(seed)
    return vec


def latest_checkpoint(run: Path) -> tuple[Path, Path | None, int] | None:
    """(policy zip, VecNormalize pickle or None, env steps) of the newest complete checkpoint."""
    found = []
    for path in (run / "checkpoints").glob("model_*_steps.zip"):
        match = _CHECKPOINT.fullmatch(path.name)
        if match:
            found.append((int(match.group(1)), path))
    for steps, path in sorted(found, reverse=True):
        stats = path.with_name(f"model_vecnormalize_{steps}_steps.pkl")
        if zipfile.is_zipfile(path):  # a kill while saving leaves a torn zip: take an older one
            return path, stats if stats.is_file() else None, steps
    return None


def _split(cfg: RLTrainConfig):
    from masslift.datagen.split import select_objects

    return select_objects(cfg.objects, cfg.data, cfg.split_seed, cfg.test_fraction)


def _run_record(cfg: RLTrainConfig, hp: dict[str, Any], prior: str, split) -> dict[str, Any]:
    import stable_baselines3
    import torch

    import masslift

    # Only when set: a run.json without them (none given) matches a run that gives none.
    extra = {"env_kwargs": dict(cfg.env_kwargs)} if cfg.env_kwargs else {}
    if cfg.params:
        extra["params"] = dict(cfg.params)
    if cfg.scripted_start:
        extra["curriculum"] = {"scripted_start": cfg.scripted_start,
                               "max_prefix_steps": MAX_PREFIX_STEPS}  # fmt: skip
    if cfg.demo_episodes:
        extra["pretrain"] = {"demo_episodes": cfg.demo_episodes, "bc_epochs": cfg.bc_epochs}
    return extra | {
        "env_id": cfg.env_id,
        "algo": cfg.algo,
        "prior": prior,
        "prior_spec": cfg.prior,
        "seed": cfg.seed,
        "objects": str(cfg.objects),
        "data": None if cfg.data is None else str(cfg.data),
        "split": {
            "source": split.source,
            "train": [a.id for a in split.train],
            "test": [a.id for a in split.test],
        },
        "hyperparams": hp,
        "versions": {
            "masslift": masslift.__version__,
            "stable_baselines3": stable_baselines3.__version__,
            "torch": torch.__version__,
        },
    }


def _check_same_run(path: Path, record: dict[str, Any]) -> None:
    """A run folder is one run: refuse to resume it with other settings."""
    if not path.exists():
        atomic_write_json(path, record)
        return
    existing = read_json(path)
    ignore = {"versions"}
    diff = sorted(
        k
        for k in set(existing) | set(record)
        if k not in ignore and existing.get(k) != record.get(k)
    )
    if diff:
        raise ValueError(
            f"{path}: this run folder holds a run with other settings ({', '.join(diff)}); "
            "use another --out or the same options"
        )


def train(cfg: RLTrainConfig) -> dict[str, Any]:
    """Train (or resume) the run of ``cfg``; returns what ``train.json`` records."""
    import torch
    from stable_baselines3.common.callbacks import CheckpointCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    from masslift.envs.priors import make_prior, parse_prior

    hp = load_hyperparams(cfg.algo, cfg.env_id, cfg.hyperparams, cfg.params)
    n_envs = cfg.n_envs or hp["n_envs"]
    total = cfg.timesteps or hp["n_timesteps"]
    split = _split(cfg)
    choice = parse_prior(cfg.prior, (split.constant_kg, split.constant_sigma_log))
    if choice.controller or choice.kind == "fixed-best":
        raise ValueError(f"rl train: prior {cfg.prior!r} sets a grip force; the policy decides it")
    prior = choice.env_spec
    make_prior(prior)  # a bad prior fails here, before any worker starts
    if cfg.scripted_start or cfg.demo_episodes:  # so does a task without a scripted expert
        entry = gymnasium.spec(cfg.env_id).entry_point
        creator = load_env_creator(entry) if isinstance(entry, str) else entry
        if not isinstance(creator, type):
            raise ValueError(f"rl train: {cfg.env_id}'s entry point {entry!r} is not an env class")
        check_task(creator, cfg.env_kwargs.get("privileged", True))
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    _check_same_run(out / "run.json", _run_record(cfg, hp, prior, split))
    if (out / "train.json").exists() and read_json(out / "train.json")["timesteps"] >= total:
        return read_json(out / "train.json")
    torch.set_num_threads(1)  # the envs take the cores
    set_random_seed(cfg.seed)
    train_dirs = [str(a.folder) for a in split.train]
    test_dirs = [str(a.folder) for a in split.test]
    (out / "monitor").mkdir(exist_ok=True)
    venv = make_vec_env(cfg.env_id, train_dirs, prior, n_envs, cfg.seed, out / "monitor",
                        cfg.env_kwargs, cfg.scripted_start)  # fmt: skip
    eval_env = make_vec_env(cfg.env_id, test_dirs, prior, 1, cfg.seed + 1_000_003, None,
                            cfg.env_kwargs)  # fmt: skip
    resume = latest_checkpoint(out)
    normalize = _for_space(hp["normalize"], venv.observation_space)
    if normalize is not None:
        if resume is not None and resume[1] is not None:
            venv = VecNormalize.load(str(resume[1]), venv)
        else:
            gamma = hp["algo_kwargs"].get("gamma", 0.99)
            venv = VecNormalize(venv, gamma=gamma, **normalize)
        # A clone's statistics are the demonstrations' and stay so: if RL's own states moved
        # them, the clone's inputs would drift and its millimetre-precise grasp come apart.
        venv.training = not cfg.demo_episodes
        keys = normalize.get("norm_obs_keys")
        eval_env = VecNormalize(eval_env, training=False, norm_reward=False, norm_obs_keys=keys)
    algo = algo_class(cfg.algo)
    if resume is None:
        model = algo(hp["policy"], venv, seed=cfg.seed, device="cpu", **hp["algo_kwargs"])
        if cfg.demo_episodes:
            _pretrain(cfg, model, venv if normalize is not None else None, eval_env, train_dirs,
                      prior, out)  # fmt: skip
    else:
        model = algo.load(str(resume[0]), env=venv, device="cpu")
    logs = out / "logs" / f"from_{model.num_timesteps}"
    model.set_logger(configure(str(logs), ["csv", "tensorboard"]))
    callbacks = [
        CheckpointCallback(
            save_freq=max(cfg.checkpoint_every_steps // n_envs, 1),
            save_path=str(out / "checkpoints"),
            name_prefix="model",
            save_vecnormalize=normalize is not None,
        ),
        timed_eval_callback(
            eval_env,
            n_eval_episodes=cfg.eval_episodes,
            eval_freq=max(cfg.eval_every_steps // n_envs, 1),
            deterministic=True,
            best_model_save_path=str(out / "best"),
            log_path=str(out / "eval" / f"from_{model.num_timesteps}"),
            verbose=0,
        ),
    ]
    start_steps, t0 = model.num_timesteps, time.perf_counter()
    try:
        if total > model.num_timesteps:
            model.learn(total - model.num_timesteps, callback=callbacks,
                        reset_num_timesteps=resume is None)  # fmt: skip
        wall_s = time.perf_counter() - t0
        _save_final(model, venv if normalize is not None else None, out)
    except KeyboardInterrupt:
        # Ctrl-C reaches the subprocess envs too, but the policy and the statistics live here:
        # keep them, so that the rerun resumes from this step, not the last periodic checkpoint.
        _save_checkpoint(model, venv if normalize is not None else None, out / "checkpoints")
        raise
    finally:
        for env in (venv, eval_env):
            try:
                env.close()
            except (ConnectionError, EOFError):  # its workers died with the Ctrl-C
                pass
    record = {
        "timesteps": int(model.num_timesteps),
        "resumed_from": None if resume is None else resume[2],
        "wall_s_this_start": wall_s,
        "steps_per_s": (model.num_timesteps - start_steps) / wall_s if wall_s > 0 else None,
        "n_envs": n_envs,
        "eval": eval_history(out),
    }
    atomic_write_json(out / "train.json", record)
    return record


def _pretrain(cfg: RLTrainConfig, model, venv, eval_env, train_dirs, prior: str, out: Path):
    """Clone the scripted controller (demos.py), evaluate the clone on the held-out objects and
    save it as the run's 0-step checkpoint, so that a resumed run does not clone again."""
    from stable_baselines3.common.vec_env import sync_envs_normalization

    from masslift.rl.demos import behaviour_clone, collect_demos

    env = gymnasium.make(cfg.env_id, objects=train_dirs, prior=prior, disable_env_checker=True,
                         model_cache_size=min(len(train_dirs), MODEL_CACHE_MAX),
                         **cfg.env_kwargs)  # fmt: skip
    t0 = time.perf_counter()
    try:
        demos = collect_demos(env, cfg.demo_episodes, cfg.seed + 2_000_003)
    finally:
        env.close()
    t1 = time.perf_counter()
    fit = behaviour_clone(model, venv, demos, cfg.bc_epochs, cfg.seed)
    t2 = time.perf_counter()
    if venv is not None:
        sync_envs_normalization(venv, eval_env)
    success = held_out_success(model, eval_env, cfg.eval_episodes)
    atomic_write_json(out / "pretrain.json", fit | {
        "demo_episodes": demos.episodes, "kept": demos.kept, "collect_s": t1 - t0,
        "fit_s": t2 - t1, "held_out_success": success,
    })  # fmt: skip
    _save_checkpoint(model, venv, out / "checkpoints")


def _save_checkpoint(model, venv, folder: Path) -> None:
    """The policy and its statistics as a checkpoint of ``model.num_timesteps`` steps, named as
    CheckpointCallback names them."""
    steps = model.num_timesteps
    folder.mkdir(parents=True, exist_ok=True)
    _save_policy(model, venv, folder / f"model_{steps}_steps.zip",
                 folder / f"model_vecnormalize_{steps}_steps.pkl")  # fmt: skip


def held_out_success(model, eval_env, episodes: int) -> float:
    """Success rate of ``model``'s deterministic actions over ``episodes`` episodes."""
    from stable_baselines3.common.evaluation import evaluate_policy

    successes = []

    def record(local: dict[str, Any], _globals) -> None:
        if local["done"]:
            successes.append(bool(local["info"].get(SUCCESS_KEY, False)))

    evaluate_policy(model, eval_env, n_eval_episodes=episodes, deterministic=True,
                    callback=record)  # fmt: skip
    return float(np.mean(successes))


def _for_space(normalize: dict[str, Any] | None, space) -> dict[str, Any] | None:
    """VecNormalize's arguments with ``norm_obs_keys`` cut to the keys ``space`` has: an env
    option may hide some entries (``policy_privileged=False``)."""
    if normalize is None or normalize.get("norm_obs_keys") is None:
        return normalize
    return normalize | {
        "norm_obs_keys": [k for k in normalize["norm_obs_keys"] if k in space.spaces]
    }


def _save_final(model, venv, out: Path) -> None:
    """The policy and its VecNormalize statistics as ``final_model.zip`` + ``vecnormalize.pkl``."""
    _save_policy(model, venv, out / "final_model.zip", out / "vecnormalize.pkl")


def _save_policy(model, venv, zip_path: Path, stats_path: Path) -> None:
    """The policy and (``venv`` not None) its statistics, each written to a temporary file and
    renamed; the statistics first, so that a kill in between leaves no policy without them."""
    if venv is not None:
        tmp = stats_path.with_name(f".{stats_path.name}.{os.getpid()}")
        venv.save(str(tmp))
        os.replace(tmp, stats_path)
    tmp = zip_path.with_name(f".{zip_path.name}.{os.getpid()}")
    model.save(str(tmp))
    os.replace(tmp, zip_path)


def eval_history(run: Path) -> list[dict[str, Any]]:
    """The held-out evaluations of every start of the run, in step order (a behaviour clone's
    at step 0, without a reward): env steps, mean reward, success rate and ``train_s`` of each
    (training seconds up to it, the earlier starts' and the clone's included:
    :func:`training_clock`; None where the logs do not tell). A start's evaluations after the
    checkpoint the next start resumed from are left out: that training was lost."""
    starts = sorted({int(p.name.removeprefix("from_")) for folder in ("eval", "logs")
                     for p in (run / folder).glob("from_*") if p.name[5:].isdigit()})  # fmt: skip
    rows, clock = [], None
    for start, end in zip(starts, [*starts[1:], math.inf], strict=True):
        clock = training_clock(run / "logs" / f"from_{start}" / "progress.csv", start, clock)
        path = run / "eval" / f"from_{start}" / "evaluations.npz"
        if not path.is_file():
            continue
        with np.load(path) as ev:
            successes = ev["successes"] if "successes" in ev.files else None
            for i, (t, r) in enumerate(zip(ev["timesteps"], ev["results"], strict=True)):
                if t > end:
                    continue
                rate = None if successes is None else float(np.mean(successes[i]))
                train_s = clock(int(t))
                rows.append({"timesteps": int(t), "mean_reward": float(np.mean(r)),
                             "success_rate": rate,
                             "train_s": None if math.isnan(train_s) else train_s})  # fmt: skip
    if (run / "pretrain.json").is_file():  # the behaviour clone, before any RL step
        clone = read_json(run / "pretrain.json")
        clone_s = clone["collect_s"] + clone["fit_s"]  # part of the training time
        for row in rows:
            row["train_s"] = None if row["train_s"] is None else row["train_s"] + clone_s
        rows.append({"timesteps": 0, "mean_reward": None,
                     "success_rate": clone["held_out_success"], "train_s": clone_s})  # fmt: skip
    return sorted(rows, key=lambda row: row["timesteps"])


def training_clock(
    progress_csv: Path, start: int, previous: Callable[[int], float] | None = None
) -> Callable[[int], float]:
    """Env steps -> training seconds of the start of a run that began at ``start`` steps, from
    its ``progress.csv``: the earlier starts' seconds up to ``start`` (``previous``, the clock
    of the start before it) plus this start's, linear between its logged points and at its mean
    rate after the last. The points are the evaluations' ``time/train_s``; logs without it
    give SB3's ``time/time_elapsed`` instead (whole seconds, evaluations included). NaN
    without any."""
    offset = 0.0 if previous is None else previous(start)
    exact, coarse = [], []
    if progress_csv.is_file():
        with open(progress_csv, newline="") as f:
            for row in csv.DictReader(f):
                steps = row.get("time/total_timesteps")
                if not steps:
                    continue
                if row.get("time/train_s"):
                    exact.append((int(float(steps)), float(row["time/train_s"])))
                elif row.get("time/time_elapsed"):
                    coarse.append((int(float(steps)), float(row["time/time_elapsed"])))
    points = sorted(exact or coarse)
    if not points:
        return lambda steps: math.nan
    steps_at = np.array([start] + [p[0] for p in points], dtype=float)
    seconds = np.array([0.0] + [p[1] for p in points])
    span = steps_at[-1] - start
    rate = seconds[-1] / span if span > 0 else math.nan  # s per env step

    def clock(steps: int) -> float:
        if steps <= steps_at[-1]:
            return offset + float(np.interp(steps, steps_at, seconds))
        return offset + float(seconds[-1] + (steps - steps_at[-1]) * rate)

    return clock
