"""Benchmark routes that keep tests short: an untrained policy fails its episodes, and a
failed episode drives its whole time budget (the route at 10 km/h, plus 10 s)."""

from __future__ import annotations

from cirl_trl.envs.planner import Route
from cirl_trl.envs.pose_pairs import POSES_PER_TASK, pose_pair
from cirl_trl.envs.towns import load_town


def shortest_poses(task: str, count: int, town: str = "town1") -> list[int]:
    """The ``count`` pose indices of ``task`` in ``town`` with the shortest routes."""
    model = load_town(town)
    length_m = {p: Route(model, *pose_pair(town, task, p)).length_m
                for p in range(POSES_PER_TASK)}
    return sorted(length_m, key=length_m.get)[:count]


SHORT_STRAIGHT = shortest_poses("straight", 1)[0]
"""52 m in town1: a 29 s budget, against 80 s for pose 0."""
SHORT_DYNAMIC = tuple(shortest_poses("navigation_dynamic", 3))
"""262-306 m in town1, against 522 m for pose 0."""
