"""The CoRL2017 tasks and what makes a route belong to each.

The benchmark's 25 (start, goal) pose pairs per task and town live in ``pose_pairs.py``;
training draws random routes that satisfy the same rule.
"""

from __future__ import annotations

from dataclasses import dataclass

from cirl_trl.envs.commands import Command
from cirl_trl.envs.planner import Route


@dataclass(frozen=True)
class Task:
    """A CoRL2017 task: the kind of route, its length range [m] and its traffic."""

    name: str
    min_length_m: float
    max_length_m: float
    dynamic: bool

    def accepts(self, route: Route) -> bool:
        """Whether ``route`` is a route of this task."""
        if not self.min_length_m <= route.length_m <= self.max_length_m:
            return False
        turns = route.turn_count()
        if self.name == "straight":
            return turns == 0
        if self.name == "one_turn":
            # exactly one turn, and it is an intersection turn the planner commands
            turn_cmds = [c for c in route.commands()
                         if c in (Command.TURN_LEFT, Command.TURN_RIGHT)]
            return turns == 1 and len(turn_cmds) == 1
        return turns >= 2


TASKS: dict[str, Task] = {
    "straight": Task("straight", 50.0, 200.0, dynamic=False),
    "one_turn": Task("one_turn", 80.0, 260.0, dynamic=False),
    "navigation": Task("navigation", 250.0, 650.0, dynamic=False),
    "navigation_dynamic": Task("navigation_dynamic", 250.0, 650.0, dynamic=True),
}
TASK_NAMES = tuple(TASKS)

# CoRL2017's traffic of Nav. dynamic, per town: (vehicles, pedestrians)
DYNAMIC_TRAFFIC = {"town1": (20, 50), "town2": (15, 50)}


def get_task(name: str) -> Task:
    """The task called ``name``, with a clear error listing the valid ones."""
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; valid tasks: {', '.join(TASK_NAMES)}")
    return TASKS[name]
