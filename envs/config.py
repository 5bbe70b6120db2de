"""Configuration of the MassLift environment: frozen, validated dataclasses.

``gymnasium.make("MassLift-v1", ...)`` and the CLI only fill these; every default carries the
reason it was chosen. Ranges are ``(low, high)`` tuples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from masslift.datagen.noise import NOISE_MODELS
from masslift.envs.wrist import WristSensorConfig

OBS_MODES = ("state", "rgbd")
REWARD_MODES = ("dense", "staged", "sparse", "gated")
# How action[4] commands the finger force: "linear" (v0, v1) in fractions of max_grip_force_n,
# "log" (MassLift-v2) in ln F between F_MIN_N and max_grip_force_n.
GRIP_ACTIONS = ("linear", "log")
RENDER_MODES = ("rgb_array", "human")
TIMESTEP_S = 0.002  # must match <option timestep> in assets/scene/lift.xml (checked at load)
GRAVITY_M_S2 = 9.81  # MuJoCo's default gravity, used by the controller and the reward
# The grip action that opens the hand: 10% of the maximum force outwards (the fingers then rest
# against their joint limit). The env starts every episode with it; controllers release with it.
OPEN_COMMAND = -0.1
# The lightest closing force a log-space grip action commands (full control's action[4] = 0
# under grip_action="log", the grip tasks' action -1): 0.5 N holds a 50 g object at friction
# 0.5 and stays far below the few newtons that crush a paper cup.
F_MIN_N = 0.5
# Azimuths of the rig poses a view-based prior renders with ``prior_views=K`` (the first K): the
# rig's own pose, then that pose swung about the vertical through the object's origin, at the
# same distance and height, by +-30 and +-60 degrees (a robot re-aiming its head camera; the
# object stays at the same pixel, seen from another side).
PRIOR_VIEW_AZIMUTHS_DEG = (0.0, 30.0, -30.0, 60.0, -60.0)


def _check_range(name: str, value: tuple[float, float], lo: float = -math.inf) -> None:
    if (
        len(value) != 2
        or not all(math.isfinite(v) for v in value)
        or value[0] > value[1]
        or value[0] < lo
    ):
        raise ValueError(
            f"{name} must be a (low, high) pair with {lo} <= low <= high, got {value!r}"
        )


def _check_positive(owner: object, *names: str) -> None:
    for name in names:
        value = getattr(owner, name)
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the dense reward terms; each term before weighting lies in [0, 1] or [-1, 0]."""

    reach: float = 1.0  # the pinch point approaches the object
    grasp: float = 1.0  # both fingers touch it
    lift: float = 2.0  # height gained while grasped, up to the lift target
    hold: float = 2.0  # time held at the target height, up to the hold time
    force_penalty: float = 2.0  # squeezing near or beyond the crush force

    def __post_init__(self) -> None:
        for name in ("reach", "grasp", "lift", "hold", "force_penalty"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"reward weight {name} must be >= 0, got {value!r}")


@dataclass(frozen=True)
class GatedRewardWeights:
    """Weights of ``reward_mode="gated"`` (MassLift-v2); each term before weighting lies in
    [0, 1] or [-1, 0], the success bonus is 0 or 1. Part of the v2 task's definition, so kept
    out of ``LiftConfig`` (whose defaults the benchmark protocols hash): ``GraspTaskEnv``
    reads them from its ``gated_weights`` attribute."""

    # Each stage adds at least as much per step as the stage before it (1, 1, 2, 2: the sums
    # 1, 2, 4, 6), so that no stage short of the lift is where the reward stops: under "dense",
    # PPO hovered at the object (benchmarks/RESULTS.md, RL).
    reach: float = 1.0  # the approach, open fingers (as "staged")
    grasp: float = 1.0  # both fingers on the object: doubles what the approach pays
    lift: float = 2.0  # height gained while both fingers squeeze, up to lift_height_m
    hold: float = 2.0  # time held at the lift height, up to hold_time_s
    # Once, on the step success is reached: the per-step maximum of the terms above (6) over
    # 1 - gamma at the hyperparameter files' gamma 0.99, the value of collecting that maximum
    # for ever. Success ends the episode (terminate_on_success), and a smaller bonus would make
    # holding the object just under the lift height, collecting reach, grasp and lift step
    # after step, worth more than succeeding; without termination it is paid once as well.
    success: float = 600.0
    # Squeezing far above the holding force: at most the grasp's weight, so that a crushing
    # squeeze gives back what the grasp term pays but a hard lift still pays more than none;
    # the force is learnt, the grasp not discouraged.
    squeeze: float = 1.0
    # Near and at the crush force (as "dense"'s force_penalty): the positive terms' per-step
    # maximum, so that a step at the crush force earns nothing net, whatever else it earns.
    crush: float = 6.0
    # The squeeze costs nothing up to this multiple of the holding force m g / (2 mu), nor up
    # to F_MIN_N (the log action's lightest force) on objects of a few grams: the scripted
    # controller's grip (safety factor 2 over the friction bound with the lift's acceleration,
    # friction guessed at 0.4) lies at 2-3 times the holding force on objects of friction
    # 0.4-0.6, and a learnt grip should keep that margin.
    squeeze_free_factor: float = 3.0

    def __post_init__(self) -> None:
        for name in ("reach", "grasp", "lift", "hold", "success", "squeeze", "crush"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"gated reward weight {name} must be >= 0, got {value!r}")
        _check_positive(self, "squeeze_free_factor")


@dataclass(frozen=True)
class LiftConfig:
    """Everything that defines one MassLift task variant (see ``MassLiftEnv`` for the spaces)."""

    obs_mode: str = "state"  # "state" or "rgbd" (adds the Kinect RGB, depth and K)
    privileged: bool = True  # object pose, velocity and box in the observation (for baselines)
    reward_mode: str = "dense"
    reward_weights: RewardWeights = field(default_factory=RewardWeights)
    # 25 Hz is the usual manipulation control rate; 20 physics steps of 2 ms each.
    control_hz: float = 25.0
    # Task: lift 10 cm and hold 2 s (the benchmark's task definition).
    lift_height_m: float = 0.10
    hold_time_s: float = 2.0
    # Gripper: 150 N covers 5 kg objects at friction 0.3 (needs ~90 N per finger) with margin.
    max_grip_force_n: float = 150.0
    # action[4] in fractions of max_grip_force_n ("linear", v0 and v1) or in ln F ("log",
    # MassLift-v2: from F_MIN_N at 0 to max_grip_force_n at 1, so that a policy's action noise
    # is a factor of the force, as light objects need it; see grip_force_n).
    grip_action: str = "linear"
    # Action scale: 2 cm and 0.15 rad per control step = 0.5 m/s and 3.75 rad/s at 25 Hz.
    max_delta_m: float = 0.02
    max_delta_yaw_rad: float = 0.15
    # The servo target may lead the measured position by this much; beyond it a blocked gripper
    # would wind up its target and push with full force.
    max_target_lead_m: float = 0.03
    # A squeeze counts as a grasp only above this force per finger (far above contact noise).
    grasp_force_threshold_n: float = 0.01
    # Slipped: the object moved this far relative to the pinch point after lift-off, or the
    # grasp was lost for this many control steps in a row (one step is contact noise).
    slip_tolerance_m: float = 0.02
    grasp_loss_steps: int = 3
    # Lift-off: object at least this high above its rest height while grasped.
    liftoff_height_m: float = 0.01
    # Randomisation on reset (relative to the table centre / the asset's friction).
    object_xy_range_m: tuple[float, float] = (-0.08, 0.08)
    object_yaw_range_rad: tuple[float, float] = (-math.pi, math.pi)
    friction_scale_range: tuple[float, float] = (0.8, 1.2)
    gripper_xy_range_m: tuple[float, float] = (-0.06, 0.06)
    gripper_height_range_m: tuple[float, float] = (0.28, 0.34)
    gripper_yaw_range_rad: tuple[float, float] = (-0.3, 0.3)
    # Physics steps after placing the object so that it rests on the table before step 0.
    settle_time_s: float = 0.1
    terminate_on_success: bool = True
    terminate_on_crush: bool = True
    # Kinect image size in rgbd mode (640 x 480 is the sensor; smaller is faster).
    image_width: int = 128
    image_height: int = 128
    # Third-person camera for render_mode="rgb_array".
    render_width: int = 480
    render_height: int = 480
    # Compiled scene models kept per environment (one per object id).
    model_cache_size: int = 16
    # Robot views a view-based prior (estimator, python) fuses at reset: the first of
    # PRIOR_VIEW_AZIMUTHS_DEG. Other priors ignore it.
    prior_views: int = 1
    # The depth noise on those views: "kinect_v1" is datagen's default sensor model (the views
    # the estimator trained on), seeded per episode from the reset's generator; "none" renders
    # clean depth, as the benchmark protocols up to v3 measured.
    prior_view_noise: str = "none"
    # The v1 observation: mass_prior_sigma, the prior's uncertainty. False gives the v0
    # observation without it (MassLift-v0 and MassLiftRGBD-v0, which bench env times).
    include_prior_sigma: bool = True
    # The wrist force-torque sensor (envs/wrist.py) and the mass posterior it updates after
    # lift-off (envs/posterior.py): the observation adds wrist_force_n, wrist_torque_n_m,
    # posterior_mass and posterior_sigma (MassLift-v3, MassCarry-v2, MassLiftGripAdjust-v3).
    # The site and sensors are in every scene; False leaves them unread and draws nothing.
    wrist_sensor: bool = False
    # The sensor's noise model; None: WristSensorConfig(), the data-sheet defaults. Read only
    # with wrist_sensor=True (and None then keeps the benchmark protocols' settings hash).
    wrist_noise: WristSensorConfig | None = None

    def __post_init__(self) -> None:
        if self.obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode {self.obs_mode!r} not in {OBS_MODES}")
        if self.reward_mode not in REWARD_MODES:
            raise ValueError(f"reward_mode {self.reward_mode!r} not in {REWARD_MODES}")
        if not isinstance(self.reward_weights, RewardWeights):
            raise ValueError("reward_weights must be a RewardWeights")
        if self.grip_action not in GRIP_ACTIONS:
            raise ValueError(f"grip_action {self.grip_action!r} not in {GRIP_ACTIONS}")
        _check_positive(
            self,
            "control_hz",
            "lift_height_m",
            "hold_time_s",
            "max_grip_force_n",
            "max_delta_m",
            "max_delta_yaw_rad",
            "max_target_lead_m",
            "grasp_force_threshold_n",
            "slip_tolerance_m",
            "liftoff_height_m",
        )
        substeps = 1.0 / (self.control_hz * TIMESTEP_S)
        if abs(substeps - round(substeps)) > 1e-9:
            raise ValueError(
                f"control_hz {self.control_hz} must divide the {1 / TIMESTEP_S:.0f} Hz physics rate"
            )
        if not (isinstance(self.grasp_loss_steps, int) and self.grasp_loss_steps >= 1):
            raise ValueError(f"grasp_loss_steps must be an int >= 1, got {self.grasp_loss_steps!r}")
        if self.grip_action == "log" and self.max_grip_force_n <= F_MIN_N:
            raise ValueError(
                f"grip_action 'log' needs max_grip_force_n above F_MIN_N ({F_MIN_N} N), got "
                f"{self.max_grip_force_n!r}"
            )
        if self.liftoff_height_m >= self.lift_height_m:
            raise ValueError("liftoff_height_m must be below lift_height_m")
        _check_range("object_xy_range_m", self.object_xy_range_m)
        _check_range("object_yaw_range_rad", self.object_yaw_range_rad)
        _check_range("friction_scale_range", self.friction_scale_range, lo=1e-3)
        _check_range("gripper_xy_range_m", self.gripper_xy_range_m)
        _check_range("gripper_height_range_m", self.gripper_height_range_m, lo=0.0)
        _check_range("gripper_yaw_range_rad", self.gripper_yaw_range_rad)
        if self.settle_time_s < 0:
            raise ValueError(f"settle_time_s must be >= 0, got {self.settle_time_s!r}")
        for name in ("image_width", "image_height", "render_width", "render_height"):
            value = getattr(self, name)
            if not (isinstance(value, int) and 8 <= value <= 4096):
                raise ValueError(f"{name} must be an int in [8, 4096], got {value!r}")
        if not (isinstance(self.model_cache_size, int) and self.model_cache_size >= 1):
            raise ValueError(f"model_cache_size must be an int >= 1, got {self.model_cache_size!r}")
        n_views = len(PRIOR_VIEW_AZIMUTHS_DEG)
        if not (
            isinstance(self.prior_views, int)
            and not isinstance(self.prior_views, bool)
            and 1 <= self.prior_views <= n_views
        ):
            raise ValueError(
                f"prior_views must be an int in [1, {n_views}], got {self.prior_views!r}"
            )
        if self.prior_view_noise not in NOISE_MODELS:
            raise ValueError(
                f"prior_view_noise must be one of {NOISE_MODELS}, got {self.prior_view_noise!r}"
            )
        if not isinstance(self.include_prior_sigma, bool):
            raise ValueError(
                f"include_prior_sigma must be True or False, got {self.include_prior_sigma!r}"
            )
        if not isinstance(self.wrist_sensor, bool):
            raise ValueError(f"wrist_sensor must be True or False, got {self.wrist_sensor!r}")
        if not (self.wrist_noise is None or isinstance(self.wrist_noise, WristSensorConfig)):
            raise ValueError(
                f"wrist_noise must be a WristSensorConfig or None, got {self.wrist_noise!r}"
            )

    @property
    def wrist_config(self) -> WristSensorConfig:
        """The wrist sensor's noise model in effect (``wrist_noise``, or the defaults)."""
        return WristSensorConfig() if self.wrist_noise is None else self.wrist_noise

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return round(1.0 / (self.control_hz * TIMESTEP_S))

    @property
    def control_dt_s(self) -> float:
        return self.substeps * TIMESTEP_S

    @property
    def hold_steps(self) -> int:
        """Control steps the object must stay lifted for success."""
        return math.ceil(self.hold_time_s / self.control_dt_s - 1e-9)


# -- the grip action ---------------------------------------------------------------------------
# One place for both directions: the env turns action[4] into the finger command, a scripted
# controller turns the force it wants into action[4].
def grip_force_n(action: float, config: LiftConfig) -> float:
    """The closing force (N) that grip action ``action`` (action[4], in [-1, 1]) commands; 0
    when it opens the fingers (and for "linear"'s 0, which leaves them free).

    "linear": ``max(a, 0) * max_grip_force_n``. "log": a < 0 opens (``OPEN_COMMAND``); a in
    [0, 1] closes with ``F = exp(ln F_MIN_N + a (ln max_grip_force_n - ln F_MIN_N))``, written
    as ``F_MIN_N (max / F_MIN_N)^a`` so that a = 0 and 1 give 0.5 N and the maximum exactly."""
    if config.grip_action == "linear":
        return max(action, 0.0) * config.max_grip_force_n
    if action < 0:
        return 0.0
    return F_MIN_N * (config.max_grip_force_n / F_MIN_N) ** min(action, 1.0)


def grip_command(action: float, config: LiftConfig) -> float:
    """The finger command of grip action ``action``: the fraction of ``max_grip_force_n`` in
    [-1, 1] that ``Scene.set_grip`` takes (> 0 closes, < 0 opens). "linear": the action itself;
    "log": ``OPEN_COMMAND`` for a < 0, else ``grip_force_n`` over the maximum."""
    if config.grip_action == "linear":
        return action
    if action < 0:
        return OPEN_COMMAND
    return grip_force_n(action, config) / config.max_grip_force_n


def grip_action_value(force_n: float, config: LiftConfig) -> float:
    """The grip action (action[4]) that closes with ``force_n`` (N, >= 0): the inverse of
    ``grip_force_n``, clipped to the forces the mode commands ("linear" [0, max], "log"
    [F_MIN_N, max]: lighter asks get F_MIN_N). Opening is ``OPEN_COMMAND`` in both modes."""
    if not (math.isfinite(force_n) and force_n >= 0):
        raise ValueError(f"grip force must be a finite number >= 0 N, got {force_n!r}")
    f_max = config.max_grip_force_n
    if config.grip_action == "linear":
        return min(force_n, f_max) / f_max
    force_n = min(max(force_n, F_MIN_N), f_max)
    return math.log(force_n / F_MIN_N) / math.log(f_max / F_MIN_N)
