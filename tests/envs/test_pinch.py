"""The pinch planner and the torque-aware grip: pans are pinched face on, and a soft fruit and a
full jug of the household preset take grip forces no single fixed force covers."""

from __future__ import annotations

import math

import pytest

from masslift.assets.object_asset import load_library
from masslift.assets.procedural import build_procedural
from masslift.envs.controller import ControllerConfig, ScriptedLiftController
from masslift.envs.episodes import run_episode
from masslift.envs.lift import MassLiftEnv
from masslift.envs.pinch import PAD_HALF_WIDTH_M, pinch_u_m

# Household seed 0: two cast-iron pans whose handles pull the centre of mass 4-5 cm off the
# body's axis, a ripe peach-like fruit (crush ~11.5 N) and a 2.4 kg jug (holds from ~29 N).
PANS, FRUIT, JUG = (79, 177), 12, 13


@pytest.fixture(scope="module")
def household(tmp_path_factory):
    root = tmp_path_factory.mktemp("household")
    ids = (*PANS, FRUIT, JUG)
    return {i: build_procedural(i, 0, root, preset="household") for i in ids}


def _lifted(asset, controller=None, fixed_n=None, plan_pinch=True, seeds=(0, 1)) -> list[bool]:
    env = MassLiftEnv([asset], prior="oracle")
    policy = ScriptedLiftController(
        env.config, controller or ControllerConfig(fixed_grip_force_n=fixed_n)
    )
    out = [run_episode(env, policy, s, asset.id, 200, plan_pinch)["success"] for s in seeds]
    env.close()
    return out


def test_pan_is_pinched_near_its_body_axis_and_a_box_at_its_centre_of_mass(household, library):
    for i in PANS:
        pan = household[i]
        assert pan.category == "pan"
        axis_x = -pan.dims_m[0] / 2 + pan.provenance["params"]["radius_m"]
        u = pinch_u_m(pan, 0, -pan.dims_m[2] / 2, pan.com_m[0])
        assert abs(pan.com_m[0] - axis_x) > 0.035  # the handle's pull on the centre of mass
        # Within a pad's width plus the 11-degree slope band of the body's axis.
        assert abs(u - axis_x) <= PAD_HALF_WIDTH_M + 0.2 * pan.provenance["params"]["radius_m"]
    box = next(a for a in load_library(library) if a.id == "flat_box")
    assert pinch_u_m(box, 0, -box.dims_m[2] / 2, box.com_m[0]) == pytest.approx(box.com_m[0])


def test_grip_grows_with_the_pinch_offset_by_the_combined_friction_limit():
    cfg = ControllerConfig(torsion_arm_m=0.02)
    base = cfg.grip_force_n(1.0, 150.0)
    assert cfg.grip_force_n(1.0, 150.0, 0.0) == base
    assert cfg.grip_force_n(1.0, 150.0, 0.02) == pytest.approx(base * math.sqrt(2.0))
    with pytest.raises(ValueError, match="torsion_arm_m"):
        ControllerConfig(torsion_arm_m=0.0)


def test_oracle_lifts_pans_only_with_the_planned_pinch(household):
    for i in PANS:
        assert all(_lifted(household[i]))
    # At the centre of mass the pads meet the round body at ~30 degrees: it squirts out.
    assert not any(_lifted(household[PANS[0]], plan_pinch=False))


def test_no_fixed_force_holds_both_a_soft_fruit_and_a_full_jug(household):
    fruit, jug = household[FRUIT], household[JUG]
    assert fruit.category == "soft_fruit" and jug.category == "jug"
    assert all(_lifted(fruit))
    assert all(_lifted(jug))
    # Just below the fruit's crush force the jug slips; just above it the fruit is crushed.
    assert not any(_lifted(jug, fixed_n=0.95 * fruit.crush_force_n))
    assert not any(_lifted(fruit, fixed_n=1.05 * fruit.crush_force_n))
