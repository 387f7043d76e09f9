"""Simulator fuzzing: random and adversarial driving with invariants checked at every step.

Drivers range from uniform random actions to the adversarial: full lock at full throttle
into the sidewalks and buildings, zigzags, stopping in intersections, actions far outside
the action space (the env clips them). The action space has no reverse gear, so reversing
is not among them. At every step the invariants below must hold; any exception is caught
with its traceback and counted, never hidden.
"""

from __future__ import annotations

import traceback
from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np

from cirl_trl.envs.commands import NUM_COMMANDS, Command
from cirl_trl.envs.pose_pairs import POSES_PER_TASK
from cirl_trl.envs.raster import SemanticClass
from cirl_trl.envs.town_env import MAX_SPEED_KMH, TownEnv

DRIVERS = ("random", "full_lock_left", "full_lock_right", "zigzag", "stop_at_intersections",
           "out_of_range", "brake_and_go")
MAX_VIOLATIONS_KEPT = 20


def driver_action(driver: str, rng: np.random.Generator, step: int, command: int
                  ) -> np.ndarray:
    """The (steer, throttle, brake) of ``driver`` at ``step``, given the planner's command."""
    if driver == "random":
        return rng.uniform([-1.0, 0.0, 0.0], [1.0, 1.0, 1.0])
    if driver in ("full_lock_left", "full_lock_right"):
        return np.array([-1.0 if driver == "full_lock_left" else 1.0, 1.0, 0.0])
    if driver == "zigzag":
        return np.array([np.sign(np.sin(step / 4.0)) or 1.0, 1.0, 0.0])
    if driver == "stop_at_intersections":
        at_intersection = command != Command.FOLLOW
        return np.array([0.0, 0.0, 1.0]) if at_intersection else np.array([0.0, 0.6, 0.0])
    if driver == "out_of_range":
        return rng.normal(0.0, 5.0, 3)
    if driver == "brake_and_go":
        go = (step // 10) % 2 == 0
        return np.array([rng.uniform(-1, 1), float(go), float(not go)])
    raise ValueError(f"unknown driver {driver!r}; valid drivers: {', '.join(DRIVERS)}")


def check_step(env: TownEnv, obs: dict, reward: float, info: dict, time_left_before: float,
               dt_s: float) -> list[str]:
    """The invariants one step broke (empty where all hold)."""
    broken = []
    image = obs["image"]
    if image.shape != env.observation_space["image"].shape or image.dtype != np.uint8:
        broken.append(f"image {image.shape} {image.dtype}")
    labels = obs.get("labels")
    if labels is not None and (labels.shape != image.shape[:2] or labels.dtype != np.uint8
                               or int(labels.max()) >= len(SemanticClass)):
        broken.append(f"labels {labels.shape} {labels.dtype} max {int(labels.max())}, for an "
                      f"image {image.shape[:2]} and {len(SemanticClass)} classes")
    speed = float(obs["speed"][0])
    if not (np.isfinite(speed) and 0.0 <= speed <= MAX_SPEED_KMH + 1e-3):
        broken.append(f"speed {speed} km/h outside [0, {MAX_SPEED_KMH}]")
    if not 0 <= obs["command"] < NUM_COMMANDS:
        broken.append(f"command {obs['command']}")
    if not np.isfinite(reward):
        broken.append(f"reward {reward}")
    for key, value in info.items():
        if not np.isfinite(float(value)):
            broken.append(f"info {key}={value}")
    for key in ("offroad_fraction", "opposite_lane_fraction"):
        if not 0.0 <= float(info[key]) <= 1.0:
            broken.append(f"{key}={info[key]} outside [0, 1]")
    if float(info["distance_to_goal_m"]) < 0 or float(info["distance_driven_m"]) < 0:
        broken.append("a negative distance")
    if abs((time_left_before - float(info["time_left_s"])) - dt_s) > 1e-3:
        broken.append(f"time budget went from {time_left_before} to {info['time_left_s']} s")
    town = env.town
    inside = np.all((env.ego.position >= town.bounds_min) & (env.ego.position <= town.bounds_max))
    if not inside:
        broken.append(f"the car left the map at {env.ego.position.tolist()}")
    agents = np.vstack([env.traffic.vehicle_boxes()[:, :2], env.traffic.pedestrian_dots()[:, :2]])
    if len(agents) and not np.all((agents >= town.bounds_min) & (agents <= town.bounds_max)):
        broken.append("a traffic agent left the map")
    return broken


def fuzz(steps: int, seed: int, towns: Sequence[str], tasks: Sequence[str],
         weathers: Sequence[str], max_episode_steps: int = 600) -> dict[str, Any]:
    """Drive ``steps`` env steps over episodes cycling through towns x tasks x weathers and
    the drivers; the counts, the episode endings and every invariant broken. An episode
    stops after ``max_episode_steps`` (ending ``step_cap``) so that many settings are met."""
    rng = np.random.default_rng(seed)
    combos = [(town, task, weather) for town in towns for task in tasks for weather in weathers]
    order = rng.permutation(len(combos))
    counts: dict[str, Counter] = {k: Counter() for k in ("town", "task", "weather", "driver",
                                                         "labels", "ending")}
    violations: list[dict[str, Any]] = []
    violation_count = exceptions = done_steps = episode = 0
    while done_steps < steps:
        town, task, weather = combos[order[episode % len(combos)]]
        driver = DRIVERS[(episode // len(combos) + episode) % len(DRIVERS)]
        pose = None if rng.random() < 0.5 else int(rng.integers(POSES_PER_TASK))
        # half the episodes also observe the semantic labels (the perception stage's input)
        labels = bool(rng.random() < 0.5)
        where = {"town": town, "task": task, "weather": weather, "driver": driver,
                 "labels": labels, "pose_index": pose, "episode": episode}
        try:
            env = TownEnv({"town": town, "task": task, "weather": weather, "pose_index": pose,
                           "labels": labels,
                           "terminate_on_collision": bool(rng.random() < 0.5)})
            obs, info = env.reset(seed=int(rng.integers(2**31)))
            dt_s = 1.0 / env.config["policy_frequency"]
            time_left = env.budget_s
            for step in range(min(steps - done_steps, max_episode_steps)):
                action = driver_action(driver, rng, step, int(obs["command"]))
                obs, reward, terminated, truncated, info = env.step(action)
                done_steps += 1
                broken = check_step(env, obs, reward, info, time_left, dt_s)
                time_left = float(info["time_left_s"])
                if time_left < -1e-6 and not (terminated or truncated):
                    broken.append(f"the episode went on past its time budget ({time_left} s)")
                if broken:
                    violation_count += len(broken)
                    if len(violations) < MAX_VIOLATIONS_KEPT:
                        violations.append({**where, "step": step, "broken": broken})
                if terminated or truncated:
                    ending = ("success" if info["success"] else "collision" if terminated
                              else "time_budget")
                    counts["ending"][ending] += 1
                    break
            else:
                counts["ending"]["step_cap"] += 1
        except Exception:  # the point of fuzzing: record whatever the simulator throws
            exceptions += 1
            if len(violations) < MAX_VIOLATIONS_KEPT:
                violations.append({**where, "exception": traceback.format_exc()})
        for key in ("town", "task", "weather", "driver"):
            counts[key][where[key]] += 1
        counts["labels"]["on" if labels else "off"] += 1
        episode += 1
    return {"steps": done_steps, "episodes": episode, "exceptions": exceptions,
            "violations": violation_count, "examples": violations,
            "counts": {k: dict(sorted(v.items())) for k, v in counts.items()}}


def merge_fuzz(parts: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """One report of several ``fuzz`` runs."""
    counts: dict[str, Counter] = {}
    for part in parts:
        for key, values in part["counts"].items():
            counts.setdefault(key, Counter()).update(values)
    return {"steps": sum(p["steps"] for p in parts), "episodes": sum(p["episodes"] for p in parts),
            "exceptions": sum(p["exceptions"] for p in parts),
            "violations": sum(p["violations"] for p in parts),
            "examples": [e for p in parts for e in p["examples"]][:MAX_VIOLATIONS_KEPT],
            "counts": {k: dict(sorted(v.items())) for k, v in counts.items()}}
