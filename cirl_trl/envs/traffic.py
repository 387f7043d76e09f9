"""Traffic of the ``navigation_dynamic`` task: lane-following cars and walking pedestrians.

Everything lives in flat numpy arrays and a step is a few dozen vectorised operations;
Python loops only run for rare, per-agent events (a car reaching the end of its lane or
the point where it asks for a junction, a pedestrian reaching a kerb or the end of a
sidewalk segment). Positions are complex numbers ``x + iy`` internally, so turning a
point into a car's frame is one multiplication. The arrays of several towns' traffic are
rows of one ``TrafficBatch``'s, stepped as one (a scoring batch's 25 towns cost a few
dozen operations, not 25 times as many); a lone ``Traffic`` is a batch of one.

Cars
    Each car has a lane, a position ``s`` along it [m] and a speed [m/s], and has already
    drawn the next two lanes of its path at random among the successors, so it turns at
    intersections. Its acceleration is IDM's towards a desired speed of 25-30 km/h
    (lower in curves) behind the most constraining of: the car ahead along the lane
    graph, the ego anywhere on the next ~28 m of its path, a pedestrian on a crosswalk of
    its path and, while it holds no slot for the junction ahead, the stop line.

    Junction slots go first come first served to the first car of each incoming lane,
    30 m before the lane end: the slot for a connector is free while no car is on (or
    holds a slot for) a conflicting connector, one whose centre line comes within
    ``CONFLICT_DISTANCE_M`` of it (crossings and merges). Cars coming from the same lane
    never conflict (they follow each other), so a junction serves one platoon after the
    other, while moves that do not touch (opposite right turns, opposite straights)
    share it. A slot left unused for ``GRANT_TIMEOUT_S`` (the car is stuck) goes back,
    and a request older than ``REQUEST_TIMEOUT_S`` stops yielding to older conflicting
    requests, so no stuck car blocks a junction for ever. The ego obeys none of this,
    which is why cars check their path against its box.

Pedestrians
    Walk at 1.0-1.6 m/s on a graph of sidewalk centre lines (both sides of every road,
    joined around the node corners) and crosswalks across every road end just outside
    the node square, taking a random next segment at each end. They wait at the kerb
    while a car is close to the crossing, never step into the margin of a car box (nor,
    where a car pulled up within it, any nearer the box), and turn round on the spot
    after ``TURN_BACK_AFTER_S`` of waiting.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from cirl_trl.envs.towns import (
    LANE_WIDTH_M,
    NODE_HALF_SIZE_M,
    SAMPLE_STEP_M,
    SIDEWALK_WIDTH_M,
    Town,
)

# -- cars -------------------------------------------------------------------------------
DESIRED_SPEED_KMH = (25.0, 30.0)
"""Range of the per-car desired speed on straight lanes [km/h]."""
ACCEL_MS2 = 1.5
"""IDM maximum (comfortable) acceleration [m/s^2]."""
DECEL_MS2 = 2.0
"""IDM comfortable deceleration [m/s^2], also the braking before a curve."""
MAX_DECEL_MS2 = 9.0
"""Emergency braking limit [m/s^2]."""
MIN_GAP_M = 2.5
"""IDM bumper-to-bumper gap at standstill [m]."""
HEADWAY_S = 1.2
"""IDM time headway [s]."""
IDM_BRAKE_TERM_S2_M = 1.0 / (2.0 * np.sqrt(ACCEL_MS2 * DECEL_MS2))
"""The factor of speed x closing speed in IDM's desired gap [s^2/m]."""
TURN_LATERAL_ACCEL_MS2 = 2.5
"""Lateral acceleration the speed in a curved connector is limited to [m/s^2]."""
SAFETY_GAP_M = 0.5
"""A car never moves closer than this to a detected obstacle, whatever IDM says [m]."""
CROSSWALK_FROM_NODE_M = NODE_HALF_SIZE_M + 2.0
"""Distance of a crosswalk's centre line from its node's centre [m] (on the road lanes)."""
STOP_OBSTACLE_BEFORE_END_M = CROSSWALK_FROM_NODE_M - NODE_HALF_SIZE_M
"""A car without a junction slot treats a point this far before its lane's end as a
stopped car, so with ``MIN_GAP_M`` it stops before the crosswalk [m]."""
REQUEST_DISTANCE_M = 30.0
"""The first car of a lane asks for a junction slot this far before the lane end [m]."""
RELEASE_MARGIN_M = 0.5
"""A car keeps the slot of a connector until its rear is this far out of the node [m]."""
CONFLICT_DISTANCE_M = 3.0
"""Connectors of a node whose centre lines come closer than this conflict [m]
(crossings and merges are at 0 m, opposite left turns at 2.6 m, opposite lanes at 4 m)."""
GRANT_TIMEOUT_S = 8.0
"""A slot not used (its car still before the stop line) for this long goes back [s]."""
REQUEST_TIMEOUT_S = 20.0
"""A request waiting this long no longer yields to older conflicting requests [s]."""
EGO_LOOKAHEAD_STEP_M = 1.5
"""Spacing of the points of its path where a car looks for the ego [m]."""
EGO_LOOKAHEAD_SAMPLES = 18
"""A car checks the ego box at this many points of its path, from its front bumper on."""
EGO_CLEARANCE_M = 1.4
"""A path point this close to the ego box blocks the car (half car width + margin) [m]."""
PEDESTRIAN_CORRIDOR_M = 1.8
"""A crossing pedestrian this close to a lane centre line is an obstacle on that lane [m]."""

# -- pedestrians ------------------------------------------------------------------------
WALK_SPEED_MS = (1.0, 1.6)
"""Range of the per-pedestrian walking speed [m/s]."""
SIDEWALK_OFFSET_M = LANE_WIDTH_M + SIDEWALK_WIDTH_M / 2
"""Lateral distance of a sidewalk centre line from its road's centre line [m]."""
WALK_OFFSET_M = 0.3
"""Pedestrians walk up to this far to either side of the sidewalk centre line [m]."""
KERB_T_M = 1.0
"""Where a pedestrian waits on a crosswalk segment, from its kerb end: still on the
sidewalk, 0.5 m from the road [m]."""
CROSSING_CLEAR_M = 8.0
"""A pedestrian waits at the kerb while a car's nearer end is closer than this (plus
``CROSSING_CLEAR_TIME_S`` at the car's speed) to the crossing, along the road [m]."""
CROSSING_CLEAR_TIME_S = 1.0
"""See ``CROSSING_CLEAR_M`` [s]."""
KERB_RECHECK_S = 0.5
"""A pedestrian waiting at a kerb looks again after this long [s]."""
PEDESTRIAN_BOX_MARGIN_M = 0.2
"""A pedestrian does not step closer than this to a car box (nor, where a car pulled up
closer, any nearer) [m]."""
TURN_BACK_AFTER_S = 6.0
"""A pedestrian that could not move on for this long turns round [s]."""
ARC_PIECES = 6
"""Straight pieces of a sidewalk arc around the outside of a corner node."""
CROSS_LANE_T_M = np.array([SIDEWALK_OFFSET_M - LANE_WIDTH_M / 2,
                           SIDEWALK_OFFSET_M + LANE_WIDTH_M / 2])
"""Where along a crosswalk edge the two lane centre lines are [m]."""

Ego = tuple[complex, complex, float]
"""The ego as the step sees it: centre x + iy [m], exp(-i heading), speed [m/s]."""


def _right_of(direction: np.ndarray) -> np.ndarray:
    """The unit vector to the right of a direction (y points down)."""
    return np.array([-direction[1], direction[0]])


class Traffic:
    """Cars and pedestrians of one town, stepped together.

    Args:
        town: the town they move in.
        n_vehicles: number of cars (CoRL2017: 20 in town1, 15 in town2).
        n_pedestrians: number of pedestrians (CoRL2017: 50).

    Attributes:
        crosswalk_segments: (k, 2, 2) end points [m] of every crosswalk centre line, kerb
            to kerb (a crosswalk is about ``SIDEWALK_WIDTH_M`` wide).
        rng: the generator given to the last ``reset``, drawn from for the random turns.
        time_s: simulated time since the last ``reset`` [s].
    """

    VEHICLE_LENGTH_M: float = 4.5
    VEHICLE_WIDTH_M: float = 2.0
    PEDESTRIAN_RADIUS_M: float = 0.3

    def __init__(self, town: Town, n_vehicles: int, n_pedestrians: int) -> None:
        if n_vehicles < 0 or n_pedestrians < 0:
            raise ValueError(
                f"vehicle and pedestrian counts must be >= 0, got {n_vehicles}, {n_pedestrians}"
            )
        self.town = town
        self.n_vehicles = int(n_vehicles)
        self.n_pedestrians = int(n_pedestrians)
        self.rng: np.random.Generator | None = None
        self.time_s = 0.0
        # the lane and sidewalk tables depend on the town alone: built once per town
        self.__dict__.update(_town_tables(town))
        self.batch: TrafficBatch
        """The batch whose arrays hold this traffic's state (its own until another
        adopts it); ``batch_row`` is its row there."""
        self.batch_row = 0
        TrafficBatch([self])

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        del state["batch"]  # a copy's arrays are no views into the batch's any more
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        TrafficBatch([self])  # a batch of its own again, as a new Traffic

    # -- static tables ----------------------------------------------------------------
    def _build_lane_tables(self) -> None:
        """Lane graph tables for the cars: successors, path offsets, speeds, conflicts."""
        town = self.town
        n = len(town.lanes)
        if any(not succ for succ in town.successors):
            raise ValueError(f"{town.name} has a lane without successor (a dead end)")
        self._lane_len = town.lane_length.astype(float)
        self._lane_is_road = ~town.is_connector
        width = max(len(succ) for succ in town.successors)
        self._succ = np.array([succ + succ[:1] * (width - len(succ)) for succ in town.successors])
        self._succ_count = np.array([len(succ) for succ in town.successors])
        # sibling connectors start at the same point, so a car on one is ahead of a car
        # on another by their s difference until they part; a road lane starts where only
        # it does (not where its own connectors start: their s counts from its end)
        pred = [tuple(p) if c else None for p, c in
                zip(town.predecessors, town.is_connector, strict=True)]
        same_start = np.array([[a == b or (pa is not None and pa == pb)
                                for b, pb in enumerate(pred)] for a, pa in enumerate(pred)])
        # _path_offset[a, b]: s on lane b minus this is the distance along the lane graph
        # from s = 0 of lane a (inf where b neither starts with a nor right after it)
        offset = np.full((n, n), np.inf)
        offset[same_start] = 0.0
        for a, succ in enumerate(town.successors):
            offset[a, succ] = self._lane_len[a]
        self._path_offset = offset
        turn = np.abs(np.array(town.lane_turn))
        radius = np.where(turn > 0.1, self._lane_len / np.maximum(turn, 1e-9), np.inf)
        self._lane_vmax = np.sqrt(TURN_LATERAL_ACCEL_MS2 * radius)
        self._no_lane = n
        # one extra row and column (index n, "no lane") that conflicts with nothing
        conflict = np.zeros((n + 1, n + 1), dtype=bool)
        for node in town.layout.nodes:
            lanes = [i for i, ln in enumerate(town.lane_node) if ln == node]
            for a, b in itertools.combinations(lanes, 2):
                if not same_start[a, b]:
                    d = np.abs(self._lane_points(a)[:, None] - self._lane_points(b)).min()
                    conflict[a, b] = conflict[b, a] = d < CONFLICT_DISTANCE_M
        self._conflict = conflict
        # spawn slots every 12 m on road lanes, clear of the lane ends
        lanes, s = [], []
        for lane in np.flatnonzero(self._lane_is_road):
            ss = np.arange(6.0, self._lane_len[lane] - 12.0 + 1e-9, 12.0)
            lanes.append(np.full(len(ss), lane))
            s.append(ss)
        self._slot_lane = np.concatenate(lanes)
        self._slot_s = np.concatenate(s)
        self._slot_xy = town.pose_on_lane(self._slot_lane, self._slot_s)[0]

    def _lane_points(self, lane: int) -> np.ndarray:
        """The samples of a lane's centre line, x + iy [m]."""
        start = self.town.sample_offset[lane]
        return self._sample_z[start:start + self.town.sample_count[lane]]

    def _build_sidewalks(self) -> None:
        """The pedestrian graph: directed straight segments between shared vertices."""
        town = self.town
        nodes = town.node_positions
        vertices: dict[tuple[float, float], int] = {}
        points: list[np.ndarray] = []
        # (from vertex, to vertex, crosswalk lanes and s or None)
        segments: list[tuple[int, int, tuple[int, int, float, float] | None]] = []

        def vertex(p: np.ndarray) -> int:
            key = (round(float(p[0]), 2), round(float(p[1]), 2))
            if key not in vertices:
                vertices[key] = len(points)
                points.append(np.asarray(p, dtype=float))
            return vertices[key]

        def polyline(pts: list[np.ndarray]) -> None:
            for p, q in itertools.pairwise(pts):
                segments.append((vertex(p), vertex(q), None))

        c, w = CROSSWALK_FROM_NODE_M, SIDEWALK_OFFSET_M
        crosswalks = []
        for a, b in town.layout.roads:
            pa, pb = nodes[a], nodes[b]
            u = (pb - pa) / np.linalg.norm(pb - pa)
            n = _right_of(u)
            ab = town.lane_index[(f"{a}>{b}:0", f"{a}>{b}:1", 0)]
            ba = town.lane_index[(f"{b}>{a}:0", f"{b}>{a}:1", 0)]
            for side in (1.0, -1.0):
                polyline([pa + c * u + side * w * n, pb - c * u + side * w * n])
            # a crosswalk from the +n kerb to the -n kerb meets first lane a>b (whose
            # centre is at +n lane_width/2), then lane b>a; by each node, it is 2 m into
            # the lane that leaves the node and 2 m before the end of the one that enters
            into = c - NODE_HALF_SIZE_M
            near_a = (ab, ba, into, self._lane_len[ba] - into)
            near_b = (ab, ba, self._lane_len[ab] - into, into)
            for mid, lanes in ((pa + c * u, near_a), (pb - c * u, near_b)):
                crosswalks.append((mid + w * n, mid - w * n))
                segments.append((vertex(mid + w * n), vertex(mid - w * n), lanes))
        for node, p in nodes.items():
            self._corner_paths(node, p, polyline)
        self.crosswalk_segments = np.array(crosswalks)

        # directed edges: 2k is segment k as built, 2k + 1 its reverse
        start, end, cross_lanes, cross_s = [], [], [], []
        for v0, v1, cw in segments:
            for fwd in (True, False):
                start.append(points[v0 if fwd else v1])
                end.append(points[v1 if fwd else v0])
                if cw is None:
                    cross_lanes.append((self._no_lane, self._no_lane))
                    cross_s.append((0.0, 0.0))
                else:  # walking back meets the lanes in the other order
                    la, lb, sa, sb = cw
                    cross_lanes.append((la, lb) if fwd else (lb, la))
                    cross_s.append((sa, sb) if fwd else (sb, sa))
        start_z = np.array(start) @ np.array([1.0, 1j])
        delta = np.array(end) @ np.array([1.0, 1j]) - start_z
        self._edge_start = start_z
        self._edge_len = np.abs(delta)
        self._edge_dir = delta / self._edge_len
        self._edge_cross_lanes = np.array(cross_lanes)
        self._edge_cross_s = np.array(cross_s)
        self._edge_is_cross = self._edge_cross_lanes[:, 0] != self._no_lane
        # successors: the edges leaving the end vertex, except walking straight back
        leaving: dict[int, list[int]] = {}
        ends = []
        for k, (v0, v1, _) in enumerate(segments):
            leaving.setdefault(v0, []).append(2 * k)
            leaving.setdefault(v1, []).append(2 * k + 1)
            ends += [v1, v0]
        succ = [[f for f in leaving[v] if f != e ^ 1] or [e ^ 1] for e, v in enumerate(ends)]
        width = max(len(s) for s in succ)
        self._edge_succ = np.array([s + s[:1] * (width - len(s)) for s in succ])
        self._edge_succ_count = np.array([len(s) for s in succ])

    def _corner_paths(self, node: str, p: np.ndarray,
                      polyline: Callable[[list[np.ndarray]], None]) -> None:
        """Sidewalk paths around a node between the kerbs of angularly adjacent roads."""
        town = self.town
        c, w, h = CROSSWALK_FROM_NODE_M, SIDEWALK_OFFSET_M, NODE_HALF_SIZE_M
        dirs = []
        for a, b in town.layout.roads:
            if node in (a, b):
                other = town.node_positions[b if a == node else a]
                dirs.append((other - p) / np.linalg.norm(other - p))
        dirs.sort(key=lambda d: float(np.arctan2(d[1], d[0])))
        for k, ua in enumerate(dirs):
            ub = dirs[(k + 1) % len(dirs)]
            gap = (np.arctan2(ub[1], ub[0]) - np.arctan2(ua[1], ua[0])) % (2 * np.pi)
            gap = gap if len(dirs) > 1 else 2 * np.pi
            na, nb = _right_of(ua), _right_of(ub)
            kerb_a, kerb_b = p + c * ua + w * na, p + c * ub - w * nb
            if abs(gap - np.pi / 2) < 1e-3:  # inner corner: the two side lines meet
                polyline([kerb_a, p + w * ua + w * na, kerb_b])
            elif abs(gap - np.pi) < 1e-3:  # straight on past a T or a through node
                polyline([kerb_a, kerb_b])
            elif abs(gap - 3 * np.pi / 2) < 1e-3:
                # outside of a corner node: around its paved left-turn connector, an arc
                # centred on the inner corner of the node square
                centre = p + h * (ua + ub)
                phase = np.arctan2(-ub[1], -ub[0]) + np.linspace(0, np.pi / 2, ARC_PIECES + 1)
                arc = centre + (h + w) * np.stack([np.cos(phase), np.sin(phase)], axis=1)
                polyline([kerb_a, *arc, kerb_b])
            else:
                raise ValueError(f"node {node} of {town.name}: sidewalks need right-angle "
                                 f"roads, got {np.degrees(gap):.0f} degrees between two")

    # -- episode --------------------------------------------------------------------
    def reset(self, rng: np.random.Generator, keep_clear: np.ndarray,
              clear_radius_m: float = 15.0) -> None:
        """Spawn everything anew.

        Cars go on random road lanes (not in nodes), at least 10 m apart along a lane;
        pedestrians on random sidewalk spots. Nothing spawns within ``clear_radius_m``
        [m] of a point of ``keep_clear``.

        Args:
            rng: the generator of this episode, kept as ``self.rng`` for the random turns.
            keep_clear: (k, 2) positions [m] to keep clear, e.g. the ego start.
            clear_radius_m: clearance around them [m].

        Raises:
            ValueError: the town has too few free spawn places for the counts.
        """
        self.rng = rng
        self.time_s = 0.0
        clear = np.asarray(keep_clear, dtype=float).reshape(-1, 2) @ np.array([1.0, 1j])
        self._spawn_vehicles(rng, clear, clear_radius_m)
        self._spawn_pedestrians(rng, clear, clear_radius_m)

    @staticmethod
    def _far_from(points: np.ndarray, clear: np.ndarray, radius: float) -> np.ndarray:
        """Whether points (x + iy [m]) are at least ``radius`` [m] from all of ``clear``."""
        return np.all(np.abs(points[:, None] - clear) >= radius, axis=1)

    def _spawn_vehicles(self, rng: np.random.Generator, clear: np.ndarray,
                        radius: float) -> None:
        n = self.n_vehicles
        # slots are 12 m apart and jitter by 1 m either way: >= 10 m between cars
        slots = self._slot_xy @ np.array([1.0, 1j])
        free = np.flatnonzero(self._far_from(slots, clear, radius + 1.0))
        if len(free) < n:
            raise ValueError(f"{self.town.name} has {len(free)} free places for {n} vehicles")
        pick = rng.choice(free, size=n, replace=False)
        # in place: the arrays are views into the batch's (TrafficBatch)
        self._lane[:] = self._slot_lane[pick]
        self._s[:] = self._slot_s[pick] + rng.uniform(-1.0, 1.0, n)
        self._v0 = rng.uniform(*DESIRED_SPEED_KMH, n) / 3.6
        self._v[:] = rng.uniform(0.0, 1.0, n) * self._v0
        k = (rng.random(n) * self._succ_count[self._lane]).astype(int)
        self._next[:] = self._succ[self._lane, k]
        k = (rng.random(n) * self._succ_count[self._next]).astype(int)
        self._next2[:] = self._succ[self._next, k]
        # junction slots: the connector a car holds (on it, just out of it, or granted)
        self._held = np.full(n, self._no_lane)
        self._granted = np.zeros(n, dtype=bool)
        self._grant_time = np.zeros(n)
        self._request_time = np.full(n, np.inf)
        self._waiting: list[int] = []
        self._next_timer = np.inf
        for i in range(n):  # per-car copies of lane properties
            self._refresh_car(i)
        for lane in np.unique(self._lane):
            self._ask_if_first(int(lane))
        self._grant_slots()
        for i in range(n):  # the cars that asked need no request point any more
            self._refresh_car_slot(i)
        self.batch.update_vehicle_poses()

    def _spawn_pedestrians(self, rng: np.random.Generator, clear: np.ndarray,
                           radius: float) -> None:
        m = self.n_pedestrians
        walk = np.flatnonzero(~self._edge_is_cross)
        weight = self._edge_len[walk] / self._edge_len[walk].sum()
        edges, ts = [], []
        for _ in range(100):
            e = rng.choice(walk, size=2 * m + 8, p=weight)
            t = rng.uniform(0.0, 1.0, len(e)) * self._edge_len[e]
            ok = self._far_from(self._edge_start[e] + t * self._edge_dir[e], clear,
                                radius + WALK_OFFSET_M)
            edges.append(e[ok])
            ts.append(t[ok])
            if sum(len(x) for x in edges) >= m:
                break
        else:
            raise ValueError(f"{self.town.name} has no free sidewalk for {m} pedestrians")
        self._edge[:] = np.concatenate(edges)[:m]
        self._t[:] = np.concatenate(ts)[:m]
        self._walk_speed = rng.uniform(*WALK_SPEED_MS, m)
        self._walk_offset = rng.uniform(-WALK_OFFSET_M, WALK_OFFSET_M, m)
        self._speed_now[:] = self._walk_speed  # 0 while waiting at a kerb
        self._wait_since = np.full(m, np.inf)
        self._kerb_waiting: list[int] = []
        self._next_recheck = np.inf
        self._box_blocked: set[int] = set()
        self._is_crossing[:] = False
        self.batch.forget_crossings()
        self._plen = np.empty(m)
        for i in range(m):  # per-pedestrian copies of edge properties
            self._refresh_pedestrian(i)
        self.batch.update_pedestrian_positions()

    # -- stepping ---------------------------------------------------------------------
    def step(self, dt: float, ego_position: np.ndarray, ego_heading: float,
             ego_speed_ms: float) -> None:
        """Advance everything by ``dt`` [s] around the ego (through its batch, alone).

        Args:
            dt: time step [s].
            ego_position: (2,) centre of the ego's 4.5 m x 2 m box [m].
            ego_heading: its heading [rad].
            ego_speed_ms: its speed [m/s].
        """
        self.batch.step(dt, [self.batch_row], [ego_state(ego_position, ego_heading,
                                                          ego_speed_ms)])

    # -- car events (rare) --------------------------------------------------------------
    def _vehicle_events(self) -> None:
        """Cars that passed an event point: lane ends, slot releases, slot requests; and
        slot time-outs. Then the junctions hand out what slots they can."""
        for i in np.flatnonzero(self._s >= self._event_s):
            while self._s[i] >= self._event_s[i]:
                self._car_event(int(i))
        if self.time_s >= self._next_timer:
            self._withdraw_unused_slots()
        self._grant_slots()

    def _car_event(self, i: int) -> None:
        """Car ``i`` reached its event point: a lane end, a slot release or a request."""
        lane = int(self._lane[i])
        if self._s[i] >= self._len[i]:  # onto the next lane of its path
            self._s[i] -= self._len[i]
            self._lane[i] = self._next[i]
            self._next[i] = self._next2[i]
            after = int(self._next[i])
            self._next2[i] = self._succ[after, self.rng.integers(self._succ_count[after])]
            if self._lane_is_road[lane]:  # entered the node: the slot is used up
                self._granted[i] = False
                self._ask_if_first(lane)  # the car behind may be first now
            else:  # entered a road: it will ask for the junction at its end
                self._request_time[i] = np.inf
            self._refresh_car(i)
            return
        if self._lane_is_road[lane] and self._held[i] != self._no_lane \
                and not self._granted[i]:  # the rear has left the node
            self._held[i] = self._no_lane
        elif self._ask_if_first(lane) != i:
            # past the request point behind another car: it asks once first
            self._request_time[i] = -np.inf
        self._refresh_car_slot(i)

    def _ask_if_first(self, lane: int) -> int:
        """Let the first car of a road lane ask for a slot if it is close enough to the
        end; returns it (-1 if there is none)."""
        on = np.flatnonzero(self._lane == lane)
        if not on.size or not self._lane_is_road[lane]:
            return -1
        i = int(on[np.argmax(self._s[on])])
        if (self._len[i] - self._s[i] <= REQUEST_DISTANCE_M and not self._granted[i]
                and i not in self._waiting):
            self._request_time[i] = self.time_s
            self._waiting.append(i)
        return i

    def _refresh_car(self, i: int) -> None:
        """Per-car copies of lane properties and the car's next event point."""
        lane, nxt = self._lane[i], self._next[i]
        length = self._lane_len[lane]
        self._len[i] = length
        self._len_next[i] = self._lane_len[nxt]
        self._vmax2[i] = min(self._v0[i], self._lane_vmax[lane]) ** 2
        self._approach2[i] = self._lane_vmax[nxt] ** 2 + 2.0 * DECEL_MS2 * length
        row = self.town.sample_offset[lane]
        self._row0[i], self._row_last[i] = row, row + self.town.sample_count[lane] - 1
        # _path_offsets_t[b, i]: s on lane b minus this is the distance along car i's
        # path from its lane's start (inf for lanes it does not reach)
        offsets = self._path_offsets_t[:, i]
        offsets[:] = self._path_offset[lane]
        nxt2 = self._next2[i]
        offsets[nxt2] = min(offsets[nxt2], length + self._len_next[i])
        rows = np.concatenate([self._lane_rows[ln] for ln in (lane, nxt, nxt2)])
        self._path_rows[i, :len(rows)] = rows
        self._path_rows[i, len(rows):] = rows[-1]
        self._refresh_car_slot(i)

    def _refresh_car_slot(self, i: int) -> None:
        """The stop line and next event point of car ``i`` after a lane or slot change."""
        length, s = self._len[i], self._s[i]
        if not self._lane_is_road[self._lane[i]]:
            self._stop_s[i] = np.inf
            self._event_s[i] = length
            return
        self._stop_s[i] = np.inf if self._granted[i] else \
            length - STOP_OBSTACLE_BEFORE_END_M - self.VEHICLE_LENGTH_M / 2
        event = length
        if self._held[i] != self._no_lane and not self._granted[i]:
            event = self.VEHICLE_LENGTH_M / 2 + RELEASE_MARGIN_M
        elif np.isposinf(self._request_time[i]) and not self._granted[i]:
            event = max(length - REQUEST_DISTANCE_M, s)  # ask there (or now)
        self._event_s[i] = event

    def _withdraw_unused_slots(self) -> None:
        """Slots not used for GRANT_TIMEOUT_S go back (the car asks again) unless the car
        can no longer stop before the node."""
        now = self.time_s
        half = self.VEHICLE_LENGTH_M / 2
        for i in np.flatnonzero(self._granted & (now - self._grant_time >= GRANT_TIMEOUT_S)):
            stop_gap = self._len[i] - STOP_OBSTACLE_BEFORE_END_M - half - self._s[i]
            if stop_gap > 1.0:
                self._granted[i] = False
                self._held[i] = self._no_lane
                self._request_time[i] = now
                self._waiting.append(int(i))
                self._refresh_car_slot(i)
            else:
                self._grant_time[i] = now

    def _grant_slots(self) -> None:
        """Hand out slots to waiting cars, first come first served."""
        now = self.time_s
        if not self._waiting:  # nothing to do, nor any reason to withdraw a slot
            self._next_timer = np.inf
            return
        held = self._held[self._held != self._no_lane].tolist()
        refused: list[int] = []
        for i in list(self._waiting):
            c = int(self._next[i])
            row = self._conflict[c]
            patient = now - self._request_time[i] < REQUEST_TIMEOUT_S
            if row[held].any() or (patient and row[refused].any()):
                refused.append(c)
                continue
            self._waiting.remove(i)
            self._granted[i] = True
            self._grant_time[i] = now
            self._held[i] = c
            held.append(c)
            self._refresh_car_slot(i)
        # look at the slots again when a slot has gone unused or a request waited too
        # long, unless a car reaches an event point first
        timers = (self._grant_time[self._granted] + GRANT_TIMEOUT_S).tolist()
        timers += [t for t in (self._request_time[self._waiting] + REQUEST_TIMEOUT_S).tolist()
                   if t > now]
        self._next_timer = min(timers, default=np.inf)

    # -- pedestrians --------------------------------------------------------------------
    def _block(self, hit: set[int], t_before: np.ndarray) -> None:
        """Pedestrians ``hit`` would step into a car box's margin (``TrafficBatch``): they
        stay where they were (``t_before``); the ones blocked before and not now go on."""
        for i in self._box_blocked - hit:
            self._wait_since[i] = np.inf
        idx = np.fromiter(hit, dtype=int, count=len(hit))
        self._t[idx] = t_before[idx]
        self._box_blocked = hit
        self._stall(idx)

    def _stall(self, idx: np.ndarray) -> None:
        """Pedestrians ``idx`` could not move on: note since when, turn round if too long."""
        now = self.time_s
        since = np.minimum(self._wait_since[idx], now)
        self._wait_since[idx] = since
        for i in idx[now - since >= TURN_BACK_AFTER_S]:
            self._edge[i] ^= 1  # edges 2k and 2k + 1 are reverses of each other
            self._t[i] = self._edge_len[self._edge[i]] - self._t[i]
            # the offset is across the walking direction: negated, the pedestrian turns
            # on the spot instead of jumping across its path (into a car box beside it)
            self._walk_offset[i] = -self._walk_offset[i]
            self._wait_since[i] = np.inf
            self._speed_now[i] = self._walk_speed[i]
            if i in self._kerb_waiting:
                self._kerb_waiting.remove(i)
            # having turned on a crosswalk, it walks off it without stopping
            self._refresh_pedestrian(i, decided=True)
            self._box_blocked.discard(int(i))

    def _pedestrian_events(self, ev: np.ndarray, ego: Ego) -> None:
        """Pedestrians ``ev`` reach a kerb or a segment end this step."""
        t = self._t
        at_end = t[ev] >= self._plen[ev]
        ends, kerb = ev[at_end], ev[~at_end]
        for i in ends:
            while t[i] >= self._edge_len[self._edge[i]]:
                e = int(self._edge[i])
                t[i] -= self._edge_len[e]
                self._edge[i] = self._edge_succ[e, self.rng.integers(self._edge_succ_count[e])]
            self._refresh_pedestrian(i)
        if kerb.size:
            busy = self._crossing_busy(kerb, ego)
            self._wait_at_kerb(kerb[busy])
            for i in kerb[~busy]:
                self._refresh_pedestrian(i, decided=True)

    def _wait_at_kerb(self, idx: np.ndarray) -> None:
        """Pedestrians ``idx`` stand at their kerb until the next recheck."""
        self._t[idx] = KERB_T_M
        self._speed_now[idx] = 0.0
        self._event_t[idx] = np.inf
        for i in idx.tolist():
            if i not in self._kerb_waiting:
                self._kerb_waiting.append(i)
        if idx.size:
            self._next_recheck = min(self._next_recheck, self.time_s + KERB_RECHECK_S)
            self._stall(idx)

    def _recheck_kerbs(self, ego: Ego) -> None:
        """Pedestrians waiting at kerbs look again: go if the crossing is clear."""
        idx = np.array(self._kerb_waiting, dtype=int)
        self._kerb_waiting = []
        self._next_recheck = np.inf
        if not idx.size:
            return
        busy = self._crossing_busy(idx, ego)
        for i in idx[~busy]:
            self._speed_now[i] = self._walk_speed[i]
            self._wait_since[i] = np.inf
            self._refresh_pedestrian(i, decided=True)
        self._wait_at_kerb(idx[busy])

    def _crossing_busy(self, idx: np.ndarray, ego: Ego) -> np.ndarray:
        """For pedestrians ``idx`` at a kerb, whether a car (or the ego) is close to the
        crossing ahead of them."""
        z, speed = np.append(self._z, ego[0]), np.append(self._v, ego[2])
        across = self._edge_dir[self._edge[idx]]  # the crosswalk runs across the road
        mid = self._edge_start[self._edge[idx]] + SIDEWALK_OFFSET_M * across
        local = (z - mid[:, None]) * across.conj()[:, None]  # real: across the road
        limit = self.VEHICLE_LENGTH_M / 2 + CROSSING_CLEAR_M + CROSSING_CLEAR_TIME_S * speed
        close = (np.abs(local.imag) < limit) & (np.abs(local.real) < SIDEWALK_OFFSET_M + 2.0)
        return close.any(axis=1)

    def _refresh_pedestrian(self, i: int, decided: bool = False) -> None:
        """Per-pedestrian copies of edge properties and its next event point (the kerb
        of a crosswalk it has not yet decided to cross, else the segment end)."""
        e = self._edge[i]
        self._dir[i] = self._edge_dir[e]
        self._base[i] = self._edge_start[e] + self._walk_offset[i] * 1j * self._edge_dir[e]
        self._plen[i] = self._edge_len[e]
        cross = self._edge_is_cross[e]
        if self._is_crossing[i] or (cross and decided):
            self.batch.forget_crossings()
        self._is_crossing[i] = cross and decided
        self._event_t[i] = KERB_T_M if cross and not decided else self._plen[i]

    # -- outputs ----------------------------------------------------------------------
    def vehicle_boxes(self) -> np.ndarray:
        """(n, 5) x [m], y [m], heading [rad], length [m], width [m] of every car."""
        n = self.n_vehicles
        if not n:
            return np.zeros((0, 5))
        return _vehicle_boxes(self._z, self.town.sample_headings[self._row])

    def pedestrian_dots(self) -> np.ndarray:
        """(m, 3) x [m], y [m], radius [m] of every pedestrian."""
        m = self.n_pedestrians
        if not m:
            return np.zeros((0, 3))
        return _pedestrian_dots(self._pz)

    def vehicle_speeds_ms(self) -> np.ndarray:
        """(n,) speed [m/s] of every car."""
        return self._v.copy() if self.n_vehicles else np.zeros(0)

    def slot_conflicts(self, connector: int) -> np.ndarray:
        """(n,) whether each car holds the junction slot (granted, or on it or just out of
        it) of a connector that conflicts with ``connector``, a connector of a node."""
        return self._conflict[connector, self._held] if self.n_vehicles else np.zeros(0, bool)

    @property
    def vehicle_lanes(self) -> np.ndarray:
        """(n,) lane number (``Town`` numbering) of every car, a copy."""
        return self._lane.copy() if self.n_vehicles else np.zeros(0, dtype=int)


@functools.cache
def _town_tables(town: Town) -> dict[str, Any]:
    """The lane graph, spawn slot and sidewalk tables of every ``Traffic`` in ``town``, as
    its attributes, built once per process and shared: their arrays are read-only."""
    tables = Traffic.__new__(Traffic)
    tables.town = town
    tables._sample_z = town.sample_points[:, 0] + 1j * town.sample_points[:, 1]
    tables._sample_u = np.exp(1j * town.sample_headings)
    # a car's path is its lane, next and next-but-one lanes back to back, as rows of
    # the sample table (a lane's last sample is the next one's first)
    tables._lane_rows = [np.arange(o, o + k - 1)
                         for o, k in zip(town.sample_offset, town.sample_count, strict=True)]
    tables._longest_path = max(
        len(tables._lane_rows[a]) + len(tables._lane_rows[b]) + len(tables._lane_rows[c])
        for a in range(len(town.lanes)) for b in town.successors[a]
        for c in town.successors[b])
    # sample steps from a car's centre to the points where it looks for the ego
    tables._lookahead_k = np.rint((Traffic.VEHICLE_LENGTH_M / 2 + EGO_LOOKAHEAD_STEP_M
                                   * np.arange(EGO_LOOKAHEAD_SAMPLES)) / SAMPLE_STEP_M
                                  ).astype(int)
    tables._build_lane_tables()
    tables._build_sidewalks()
    shared = {k: v for k, v in vars(tables).items() if k != "town"}
    for value in shared.values():
        for array in value if isinstance(value, list) else [value]:
            if isinstance(array, np.ndarray):
                array.flags.writeable = False
    return shared


def ego_state(position: np.ndarray, heading: float, speed_ms: float) -> Ego:
    """The ego as a traffic step sees it (``Ego``)."""
    return (complex(position[0], position[1]), complex(math.cos(heading), -math.sin(heading)),
            float(speed_ms))


def _vehicle_boxes(z: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """(..., 5) boxes of cars at ``z`` (x + iy [m]) with ``heading`` [rad]."""
    boxes = np.empty((*z.shape, 5))  # filled column by column: a third of np.stack's cost
    boxes[..., 0], boxes[..., 1], boxes[..., 2] = z.real, z.imag, heading
    boxes[..., 3], boxes[..., 4] = Traffic.VEHICLE_LENGTH_M, Traffic.VEHICLE_WIDTH_M
    return boxes


def _pedestrian_dots(z: np.ndarray) -> np.ndarray:
    """(..., 3) dots of pedestrians at ``z`` (x + iy [m])."""
    dots = np.empty((*z.shape, 3))
    dots[..., 0], dots[..., 1], dots[..., 2] = z.real, z.imag, Traffic.PEDESTRIAN_RADIUS_M
    return dots


def _steps_in(old: np.ndarray, new: np.ndarray, centre: np.ndarray,
              rotation: np.ndarray) -> np.ndarray:
    """Whether steps from ``old`` to ``new`` (x + iy [m]) end in the margin of car boxes
    at ``centre`` (``rotation`` turns into their frames) nearer the box than they began."""
    half_l, half_w = Traffic.VEHICLE_LENGTH_M / 2, Traffic.VEHICLE_WIDTH_M / 2

    def outside_m(z: np.ndarray) -> np.ndarray:  # along the box's axes, < 0 inside
        local = (z - centre) * rotation
        return np.maximum(np.abs(local.real) - half_l, np.abs(local.imag) - half_w)

    gap = outside_m(new)
    # 1e-9 m: a step along the box's side is no nearer, whatever the rounding
    return (gap < Traffic.PEDESTRIAN_RADIUS_M + PEDESTRIAN_BOX_MARGIN_M) & (
        gap < outside_m(old) - 1e-9)


_NOWHERE = 1e9 + 1e9j
"""Where the padding cars and pedestrians of a batch stand, far from everything [m]."""
_LANE_PAIR = np.arange(2)
_NO_EGO = -_NOWHERE
"""The ego of a town not stepped this time, far from everything, the padding too [m]."""

# per-car and per-pedestrian state that the batch steps, with its padding value
_VEHICLE_FIELDS: dict[str, tuple[type, float | complex]] = {
    "_lane": (int, 0), "_next": (int, 0), "_next2": (int, 0), "_s": (float, 0.0),
    "_v": (float, 0.0), "_len": (float, 0.0), "_len_next": (float, 0.0),
    "_vmax2": (float, 1.0), "_approach2": (float, 1.0), "_row0": (int, 0),
    # a stop line where it stands holds the padding still
    "_row_last": (int, 0), "_stop_s": (float, 0.0), "_event_s": (float, np.inf),
    "_row": (int, 0), "_z": (complex, _NOWHERE), "_u": (complex, 1.0),
}
_PEDESTRIAN_FIELDS: dict[str, tuple[type, float | complex]] = {
    "_edge": (int, 0), "_t": (float, 0.0), "_speed_now": (float, 0.0),
    "_event_t": (float, np.inf), "_base": (complex, _NOWHERE), "_dir": (complex, 1.0),
    "_pz": (complex, _NOWHERE), "_is_crossing": (bool, False),
}


class TrafficBatch:
    """The traffic of several towns stepped as one: the vectorised part of a step runs
    once over every town's cars and pedestrians, the per-agent events town by town.

    Each member's state arrays become views into rows of this batch's (row ``k`` is
    ``traffics[k]``, padded to the most cars and pedestrians of a member; the padding
    stands far away and never moves), so the per-town code reads and writes them in
    place. Every ``Traffic`` starts in a batch of its own; a new batch adopts it (its
    state copied over). Lanes, sample rows and sidewalk edges of the members' town models
    are numbered globally here: a member's local numbers plus its model's base.
    """

    def __init__(self, traffics: list[Traffic]) -> None:
        self.traffics = list(traffics)
        n_towns = len(self.traffics)
        models: dict[str, Traffic] = {}
        for traffic in self.traffics:
            models.setdefault(traffic.town.name, traffic)
        lane_base, row_base, edge_base = {}, {}, {}
        lanes = rows = edges = 0
        for name, traffic in models.items():
            lane_base[name], row_base[name], edge_base[name] = lanes, rows, edges
            lanes += traffic._no_lane
            rows += len(traffic._sample_z)
            edges += len(traffic._edge_len)
        self._no_lane, self._nowhere_row = lanes, rows  # the padding's lane and sample row
        tables = list(models.values())
        self._sample_z = np.concatenate([t._sample_z for t in tables] + [[_NOWHERE]])
        self._sample_u = np.concatenate([t._sample_u for t in tables] + [[1.0]])
        self._sample_headings = np.concatenate(
            [t.town.sample_headings for t in tables] + [[0.0]])
        self._edge_cross_lanes = np.concatenate(
            [t._edge_cross_lanes + lane_base[t.town.name] for t in tables])
        self._edge_cross_s = np.concatenate([t._edge_cross_s for t in tables])
        self._lookahead_k = tables[0]._lookahead_k
        width = self.n_cars = max(t.n_vehicles for t in self.traffics)
        self.n_walkers = max(t.n_pedestrians for t in self.traffics)
        shape = (n_towns, width)
        # a car's or crosswalk's lane as a row of _path_offsets_t seen as (towns x lanes, cars)
        self._lane_rows = np.arange(n_towns)[:, None] * (lanes + 1)
        self._lane_base = np.full(shape, self._no_lane) + self._lane_rows
        self._row_base = np.full(shape, self._nowhere_row)
        self._edge_base = np.zeros((n_towns, self.n_walkers), dtype=int)
        for k, traffic in enumerate(self.traffics):
            n, name = traffic.n_vehicles, traffic.town.name
            self._lane_base[k, :n] = lane_base[name] + self._lane_rows[k]
            self._row_base[k, :n] = row_base[name]
            self._edge_base[k, :traffic.n_pedestrians] = edge_base[name]
        fields = [(name, (n_towns, width), dtype, pad, lambda t: np.s_[:t.n_vehicles])
                  for name, (dtype, pad) in _VEHICLE_FIELDS.items()]
        fields += [(name, (n_towns, self.n_walkers), dtype, pad,
                    lambda t: np.s_[:t.n_pedestrians])
                   for name, (dtype, pad) in _PEDESTRIAN_FIELDS.items()]
        # _path_offsets_t[b, i] over the global lanes (inf off the car's own model) and
        # _path_rows[i, k], each model's as wide as its longest path
        fields.append(("_path_offsets_t", (n_towns, lanes + 1, width), float, np.inf,
                       lambda t: np.s_[lane_base[t.town.name]:lane_base[t.town.name]
                                       + t._no_lane, :t.n_vehicles]))
        fields.append(("_path_rows", (n_towns, width, max(t._longest_path for t in tables)),
                       int, 0, lambda t: np.s_[:t.n_vehicles, :t._longest_path]))
        for name, storage_shape, dtype, pad, own in fields:
            storage = np.full(storage_shape, pad, dtype=dtype)
            setattr(self, name, storage)
            for k, traffic in enumerate(self.traffics):
                view = storage[k][own(traffic)]
                if hasattr(traffic, name):  # adopted: its state so far comes along
                    view[...] = getattr(traffic, name)
                setattr(traffic, name, view)
        for k, traffic in enumerate(self.traffics):
            traffic.batch, traffic.batch_row = self, k
        self._town_col = np.arange(n_towns)[:, None]
        # flat views (towns x cars, towns x pedestrians): one-array gathers are the fast ones
        self._path_offsets_flat = self._path_offsets_t.reshape(n_towns * (lanes + 1), width)
        self._path_rows_flat = self._path_rows.reshape(n_towns * width,
                                                       self._path_rows.shape[2])
        self._car_town = np.repeat(np.arange(n_towns), width)
        self._flat = {name: getattr(self, name).reshape(-1) for name in (
            "_s", "_u", "_row_base", "_t", "_pz", "_base", "_dir", "_edge", "_edge_base")}
        self._crossers: tuple[np.ndarray, ...] | None = None
        # IDM rows: what is ahead on the lanes, the ego, the stop line
        self._gaps = np.full((3, n_towns, width), np.inf)
        self._obstacle_speeds = np.zeros((3, n_towns, width))
        self._ego_seen = False

    # -- stepping ---------------------------------------------------------------------
    def step(self, dt: float, rows: list[int], egos: list[Ego]) -> None:
        """Advance the members ``rows`` by ``dt`` [s], each around its ego (``egos``);
        the other members stand still."""
        ego_of = dict(zip(rows, egos, strict=True))
        for k in ego_of:
            traffic = self.traffics[k]
            if traffic.batch is not self:
                raise RuntimeError("a Traffic stepped through a batch that no longer holds it")
            if traffic.rng is None:
                raise RuntimeError("Traffic.step() before reset()")
            traffic.time_s += dt
        # every town's ego (centre, rotation, speed), one far away where a town stands
        state = np.array([ego_of.get(k, (_NO_EGO, 1.0, 0.0))
                          for k in range(len(self.traffics))], dtype=complex)
        ez, erot, ev = state[:, 0], state[:, 1], state[:, 2].real
        member = None  # every town steps; else which do
        if len(ego_of) < len(self.traffics):
            member = np.zeros(len(self.traffics), dtype=bool)
            member[rows] = True
        if self.n_cars:
            self._step_vehicles(dt, member, (ez, erot, ev), ego_of)
        if self.n_walkers:
            self._step_pedestrians(dt, member, (ez, erot), ego_of)

    # -- cars -------------------------------------------------------------------------
    def _step_vehicles(self, dt: float, member: np.ndarray | None,
                       egos: tuple[np.ndarray, np.ndarray, np.ndarray],
                       ego_of: dict[int, Ego]) -> None:
        """IDM along the lanes, then the events of the cars that passed an event point."""
        s, v = self._s, self._v
        # what is ahead along each car's path on the lane graph: the other cars of its
        # town and the pedestrians on crosswalks; d[k, j, i] is how far obstacle j is
        # ahead of car i in town k
        lanes, at, obstacle_v = self._lane + self._lane_base, s, v
        crossing = self._crossing_obstacles()
        if crossing is not None:
            lanes = np.concatenate((lanes, crossing[0]), axis=1)
            at = np.concatenate((s, crossing[1]), axis=1)
            obstacle_v = np.concatenate((v, np.zeros(crossing[1].shape)), axis=1)
        d = self._path_offsets_flat[lanes] + (at[:, :, None] - s[:, None, :])
        d[d <= 0.0] = np.inf  # behind, or itself
        gaps, speeds = self._gaps, self._obstacle_speeds
        np.subtract(d.min(axis=1), Traffic.VEHICLE_LENGTH_M, out=gaps[0])
        speeds[0] = obstacle_v[self._town_col, d.argmin(axis=1)]
        self._ego_gaps(egos)
        # the stop line unless the junction ahead gave a slot
        np.subtract(self._stop_s, s, out=gaps[2])
        # IDM against every obstacle, the most constraining one wins
        s_star = (v - speeds) * IDM_BRAKE_TERM_S2_M
        s_star += HEADWAY_S
        s_star *= v
        np.maximum(s_star, 0.0, out=s_star)
        s_star += MIN_GAP_M
        s_star /= np.maximum(gaps, 0.1)
        interaction = (s_star * s_star).max(axis=0)
        # the desired speed, lowered before a curved connector so as to reach it at its
        # turning speed braking at DECEL_MS2
        v_des2 = np.minimum(self._vmax2, self._approach2 - (2.0 * DECEL_MS2) * s)
        free = v * v / v_des2
        acc = ACCEL_MS2 - ACCEL_MS2 * (free * free + interaction)  # <= ACCEL_MS2
        v_new = v + np.maximum(acc, -MAX_DECEL_MS2) * dt
        # never closer than SAFETY_GAP_M to anything detected, even if braking falls
        # short (semi-implicit Euler: the step is taken at the new speed)
        room = gaps.min(axis=0) - SAFETY_GAP_M
        np.minimum(v_new, room * (1.0 / dt), out=v_new)
        np.maximum(v_new, 0.0, out=v_new)
        ds = v_new * dt
        if member is not None:  # the towns left out stand still
            ds[~member] = 0.0
            v_new[~member] = v[~member]
        s += ds
        v[...] = v_new
        passed = (s >= self._event_s).any(axis=1)
        for k in ego_of:
            traffic = self.traffics[k]
            if traffic.n_vehicles and (passed[k] or traffic.time_s >= traffic._next_timer):
                traffic._vehicle_events()
        self.update_vehicle_poses()

    def _crossing_obstacles(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Lanes (rows of ``_path_offsets_flat``) and s [m] (town, obstacle) where
        crossing pedestrians block cars, padded with points that no car sees; None if no
        pedestrian crosses."""
        walker, _, cols, lanes, cross_s = self._crossing_table()
        if not walker.size:
            return None
        occupied = np.abs(self._flat["_t"][walker, None] - CROSS_LANE_T_M) < (
            PEDESTRIAN_CORRIDOR_M)
        # a lane not occupied gets a point far behind every car, which cars ignore
        s = np.full(lanes.shape, -1e9)
        s.reshape(-1)[cols] = np.where(occupied, cross_s, -1e9)
        return lanes, s

    def forget_crossings(self) -> None:
        """A pedestrian stepped onto or off a crosswalk: who crosses where is looked up
        again at the next step (``_crossing_table``)."""
        self._crossers = None

    def _crossing_table(self) -> tuple[np.ndarray, ...]:
        """The pedestrians allowed onto a crosswalk (flat indices, their towns), where
        their two lanes go among their town's obstacles (flat indices into ``lanes``),
        ``lanes`` (town, obstacle) and each one's s on its two lanes [m]; kept until a
        pedestrian's edge changes (``Traffic._refresh_pedestrian``)."""
        if self._crossers is None:
            walker = np.flatnonzero(self._is_crossing)
            town = walker // max(self.n_walkers, 1)
            edge = self._flat["_edge"][walker] + self._flat["_edge_base"][walker]
            # each town's crossing pedestrians one after the other (walker is sorted)
            rank = np.arange(town.size) - np.searchsorted(town, town)
            width = 2 * rank.max() + 2 if town.size else 0
            cols = (town * width + 2 * rank)[:, None] + _LANE_PAIR
            lanes = np.full((len(self.traffics), width), self._no_lane) + self._lane_rows
            lanes.reshape(-1)[cols] = self._edge_cross_lanes[edge] + self._lane_rows[town]
            # placed so that a car stops as if behind a car there, with room for the
            # pedestrian's radius and its step aside
            shift = Traffic.VEHICLE_LENGTH_M / 2 - Traffic.PEDESTRIAN_RADIUS_M - WALK_OFFSET_M
            self._crossers = walker, town, cols, lanes, self._edge_cross_s[edge] + shift
        return self._crossers

    def _ego_gaps(self, egos: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        """IDM's ego row: the gap [m] from each car's front to its town's ego along the
        car's path and the ego's speed along the car's heading [m/s] (inf and 0 off the
        path)."""
        ez, erot, ev = egos
        gaps, speeds = self._gaps[1], self._obstacle_speeds[1]
        if self._ego_seen:
            gaps[...] = np.inf
            speeds[...] = 0.0
            self._ego_seen = False
        half = Traffic.VEHICLE_LENGTH_M / 2
        reach = half + EGO_LOOKAHEAD_STEP_M * EGO_LOOKAHEAD_SAMPLES + 3.0
        near = np.flatnonzero(np.abs(self._z - ez[:, None]) < reach)  # towns x cars
        if not near.size:
            return
        town = self._car_town[near]
        # the path points from each near car's front bumper on
        k0 = (self._flat["_s"][near] * (1.0 / SAMPLE_STEP_M) + 0.5).astype(int)
        rows = self._path_rows_flat[near[:, None], k0[:, None] + self._lookahead_k]
        rows += self._flat["_row_base"][near, None]
        local = (self._sample_z[rows] - ez[town, None]) * erot[town, None]
        hit = ((np.abs(local.real) < half + EGO_CLEARANCE_M)
               & (np.abs(local.imag) < Traffic.VEHICLE_WIDTH_M / 2 + EGO_CLEARANCE_M))
        blocked = hit.any(axis=1)
        if blocked.any():
            self._ego_seen = True
            on, town = near[blocked], town[blocked]
            # the ego may reach back to the point before the first one it blocks
            first = hit[blocked].argmax(axis=1)
            gaps.reshape(-1)[on] = np.maximum(first - 1, 0) * EGO_LOOKAHEAD_STEP_M
            # cos of the heading difference: Re(u_car * exp(-i ego heading))
            speeds.reshape(-1)[on] = ev[town] * (self._flat["_u"][on] * erot[town]).real

    def update_vehicle_poses(self) -> None:
        """Centres and heading unit vectors of the cars from their lane positions."""
        np.minimum(self._row0 + (self._s * (1.0 / SAMPLE_STEP_M) + 0.5).astype(int),
                   self._row_last, out=self._row)
        row = self._row + self._row_base
        # mode="clip" (the rows are in range) writes straight into out, unbuffered
        np.take(self._sample_z, row, out=self._z, mode="clip")
        np.take(self._sample_u, row, out=self._u, mode="clip")

    # -- pedestrians --------------------------------------------------------------------
    def _step_pedestrians(self, dt: float, member: np.ndarray | None,
                          egos: tuple[np.ndarray, np.ndarray], ego_of: dict[int, Ego]) -> None:
        """Walk on, except into a car box or onto a busy crossing; then the events."""
        t_before = self._t.copy()
        t_new = self._t + self._speed_now * dt  # the padding's speed is 0
        if member is not None:  # the towns left out stand still
            t_new[~member] = t_before[~member]
        hits = self._box_hits(t_new, member, egos)
        self._t[...] = t_new
        members = [(k, self.traffics[k]) for k in ego_of]
        for k, traffic in members:
            hit = hits.get(k, set())
            if hit or traffic._box_blocked:
                traffic._block(hit, t_before[k])
            if traffic.time_s >= traffic._next_recheck:
                traffic._recheck_kerbs(ego_of[k])
        arrived = (self._t > self._event_t).any(axis=1)
        for k, traffic in members:
            if arrived[k]:
                traffic._pedestrian_events(np.flatnonzero(traffic._t > traffic._event_t),
                                           ego_of[k])
        self.update_pedestrian_positions()

    def _box_hits(self, t_new: np.ndarray, member: np.ndarray | None,
                  egos: tuple[np.ndarray, np.ndarray]) -> dict[int, set[int]]:
        """For each member town, the pedestrians whose next step would take them into a
        car box's margin or deeper into it: the ego's anywhere, the other cars' on
        crosswalks (the only place pedestrians meet them). One that a car pulled up close
        to may still step along or away from it, else the two would wait for each other
        for ever."""
        ez, erot = egos
        reach = (Traffic.VEHICLE_LENGTH_M / 2 + Traffic.PEDESTRIAN_RADIUS_M
                 + PEDESTRIAN_BOX_MARGIN_M)
        # flat (towns x pedestrians) views
        pz, base, direction = self._flat["_pz"], self._flat["_base"], self._flat["_dir"]
        t_new = t_new.reshape(-1)
        found: list[np.ndarray] = []
        near = np.flatnonzero(np.abs(self._pz - ez[:, None]) < reach + 1.0)
        if near.size:
            town = near // self.n_walkers
            new = base[near] + t_new[near] * direction[near]
            found.append(near[_steps_in(pz[near], new, ez[town], erot[town])])
        walker, town = self._crossing_table()[:2]
        if member is not None:
            walker, town = walker[member[town]], town[member[town]]
        if walker.size and self.n_cars:
            close = np.abs(pz[walker, None] - self._z[town]) < reach + 1.0
            if close.any():
                p, car = np.nonzero(close)
                walker, town = walker[p], town[p]
                new = base[walker] + t_new[walker] * direction[walker]
                inside = _steps_in(pz[walker], new, self._z[town, car],
                                   self._u[town, car].conj())
                found.append(walker[inside])
        hits: dict[int, set[int]] = {}
        for flat in found:
            for k, i in zip(*divmod(flat, self.n_walkers), strict=True):
                hits.setdefault(int(k), set()).add(int(i))
        return hits

    def update_pedestrian_positions(self) -> None:
        """The pedestrians' positions from their edges."""
        np.multiply(self._t, self._dir, out=self._pz)
        self._pz += self._base

    # -- outputs ----------------------------------------------------------------------
    def agents(self) -> tuple[np.ndarray, np.ndarray]:
        """(towns, cars, 5) ``Traffic.vehicle_boxes`` and (towns, pedestrians, 3)
        ``Traffic.pedestrian_dots`` of every member, padded: row ``k`` of member ``k``
        ends at its counts."""
        return (_vehicle_boxes(self._z, self._sample_headings[self._row + self._row_base]),
                _pedestrian_dots(self._pz))
