"""The route planner: shortest path by length on the lane graph, and the commands it issues.

As CARLA's topological planner, it gives Follow on roads and, within
``command_distance_m`` before an intersection (and while crossing it), the turn the route
takes there: Straight, TurnLeft or TurnRight.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

from cirl_trl.envs.commands import Command
from cirl_trl.envs.towns import Town

COMMAND_DISTANCE_M = 20.0
"""How far before an intersection the planner announces the turn [m]."""


@dataclass(frozen=True)
class Pose:
    """A place on a lane: the lane number and the longitudinal position along it [m]."""

    lane: int
    s: float


class NoRouteError(ValueError):
    """The goal cannot be reached from the start along the lane graph."""


def shortest_lanes(town: Town, start_lane: int, goal_lane: int) -> list[int]:
    """The lanes from ``start_lane`` to ``goal_lane`` (both included), shortest by length.

    The cost of a path is the length of the lanes fully driven between the two, so a goal
    behind the start on the same lane is reached around a block.
    """
    parent: dict[int, int] = {}
    heap = [(0.0, nxt, start_lane) for nxt in town.successors[start_lane]]
    heapq.heapify(heap)
    while heap:
        d, lane, via = heapq.heappop(heap)
        if lane in parent:
            continue
        parent[lane] = via
        if lane == goal_lane:
            path = [lane]
            while len(path) == 1 or path[-1] != start_lane:
                path.append(parent[path[-1]])
            return path[::-1]
        for nxt in town.successors[lane]:
            if nxt not in parent:
                heapq.heappush(heap, (d + town.lane_length[lane], nxt, lane))
    raise NoRouteError(f"no route from lane {start_lane} to lane {goal_lane} in {town.name}")


class Route:
    """A planned route from a start pose to a goal pose, and where the car is along it."""

    def __init__(self, town: Town, start: Pose, goal: Pose) -> None:
        self.town = town
        self.goal = goal
        if start.lane == goal.lane and start.s <= goal.s:
            lanes = [start.lane]
        else:
            lanes = shortest_lanes(town, start.lane, goal.lane)
        self.lanes = lanes
        lengths = town.lane_length[lanes]
        # remaining_after[k]: route length from the start of lane k+1 to the goal
        tail = np.concatenate([np.cumsum(lengths[::-1])[::-1][1:], [0.0]])
        tail = tail - (lengths[-1] - goal.s) if len(lanes) > 1 else tail
        self._remaining_after = tail
        self.length_m = self.remaining_m(0, start.s)
        self.goal_position = town.pose_on_lane(goal.lane, goal.s)[0]

    def remaining_m(self, k: int, s: float) -> float:
        """Route length left [m] from position ``s`` on the route's ``k``-th lane."""
        if k == len(self.lanes) - 1:
            return max(self.goal.s - s, 0.0)
        return float(self.town.lane_length[self.lanes[k]] - s + self._remaining_after[k])

    def turn_count(self) -> int:
        """How many 90-degree turns (at intersections or corners) the route takes."""
        return sum(abs(self.town.lane_turn[lane]) > 0.5 for lane in self.lanes)

    def commands(self) -> list[Command]:
        """The non-Follow commands the route will issue, in order."""
        cmds = (self.town.lane_command[lane] for lane in self.lanes)
        return [c for c in cmds if c != Command.FOLLOW]

    def command_at(self, k: int, s: float, command_distance_m: float = COMMAND_DISTANCE_M
                   ) -> Command:
        """The command issued at position ``s`` on the route's ``k``-th lane."""
        town = self.town
        lane = self.lanes[k]
        if town.is_connector[lane]:
            return town.lane_command[lane]
        if k + 1 < len(self.lanes) and town.lane_length[lane] - s <= command_distance_m:
            return town.lane_command[self.lanes[k + 1]]
        return Command.FOLLOW


def random_pose(town: Town, rng: np.random.Generator, margin_m: float = 5.0) -> Pose:
    """A random pose on a road lane (not inside an intersection)."""
    roads = np.flatnonzero(~town.is_connector)
    lane = int(rng.choice(roads))
    length = town.lane_length[lane]
    return Pose(lane, float(rng.uniform(margin_m, length - margin_m)))
