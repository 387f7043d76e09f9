"""Traffic of the ``navigation_dynamic`` task: lane-following cars and walking pedestrians.

Everything lives in flat numpy arrays and is updated in a handful of vectorised
operations per step; Python loops only run for rare events (a car reaching the end of its
lane, a pedestrian reaching the end of a sidewalk segment, a junction handing out a
crossing slot).

Cars
    Each car has a lane, a position ``s`` along it [m] and a speed [m/s], and has already
    drawn the next two lanes of its path at random among the successors, so it turns at
    intersections. Its acceleration is IDM's towards a desired speed of 25-30 km/h
    (lower in turns) behind the nearest of four obstacles: the car ahead along the lane
    graph, a pedestrian on a crosswalk of its path, the ego on its path and, while it
    holds no slot for the junction ahead, the stop line. A junction grants slots first
    come first served to the first car of each incoming lane: a slot for a connector is
    free while no car is on (or holds a slot for) a connector whose centre line comes
    within ``CONFLICT_DISTANCE_M`` of it. Cars coming from the same lane never conflict
    (they follow each other), so a junction serves one platoon after another, and
    crossing moves that do not touch (opposite right turns, opposite straights) share it.
    Time-outs keep a stuck car from holding a slot forever and a stuck request from
    blocking later ones forever. The ego obeys none of this, so cars check their path
    against its box instead.

Pedestrians
    Walk at 1.0-1.6 m/s on a graph of sidewalk centre lines (along both sides of every
    road, joined around the node corners) and crosswalks across every road end, just
    outside the node square; at the end of a segment they take a random next one. They
    wait at the kerb while a car is close to the crossing, never step into a car's box
    and turn back after waiting too long, so no one waits forever.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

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
"""Range of the per-car desired speed on straight roads [km/h]."""
ACCEL_MS2 = 1.5
"""IDM maximum (comfortable) acceleration [m/s^2]."""
DECEL_MS2 = 2.0
"""IDM comfortable deceleration [m/s^2], also used to slow down before a turn."""
MAX_DECEL_MS2 = 9.0
"""Emergency braking limit [m/s^2]."""
MIN_GAP_M = 2.5
"""IDM bumper-to-bumper gap at standstill [m]."""
HEADWAY_S = 1.2
"""IDM time headway [s]."""
TURN_LATERAL_ACCEL_MS2 = 2.5
"""Lateral acceleration the speed in a curved connector is limited to [m/s^2]."""
IDM_BRAKE_TERM_S2_M = 1.0 / (2.0 * np.sqrt(ACCEL_MS2 * DECEL_MS2))
"""The factor of speed x closing speed in IDM's desired gap [s^2/m]."""
SAFETY_GAP_M = 0.5
"""A car never moves closer than this to a detected obstacle, whatever IDM says [m]."""
CROSSWALK_FROM_NODE_M = NODE_HALF_SIZE_M + 2.0
"""Distance of a crosswalk's centre line from its node's centre [m] (on the road lanes)."""
STOP_OBSTACLE_BEFORE_END_M = CROSSWALK_FROM_NODE_M - NODE_HALF_SIZE_M
"""A car without a junction slot treats a point this far before its lane's end as a
stopped car, so with ``MIN_GAP_M`` it stops before the crosswalk [m]."""
REQUEST_DISTANCE_M = 30.0
"""The first car of a lane asks for a junction slot this far before the lane end [m]."""
CONFLICT_DISTANCE_M = 3.0
"""Connectors of a node whose centre lines come closer than this conflict [m]
(crossings and merges are at 0 m, opposite left turns at 2.6 m, opposite lanes at 4 m)."""
GRANT_TIMEOUT_S = 8.0
"""A slot not used (the car still before the stop line) for this long is withdrawn [s]."""
REQUEST_TIMEOUT_S = 20.0
"""A request waiting this long no longer yields to earlier conflicting requests [s]."""
EGO_LOOKAHEAD_STEP_M = 1.5
EGO_LOOKAHEAD_SAMPLES = 18
"""A car checks the ego box at this many points of its path, from its front bumper on."""
EGO_CLEARANCE_M = 1.4
"""A path point this close to the ego box blocks the car (half car width + margin) [m]."""
PEDESTRIAN_CORRIDOR_M = 1.8
"""A crossing pedestrian this close to a lane centre line is an obstacle on that lane [m]."""

# -- pedestrians ------------------------------------------------------------------------
WALK_SPEED_MS = (1.0, 1.6)
SIDEWALK_OFFSET_M = LANE_WIDTH_M + SIDEWALK_WIDTH_M / 2
"""Lateral distance of a sidewalk centre line from its road's centre line [m]."""
WALK_OFFSET_M = 0.3
"""Pedestrians keep up to this far to either side of the sidewalk centre line [m]."""
KERB_T_M = 1.0
"""Where a pedestrian waits on a crosswalk segment, from its kerb end (still on the
sidewalk, 0.5 m from the road edge) [m]."""
CROSSING_CLEAR_M = 8.0
"""A pedestrian waits at the kerb while a car is closer than this to the crossing, plus
one second at the car's speed [m]."""
CROSSING_CLEAR_TIME_S = 1.0
PEDESTRIAN_BOX_MARGIN_M = 0.2
"""A pedestrian does not step closer than this to a car box [m]."""
KERB_RECHECK_S = 0.5
"""A pedestrian waiting at a kerb looks again after this long [s]."""
TURN_BACK_AFTER_S = 6.0
"""A pedestrian that could not move for this long turns round [s]."""
ARC_PIECES = 6
"""Straight pieces of a sidewalk arc around the outside of a corner node."""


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
            to kerb (each crosswalk is about ``SIDEWALK_WIDTH_M`` wide).
        rng: the generator given to the last ``reset``, drawn from for the random turns.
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
        self._build_lane_tables()
        self._build_sidewalks()

    # -- static tables ----------------------------------------------------------------
    def _build_lane_tables(self) -> None:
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
        # on another by their s difference until they part
        pred = [tuple(p) if c else (i,) for i, (p, c) in
                enumerate(zip(town.predecessors, town.is_connector, strict=True))]
        same_start = np.array([[pa == pb for pb in pred] for pa in pred])
        # _path_offset[a, b]: s on lane b minus this is the distance along the lane graph
        # from s = 0 of lane a (inf where b does not start with or right after a)
        offset = np.full((n, n), np.inf)
        offset[same_start] = 0.0
        for a, succ in enumerate(town.successors):
            offset[a, succ] = self._lane_len[a]
        self._path_offset = offset
        turn = np.abs(np.array(town.lane_turn))
        curved = turn > 0.1
        radius = np.where(curved, self._lane_len / np.maximum(turn, 1e-9), np.inf)
        self._lane_vmax = np.sqrt(TURN_LATERAL_ACCEL_MS2 * radius)
        # one extra row and column (index n, "no lane") that conflicts with nothing
        conflict = np.zeros((n + 1, n + 1), dtype=bool)
        step = town.sample_offset, town.sample_count
        for node in town.layout.nodes:
            lanes = [i for i, ln in enumerate(town.lane_node) if ln == node]
            pts = [town.sample_points[step[0][i]:step[0][i] + step[1][i]] for i in lanes]
            for ia, a in enumerate(lanes):
                for ib in range(ia + 1, len(lanes)):
                    b = lanes[ib]
                    if same_start[a, b]:
                        continue
                    d2 = np.sum((pts[ia][:, None] - pts[ib][None]) ** 2, axis=-1).min()
                    conflict[a, b] = conflict[b, a] = d2 < CONFLICT_DISTANCE_M**2
        self._conflict = conflict
        self._no_lane = n
        # spawn slots every 12 m on road lanes, clear of the lane ends
        lanes, s = [], []
        for lane in np.flatnonzero(self._lane_is_road):
            ss = np.arange(6.0, self._lane_len[lane] - 12.0 + 1e-9, 12.0)
            lanes.append(np.full(len(ss), lane))
            s.append(ss)
        self._slot_lane = np.concatenate(lanes)
        self._slot_s = np.concatenate(s)
        self._slot_xy = town.pose_on_lane(self._slot_lane, self._slot_s)[0]

    def _build_sidewalks(self) -> None:
        """The pedestrian graph: directed straight segments between merged vertices."""
        town = self.town
        nodes = town.node_positions
        vertices: dict[tuple[float, float], int] = {}
        segments: list[tuple[int, int, tuple[int, int, float, float] | None]] = []
        points: list[np.ndarray] = []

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
        start_a, end_a = np.array(start), np.array(end)
        length = np.linalg.norm(end_a - start_a, axis=1)
        direction = (end_a - start_a) / length[:, None]
        self._edge_start = start_a
        self._edge_dir = direction
        self._edge_right = np.stack([-direction[:, 1], direction[:, 0]], axis=1)
        self._edge_len = length
        self._edge_cross_lanes = np.array(cross_lanes)
        self._edge_cross_s = np.array(cross_s)
        self._edge_is_cross = self._edge_cross_lanes[:, 0] != self._no_lane
        # where along a crosswalk edge the two lane centre lines are
        self._cross_lane_t = np.array([w - LANE_WIDTH_M / 2, w + LANE_WIDTH_M / 2])
        # successors: edges leaving the end vertex, except walking straight back
        seg_v = [(v0, v1) for v0, v1, _ in segments]
        ends = [v for v0, v1 in seg_v for v in (v1, v0)]
        starts = [v for v0, v1 in seg_v for v in (v0, v1)]
        leaving: dict[int, list[int]] = {}
        for e, v in enumerate(starts):
            leaving.setdefault(v, []).append(e)
        succ = []
        for e, v in enumerate(ends):
            options = [f for f in leaving.get(v, []) if f != e ^ 1]
            succ.append(options or [e ^ 1])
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
            elif abs(gap - np.pi) < 1e-3:  # straight on past a T or through node
                polyline([kerb_a, kerb_b])
            elif abs(gap - 3 * np.pi / 2) < 1e-3:
                # outside of a corner: around the paved left-turn arc, centred on the
                # inner corner of the node square
                centre = p + h * (ua + ub)
                radius = h + w
                phase = np.arctan2(-ub[1], -ub[0]) + np.linspace(0, np.pi / 2, ARC_PIECES + 1)
                arc = centre + radius * np.stack([np.cos(phase), np.sin(phase)], axis=1)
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
        [m] of a point of ``keep_clear`` ((k, 2) [m], e.g. the ego start).

        Args:
            rng: the generator of this episode, kept for the random turns.
            keep_clear: (k, 2) positions [m] to keep clear.
            clear_radius_m: clearance around them [m].

        Raises:
            ValueError: the town has too few free spawn places for the counts.
        """
        self.rng = rng
        self.time_s = 0.0
        clear = np.asarray(keep_clear, dtype=float).reshape(-1, 2)
        self._spawn_vehicles(rng, clear, clear_radius_m)
        self._spawn_pedestrians(rng, clear, clear_radius_m)

    @staticmethod
    def _far_from(points: np.ndarray, clear: np.ndarray, radius: float) -> np.ndarray:
        d2 = np.sum((points[:, None] - clear[None]) ** 2, axis=-1)
        return np.all(d2 >= radius**2, axis=1)

    def _spawn_vehicles(self, rng: np.random.Generator, clear: np.ndarray,
                        radius: float) -> None:
        n = self.n_vehicles
        # slots are 12 m apart and jitter by 1 m either way: >= 10 m between cars
        free = np.flatnonzero(self._far_from(self._slot_xy, clear, radius + 1.0))
        if len(free) < n:
            raise ValueError(f"{self.town.name} has {len(free)} free places for {n} vehicles")
        pick = rng.choice(free, size=n, replace=False)
        self._lane = self._slot_lane[pick].astype(int)
        self._s = self._slot_s[pick] + rng.uniform(-1.0, 1.0, n)
        self._v0 = rng.uniform(*DESIRED_SPEED_KMH, n) / 3.6
        self._v = rng.uniform(0.0, 1.0, n) * self._v0
        self._next = self._random_successors(rng, self._lane)
        self._next2 = self._random_successors(rng, self._next)
        self._prev = np.full(n, self._no_lane)
        self._granted = np.zeros(n, dtype=bool)
        self._grant_time = np.zeros(n)
        self._request_time = np.full(n, np.inf)
        # IDM columns: the car ahead, the ego, the nearest static obstacle (speed 0)
        self._gaps = np.empty((n, 3))
        self._obstacle_speeds = np.zeros((n, 3))
        self._refresh_lane_cache()
        self._vehicle_events()
        self._update_vehicle_poses()

    def _random_successors(self, rng: np.random.Generator, lanes: np.ndarray) -> np.ndarray:
        k = (rng.random(len(lanes)) * self._succ_count[lanes]).astype(int)
        return self._succ[lanes, k]

    def _spawn_pedestrians(self, rng: np.random.Generator, clear: np.ndarray,
                           radius: float) -> None:
        m = self.n_pedestrians
        walk = np.flatnonzero(~self._edge_is_cross)
        weight = self._edge_len[walk] / self._edge_len[walk].sum()
        edges, ts = [], []
        for _ in range(100):
            e = rng.choice(walk, size=2 * m + 8, p=weight)
            t = rng.uniform(0.0, 1.0, len(e)) * self._edge_len[e]
            pos = self._edge_start[e] + t[:, None] * self._edge_dir[e]
            ok = self._far_from(pos, clear, radius + WALK_OFFSET_M)
            edges.append(e[ok])
            ts.append(t[ok])
            if sum(len(x) for x in edges) >= m:
                break
        else:
            raise ValueError(f"{self.town.name} has no free sidewalk for {m} pedestrians")
        self._edge = np.concatenate(edges)[:m]
        self._t = np.concatenate(ts)[:m]
        self._walk_speed = rng.uniform(*WALK_SPEED_MS, m)
        self._walk_offset = rng.uniform(-WALK_OFFSET_M, WALK_OFFSET_M, m)
        self._wait_since = np.full(m, np.inf)
        self._recheck_time = np.zeros(m)
        self._box_blocked = np.empty(0, dtype=int)
        self._refresh_edges(np.arange(m))
        self._pxy = self._base + self._t[:, None] * self._dir
        self._update_crossing_obstacles()

    # -- stepping ---------------------------------------------------------------------
    def step(self, dt: float, ego_position: np.ndarray, ego_heading: float,
             ego_speed_ms: float) -> None:
        """Advance everything by ``dt`` [s] around the ego at ``ego_position`` [m].

        Args:
            dt: time step [s].
            ego_position: (2,) centre of the ego's 4.5 m x 2 m box [m].
            ego_heading: its heading [rad].
            ego_speed_ms: its speed [m/s].
        """
        if self.rng is None:
            raise RuntimeError("Traffic.step() before reset()")
        self.time_s += dt
        ego = (float(ego_position[0]), float(ego_position[1]), float(np.cos(ego_heading)),
               float(np.sin(ego_heading)), float(ego_speed_ms))
        if self.n_vehicles:
            self._step_vehicles(dt, ego)
        if self.n_pedestrians:
            self._step_pedestrians(dt, ego)

    # -- cars -------------------------------------------------------------------------
    def _step_vehicles(self, dt: float, ego: tuple[float, float, float, float, float]) -> None:
        s, v = self._s, self._v
        gaps, speeds = self._gaps, self._obstacle_speeds
        # the car ahead along this car's path on the lane graph
        d = self._path_offsets[:, self._lane] + (s - s[:, None])
        d[d <= 0.0] = np.inf  # behind, or itself
        lead = d.argmin(axis=1)
        gaps[:, 0] = d.min(axis=1) - self.VEHICLE_LENGTH_M
        speeds[:, 0] = v[lead]
        gaps[:, 1], speeds[:, 1] = self._ego_gaps(ego)
        # the stop line unless the junction ahead gave a slot, and crossing pedestrians
        gaps[:, 2] = self._stop_s - s
        if self._cross_obstacle_lane.size:
            dp = self._path_offsets[:, self._cross_obstacle_lane] + (
                self._cross_obstacle_s - s[:, None])
            dp[dp <= 0.0] = np.inf
            # from the front bumper to the pedestrian's edge, which may step aside
            reach = self.VEHICLE_LENGTH_M / 2 + self.PEDESTRIAN_RADIUS_M + WALK_OFFSET_M
            np.minimum(gaps[:, 2], dp.min(axis=1) - reach, out=gaps[:, 2])
        # IDM against every obstacle, the most constraining one wins
        vc = v[:, None]
        s_star = np.maximum(vc * (HEADWAY_S + (vc - speeds) * IDM_BRAKE_TERM_S2_M), 0.0)
        s_star += MIN_GAP_M
        interaction = np.max((s_star / np.maximum(gaps, 0.1)) ** 2, axis=1)
        # the desired speed, lowered before a curved connector so as to enter it at its
        # turning speed after braking at DECEL_MS2
        v_des2 = np.minimum(self._vmax2, self._approach2 - (2.0 * DECEL_MS2) * s)
        acc = ACCEL_MS2 * (1.0 - (v * v / v_des2) ** 2 - interaction)
        np.clip(acc, -MAX_DECEL_MS2, ACCEL_MS2, out=acc)
        v_new = np.maximum(v + acc * dt, 0.0)
        # never closer than SAFETY_GAP_M to anything detected, even if braking falls short
        ds = np.minimum((v + v_new) * (0.5 * dt),
                        np.maximum(gaps.min(axis=1) - SAFETY_GAP_M, 0.0))
        self._v = np.minimum(v_new, ds / dt)
        s += ds
        if self.time_s >= self._next_timer or (s >= self._event_s).any():
            self._vehicle_events()
        self._update_vehicle_poses()

    def _ego_gaps(self, ego: tuple[float, float, float, float, float]
                  ) -> tuple[np.ndarray, np.ndarray]:
        """Gap [m] from each car's front to the ego along the car's path, and the ego's
        speed along the car's heading [m/s] (inf and 0 where the ego is not on the path)."""
        ex, ey, ec, es, ev = ego
        n = self.n_vehicles
        gap, speed = np.full(n, np.inf), np.zeros(n)
        half = self.VEHICLE_LENGTH_M / 2
        reach = half + EGO_LOOKAHEAD_STEP_M * EGO_LOOKAHEAD_SAMPLES + 3.0
        near = np.flatnonzero(np.abs(self._xy - (ex, ey)).max(axis=1) < reach)
        if not near.size:
            return gap, speed
        town = self.town
        # points of each near car's path, lane by lane: this one, the next, the one after
        ahead = half + EGO_LOOKAHEAD_STEP_M * np.arange(EGO_LOOKAHEAD_SAMPLES)
        sk = self._s[near, None] + ahead
        length, length_next = self._len[near, None], self._len_next[near, None]
        on_lane, on_next = sk < length, sk < length + length_next
        lanes = np.where(on_lane, self._lane[near, None],
                         np.where(on_next, self._next[near, None], self._next2[near, None]))
        sk = np.where(on_lane, sk, np.where(on_next, sk - length, sk - length - length_next))
        k = np.minimum(np.rint(sk / SAMPLE_STEP_M).astype(int), town.sample_count[lanes] - 1)
        pts = town.sample_points[town.sample_offset[lanes] + k]
        dx, dy = pts[..., 0] - ex, pts[..., 1] - ey
        hit = ((np.abs(dx * ec + dy * es) < half + EGO_CLEARANCE_M)
               & (np.abs(dy * ec - dx * es) < self.VEHICLE_WIDTH_M / 2 + EGO_CLEARANCE_M))
        blocked = hit.any(axis=1)
        # the ego may reach back to the point before the first one it blocks
        first = hit.argmax(axis=1)
        gap[near] = np.where(blocked, np.maximum(first - 1, 0) * EGO_LOOKAHEAD_STEP_M, np.inf)
        h = self._heading[near]
        speed[near] = ev * (np.cos(h) * ec + np.sin(h) * es)
        return gap, speed

    def _vehicle_events(self) -> None:
        """Everything discrete (rare): lane changes, junction slots, per-lane caches."""
        half = self.VEHICLE_LENGTH_M / 2
        over = np.flatnonzero(self._s >= self._lane_len[self._lane])
        for i in over:
            while self._s[i] >= self._lane_len[self._lane[i]]:
                self._s[i] -= self._lane_len[self._lane[i]]
                self._prev[i] = self._lane[i]
                self._lane[i] = self._next[i]
                self._next[i] = self._next2[i]
                after = int(self._next[i])
                self._next2[i] = self._succ[after, self.rng.integers(self._succ_count[after])]
                # a slot is used up on entering the node; the next road asks anew
                self._granted[i] = False
                self._request_time[i] = np.inf
        lane, s = self._lane, self._s
        on_road = self._lane_is_road[lane]
        # a car that left a connector holds it until its rear is out of the node
        release_s = half + 0.5
        self._prev[on_road & (s >= release_s)] = self._no_lane
        self._prev[~on_road] = self._no_lane
        if len(over):
            self._refresh_lane_cache()
        self._update_slots(on_road)
        length = self._len
        request_s = length - REQUEST_DISTANCE_M
        self._stop_s = np.where(on_road & ~self._granted,
                                length - STOP_OBSTACLE_BEFORE_END_M - half, np.inf)
        event = length.copy()
        holding = self._prev != self._no_lane
        event[holding] = release_s
        asking = on_road & np.isinf(self._request_time) & (s < request_s)
        event[asking] = np.minimum(event[asking], request_s[asking])
        self._event_s = event

    def _refresh_lane_cache(self) -> None:
        """Per-car copies of lane properties, refreshed when a car changes lanes."""
        lane, nxt = self._lane, self._next
        n = self.n_vehicles
        self._len = self._lane_len[lane]
        self._len_next = self._lane_len[nxt]
        self._vmax2 = np.minimum(self._v0, self._lane_vmax[lane]) ** 2
        self._approach2 = self._lane_vmax[nxt] ** 2 + 2.0 * DECEL_MS2 * self._len
        row = self.town.sample_offset[lane]
        self._row0, self._row_last = row, row + self.town.sample_count[lane] - 1
        # _path_offsets[i, b]: s on lane b minus this is the distance along car i's path
        # from its lane's start (lanes it does not reach: inf)
        offsets = self._path_offset[lane]
        ar = np.arange(n)
        offsets[ar, self._next2] = np.minimum(offsets[ar, self._next2],
                                              self._len + self._len_next)
        self._path_offsets = offsets

    def _update_slots(self, on_road: np.ndarray) -> None:
        """Junction slots: requests, withdrawals of unused slots, first-come grants."""
        now = self.time_s
        half = self.VEHICLE_LENGTH_M / 2
        lane, nxt, s = self._lane, self._next, self._s
        granted, request = self._granted, self._request_time
        rem = self._len - s
        can_stop = rem - STOP_OBSTACLE_BEFORE_END_M - half > 1.0
        stale = granted & on_road & (now - self._grant_time >= GRANT_TIMEOUT_S)
        # e.g. stuck behind the ego: let the others go and ask again; a car that can
        # no longer stop keeps its slot for another while
        granted[stale & can_stop] = False
        request[stale & can_stop] = now
        self._grant_time[stale & ~can_stop] = now
        ahead = ((lane == lane[:, None]) & (s > s[:, None])).any(axis=1)
        waiting = on_road & ~ahead & (rem < REQUEST_DISTANCE_M) & ~granted
        request[waiting & np.isinf(request)] = now
        w = np.flatnonzero(waiting)
        if len(w):
            # connectors in use: cars on them, cars whose rear is still in one and cars
            # holding a slot for one
            held = np.where(~on_road, lane, np.where(self._prev != self._no_lane, self._prev,
                                                     np.where(granted, nxt, self._no_lane)))
            wanted = nxt[w]
            blocked = self._conflict[wanted[:, None], held].any(axis=1)
            rw = request[w]
            earlier = (rw < rw[:, None]) | ((rw == rw[:, None]) & (w < w[:, None]))
            blocked |= ((self._conflict[wanted[:, None], wanted] & earlier).any(axis=1)
                        & (now - rw < REQUEST_TIMEOUT_S))
            taken: list[int] = []
            # only timed-out requests can conflict among these: grant in request order
            go = w[~blocked]
            for i in go[np.lexsort((go, request[go]))]:
                if not self._conflict[nxt[i], taken].any():
                    taken.append(int(nxt[i]))
                    granted[i] = True
                    self._grant_time[i] = now
        # when to look again if no car reaches an event point first
        timers = np.concatenate([self._grant_time[granted & on_road] + GRANT_TIMEOUT_S,
                                 request[waiting & ~granted] + REQUEST_TIMEOUT_S])
        timers = timers[timers > now]
        self._next_timer = float(timers.min()) if timers.size else np.inf

    def _update_vehicle_poses(self) -> None:
        row = np.minimum(self._row0 + (self._s * (1.0 / SAMPLE_STEP_M) + 0.5).astype(int),
                         self._row_last)
        self._xy = self.town.sample_points[row]
        self._heading = self.town.sample_headings[row]

    # -- pedestrians --------------------------------------------------------------------
    def _refresh_edges(self, idx: np.ndarray) -> None:
        """Per-pedestrian copies of edge properties for pedestrians ``idx``."""
        e = self._edge[idx]
        if idx.size == self.n_pedestrians:  # all of them: allocate
            self._dir = self._edge_dir[e]
            self._base = self._edge_start[e] + self._walk_offset[:, None] * self._edge_right[e]
            self._plen = self._edge_len[e]
            self._pcross = self._edge_is_cross[e]
            self._event_t = np.empty(self.n_pedestrians)
        else:
            self._dir[idx] = self._edge_dir[e]
            self._base[idx] = (self._edge_start[e]
                               + self._walk_offset[idx, None] * self._edge_right[e])
            self._plen[idx] = self._edge_len[e]
            self._pcross[idx] = self._edge_is_cross[e]
        # the next point where something happens: the kerb of a crosswalk, or the end
        at_kerb = self._pcross[idx] & (self._t[idx] <= KERB_T_M)
        self._event_t[idx] = np.where(at_kerb, KERB_T_M, self._plen[idx])
        self._crossing = np.flatnonzero(self._pcross & (self._t > KERB_T_M))

    def _step_pedestrians(self, dt: float, ego: tuple[float, float, float, float, float]
                          ) -> None:
        t = self._t
        t_new = t + self._walk_speed * dt
        hit = self._box_hits(t_new, ego)
        self._t = t_new
        if hit.size or self._box_blocked.size:
            self._wait_since[np.setdiff1d(self._box_blocked, hit)] = np.inf
            t_new[hit] = t[hit]
            self._box_blocked = hit
            self._stall(hit)
        ev = np.flatnonzero(self._t > self._event_t)
        if ev.size:
            self._pedestrian_events(ev, ego)
        self._pxy = self._base + self._t[:, None] * self._dir
        self._update_crossing_obstacles()

    def _box_hits(self, t_new: np.ndarray, ego: tuple[float, float, float, float, float]
                  ) -> np.ndarray:
        """Pedestrians whose next position would be in a car box: the ego's anywhere,
        the other cars' on crosswalks (the only place pedestrians meet them)."""
        ex, ey, ec, es, _ = ego
        reach = self.VEHICLE_LENGTH_M / 2 + 1.5
        idx = np.flatnonzero(np.abs(self._pxy - (ex, ey)).max(axis=1) < reach)
        hits = [np.empty(0, dtype=int)]
        if idx.size:
            pos = self._base[idx] + np.minimum(t_new[idx], self._plen[idx])[:, None] * \
                self._dir[idx]
            hits.append(idx[self._in_box(pos, ex, ey, ec, es)])
        c = self._crossing
        if c.size and self.n_vehicles:
            pos = self._base[c] + t_new[c, None] * self._dir[c]
            h = self._heading
            inside = self._in_box(pos[:, None], self._xy[:, 0], self._xy[:, 1], np.cos(h),
                                  np.sin(h))
            hits.append(c[inside.any(axis=1)])
        return np.unique(np.concatenate(hits)) if len(hits) > 2 else hits[-1]

    def _in_box(self, p: np.ndarray, cx: np.ndarray | float, cy: np.ndarray | float,
                hc: np.ndarray | float, hs: np.ndarray | float) -> np.ndarray:
        """Whether points ``p`` (..., 2) are within a pedestrian radius and margin of car
        boxes centred at (cx, cy) [m] with heading cosine/sine (hc, hs), broadcast."""
        dx, dy = p[..., 0] - cx, p[..., 1] - cy
        pad = self.PEDESTRIAN_RADIUS_M + PEDESTRIAN_BOX_MARGIN_M
        return ((np.abs(dx * hc + dy * hs) < self.VEHICLE_LENGTH_M / 2 + pad)
                & (np.abs(dy * hc - dx * hs) < self.VEHICLE_WIDTH_M / 2 + pad))

    def _stall(self, idx: np.ndarray) -> None:
        """Pedestrians ``idx`` could not move: note since when, turn round if too long."""
        since = np.minimum(self._wait_since[idx], self.time_s)
        self._wait_since[idx] = since
        back = idx[self.time_s - since >= TURN_BACK_AFTER_S]
        if back.size:
            self._edge[back] ^= 1  # edges 2k and 2k + 1 are reverses of each other
            self._t[back] = self._edge_len[self._edge[back]] - self._t[back]
            self._wait_since[back] = np.inf
            self._refresh_edges(back)

    def _pedestrian_events(self, ev: np.ndarray,
                           ego: tuple[float, float, float, float, float]) -> None:
        """Pedestrians ``ev`` reach a kerb or a segment end this step (rare)."""
        now = self.time_s
        t = self._t
        kerb = ev[self._pcross[ev] & (self._event_t[ev] < self._plen[ev])]
        if kerb.size:
            # rechecking a waiting pedestrian's crossing twice a second is enough
            due = now >= self._recheck_time[kerb]
            busy = np.zeros(kerb.size, dtype=bool)
            busy[due] = self._crossing_busy(kerb[due], ego)
            wait = kerb[~due | busy]
            t[wait] = KERB_T_M
            self._recheck_time[kerb[busy]] = now + KERB_RECHECK_S
            go = kerb[due & ~busy]
            self._wait_since[go] = np.inf
            self._event_t[go] = self._plen[go]
            self._stall(kerb[busy])
        ends = ev[t[ev] >= self._plen[ev]]
        for i in ends:
            while t[i] >= self._edge_len[self._edge[i]]:
                e = int(self._edge[i])
                t[i] -= self._edge_len[e]
                self._edge[i] = self._edge_succ[e, self.rng.integers(self._edge_succ_count[e])]
        self._refresh_edges(np.union1d(ends, kerb))

    def _crossing_busy(self, idx: np.ndarray, ego: tuple[float, float, float, float, float]
                       ) -> np.ndarray:
        """For pedestrians ``idx`` at a kerb, whether a car (or the ego) is close to the
        crossing ahead of them."""
        xy = np.vstack([self._xy, [ego[:2]]])
        speed = np.append(self._v, ego[4])
        e = self._edge[idx]
        across = self._edge_dir[e]  # the crosswalk runs across the road
        rel = xy[None] - (self._edge_start[e] + SIDEWALK_OFFSET_M * across)[:, None]
        along_road = np.abs(rel[..., 0] * across[:, None, 1] - rel[..., 1] * across[:, None, 0])
        across_road = np.abs(rel[..., 0] * across[:, None, 0] + rel[..., 1] * across[:, None, 1])
        limit = self.VEHICLE_LENGTH_M / 2 + CROSSING_CLEAR_M + CROSSING_CLEAR_TIME_S * speed
        return ((along_road < limit) & (across_road < SIDEWALK_OFFSET_M + 2.0)).any(axis=1)

    def _update_crossing_obstacles(self) -> None:
        """Lanes and s [m] that pedestrians on crosswalks block, for the next car step."""
        c = self._crossing
        if not c.size:
            self._cross_obstacle_lane = np.empty(0, dtype=int)
            self._cross_obstacle_s = np.empty(0)
            return
        e = self._edge[c]
        occupied = np.abs(self._t[c, None] - self._cross_lane_t) < PEDESTRIAN_CORRIDOR_M
        self._cross_obstacle_lane = self._edge_cross_lanes[e][occupied]
        self._cross_obstacle_s = self._edge_cross_s[e][occupied]

    # -- outputs ----------------------------------------------------------------------
    def vehicle_boxes(self) -> np.ndarray:
        """(n, 5) x [m], y [m], heading [rad], length [m], width [m] of every car."""
        n = self.n_vehicles
        if not n:
            return np.zeros((0, 5))
        return np.column_stack([self._xy, self._heading, np.full(n, self.VEHICLE_LENGTH_M),
                                np.full(n, self.VEHICLE_WIDTH_M)])

    def pedestrian_dots(self) -> np.ndarray:
        """(m, 3) x [m], y [m], radius [m] of every pedestrian."""
        m = self.n_pedestrians
        if not m:
            return np.zeros((0, 3))
        return np.column_stack([self._pxy, np.full(m, self.PEDESTRIAN_RADIUS_M)])

    def vehicle_speeds_ms(self) -> np.ndarray:
        """(n,) speed [m/s] of every car."""
        return self._v.copy() if self.n_vehicles else np.zeros(0)

    @property
    def vehicle_lanes(self) -> np.ndarray:
        """(n,) lane number (``Town`` numbering) of every car, a copy."""
        return self._lane.copy() if self.n_vehicles else np.zeros(0, dtype=int)
