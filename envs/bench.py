"""``masslift bench env``: environment steps per second on one core.

Modes, each on the same objects (procedural ones built into a temporary folder unless given):
- ``state, random actions``: ``gymnasium.make("MassLift-v0")`` stepped with seeded uniform
  actions, reset when an episode ends (resets are part of the cost, as in training);
- ``state, scripted controller``: whole grasp-and-lift episodes (contact-rich);
- ``state, random actions, one episode`` and ``raw mj_step (same trajectory)``: random actions
  without resets, then the very same controls replayed from the same reset in a bare
  ``mj_step(model, data, 20)`` loop, i.e. the physics alone of the identical trajectory; the
  raw rate (per 20 mj_steps) bounds what any Python env could reach;
- ``rgbd WxH, random actions``: the state mode plus one Kinect RGB-D render per step;
- start-up: in a fresh Python process each, the import of ``masslift.envs``, ``gymnasium.make``
  and the first ``reset`` (which compiles the object's scene), for the state and the rgbd env:
  what every vector-env worker pays before its first step.
The process is pinned to one CPU core while measuring. Rates are wall-clock; CPU-time rates are
reported too because a shared machine's load inflates wall time.
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from masslift.envs.registration import MAX_EPISODE_STEPS

TARGET_STATE_STEPS_PER_S = 1500.0


def _pinned() -> Callable[[], None]:
    """Pin to the current core; returns the function restoring the caller's affinity."""
    if not hasattr(os, "sched_setaffinity"):
        return lambda: None
    old = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(old)})
    return lambda: os.sched_setaffinity(0, old)


def _timed(fn: Callable[[], int]) -> tuple[int, float, float]:
    w0, c0 = time.perf_counter(), time.process_time()
    n = fn()
    return n, time.perf_counter() - w0, time.process_time() - c0


def _random_steps(env, steps: int, seed: int) -> int:
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    for _ in range(steps):
        action = rng.uniform(-1.0, 1.0, 5).astype(np.float32)
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return steps


def _scripted_steps(env, steps: int, seed: int) -> int:
    from masslift.envs.controller import ScriptedLiftController

    policy = ScriptedLiftController(env.unwrapped.config)
    n, episode = 0, 0
    while n < steps:
        obs, _ = env.reset(seed=seed + episode)
        policy.reset(env.unwrapped.asset)
        episode += 1
        for _ in range(MAX_EPISODE_STEPS):
            obs, _, terminated, truncated, _ = env.step(policy(obs))
            n += 1
            if terminated or truncated or n >= steps:
                break
    return n


def _record_controls(env, steps: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Random actions on the unwrapped env without resets; the controls MuJoCo saw each step."""
    u = env.unwrapped
    rng = np.random.default_rng(seed)
    u.reset(seed=seed)
    fingers = u.scene.idx.finger_dof
    controls = []
    for _ in range(steps):
        u.step(rng.uniform(-1.0, 1.0, 5).astype(np.float32))
        controls.append((u.data.ctrl.copy(), u.model.dof_damping[fingers].copy()))
    return controls


def _raw_steps(env, controls: list[tuple[np.ndarray, np.ndarray]], seed: int) -> int:
    """Replays ``controls`` from the same reset with nothing but ``mj_step``: the physics alone
    of exactly the trajectory the env computed."""
    import mujoco

    u = env.unwrapped
    u.reset(seed=seed)
    model, data, fingers = u.model, u.data, u.scene.idx.finger_dof
    substeps = u.config.substeps
    for ctrl, damping in controls:
        data.ctrl[:] = ctrl
        model.dof_damping[fingers] = damping
        mujoco.mj_step(model, data, substeps)
    return len(controls) * substeps


# Run in a fresh interpreter so that imports, JIT compilation and GL set-up are all counted.
_STARTUP_SCRIPT = """
import json, sys, time
t0 = time.perf_counter()
import gymnasium
import masslift.envs
from masslift.assets.object_asset import load_library
t1 = time.perf_counter()
assets = load_library(sys.argv[2])
t2 = time.perf_counter()
env = gymnasium.make(sys.argv[1], objects=assets, disable_env_checker=True)
t3 = time.perf_counter()
env.reset(seed=0)
t4 = time.perf_counter()
env.close()
print(json.dumps({"import_s": t1 - t0, "make_s": t3 - t2, "first_reset_s": t4 - t3}))
"""


def _startup(env_id: str, library: str) -> dict[str, Any]:
    """Import, make and first-reset times (s) of ``env_id`` in a fresh process."""
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    done = subprocess.run(
        [sys.executable, "-c", _STARTUP_SCRIPT, env_id, library],
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    if done.returncode != 0:
        raise RuntimeError(f"bench env: start-up of {env_id} failed: {done.stderr.strip()[-2000:]}")
    return {"mode": f"start-up, {env_id}", **json.loads(done.stdout.strip().splitlines()[-1])}


def _bench_objects(objects: Path | None, n_objects: int, seed: int, tmp: str) -> list[Any]:
    from masslift.assets.object_asset import load_library

    if objects is not None:
        return load_library(objects)
    from masslift.assets.procedural import build_procedural

    return [build_procedural(i, seed, Path(tmp)) for i in range(n_objects)]


def run_benchmark(
    steps: int = 2000,
    rgbd_steps: int | None = None,
    objects: Path | None = None,
    n_objects: int = 8,
    seed: int = 0,
    image_sizes: Sequence[tuple[int, int]] = ((128, 128), (640, 480)),
) -> dict[str, Any]:
    """Measure every mode; ``{"modes": [{"mode", "steps_per_s", "cpu_steps_per_s", ...}]}``."""
    import gymnasium

    import masslift.envs  # noqa: F401 - registers the ids
    from masslift.envs.base import unwrap_scene_env

    if steps < 1 or n_objects < 1:
        raise ValueError(f"bench env: steps ({steps}) and n_objects ({n_objects}) must be >= 1")
    rgbd_steps = rgbd_steps or max(steps // 10, 1)
    modes = []
    with tempfile.TemporaryDirectory(prefix="masslift_bench_env_") as tmp:
        assets = _bench_objects(objects, n_objects, seed, tmp)
        library = str(objects) if objects is not None else tmp
        startup = [_startup(env_id, library) for env_id in ("MassLift-v0", "MassLiftRGBD-v0")]
        restore = _pinned()
        try:
            state = gymnasium.make("MassLift-v0", objects=assets, disable_env_checker=True)
            # Warm-up: compile every object's scene once, outside the timings.
            for a in assets:
                state.reset(seed=seed, options={"object_id": a.id})
            substeps = unwrap_scene_env(state).config.substeps
            controls: list[tuple[np.ndarray, np.ndarray]] = []

            def one_episode() -> int:
                controls.extend(_record_controls(state, steps, seed))
                return len(controls)

            runs = [
                ("state, random actions", lambda: _random_steps(state, steps, seed), 1),
                ("state, scripted controller", lambda: _scripted_steps(state, steps, seed), 1),
                # These two share one trajectory (no resets): their ratio is the env's own cost.
                ("state, random actions, one episode", one_episode, 1),
                (
                    "raw mj_step (same trajectory)",
                    lambda: _raw_steps(state, controls, seed),
                    substeps,
                ),
            ]
            for mode, fn, per_env_step in runs:
                done, wall, cpu = _timed(fn)
                row: dict[str, Any] = {
                    "mode": mode,
                    "steps": done // per_env_step,
                    "steps_per_s": done / per_env_step / wall,
                    "cpu_steps_per_s": done / per_env_step / cpu,
                }
                if per_env_step > 1:
                    row["mj_steps_per_s"] = done / wall
                    row["note"] = f"env-equivalent ({per_env_step} mj_step per env step)"
                elif mode == "state, random actions":
                    met = row["steps_per_s"] >= TARGET_STATE_STEPS_PER_S
                    row["note"] = f"target >= {TARGET_STATE_STEPS_PER_S:.0f}: " + (
                        "met" if met else "not met"
                    )
                modes.append(row)
            state.close()
            for width, height in image_sizes:
                env = gymnasium.make(
                    "MassLiftRGBD-v0",
                    objects=assets,
                    image_width=width,
                    image_height=height,
                    disable_env_checker=True,
                )
                env.reset(seed=seed)  # GL context and scene upload outside the timing
                done, wall, cpu = _timed(functools.partial(_random_steps, env, rgbd_steps, seed))
                modes.append(
                    {
                        "mode": f"rgbd {width}x{height}, random actions",
                        "steps": done,
                        "steps_per_s": done / wall,
                        "cpu_steps_per_s": done / cpu,
                    }
                )
                env.close()
        finally:
            restore()
    return {
        "objects": str(objects) if objects else f"{n_objects} procedural (seed {seed})",
        "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "modes": modes,
        "startup": startup,
    }


def format_table(result: dict[str, Any]) -> str:
    """The benchmark as a Markdown table."""
    lines = [
        f"objects: {result['objects']}; 1-min load average {result['load_average_1min']:.1f}",
        "",
        "| mode | env steps/s (wall) | env steps/s (CPU time) | note |",
        "|---|---|---|---|",
    ]
    for m in result["modes"]:
        note = m.get("note", "")
        if "mj_steps_per_s" in m:
            note = f"{m['mj_steps_per_s']:.0f} mj_step/s; {note}"
        lines.append(
            f"| {m['mode']} | {m['steps_per_s']:.0f} | {m['cpu_steps_per_s']:.0f} | {note} |"
        )
    lines += ["", "| start-up (fresh process) | import (s) | make (s) | first reset (s) |"]
    lines.append("|---|---|---|---|")
    for m in result.get("startup", []):
        lines.append(
            f"| {m['mode']} | {m['import_s']:.2f} | {m['make_s']:.2f} | {m['first_reset_s']:.2f} |"
        )
    return "\n".join(lines)
