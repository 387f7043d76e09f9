"""Scripted situations the simulator must measure: poles, sidewalks, the opposite lane,
cars, pedestrians and buildings, and the collision intensity of each knock, on the real
town env."""

from __future__ import annotations

import numpy as np
import pytest

from cirl_trl.envs.measurements import EGO_MASS_KG, box_circles_overlap, boxes_overlap
from cirl_trl.envs.raster import POLE_RADIUS_M, town_raster
from cirl_trl.envs.town_env import TownEnv, measure_towns
from cirl_trl.evaluation.infractions import (
    STATIC_COLLISION_RULE,
    VEHICLE_COLLISION_RULE,
    count_infractions,
)

FORWARD = np.array([0.0, 0.6, 0.0])


def _place(env: TownEnv, position: np.ndarray, heading: float, speed_ms: float) -> None:
    env.ego.position = np.asarray(position, dtype=float).copy()
    env.ego.heading = float(heading)
    env.ego.speed = speed_ms


def _drive(env: TownEnv, action: np.ndarray, steps: int) -> list[dict]:
    infos = []
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        if terminated or truncated:
            break
    return infos


def _first(infos: list[dict], key: str) -> int | None:
    return next((k for k, i in enumerate(infos) if i[key] > 0), None)


def _before_a_pole(env: TownEnv, speed_ms: float) -> np.ndarray:
    """The car 8 m before a pole of town1, heading for it at ``speed_ms``; the pole."""
    props = town_raster("town1").props
    pole = props[props[:, 2] == POLE_RADIUS_M][3]
    lane, _, _ = env.town.nearest_lane(pole[:2], 0.0)
    heading = env.town.lanes[lane].heading_at(0.0)
    direction = np.array([np.cos(heading), np.sin(heading)])
    _place(env, pole[:2] - 8.0 * direction, heading, speed_ms)
    return pole


def test_driving_into_a_pole_is_a_static_collision_and_stops_the_car():
    env = TownEnv({"task": "straight", "pose_index": 0, "terminate_on_collision": False})
    env.reset(seed=0)
    pole = _before_a_pole(env, 4.0)
    infos = _drive(env, FORWARD, 30)
    hit = _first(infos, "collision_static")
    assert hit is not None
    assert not any(i["collision_vehicle"] or i["collision_pedestrian"] for i in infos)
    assert infos[hit]["speed_kmh"] == 0.0 and infos[hit]["offroad_fraction"] > 0
    # the car never ends inside the pole
    box = np.array([*env.ego.position, env.ego.heading, env.ego.LENGTH, env.ego.WIDTH])
    assert not box_circles_overlap(box, pole[None]).any()


def test_a_knock_on_a_pole_adds_the_momentum_the_car_loses_and_pinning_adds_none():
    env = TownEnv({"task": "straight", "pose_index": 0, "terminate_on_collision": False})
    _, reset_info = env.reset(seed=0)
    _before_a_pole(env, 6.0)
    infos = _drive(env, np.array([0.0, 1.0, 0.0]), 150)  # full throttle, held against it
    hit = _first(infos, "collision_static")
    # put back after every hit, the car creeps into the pole again and again
    assert sum(bool(i["collision_static"]) for i in infos) > 30
    speed_ms = infos[hit - 1]["speed_kmh"] / 3.6
    assert infos[hit]["collision_intensity_static"] == pytest.approx(EGO_MASS_KG * speed_ms,
                                                                     rel=1e-4)
    assert {i["collision_intensity_static"] for i in infos[hit:]} == {
        infos[hit]["collision_intensity_static"]}
    assert all(i["collision_intensity_vehicle"] == i["collision_intensity_pedestrian"] == 0
               for i in infos)
    series = [reset_info["collision_intensity_static"]] + [
        i["collision_intensity_static"] for i in infos]
    assert series[0] == 0 and count_infractions(series, STATIC_COLLISION_RULE) == 1
    _, info = env.reset(seed=0)
    assert info["collision_intensity_static"] == 0


def test_a_pinned_car_is_measured_where_each_hit_put_it_back():
    """Held against a pole, the car is put back after every hit: what it overlaps there is
    kept from the hit before while it is put back to the same place, and measured anew when
    a turn of the wheel puts it back elsewhere."""
    env = TownEnv({"task": "straight", "pose_index": 0, "terminate_on_collision": False})
    env.reset(seed=0)
    _before_a_pole(env, 6.0)
    hits, places = 0, set()
    for action in [[0.0, 1.0, 0.0]] * 60 + [[0.6, 1.0, 0.0]] * 20 + [[-0.6, 1.0, 0.0]] * 20:
        _, _, _, _, info = env.step(np.array(action))
        hits += bool(info["collision_static"])
        places.add(env.ego.position.tobytes())
        fresh = env.footprint.overlaps(env.raster, env.ego.position, env.ego.heading)
        assert (info["offroad_fraction"], info["opposite_lane_fraction"]) == fresh[:2]
    assert hits > 30 and len(places) > 3


def test_a_car_that_drives_away_and_knocks_again_adds_a_second_knock():
    env = TownEnv({"task": "straight", "pose_index": 0, "terminate_on_collision": False})
    env.reset(seed=0)
    _before_a_pole(env, 4.0)
    first = _drive(env, FORWARD, 30)[-1]["collision_intensity_static"]
    assert first > 0
    _before_a_pole(env, 4.0)  # taken back 8 m: it left the contact
    infos = _drive(env, FORWARD, 30)
    assert infos[-1]["collision_intensity_static"] == pytest.approx(2 * first, rel=0.05)


def test_a_car_is_measured_where_it_stands_driving_or_standing():
    """What a car overlaps is kept while it stands where it stood, and measured anew as
    soon as it moves: into the opposite lane, then braked to a stand across its line."""
    env = TownEnv({"task": "straight", "pose_index": 2, "terminate_on_collision": False})
    env.reset(seed=0)
    measured, standing = set(), 0
    drive = [[0.0, 0.5, 0.0]] * 15 + [[-0.5, 0.3, 0.0]] * 8 + [[0.0, 0.0, 1.0]] * 25
    for action in drive:
        before = env.ego.position.copy()
        _, _, _, _, info = env.step(np.array(action))
        standing += np.array_equal(before, env.ego.position)
        fresh = env.footprint.overlaps(env.raster, env.ego.position, env.ego.heading)
        overlaps = (info["offroad_fraction"], info["opposite_lane_fraction"])
        assert overlaps == pytest.approx(fresh[:2], abs=1e-7)
        measured.add(overlaps)
    assert standing >= 5 and len(measured) > 1 and overlaps[1] > 0


@pytest.mark.parametrize(("steer", "expected", "other"), [
    (0.5, "offroad_fraction", "opposite_lane_fraction"),   # right: onto the sidewalk
    (-0.5, "opposite_lane_fraction", "offroad_fraction"),  # left: into the opposite lane
])
def test_leaving_the_lane_is_measured(steer, expected, other):
    env = TownEnv({"task": "straight", "pose_index": 2, "terminate_on_collision": False})
    env.reset(seed=0)
    infos = _drive(env, np.array([0.0, 0.5, 0.0]), 15)  # drive straight first: in lane
    assert all(i["offroad_fraction"] == 0 and i["opposite_lane_fraction"] == 0 for i in infos)
    infos = _drive(env, np.array([steer, 0.3, 0.0]), 40)
    first = _first(infos, expected)
    assert first is not None
    later = _first(infos, other)
    assert later is None or later > first


def test_driving_off_the_road_ends_at_a_building_or_prop_and_never_leaves_the_map():
    env = TownEnv({"task": "straight", "pose_index": 5, "terminate_on_collision": False})
    env.reset(seed=0)
    infos = _drive(env, np.array([1.0, 0.8, 0.0]), 300)
    assert _first(infos, "collision_static") is not None
    # 30 s against the building's wall, one knock
    series = [i["collision_intensity_static"] for i in infos]
    assert count_infractions([0.0, *series], STATIC_COLLISION_RULE) == 1
    assert np.all(env.ego.position > env.town.bounds_min)
    assert np.all(env.ego.position < env.town.bounds_max)


def test_driving_into_a_car_is_a_vehicle_collision_and_ends_a_training_episode():
    env = TownEnv({"task": "navigation_dynamic", "vehicles": 1, "pedestrians": 0,
                   "terminate_on_collision": True})
    env.reset(seed=3)
    x, y, heading, _, _ = env.traffic.vehicle_boxes()[0]
    direction = np.array([np.cos(heading), np.sin(heading)])
    _place(env, np.array([x, y]) + 12.0 * direction, heading + np.pi, 5.0)
    infos = _drive(env, np.array([0.0, 1.0, 0.0]), 40)
    assert infos[-1]["collision_vehicle"]
    assert not any(i["collision_vehicle"] for i in infos[:-1])  # the episode ended there
    # head on: at least the momentum of the car's own speed (float32 measurements)
    own_kgms = EGO_MASS_KG * infos[-2]["speed_kmh"] / 3.6
    assert infos[-1]["collision_intensity_vehicle"] >= own_kgms * (1 - 1e-5)
    assert infos[-1]["collision_intensity_static"] == 0
    box = np.array([*env.ego.position, env.ego.heading, env.ego.LENGTH, env.ego.WIDTH])
    assert not boxes_overlap(box, env.traffic.vehicle_boxes()).any()


def test_driving_into_a_pedestrian_is_a_pedestrian_collision():
    env = TownEnv({"task": "navigation_dynamic", "vehicles": 0, "pedestrians": 1,
                   "terminate_on_collision": False})
    env.reset(seed=5)
    px, py, _ = env.traffic.pedestrian_dots()[0]
    _place(env, np.array([px - 3.5, py]), 0.0, 4.0)
    infos = _drive(env, np.array([0.0, 1.0, 0.0]), 10)
    hit = _first(infos, "collision_pedestrian")
    assert hit is not None
    assert not any(i["collision_vehicle"] for i in infos)
    assert infos[hit]["collision_intensity_pedestrian"] == pytest.approx(
        EGO_MASS_KG * infos[hit - 1]["speed_kmh"] / 3.6, rel=1e-4)


def test_pinned_against_a_stopped_car_is_one_vehicle_collision():
    env = TownEnv({"task": "navigation_dynamic", "vehicles": 1, "pedestrians": 0,
                   "terminate_on_collision": False})
    _, reset_info = env.reset(seed=3)
    x, y, heading, _, _ = env.traffic.vehicle_boxes()[0]
    direction = np.array([np.cos(heading), np.sin(heading)])
    _place(env, np.array([x, y]) + 12.0 * direction, heading + np.pi, 5.0)
    infos = _drive(env, np.array([0.0, 1.0, 0.0]), 100)
    assert sum(bool(i["collision_vehicle"]) for i in infos) > 10
    series = [reset_info["collision_intensity_vehicle"]] + [
        i["collision_intensity_vehicle"] for i in infos]
    assert count_infractions(series, VEHICLE_COLLISION_RULE) == 1


def test_success_within_two_metres_of_the_goal():
    env = TownEnv({"task": "straight", "pose_index": 1})
    env.reset(seed=0)
    goal_heading = env.town.lanes[env.route.goal.lane].heading_at(env.route.goal.s)
    direction = np.array([np.cos(goal_heading), np.sin(goal_heading)])
    _place(env, env.route.goal_position - 2.5 * direction, goal_heading, 0.0)
    _, _, terminated, _, info = env.step(np.zeros(3))
    assert not info["success"] and not terminated
    _place(env, env.route.goal_position - 1.5 * direction, goal_heading, 0.0)
    _, _, terminated, _, info = env.step(np.zeros(3))
    assert info["success"] and terminated


def test_time_budget_runs_out():
    env = TownEnv({"task": "straight", "pose_index": 0})
    env.reset(seed=0)
    steps, truncated = 0, False
    while not truncated:
        _, _, terminated, truncated, info = env.step(np.array([0.0, 0.0, 1.0]))
        steps += 1
        assert not terminated
    assert steps == int(np.ceil(env.budget_s * 10)) and info["time_left_s"] <= 0


def test_towns_measured_together_measure_what_each_measures_alone():
    """A scoring batch measures its towns together (``measure_towns``): towns of two
    models in traffic, steered into what lines their roads, each get their own hits."""
    towns = [TownEnv({"town": town, "task": "navigation_dynamic", "pose_index": pose})
             for town, pose in (("town1", 2), ("town2", 1), ("town1", 5), ("town2", 4))]
    for k, town in enumerate(towns):
        town.reset(seed=k)
    hits = 0
    for step in range(60):
        for k, town in enumerate(towns):
            town.move(np.array([0.6 if (step + k) % 20 < 10 else -0.6, 0.8, 0.0]))
        together = measure_towns(towns)
        for town, m in zip(towns, together, strict=True):
            assert m == measure_towns([town])[0]
            hits += m.collided
        for town, m in zip(towns, together, strict=True):
            town.settle(m)
    assert hits > 0
