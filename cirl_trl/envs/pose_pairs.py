"""The benchmark's fixed (start, goal) pose pairs: 25 per task and town.

A pose is a road lane, named by the nodes it runs between (``"c0r0>c1r0"``: from node
c0r0 towards c1r0), and a longitudinal position on it [m]. The pairs were drawn once with
a fixed seed among random poses, keeping those whose planned route fits the task
(``tasks.Task.accepts``: Straight has no turn, One turn exactly one commanded turn,
Navigation two or more) and length range; they are data now, and the tests check every
one of them. As in CoRL2017, Nav. dynamic uses the Navigation pairs, with traffic.
"""

from __future__ import annotations

from cirl_trl.envs.planner import Pose
from cirl_trl.envs.tasks import get_task
from cirl_trl.envs.towns import load_town

POSES_PER_TASK = 25

_PAIRS: dict[str, dict[str, tuple]] = {
    "town1": {
        "straight": (
            (("c3r0>c2r0", 24.0), ("c1r0>c0r0", 19.0)),
            (("c0r0>c0r1", 31.0), ("c0r1>c0r2", 62.0)),
            (("c1r1>c2r1", 53.0), ("c2r1>c3r1", 31.0)),
            (("c0r2>c1r2", 73.0), ("c2r2>c3r2", 28.0)),
            (("c3r0>c2r0", 36.0), ("c2r0>c1r0", 48.0)),
            (("c0r1>c1r1", 42.0), ("c2r1>c3r1", 15.0)),
            (("c0r0>c1r0", 16.0), ("c1r0>c2r0", 65.0)),
            (("c0r2>c0r1", 41.0), ("c0r1>c0r0", 15.0)),
            (("c0r1>c1r1", 60.0), ("c1r1>c2r1", 12.0)),
            (("c1r0>c2r0", 41.0), ("c2r0>c3r0", 75.0)),
            (("c3r2>c3r1", 31.0), ("c3r1>c3r0", 57.0)),
            (("c1r2>c2r2", 27.0), ("c2r2>c3r2", 12.0)),
            (("c1r2>c0r2", 8.0), ("c1r2>c0r2", 63.0)),
            (("c2r1>c1r1", 13.0), ("c1r1>c0r1", 40.0)),
            (("c1r2>c1r1", 52.0), ("c1r1>c1r0", 51.0)),
            (("c2r2>c1r2", 25.0), ("c1r2>c0r2", 48.0)),
            (("c3r2>c2r2", 74.0), ("c1r2>c0r2", 56.0)),
            (("c3r2>c2r2", 46.0), ("c2r2>c1r2", 32.0)),
            (("c3r0>c3r1", 27.0), ("c3r1>c3r2", 26.0)),
            (("c1r0>c1r1", 63.0), ("c1r1>c1r2", 32.0)),
            (("c0r2>c1r2", 42.0), ("c1r2>c2r2", 15.0)),
            (("c2r0>c1r0", 30.0), ("c1r0>c0r0", 74.0)),
            (("c3r2>c2r2", 10.0), ("c3r2>c2r2", 74.0)),
            (("c0r0>c1r0", 38.0), ("c2r0>c3r0", 15.0)),
            (("c1r0>c2r0", 8.0), ("c1r0>c2r0", 60.0)),
        ),
        "one_turn": (
            (("c1r2>c1r1", 35.0), ("c1r1>c0r1", 42.0)),
            (("c3r0>c3r1", 10.0), ("c3r1>c2r1", 76.0)),
            (("c0r2>c0r1", 61.0), ("c0r1>c1r1", 67.0)),
            (("c0r0>c0r1", 48.0), ("c1r1>c2r1", 59.0)),
            (("c2r1>c2r0", 35.0), ("c1r0>c0r0", 42.0)),
            (("c2r0>c1r0", 67.0), ("c1r0>c1r1", 65.0)),
            (("c1r0>c1r1", 60.0), ("c1r1>c2r1", 71.0)),
            (("c0r1>c1r1", 21.0), ("c2r1>c2r0", 35.0)),
            (("c1r1>c1r0", 54.0), ("c2r0>c3r0", 71.0)),
            (("c1r1>c0r1", 66.0), ("c0r1>c0r0", 54.0)),
            (("c3r0>c3r1", 36.0), ("c2r1>c1r1", 72.0)),
            (("c1r1>c1r2", 50.0), ("c2r2>c3r2", 38.0)),
            (("c1r1>c0r1", 16.0), ("c0r1>c0r2", 64.0)),
            (("c3r2>c3r1", 35.0), ("c2r1>c1r1", 32.0)),
            (("c2r1>c1r1", 20.0), ("c0r1>c0r2", 63.0)),
            (("c1r1>c1r2", 43.0), ("c1r2>c0r2", 69.0)),
            (("c1r1>c1r2", 15.0), ("c1r2>c2r2", 12.0)),
            (("c2r1>c1r1", 21.0), ("c0r1>c0r0", 22.0)),
            (("c0r2>c1r2", 37.0), ("c1r1>c1r0", 16.0)),
            (("c3r0>c2r0", 64.0), ("c1r0>c1r1", 38.0)),
            (("c1r0>c1r1", 35.0), ("c1r1>c0r1", 45.0)),
            (("c1r0>c1r1", 61.0), ("c2r2>c3r2", 14.0)),
            (("c3r1>c2r1", 55.0), ("c2r1>c2r0", 43.0)),
            (("c3r1>c2r1", 66.0), ("c0r1>c0r0", 28.0)),
            (("c2r0>c2r1", 55.0), ("c2r1>c1r1", 73.0)),
        ),
        "navigation": (
            (("c2r1>c3r1", 43.0), ("c0r1>c0r0", 12.0)),
            (("c2r1>c3r1", 73.0), ("c1r0>c0r0", 61.0)),
            (("c3r1>c3r0", 46.0), ("c0r0>c1r0", 53.0)),
            (("c0r0>c1r0", 35.0), ("c1r2>c1r1", 57.0)),
            (("c2r2>c3r2", 72.0), ("c0r0>c0r1", 22.0)),
            (("c3r0>c3r1", 10.0), ("c0r0>c1r0", 47.0)),
            (("c1r2>c2r2", 73.0), ("c1r1>c1r0", 35.0)),
            (("c3r2>c2r2", 34.0), ("c3r1>c3r2", 22.0)),
            (("c1r0>c1r1", 33.0), ("c0r2>c1r2", 66.0)),
            (("c2r2>c1r2", 19.0), ("c3r2>c2r2", 69.0)),
            (("c0r1>c0r0", 40.0), ("c0r1>c1r1", 10.0)),
            (("c1r2>c1r1", 20.0), ("c3r1>c2r1", 25.0)),
            (("c1r0>c2r0", 11.0), ("c2r1>c2r0", 57.0)),
            (("c1r1>c2r1", 37.0), ("c3r1>c2r1", 12.0)),
            (("c3r1>c3r2", 49.0), ("c2r1>c2r0", 33.0)),
            (("c0r0>c1r0", 74.0), ("c1r2>c0r2", 69.0)),
            (("c2r1>c2r0", 64.0), ("c2r2>c3r2", 28.0)),
            (("c3r1>c3r0", 24.0), ("c1r2>c1r1", 20.0)),
            (("c0r2>c1r2", 27.0), ("c2r1>c1r1", 42.0)),
            (("c3r1>c2r1", 26.0), ("c1r2>c2r2", 61.0)),
            (("c1r1>c1r0", 57.0), ("c0r2>c1r2", 9.0)),
            (("c3r2>c2r2", 70.0), ("c2r1>c1r1", 46.0)),
            (("c3r0>c3r1", 9.0), ("c2r0>c2r1", 53.0)),
            (("c3r2>c3r1", 21.0), ("c2r0>c3r0", 34.0)),
            (("c2r0>c3r0", 11.0), ("c2r2>c3r2", 37.0)),
        ),
    },
    "town2": {
        "straight": (
            (("c0r3>c1r3", 45.0), ("c1r3>c2r3", 64.0)),
            (("c1r3>c1r2", 13.0), ("c1r2>c1r1", 23.0)),
            (("c2r0>c2r1", 27.0), ("c2r2>c2r3", 25.0)),
            (("c1r1>c1r2", 15.0), ("c1r2>c1r3", 23.0)),
            (("c2r3>c2r2", 34.0), ("c2r1>c2r0", 32.0)),
            (("c2r2>c1r2", 32.0), ("c1r2>c0r2", 36.0)),
            (("c2r0>c1r0", 14.0), ("c1r0>c0r0", 34.0)),
            (("c0r2>c0r1", 24.0), ("c0r1>c0r0", 33.0)),
            (("c2r2>c2r1", 22.0), ("c2r1>c2r0", 17.0)),
            (("c0r2>c1r2", 37.0), ("c1r2>c2r2", 61.0)),
            (("c1r0>c1r1", 12.0), ("c1r2>c1r3", 39.0)),
            (("c0r0>c0r1", 24.0), ("c0r2>c0r3", 27.0)),
            (("c0r0>c1r0", 39.0), ("c1r0>c2r0", 48.0)),
            (("c1r0>c1r1", 12.0), ("c1r1>c1r2", 10.0)),
            (("c1r2>c1r1", 36.0), ("c1r1>c1r0", 32.0)),
            (("c0r3>c0r2", 11.0), ("c0r2>c0r1", 19.0)),
            (("c2r3>c1r3", 46.0), ("c1r3>c0r3", 23.0)),
            (("c2r0>c2r1", 17.0), ("c2r1>c2r2", 37.0)),
            (("c0r0>c0r1", 33.0), ("c0r1>c0r2", 32.0)),
            (("c0r3>c0r2", 41.0), ("c0r1>c0r0", 18.0)),
            (("c1r3>c1r2", 37.0), ("c1r1>c1r0", 8.0)),
            (("c2r3>c2r2", 12.0), ("c2r2>c2r1", 25.0)),
            (("c2r1>c2r2", 30.0), ("c2r2>c2r3", 34.0)),
            (("c0r1>c0r2", 17.0), ("c0r2>c0r3", 19.0)),
            (("c2r0>c1r0", 10.0), ("c2r0>c1r0", 60.0)),
        ),
        "one_turn": (
            (("c2r3>c1r3", 61.0), ("c1r2>c1r1", 25.0)),
            (("c0r3>c1r3", 16.0), ("c1r3>c1r2", 40.0)),
            (("c0r2>c1r2", 17.0), ("c1r1>c1r0", 11.0)),
            (("c2r2>c2r1", 10.0), ("c2r1>c1r1", 39.0)),
            (("c2r1>c2r2", 31.0), ("c2r2>c1r2", 58.0)),
            (("c2r3>c2r2", 25.0), ("c1r2>c0r2", 33.0)),
            (("c1r2>c1r1", 22.0), ("c1r1>c2r1", 66.0)),
            (("c2r3>c2r2", 9.0), ("c2r2>c1r2", 25.0)),
            (("c1r2>c1r3", 15.0), ("c1r3>c2r3", 57.0)),
            (("c1r1>c1r2", 44.0), ("c1r3>c2r3", 35.0)),
            (("c2r0>c1r0", 44.0), ("c1r1>c1r2", 33.0)),
            (("c0r3>c0r2", 27.0), ("c1r2>c2r2", 44.0)),
            (("c1r0>c1r1", 32.0), ("c1r2>c0r2", 23.0)),
            (("c1r1>c2r1", 43.0), ("c2r2>c2r3", 39.0)),
            (("c2r2>c1r2", 8.0), ("c0r2>c0r1", 19.0)),
            (("c0r3>c1r3", 43.0), ("c1r2>c1r1", 32.0)),
            (("c2r2>c1r2", 30.0), ("c1r2>c1r1", 32.0)),
            (("c1r2>c1r1", 18.0), ("c1r0>c0r0", 20.0)),
            (("c1r1>c1r2", 22.0), ("c1r3>c0r3", 30.0)),
            (("c2r2>c1r2", 59.0), ("c0r2>c0r3", 18.0)),
            (("c0r2>c1r2", 28.0), ("c2r2>c2r3", 18.0)),
            (("c0r1>c0r2", 23.0), ("c1r2>c2r2", 11.0)),
            (("c1r3>c1r2", 15.0), ("c1r1>c2r1", 17.0)),
            (("c1r0>c1r1", 33.0), ("c1r3>c2r3", 11.0)),
            (("c1r2>c0r2", 16.0), ("c0r2>c0r1", 34.0)),
        ),
        "navigation": (
            (("c1r2>c1r3", 22.0), ("c2r3>c1r3", 16.0)),
            (("c1r0>c0r0", 35.0), ("c2r0>c2r1", 8.0)),
            (("c2r0>c2r1", 25.0), ("c2r0>c1r0", 46.0)),
            (("c0r2>c0r1", 18.0), ("c1r1>c2r1", 29.0)),
            (("c2r1>c1r1", 18.0), ("c1r3>c1r2", 31.0)),
            (("c2r2>c2r3", 42.0), ("c1r3>c2r3", 16.0)),
            (("c0r1>c0r0", 9.0), ("c2r1>c2r0", 10.0)),
            (("c2r1>c2r2", 42.0), ("c2r0>c1r0", 13.0)),
            (("c1r1>c1r2", 23.0), ("c1r0>c0r0", 45.0)),
            (("c1r2>c0r2", 15.0), ("c2r2>c2r1", 36.0)),
            (("c2r1>c2r2", 13.0), ("c0r1>c0r0", 26.0)),
            (("c2r1>c2r2", 25.0), ("c0r3>c1r3", 45.0)),
            (("c1r3>c2r3", 25.0), ("c1r1>c1r2", 24.0)),
            (("c1r3>c0r3", 44.0), ("c0r2>c0r3", 24.0)),
            (("c0r2>c0r1", 17.0), ("c2r3>c2r2", 34.0)),
            (("c0r0>c0r1", 12.0), ("c0r3>c0r2", 25.0)),
            (("c1r1>c1r0", 17.0), ("c1r2>c2r2", 45.0)),
            (("c2r2>c2r1", 23.0), ("c1r2>c1r1", 40.0)),
            (("c0r2>c0r1", 26.0), ("c2r2>c2r3", 20.0)),
            (("c0r3>c1r3", 32.0), ("c1r0>c2r0", 22.0)),
            (("c0r2>c0r1", 19.0), ("c1r1>c1r2", 44.0)),
            (("c1r0>c1r1", 19.0), ("c1r1>c1r0", 22.0)),
            (("c2r1>c2r0", 12.0), ("c2r2>c2r3", 42.0)),
            (("c1r1>c2r1", 30.0), ("c1r3>c2r3", 28.0)),
            (("c0r1>c0r0", 18.0), ("c1r3>c0r3", 32.0)),
        ),
    },
}

# The paper's "new path" settings (its Table 3): 25 more Navigation routes per town, drawn
# the same way with another seed, none of them a CoRL2017 pair.
_PATH2_PAIRS: dict[str, tuple] = {
    "town1": (
        (("c0r1>c1r1", 28.0), ("c2r2>c1r2", 23.0)),
        (("c2r0>c3r0", 43.0), ("c2r1>c2r0", 30.0)),
        (("c0r0>c0r1", 30.0), ("c2r0>c3r0", 30.0)),
        (("c3r0>c2r0", 50.0), ("c2r1>c2r0", 49.0)),
        (("c0r1>c0r0", 65.0), ("c1r0>c0r0", 61.0)),
        (("c2r1>c3r1", 52.0), ("c2r0>c1r0", 31.0)),
        (("c1r0>c2r0", 37.0), ("c1r2>c2r2", 37.0)),
        (("c0r2>c1r2", 17.0), ("c3r1>c3r0", 29.0)),
        (("c1r0>c2r0", 48.0), ("c0r0>c1r0", 44.0)),
        (("c3r0>c3r1", 42.0), ("c1r2>c0r2", 51.0)),
        (("c0r1>c0r2", 34.0), ("c3r0>c2r0", 58.0)),
        (("c3r0>c3r1", 8.0), ("c0r0>c0r1", 26.0)),
        (("c1r0>c1r1", 38.0), ("c3r0>c3r1", 48.0)),
        (("c3r0>c3r1", 42.0), ("c0r1>c0r0", 36.0)),
        (("c3r1>c2r1", 75.0), ("c1r1>c2r1", 61.0)),
        (("c1r2>c2r2", 37.0), ("c2r0>c1r0", 42.0)),
        (("c0r1>c0r0", 19.0), ("c1r2>c0r2", 60.0)),
        (("c0r0>c0r1", 28.0), ("c1r2>c2r2", 36.0)),
        (("c1r0>c0r0", 61.0), ("c2r1>c1r1", 57.0)),
        (("c3r2>c2r2", 67.0), ("c2r1>c2r0", 9.0)),
        (("c3r2>c2r2", 63.0), ("c1r0>c1r1", 44.0)),
        (("c1r2>c1r1", 43.0), ("c2r1>c1r1", 47.0)),
        (("c2r2>c1r2", 33.0), ("c1r0>c2r0", 42.0)),
        (("c1r1>c0r1", 75.0), ("c0r1>c1r1", 28.0)),
        (("c0r2>c1r2", 40.0), ("c1r0>c0r0", 52.0)),
    ),
    "town2": (
        (("c2r2>c1r2", 44.0), ("c1r3>c1r2", 35.0)),
        (("c0r1>c0r0", 37.0), ("c1r0>c0r0", 38.0)),
        (("c0r0>c1r0", 30.0), ("c0r2>c1r2", 10.0)),
        (("c1r0>c2r0", 32.0), ("c1r3>c1r2", 30.0)),
        (("c1r3>c2r3", 46.0), ("c1r3>c0r3", 20.0)),
        (("c1r0>c1r1", 5.0), ("c0r3>c1r3", 18.0)),
        (("c1r1>c1r0", 32.0), ("c1r1>c1r2", 21.0)),
        (("c0r3>c1r3", 24.0), ("c1r1>c1r2", 24.0)),
        (("c0r2>c0r3", 12.0), ("c2r2>c2r1", 22.0)),
        (("c0r2>c0r3", 28.0), ("c1r0>c1r1", 25.0)),
        (("c0r3>c1r3", 31.0), ("c0r0>c1r0", 28.0)),
        (("c1r2>c1r1", 28.0), ("c2r1>c1r1", 49.0)),
        (("c2r1>c2r2", 30.0), ("c0r3>c0r2", 32.0)),
        (("c0r2>c1r2", 25.0), ("c2r2>c1r2", 51.0)),
        (("c0r1>c0r0", 23.0), ("c0r2>c0r1", 13.0)),
        (("c0r1>c0r2", 26.0), ("c1r1>c1r2", 45.0)),
        (("c2r1>c2r2", 7.0), ("c0r0>c0r1", 16.0)),
        (("c2r3>c1r3", 66.0), ("c1r0>c1r1", 31.0)),
        (("c1r0>c2r0", 65.0), ("c1r3>c2r3", 40.0)),
        (("c0r1>c0r0", 12.0), ("c0r3>c0r2", 38.0)),
        (("c0r0>c0r1", 17.0), ("c1r1>c1r2", 23.0)),
        (("c1r0>c0r0", 38.0), ("c1r1>c1r0", 29.0)),
        (("c2r1>c2r0", 33.0), ("c1r3>c1r2", 8.0)),
        (("c2r1>c2r0", 32.0), ("c1r0>c2r0", 44.0)),
        (("c1r2>c1r1", 22.0), ("c0r3>c1r3", 27.0)),
    ),
}

POSE_SETS = ("corl2017", "path2")
"""``corl2017``: the benchmark's pairs; ``path2``: the new-path Navigation routes."""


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
    if pose_set == "path2":
        if task != "navigation":
            raise ValueError(f"pose_set='path2' holds Navigation routes only, not {task!r}; "
                             f"valid tasks for it: navigation, navigation_dynamic")
        pairs = _PATH2_PAIRS[town]
    else:
        pairs = _PAIRS[town][task]
    (start_road, start_s), (goal_road, goal_s) = pairs[index]
    return (Pose(town_map.road_lane(start_road), start_s),
            Pose(town_map.road_lane(goal_road), goal_s))
