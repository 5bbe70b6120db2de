"""The one place where masslift's Gymnasium ids are registered.

``register_envs()`` is called once by ``masslift.envs`` (Gymnasium's own pattern); it is
idempotent. ``gymnasium.make("masslift.envs:MassLift-v0")`` imports the package itself, so no
prior import is needed. Ids:

| id | variant |
|---|---|
| ``MassLift-v0`` | state observations (privileged object state included), dense reward |
| ``MassLiftSparse-v0`` | state observations, sparse reward (1 on success) |
| ``MassLiftRGBD-v0`` | adds the Kinect RGB, depth and K at 128 x 128 |
| ``MassLiftRGBD640-v0`` | the same at the sensor's 640 x 480 |
| ``MassCarry-v0`` | carry the object 30 cm and set it down within 5 s (``carry.py``) |
| ``MassLiftGrip-v0`` | one action, the grip force; the scripted controller lifts (``grip.py``) |

Every id takes ``objects=`` (default: the procedural library, built on first use), ``prior=``
(default ``"oracle"``), ``obs_mode=``, ``render_mode=`` and any ``LiftConfig`` field as keyword
arguments (``CarryConfig`` fields for MassCarry). Lift episodes are limited to 8 s (200 steps
at 25 Hz), carry episodes to its 5 s time limit (125 steps); a grip episode ends after its one
step.
"""

from __future__ import annotations

import gymnasium

ENTRY_POINT = "masslift.envs.lift:MassLiftEnv"
CARRY_ENTRY_POINT = "masslift.envs.carry:MassCarryEnv"
MAX_EPISODE_STEPS = 200  # the lift: 8 s at 25 Hz
CARRY_MAX_EPISODE_STEPS = 125  # the carry's time limit, CarryConfig.time_limit_s = 5 s
# id -> (entry point, time limit in steps, keyword arguments)
ENV_IDS = {
    "MassLift-v0": (ENTRY_POINT, MAX_EPISODE_STEPS, {}),
    "MassLiftSparse-v0": (ENTRY_POINT, MAX_EPISODE_STEPS, {"reward_mode": "sparse"}),
    "MassLiftRGBD-v0": (ENTRY_POINT, MAX_EPISODE_STEPS, {"obs_mode": "rgbd"}),
    "MassLiftRGBD640-v0": (
        ENTRY_POINT, MAX_EPISODE_STEPS, {"obs_mode": "rgbd", "image_width": 640, "image_height": 480},
    ),
    "MassCarry-v0": (CARRY_ENTRY_POINT, CARRY_MAX_EPISODE_STEPS, {}),
    # One decision: the grip force; the scripted controller runs the lift inside the step.
    "MassLiftGrip-v0": ("masslift.envs.grip:MassLiftGripEnv", None, {}),  # ends itself
}  # fmt: skip
TASK_IDS = {"lift": "MassLift-v0", "carry": "MassCarry-v0"}  # what bench grasp --task runs


def register_envs() -> None:
    """Register every id in ``ENV_IDS`` with Gymnasium (no-op for ids already registered)."""
    for env_id, (entry_point, steps, kwargs) in ENV_IDS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id, entry_point=entry_point, max_episode_steps=steps, kwargs=dict(kwargs)
        )
