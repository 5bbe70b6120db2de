"""Grasp-table aggregation against hand-computed values."""

import math

import pytest

from masslift.benchmarks.grasp_table import (
    by_group,
    failure_table,
    grasp_table,
    group_table,
    prior_alde,
    summarize_episodes,
)


def _ep(prior, kind, success, slipped, force, prior_kg, true_kg=1.0, obj="a", crushed=False):
    return {
        "prior": prior,
        "prior_kind": kind,
        "success": success,
        "grasped": True,
        "slipped": slipped,
        "crushed": crushed,
        # As the lift's evaluate() classifies it (every _ep is grasped).
        "failure_cause": None
        if success
        else ("crushed" if crushed else "slipped" if slipped else "grasped, not held"),
        "peak_grip_force_n": force,
        "mass_prior_kg": prior_kg,
        "object_mass_kg": true_kg,
        "object_id": obj,
    }


RECORDS = [
    _ep("oracle", "oracle", True, False, 10.0, 1.0, obj="a"),
    _ep("oracle", "oracle", True, False, 20.0, 2.0, 2.0, obj="b"),
    _ep("oracle", "oracle", True, False, 30.0, 1.0, obj="a"),
    _ep("oracle", "oracle", False, True, 40.0, 0.5, 0.5, obj="c"),
    _ep("none", "none", False, False, 150.0, math.nan, crushed=True),
    _ep("none", "none", True, False, 150.0, math.nan),
    _ep("noisy:0.5", "noisy", True, False, 12.0, 2.0),
    _ep("noisy:0.5", "noisy", False, True, 5.0, 0.25, 0.5),
]


def test_summaries_hand_computed():
    s = summarize_episodes(RECORDS)
    assert list(s) == ["oracle", "none", "noisy:0.5"]
    o = s["oracle"]
    assert o["n"] == 4 and o["n_objects"] == 3 and o["kind"] == "oracle"
    # Wilson 3/4: centre (0.75 + z^2/8) / (1 + z^2/4) = 0.627528, half-width 0.326886.
    assert o["success"]["rate"] == 0.75
    assert o["success"]["lo"] == pytest.approx(0.300642, abs=1e-5)
    assert o["success"]["hi"] == pytest.approx(0.954414, abs=1e-5)
    assert o["slipped"]["rate"] == 0.25 and o["crushed"]["rate"] == 0.0
    # Peak force 10, 20, 30, 40: mean 25, sem 6.454972, t(3, 0.975) = 3.182446.
    f = o["peak_grip_force_n"]
    assert f["mean"] == 25.0
    assert f["lo"] == pytest.approx(25 - 20.542603, abs=1e-4)
    assert f["hi"] == pytest.approx(25 + 20.542603, abs=1e-4)
    assert o["prior_alde"]["mean"] == 0.0 and o["prior_within_2x"]["rate"] == 1.0
    n = s["none"]
    assert n["prior_alde"] is None and n["crushed"]["rate"] == 0.5
    # Priors off by exactly a factor of 2 are not "within 2x" (strict, like the q metric).
    z = s["noisy:0.5"]
    assert z["prior_alde"]["mean"] == pytest.approx(math.log(2.0))
    assert z["prior_within_2x"]["rate"] == 0.0


def test_prior_alde_rejects_bad_masses():
    assert math.isnan(prior_alde([_ep("none", "none", True, False, 1.0, math.nan)])[0])
    assert math.isnan(prior_alde([_ep("none", "none", True, False, 1.0, None)])[0])
    with pytest.raises(ValueError, match="non-positive prior"):
        prior_alde([_ep("x", "noisy", True, False, 1.0, -1.0)])
    with pytest.raises(ValueError, match="object_mass_kg"):
        prior_alde([_ep("x", "noisy", True, False, 1.0, 1.0, true_kg=0.0)])


def test_mixed_prior_availability_is_an_error():
    recs = [_ep("x", "noisy", True, False, 1.0, 1.0), _ep("x", "noisy", True, False, 1.0, math.nan)]
    with pytest.raises(ValueError, match="some episodes but not others"):
        summarize_episodes(recs)


def test_grasp_table_rows():
    text = grasp_table(summarize_episodes(RECORDS))
    lines = text.splitlines()
    assert lines[0].startswith("| prior | prior ALDE | success [95% CI] |")
    assert lines[2].startswith("| oracle | 0 | 0.75 [0.30, 0.95] | 0.25 [")
    assert lines[3].startswith("| none | - | 0.50 [")
    assert lines[2].endswith("| 4 |")


def test_failure_breakdown():
    s = summarize_episodes(RECORDS)
    # oracle: one failure, a slip with an exact prior; none: one crush without a prior;
    # noisy: one slip with the prior at half the truth (0.25 of 0.5 kg: "< true/2" includes 1/2).
    assert s["oracle"]["failures"] == {"slipped": {"within 2x": 1}}
    assert s["none"]["failures"] == {"crushed": {"no prior": 1}}
    assert s["noisy:0.5"]["failures"] == {"slipped": {"prior < true/2": 1}}
    lines = failure_table({k: v["failures"] for k, v in s.items()}).splitlines()
    assert lines[0] == "| prior | crushed | slipped | not grasped | grasped, not held |"
    assert lines[2] == "| oracle | 0 | 1 (1 within 2x) | 0 | 0 |"
    assert lines[3] == "| none | 1 (1 no prior) | 0 | 0 | 0 |"


def test_by_group_and_table():
    groups = {"a": "glass", "b": "steel", "c": "steel"}
    oracle = by_group([r for r in RECORDS if r["prior"] == "oracle"], groups)
    # a: two successes; b: one success; c: one slip. Oracle priors are exact: ALDE 0.
    assert oracle == {
        "glass": {"n": 2, "success": 1.0, "prior_alde": 0.0},
        "steel": {"n": 2, "success": 0.5, "prior_alde": 0.0},
    }
    none = by_group([r for r in RECORDS if r["prior"] == "none"], groups)
    assert none == {"glass": {"n": 2, "success": 0.5, "prior_alde": None}}
    lines = group_table({"oracle": oracle, "none": none}, "material").splitlines()
    assert lines[0] == "| material | episodes | oracle | none |"
    assert lines[2] == "| glass | 2 | 1.00 (0.00) | 0.50 |"
    assert lines[3] == "| steel | 2 | 0.50 (0.00) | - |"
