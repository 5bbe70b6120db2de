"""MassLift: grasp an object from a table, lift it 10 cm and hold it for 2 s.

## Description
A parallel-jaw gripper on a Cartesian gantry (x, y, z, wrist yaw; force-limited position servos)
stands over a table with one object from the asset library. The fingers (25 cm pads, 26 cm
stroke) are force-controlled like a real gripper: they move at 15 cm/s until blocked and then
press with the commanded force, up to ``max_grip_force_n`` (150 N). Each object
has a crush force from its material and category (a paper cup takes a few newtons, a steel can
hundreds): squeezing harder crushes it. A light grip lets a heavy object slip; a hard grip
crushes a fragile one. The mass prior (oracle, noisy, constant, a trained visual estimator or
none) is in the observation, with its uncertainty, so that a policy can choose the grip before
it touches the object. A view-based prior (estimator, python) sees the robot's Kinect view at
reset; with ``prior_views=K`` (1 to 5, default 1) it fuses K views: the rig's pose, then the
rig swung about the vertical through the object's origin, at the same distance and height, by
+30, -30, +60 and -60 degrees (``PRIOR_VIEW_AZIMUTHS_DEG``). Those views are clean renders
unless ``prior_view_noise="kinect_v1"``: then their depth passes through datagen's Kinect v1
noise model (the sensor the estimator trained on), seeded per episode from ``self.np_random``.
Physics: 2 ms steps, elliptic friction cones, impratio 10, a noslip pass, stiff object contacts
(time constant 4 ms) and island sleeping for resting objects; control at 25 Hz. The object
pose, the friction (x 0.8-1.2 of the asset's) and the gripper start are drawn on reset from
``self.np_random``; ``reset(options={"object_id": ...})`` picks the object.

## Action Space
``Box(-1, 1, (5,), float32)``; out-of-range or non-finite actions raise ``ValueError``.

| index | action | unit at +1 |
|---|---|---|
| 0, 1, 2 | change of the gripper's x, y, z servo target | ``max_delta_m`` (0.02 m) per step |
| 3 | change of the wrist yaw target | ``max_delta_yaw_rad`` (0.15 rad) per step |
| 4, v0 and v1 (``grip_action="linear"``) | finger force: > 0 closes, < 0 opens (at 0.15 m/s, then pressing with it), 0 leaves them free | ``max_grip_force_n`` (150 N) |
| 4, v2 (``grip_action="log"``) | finger force in log space: < 0 opens (``OPEN_COMMAND``, as -0.1 above); a in [0, 1] closes with F = ``F_MIN_N`` (``max_grip_force_n`` / ``F_MIN_N``)^a: 0.5 N at 0, 150 N at 1 | ``max_grip_force_n`` (150 N) |

Targets lead the measured position by at most ``max_target_lead_m`` (no wind-up when blocked).
``action_force_n(action)`` gives the closing force (N) an action commands in either mode.

## Observation Space
A ``Dict`` of float32 boxes with finite bounds (positions in the table frame: origin at the
centre of the table surface, world axes, +z up); every call returns fresh arrays:

| key | shape | meaning | unit |
|---|---|---|---|
| gripper_pos_m | (3,) | pinch point (between the pads) | m |
| gripper_vel_m_s | (3,) | its velocity | m/s |
| gripper_yaw_rad | (1,) | wrist yaw (0: fingers close along y) | rad |
| gripper_target | (4,) | servo targets x, y, z, yaw | m, m, m, rad |
| finger_width_m | (1,) | distance between the finger pads | m |
| finger_force_n | (2,) | finger motor force (+ closes); measured squeeze force on the object | N |
| mass_prior | (1,) | ln(prior mass / 1 kg); 0 without a prior | ln kg |
| mass_prior_valid | (1,) | 1 if a prior is given, else 0 | - |
| mass_prior_sigma | (1,) | the prior's uncertainty, std of ln(mass), clipped to [0, 5]; v1 only | ln kg |
| wrist_force_n | (3,) | wrist force-torque sensor: tared force at the wrist flange, sensor frame (it yaws with the hand, z up), within twice the range (+-290, +-290, +-580); v3 only | N |
| wrist_torque_n_m | (3,) | tared torque about the flange, sensor frame, within +-10; v3 only | N m |
| posterior_mass | (1,) | ln(posterior mass / 1 kg): the prior updated by the wrist's weighings after lift-off, clipped to [-12, 12]; v3 only | ln kg |
| posterior_sigma | (1,) | the posterior's std of ln(mass), clipped to [0, 5]; v3 only | ln kg |
| object_pos_m | (3,) | object origin (bounding-box centre); ``privileged`` only | m |
| object_quat | (4,) | object orientation (w, x, y, z); ``privileged`` only | - |
| object_vel_m_s | (3,) | object linear velocity; ``privileged`` only | m/s |
| object_angvel_rad_s | (3,) | object angular velocity, world frame; ``privileged`` only | rad/s |
| object_com_m | (3,) | object centre of mass; ``privileged`` only | m |
| object_dims_m | (3,) | bounding-box extents in the object frame; ``privileged`` only | m |
| rgb | (H, W, 3) uint8 | Kinect colour image; ``obs_mode="rgbd"`` only | - |
| depth_m | (H, W) | Kinect planar depth, 0 = no return; ``rgbd`` only | m |
| K | (3, 3) | Kinect intrinsics at (W, H) (588 px at 640 x 480); ``rgbd`` only | px |

``mass_prior_sigma`` is 0 without a prior and also when the prior states no uncertainty (an
estimator returning a plain mass, ``constant:KG``, a CSV without ``sigma_log``);
``info["mass_prior_sigma_log"]`` is NaN in both cases and 0 only for a certain prior (oracle).

The wrist sensor (v3, ``wrist_sensor=True``; ``wrist.py``): a 6-axis force-torque sensor at the
wrist flange with the ATI Mini45's range (SI-145-5: +-145 N, +-145 N, +-290 N; +-5 N m) and its
resolution (1/16 N, 1/752 N m) as white noise, a slow bias drift, and ``wrist_noise`` to change
or switch off the noise (``WristSensorConfig(noise=False)``: ideal). It is tared at reset, on the
empty resting hand: the hand then reads 0. Each reading is the control period's mean. While the
object is held aloft (lifted off and not slipped, both fingers squeezing, above the lift-off
height) and the hand's vertical acceleration is within 10 % of g, each control step weighs it:
m = F_z / (g + a_z), the vertical load with the hand's own weight and inertia compensated over
the flange's vertical specific force. The mass posterior (``posterior.py``) is the prior's
log-normal (a prior without sigma: sigma 2; no prior: ln 1 kg, sigma 5) updated with the
weighings by a Kalman step in log space; it is the prior until the weighings resolve the load
(a few grams are too light for the sensor's noise). ``info`` (``evaluate()``) adds
``posterior_mass_kg`` (the posterior's median, exp of its mean of ln m), ``posterior_sigma_log``,
``wrist_load_n`` (the compensated vertical load, N) and ``wrist_mass_kg`` (the mass weighed so
far, None before the first weighing); all None without the sensor.

## Rewards
``reward_mode="dense"``: the sum of weighted terms (weights in ``RewardWeights``), each in [0, 1]
before weighting except the penalty in [-1, 0]: ``reach`` = 1 - tanh(10 d), d the distance from
the pinch point to the object's centre of mass; ``grasp`` = q, the mean over the fingers of
tanh(F_finger / F_hold), F_hold = m g / (2 mu) the force that just holds the object;
``lift`` = q x min(height / 0.1 m, 1); ``hold`` = fraction of the hold time done;
``force_penalty`` = -tanh(5 max(0, F / F_crush - 0.8)), -1 once crushed. ``info`` carries every
term as ``reward_<name>`` and their sum equals the reward. ``reward_mode="staged"``: the same
terms, but unless both fingers touch the object ``reach`` is multiplied by the finger width over
the narrower horizontal side of the object's box (clipped to 1): approaching with the fingers
shut earns nothing, open wide enough to pass around the object and closing onto it everything
(a pre-grasp stage). ``reward_mode="sparse"``: 1 on success.

``reward_mode="gated"`` (MassLift-v2; weights in ``GatedRewardWeights``, the env's
``gated_weights``): staged terms, each later stage paid only while the one it builds on holds
(the lift only while both fingers squeeze, the hold only while lifted and held), every term
bounded and, but for the one-step success bonus, smooth in the forces, heights and distances;
``info`` carries each as ``reward_<name>`` and their sum is the reward:

| term | before weighting | weight |
|---|---|---:|
| ``reach`` | as ``"staged"``: 1 - tanh(10 d), the full reach only with open or closed-on fingers | 1 |
| ``grasp`` | q, the mean over the fingers of tanh(F_finger / F_hold) (as ``"dense"``) | 1 |
| ``lift`` | tanh(F / F_hold) x min(height / 0.1 m, 1), F the squeeze (the smaller finger's force): 0 unless both fingers press | 2 |
| ``hold`` | fraction of the hold time done (0 unless lifted and held) | 2 |
| ``success`` | 1 on the step success is reached, once per episode (also without ``terminate_on_success``) | 600 |
| ``squeeze`` | -tanh(max(0, F / F_free - 1)), F_free = max(3 F_hold, ``F_MIN_N``): squeezing far above the holding force | 1 |
| ``crush`` | ``"dense"``'s force penalty: -tanh(5 max(0, F / F_crush - 0.8)), -1 once crushed | 6 |

The success bonus is the other terms' per-step maximum (6) over 1 - 0.99: success ends the
episode, and it is then never worth less than collecting the shaped terms under the lift
height for ever (at the hyperparameter files' gamma 0.99).

## Success
``evaluate()`` (also in ``info``): grasped, lifted at least ``lift_height_m`` above the rest
height, not crushed, not slipped, continuously for ``hold_time_s``; see ``progress.py`` for every
definition. The episode terminates on success, on crushing and when the object leaves the table;
the registered ids truncate it after 200 steps (8 s).

## Version History
- v3: MassLift-v2 with the wrist force-torque sensor and the mass posterior
  (``wrist_sensor=True``): the observation adds ``wrist_force_n``, ``wrist_torque_n_m``,
  ``posterior_mass`` and ``posterior_sigma``, ``info`` the posterior and the weighing. Action,
  dynamics, rewards and success as v2: the sensor never acts on the physics (a scripted episode
  is the same bit for bit), and its noise comes from a generator of its own drawn from
  ``np_random`` after everything else at reset. ``MassLift-v3``.
- v2: full control with the force commanded in log space (``grip_action="log"``: a policy's
  action noise is then a factor of the force, so that it can learn 1 N as well as 100 N) and
  the gated reward (``reward_mode="gated"``); observation, dynamics and success as v1. The
  scripted controller encodes its force for either action (``grip_action_value``).
  ``MassLift-v2``.
- v0, v1 and v2 share the finger drive: a motor with back-EMF damping (``assets/scene/gripper.xml``),
  so the fingers close at the same speed whatever the commanded force (MuJoCo's implicit solve
  mis-integrates a velocity servo whose force limit is set per step while the force sits at
  that limit). The scripted controller closes at 2 N.
- v1: the observation adds ``mass_prior_sigma`` (oracle 0, ``noisy:S`` S, ``constant`` the
  spread of the training masses, an estimator its own prediction; see ``priors.py``) and
  ``info`` adds ``mass_prior_sigma_log``; dynamics, rewards and success as v0. Both versions
  take ``reward_mode="staged"`` as an option; the default reward is ``"dense"``.
  ``MassLift-v1``, ``MassLiftSparse-v1``, ``MassLiftRGBD-v1``, ``MassLiftRGBD640-v1``; the
  class default.
- v0: the observation without ``mass_prior_sigma`` (``include_prior_sigma=False``).
  ``MassLift-v0`` and ``MassLiftRGBD-v0``, which ``masslift bench env`` times.
"""

from __future__ import annotations

from typing import Any

from masslift.envs.grasp import GraspTaskEnv


class MassLiftEnv(GraspTaskEnv):
    """The lift task; see the module docstring for spaces, rewards and success."""

    def _task_terms(self, ev: dict[str, Any]) -> dict[str, float]:
        cfg = self.config
        lift = min(max(ev["object_height_m"] / cfg.lift_height_m, 0.0), 1.0)
        hold = min(ev["hold_time_s"] / cfg.hold_time_s, 1.0)  # 0 unless lifted and held
        if cfg.reward_mode == "gated":
            # The height pays only while both fingers squeeze (the smaller finger's force): an
            # object pushed up, tipped onto a finger or thrown earns nothing.
            g = self.gated_weights
            return {"lift": g.lift * self._squeeze_quality(ev) * lift, "hold": g.hold * hold}
        w = cfg.reward_weights
        return {"lift": w.lift * self._grasp_quality(ev) * lift, "hold": w.hold * hold}
