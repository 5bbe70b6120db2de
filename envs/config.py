"""Configuration of the MassLift environment: frozen, validated dataclasses.

``gymnasium.make("MassLift-v1", ...)`` and the CLI only fill these; every default carries the
reason it was chosen. Ranges are ``(low, high)`` tuples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

OBS_MODES = ("state", "rgbd")
REWARD_MODES = ("dense", "staged", "sparse")
RENDER_MODES = ("rgb_array", "human")
TIMESTEP_S = 0.002  # must match <option timestep> in assets/scene/lift.xml (checked at load)
GRAVITY_M_S2 = 9.81  # MuJoCo's default gravity, used by the controller and the reward
# The grip action that opens the hand: 10% of the maximum force outwards (the fingers then rest
# against their joint limit). The env starts every episode with it; controllers release with it.
OPEN_COMMAND = -0.1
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
    # The v1 observation: mass_prior_sigma, the prior's uncertainty. False gives the v0
    # observation without it (MassLift-v0 and MassLiftRGBD-v0, which bench env times).
    include_prior_sigma: bool = True

    def __post_init__(self) -> None:
        if self.obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode {self.obs_mode!r} not in {OBS_MODES}")
        if self.reward_mode not in REWARD_MODES:
            raise ValueError(f"reward_mode {self.reward_mode!r} not in {REWARD_MODES}")
        if not isinstance(self.reward_weights, RewardWeights):
            raise ValueError("reward_weights must be a RewardWeights")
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
        if not isinstance(self.include_prior_sigma, bool):
            raise ValueError(
                f"include_prior_sigma must be True or False, got {self.include_prior_sigma!r}"
            )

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
