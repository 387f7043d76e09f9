"""TownBench towns: fixed two-way urban layouts built from highway-env lanes.

A town is a set of nodes (intersections, corners) joined by straight two-way roads with
one lane each way. Cars drive on the right. Coordinates are highway-env's: metres, x to
the right and y *down* on screen, headings in radians measured from +x towards +y, so a
growing heading is a clockwise (right) turn, matching CARLA's positive steer = right.

Every lane is an edge of a highway-env ``RoadNetwork``:
- a road lane from node A to node B runs between graph nodes ``"A>B:0"`` and ``"A>B:1"``;
- a connector through node B, from road A->B to road B->C, runs ``"A>B:1"`` to ``"B>C:0"``
  (a ``StraightLane`` or a quarter ``CircularLane``).

``Town`` also keeps every lane sampled as a polyline in flat numpy tables, so the traffic
and the ego's lane tracking are array look-ups instead of per-lane Python calls.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from highway_env.road.lane import AbstractLane, CircularLane, LineType, StraightLane
from highway_env.road.road import RoadNetwork

from cirl_trl.envs.commands import Command

LANE_WIDTH_M = 4.0
NODE_HALF_SIZE_M = 8.0
"""Half the side of the square an intersection or corner occupies [m]."""
SIDEWALK_WIDTH_M = 3.0
VERGE_WIDTH_M = 2.5
"""Grass between the sidewalk and the buildings, where trees and poles stand [m]."""
SAMPLE_STEP_M = 0.25
"""Spacing of the polyline samples of every lane [m]."""
SPEED_LIMIT_MS = 30 / 3.6
NEAREST_CELL_M = 4.0
"""Side of the grid cells by which ``Town.nearest_lane`` looks up the samples near a car [m]."""
NEAREST_REACH_M = 12.0
"""How far from a cell ``Town.nearest_lane`` keeps samples: past the lane, the sidewalk and
the verge; a car farther from every lane searches them all [m]."""


@dataclass(frozen=True)
class TownLayout:
    """The fixed plan of a town: named node positions [m] and the roads joining them."""

    name: str
    nodes: dict[str, tuple[float, float]]
    roads: tuple[tuple[str, str], ...]
    prop_seed: int


def _grid_layout(
    name: str,
    xs: tuple[float, ...],
    ys: tuple[float, ...],
    removed: tuple[tuple[str, str], ...],
    prop_seed: int,
) -> TownLayout:
    """A grid of nodes named ``"c<col>r<row>"`` joined to their neighbours, less ``removed``."""
    nodes = {f"c{i}r{j}": (x, y) for i, x in enumerate(xs) for j, y in enumerate(ys)}
    roads = []
    for i in range(len(xs)):
        for j in range(len(ys)):
            if i + 1 < len(xs):
                roads.append((f"c{i}r{j}", f"c{i + 1}r{j}"))
            if j + 1 < len(ys):
                roads.append((f"c{i}r{j}", f"c{i}r{j + 1}"))
    gone = {frozenset(r) for r in removed}
    return TownLayout(name, nodes, tuple(r for r in roads if frozenset(r) not in gone), prop_seed)


LAYOUTS: dict[str, TownLayout] = {
    # Training town: 4 x 3 nodes, 100 m x 90 m blocks, one missing road so it has 4-way
    # junctions, T junctions, corners and a through node.
    "town1": _grid_layout(
        "town1", (0.0, 100.0, 200.0, 300.0), (0.0, 90.0, 180.0), (("c2r1", "c2r2"),), 11
    ),
    # Test town: a plan of its own, never used in training (as CARLA's Town02 against
    # Town01): half town1's area, no 4-way junction, eight T junctions offset from each
    # other, blocks of four sizes (50 m x 50 m to 100 m x 100 m), roads of 45 to 100 m.
    "town2": TownLayout(
        "town2",
        {"A": (0.0, 0.0), "B": (80.0, 0.0), "C": (180.0, 0.0),
         "D": (0.0, 55.0), "E": (80.0, 55.0),
         "F": (80.0, 100.0), "G": (130.0, 100.0), "H": (180.0, 100.0),
         "I": (0.0, 150.0), "J": (80.0, 150.0), "K": (130.0, 150.0), "L": (180.0, 150.0)},
        (("A", "B"), ("B", "C"), ("A", "D"), ("D", "I"), ("B", "E"), ("D", "E"),
         ("E", "F"), ("F", "G"), ("G", "H"), ("C", "H"), ("H", "L"), ("F", "J"),
         ("I", "J"), ("J", "K"), ("K", "L"), ("G", "K")),
        22,
    ),
}
TOWN_NAMES = tuple(LAYOUTS)


def _right_of(direction: np.ndarray) -> np.ndarray:
    """The unit vector to the right of a heading direction (y points down)."""
    return np.array([-direction[1], direction[0]])


def _wrap(angle: float) -> float:
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


def _connector(p_in: np.ndarray, h_in: float, p_out: np.ndarray, h_out: float) -> AbstractLane:
    """The lane through a node from an incoming lane end to an outgoing lane start."""
    turn = _wrap(h_out - h_in)
    if abs(turn) < 0.1:
        return StraightLane(p_in, p_out, LANE_WIDTH_M, (LineType.NONE, LineType.NONE),
                            speed_limit=SPEED_LIMIT_MS)
    radius = float(np.linalg.norm(p_out - p_in)) / np.sqrt(2)
    right = _right_of(np.array([np.cos(h_in), np.sin(h_in)]))
    clockwise = turn > 0  # a right turn
    center = p_in + radius * right if clockwise else p_in - radius * right
    start_phase = float(np.arctan2(*(p_in - center)[::-1]))
    end_phase = start_phase + (np.pi / 2 if clockwise else -np.pi / 2)
    return CircularLane(center, radius, start_phase, end_phase, clockwise, LANE_WIDTH_M,
                        (LineType.NONE, LineType.NONE), speed_limit=SPEED_LIMIT_MS)


class Town:
    """A town's road network, lane tables and static layout, built once per town name."""

    def __init__(self, layout: TownLayout) -> None:
        self.name = layout.name
        self.layout = layout
        self.network = RoadNetwork()
        self.lanes: list[AbstractLane] = []
        self.lane_keys: list[tuple[str, str, int]] = []
        self.lane_node: list[str | None] = []
        """For a connector, the town node it crosses; None for a road lane."""
        self.lane_command: list[Command] = []
        """The command a route taking this lane is given (Follow for road lanes)."""
        self.lane_turn: list[float] = []
        """Heading change along the lane [rad], positive to the right."""
        self._build_lanes()
        self._build_tables()
        self.node_positions = {n: np.array(p, dtype=float) for n, p in layout.nodes.items()}
        pts = np.array(list(layout.nodes.values()), dtype=float)
        margin = NODE_HALF_SIZE_M + LANE_WIDTH_M + SIDEWALK_WIDTH_M + VERGE_WIDTH_M + 12.0
        self.bounds_min = pts.min(axis=0) - margin
        self.bounds_max = pts.max(axis=0) + margin

    # -- construction -------------------------------------------------------------------
    def _add_lane(self, key: tuple[str, str], lane: AbstractLane, node: str | None) -> None:
        self.network.add_lane(key[0], key[1], lane)
        self.lanes.append(lane)
        self.lane_keys.append((key[0], key[1], 0))
        self.lane_node.append(node)
        self.lane_turn.append(_wrap(lane.heading_at(lane.length) - lane.heading_at(0.0)))

    def _build_lanes(self) -> None:
        nodes = {n: np.array(p, dtype=float) for n, p in self.layout.nodes.items()}
        directed = [(a, b) for a, b in self.layout.roads] + [(b, a) for a, b in self.layout.roads]
        ends: dict[tuple[str, str], tuple[np.ndarray, np.ndarray, float]] = {}
        for k, (a, b) in enumerate(directed):
            d = (nodes[b] - nodes[a]) / np.linalg.norm(nodes[b] - nodes[a])
            offset = _right_of(d) * LANE_WIDTH_M / 2
            start = nodes[a] + d * NODE_HALF_SIZE_M + offset
            end = nodes[b] - d * NODE_HALF_SIZE_M + offset
            # the centre line is drawn by one direction only, so its stripes keep their gaps
            centre = LineType.STRIPED if k < len(self.layout.roads) else LineType.NONE
            lane = StraightLane(start, end, LANE_WIDTH_M, (centre, LineType.CONTINUOUS_LINE),
                                speed_limit=SPEED_LIMIT_MS)
            self._add_lane((f"{a}>{b}:0", f"{a}>{b}:1"), lane, None)
            self.lane_command.append(Command.FOLLOW)
            ends[(a, b)] = (start, end, float(np.arctan2(d[1], d[0])))
        for a, b in directed:
            outgoing = [(b, c) for (bb, c) in directed if bb == b and c != a]
            _, p_in, h_in = ends[(a, b)]
            for _, c in outgoing:
                p_out, _, h_out = ends[(b, c)]
                lane = _connector(p_in, h_in, p_out, h_out)
                self._add_lane((f"{a}>{b}:1", f"{b}>{c}:0"), lane, b)
                self.lane_command.append(_command_for(_wrap(h_out - h_in), len(outgoing)))

    def _build_tables(self) -> None:
        index = {key: i for i, key in enumerate(self.lane_keys)}
        self.lane_index = index
        self.successors: list[list[int]] = [
            [index[(k[1], to, 0)] for to in self.network.graph.get(k[1], {})]
            for k in self.lane_keys
        ]
        self.predecessors: list[list[int]] = [[] for _ in self.lanes]
        for i, succ in enumerate(self.successors):
            for j in succ:
                self.predecessors[j].append(i)
        self.lane_length = np.array([lane.length for lane in self.lanes])
        # Polyline samples of every lane in one flat table: sample k of lane i is row
        # sample_offset[i] + k, at s = k * SAMPLE_STEP_M (the last one at the lane end).
        counts = np.ceil(self.lane_length / SAMPLE_STEP_M).astype(int) + 1
        self.sample_offset = np.concatenate([[0], np.cumsum(counts)[:-1]])
        self.sample_count = counts
        points, headings = [], []
        for lane, n in zip(self.lanes, counts, strict=True):
            s = np.minimum(np.arange(n) * SAMPLE_STEP_M, lane.length)
            points.append(np.array([lane.position(si, 0.0) for si in s]))
            headings.append(np.array([lane.heading_at(si) for si in s]))
        self.sample_points = np.concatenate(points)
        self.sample_headings = np.concatenate(headings)
        self.sample_lane = np.repeat(np.arange(len(self.lanes)), counts)
        self.is_connector = np.array([n is not None for n in self.lane_node])
        self._all_samples = (np.arange(len(self.sample_points)), self.sample_points,
                             self.sample_headings)
        # nearest_lane's samples near each grid cell it was asked about: (rows, points,
        # headings), filled as cars go
        self._near_samples: dict[tuple[int, int], tuple[np.ndarray, ...]] = {}

    def _samples_near_cell(self, cell: tuple[int, int]) -> tuple[np.ndarray, ...]:
        """The samples within NEAREST_REACH_M of grid cell ``cell``, with a centimetre to
        spare for rounding: every sample nearer than that to any point of the cell."""
        low = np.array(cell, dtype=float) * NEAREST_CELL_M
        outside = np.maximum(np.maximum(low - self.sample_points,
                                        self.sample_points - (low + NEAREST_CELL_M)), 0.0)
        rows = np.flatnonzero(np.sum(outside ** 2, axis=1) <= (NEAREST_REACH_M + 0.01) ** 2)
        return rows, self.sample_points[rows], self.sample_headings[rows]

    # -- queries --------------------------------------------------------------------------
    def pose_on_lane(self, lane: int, s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Positions [m] and headings [rad] at longitudinal positions ``s`` [m] of ``lane``."""
        lane_arr = np.asarray(lane)
        k = np.clip(np.rint(np.asarray(s) / SAMPLE_STEP_M).astype(int), 0,
                    self.sample_count[lane_arr] - 1)
        row = self.sample_offset[lane_arr] + k
        return self.sample_points[row], self.sample_headings[row]

    def road_lane(self, road: str) -> int:
        """The lane number of the road lane ``"A>B"`` (from node A towards node B)."""
        key = (f"{road}:0", f"{road}:1", 0)
        if key not in self.lane_index:
            raise ValueError(f"{road!r} is not a road lane of {self.name}")
        return self.lane_index[key]

    def nearest_lane(self, position: np.ndarray, heading: float) -> tuple[int, float, float]:
        """The lane nearest to a pose (ties broken by heading), its s [m] and lateral [m]."""
        cell = (math.floor(position[0] / NEAREST_CELL_M),
                math.floor(position[1] / NEAREST_CELL_M))
        near = self._near_samples.get(cell)
        if near is None:
            near = self._near_samples[cell] = self._samples_near_cell(cell)
        row, score = _best_sample(*near, position, heading)
        # a sample farther than NEAREST_REACH_M scores more than that squared: where the
        # best near one scores less, no other can beat it (nor tie: near rows keep the
        # table's order, so argmin's first-of-equals is the whole table's)
        if score > NEAREST_REACH_M ** 2:
            row, _ = _best_sample(*self._all_samples, position, heading)
        lane = int(self.sample_lane[row])
        s, lat = self.lanes[lane].local_coordinates(position)
        return lane, s, lat


def _best_sample(rows: np.ndarray, points: np.ndarray, headings: np.ndarray,
                 position: np.ndarray, heading: float) -> tuple[int, float]:
    """The row (of ``rows``, whose ``points`` and ``headings`` are given) that best fits a
    pose, and its score: the squared distance [m^2] plus a penalty for pointing another way,
    so that a car in the opposite lane belongs to it only if it is clearly inside it."""
    if not rows.size:
        return -1, math.inf
    score = np.sum((points - position) ** 2, axis=1) + 4.0 * (1.0 - np.cos(headings - heading))
    best = int(np.argmin(score))
    return int(rows[best]), float(score[best])


def _command_for(turn: float, options: int) -> Command:
    """The command of a connector: Follow where there is no choice, else its turn."""
    if options <= 1:
        return Command.FOLLOW
    if abs(turn) < 0.5:
        return Command.STRAIGHT
    return Command.TURN_RIGHT if turn > 0 else Command.TURN_LEFT


@functools.cache
def load_town(name: str) -> Town:
    """The town called ``name``, built once per process (towns are fixed by name)."""
    if name not in LAYOUTS:
        raise ValueError(f"unknown town {name!r}; valid towns: {', '.join(TOWN_NAMES)}")
    return Town(LAYOUTS[name])
