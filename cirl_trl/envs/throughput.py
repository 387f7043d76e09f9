"""Throughput of the TownBench world, against highway-env's stock intersection.

Four figures, each in environment steps per second of wall time on one core, with random
actions and resets counted (episodes restart as they end):
(a) highway-env's ``intersection-v0`` with continuous actions, 10 Hz policy and
    simulation, and a grayscale camera of the same size as ours;
(b) the empty town (no traffic);
(c) ``navigation_dynamic`` with 20 vehicles and 50 pedestrians;
(d) (c) through torchrl's ``Collector`` with a random policy, on a ``TownBatchEnv``;
(c') (c) with the forward camera;
and two in camera frames per second: each camera alone rendering the colour image of
Nav. dynamic scenes (the car driving its lane from each benchmark start, in traffic).

(a), (c) and (c') take turns over a few rounds, so that the ratios to (a) compare figures
measured moments apart: this shared machine's speed drifts by a third within minutes.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator

import gymnasium as gym
import numpy as np
import torch
from torchrl.collectors import Collector
from torchrl.envs.utils import RandomPolicy

from cirl_trl.envs.pose_pairs import POSES_PER_TASK
from cirl_trl.envs.torchrl_env import TownBatchEnv
from cirl_trl.envs.town_env import TownEnv, make_camera


def _random_drive(env: gym.Env, steps: int, seed: int) -> Iterator[bool]:
    """``env`` reset and seeded now, and its ``steps`` random actions drawn, so that a
    timed drive counts the env's steps and not gymnasium's ``Box.sample`` (7 % of a lone
    forward-camera step); then, as iterated, those steps, resetting as its episodes end,
    each yielding whether it ended one (the env already reset then)."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(steps)]

    def drive() -> Iterator[bool]:
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
            yield terminated or truncated

    return drive()


def _steps_per_s(env: gym.Env, steps: int, seed: int) -> float:
    drive = _random_drive(env, steps, seed)  # the first reset not timed
    start = time.perf_counter()
    for _ in drive:
        pass
    return steps / (time.perf_counter() - start)


def dynamic_town(camera: dict) -> dict:
    """The config of (c) and (c'): Nav. dynamic's traffic, seen through ``camera``; a
    collision does not end the episode."""
    return {"task": "navigation_dynamic", "camera": camera, "terminate_on_collision": False}


def stock_intersection(height_px: int, width_px: int, steps: int, seed: int) -> float:
    """(a): highway-env ``intersection-v0``, continuous actions, 10 Hz, grayscale camera."""
    import highway_env  # noqa: F401  (registers highway-env's envs)

    env = gym.make("intersection-v0", config={
        "action": {"type": "ContinuousAction"},
        "observation": {"type": "GrayscaleObservation", "observation_shape": (width_px, height_px),
                        "stack_size": 1, "weights": [0.2989, 0.5870, 0.1140]},
        "policy_frequency": 10,
        "simulation_frequency": 10,
        "offscreen_rendering": True,
    })
    try:
        return _steps_per_s(env, steps, seed)
    finally:
        env.close()


def town(config: dict, steps: int, seed: int) -> float:
    """(b) or (c): ``TownEnv(config)`` stepped directly."""
    return _steps_per_s(TownEnv(config), steps, seed)


def town_collector(config: dict, num_envs: int, frames: int, seed: int) -> float:
    """(d): ``TownBatchEnv(config, num_envs)`` through torchrl's ``Collector``."""
    env = TownBatchEnv(config, num_envs=num_envs)
    env.set_seed(seed)
    batch = num_envs * 100
    collector = Collector(env, RandomPolicy(env.action_spec), frames_per_batch=batch,
                          total_frames=-1)
    try:
        batches = iter(collector)
        next(batches)  # warm-up: the first batch pays for allocations
        done, start = 0, time.perf_counter()
        while done < frames:
            done += next(batches).numel()
        return done / (time.perf_counter() - start)
    finally:
        collector.shutdown()


def camera_frames_per_s(camera: dict, frames: int, seed: int,
                        steps_per_route: int = 40) -> float:
    """Frames/s of ``camera`` alone, timed on the views of Nav. dynamic drives: from each
    benchmark start the car holds its lane for ``steps_per_route`` steps in traffic."""
    env = TownEnv({"task": "navigation_dynamic", "camera": camera,
                   "terminate_on_collision": False})
    timed = make_camera(env.config["camera"])  # not the env's: it has seen the pose already
    elapsed, done = 0.0, 0
    while done < frames:
        env.reset(seed=seed, options={"pose_index": (done // steps_per_route) % POSES_PER_TASK})
        for _ in range(min(steps_per_route, frames - done)):
            env.step(np.array([0.0, 0.3, 0.0]))
            args = (env.raster, env.ego.position, env.ego.heading, *env._agents)
            start = time.perf_counter()
            timed.render(*args)
            elapsed += time.perf_counter() - start
            done += 1
    return frames / elapsed


def pin_to_one_core() -> int | None:
    """Run this process (and torch) on one core; the core number, or None if not possible."""
    torch.set_num_threads(1)
    if not hasattr(os, "sched_setaffinity"):
        return None
    core = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {core})
    return core


def still_fraction(config: dict, steps: int, seed: int) -> float:
    """The share of random-action steps of ``TownEnv(config)`` after which the car stands
    where it stood: random throttle and brake keep it standing most of the time."""
    env = TownEnv(config)
    still, before = 0, None
    for ended in _random_drive(env, steps, seed):
        pose = (env.ego.position.tobytes(), env.ego.heading)
        still += pose == before
        before = None if ended else pose
    return still / steps


RATIO_FIGURES = ("stock_intersection", "navigation_dynamic", "navigation_dynamic_forward")
"""The figures measured in alternating rounds: (a) and the two compared with it."""


def measure_all(height_px: int, width_px: int, stock_steps: int, town_steps: int,
                collector_frames: int, num_envs: int, camera_frames: int, seed: int,
                rounds: int = 1, progress: Callable[[str], None] = print
                ) -> tuple[dict[str, float], dict[str, list[float]]]:
    """All figures, keyed ``stock_intersection``, ``empty_town``, ``navigation_dynamic``,
    ``navigation_dynamic_collector``, ``navigation_dynamic_forward`` (steps/s) and
    ``camera_top_down``, ``camera_forward`` (frames/s; the forward camera at its default
    size); and each of ``RATIO_FIGURES`` in every one of ``rounds`` alternating rounds
    (``stock_steps`` and ``town_steps`` split over them), its figure the rounds' median."""
    camera = {"height_px": height_px, "width_px": width_px}
    forward = {"kind": "forward"}
    empty = {"task": "navigation", "camera": camera, "terminate_on_collision": False}
    dynamic = dynamic_town(camera)
    stock_round, town_round = -(-stock_steps // rounds), -(-town_steps // rounds)
    runs: dict[str, Callable[[], float]] = {
        "stock_intersection": lambda: stock_intersection(height_px, width_px, stock_round,
                                                         seed),
        "empty_town": lambda: town(empty, town_steps, seed),
        "navigation_dynamic": lambda: town(dynamic, town_round, seed),
        "navigation_dynamic_collector": lambda: town_collector(dynamic, num_envs,
                                                               collector_frames, seed),
        "navigation_dynamic_forward": lambda: town(dynamic_town(forward), town_round, seed),
        "camera_top_down": lambda: camera_frames_per_s(camera, camera_frames, seed),
        "camera_forward": lambda: camera_frames_per_s(forward, camera_frames, seed),
    }
    per_round: dict[str, list[float]] = {name: [] for name in RATIO_FIGURES}
    for k in range(rounds):
        for name in RATIO_FIGURES:
            progress(f"measuring {name} (round {k + 1} of {rounds}) ...")
            per_round[name].append(float(np.round(runs[name](), 1)))
    results = {name: float(np.median(values)) for name, values in per_round.items()}
    for name, run in runs.items():
        if name not in results:
            progress(f"measuring {name} ...")
            results[name] = float(np.round(run(), 1))
    return {name: results[name] for name in runs}, per_round
