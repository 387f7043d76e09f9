"""The CoRL2017 suite on TownBench: conditions x tasks, each cell every weather x 25 poses.

``evaluate`` scores a policy on any part of it and returns the results in the layout of
``results.json``: ``{condition: {task: {"success_rate", "episodes", ...}}}``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from tensordict.nn import TensorDictModuleBase
from torchrl.envs import Transform

from cirl_trl.benchmark.episodes import COLLISION_KEYS, run_episodes
from cirl_trl.envs.pose_pairs import POSES_PER_TASK
from cirl_trl.envs.tasks import TASK_NAMES
from cirl_trl.envs.weathers import TEST_WEATHERS, TRAIN_WEATHERS, WEATHERS

CONDITIONS: dict[str, tuple[str, tuple[str, ...]]] = {
    "training": ("town1", TRAIN_WEATHERS),
    "new_town": ("town2", TRAIN_WEATHERS),
    "new_weather": ("town1", TEST_WEATHERS),
    "new_town_weather": ("town2", TEST_WEATHERS),
}


def _check(names: Sequence[str], valid: Sequence[str], what: str) -> None:
    bad = [n for n in names if n not in valid]
    if bad:
        raise ValueError(f"unknown {what} {bad}; valid {what}s: {', '.join(valid)}")


def evaluate(policy: TensorDictModuleBase, config: Mapping[str, Any],
             conditions: Sequence[str], tasks: Sequence[str], poses: int = POSES_PER_TASK,
             transforms: Sequence[Transform] = (), expert: bool = False, nocrash: bool = False,
             workers: int = 2, envs_per_worker: int = 50, seed: int = 0,
             progress: bool = True, weathers: Sequence[str] | None = None
             ) -> dict[str, dict[str, dict[str, Any]]]:
    """Success rates of ``policy`` per condition and task (with ``nocrash``, an episode
    with any collision is a failure).

    Episodes run ``workers x envs_per_worker`` at a time, in the order of the cells, so
    the default of 50 per worker drives a whole cell (up to 100 episodes) at once.
    ``weathers`` replaces every condition's weather set (say, one weather for a quick look).
    """
    _check(conditions, tuple(CONDITIONS), "condition")
    _check(tasks, TASK_NAMES, "task")
    if not 1 <= poses <= POSES_PER_TASK:
        raise ValueError(f"poses={poses} must be in [1, {POSES_PER_TASK}]")
    if weathers is not None:
        _check(weathers, tuple(WEATHERS.values()), "weather")
    cells = [(c, t, {"town": CONDITIONS[c][0], "weather": w, "task": t, "pose_index": p})
             for c in conditions for t in tasks
             for w in (CONDITIONS[c][1] if weathers is None else weathers)
             for p in range(poses)]
    outcomes = run_episodes(policy, config, [e for _, _, e in cells], transforms,
                            envs_per_worker, workers, expert, seed, progress)
    results: dict[str, dict[str, dict[str, Any]]] = {}
    for (condition, task, _), outcome in zip(cells, outcomes, strict=True):
        cell = results.setdefault(condition, {}).setdefault(
            task, {"episodes": 0, "successes": 0, "successes_without_collision": 0,
                   "collision_episodes": 0, "distance_km": 0.0})
        collided = any(outcome[k] for k in COLLISION_KEYS)
        cell["episodes"] += 1
        cell["successes"] += outcome["success"] and not (nocrash and collided)
        cell["successes_without_collision"] += outcome["success"] and not collided
        cell["collision_episodes"] += collided
        cell["distance_km"] += outcome["distance_km"]
    for cells_of_condition in results.values():
        for cell in cells_of_condition.values():
            cell["success_rate"] = cell["successes"] / cell["episodes"]
            cell["nocrash_success_rate"] = cell["successes_without_collision"] / cell["episodes"]
    return results


def results_table(results: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> str:
    """A markdown table of success rates in percent: conditions as rows, tasks as columns."""
    tasks = [t for t in TASK_NAMES if any(t in r for r in results.values())]
    lines = ["| condition | " + " | ".join(tasks) + " |", "|---|" + "---:|" * len(tasks)]
    for condition, cells in results.items():
        row = [f"{100 * cells[t]['success_rate']:.0f}" if t in cells else "" for t in tasks]
        lines.append(f"| {condition} | " + " | ".join(row) + " |")
    return "\n".join(lines)
