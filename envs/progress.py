"""What happened in a lift episode: contact forces, heights, and the latched outcomes.

``measure`` reads the instantaneous quantities from MuJoCo (one vectorised pass over the
contacts); ``Progress.update`` folds them into the episode's outcome once per control step.
Definitions (also in MassLiftEnv's docstring):
- grasped: both fingers press on the object with more than ``grasp_force_threshold_n``;
- squeeze force: the smaller of the two fingers' summed normal forces on the object (what
  passes through the object; a larger push by one finger only moves it);
- crushed: the squeeze force exceeded the object's ``crush_force_n`` at any control step;
- lifted off: grasped with the object ``liftoff_height_m`` above its rest height;
- slipped (before success): after lift-off, the grasp was lost for ``grasp_loss_steps``
  control steps in a row or the object moved more than ``slip_tolerance_m`` relative to the
  pinch point; before lift-off, the fingers, still squeezing, rose more than
  ``slip_tolerance_m`` since the grasp began while the object stayed on the table (they slid up
  along, and maybe off, an object too heavy for the grip). A single step without contact is
  contact noise of polygonal surfaces, not a slip;
- success: held (grasped, or lost for fewer than ``grasp_loss_steps`` steps), lifted
  ``lift_height_m`` or more, not crushed and not slipped, continuously for ``hold_time_s``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, NamedTuple

import mujoco
import numpy as np

from masslift.envs.config import LiftConfig
from masslift.envs.scene import Scene


class Measurement(NamedTuple):
    """Instantaneous state of the grasp, table frame (origin on the table surface centre)."""

    left_force_n: float  # normal force of the left finger on the object
    right_force_n: float
    object_pos_m: np.ndarray  # (3,) object origin (its bounding-box centre)
    pinch_pos_m: np.ndarray  # (3,) point between the finger pads
    height_m: float  # object origin above its rest height

    @property
    def squeeze_force_n(self) -> float:
        return min(self.left_force_n, self.right_force_n)

    @property
    def finger_forces_n(self) -> np.ndarray:
        """(2,) left, right."""
        return np.array([self.left_force_n, self.right_force_n])


def measure(scene: Scene, rest_z_m: float) -> Measurement:
    """Finger forces (from the scene's contact sensors) and positions of ``scene.data``.

    Each finger's sensor gives the net force of its contacts on the object (world frame); its
    component along that finger's closing direction (-y / +y of the palm) is the normal force
    it presses with. Needs ``mj_forward`` (or ``mj_step``) to have run.
    """
    v, idx = scene.views, scene.idx
    # Python floats: numpy's per-call overhead dwarfs 3-vector arithmetic.
    cx, cy, cz = v.xmat[idx.palm_body, 1::3].tolist()  # palm y axis: the right finger's closing
    left, right = idx.finger_sensors
    lx, ly, lz = v.sensordata[left + 1 : left + 4].tolist()
    rx, ry, rz = v.sensordata[right + 1 : right + 4].tolist()
    q = idx.object_qpos
    obj = v.qpos[q : q + 3].copy()
    obj[2] -= idx.table_z_m
    pinch = v.site_xpos[idx.pinch_site].copy()
    pinch[2] -= idx.table_z_m
    return Measurement(
        left_force_n=max(-(lx * cx + ly * cy + lz * cz), 0.0),
        right_force_n=max(rx * cx + ry * cy + rz * cz, 0.0),
        object_pos_m=obj,
        pinch_pos_m=pinch,
        height_m=float(obj[2]) + idx.table_z_m - rest_z_m,
    )


@dataclass
class Progress:
    """The episode's latched outcomes; ``update`` once per control step."""

    peak_grip_force_n: float = 0.0
    max_height_m: float = 0.0
    crushed: bool = False
    slipped: bool = False
    lifted_off: bool = False
    success: bool = False
    hold_steps: int = 0
    lost_steps: int = 0  # consecutive control steps without a grasp
    grasp_pinch_z_m: float | None = None  # pinch height when the current grasp began
    # Object position relative to the pinch point at lift-off, (3,).
    grasp_offset_m: np.ndarray | None = field(default=None)

    def update(
        self, m: Measurement, config: LiftConfig, crush_force_n: float, squeezing: bool
    ) -> None:
        """Fold one control step in; ``squeezing``: the finger command closes the fingers."""
        squeeze = m.squeeze_force_n
        grasped = squeeze > config.grasp_force_threshold_n
        self.peak_grip_force_n = max(self.peak_grip_force_n, squeeze)
        self.max_height_m = max(self.max_height_m, m.height_m)
        if squeeze > crush_force_n:
            self.crushed = True
        if grasped and (self.grasp_pinch_z_m is None or self.lost_steps >= config.grasp_loss_steps):
            self.grasp_pinch_z_m = float(m.pinch_pos_m[2])  # a new grasp
        offset = m.object_pos_m - m.pinch_pos_m
        if not self.lifted_off and grasped and m.height_m >= config.liftoff_height_m:
            self.lifted_off = True
            self.grasp_offset_m = offset.copy()
        self.lost_steps = 0 if grasped else self.lost_steps + 1
        held = self.lost_steps < config.grasp_loss_steps
        if not (self.success or self.slipped):
            if self.lifted_off:
                assert self.grasp_offset_m is not None  # kept at lift-off
                moved = math.dist(offset, self.grasp_offset_m)
                self.slipped = not held or moved > config.slip_tolerance_m
            elif squeezing and self.grasp_pinch_z_m is not None:
                # The fingers rose along the object (and maybe off it) without lifting it.
                rose = float(m.pinch_pos_m[2]) - self.grasp_pinch_z_m
                self.slipped = rose > config.slip_tolerance_m
        holding = held and m.height_m >= config.lift_height_m
        if holding and not (self.crushed or self.slipped):
            self.hold_steps += 1
        else:
            self.hold_steps = 0
        if self.hold_steps >= config.hold_steps:
            self.success = True

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["grasp_offset_m"] = None if self.grasp_offset_m is None else self.grasp_offset_m.copy()
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Progress:
        d = dict(d)
        if d.get("grasp_offset_m") is not None:
            d["grasp_offset_m"] = np.array(d["grasp_offset_m"], dtype=np.float64)
        return cls(**d)


def contact_force_check(scene: Scene) -> np.ndarray:
    """(2,) finger normal forces summed from ``mj_contactForce``, one contact at a time.

    The slow, independent path that the tests compare the sensors against.
    """
    model, data, idx = scene.model, scene.data, scene.idx
    forces = np.zeros(2)
    wrench = np.zeros(6)
    objects = set(idx.object_geoms.tolist())
    for i in range(data.ncon):
        g1, g2 = (int(g) for g in data.contact[i].geom)
        for side, finger in enumerate(idx.finger_geoms):
            if {g1, g2} & {int(finger)} and {g1, g2} & objects:
                mujoco.mj_contactForce(model, data, i, wrench)
                forces[side] += wrench[0]
    return forces
