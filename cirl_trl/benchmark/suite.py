"""The CoRL2017 suite on TownBench: conditions x tasks, each cell every weather x 25 poses.

``evaluate`` scores a policy on any part of it and returns the results in the layout of
``results.json``: ``{condition: {task: {"success_rate", "episodes", "km_per_infraction",
"route_completion", "driving_score", ...}}}``. Its conditions (CoRL2017's four and the
paper's extra settings) are defined in ``envs.conditions``, and its episodes are driven by
``evaluation.episodes``.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from tensordict.nn import TensorDictModuleBase
from torchrl.envs import Transform

from cirl_trl.envs.conditions import ALL_CONDITIONS
from cirl_trl.envs.pose_pairs import POSES_PER_TASK
from cirl_trl.envs.tasks import TASK_NAMES
from cirl_trl.envs.weathers import WEATHERS
from cirl_trl.evaluation.episodes import EPISODE_MEANS, JOB_BATCHES, run_episodes
from cirl_trl.evaluation.infractions import INFRACTION_KINDS, corl2017_infractions

logger = logging.getLogger(__name__)


def _check(names: Sequence[str], valid: Sequence[str], what: str) -> None:
    bad = [n for n in names if n not in valid]
    if bad:
        raise ValueError(f"unknown {what} {bad}; valid {what}s: {', '.join(valid)}")


def suite_episodes(conditions: Sequence[str], tasks: Sequence[str],
                   poses: int = POSES_PER_TASK, weathers: Sequence[str] | None = None,
                   weathers_per_condition: int | None = None
                   ) -> list[tuple[str, str, dict[str, Any]]]:
    """The suite's episodes in cell order: ``(condition, task, env overrides)`` each.

    A condition skips the tasks it has no routes for (the new paths are Navigation only).
    ``weathers`` replaces every condition's weather set (say, one weather for a quick look);
    ``weathers_per_condition`` keeps the first that many of each condition's own set.
    """
    _check(conditions, tuple(ALL_CONDITIONS), "condition")
    _check(tasks, TASK_NAMES, "task")
    if isinstance(poses, bool) or not isinstance(poses, int) or not 1 <= poses <= POSES_PER_TASK:
        raise ValueError(f"poses={poses!r} must be an integer in [1, {POSES_PER_TASK}]")
    if weathers is not None:
        _check(weathers, tuple(WEATHERS.values()), "weather")
    if weathers_per_condition is not None and (
            isinstance(weathers_per_condition, bool) or not isinstance(weathers_per_condition, int)
            or weathers_per_condition < 1):
        raise ValueError(f"weathers_per_condition={weathers_per_condition!r} must be null or "
                         f"an integer >= 1")
    episodes = []
    for name in conditions:
        condition = ALL_CONDITIONS[name]
        cell_tasks = [t for t in tasks if t in condition.tasks]
        if not cell_tasks:
            raise ValueError(f"condition {name!r} has routes only for tasks "
                             f"{list(condition.tasks)}, not {list(tasks)}")
        cell_weathers = condition.weathers if weathers is None else tuple(weathers)
        for task in cell_tasks:
            for weather in cell_weathers[:weathers_per_condition]:
                episodes.extend(
                    (name, task, {"town": condition.town, "weather": weather, "task": task,
                                  "pose_set": condition.pose_set, "pose_index": p})
                    for p in range(poses))
    return episodes


def evaluate(policy: TensorDictModuleBase, config: Mapping[str, Any],
             conditions: Sequence[str], tasks: Sequence[str], poses: int = POSES_PER_TASK,
             transforms: Sequence[Transform] = (), expert: bool = False, nocrash: bool = False,
             workers: int = 2, envs_per_worker: int = 25, seed: int = 0,
             progress: bool = True, weathers: Sequence[str] | None = None,
             journal: str | Path | None = None, identity: Mapping[str, Any] | None = None,
             weathers_per_condition: int | None = None, full_budget: bool = False,
             job_batches: int = JOB_BATCHES) -> dict[str, dict[str, dict[str, Any]]]:
    """Success rates and infractions of ``policy`` per condition and task.

    With ``nocrash``, an episode with any collision is a failure (``success_rate``); the
    CoRL2017 rate and the NoCrash rate are both kept (``corl2017_success_rate``,
    ``nocrash_success_rate``). ``km_per_infraction`` is the distance driven in the cell
    over the number of infractions of each kind, ``null`` where there were none (CoRL2017's:
    collisions only in Nav. dynamic). ``route_completion``, ``average_speed_kmh`` and
    ``driving_score`` are means over the cell's episodes (the driving score counts
    collisions in every task, as the CARLA Leaderboard does).
    ``journal``, ``identity`` and ``job_batches``: see ``run_episodes`` (a stopped
    scoring goes on);
    ``weathers`` and ``weathers_per_condition``: see ``suite_episodes``. Unless
    ``full_budget``, a failed episode ends once its goal is out of reach
    (``out_of_reach_episodes`` counts them): the same success rates, and the distance and
    infractions of what it drove until then.
    """
    cells = suite_episodes(conditions, tasks, poses, weathers, weathers_per_condition)
    logger.info("scoring %d episodes (conditions %s, tasks %s, %d pose pairs): workers=%d, "
                "seed=%d, journal %s", len(cells), ", ".join(conditions), ", ".join(tasks),
                poses, workers, seed, journal)
    outcomes = run_episodes(policy, config, [e for _, _, e in cells], transforms,
                            envs_per_worker, workers, expert, seed, progress, journal,
                            identity, full_budget, job_batches)
    results: dict[str, dict[str, dict[str, Any]]] = {}
    for (condition, task, episode), outcome in zip(cells, outcomes, strict=True):
        cell = results.setdefault(condition, {}).setdefault(task, {
            "episodes": 0, "corl2017_successes": 0, "nocrash_successes": 0,
            "distance_km": 0.0, "steps": 0, "out_of_reach_episodes": 0,
            **dict.fromkeys(EPISODE_MEANS, 0.0),
            "infractions": dict.fromkeys(INFRACTION_KINDS, 0),
            "by_weather": {}})
        collided = outcome["collided"]
        weather = cell["by_weather"].setdefault(episode["weather"],
                                                {"episodes": 0, "successes": 0})
        success = outcome["success"] and not (nocrash and collided)
        cell["episodes"] += 1
        cell["corl2017_successes"] += outcome["success"]
        cell["nocrash_successes"] += outcome["success"] and not collided
        cell["distance_km"] += outcome["distance_km"]
        cell["steps"] += outcome["steps"]
        cell["out_of_reach_episodes"] += outcome["out_of_reach"]
        for key in EPISODE_MEANS:
            cell[key] += outcome[key]  # a sum until every episode is in
        weather["episodes"] += 1
        weather["successes"] += success
        for kind, count in corl2017_infractions(outcome, task).items():
            cell["infractions"][kind] += count
    for cells_of_condition in results.values():
        for cell in cells_of_condition.values():
            n = cell["episodes"]
            cell["corl2017_success_rate"] = cell["corl2017_successes"] / n
            cell["nocrash_success_rate"] = cell["nocrash_successes"] / n
            for key in EPISODE_MEANS:
                cell[key] /= n
            cell["success_rate"] = cell["nocrash_success_rate" if nocrash
                                        else "corl2017_success_rate"]
            cell["km_per_infraction"] = {
                kind: (cell["distance_km"] / count if count else None)
                for kind, count in cell["infractions"].items()}
            for weather in cell["by_weather"].values():
                weather["success_rate"] = weather["successes"] / weather["episodes"]
    for condition, cells_of_condition in results.items():
        for task, cell in cells_of_condition.items():
            logger.info("%s / %s: success rate %.3f over %d episodes, route completion %.3f",
                        condition, task, cell["success_rate"], cell["episodes"],
                        cell["route_completion"])
    return results
