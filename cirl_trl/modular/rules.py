"""The modular pipeline's planner and controller: hand-written rules on a label map.

The CARLA paper's modular pipeline (MP) splits driving into perception, a rule-based local
planner and a controller. Here the planner and the controller see only what a camera-based
system would: the semantic labels of the ego-centred camera view (predicted by the
segmentation network, or the renderer's ground truth), the speed and the command, plus
odometry integrated from its own steering and the measured speed.

- Lane following: the right road edge is found on rows 3-12 m ahead; the own lane's centre
  lies a fixed distance to its left (cars drive on the right), and a line fitted through
  those centres is tracked by pure pursuit.
- Intersections: when the junction square (or a corner's connector) is close ahead in the
  own lane, the planner commits to a manoeuvre (straight, left or right, from the command;
  for Follow, the only way out it sees) and lays its path out once, in an odometry frame:
  the towns' junctions are 16 m squares with one lane each way, so a right turn is a
  quarter circle of 6 m, a left one of 10 m. Pure pursuit follows it until the car is
  on the exit road, then lane following resumes.
- Speed: a proportional controller towards a cruise speed, slower on approach to and in a
  turn; a full stop while a vehicle or pedestrian is in the corridor ahead of the path.

The state of a drive (manoeuvre, odometry) is a small vector per env, carried in the
policy's tensordict from step to step, so the rules are a plain function of their inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cirl_trl.envs.commands import Command
from cirl_trl.envs.raster import SemanticClass
from cirl_trl.envs.town_env import MAX_STEER_RAD, POLICY_HZ, EgoCar
from cirl_trl.envs.towns import LANE_WIDTH_M, NODE_HALF_SIZE_M

DRIVABLE = np.zeros(len(SemanticClass), dtype=bool)
DRIVABLE[[SemanticClass.ROAD, SemanticClass.JUNCTION, SemanticClass.LANE_MARKING,
          SemanticClass.EGO, SemanticClass.VEHICLE, SemanticClass.PEDESTRIAN]] = True
"""Classes a car may drive over (an agent on the road still marks road under it)."""
HAZARD = np.zeros(len(SemanticClass), dtype=bool)
HAZARD[[SemanticClass.VEHICLE, SemanticClass.PEDESTRIAN]] = True

STATE_FIELDS = ("manoeuvre", "junction_m", "manoeuvre_steps", "x_m", "y_m", "heading_rad",
                "previous_speed_ms", "origin_x_m", "origin_y_m", "origin_heading_rad",
                "lane_x_m", "lane_y_m", "lane_heading_rad", "lane_weight")
"""The per-env state: the manoeuvre under way (a ``Command`` value, 0 for none), the
distance to its junction when it began and the steps spent in it; the odometry pose
(from where the drive began) and the speed one step ago; the manoeuvre frame's origin and
heading in odometry; and the lane estimate, a point of its centre line beside the car and
its direction, averaged over ``lane_weight`` steps (0: none yet)."""
STATE_SIZE = len(STATE_FIELDS)
(_M, _JUNCTION, _STEPS, _X, _Y, _HEADING, _SPEED, _OX, _OY, _OH, _LANE_X, _LANE_Y, _LANE_H,
 _LANE_W) = range(STATE_SIZE)

HALF_WHEELBASE_M = EgoCar.LENGTH / 2
"""highway-env's bicycle model turns about the car's centre with this lever [m]."""
RIGHT_TURN_RADIUS_M = NODE_HALF_SIZE_M - LANE_WIDTH_M / 2
LEFT_TURN_RADIUS_M = NODE_HALF_SIZE_M + LANE_WIDTH_M / 2
JUNCTION_SIDE_M = 2 * NODE_HALF_SIZE_M
ROAD_WIDTH_M = 2 * LANE_WIDTH_M
EXIT_RUN_M = 12.0
"""Every manoeuvre's path ends with this much of the exit road [m]."""


@dataclass(frozen=True)
class RuleSettings:
    """The rules' constants; the defaults drive TownBench's towns."""

    cruise_kmh: float = 20.0
    turn_kmh: float = 11.0
    """Speed on approach to and through a turn [km/h]."""
    speed_gain: float = 0.15
    """Throttle per km/h below the target speed."""
    lane_rows_m: tuple[float, float] = (-8.0, 12.0)
    """Distances ahead [m] (negative: behind) of the rows whose road edges locate the lane."""
    road_width_tolerance_m: float = 1.5
    """A row shows the lane's road where its width is within this of a two-lane road [m]."""
    min_lane_rows: int = 6
    edge_to_lane_centre_m: float = 2.25
    """From the right road edge (the first non-road pixel) to the lane centre [m]."""
    lookahead_m: float = 6.0
    """Pure pursuit's lookahead [m]."""
    commit_m: float = 8.0
    """A manoeuvre begins when the junction is this close ahead in the lane [m]."""
    slow_down_m: float = 14.0
    """The car slows to the turn speed when a turn's junction is this close [m]."""
    exit_m: float = 3.0
    """A manoeuvre ends this far along the exit road [m]."""
    max_manoeuvre_steps: int = 200
    """A manoeuvre that lasts longer (stuck behind an obstacle) is abandoned [steps]."""
    corridor_half_width_m: float = 1.6
    """Half-width of the corridor checked for hazards [m]."""
    stop_distance_m: float = 7.0
    """Hazards this far ahead of the bumper stop the car, plus 1 s at the current speed [m]."""
    min_hazard_pixels: int = 2
    lane_memory_steps: int = 20
    """The lane estimate averages the measurements of at most this many steps."""
    new_lane_rad: float = 0.25
    new_lane_m: float = 1.5
    """A measured lane this far off the estimate (direction, side) starts a new estimate."""


@dataclass(frozen=True)
class CameraGeometry:
    """Where the camera's pixels lie in the car's frame (``cirl_trl.envs.camera.Camera``)."""

    height_px: int
    width_px: int
    m_per_px: float
    ego_row_fraction: float

    @property
    def ego_row(self) -> float:
        return self.ego_row_fraction * self.height_px

    def pixel(self, ahead_m: np.ndarray, right_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row and column (ints) of the pixels around car-frame points."""
        row = np.floor(self.ego_row - np.asarray(ahead_m) / self.m_per_px).astype(int)
        col = np.floor(self.width_px / 2 + np.asarray(right_m) / self.m_per_px).astype(int)
        return row, col

    def inside(self, row: np.ndarray, col: np.ndarray) -> np.ndarray:
        return (row >= 0) & (row < self.height_px) & (col >= 0) & (col < self.width_px)


def initial_state(n: int) -> np.ndarray:
    """The state of ``n`` drives that have not started."""
    return np.zeros((n, STATE_SIZE), dtype=np.float32)


def _steer_towards(ahead_m: float, right_m: float) -> float:
    """Pure pursuit: the steer that puts the car on the arc through a car-frame point."""
    distance = math.hypot(ahead_m, right_m)
    if distance < 1e-3:
        return 0.0
    curvature = 2.0 * right_m / distance**2
    sin_beta = float(np.clip(curvature * HALF_WHEELBASE_M, -0.99, 0.99))
    wheel_rad = math.atan(2.0 * math.tan(math.asin(sin_beta)))
    return float(np.clip(wheel_rad / MAX_STEER_RAD, -1.0, 1.0))


def _advance_odometry(state: np.ndarray, steer: float, dt_s: float) -> None:
    """Dead reckoning over the last step with highway-env's bicycle model (the speed that
    moved the car is the one measured before the step)."""
    speed = state[_SPEED]
    beta = math.atan(0.5 * math.tan(steer * MAX_STEER_RAD))
    heading = state[_HEADING]
    state[_X] += speed * math.cos(heading + beta) * dt_s
    state[_Y] += speed * math.sin(heading + beta) * dt_s
    state[_HEADING] += speed * math.sin(beta) / HALF_WHEELBASE_M * dt_s


def manoeuvre_path(kind: int, junction_m: float, step_m: float = 0.25) -> np.ndarray:
    """The path (n, 2) of a manoeuvre in its frame (x ahead, y right, from the lane centre
    where it began): to the junction, through it, and along the exit road."""
    approach = np.arange(0.0, junction_m, step_m)
    lead_in = np.stack([approach, np.zeros_like(approach)], axis=1)
    exit_run = np.arange(step_m, EXIT_RUN_M, step_m)
    if kind == Command.STRAIGHT:
        through = np.arange(junction_m, junction_m + JUNCTION_SIDE_M + EXIT_RUN_M, step_m)
        return np.concatenate([lead_in, np.stack([through, np.zeros_like(through)], axis=1)])
    radius, side = ((RIGHT_TURN_RADIUS_M, 1.0) if kind == Command.TURN_RIGHT
                    else (LEFT_TURN_RADIUS_M, -1.0))
    theta = np.linspace(0.0, math.pi / 2, max(int(radius * math.pi / 2 / step_m), 2))
    arc = np.stack([junction_m + radius * np.sin(theta),
                    side * radius * (1.0 - np.cos(theta))], axis=1)
    out = np.stack([np.full_like(exit_run, junction_m + radius),
                    side * (radius + exit_run)], axis=1)
    return np.concatenate([lead_in, arc, out])


def _manoeuvre_end_index(path: np.ndarray, exit_m: float, step_m: float = 0.25) -> int:
    """The path index past which the manoeuvre is over."""
    tail = int((EXIT_RUN_M - exit_m) / step_m)  # every path ends on the exit road
    return len(path) - tail


class RuleDriver:
    """The rules for a camera of ``geometry`` at ``dt_s`` seconds a step."""

    def __init__(self, geometry: CameraGeometry, settings: RuleSettings | None = None,
                 dt_s: float = 1 / POLICY_HZ) -> None:
        self.geometry = geometry
        self.settings = settings or RuleSettings()
        self.dt_s = dt_s
        g = geometry
        rows_m = np.arange(*self.settings.lane_rows_m, g.m_per_px)
        self._lane_rows = np.unique(g.pixel(rows_m, np.zeros_like(rows_m))[0])
        self._lane_rows_ahead_m = (g.ego_row - self._lane_rows - 0.5) * g.m_per_px
        self._ego_col = g.width_px // 2

    # -- perception of the lane ----------------------------------------------------------------
    def lane_line(self, labels: np.ndarray, before_m: float | None = None
                  ) -> tuple[float, float] | None:
        """The own lane's centre as ``right_m = offset + slope * ahead_m`` in the car frame,
        or None where too few rows show it.

        A row counts where the road under the ego column is as wide as a two-lane road
        (a junction square or a side road is wider) and crosses no junction pixel (a
        corner's curve can look as wide as a road); the lane centre lies a fixed distance
        left of its right edge. Rows behind the car count too: the longer the baseline, the
        better the lane's direction is known. Rows from ``before_m`` on (a junction ahead)
        are left out.
        """
        s, g = self.settings, self.geometry
        rows = labels[self._lane_rows]
        drivable = DRIVABLE[rows]  # (rows, cols)
        right_side = ~drivable[:, self._ego_col:]
        left_side = ~drivable[:, :self._ego_col][:, ::-1]
        # the first non-road pixel on each side; rows open to the image's border drop out
        right_px, left_px = right_side.argmax(axis=1), left_side.argmax(axis=1)
        width_m = (right_px + left_px) * g.m_per_px
        # junction pixels on the row's road: it crosses a junction, not a plain road
        junction = np.cumsum(rows == SemanticClass.JUNCTION, axis=1)
        index = np.arange(len(rows))
        first = np.clip(self._ego_col - left_px, 0, g.width_px - 1)
        last = np.clip(self._ego_col + right_px - 1, 0, g.width_px - 1)
        crossing = junction[index, last] - junction[index, first] > 0
        keep = (drivable[:, self._ego_col] & right_side.any(axis=1) & left_side.any(axis=1)
                & (np.abs(width_m - ROAD_WIDTH_M) <= s.road_width_tolerance_m) & ~crossing)
        if before_m is not None:
            keep &= self._lane_rows_ahead_m <= before_m - 1.0
        ahead = self._lane_rows_ahead_m[keep]
        centres = right_px[keep] * g.m_per_px - s.edge_to_lane_centre_m
        if len(ahead) < s.min_lane_rows:
            return None
        slope, offset = np.polyfit(ahead, centres, 1)
        return float(offset), float(slope)

    def junction_distance(self, labels: np.ndarray, line: tuple[float, float] | None
                          ) -> float | None:
        """Distance ahead [m] to the first junction pixel on the lane's centre, if in view."""
        g = self.geometry
        ahead = np.arange(EgoCar.LENGTH / 2, 20.0, g.m_per_px)
        offset, slope = line or (0.0, 0.0)
        row, col = g.pixel(ahead, offset + slope * ahead)
        ok = g.inside(row, col)
        hits = np.flatnonzero(labels[row[ok], col[ok]] == SemanticClass.JUNCTION)
        return float(ahead[ok][hits[0]]) if len(hits) else None

    def exits(self, labels: np.ndarray, junction_m: float, line: tuple[float, float]
              ) -> dict[int, bool]:
        """Which roads leave the junction ahead: road pixels where each exit's lanes lie."""
        g = self.geometry
        offset, _ = line
        centre_ahead = junction_m + NODE_HALF_SIZE_M
        centre_right = offset - LANE_WIDTH_M / 2  # the road's centre line
        probes = {
            Command.STRAIGHT: (junction_m + JUNCTION_SIDE_M + 2.0, centre_right),
            Command.TURN_LEFT: (centre_ahead, centre_right - NODE_HALF_SIZE_M - 2.0),
            Command.TURN_RIGHT: (centre_ahead, centre_right + NODE_HALF_SIZE_M + 2.0),
        }
        found = {}
        for kind, (a, r) in probes.items():
            aa, rr = np.meshgrid(a + np.array([-1.5, 0.0, 1.5]), r + np.array([-1.5, 0.0, 1.5]))
            row, col = g.pixel(aa.ravel(), rr.ravel())
            ok = g.inside(row, col)
            found[kind] = bool(ok.any()) and DRIVABLE[labels[row[ok], col[ok]]].mean() > 0.5
        return found

    def hazard_ahead(self, labels: np.ndarray, path_car: np.ndarray, speed_ms: float) -> bool:
        """A vehicle or pedestrian on the corridor along ``path_car`` (car-frame points)."""
        s, g = self.settings, self.geometry
        reach = EgoCar.LENGTH / 2 + s.stop_distance_m + speed_ms * 1.0
        along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path_car, axis=0),
                                                                axis=1))])
        points = path_car[(along <= reach) & (path_car[:, 0] > EgoCar.LENGTH / 2)]
        if not len(points):
            return False
        lateral = np.arange(-s.corridor_half_width_m, s.corridor_half_width_m + 1e-6,
                            g.m_per_px)
        row, col = g.pixel(points[:, :1] + 0 * lateral, points[:, 1:] + lateral)
        row, col = row.ravel(), col.ravel()
        ok = g.inside(row, col)
        return int(HAZARD[labels[row[ok], col[ok]]].sum()) >= s.min_hazard_pixels

    # -- the lane estimate ------------------------------------------------------------------
    def _update_lane(self, state: np.ndarray, line: tuple[float, float] | None) -> None:
        """Average the measured lane into the estimate, kept in the odometry frame where a
        straight lane stays put: the noise of single label maps averages out."""
        if line is None:
            return
        s = self.settings
        offset, slope = line
        x, y, heading = state[_X], state[_Y], state[_HEADING]
        measured_h = heading + math.atan(slope)
        # the lane's point beside the car, ``offset`` to its right
        px, py = x - offset * math.sin(heading), y + offset * math.cos(heading)
        if state[_LANE_W] > 0:
            lane_h = state[_LANE_H]
            right = np.array([-math.sin(lane_h), math.cos(lane_h)])
            beside = self._foot(state)  # the estimate's point beside the car
            side_m = float(np.dot(np.array([px, py]) - beside, right))
            turned = abs(_wrap(measured_h - lane_h)) > s.new_lane_rad
            if not turned and abs(side_m) <= s.new_lane_m:
                weight = min(state[_LANE_W] + 1, s.lane_memory_steps)
                state[_LANE_X], state[_LANE_Y] = beside + side_m / weight * right
                state[_LANE_H] = lane_h + _wrap(measured_h - lane_h) / weight
                state[_LANE_W] = weight
                return
        state[_LANE_X], state[_LANE_Y], state[_LANE_H], state[_LANE_W] = px, py, measured_h, 1

    @staticmethod
    def _foot(state: np.ndarray) -> np.ndarray:
        """The point of the estimated lane nearest the car (odometry frame)."""
        lane = np.array([state[_LANE_X], state[_LANE_Y]])
        along = np.array([math.cos(state[_LANE_H]), math.sin(state[_LANE_H])])
        return lane + np.dot(np.array([state[_X], state[_Y]]) - lane, along) * along

    @classmethod
    def _lane_in_car_frame(cls, state: np.ndarray) -> tuple[float, float] | None:
        """The estimated lane as ``(offset, slope)`` in the car frame, None before any."""
        if state[_LANE_W] == 0:
            return None
        lane_h = state[_LANE_H]
        relative = _wrap(lane_h - state[_HEADING])
        if abs(relative) >= math.pi / 3:  # the lane is across the car: no line to follow
            return None
        right = np.array([-math.sin(lane_h), math.cos(lane_h)])
        side_m = float(np.dot(cls._foot(state) - np.array([state[_X], state[_Y]]), right))
        return side_m / math.cos(relative), math.tan(relative)

    # -- one step ------------------------------------------------------------------------------
    def act(self, labels: np.ndarray, speed_kmh: float, command: int, last_steer: float,
            state: np.ndarray) -> np.ndarray:
        """The action (steer, throttle, brake) for one env; updates ``state`` in place."""
        s = self.settings
        speed_ms = speed_kmh / 3.6
        _advance_odometry(state, last_steer, self.dt_s)
        state[_SPEED] = speed_ms
        junction = self.junction_distance(labels, None)
        self._update_lane(state, self.lane_line(labels, junction))
        line = self._lane_in_car_frame(state)
        if line is not None:
            junction = self.junction_distance(labels, line)
        if state[_M] == 0 and junction is not None and junction <= s.commit_m and line:
            self._begin(state, labels, junction, line, command)
        target_kmh = s.cruise_kmh
        if state[_M] != 0:
            steer, path_car, done = self._follow_manoeuvre(state)
            if done:
                state[_M] = 0
            if state[_M] in (Command.TURN_LEFT, Command.TURN_RIGHT):
                target_kmh = s.turn_kmh
        else:
            offset, slope = line or (0.0, 0.0)
            steer = _steer_towards(s.lookahead_m, offset + slope * s.lookahead_m)
            ahead = np.arange(0.0, 25.0, 0.5)
            path_car = np.stack([ahead, offset + slope * ahead], axis=1)
            if (command in (Command.TURN_LEFT, Command.TURN_RIGHT) and junction is not None
                    and junction <= s.slow_down_m):
                target_kmh = s.turn_kmh
        if self.hazard_ahead(labels, path_car, speed_ms):
            return np.array([steer, 0.0, 1.0], dtype=np.float32)
        error = target_kmh - speed_kmh
        throttle = float(np.clip(0.3 + s.speed_gain * error, 0.0, 1.0))
        brake = float(np.clip(-0.1 * (error + 2.0), 0.0, 1.0))
        return np.array([steer, throttle if brake == 0.0 else 0.0, brake], dtype=np.float32)

    def _begin(self, state: np.ndarray, labels: np.ndarray, junction_m: float,
               line: tuple[float, float], command: int) -> None:
        """Commit to a manoeuvre through the junction ``junction_m`` ahead."""
        kind = command
        if command == Command.FOLLOW:  # one way through: take the one that is there
            exits = self.exits(labels, junction_m, line)
            kind = next((k for k in (Command.STRAIGHT, Command.TURN_RIGHT, Command.TURN_LEFT)
                         if exits[k]), Command.STRAIGHT)
        state[_M], state[_JUNCTION], state[_STEPS] = kind, junction_m, 0
        # the manoeuvre frame: on the lane centre beside the car, along the lane
        state[_OX], state[_OY] = self._foot(state)
        state[_OH] = state[_LANE_H]

    def _follow_manoeuvre(self, state: np.ndarray) -> tuple[float, np.ndarray, bool]:
        """Pure pursuit along the manoeuvre's path: the steer, the path ahead in the car
        frame, and whether the manoeuvre is over."""
        s = self.settings
        kind = int(state[_M])
        path = manoeuvre_path(kind, float(state[_JUNCTION]))
        oc, osn = math.cos(state[_OH]), math.sin(state[_OH])
        odometry = np.stack([state[_OX] + path[:, 0] * oc - path[:, 1] * osn,
                             state[_OY] + path[:, 0] * osn + path[:, 1] * oc], axis=1)
        c, sn = math.cos(state[_HEADING]), math.sin(state[_HEADING])
        rel = odometry - np.array([state[_X], state[_Y]])
        path_car = np.stack([rel[:, 0] * c + rel[:, 1] * sn, -rel[:, 0] * sn + rel[:, 1] * c],
                            axis=1)
        nearest = int(np.argmin(np.linalg.norm(rel, axis=1)))
        state[_STEPS] += 1
        done = (nearest >= _manoeuvre_end_index(path, s.exit_m)
                or state[_STEPS] > s.max_manoeuvre_steps)
        ahead = path_car[nearest:]
        far = np.flatnonzero(np.linalg.norm(ahead, axis=1) >= s.lookahead_m)
        target = ahead[far[0]] if len(far) else ahead[-1]
        return _steer_towards(float(target[0]), float(target[1])), ahead, done


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi
