"""Closed-loop episodes through torchrl's ParallelEnv, and the suite's bookkeeping."""

from __future__ import annotations

import pytest

from cirl_trl.benchmark import autopilot_policy, evaluate, results_table, run_episodes

ROUTES = [
    {"town": "town1", "task": "one_turn", "pose_index": 3},
    {"town": "town2", "task": "one_turn", "pose_index": 9},
    {"town": "town1", "task": "navigation_dynamic", "pose_index": 5, "weather": "WetNoon"},
    {"town": "town2", "task": "navigation_dynamic", "pose_index": 11},
]


def test_the_expert_completes_fixed_routes_without_collisions():
    results = run_episodes(autopilot_policy(), {}, ROUTES, envs_per_worker=2, workers=2,
                           expert=True, progress=False)
    assert [r["success"] for r in results] == [True] * len(ROUTES)
    for r in results:
        assert r["collision_vehicle"] == r["collision_pedestrian"] == r["collision_static"] == 0
        assert r["distance_km"] > 0.05 and r["steps"] > 0


def test_results_have_the_suite_layout():
    results = evaluate(autopilot_policy(), {}, ["new_weather"], ["straight"], poses=2,
                       expert=True, workers=1, envs_per_worker=4, progress=False)
    cell = results["new_weather"]["straight"]
    assert cell["episodes"] == 4  # two test weathers x two poses
    assert 0.0 <= cell["success_rate"] <= 1.0
    assert "| new_weather |" in results_table(results)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"conditions": ["rainy_town"], "tasks": ["straight"]}, "valid conditions"),
    ({"conditions": ["training"], "tasks": ["parking"]}, "valid tasks"),
    ({"conditions": ["training"], "tasks": ["straight"], "poses": 26}, "poses=26"),
])
def test_bad_suite_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        evaluate(autopilot_policy(), {}, expert=True, progress=False, **kwargs)


def test_weathers_replace_the_conditions_sets():
    results = evaluate(autopilot_policy(), {}, ["training"], ["straight"], poses=1,
                       expert=True, workers=1, envs_per_worker=2, progress=False,
                       weathers=["SoftRainNoon"])
    assert results["training"]["straight"]["episodes"] == 1
    with pytest.raises(ValueError, match="valid weathers"):
        evaluate(autopilot_policy(), {}, ["training"], ["straight"], expert=True,
                 progress=False, weathers=["Snow"])
