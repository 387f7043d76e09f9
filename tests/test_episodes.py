"""Whole episodes: the commands the car sees, random training routes, the collision switch,
and the world being drivable by the privileged autopilot."""

from __future__ import annotations

import numpy as np
import pytest

from cirl_trl.envs.commands import Command
from cirl_trl.envs.tasks import TASK_NAMES, get_task
from cirl_trl.envs.town_env import TownEnv
from cirl_trl.envs.weathers import TEST_WEATHERS, TEST_WEATHERS2, TRAIN_WEATHERS, Weather
from cirl_trl.expert import Autopilot


def _drive_autopilot(env: TownEnv, max_steps: int = 3000) -> tuple[list[int], list[float], dict]:
    autopilot = Autopilot(env)
    commands, to_turn = [], []
    info: dict = {}
    for _ in range(max_steps):
        obs, _, terminated, truncated, info = env.step(autopilot.act())
        commands.append(obs["command"])
        to_turn.append(autopilot._turn_ahead_m())
        if terminated or truncated:
            break
    return commands, to_turn, info


@pytest.mark.parametrize("town", ["town1", "town2"])
def test_one_turn_episode_sees_its_turn_command_before_the_junction(town):
    env = TownEnv({"town": town, "task": "one_turn", "pose_index": 7})
    env.reset(seed=0)
    expected = [c for c in env.route.commands() if c != Command.STRAIGHT]
    commands, to_turn, info = _drive_autopilot(env)
    assert info["success"]
    turns = [c for c in commands if c in (Command.TURN_LEFT, Command.TURN_RIGHT)]
    assert set(turns) == set(expected) and len(expected) == 1
    first = commands.index(int(expected[0]))
    # announced within the command distance before the turn, not earlier
    assert 0.0 < to_turn[first] <= 20.0 + 1.0
    assert set(commands[:first]) <= {Command.FOLLOW, Command.STRAIGHT}


@pytest.mark.parametrize("task", TASK_NAMES)
def test_random_training_routes_fit_their_task(task):
    env = TownEnv({"task": task})
    for seed in range(5):
        env.reset(seed=seed)
        assert get_task(task).accepts(env.route)


def test_collision_switch():
    def hit(terminate: bool) -> tuple[bool, bool]:
        env = TownEnv({"task": "straight", "pose_index": 5, "terminate_on_collision": terminate})
        env.reset(seed=0)
        for _ in range(300):
            _, _, terminated, _, info = env.step(np.array([1.0, 0.8, 0.0]))
            if info["collision_static"]:
                return terminated, True
        return False, False

    assert hit(True) == (True, True)
    assert hit(False) == (False, True)


@pytest.mark.parametrize("town", ["town1", "town2"])
@pytest.mark.parametrize("task", ["straight", "one_turn", "navigation"])
def test_autopilot_completes_benchmark_routes(town, task):
    for pose_index in (0, 13):
        env = TownEnv({"town": town, "task": task, "pose_index": pose_index,
                       "terminate_on_collision": False})
        env.reset(seed=0)
        _, _, info = _drive_autopilot(env)
        assert info["success"], (town, task, pose_index, info)


def test_test_weathers_look_unlike_training_weathers_on_the_real_camera():
    env = TownEnv({"task": "navigation_dynamic", "pose_index": 2})
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.array([0.0, 0.4, 0.0]))
    clear = env.camera.render(env.raster, env.ego.position, env.ego.heading,
                              env.traffic.vehicle_boxes(), env.traffic.pedestrian_dots())

    def look(name: str) -> np.ndarray:
        return Weather.from_name(name, env.camera.shape).apply(clear, 0).astype(float)

    for test in TEST_WEATHERS + TEST_WEATHERS2:
        for train in TRAIN_WEATHERS:
            assert np.abs(look(test) - look(train)).mean() > 10.0, (test, train)
