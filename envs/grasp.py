"""The machinery every masslift grasping task shares (Gymnasium's MuJoCo-env pattern).

``GraspTaskEnv`` owns the spaces, reset randomisation (object pose, friction, gripper start,
the mass prior), the action's servo targets and force command, the observation dict, the grasp
measurement (``progress.py``), the wrist sensor and the mass posterior it updates after lift-off
(``wrist.py``, ``posterior.py``; ``wrist_sensor=True``) and the state round trip. A task file
adds its own docstring
(Description, spaces, Rewards, Success, Version History) and overrides the hooks:
``_task_spaces``, ``_task_reset``, ``_task_update``, ``_task_evaluate``, ``_task_obs`` and
``_task_terms``. ``lift.py`` (MassLift) and ``carry.py`` (MassCarry) are the two tasks.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces

from masslift.core.fusion import MassEstimate
from masslift.datagen.noise import noisy_frame
from masslift.envs.base import MujocoSceneEnv
from masslift.envs.config import (
    F_MIN_N,
    GRAVITY_M_S2,
    OPEN_COMMAND,
    PRIOR_VIEW_AZIMUTHS_DEG,
    TIMESTEP_S,
    GatedRewardWeights,
    LiftConfig,
    grip_command,
    grip_force_n,
)
from masslift.envs.objects import ObjectPool, ObjectSource
from masslift.envs.posterior import MassPosterior
from masslift.envs.priors import MassPrior, PriorContext, checked_estimate, make_prior
from masslift.envs.progress import Measurement, Progress, measure
from masslift.envs.scene import FINGER_OPEN_HALF_WIDTH_M, orbit_pose
from masslift.envs.wrist import WristSensor
from masslift.sensor.camera import RGBDFrame
from masslift.sensor.geometry import mujoco_to_pose

ACTION_NAMES = ("dx", "dy", "dz", "dyaw", "grip")
# Fingertips hang 2 cm below the pinch point (gripper.xml); keep them clear of the object top.
START_CLEARANCE_M = 0.06
LOG_MASS_BOUND = 12.0  # |ln kg| of the mass_prior entry (6 ug .. 160 t)
# Upper bound of mass_prior_sigma: a factor e^5 ~ 150 either way, more than the whole range of
# household masses, i.e. "no idea"; larger sigmas are clipped to it.
SIGMA_LOG_BOUND = 5.0
MAX_LEAD_YAW_RAD = 0.5
FELL_BELOW_M = 0.05  # object origin this far below the table surface: it fell off
# The wrist sensor is sampled every this many physics steps (2 ms each) and a reading is the
# control period's mean of the samples: 5 samples per control step at 25 Hz, a 125 Hz stream.
WRIST_SAMPLE_EVERY_STEPS = 4


POS_BOUND_M = 2.0
VEL_BOUND_M_S = 50.0
ANGVEL_BOUND_RAD_S = 1000.0
# The object state that only the simulator knows (``LiftConfig.privileged``).
PRIVILEGED_KEYS = (
    "object_pos_m", "object_quat", "object_vel_m_s", "object_angvel_rad_s", "object_com_m",
    "object_dims_m",
)  # fmt: skip


def _split_like(space: spaces.Dict, parts: dict[str, Any]) -> dict[str, np.ndarray]:
    """``parts`` as float32 arrays of the shapes ``space`` gives them, all views into one fresh
    buffer: one allocation per step, and no entry shares memory with an earlier observation."""
    values = [np.asarray(value, dtype=np.float32).ravel() for value in parts.values()]
    flat = np.concatenate(values)
    obs, offset = {}, 0
    for key, value in zip(parts, values, strict=True):
        shape = space[key].shape
        if shape is None or value.size != math.prod(shape):
            raise RuntimeError(f"observation {key!r}: {value.size} values for shape {shape}")
        obs[key] = flat[offset : offset + value.size].reshape(shape)
        offset += value.size
    return obs


def _box(shape: tuple[int, ...], low: float, high: float) -> spaces.Box:
    return spaces.Box(low, high, shape=shape, dtype=np.float32)


class GraspTaskEnv(MujocoSceneEnv):
    """Shared machinery of the grasping tasks; a task file (``lift.py``, ``carry.py``) adds its
    success, reward and any task state through the hooks below."""

    # The weights of reward_mode="gated" (MassLift-v2's reward): the task's definition, not an
    # option, so not in LiftConfig; a study of other weights sets them on a subclass.
    gated_weights: GatedRewardWeights = GatedRewardWeights()

    def __init__(
        self,
        objects: ObjectSource | ObjectPool | None = None,
        prior: str | MassPrior | None = "oracle",
        *,
        config: LiftConfig | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        try:
            config = dataclasses.replace(config or LiftConfig(), **overrides)
        except TypeError as e:
            raise ValueError(f"{type(self).__name__}: unknown option ({e})") from None
        super().__init__(config, render_mode)
        self.objects = objects if isinstance(objects, ObjectPool) else ObjectPool(objects)
        self.prior = make_prior(prior)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32)
        # What _get_obs builds; a task may show its policy less (observation_space).
        self._full_obs_space = spaces.Dict(self._obs_spaces())
        self.observation_space = self._full_obs_space
        self._delta_scale = np.array([config.max_delta_m] * 3 + [config.max_delta_yaw_rad])
        self._lead = np.array([config.max_target_lead_m] * 3 + [MAX_LEAD_YAW_RAD])
        self._progress = Progress()
        self._measurement: Measurement | None = None
        self._rest_z_m = 0.0
        self._prior: MassEstimate | None = None  # sigma_log NaN: the prior gave none
        self._grip_command = 0.0  # Scene.set_grip's argument now (fraction of the max force)
        # The gated reward's success bonus was paid in this episode (it is paid once).
        self._success_rewarded = False
        # The wrist sensor and the weighings since lift-off (wrist_sensor=True only). The
        # posterior's prior is the env's _prior (_posterior_now), so that a prior asked anew
        # keeps what was weighed.
        self._wrist = WristSensor(config.wrist_config) if config.wrist_sensor else None
        self._posterior: MassPosterior | None = None
        # Called with evaluate()'s dict and True after reset, False after every control step:
        # a video recorder (video.py) sees each control step, also the many that one step()
        # of a grip task runs inside. Not part of the env's state; never pickled.
        self.control_observer: Callable[[dict[str, Any], bool], None] | None = None

    @property
    def measurement(self) -> Measurement:
        """What the sensors report now (set by reset and every control step)."""
        if self._measurement is None:
            raise RuntimeError("call reset() before using the environment")
        return self._measurement

    @property
    def grip_command_n(self) -> float:
        """The finger force commanded now (N); 0 while the command opens the fingers."""
        return max(self._grip_command, 0.0) * self.config.max_grip_force_n

    def action_force_n(self, action) -> float:
        """The closing finger force (N) that the 5-vector ``action`` commands under the
        config's ``grip_action`` (``grip_force_n``); 0 when it opens the fingers. Checked as
        ``step`` checks it (``ValueError`` for a wrong shape, out of range or non-finite)."""
        return grip_force_n(float(self._check_action(action)[4]), self.config)

    def _init_kwargs(self) -> dict[str, Any]:
        return {
            "objects": self.objects,
            "prior": self.prior,
            "config": self.config,
            "render_mode": self.render_mode,
        }

    def _obs_spaces(self) -> dict[str, spaces.Space]:
        cfg = self.config
        # Finite bounds, generous enough for anything short of a diverged simulation (which
        # raises): positions within 2 m of the table centre, a thrown object's speeds.
        f_max = cfg.max_grip_force_n
        obs: dict[str, spaces.Space] = {
            "gripper_pos_m": _box((3,), -POS_BOUND_M, POS_BOUND_M),
            "gripper_vel_m_s": _box((3,), -VEL_BOUND_M_S, VEL_BOUND_M_S),
            "gripper_yaw_rad": _box((1,), -math.pi, math.pi),
            "gripper_target": _box((4,), -POS_BOUND_M, POS_BOUND_M),
            # Joint limits are soft: a closed or forced-open hand may pass them by millimetres.
            "finger_width_m": _box((1,), -0.01, 2 * FINGER_OPEN_HALF_WIDTH_M + 0.01),
            # The measured squeeze may exceed the command briefly when the fingers hit.
            "finger_force_n": _box((2,), -f_max, 10 * f_max),
            "mass_prior": _box((1,), -LOG_MASS_BOUND, LOG_MASS_BOUND),
            "mass_prior_valid": _box((1,), 0.0, 1.0),
        }
        if cfg.include_prior_sigma:
            obs["mass_prior_sigma"] = _box((1,), 0.0, SIGMA_LOG_BOUND)
        if cfg.wrist_sensor:
            # A tared reading lies within twice the range (reading and tare each within it).
            wrist = cfg.wrist_config
            force_max_n = 2.0 * np.array(wrist.force_range_n, dtype=np.float32)  # (3,)
            torque_max_n_m = 2.0 * np.array(wrist.torque_range_n_m, dtype=np.float32)  # (3,)
            obs |= {
                "wrist_force_n": spaces.Box(-force_max_n, force_max_n, dtype=np.float32),
                "wrist_torque_n_m": spaces.Box(-torque_max_n_m, torque_max_n_m, dtype=np.float32),
                "posterior_mass": _box((1,), -LOG_MASS_BOUND, LOG_MASS_BOUND),
                "posterior_sigma": _box((1,), 0.0, SIGMA_LOG_BOUND),
            }
        if cfg.privileged:
            obs |= {
                "object_pos_m": _box((3,), -POS_BOUND_M, POS_BOUND_M),
                "object_quat": _box((4,), -1.0, 1.0),
                "object_vel_m_s": _box((3,), -VEL_BOUND_M_S, VEL_BOUND_M_S),
                "object_angvel_rad_s": _box((3,), -ANGVEL_BOUND_RAD_S, ANGVEL_BOUND_RAD_S),
                "object_com_m": _box((3,), -POS_BOUND_M, POS_BOUND_M),
                "object_dims_m": _box((3,), 0.0, POS_BOUND_M),
            }
        obs |= self._task_spaces()
        if cfg.obs_mode == "rgbd":
            h, w = cfg.image_height, cfg.image_width
            obs |= {
                "rgb": spaces.Box(0, 255, shape=(h, w, 3), dtype=np.uint8),
                "depth_m": _box((h, w), 0.0, self.cameras.kinect_obs.zfar_m),
                "K": _box((3, 3), 0.0, 4.0 * max(w, h)),
            }
        return obs

    # -- reset ---------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        rng, cfg = self.np_random, self.config
        asset = self.objects.choose(rng, options or {})
        scene = self._use_asset(asset)
        model, data, idx = scene.model, scene.data, scene.idx
        scale = rng.uniform(*cfg.friction_scale_range)
        model.geom_friction[idx.object_geoms] = scene.base_friction * scale
        # Object upright on the table (its frame is centred on its bounding box), random pose.
        x, y = rng.uniform(*cfg.object_xy_range_m, size=2)
        yaw = rng.uniform(*cfg.object_yaw_range_rad)
        height = asset.dims_m[2]
        q = idx.object_qpos
        data.qpos[q : q + 3] = (x, y, idx.table_z_m + height / 2 + 1e-3)
        data.qpos[q + 3 : q + 7] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        gx, gy = rng.uniform(*cfg.gripper_xy_range_m, size=2)
        gz = rng.uniform(*cfg.gripper_height_range_m)
        gz = min(max(gz, height + START_CLEARANCE_M), scene.gripper_ctrl_high[2])
        gyaw = rng.uniform(*cfg.gripper_yaw_range_rad)
        start = np.array([gx, gy, gz, gyaw])
        data.qpos[idx.gripper_qpos] = start
        data.ctrl[idx.gripper_actuators] = start
        data.act[idx.gripper_act] = start
        scene.set_grip(OPEN_COMMAND)
        self._grip_command = OPEN_COMMAND
        self._success_rewarded = False
        data.qpos[idx.finger_qpos] = 0.0
        mujoco.mj_forward(model, data)
        self._simulate(round(cfg.settle_time_s / TIMESTEP_S))
        self._rest_z_m = float(data.qpos[q + 2])
        self._progress = Progress()
        self._measurement = measure(scene, self._rest_z_m)
        self._task_reset(rng)
        self._prior = self._ask_prior(rng)
        if self._wrist is not None:
            # Last, so that every earlier draw is that of the ids without the sensor.
            self._wrist.tare(scene, rng)
            self._posterior = MassPosterior.from_prior(
                self._prior, cfg.wrist_config.weighing_error_rel
            )
        ev = self.evaluate()
        if self.control_observer is not None:
            self.control_observer(ev, True)
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), self._get_info(ev, {})

    def _ask_prior(self, rng: np.random.Generator) -> MassEstimate | None:
        """The prior's answer for the object on the table now, drawing from ``rng``."""
        observe = self._observe_for_prior
        if self.config.prior_view_noise == "kinect_v1":
            observe = self._noisy_observer(rng)
        ctx = PriorContext(
            asset=self.scene.asset,
            np_random=rng,
            observe=observe,
            views=self.config.prior_views,
            pool=self.objects.assets,
        )
        return self._checked_prior(self.prior.estimate(ctx))

    def _checked_prior(self, estimate: MassEstimate | None) -> MassEstimate | None:
        """The prior's answer as floats (``checked_estimate``: RuntimeError naming the prior)."""
        if estimate is None:
            return None
        source = f"prior {self.prior.spec()!r}"
        try:
            return checked_estimate(estimate.mass_kg, estimate.sigma_log, source)
        except (AttributeError, TypeError, ValueError):
            raise RuntimeError(f"{source} returned {estimate!r}, not a MassEstimate") from None

    def _noisy_observer(self, rng: np.random.Generator) -> Callable[..., RGBDFrame]:
        """``_observe_for_prior`` through datagen's Kinect v1 depth noise. The first view asked
        draws one seed from ``rng`` and view k's noise comes from (seed, k), so a prior that
        looks at nothing draws nothing and the same episode sees the same noise."""
        seed: list[int] = []

        def observe(view: int = 0) -> RGBDFrame:
            if not seed:
                seed.append(int(rng.integers(2**63)))
            frame = self._observe_for_prior(view)
            return noisy_frame(frame, np.random.default_rng([seed[0], view]))

        return observe

    def _observe_for_prior(self, view: int = 0) -> RGBDFrame:
        """The robot's full-resolution Kinect view ``view`` now, the object's pixels masked:
        view 0 from the rig's pose, view k from that pose swung by ``PRIOR_VIEW_AZIMUTHS_DEG[k]``
        about the vertical through the object's origin (``orbit_pose``)."""
        if not (isinstance(view, int) and 0 <= view < len(PRIOR_VIEW_AZIMUTHS_DEG)):
            raise ValueError(
                f"prior view must be an int in [0, {len(PRIOR_VIEW_AZIMUTHS_DEG) - 1}], got {view!r}"
            )
        idx = self.scene.idx
        pose = None
        if view:
            rig = self.data.camera("kinect_sensor")
            pivot_m = self.data.qpos[idx.object_qpos : idx.object_qpos + 3]
            azimuth_rad = math.radians(PRIOR_VIEW_AZIMUTHS_DEG[view])
            pose = orbit_pose(mujoco_to_pose(rig.xpos, rig.xmat), pivot_m, azimuth_rad)
        return self.render_camera(
            "kinect_sensor", mask_geoms=idx.object_visual_geoms, T_world_cam=pose
        )

    # -- step ----------------------------------------------------------------------------------
    def step(self, action):
        a = self._check_action(action)
        cfg, scene = self.config, self.scene
        v, idx = scene.views, scene.idx
        q = v.qpos[idx.gripper_qpos]
        target = v.ctrl[idx.gripper_actuators] + a[:4] * self._delta_scale
        target = np.minimum(np.maximum(target, q - self._lead), q + self._lead)
        v.ctrl[idx.gripper_actuators] = np.minimum(
            np.maximum(target, scene.gripper_ctrl_low), scene.gripper_ctrl_high
        )
        self._grip_command = grip_command(float(a[4]), cfg)
        scene.set_grip(self._grip_command)
        self._simulate(cfg.substeps)
        self._measurement = measure(scene, self._rest_z_m)
        self._task_update(self._measurement, a)
        self._wrist_update(self._measurement)
        ev = self.evaluate()
        reward, terms = self._get_rew(ev)
        self._success_rewarded = self._success_rewarded or bool(ev["success"])
        terminated = (
            (ev["success"] and cfg.terminate_on_success)
            or (ev["crushed"] and cfg.terminate_on_crush)
            or ev["fell"]
        )
        if self.control_observer is not None:
            self.control_observer(ev, False)
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), reward, terminated, False, self._get_info(ev, terms)

    # -- the wrist sensor and the mass posterior -----------------------------------------------
    def _simulate(self, nstep: int) -> None:
        """As the base; with the wrist sensor the physics runs in runs of
        ``WRIST_SAMPLE_EVERY_STEPS`` steps, the wrist sampled after each: a reading is the
        control period's mean of its samples, as a sensor streaming faster than the control
        rate and averaged to it reads. (Sampled once per control step it would catch the 25 Hz
        ripple of the servo targets always in the same phase: a 1-2 % bias of every weighing
        during the lift.) The same physics bit for bit: ``mj_step(m, d, n)`` is n single
        steps."""
        wrist = self._wrist
        if wrist is None:
            super()._simulate(nstep)
            return
        model, data = self.scene.model, self.scene.data
        wrist.start_period()
        every = WRIST_SAMPLE_EVERY_STEPS
        done = 0
        while done < nstep:
            n = min(every, nstep - done)
            # Its sensors: those of the state its last physics step started from.
            mujoco.mj_step(model, data, n)
            wrist.sample(self.scene)
            done += n
        super()._simulate(0)  # the final mj_forward and the divergence check

    def _wrist_update(self, m: Measurement) -> None:
        """Read the wrist sensor (one reading per control step) and, while the object is
        weighed (``_weighing``), fold its mass measurement into the posterior."""
        if self._wrist is None:
            return
        self._wrist.read(self.scene)
        weighing = self._wrist.weigh() if self._weighing(m) else None
        if weighing is not None and self._posterior is not None:
            self._posterior = self._posterior.update(*weighing)

    def _weighing(self, m: Measurement) -> bool:
        """The hand holds the object aloft now: lifted off (``evaluate()["lifted_off"]``, the
        latched lift-off) and not slipped since, both fingers squeezing and the object at least
        ``liftoff_height_m`` above its rest height (a carry set down, a release, a drop stop
        the weighing)."""
        p, cfg = self._progress, self.config
        return (
            p.lifted_off
            and not p.slipped
            and m.squeeze_force_n > cfg.grasp_force_threshold_n
            and m.height_m >= cfg.liftoff_height_m
        )

    def _posterior_now(self) -> MassPosterior | None:
        """The weighings on the env's current prior (None without the wrist sensor)."""
        if self._posterior is None:
            return None
        return self._posterior.with_prior(self._prior)

    def redraw_wrist_noise(self, rng: np.random.Generator) -> None:
        """Draw the wrist sensor's noise generator anew from ``rng`` (tare, bias and readings so
        far kept): for an episode restored from a saved state that should not replay the saved
        noise (a decision bank). No-op without the sensor."""
        if self._wrist is not None:
            self._wrist.redraw_noise(rng)

    @staticmethod
    def _check_action(action) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (5,):
            raise ValueError(f"action must have shape (5,) {ACTION_NAMES}, got {a.shape}")
        if all(-1.0 <= x <= 1.0 for x in a.tolist()):  # False for NaN
            return a
        if not (np.abs(a) <= 1.0 + 1e-6).all():
            if not np.isfinite(a).all():
                named = dict(zip(ACTION_NAMES, a.tolist(), strict=True))
                raise ValueError(f"action has non-finite entries: {named}")
            i = int(np.flatnonzero(np.abs(a) > 1.0 + 1e-6)[0])
            raise ValueError(
                f"action[{i}] ({ACTION_NAMES[i]}) = {float(a[i])!r} is outside [-1, 1]"
            )
        return np.clip(a, -1.0, 1.0)

    # -- task outcome --------------------------------------------------------------------------
    def evaluate(self) -> dict[str, Any]:
        """The episode's outcome so far; reward, ``info`` and the benchmarks read this dict.

        The grasp entries are the lift's (``progress.py``); a task's ``_task_evaluate`` may
        add entries and redefine ``success`` and ``grasped``. ``failure_cause`` (None on
        success) is the task's ``_failure_cause``: the one classification reports count."""
        m, p, cfg = self._measurement, self._progress, self.config
        if m is None:
            raise RuntimeError("call reset() before evaluate()")
        scene = self.scene
        asset, idx = scene.asset, scene.idx
        thr = cfg.grasp_force_threshold_n
        com = scene.views.xipos[idx.object_body].copy()
        com[2] -= idx.table_z_m
        ev = {
            "success": p.success,
            "grasped": m.squeeze_force_n > thr,
            "lifted": m.height_m >= cfg.lift_height_m,
            "lifted_off": p.lifted_off,
            "slipped": p.slipped,
            "crushed": p.crushed,
            "fell": bool(m.object_pos_m[2] < -FELL_BELOW_M),
            "finger_contacts": int(m.left_force_n > thr) + int(m.right_force_n > thr),
            "grip_force_n": m.squeeze_force_n,
            "peak_grip_force_n": p.peak_grip_force_n,
            "object_height_m": m.height_m,
            "max_object_height_m": p.max_height_m,
            "hold_time_s": p.hold_steps * cfg.control_dt_s,
            "reach_distance_m": math.dist(m.pinch_pos_m, com),
            "object_id": asset.id,
            "object_category": asset.category,
            "object_mass_kg": asset.mass_kg,
            "crush_force_n": asset.crush_force_n,
            "object_friction": float(scene.views.geom_friction[idx.object_geoms[0], 0]),
            "mass_prior_kg": math.nan if self._prior is None else self._prior.mass_kg,
            # NaN without a prior and when the prior gives no uncertainty.
            "mass_prior_sigma_log": math.nan if self._prior is None else self._prior.sigma_log,
            "prior": self.prior.spec(),
            **self._wrist_evaluate(),
        } | self._task_evaluate(m)
        ev["failure_cause"] = None if ev["success"] else self._failure_cause(ev)
        return ev

    def _wrist_evaluate(self) -> dict[str, float | None]:
        """``evaluate()``'s wrist entries; None without the sensor (and the weighed mass before
        the first weighing), as the carry's ``time_to_place_s`` before the placing: a NaN would
        not equal itself, and Gymnasium's checker compares the info of two equal steps."""
        posterior = self._posterior_now()
        if self._wrist is None or posterior is None:
            return dict.fromkeys(
                ("posterior_mass_kg", "posterior_sigma_log", "wrist_load_n", "wrist_mass_kg")
            )
        return {
            # The posterior's median mass exp(E[ln m]) and its std of ln m (posterior.py).
            "posterior_mass_kg": posterior.mass_kg,
            "posterior_sigma_log": posterior.sigma_log,
            # The held load, gravity and inertia compensated (N), and the mass weighed so far.
            "wrist_load_n": self._wrist.reading.load_n,
            "wrist_mass_kg": posterior.measured_mass_kg if posterior.weighings else None,
        }

    def _get_rew(self, ev: dict[str, Any]) -> tuple[float, dict[str, float]]:
        """(total, terms) with total == sum(terms.values()): the shared dense terms (reach,
        grasp quality, crush penalty, each weighted) around the task's own; sparse: success;
        gated: ``_gated_rew``."""
        cfg = self.config
        if cfg.reward_mode == "sparse":
            terms = {"success": float(ev["success"])}
            return sum(terms.values()), terms
        if cfg.reward_mode == "gated":
            return self._gated_rew(ev)
        w = cfg.reward_weights
        terms = {
            "reach": w.reach * self._reach(ev, staged=cfg.reward_mode == "staged"),
            "grasp": w.grasp * self._grasp_quality(ev),
            **self._task_terms(ev),
            "force_penalty": -w.force_penalty * self._crush_penalty(ev),
        }
        return sum(terms.values()), terms

    def _gated_rew(self, ev: dict[str, Any]) -> tuple[float, dict[str, float]]:
        """(total, terms) of reward_mode="gated" (weights ``gated_weights``): the staged reach,
        the grasp quality, the task's terms (the lift's pay only while both fingers squeeze),
        the success bonus once per episode on the step success is reached, the cost of
        squeezing far above the holding force and the crush penalty."""
        w = self.gated_weights
        first_success = ev["success"] and not self._success_rewarded
        terms = {
            "reach": w.reach * self._reach(ev, staged=True),
            "grasp": w.grasp * self._grasp_quality(ev),
            **self._task_terms(ev),
            "success": w.success * float(first_success),
            "squeeze": -w.squeeze * self._squeeze_cost(ev["grip_force_n"], ev),
            "crush": -w.crush * self._crush_penalty(ev),
        }
        return sum(terms.values()), terms

    def _reach(self, ev: dict[str, Any], staged: bool) -> float:
        """1 - tanh(10 d), d the pinch point's distance to the centre of mass, in [0, 1].

        ``staged``: in full only with the fingers open wider than the object or on both sides
        of it, else times ``_clearance``: under "dense" PPO learned to hover at the object with
        the fingers shut, which earns most of the reach and never a grasp
        (benchmarks/RESULTS.md, RL). Closing onto the object costs nothing: the width stays
        above its side."""
        reach = 1.0 - math.tanh(10.0 * ev["reach_distance_m"])
        if staged:
            reach *= 1.0 if ev["finger_contacts"] == 2 else self._clearance()
        return reach

    @staticmethod
    def _crush_penalty(ev: dict[str, Any]) -> float:
        """In [0, 1]: tanh(5 max(0, F / F_crush - 0.8)) of the squeeze force F, 1 once crushed."""
        ratio = ev["grip_force_n"] / ev["crush_force_n"]
        return 1.0 if ev["crushed"] else math.tanh(5.0 * max(0.0, ratio - 0.8))

    def _finger_width_m(self) -> float:
        scene = self.scene
        return 2.0 * FINGER_OPEN_HALF_WIDTH_M - float(scene.views.qpos[scene.idx.finger_qpos].sum())

    def _clearance(self) -> float:
        """The finger opening over the object's narrower horizontal side (its upright box),
        clipped to [0, 1]: 1 once the fingers would pass around it."""
        narrow_m = min(self.scene.asset.dims_m[:2])
        return min(max(self._finger_width_m() / narrow_m, 0.0), 1.0)

    @staticmethod
    def _hold_force_n(ev: dict[str, Any]) -> float:
        """m g / (2 mu): the squeeze force per finger that just holds the object's weight."""
        return ev["object_mass_kg"] * GRAVITY_M_S2 / (2.0 * ev["object_friction"])

    def _grasp_quality(self, ev: dict[str, Any]) -> float:
        """Smooth in each finger's force and scale-free across objects: 0.76 per finger at the
        force that just holds the object's weight, m g / (2 mu)."""
        hold_n = self._hold_force_n(ev)
        m = self.measurement
        return 0.5 * (math.tanh(m.left_force_n / hold_n) + math.tanh(m.right_force_n / hold_n))

    def _squeeze_cost(self, force_n: float, ev: dict[str, Any]) -> float:
        """In [0, 1): tanh of how far ``force_n`` exceeds ``squeeze_free_factor`` times the
        holding force, never counting below F_MIN_N, the lightest force the log action commands
        (a cost no policy could avoid on objects of a few grams)."""
        free_n = max(self.gated_weights.squeeze_free_factor * self._hold_force_n(ev), F_MIN_N)
        return math.tanh(max(0.0, force_n / free_n - 1.0))

    def _squeeze_quality(self, ev: dict[str, Any]) -> float:
        """tanh(F / (m g / (2 mu))) of the squeeze force F, the smaller finger's: in [0, 1],
        smooth, and 0 unless both fingers press (0.76 at the holding force)."""
        return math.tanh(ev["grip_force_n"] / self._hold_force_n(ev))

    # -- task hooks ----------------------------------------------------------------------------
    def _task_spaces(self) -> dict[str, spaces.Space]:
        """Observation entries of the task (boxes with finite bounds)."""
        return {}

    def _task_reset(self, rng: np.random.Generator) -> None:
        """Draw the task's own episode state (after the object settled, before the prior)."""

    def _task_update(self, m: Measurement, action: np.ndarray) -> None:
        """Fold one control step into the episode's progress (squeezing: the command closes)."""
        squeezing = self._grip_command > 0
        self._progress.update(m, self.config, self.scene.asset.crush_force_n, squeezing)

    def _task_evaluate(self, m: Measurement) -> dict[str, Any]:
        """Entries ``evaluate()`` adds or overrides for the task."""
        return {}

    def _failure_cause(self, ev: dict[str, Any]) -> str:
        """Why an unsuccessful episode failed (so far), in the order that decides it: a crushed
        object may also have slipped, and crushing is the cause."""
        if ev["crushed"]:
            return "crushed"
        if ev["slipped"]:
            return "slipped"
        return "grasped, not held" if ev["grasped"] else "not grasped"

    def _task_obs(self) -> dict[str, np.ndarray]:
        """The task's observation entries (fresh arrays)."""
        return {}

    def _task_terms(self, ev: dict[str, Any]) -> dict[str, float]:
        """The task's weighted dense reward terms, each bounded."""
        raise NotImplementedError

    def _get_info(self, ev: dict[str, Any], terms: dict[str, float]) -> dict[str, Any]:
        info = dict(ev)
        info.update({f"reward_{k}": v for k, v in terms.items()})
        return info

    def _prior_obs(self) -> dict[str, float]:
        """The observation's prior entries: ``mass_prior``, ``mass_prior_valid`` and, where the
        observation has them, ``mass_prior_sigma`` and the posterior's ``posterior_mass`` (ln
        kg) and ``posterior_sigma`` (what follows from the prior: a prior asked anew updates
        them with it)."""
        prior = self._prior
        log_mass = 0.0
        if prior is not None:
            log_mass = min(max(math.log(float(prior.mass_kg)), -LOG_MASS_BOUND), LOG_MASS_BOUND)
        out = {"mass_prior": log_mass, "mass_prior_valid": float(prior is not None)}
        if self.config.include_prior_sigma:
            # 0 without a prior and when the prior gives no sigma (NaN > 0 is False);
            # info["mass_prior_sigma_log"] tells an unknown sigma (NaN) from a certain prior.
            sigma = float(prior.sigma_log) if prior is not None and prior.sigma_log > 0 else 0.0
            out["mass_prior_sigma"] = min(sigma, SIGMA_LOG_BOUND)
        posterior = self._posterior_now()
        if posterior is not None:
            bound = LOG_MASS_BOUND
            out["posterior_mass"] = min(max(posterior.log_mass, -bound), bound)
            out["posterior_sigma"] = min(posterior.sigma_log, SIGMA_LOG_BOUND)
        return out

    def _get_obs(self) -> dict[str, np.ndarray]:
        scene, cfg = self.scene, self.config
        data, idx = scene.views, scene.idx
        gq = data.qpos[idx.gripper_qpos]  # (4,) x, y, z, yaw
        parts = {
            "gripper_pos_m": gq[:3],
            "gripper_yaw_rad": gq[3:],
            "gripper_vel_m_s": data.qvel[idx.gripper_dof][:3],
            "gripper_target": data.ctrl[idx.gripper_actuators],
            "finger_width_m": self._finger_width_m(),
            "finger_force_n": (
                data.actuator_force[idx.grip_actuator],
                self.measurement.squeeze_force_n,
            ),
            **self._prior_obs(),
        }
        if self._wrist is not None:
            reading = self._wrist.reading
            parts |= {"wrist_force_n": reading.force_n, "wrist_torque_n_m": reading.torque_n_m}
        if cfg.privileged:
            q, v = idx.object_qpos, idx.object_dof
            pos = data.qpos[q : q + 3] - (0.0, 0.0, idx.table_z_m)
            com = data.xipos[idx.object_body] - (0.0, 0.0, idx.table_z_m)
            parts |= {
                "object_pos_m": pos,
                "object_quat": data.qpos[q + 3 : q + 7],
                "object_vel_m_s": data.qvel[v : v + 3],
                "object_angvel_rad_s": data.qvel[v + 3 : v + 6],
                "object_com_m": com,
                "object_dims_m": scene.asset.dims_m,
            }
        obs = _split_like(self._full_obs_space, parts)
        obs |= self._task_obs()
        if cfg.obs_mode == "rgbd":
            frame = self.render_camera("kinect_obs")
            obs |= {"rgb": frame.rgb, "depth_m": frame.depth_m, "K": frame.K.astype(np.float32)}
        return obs

    # -- state ---------------------------------------------------------------------------------
    def _get_task_state(self) -> dict[str, Any]:
        return {
            "rest_z_m": self._rest_z_m,
            "prior_kg": None if self._prior is None else self._prior.mass_kg,
            # None: the prior gave no sigma (NaN, which would not compare equal to itself).
            "prior_sigma_log": (
                None
                if self._prior is None or math.isnan(self._prior.sigma_log)
                else self._prior.sigma_log
            ),
            "grip_command": self._grip_command,
            "success_rewarded": self._success_rewarded,
            "progress": self._progress.to_dict(),
            "wrist": None
            if self._wrist is None or self._posterior is None
            else {"sensor": self._wrist.get_state(), "posterior": self._posterior.to_dict()},
        }

    def _set_task_state(self, state: dict[str, Any]) -> None:
        self._rest_z_m = float(state["rest_z_m"])
        mass_kg, sigma_log = state["prior_kg"], state["prior_sigma_log"]
        self._prior = (
            None
            if mass_kg is None
            else MassEstimate(mass_kg, math.nan if sigma_log is None else sigma_log)
        )
        self._grip_command = float(state["grip_command"])
        self._success_rewarded = bool(state["success_rewarded"])
        self.scene.set_grip(self._grip_command)
        # The grip's damping lives in the model: recompute forces and sensors with it.
        mujoco.mj_forward(self.scene.model, self.scene.data)
        self._progress = Progress.from_dict(state["progress"])
        self._measurement = measure(self.scene, self._rest_z_m)
        wrist = state.get("wrist")
        if (wrist is None) != (self._wrist is None):
            raise ValueError(
                "set_state: the state's wrist sensor does not match this env's "
                f"(wrist_sensor={self.config.wrist_sensor})"
            )
        if self._wrist is not None and wrist is not None:
            self._wrist.set_state(wrist["sensor"])
            self._posterior = MassPosterior.from_dict(wrist["posterior"])
