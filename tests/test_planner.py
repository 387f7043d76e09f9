"""The route planner and the pose pairs: every pair routable, its commands matching its turns."""

from __future__ import annotations

import hashlib
import itertools
import json

import numpy as np
import pytest

from cirl_trl.envs.commands import Command
from cirl_trl.envs.planner import Pose, Route, shortest_lanes
from cirl_trl.envs.pose_pairs import (
    PAIRS_DIR,
    POSE_SETS,
    POSES_PER_TASK,
    draw_town_pairs,
    pairs_text,
    pose_pair,
)
from cirl_trl.envs.tasks import TASK_NAMES, get_task
from cirl_trl.envs.towns import TOWN_NAMES, load_town


def _connected(town, lanes):
    return all(b in town.successors[a] for a, b in itertools.pairwise(lanes))


@pytest.mark.parametrize("town_name", TOWN_NAMES)
@pytest.mark.parametrize("task_name", TASK_NAMES)
def test_every_pose_pair_is_routable_and_fits_its_task(town_name, task_name):
    town = load_town(town_name)
    task = get_task(task_name)
    seen = set()
    for index in range(POSES_PER_TASK):
        start, goal = pose_pair(town_name, task_name, index)
        route = Route(town, start, goal)
        assert route.lanes[0] == start.lane and route.lanes[-1] == goal.lane
        assert _connected(town, route.lanes)
        assert task.accepts(route), (index, route.length_m, route.turn_count())
        turns = [town.lane_turn[lane] for lane in route.lanes if abs(town.lane_turn[lane]) > 0.5]
        commands = route.commands()
        if task_name == "straight":
            assert turns == [] and set(commands) <= {Command.STRAIGHT}
        elif task_name == "one_turn":
            assert len(turns) == 1
            expected = Command.TURN_RIGHT if turns[0] > 0 else Command.TURN_LEFT
            assert [c for c in commands if c != Command.STRAIGHT] == [expected]
        else:
            assert len(turns) >= 2
        # every commanded turn of the route is a turn the route takes, in its direction
        for lane in route.lanes:
            cmd = town.lane_command[lane]
            if cmd == Command.TURN_RIGHT:
                assert town.lane_turn[lane] > 0.5
            if cmd == Command.TURN_LEFT:
                assert town.lane_turn[lane] < -0.5
        seen.add((start, goal))
    assert len(seen) == POSES_PER_TASK


def test_shortest_path_is_shortest_by_length():
    town = load_town("town1")
    rng = np.random.default_rng(0)
    roads = np.flatnonzero(~town.is_connector)
    for _ in range(30):
        a, b = (int(x) for x in rng.choice(roads, 2, replace=False))
        best = shortest_lanes(town, a, b)
        cost = town.lane_length[best[1:-1]].sum()
        # exhaustive check over simple paths up to the same number of lanes plus two
        frontier = [[a]]
        for _ in range(len(best) + 1):
            nxt = []
            for path in frontier:
                for lane in town.successors[path[-1]]:
                    if lane == b:
                        assert town.lane_length[path[1:]].sum() >= cost - 1e-9
                    elif lane not in path:
                        nxt.append([*path, lane])
            frontier = nxt


def test_goal_behind_start_on_the_same_lane_goes_round_the_block():
    town = load_town("town1")
    lane = town.road_lane("c0r0>c1r0")
    route = Route(town, Pose(lane, 60.0), Pose(lane, 20.0))
    assert route.lanes[0] == lane == route.lanes[-1] and len(route.lanes) > 3
    assert route.length_m > town.lane_length[lane]
    ahead = Route(town, Pose(lane, 20.0), Pose(lane, 60.0))
    assert ahead.lanes == [lane] and ahead.length_m == pytest.approx(40.0)


def test_commands_issued_before_and_inside_the_intersection_only():
    town = load_town("town1")
    start, goal = pose_pair("town1", "one_turn", 0)
    route = Route(town, start, goal)
    k_turn = next(k for k, lane in enumerate(route.lanes)
                  if town.lane_command[lane] in (Command.TURN_LEFT, Command.TURN_RIGHT))
    turn = town.lane_command[route.lanes[k_turn]]
    before = route.lanes[k_turn - 1]
    length = town.lane_length[before]
    assert route.command_at(k_turn - 1, length - 25.0) == Command.FOLLOW
    assert route.command_at(k_turn - 1, length - 15.0) == turn
    assert route.command_at(k_turn, 1.0) == turn
    # just out of the intersection, on a road far longer than the command distance
    assert town.lane_length[route.lanes[k_turn + 1]] > 40.0
    assert route.command_at(k_turn + 1, 1.0) == Command.FOLLOW


@pytest.mark.parametrize("bad", [-1, 25, 3.5, "0", True])
def test_pose_index_out_of_range_names_the_value(bad):
    with pytest.raises(ValueError, match=str(bad) if not isinstance(bad, str) else "'0'"):
        pose_pair("town1", "straight", bad)


@pytest.mark.parametrize(("kind", "call"), [
    ("town", lambda: load_town("town3")),
    ("task", lambda: get_task("parking")),
])
def test_unknown_names_list_the_valid_ones(kind, call):
    with pytest.raises(ValueError, match=f"valid {kind}s: "):
        call()


@pytest.mark.parametrize("town_name", TOWN_NAMES)
def test_the_new_path_routes_are_navigation_routes_unlike_the_benchmark_ones(town_name):
    town = load_town(town_name)
    corl = {pose_pair(town_name, "navigation", i) for i in range(POSES_PER_TASK)}
    path2 = {pose_pair(town_name, "navigation", i, "path2") for i in range(POSES_PER_TASK)}
    assert len(path2) == POSES_PER_TASK and not corl & path2
    for start, goal in path2:
        route = Route(town, start, goal)
        assert _connected(town, route.lanes) and get_task("navigation").accepts(route)


def test_bad_pose_sets_are_refused():
    with pytest.raises(ValueError, match="valid pose sets: corl2017, path2"):
        pose_pair("town1", "navigation", 0, "path3")
    with pytest.raises(ValueError, match="Navigation routes only"):
        pose_pair("town1", "straight", 0, "path2")


TOWN1_PAIRS_SHA256 = {
    "corl2017": "2b4c62dbfdec7b68f7a815b46754a4072527edbcf3d52a184f994576237adaeb",
    "path2": "e124e020c0ebb64796337914a0cb989ab1301d0d6b08bf5150ee9be9e66253b1",
}
"""town1's pairs as the benchmark fixed them: a change voids every training-town result."""


def test_town1s_pairs_are_the_benchmarks():
    pairs = json.loads((PAIRS_DIR / "town1.json").read_text())
    for pose_set, digest in TOWN1_PAIRS_SHA256.items():
        text = json.dumps(pairs[pose_set], sort_keys=True).encode()
        assert hashlib.sha256(text).hexdigest() == digest, pose_set


def test_town2s_pairs_are_what_its_recipe_draws():
    """The file is the recipe's output for the seeds it names, byte for byte."""
    path = PAIRS_DIR / "town2.json"
    header = {k: v for k, v in json.loads(path.read_text()).items() if k not in POSE_SETS}
    drawn = draw_town_pairs("town2", header["seed"], header["path2_seed"])
    assert pairs_text(header, drawn) == path.read_text()


@pytest.mark.parametrize("town_name", TOWN_NAMES)
def test_nearest_lane_is_the_whole_tables_best_fit(town_name):
    """The grid's shortcut gives the lane a search of every sample gives: on the roads,
    beside them, off them and outside the town, where no cell has samples near it."""
    town = load_town(town_name)
    rng = np.random.default_rng(0)
    beside = (town.sample_points[rng.integers(len(town.sample_points), size=300)]
              + rng.normal(0.0, 4.0, (300, 2)))
    anywhere = rng.uniform(town.bounds_min - 40.0, town.bounds_max + 40.0, (300, 2))
    # a sample's own point, exactly on a cell's corner (NEAREST_CELL_M divides it)
    on_corner = np.array([[16.0, 8.0], [0.0, 0.0], [-4.0, 12.0]])
    for position in np.concatenate([beside, anywhere, on_corner]):
        heading = rng.uniform(-np.pi, np.pi)
        score = (np.sum((town.sample_points - position) ** 2, axis=1)
                 + 4.0 * (1.0 - np.cos(town.sample_headings - heading)))
        lane = int(town.sample_lane[np.argmin(score)])
        s, lat = town.lanes[lane].local_coordinates(position)
        assert town.nearest_lane(position, heading) == (lane, s, lat), position
