"""The privileged autopilot on the real town env: it holds the lane centre through turns."""

from __future__ import annotations

import numpy as np
import pytest

from cirl_trl.envs.town_env import TownEnv
from cirl_trl.expert.autopilot import Autopilot


def _turn_offsets(town: str, poses: range) -> tuple[dict[str, list[float]], int]:
    """Lateral offsets [m] from the lane centre in every turning connector, by turn side,
    and the steps with any part of the car off the road there."""
    offsets: dict[str, list[float]] = {"right": [], "left": []}
    offroad = 0
    for pose in poses:
        env = TownEnv({"town": town, "task": "one_turn", "pose_index": pose})
        env.reset(seed=pose)
        autopilot = Autopilot(env)
        done = False
        while not done:
            lane_id = env.route.lanes[env.route_index]
            turn = env.town.lane_turn[lane_id]
            _, _, terminated, truncated, info = env.step(autopilot.act())
            done = terminated or truncated
            if abs(turn) > 0.5 and env.town.is_connector[lane_id]:
                _, lateral = env.town.lanes[lane_id].local_coordinates(env.ego.position)
                offsets["right" if turn > 0 else "left"].append(float(lateral))
                offroad += info["offroad_fraction"] > 0
        assert info["success"], f"{town} one_turn pose {pose} failed"
    return offsets, offroad


@pytest.mark.parametrize("town", ["town1", "town2"])
def test_turns_follow_the_lane_centre_without_touching_the_sidewalk(town):
    # counting the slip angle as a heading error had the car run ~1 m inside right turns
    # (0.7 m inside left ones), with 5 % of its footprint on the sidewalk
    offsets, offroad = _turn_offsets(town, range(0, 25, 3))
    assert offsets["right"] and offsets["left"], "the poses must hold both kinds of turn"
    for side, values in offsets.items():
        assert np.abs(values).max() < 0.4, f"{side} turns: {np.abs(values).max():.2f} m off"
    assert offroad == 0


def _car_meets_the_ego_at_a_junction() -> tuple[TownEnv, Autopilot]:
    """Straight pose pair 5 of town1 (straight through a 4-way junction), its single car
    put 28 m before the junction at 7 m/s with the slot of a left turn across the ego's
    move, when the ego (at cruise speed) is 21 m before it."""
    env = TownEnv({"town": "town1", "task": "straight", "pose_index": 5, "vehicles": 1,
                   "pedestrians": 0})
    env.reset(seed=0)
    town, traffic = env.town, env.traffic
    autopilot = Autopilot(env)
    while town.lane_length[env.lane] - env.lane_s > 21.0:
        env.step(autopilot.act())
    ego_connector = env.route.lanes[env.route_index + 1]
    heading = town.pose_on_lane(env.lane, 0.0)[1]
    connector = next(
        c for c, node in enumerate(town.lane_node)
        if node == town.lane_node[ego_connector] and town.lane_turn[c] < -0.5
        and traffic._conflict[ego_connector, c]
        and abs(np.cos(town.pose_on_lane(town.predecessors[c][0], 0.0)[1] - heading)) < 0.1)
    lane = town.predecessors[connector][0]
    traffic._lane[0], traffic._s[0], traffic._v[0] = lane, town.lane_length[lane] - 28.0, 7.0
    traffic._next[0], traffic._next2[0] = connector, town.successors[connector][0]
    traffic._refresh_car(0)
    traffic._ask_if_first(lane)
    traffic._grant_slots()
    traffic.batch.update_vehicle_poses()
    assert traffic._held[0] == connector, "the car must hold the slot of its turn"
    return env, autopilot


def test_a_car_with_the_slot_of_a_crossing_move_goes_first():
    # entering first (the car was still 28 m out), the ego stopped in the car's turn and
    # the car in front of it, each waiting for the other until the time ran out
    env, autopilot = _car_meets_the_ego_at_a_junction()
    collided = False
    for _ in range(300):
        _, _, terminated, truncated, info = env.step(autopilot.act())
        collided |= info["collision_vehicle"]
        if terminated or truncated:
            break
    assert info["success"], "the ego and the car wait for each other in the junction"
    assert not collided
