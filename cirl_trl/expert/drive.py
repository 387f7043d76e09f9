"""Drive one episode with the autopilot or random controls, and record it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from tqdm import tqdm

from cirl_trl.envs.overview import write_gif
from cirl_trl.envs.town_env import TownEnv
from cirl_trl.expert.autopilot import Autopilot

DRIVERS = ("autopilot", "random")


def drive_episode(config: dict, driver: str = "autopilot", seed: int = 0,
                  max_steps: int = 2000, frame_every: int = 2,
                  video_path: str | Path | None = None) -> dict[str, Any]:
    """Drive an episode of ``TownEnv(config)``; write its video if ``video_path`` is given.

    Returns a summary: steps, success, distance driven [m], time [s], collisions and
    steps with off-road or opposite-lane overlap.
    """
    if driver not in DRIVERS:
        raise ValueError(f"unknown driver {driver!r}; valid drivers: {', '.join(DRIVERS)}")
    if max_steps < 1 or frame_every < 1:
        raise ValueError(f"max_steps={max_steps} and frame_every={frame_every} must be >= 1")
    env = TownEnv(config, render_mode="rgb_array" if video_path else None)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    act = Autopilot(env).act if driver == "autopilot" else env.action_space.sample
    frames = [env.render()] if video_path else []
    totals = {"collisions": 0, "offroad_steps": 0, "opposite_lane_steps": 0}
    driven_m, step, info = 0.0, 0, {}
    for step in tqdm(range(1, max_steps + 1), desc=f"driving ({driver})", unit="step"):
        _, _, terminated, truncated, info = env.step(act())
        driven_m += float(info["distance_driven_m"])
        totals["collisions"] += int(info["collision_vehicle"] or info["collision_pedestrian"]
                                    or info["collision_static"])
        totals["offroad_steps"] += int(info["offroad_fraction"] > 0)
        totals["opposite_lane_steps"] += int(info["opposite_lane_fraction"] > 0)
        if video_path and step % frame_every == 0:
            frames.append(env.render())
        if terminated or truncated:
            break
    summary = {"task": env.task.name, "town": env.config["town"],
               "weather": env.config["weather"], "driver": driver, "steps": step,
               "success": bool(info["success"]), "route_m": round(env.route.length_m, 1),
               "driven_m": round(driven_m, 1), "time_s": round(env.time_s, 1),
               "budget_s": round(env.budget_s, 1), **totals}
    if video_path:
        summary["video"] = str(write_gif(frames, video_path,
                                         fps=env.metadata["render_fps"] / frame_every))
    env.close()
    return summary


__all__ = ["DRIVERS", "drive_episode"]
