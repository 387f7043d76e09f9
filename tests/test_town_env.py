"""The town env as gymnasium and torchrl see it: spaces and specs, bad input, determinism."""

from __future__ import annotations

import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch
from _conf import option
from _routes import SHORT_STRAIGHT
from gymnasium.utils.env_checker import check_env
from hydra.utils import instantiate
from omegaconf import OmegaConf
from torchrl.envs.utils import check_env_specs, step_mdp

from cirl_trl.envs import ENV_ID, register_envs
from cirl_trl.envs.tasks import TASK_NAMES
from cirl_trl.envs.torchrl_env import TownBatchEnv, is_town
from cirl_trl.envs.town_env import INFO_KEYS, TownEnv, reach_m
from cirl_trl.envs.towns import TOWN_NAMES
from cirl_trl.envs.weathers import WEATHERS
from cirl_trl.expert.autopilot import Autopilot

# the forward camera on fewer cases: it draws the same towns and tasks
CAMERA_CASES = [(town, task, "top_down") for town in TOWN_NAMES for task in TASK_NAMES] + [
    ("town1", "navigation_dynamic", "forward"), ("town2", "straight", "forward")]


@pytest.mark.parametrize(("town", "task", "camera"), CAMERA_CASES)
def test_gymnasium_check_env(town, task, camera):
    env = gym.make(ENV_ID, config={"town": town, "task": task,
                                   "camera": {"kind": camera}}).unwrapped
    check_env(env, skip_render_check=True)


@pytest.mark.parametrize(("town", "task", "camera"), CAMERA_CASES)
def test_torchrl_check_env_specs_through_the_hydra_config(town, task, camera):
    cfg = option("env/town")
    cfg.base_env.config.town, cfg.base_env.config.task = town, task
    cfg.base_env.config.camera.kind = camera
    crop = (64, 96) if camera == "top_down" else (88, 200)  # forward: the whole image
    cfg.transforms.crop.height, cfg.transforms.crop.width = crop
    cfg.base_env.num_envs = 2
    env = instantiate(cfg)
    env.set_seed(0)
    check_env_specs(env)
    rollout = env.rollout(5, break_when_any_done=False)
    assert rollout.batch_size == (2, 5)
    assert rollout["next", "image"].shape[-3:] == (3, *crop)  # cropped, channel first
    assert rollout["next", "command_onehot"].sum(-1).eq(1).all()
    for term in ("steer", "speed", "offroad", "opposite_lane", "collision"):
        assert ("next", "reward_terms", term) in rollout.keys(True)


@pytest.mark.slow
def test_importing_the_package_registers_the_env():
    # a fresh interpreter: in this one the tests' own imports have registered it already
    code = ("import gymnasium, cirl_trl; env = gymnasium.make('cirl_trl/Town-v0'); "
            "env.reset(seed=0); print(env.unwrapped.config['town'])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120)
    assert out.stdout.split()[-1] == "town1"


def test_registration_is_idempotent():
    register_envs()
    register_envs()
    assert ENV_ID in gym.registry


TOWN_TARGET = {"base_env": {"_target_": "cirl_trl.envs.torchrl_env.TownBatchEnv"}}


@pytest.mark.parametrize("env_cfg, town", [
    ("env/town", True),                     # conf/env/town.yaml, as the config checks see it
    ("env/gymnasium", False),
    (TOWN_TARGET, True),                    # the batch env named directly
    ({"base_env": {"_target_": "torchrl.envs.GymEnv", "env_name": "Pendulum-v1"}}, False),
    ({"base_env": {}}, False),              # no target: nothing says it is a town
    (None, False),                          # a recipe without an env (fuzz_env, ...)
])
def test_is_town_tells_town_configs_from_the_others(env_cfg, town):
    if isinstance(env_cfg, str):
        loaded = option(env_cfg)
        assert is_town(loaded) is town
        env_cfg = OmegaConf.to_container(loaded)  # plain, as the RL stage's workers see it
    assert is_town(env_cfg) is town


def test_observation_and_info():
    env = TownEnv({"task": "one_turn", "pose_index": 4})
    obs, info = env.reset(seed=1)
    assert obs["image"].dtype == np.uint8 and obs["image"].shape == (80, 96, 3)
    assert obs["speed"].shape == (1,) and obs["speed"][0] == 0.0
    assert obs["command"] in range(4)
    assert set(info) == set(INFO_KEYS)
    assert info["time_left_s"] == pytest.approx(env.budget_s)
    # CoRL2017's budget: the route at 10 km/h plus 10 s
    assert env.budget_s == pytest.approx(env.route.length_m / 1000 / 10 * 3600 + 10)
    assert info["distance_to_goal_m"] == pytest.approx(env.route.length_m)
    _, reward, _, _, info = env.step(np.array([0.0, 1.0, 0.0]))
    assert info["speed_kmh"] > 0 and info["time_left_s"] < env.budget_s
    assert reward == pytest.approx(env.route.length_m - info["distance_to_goal_m"], abs=1e-4)


def test_same_seed_same_trajectory():
    def run(seed):
        env = TownEnv({"task": "navigation_dynamic", "terminate_on_collision": False})
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        images, infos = [obs["image"]], []
        for _ in range(60):
            obs, _, _, _, info = env.step(rng.uniform([-1, 0, 0], [1, 1, 1]))
            images.append(obs["image"])
            infos.append(info)
        return np.stack(images), infos, env.ego.position.copy()

    a, b, c = run(7), run(7), run(8)
    assert np.array_equal(a[0], b[0]) and a[1] == b[1] and np.array_equal(a[2], b[2])
    assert not np.array_equal(a[0], c[0])


@pytest.mark.parametrize(("config", "bad"), [
    ({"town": "Town01"}, "Town01"),
    ({"weather": "Foggy"}, "Foggy"),
    ({"task": "parking"}, "parking"),
    ({"pose_index": 25}, "25"),
    ({"pose_index": -1}, "-1"),
    ({"camera": {"height_px": 4}}, "height_px=4"),
    ({"camera": {"width_px": 2000}}, "width_px=2000"),
    ({"camera": {"height_px": 64.5}}, "height_px=64.5"),
    ({"camera": {"lens": 3}}, "lens"),
    ({"colour": "red"}, "colour"),
    ({"simulation_frequency": 15}, "simulation_frequency=15"),
])
def test_bad_config_raises_before_simulating(config, bad):
    with pytest.raises(ValueError, match=bad.replace(".", r"\.")) as err:
        TownEnv(config)
    assert "valid" in str(err.value) or "must" in str(err.value) or "cannot" in str(err.value)


def test_unknown_names_list_the_valid_ones():
    with pytest.raises(ValueError, match="town1, town2"):
        TownEnv({"town": "town9"})
    with pytest.raises(ValueError, match=", ".join(list(WEATHERS.values())[:3])):
        TownEnv({"weather": "Snow"})


def test_bad_action_is_refused():
    env = TownEnv({"task": "straight", "pose_index": 0})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="3 finite numbers"):
        env.step(np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match="3 finite numbers"):
        env.step(np.array([0.0, 1.0]))


def test_towns_stepped_as_a_batch_move_as_each_town_alone():
    """A ``TownBatchEnv`` moves the traffic of all its towns in one batched step
    (``TrafficBatch``); Nav. dynamic towns of both models, steered into their traffic,
    drive, collide and end exactly as each town stepped alone, and an ended town stands
    still while the others go on."""
    variations = [{"town": town, "weather": weather, "pose_index": pose}
                  for town, weather, pose in (("town1", "ClearNoon", 2), ("town2", "ClearNoon", 1),
                                              ("town1", "HardRainNoon", 5),
                                              ("town2", "WetNoon", 4), ("town1", "ClearNoon", 7),
                                              ("town2", "ClearNoon", 9))]
    config = {"task": "navigation_dynamic", "labels": True}
    batch = TownBatchEnv(config, num_envs=len(variations), variations=variations)
    batch.set_seed(11)
    alone = [TownEnv({**config, **v}) for v in variations]
    last = [town.reset(seed=11 + k) for k, town in enumerate(alone)]  # (obs, info) each
    td = batch.reset()
    ended = np.zeros(len(alone), dtype=bool)
    collisions = 0
    for step in range(150):
        actions = np.array([[0.5 if (step + k) % 16 < 8 else -0.5, 0.7, 0.0]
                            for k in range(len(alone))], dtype=np.float32)
        td.set("action", torch.from_numpy(actions))
        out = batch.step(td)
        seen = out["next"]
        for k, town in enumerate(alone):
            if not ended[k]:
                obs, _, terminated, truncated, info = town.step(actions[k])
                last[k], ended[k] = (obs, info), terminated or truncated
            obs, info = last[k]
            mine = batch.towns[k]
            assert np.array_equal(mine.traffic.vehicle_boxes(), town.traffic.vehicle_boxes())
            assert np.array_equal(mine.traffic.pedestrian_dots(), town.traffic.pedestrian_dots())
            assert np.array_equal(mine.traffic.vehicle_speeds_ms(),
                                  town.traffic.vehicle_speeds_ms())
            assert np.array_equal(mine.ego.position, town.ego.position)
            assert bool(seen["done"][k]) == ended[k]
            for key in ("image", "labels"):
                assert np.array_equal(seen[key][k].numpy(), obs[key]), key
            for key in ("collision_vehicle", "collision_pedestrian", "collision_static",
                        "distance_to_goal_m"):
                assert seen[key][k].item() == info[key], key
        collisions += int(seen["collision_vehicle"].sum() + seen["collision_pedestrian"].sum())
        td = step_mdp(out)
    assert collisions > 0 and ended.any() and not ended.all()


def test_reach_is_what_a_car_at_full_throttle_drives():
    """The farthest a car can get (what ends a hopeless episode) is no bound on paper but
    the distance the car itself covers at full throttle: from standstill, and from a speed
    it reaches on the way."""
    env = TownEnv({"task": "straight", "pose_index": 0})
    env.reset(seed=0)
    driven_m, speeds = [0.0], [0.0]
    for _ in range(300):
        before = env.ego.position.copy()
        env.move(np.array([0.0, 1.0, 0.0]))  # no settle: nothing stops it
        driven_m.append(driven_m[-1] + float(np.linalg.norm(env.ego.position - before)))
        speeds.append(env.ego.speed)
    for steps in (1, 10, 60, 300):
        assert reach_m(0.0, steps, env.dt, env.substeps) == pytest.approx(driven_m[steps],
                                                                          abs=1e-6)
    # from the speed of step 20 on: what it drove next, and no more
    assert reach_m(speeds[20], 100, env.dt, env.substeps) == pytest.approx(
        driven_m[120] - driven_m[20], abs=1e-6)
    assert reach_m(speeds[20] * 0.99, 100, env.dt, env.substeps) >= driven_m[120] - driven_m[20]
    # no car passes the top speed: the reach of a car faster than any is at that speed
    top = reach_m(1e3, 10, env.dt, env.substeps) / 10 / env.dt
    assert max(speeds) < top < max(speeds) + 1e-3


def test_an_episode_ends_once_its_goal_is_out_of_reach_and_no_success_is_lost():
    """A car that waits and then drives at full throttle succeeds up to some wait, the
    longest on the budget's last step. Ending out-of-reach episodes keeps every such success
    on its step, and ends the longer waits before their budget."""
    def drive(wait_steps: int, end_out_of_reach: bool) -> tuple[bool, int]:
        env = TownEnv({"task": "straight", "pose_index": SHORT_STRAIGHT,
                       "terminate_on_collision": False, "end_out_of_reach": end_out_of_reach})
        env.reset(seed=0)
        pilot = Autopilot(env)
        for step in range(1, 10_000):
            action = ([0.0, 0.0, 1.0] if step <= wait_steps else [pilot.steer(), 1.0, 0.0])
            _, terminated, truncated = env.advance(np.array(action))
            if terminated or truncated:
                assert terminated == env._success
                return env._success, step

    _, fastest = drive(0, end_out_of_reach=False)
    env = TownEnv({"task": "straight", "pose_index": SHORT_STRAIGHT})
    env.reset(seed=0)
    budget_steps = math.ceil(env.budget_s * env.config["policy_frequency"])  # its last step
    # about the longest wait that still makes it (the goal's 2 m take a step or two more)
    edge = budget_steps - fastest
    full = {w: drive(w, False) for w in range(edge - 1, edge + 6)}
    early = {w: drive(w, True) for w in full}
    longest = max(w for w, (success, _) in full.items() if success)
    assert full[longest] == (True, budget_steps) and longest < edge + 4
    for w in full:
        if full[w][0]:
            assert early[w] == full[w]
        else:
            assert not early[w][0] and early[w][1] <= full[w][1] == budget_steps
    assert early[edge + 5][1] < budget_steps
