"""The oracle controller grasps and lifts the hard preset's flat objects and tools."""

from __future__ import annotations

import dataclasses

import pytest

from masslift.assets.procedural import build_procedural
from masslift.envs.controller import ControllerConfig, ScriptedLiftController
from masslift.envs.episodes import run_episode
from masslift.envs.lift import MassLiftEnv

# Knives 4 and 7 of seed 3 have their centre of mass 5-6 cm out on the blade (1.8-2.5 mm
# thick), beyond the reach of the 2.4 cm wide pads from the handle.
OBJECTS = {"knife": (4, 7), "tool": (0, 1), "plate": (0, 1)}


@pytest.fixture(scope="module")
def hard_objects(tmp_path_factory):
    """Two each of knives, hammer-like tools and plates of the hard preset."""
    root = tmp_path_factory.mktemp("hard")
    return {
        category: [build_procedural(i, 3, root, category=category, preset="hard") for i in ids]
        for category, ids in OBJECTS.items()
    }


def _success_rate(assets, controller: ControllerConfig, plan_pinch=True, seeds=(0, 1, 2)) -> float:
    env = MassLiftEnv(assets, prior="oracle")
    policy = ScriptedLiftController(env.config, controller)
    runs = [
        run_episode(env, policy, s, a.id, 200, plan_pinch)["success"] for a in assets for s in seeds
    ]
    env.close()
    return sum(runs) / len(runs)


@pytest.mark.parametrize("category", ["knife", "tool", "plate"])
def test_oracle_lifts_flat_objects_and_tools(hard_objects, category):
    assert _success_rate(hard_objects[category], ControllerConfig()) == 1.0


def test_a_knife_blade_is_missed_by_fingertips_held_3_mm_above_the_table(hard_objects):
    # The cause of the scanned knife's failure: the pads closed over a blade lying flat.
    for knife in hard_objects["knife"]:
        handle, blade = (
            knife.provenance["params"]["handle_m"],
            knife.provenance["params"]["blade_m"],
        )
        handle_end_x = handle[0] - (handle[0] + blade[0]) / 2  # object frame: box-centred
        assert knife.com_m[0] - handle_end_x > 0.03 and blade[2] < 0.003
    high = dataclasses.replace(ControllerConfig(), fingertip_clearance_m=0.003)
    # Pinched at the centre of mass (no model of the knife to plan on), as the scan was.
    assert _success_rate(hard_objects["knife"], high, plan_pinch=False) == 0.0
