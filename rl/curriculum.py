"""Scripted starts: a training curriculum for the full-control lift (``rl train --scripted-start``).

PPO from the lift's reset does not find the open-descend-close sequence within the training
budget (benchmarks/RESULTS.md, RL): it learns to hover over the object with the fingers shut.
Starting a share of the training episodes from a state the scripted controller reaches on its
way to the lift (a reset to demonstration states, as in Nair et al. 2018 and
Salimans and Chen 2018) puts the policy next to the grasp from its first updates, so the grasp,
lift and hold terms pay early, and the states on the approach teach it the way there.

Only training envs are wrapped: held-out evaluation (``EvalCallback``, ``rl eval``, ``bench
grasp --policies``) always starts from the env's own reset.
"""

from __future__ import annotations

from typing import Any

import gymnasium

# A prefix of up to 60 control steps covers most of the scripted controller's way from reset
# to the lift on the default library (approach, descend, close, squeeze), so it hands over
# anywhere on that way, the squeeze included; it stops early at the lift: the policy always
# lifts.
MAX_PREFIX_STEPS = 60


def check_task(env_class: type, privileged: bool = True) -> None:
    """Raise ``ValueError`` unless the scripted controller can drive ``env_class`` (for scripted
    starts and demonstrations): a full-control grasp task whose observation has the object's
    true state, which the controller plans on."""
    from masslift.envs.grasp import GraspTaskEnv
    from masslift.envs.grip import MassLiftGripEnv

    if not issubclass(env_class, GraspTaskEnv) or issubclass(env_class, MassLiftGripEnv):
        raise ValueError(
            f"scripted starts and demonstrations are for the full-control tasks (MassLift, "
            f"MassCarry), not "
            f"{env_class.__name__}: the grip tasks script the approach themselves"
        )
    if not privileged:
        raise ValueError("scripted starts and demonstrations need privileged=True: the scripted "
                         "controller plans on the object's true state")  # fmt: skip


class ScriptedStart(gymnasium.Wrapper):
    """On reset, with probability ``prob``, run the scripted controller for ``k`` control steps
    (``k`` uniform in 0..``max_steps``, ending early when it starts the lift) and return that
    state. Draws come from the env's own ``np_random`` (seeded by ``reset(seed=)``), so a seed
    gives the same starts. The prefix steps are not the policy's: the time limit and Monitor
    count from the hand-over. A prefix that ends the episode (the object falls) is discarded:
    the env is reset again and that episode starts from the reset."""

    def __init__(self, env: gymnasium.Env, prob: float, max_steps: int = MAX_PREFIX_STEPS) -> None:
        from masslift.envs.base import unwrap_scene_env

        super().__init__(env)
        base = unwrap_scene_env(env)
        check_task(type(base), base.config.privileged)
        if not 0.0 <= prob <= 1.0:
            raise ValueError(f"scripted_start must be in [0, 1], got {prob}")
        if max_steps < 0:
            raise ValueError(f"max_steps must be >= 0, got {max_steps}")
        self.prob, self.max_steps = float(prob), int(max_steps)
        self.prefix_steps = 0  # control steps the controller ran in the last reset

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        from masslift.envs.base import unwrap_scene_env
        from masslift.envs.controller import Phase, ScriptedLiftController

        obs, info = self.env.reset(seed=seed, options=options)
        base = unwrap_scene_env(self.env)
        rng = base.np_random
        self.prefix_steps = 0
        if self.prob == 0.0 or rng.random() >= self.prob:
            return obs, info
        k = int(rng.integers(0, self.max_steps + 1))
        controller = ScriptedLiftController(base.config)
        controller.reset(base.asset)
        for _ in range(k):
            action = controller(obs)
            if controller.phase >= Phase.LIFT:
                break
            # The base env's step: the wrappers' time limit must not count the prefix.
            obs, _, terminated, truncated, info = base.step(action)
            self.prefix_steps += 1
            if terminated or truncated:
                self.prefix_steps = 0
                return self.env.reset(options=options)
        return obs, info
