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
