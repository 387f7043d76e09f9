"""Infractions counted as CARLA 0.8.4's benchmark metrics count them, on hand-made
measurement sequences (a value per frame from the reset on); route completion and the
Leaderboard's driving score."""

from __future__ import annotations

import numpy as np
import pytest

from cirl_trl.evaluation.infractions import (
    INFRACTION_KINDS,
    INFRACTION_RULES,
    OFFROAD_RULE,
    OPPOSITE_LANE_RULE,
    PEDESTRIAN_COLLISION_RULE,
    STATIC_COLLISION_RULE,
    VEHICLE_COLLISION_RULE,
    corl2017_infractions,
    count_infractions,
    driving_score,
    route_completion,
)

KNOCK_KGMS = 4500.0
"""A 1,500 kg car stopped from 3 m/s (11 km/h)."""


def _knocks(frames: int, at: list[int]) -> np.ndarray:
    """An accumulated collision intensity with a knock at each frame of ``at``."""
    values = np.zeros(frames)
    for frame in at:
        values[frame:] += KNOCK_KGMS
    return values


def _overlap(frames: int, fraction: float, start: int, stop: int) -> np.ndarray:
    values = np.zeros(frames)
    values[start:stop] = fraction
    return values


def test_the_rules_are_carlas_metrics_parameters():
    assert (OFFROAD_RULE.threshold, OFFROAD_RULE.frames_skip, OFFROAD_RULE.frames_recount) == (
        0.3, 10, 20)
    assert (OPPOSITE_LANE_RULE.threshold, OPPOSITE_LANE_RULE.frames_skip,
            OPPOSITE_LANE_RULE.frames_recount) == (0.4, 10, 20)
    assert (STATIC_COLLISION_RULE.threshold, STATIC_COLLISION_RULE.frames_skip,
            STATIC_COLLISION_RULE.frames_recount) == (400, 10, 20)
    assert (VEHICLE_COLLISION_RULE.threshold, VEHICLE_COLLISION_RULE.frames_skip,
            VEHICLE_COLLISION_RULE.frames_recount) == (400, 10, 30)
    assert (PEDESTRIAN_COLLISION_RULE.threshold, PEDESTRIAN_COLLISION_RULE.frames_skip,
            PEDESTRIAN_COLLISION_RULE.frames_recount) == (300, 5, 100)
    assert set(INFRACTION_RULES) == set(INFRACTION_KINDS)


@pytest.mark.parametrize("rule", [STATIC_COLLISION_RULE, VEHICLE_COLLISION_RULE,
                                  PEDESTRIAN_COLLISION_RULE])
def test_one_long_pinning_is_one_collision(rule):
    # the knock, then 40 s held against what it hit: the intensity stays where it rose to
    assert count_infractions(_knocks(400, [12]), rule) == 1


@pytest.mark.parametrize("rule", [STATIC_COLLISION_RULE, VEHICLE_COLLISION_RULE])
def test_two_knocks_thirty_frames_apart_are_two_collisions(rule):
    assert count_infractions(_knocks(200, [12, 42]), rule) == 2


def test_a_second_knock_inside_the_recount_window_is_not_another_collision():
    # after a collision at frame 12 the next check is at 33, and it looks back 10 frames
    assert count_infractions(_knocks(200, [12, 23]), STATIC_COLLISION_RULE) == 1
    assert count_infractions(_knocks(200, [12, 24]), STATIC_COLLISION_RULE) == 2
    # a pedestrian's window is 100 frames
    assert count_infractions(_knocks(200, [12, 42]), PEDESTRIAN_COLLISION_RULE) == 1
    assert count_infractions(_knocks(300, [12, 142]), PEDESTRIAN_COLLISION_RULE) == 2


def test_a_knock_below_the_threshold_is_not_a_collision():
    values = np.zeros(100)
    values[30:] = 399.0  # a 1,500 kg car stopped from 0.27 m/s
    assert count_infractions(values, STATIC_COLLISION_RULE) == 0
    assert count_infractions(values, PEDESTRIAN_COLLISION_RULE) == 1  # above its 300


def test_a_035_off_road_overlap_counts_and_a_035_opposite_lane_one_does_not():
    values = _overlap(100, 0.35, 20, 60)
    assert count_infractions(values, OFFROAD_RULE) == 1
    assert count_infractions(values, OPPOSITE_LANE_RULE) == 0
    assert count_infractions(_overlap(100, 0.45, 20, 60), OPPOSITE_LANE_RULE) == 1


def test_staying_off_the_road_counts_once_and_going_back_after_the_window_again():
    assert count_infractions(_overlap(300, 1.0, 20, 250), OFFROAD_RULE) == 1
    twice = _overlap(300, 1.0, 20, 40) + _overlap(300, 1.0, 80, 90)
    assert count_infractions(twice, OFFROAD_RULE) == 2
    # back on the road and off again within 20 frames: the same infraction
    assert count_infractions(_overlap(300, 1.0, 20, 25) + _overlap(300, 1.0, 30, 35),
                             OFFROAD_RULE) == 1


def test_a_slow_drift_is_not_an_infraction():
    # 0.02 a frame: a rise of 0.2 over any 10 frames, under the threshold of 0.3
    drift = np.minimum(np.arange(100) * 0.02, 1.0)
    assert count_infractions(drift, OFFROAD_RULE) == 0


def test_an_infraction_in_the_first_frames_compares_with_the_reset():
    assert count_infractions(_overlap(50, 1.0, 1, 50), OFFROAD_RULE) == 1
    assert count_infractions(_knocks(50, [3]), PEDESTRIAN_COLLISION_RULE) == 1
    assert count_infractions([0.0], OFFROAD_RULE) == 0


@pytest.mark.parametrize("bad", [np.zeros((3, 2)), [0.0, float("nan")]])
def test_a_bad_measurement_sequence_is_refused(bad):
    with pytest.raises(ValueError, match="offroad_fraction: want a 1-d sequence"):
        count_infractions(bad, OFFROAD_RULE)


def test_a_collision_in_a_static_task_counts_nothing_in_corl2017s_table():
    counts = {"opposite_lane": 1, "offroad": 2, "collision_vehicle": 3,
              "collision_pedestrian": 4, "collision_static": 5}
    for task in ("straight", "one_turn", "navigation"):
        assert corl2017_infractions(counts, task) == {
            "opposite_lane": 1, "offroad": 2, "collision_vehicle": 0,
            "collision_pedestrian": 0, "collision_static": 0}
    assert corl2017_infractions(counts, "navigation_dynamic") == counts
    with pytest.raises(ValueError, match="parking"):
        corl2017_infractions(counts, "parking")


def test_route_completion_is_carlas_episodes_completion():
    assert route_completion(200.0, 50.0) == pytest.approx(0.75)
    assert route_completion(200.0, 1.5) == pytest.approx(0.9925)
    assert route_completion(200.0, 260.0) == 0.0  # ended farther away than it started
    with pytest.raises(ValueError, match="must be > 0"):
        route_completion(0.0, 0.0)


def test_the_driving_score_multiplies_a_penalty_per_collision():
    none = dict.fromkeys(INFRACTION_KINDS, 0)
    assert driving_score(0.9, none | {"offroad": 7, "opposite_lane": 3}) == pytest.approx(0.9)
    counts = none | {"collision_pedestrian": 1, "collision_vehicle": 1, "collision_static": 2}
    assert driving_score(0.8, counts) == pytest.approx(0.8 * 0.50 * 0.60 * 0.65**2)
