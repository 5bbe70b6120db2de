"""masslift.envs: the MassLift Gymnasium environment, mass priors and the scripted controller.

- ``masslift.envs.lift.MassLiftEnv`` (``gymnasium.make("MassLift-v1", objects=..., prior=...,
  obs_mode=...)``; the ids, and the two ``-v0`` ids without ``mass_prior_sigma``, in
  ``registration.py``), its ``evaluate()`` outcome dict, and
  ``masslift.envs.carry.MassCarryEnv`` (``MassCarry-v1``: carry 30 cm, set down within 5 s),
  both thin task files over ``masslift.envs.grasp.GraspTaskEnv``, and
  ``masslift.envs.grip.MassLiftGripEnv`` (``MassLiftGrip-v1``: one action, the grip force) and
  ``masslift.envs.grip_adjust.MassLiftGripAdjustEnv`` (``MassLiftGripAdjust-v1``: the grip
  force, changed every few control steps of the lift);
- ``masslift.envs.priors``: ``MassPrior`` (``estimate(ctx)`` -> ``MassEstimate``: mass and
  ``sigma_log``), ``OraclePrior``, ``NoisyOraclePrior``, ``ConstantPrior``, ``EstimatorPrior``,
  ``NoPrior``, ``make_prior(spec)``;
- ``masslift.envs.controller.ScriptedLiftController`` (F = s m (g + a) / (2 mu), from
  m exp(z sigma) with ``grip_z``) and ``ScriptedCarryController``;
- ``masslift.envs.rollout.run_rollouts`` and ``masslift.envs.bench.run_benchmark`` behind
  ``masslift rollout`` and ``masslift bench env``.

Importing this package registers the ids (``register_envs``, once); nothing heavy is imported.
"""

from masslift.envs.registration import register_envs

register_envs()
