"""The benchmark's fixed (start, goal) pose pairs: 25 per task and town.

A pose is a road lane, named by the nodes it runs between (``"c0r0>c1r0"``: from node
c0r0 towards c1r0), and a longitudinal position on it [m]. The pairs are drawn among random
poses (whole metres, 5 m clear of the lane's ends), keeping those whose planned route fits
the task (``tasks.Task.accepts``: Straight has no turn, One turn exactly one commanded turn,
Navigation two or more) and length range. They are data, one file per town in
``pose_pairs_data/`` beside this module, written by ``recipes/draw_pose_pairs.py`` (the
file says how it was drawn), and the tests check every one of them. As in CoRL2017,
Nav. dynamic uses the Navigation pairs, with traffic.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any

import numpy as np

from cirl_trl.envs.planner import NoRouteError, Pose, Route, random_pose
from cirl_trl.envs.tasks import TASK_NAMES, get_task
from cirl_trl.envs.towns import Town, load_town

POSES_PER_TASK = 25
POSE_SETS = ("corl2017", "path2")
"""``corl2017``: the benchmark's pairs; ``path2``: the paper's "new path" Navigation routes
(its Table 3), drawn the same way with another seed, none of them a CoRL2017 pair."""
PAIRS_DIR = Path(__file__).with_name("pose_pairs_data")
"""``<town>.json``: a town's pairs of every task and pose set."""
DRAWN_TASKS = {"corl2017": tuple(t for t in TASK_NAMES if not get_task(t).dynamic),
               "path2": ("navigation",)}
"""The tasks each pose set holds pairs of (Nav. dynamic drives the Navigation pairs)."""

RoadPose = tuple[str, float]
"""A pose as data: the road lane ``"A>B"`` and the position along it [m]."""
PosePair = tuple[RoadPose, RoadPose]


@functools.cache
def _pairs_of(town: str) -> dict:
    path = PAIRS_DIR / f"{town}.json"
    if not path.is_file():
        raise ValueError(f"{town!r} has no pose pairs ({path} is missing); draw them with "
                         f"python recipes/draw_pose_pairs.py town={town}")
    return json.loads(path.read_text())


def pose_pair(town: str, task: str, index: int, pose_set: str = "corl2017"
              ) -> tuple[Pose, Pose]:
    """The ``index``-th (start, goal) pair of ``task`` in ``town`` from ``pose_set``."""
    task = "navigation" if get_task(task).dynamic else task
    town_map = load_town(town)
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < POSES_PER_TASK:
        raise ValueError(f"pose_index={index!r} is out of range; valid: integers 0 to "
                         f"{POSES_PER_TASK - 1}, or None for a random route")
    if pose_set not in POSE_SETS:
        raise ValueError(f"unknown pose_set {pose_set!r}; valid pose sets: {', '.join(POSE_SETS)}")
    if task not in DRAWN_TASKS[pose_set]:
        raise ValueError(f"pose_set={pose_set!r} holds Navigation routes only, not {task!r}; "
                         f"valid tasks for it: navigation, navigation_dynamic")
    (start_road, start_s), (goal_road, goal_s) = _pairs_of(town)[pose_set][task][index]
    return (Pose(town_map.road_lane(start_road), start_s),
            Pose(town_map.road_lane(goal_road), goal_s))


def _road_pose(town: Town, pose: Pose) -> RoadPose:
    return town.lane_keys[pose.lane][0].removesuffix(":0"), pose.s


def draw_pairs(town_name: str, task: str, seed: int, count: int = POSES_PER_TASK,
               exclude: frozenset[PosePair] = frozenset()) -> list[PosePair]:
    """``count`` distinct pairs of ``task``'s routes in ``town_name``, none in ``exclude``,
    drawn from ``seed``: random poses at whole metres, kept where the task accepts the route."""
    town, kind = load_town(town_name), get_task(task)
    rng = np.random.default_rng(seed)
    pairs: list[PosePair] = []
    for _ in range(10_000 * count):
        start, goal = (random_pose(town, rng) for _ in range(2))
        start, goal = Pose(start.lane, float(round(start.s))), Pose(goal.lane, float(round(goal.s)))
        try:
            route = Route(town, start, goal)
        except NoRouteError:
            continue
        pair = (_road_pose(town, start), _road_pose(town, goal))
        if kind.accepts(route) and pair not in exclude and pair not in pairs:
            pairs.append(pair)
            if len(pairs) == count:
                return pairs
    raise ValueError(f"only {len(pairs)} of {count} {task} routes found in {town_name}: its "
                     f"roads are too short or too few for the task's {kind.min_length_m:.0f}-"
                     f"{kind.max_length_m:.0f} m")


def draw_town_pairs(town_name: str, seed: int, path2_seed: int) -> dict[str, dict]:
    """Every pose set's pairs of ``town_name``: CoRL2017's tasks from ``seed``, the new-path
    Navigation routes from ``path2_seed`` (none of them a CoRL2017 Navigation pair)."""
    corl = {task: draw_pairs(town_name, task, seed + k)
            for k, task in enumerate(DRAWN_TASKS["corl2017"])}
    path2 = draw_pairs(town_name, "navigation", path2_seed,
                       exclude=frozenset(corl["navigation"]))
    return {"corl2017": corl, "path2": {"navigation": path2}}


def pairs_text(header: dict[str, Any], pairs: dict[str, dict]) -> str:
    """The JSON of a town's pairs file: ``header`` (town, how it was drawn, its seeds), then
    ``pairs`` one a line, so that a diff reads pair by pair."""
    lines = ["{", *(f"  {json.dumps(k)}: {json.dumps(v)}," for k, v in header.items())]
    for k, pose_set in enumerate(POSE_SETS):
        lines.append(f'  "{pose_set}": {{')
        tasks = list(pairs[pose_set].items())
        for j, (task, task_pairs) in enumerate(tasks):
            lines.append(f'    "{task}": [')
            lines += [f"      {json.dumps(p)}" + ("," if i + 1 < len(task_pairs) else "")
                      for i, p in enumerate(task_pairs)]
            lines.append("    ]" + ("," if j + 1 < len(tasks) else ""))
        lines.append("  }" + ("," if k + 1 < len(POSE_SETS) else ""))
    return "\n".join([*lines, "}"]) + "\n"
