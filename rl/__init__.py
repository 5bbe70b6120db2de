"""masslift.rl: reinforcement-learning policies that consume mass priors (Stable-Baselines3).

- ``config``: ``RLTrainConfig`` and the per-env-id hyperparameters (``hyperparams/*.yml``, the
  RL Zoo's format, so ``rl_zoo3 train --conf-file`` runs the same settings).
- ``train``: ``masslift rl train``: vectorised envs on the training objects, VecNormalize,
  evaluation on held-out objects, checkpoints, resume after a kill, CSV and TensorBoard logs.
- ``evaluate``: ``masslift rl eval``: a trained policy on the held-out objects with
  deterministic actions, on the episodes ``bench grasp`` runs (paired with its controllers).
- ``cli``: the subcommands.

The envs (``masslift.envs``) hold no training code; this package only wraps them.
"""
