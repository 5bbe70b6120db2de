"""masslift.envs: the MassLift Gymnasium environment, mass priors and the scripted controller.

- ``masslift.envs.lift.MassLiftEnv`` (``gymnasium.make("MassLift-v0", objects=..., prior=...,
  obs_mode=...)``; ids in ``registration.py``), its ``evaluate()`` outcome dict, and
  ``masslift.envs.carry.MassCarryEnv`` (``MassCarry-v0``: carry 30 cm, set down within 5 s),
  both thin task files over ``masslift.envs.grasp.GraspTaskEnv``, and
  ``masslift.envs.grip.MassLiftGripEnv`` (``MassLiftGrip-v0``: one action, the grip force);
- ``masslift.envs.priors``: ``MassPrior``, ``OraclePrior``, ``NoisyOraclePrior``,
  ``ConstantPrior``, ``EstimatorPrior``, ``NoPrior``, ``make_prior(spec)``;
- ``masslift.envs.controller.ScriptedLiftController`` (F = s m (g + a) / (2 mu)) and
  ``ScriptedCarryController``;
- ``masslift.envs.rollout.run_rollouts`` and ``masslift.envs.bench.run_benchmark`` behind
  ``masslift rollout`` and ``masslift bench env``.

Importing this package registers the ids (``register_envs``, once); nothing heavy is imported.
"""

from masslift.envs.registration import register_envs

register_envs()
