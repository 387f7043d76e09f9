"""Episode videos of a policy on suite routes: camera view and overview, with the command."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import Transform

from cirl_trl.envs.conditions import ALL_CONDITIONS
from cirl_trl.envs.overview import GIF_MAX_FRAME_S, render_frame, write_gif
from cirl_trl.envs.town_env import POLICY_HZ
from cirl_trl.evaluation.episodes import drive_episodes, make_episode_env
from cirl_trl.processes import worker_context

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


def record_batch(policy: TensorDictModuleBase, config: Mapping[str, Any],
                 jobs: Sequence[tuple[Mapping[str, Any], str | Path]],
                 transforms: Sequence[Transform] = (), expert: bool = False, seed: int = 0,
                 frame_every: int = 2) -> list[dict[str, Any]]:
    """Drive the episodes of ``jobs`` (``(episode, path)`` each) together in this process,
    one town each, the ``k``-th seeded ``seed + k`` as the suite seeds a batch, and write
    each as a GIF at its path. Returns each one's ``success``, ``steps`` and video path."""
    if not 1 <= frame_every <= MAX_FRAME_EVERY:
        raise ValueError(f"frame_every={frame_every} must be in [1, {MAX_FRAME_EVERY}] (a GIF "
                         f"frame lasts at most {GIF_MAX_FRAME_S} s)")
    env = make_episode_env(config, [episode for episode, _ in jobs], transforms, expert)
    towns = (env.base_env if hasattr(env, "base_env") else env).towns
    env.set_seed(seed)
    frames: list[list[Any]] = [[] for _ in towns]

    def record(step: int, moved: torch.Tensor) -> None:
        if step % frame_every == 0:
            for k in moved.nonzero().flatten().tolist():
                frames[k].append(render_frame(towns[k]))

    try:
        outcomes = drive_episodes(env, policy, on_step=record)
    finally:
        env.close()
    recorded = []
    for (_, path), town, shown, outcome in zip(jobs, towns, frames, outcomes, strict=True):
        shown.append(render_frame(town))  # its last moment: an ended town stands still
        write_gif(shown, path, fps=POLICY_HZ / frame_every)  # played at driving speed
        recorded.append({"success": outcome["success"], "steps": outcome["steps"],
                         "video": str(path)})
    return recorded


def _one_thread() -> None:
    torch.set_num_threads(1)  # one process per core


def record_episodes(policy: TensorDictModuleBase, config: Mapping[str, Any],
                    jobs: Sequence[tuple[Mapping[str, Any], str | Path]],
                    transforms: Sequence[Transform] = (), expert: bool = False, seed: int = 0,
                    frame_every: int = 2, workers: int = 2) -> list[dict[str, Any]]:
    """``record_batch`` of ``jobs`` split over ``workers`` processes, episode ``i`` seeded
    ``seed + i`` whatever the split (so the videos do not depend on ``workers``); results
    in order."""
    if workers < 1:
        raise ValueError(f"workers={workers} must be >= 1")
    if not jobs:
        return []
    size = math.ceil(len(jobs) / workers)
    batches = [(list(jobs[start:start + size]), seed + start)
               for start in range(0, len(jobs), size)]
    if len(batches) == 1:
        return record_batch(policy, config, jobs, transforms, expert, seed, frame_every)
    with ProcessPoolExecutor(len(batches), worker_context(), _one_thread) as pool:
        done = pool.map(record_batch, *zip(*[
            (policy, config, batch, transforms, expert, first, frame_every)
            for batch, first in batches], strict=True))
        return [r for recorded in done for r in recorded]


__all__ = ["record_batch", "record_episodes", "video_episodes"]
