"""MassLiftGrip: choose the grip force; the scripted controller does everything else.

## Description
MassLift (``lift.py``) with one decision left to the policy. On reset the scripted controller
(``ScriptedLiftController``) approaches, descends and closes the fingers until they touch the
object; the observation is taken there, before any squeeze. The single action sets the grip
force; the controller then ramps to it, lifts 10 cm and holds for 2 s, and the episode ends. It
isolates the decision a mass prior is for: how hard to squeeze an object of unknown mass.

## Action Space
``Box(-1, 1, (1,), float32)``: the grip force, log-uniform in the action between ``F_MIN_N``
(0.5 N) at -1 and the gripper's ``max_grip_force_n`` (150 N) at +1.

## Observation Space
MassLift's ``Dict`` (``lift.py``), at the moment both fingers touch the object: proprioception,
``mass_prior`` / ``mass_prior_valid``, in v1 ``mass_prior_sigma`` (the prior's uncertainty,
std of ln mass in [0, 5]; ln kg) and the privileged object state. Identical in every prior
condition (no prior: zeros with valid 0). With ``policy_privileged=False`` the policy's
observation drops the privileged object state (pose, velocity, centre of mass, box:
``PRIVILEGED_KEYS``) and keeps what a robot senses (its own state, the finger width at contact,
the finger forces) and the prior; the scripted controller still plans on the full state. It
asks whether a prior helps a policy that does not see the object's true box.

## Rewards
1 on success; -1 if the object was crushed; 0 otherwise (it slipped or was not held).
``info`` carries ``reward_success``, ``reward_crush`` and the whole ``evaluate()`` dict.

## Success
MassLift's ``evaluate()["success"]`` at the end of the scripted lift and hold.

## Version History
- v1: MassLift-v1's observation (``mass_prior_sigma`` included; ``info`` adds
  ``mass_prior_sigma_log``) and finger drive (see ``lift.py``; the scripted close runs at 2 N),
  and the scripted approach, which plans the pinch on the object's collision pieces
  (``pinch.py``: where both pads face its outline, gripping for the torque of a pinch off the
  centre of mass). Takes ``policy_privileged`` (default True, the observation above); there is
  no v0. ``MassLiftGrip-v1``; the class default.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
from gymnasium import spaces

from masslift.envs.controller import ControllerConfig, Phase, ScriptedLiftController
from masslift.envs.grasp import PRIVILEGED_KEYS
from masslift.envs.lift import MassLiftEnv

F_MIN_N = 0.5  # the lightest grip a policy can ask for
INNER_STEPS = 200  # the lift's time limit, for the whole scripted episode


class MassLiftGripEnv(MassLiftEnv):
    """The grip-force task; see the module docstring."""

    def __init__(
        self, objects=None, prior="oracle", *, controller=None, policy_privileged=True, **kwargs
    ) -> None:
        super().__init__(objects, prior, **kwargs)
        if not isinstance(policy_privileged, bool):
            raise ValueError(f"policy_privileged must be True or False, got {policy_privileged!r}")
        self.policy_privileged = policy_privileged
        if not policy_privileged:
            self.observation_space = spaces.Dict(
                {k: v for k, v in self._full_obs_space.items() if k not in PRIVILEGED_KEYS}
            )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.controller_config = controller or ControllerConfig()
        self._policy = ScriptedLiftController(self.config, self.controller_config)
        self._obs: dict[str, np.ndarray] | None = None
        self._steps = 0
        # Control steps one decision runs: here the whole scripted episode, one decision.
        self._decision_steps = INNER_STEPS

    def _init_kwargs(self) -> dict[str, Any]:
        return super()._init_kwargs() | {
            "controller": self.controller_config,
            "policy_privileged": self.policy_privileged,
        }

    def _policy_view(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """What the policy observes of the controller's full observation ``obs``."""
        if self.policy_privileged:
            return obs
        return {k: v for k, v in obs.items() if k not in PRIVILEGED_KEYS}

    def force_n(self, action) -> float:
        """The grip force of ``action`` (log-uniform from F_MIN_N to the gripper maximum)."""
        a = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], -1.0, 1.0))
        lo, hi = math.log(F_MIN_N), math.log(self.config.max_grip_force_n)
        return math.exp(lo + (a + 1.0) / 2.0 * (hi - lo))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = super().reset(seed=seed, options=options)
        self._policy.reset(self.asset)
        self._steps = 0
        # Scripted approach until the fingers stand on the object, before the squeeze.
        while self._policy.phase < Phase.SQUEEZE and self._steps < INNER_STEPS:
            obs, _, terminated, _, info = super().step(self._policy(obs))
            self._steps += 1
            if terminated:
                break
        self._keep_decision_obs(obs)
        return self._policy_view(obs), info

    def step(self, action):
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (1,) or not np.isfinite(a).all() or abs(a[0]) > 1.0 + 1e-6:
            raise ValueError(f"action must be one finite value in [-1, 1], got {action!r}")
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        self._policy.grip_force_n = self.force_n(a)
        obs, over = self._run_controller(self._decision_steps)
        ev = self.evaluate()
        reward, terms = self._get_rew(ev)
        info = self._get_info(ev, terms)
        info["grip_force_n_chosen"] = self._policy.grip_force_n
        self._keep_decision_obs(None if over else obs)
        return self._policy_view(obs), reward, over, False, info

    def _run_controller(self, max_steps: int) -> tuple[dict[str, np.ndarray], bool]:
        """The scripted controller from the decision observation for at most ``max_steps``
        control steps: (the last observation, whether the episode is over). It is over on
        termination, at the scripted episode's ``INNER_STEPS`` and when ``_settled``."""
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        obs, over = self._obs, False
        for _ in range(max_steps):
            if over or self._steps >= INNER_STEPS:
                break
            obs, _, terminated, _, _ = super().step(self._policy(obs))
            self._steps += 1
            over = terminated or self._settled()
        return obs, over or self._steps >= INNER_STEPS

    def _settled(self) -> bool:
        """Subclass hook: the outcome is final before the scripted episode ends. The one
        decision of MassLiftGrip runs the scripted episode to its end whatever happens."""
        return False

    def _keep_decision_obs(self, obs: dict[str, np.ndarray] | None) -> None:
        """The observation the next decision continues from, as a copy: a caller that edits the
        returned arrays in place (a normaliser) must not steer the scripted controller."""
        self._obs = None if obs is None else {k: v.copy() for k, v in obs.items()}

    def _get_rew(self, ev: dict[str, Any]) -> tuple[float, dict[str, float]]:
        """(total, terms): 1 on success, -1 once crushed (both end the episode)."""
        terms = {"success": float(ev["success"]), "crush": -float(ev["crushed"])}
        return sum(terms.values()), terms

    def _get_task_state(self) -> dict[str, Any]:
        obs = None if self._obs is None else {k: v.copy() for k, v in self._obs.items()}
        return super()._get_task_state() | {
            "policy": copy.deepcopy(self._policy),
            "decision_obs": obs,
            "inner_steps": self._steps,
        }

    def _set_task_state(self, state: dict[str, Any]) -> None:
        super()._set_task_state(state)
        self._policy = copy.deepcopy(state["policy"])
        obs = state["decision_obs"]
        self._obs = None if obs is None else {k: v.copy() for k, v in obs.items()}
        self._steps = int(state["inner_steps"])
