"""Episode videos of a policy on suite routes: camera view and overview, with the command."""

from __future__ import annotations

import multiprocessing
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import Transform
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from cirl_trl.envs.conditions import ALL_CONDITIONS
from cirl_trl.envs.overview import GIF_MAX_FRAME_S, render_frame, write_gif
from cirl_trl.envs.town_env import POLICY_HZ
from cirl_trl.evaluation.episodes import episode_steps, make_episode_env

MAX_FRAME_EVERY = int(GIF_MAX_FRAME_S * POLICY_HZ)
"""The most steps one video frame can stand for: a GIF frame lasts at most 655.35 s."""


def video_episodes(conditions: Sequence[str], tasks: Sequence[str], per_condition: int
                   ) -> list[tuple[str, dict[str, Any]]]:
    """``per_condition`` suite episodes of each condition: the hardest tasks first, the
    condition's first weather, pose pairs 0, 1, ..."""
    chosen = []
    for name in conditions:
        condition = ALL_CONDITIONS[name]
        cell_tasks = [t for t in reversed(tasks) if t in condition.tasks]
        for k in range(per_condition):
            task = cell_tasks[k % len(cell_tasks)]
            chosen.append((name, {"town": condition.town, "weather": condition.weathers[0],
                                  "task": task, "pose_set": condition.pose_set,
                                  "pose_index": k // len(cell_tasks)}))
    return chosen


def record_episode(policy: TensorDictModuleBase, config: Mapping[str, Any],
                   episode: Mapping[str, Any], path: str | Path,
                   transforms: Sequence[Transform] = (), expert: bool = False, seed: int = 0,
                   frame_every: int = 2) -> dict[str, Any]:
    """Drive ``episode`` once in this process and write it as a GIF at ``path``.

    Returns the episode's ``success``, ``steps`` and the video's path.
    """
    if not 1 <= frame_every <= MAX_FRAME_EVERY:
        raise ValueError(f"frame_every={frame_every} must be in [1, {MAX_FRAME_EVERY}] (a GIF "
                         f"frame lasts at most {GIF_MAX_FRAME_S} s)")
    env = make_episode_env(config, [episode], transforms, expert)
    town = (env.base_env if hasattr(env, "base_env") else env).towns[0]
    env.set_seed(seed)
    td = env.reset()
    frames = [render_frame(town)]
    max_steps = episode_steps(td)
    success, steps = False, 0
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for steps in range(1, max_steps + 1):
            td = env.step(policy(td))
            if steps % frame_every == 0:
                frames.append(render_frame(town))
            if td.get(("next", "done")).all():
                success = bool(td.get(("next", "success")).all())
                break
            td = step_mdp(td)
    env.close()
    frames.append(render_frame(town))
    write_gif(frames, path, fps=POLICY_HZ / frame_every)  # played at driving speed
    return {"success": success, "steps": steps, "video": str(path)}


def _one_thread() -> None:
    torch.set_num_threads(1)  # one process per core


def record_episodes(policy: TensorDictModuleBase, config: Mapping[str, Any],
                    jobs: Sequence[tuple[Mapping[str, Any], str | Path]],
                    transforms: Sequence[Transform] = (), expert: bool = False, seed: int = 0,
                    frame_every: int = 2, workers: int = 2) -> list[dict[str, Any]]:
    """``record_episode`` for each ``(episode, path)`` of ``jobs``, over ``workers``
    processes (one episode each at a time: a video drives a single town); results in order."""
    if workers < 1:
        raise ValueError(f"workers={workers} must be >= 1")
    args = [(policy, config, episode, path, transforms, expert, seed, frame_every)
            for episode, path in jobs]
    if workers == 1 or len(jobs) <= 1:
        return [record_episode(*a) for a in args]
    with ProcessPoolExecutor(min(workers, len(jobs)), multiprocessing.get_context("spawn"),
                             _one_thread) as pool:
        return list(pool.map(record_episode, *zip(*args, strict=True)))


__all__ = ["record_episode", "record_episodes", "video_episodes"]
