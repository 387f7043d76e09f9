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

import functools
import math
from dataclasses import dataclass

import numpy as np

from cirl_trl.envs.commands import Command
from cirl_trl.envs.raster import SemanticClass
from cirl_trl.envs.town_env import MAX_STEER_RAD, POLICY_HZ, EgoCar
from cirl_trl.envs.towns import LANE_WIDTH_M, NODE_HALF_SIZE_M

UNSEEN = len(SemanticClass)
"""The label of a cell of the map that the camera does not see (the forward camera's map
seen from above, ``birds_eye``): read as outside the view, never a road edge."""
DRIVABLE = np.zeros(len(SemanticClass) + 1, dtype=bool)
DRIVABLE[[SemanticClass.ROAD, SemanticClass.JUNCTION, SemanticClass.LANE_MARKING,
          SemanticClass.EGO, SemanticClass.VEHICLE, SemanticClass.PEDESTRIAN]] = True
"""Classes a car may drive over (an agent on the road still marks road under it)."""
HAZARD = np.zeros(len(SemanticClass) + 1, dtype=bool)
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


FORWARD_SETTINGS = RuleSettings(exit_m=EXIT_RUN_M - 0.5)
"""The rules on the forward camera's view mapped onto the ground (``birds_eye``): that view
has no ground beside or behind the car, so the lane rows that find the exit lane pass only
once the car points along it; a manoeuvre is held to near the end of its exit run before
lane following takes over (EXPERIMENTS E32)."""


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


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _steer_towards(ahead_m: np.ndarray, right_m: np.ndarray) -> np.ndarray:
    """Pure pursuit: the steer that puts each car on the arc through a car-frame point."""
    distance = np.hypot(ahead_m, right_m)
    near = distance < 1e-3
    curvature = 2.0 * right_m / np.where(near, 1.0, distance) ** 2
    sin_beta = np.clip(curvature * HALF_WHEELBASE_M, -0.99, 0.99)
    wheel_rad = np.arctan(2.0 * np.tan(np.arcsin(sin_beta)))
    return np.where(near, 0.0, np.clip(wheel_rad / MAX_STEER_RAD, -1.0, 1.0))


def _advance_odometry(state: np.ndarray, steer: np.ndarray, dt_s: float) -> None:
    """Dead reckoning over the last step with highway-env's bicycle model (the speed that
    moved the car is the one measured before the step)."""
    speed = state[:, _SPEED]
    beta = np.arctan(0.5 * np.tan(steer * MAX_STEER_RAD))
    heading = state[:, _HEADING].copy()
    state[:, _X] += speed * np.cos(heading + beta) * dt_s
    state[:, _Y] += speed * np.sin(heading + beta) * dt_s
    state[:, _HEADING] += speed * np.sin(beta) / HALF_WHEELBASE_M * dt_s


def _foot(state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The point (x, y) of each estimated lane nearest its car (odometry frame)."""
    ax, ay = np.cos(state[:, _LANE_H]), np.sin(state[:, _LANE_H])
    along = (state[:, _X] - state[:, _LANE_X]) * ax + (state[:, _Y] - state[:, _LANE_Y]) * ay
    return state[:, _LANE_X] + along * ax, state[:, _LANE_Y] + along * ay


def _lane_in_car_frame(state: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each estimated lane as ``right_m = offset + slope * ahead_m`` in its car's frame:
    (offset, slope, valid); not valid before any estimate, or where the lane is across the
    car (no line to follow)."""
    lane_h = state[:, _LANE_H]
    relative = _wrap(lane_h - state[:, _HEADING])
    valid = (state[:, _LANE_W] != 0) & (np.abs(relative) < math.pi / 3)
    fx, fy = _foot(state)
    side_m = (fx - state[:, _X]) * -np.sin(lane_h) + (fy - state[:, _Y]) * np.cos(lane_h)
    return (np.where(valid, side_m / np.cos(relative), 0.0),
            np.where(valid, np.tan(relative), 0.0), valid)


@functools.lru_cache(maxsize=1024)
def _manoeuvre(kind: int, junction_m: float, exit_m: float, step_m: float = 0.25
               ) -> tuple[np.ndarray, int]:
    """A manoeuvre's path (``manoeuvre_path``) and the index past which it is over, ``exit_m``
    along the exit road; the junction distances a camera measures are few, so each path is
    made once."""
    path = manoeuvre_path(kind, junction_m, step_m)
    path.flags.writeable = False
    return path, len(path) - int((EXIT_RUN_M - exit_m) / step_m)  # every path ends on the exit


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


class RuleDriver:
    """The rules for a camera of ``geometry`` at ``dt_s`` seconds a step, for a batch of
    envs at once: every rule is an array operation over the envs, so a scoring batch of
    towns costs a few hundred numpy calls a step, not a few hundred per town."""

    def __init__(self, geometry: CameraGeometry, settings: RuleSettings | None = None,
                 dt_s: float = 1 / POLICY_HZ) -> None:
        self.geometry = geometry
        self.settings = settings or RuleSettings()
        self.dt_s = dt_s
        g, s = geometry, self.settings
        rows_m = np.arange(*s.lane_rows_m, g.m_per_px)
        lane_rows = np.unique(g.pixel(rows_m, np.zeros_like(rows_m))[0])
        self._lane_rows_ahead_m = (g.ego_row - lane_rows - 0.5) * g.m_per_px
        contiguous = np.array_equal(lane_rows, np.arange(lane_rows[0], lane_rows[-1] + 1))
        # a slice reads the rows without a copy
        self._lane_rows = slice(lane_rows[0], lane_rows[-1] + 1) if contiguous else lane_rows
        self._ego_col = g.width_px // 2
        self._junction_ahead_m = np.arange(EgoCar.LENGTH / 2, 20.0, g.m_per_px)
        self._follow_ahead_m = np.arange(0.0, 25.0, 0.5)
        self._lateral_m = np.arange(-s.corridor_half_width_m, s.corridor_half_width_m + 1e-6,
                                    g.m_per_px)
        grid = np.array([-1.5, 0.0, 1.5])
        # an exit probe's 3 x 3 points around its centre: (ahead, right) offsets
        self._probe_ahead_m, self._probe_right_m = (v.ravel() for v in np.meshgrid(grid, grid))

    def _read(self, labels: np.ndarray, row: np.ndarray, col: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
        """The labels of env ``k`` at pixels ``row[k], col[k]`` (any trailing shape), and
        which of those pixels are in the image and seen (the others read as class 0)."""
        g = self.geometry
        inside = g.inside(row, col)
        flat = np.where(inside, row * g.width_px + col, 0).reshape(len(labels), -1)
        values = np.take_along_axis(labels.reshape(len(labels), -1), flat, axis=1)
        values = values.reshape(row.shape)
        inside &= values != UNSEEN
        return np.where(inside, values, 0), inside

    # -- perception of the lane ----------------------------------------------------------------
    def lane_line(self, labels: np.ndarray, before_m: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each env's own lane centre as ``right_m = offset + slope * ahead_m`` in the car
        frame: (offset, slope, valid), not valid where too few rows show it.

        A row counts where the road under the ego column is as wide as a two-lane road
        (a junction square or a side road is wider) and crosses no junction pixel (a
        corner's curve can look as wide as a road); the lane centre lies a fixed distance
        left of its right edge. Rows behind the car count too: the longer the baseline, the
        better the lane's direction is known. Rows from ``before_m`` on (a junction ahead;
        NaN for none) are left out. The line is the least-squares fit through the rows.
        """
        s, g = self.settings, self.geometry
        rows = labels[:, self._lane_rows]  # (envs, rows, cols)
        drivable = DRIVABLE[rows]
        right_side = ~drivable[:, :, self._ego_col:]
        left_side = ~drivable[:, :, :self._ego_col][:, :, ::-1]
        # the first non-road pixel on each side; rows open to the image's border, or whose
        # edge is not seen, drop out
        right_px, left_px = right_side.argmax(axis=2), left_side.argmax(axis=2)
        edges_seen = (
            (np.take_along_axis(rows[:, :, self._ego_col:], right_px[..., None], 2) != UNSEEN)
            & (np.take_along_axis(rows[:, :, :self._ego_col][:, :, ::-1], left_px[..., None], 2)
               != UNSEEN))[..., 0]
        width_m = (right_px + left_px) * g.m_per_px
        # junction pixels on the row's road, right of its leftmost pixel: it crosses a
        # junction, not a plain road
        junction = rows == SemanticClass.JUNCTION
        right_j, left_j = junction[:, :, self._ego_col:], junction[:, :, :self._ego_col][:, :, ::-1]
        crossing = ((right_j.any(axis=2) & (right_j.argmax(axis=2) < right_px))
                    | (left_j.any(axis=2) & (left_j.argmax(axis=2) < left_px - 1)))
        ahead = self._lane_rows_ahead_m
        keep = (drivable[:, :, self._ego_col] & right_side.any(axis=2) & left_side.any(axis=2)
                & edges_seen
                & (np.abs(width_m - ROAD_WIDTH_M) <= s.road_width_tolerance_m) & ~crossing
                & (np.isnan(before_m)[:, None] | (ahead <= before_m[:, None] - 1.0)))
        centres = right_px * g.m_per_px - s.edge_to_lane_centre_m
        w = keep.astype(np.float64)
        n, sx, sy = w.sum(1), w @ ahead, (w * centres).sum(1)
        sxx, sxy = w @ ahead**2, (w * centres * ahead).sum(1)
        valid = n >= s.min_lane_rows
        slope = np.where(valid, n * sxy - sx * sy, 0.0) / np.where(valid, n * sxx - sx**2, 1.0)
        offset = np.where(valid, sy - slope * sx, 0.0) / np.maximum(n, 1.0)
        return offset, slope, valid

    def junction_distance(self, labels: np.ndarray, offset: np.ndarray, slope: np.ndarray
                          ) -> np.ndarray:
        """Distance ahead [m] to the first junction pixel on each env's lane line (NaN
        where none is in view)."""
        ahead = self._junction_ahead_m
        right = offset[:, None] + slope[:, None] * ahead
        row, col = self.geometry.pixel(np.broadcast_to(ahead, right.shape), right)
        values, inside = self._read(labels, row, col)
        hits = inside & (values == SemanticClass.JUNCTION)
        return np.where(hits.any(axis=1), ahead[hits.argmax(axis=1)], np.nan)

    def exits(self, labels: np.ndarray, junction_m: np.ndarray, offset: np.ndarray
              ) -> np.ndarray:
        """Which roads leave each env's junction ahead, (envs, 3) for straight, left and
        right: road pixels on most of the in-view points where each exit's lanes lie."""
        centre_ahead = junction_m + NODE_HALF_SIZE_M
        centre_right = offset - LANE_WIDTH_M / 2  # the road's centre line
        ahead = np.stack([junction_m + JUNCTION_SIDE_M + 2.0, centre_ahead, centre_ahead], 1)
        right = np.stack([centre_right, centre_right - NODE_HALF_SIZE_M - 2.0,
                          centre_right + NODE_HALF_SIZE_M + 2.0], 1)
        row, col = self.geometry.pixel(ahead[..., None] + self._probe_ahead_m,
                                       right[..., None] + self._probe_right_m)
        values, inside = self._read(labels, row, col)
        seen = inside.sum(axis=2)
        return (seen > 0) & ((DRIVABLE[values] & inside).sum(axis=2) > 0.5 * seen)

    def hazard_ahead(self, labels: np.ndarray, path_car: np.ndarray, on_path: np.ndarray,
                     speed_ms: np.ndarray) -> np.ndarray:
        """A vehicle or pedestrian on the corridor along each env's path: car-frame points
        (envs, points, 2) of which ``on_path`` (envs, points) are its own, from its start."""
        s = self.settings
        reach = EgoCar.LENGTH / 2 + s.stop_distance_m + speed_ms * 1.0
        step_m = np.linalg.norm(np.diff(path_car, axis=1), axis=2) * on_path[:, 1:]
        along = np.concatenate([np.zeros((len(path_car), 1)), np.cumsum(step_m, axis=1)], 1)
        chosen = on_path & (along <= reach[:, None]) & (path_car[..., 0] > EgoCar.LENGTH / 2)
        # the corridor's pixels of the points within some env's reach only
        width = int(np.flatnonzero(chosen.any(axis=0)).max(initial=0)) + 1
        chosen, path_car = chosen[:, :width], path_car[:, :width]
        lateral = self._lateral_m
        row, col = self.geometry.pixel(np.broadcast_to(path_car[..., :1], (*chosen.shape,
                                                                           len(lateral))),
                                       path_car[..., 1:] + lateral)
        values, inside = self._read(labels, row, col)
        hits = (HAZARD[values] & inside & chosen[..., None]).sum(axis=(1, 2))
        return chosen.any(axis=1) & (hits >= s.min_hazard_pixels)

    # -- the lane estimate ------------------------------------------------------------------
    def _update_lane(self, state: np.ndarray, offset: np.ndarray, slope: np.ndarray,
                     measured: np.ndarray) -> None:
        """Average each measured lane into its estimate, kept in the odometry frame where a
        straight lane stays put: the noise of single label maps averages out. A lane far
        off the estimate (turned, or beside it) starts a new estimate."""
        s = self.settings
        heading = state[:, _HEADING]
        measured_h = heading + np.arctan(slope)
        # the lane's point beside the car, ``offset`` to its right
        px = state[:, _X] - offset * np.sin(heading)
        py = state[:, _Y] + offset * np.cos(heading)
        lane_h = state[:, _LANE_H]
        rx, ry = -np.sin(lane_h), np.cos(lane_h)
        bx, by = _foot(state)  # the estimate's point beside the car
        side_m = (px - bx) * rx + (py - by) * ry
        turn = _wrap(measured_h - lane_h)
        merge = (measured & (state[:, _LANE_W] > 0) & (np.abs(turn) <= s.new_lane_rad)
                 & (np.abs(side_m) <= s.new_lane_m))
        weight = np.minimum(state[:, _LANE_W] + 1, s.lane_memory_steps)
        new = measured & ~merge
        lane = state[:, [_LANE_X, _LANE_Y, _LANE_H, _LANE_W]]
        lane[merge] = np.stack([bx + side_m / weight * rx, by + side_m / weight * ry,
                                lane_h + turn / weight, weight], 1)[merge]
        lane[new] = np.stack([px, py, measured_h, np.ones_like(px)], 1)[new]
        state[:, [_LANE_X, _LANE_Y, _LANE_H, _LANE_W]] = lane

    # -- one step ------------------------------------------------------------------------------
    def act(self, labels: np.ndarray, speed_kmh: np.ndarray, command: np.ndarray,
            last_steer: np.ndarray, state: np.ndarray) -> np.ndarray:
        """The actions (envs, 3: steer, throttle, brake) of a batch of envs from their label
        maps (envs, H, W), speeds, commands and last steers; updates ``state`` in place."""
        s = self.settings
        work = state.astype(np.float64)
        speed_kmh = np.asarray(speed_kmh, dtype=np.float64)
        speed_ms = speed_kmh / 3.6
        command = np.asarray(command)
        _advance_odometry(work, np.asarray(last_steer, dtype=np.float64), self.dt_s)
        work[:, _SPEED] = speed_ms
        zero = np.zeros(len(work))
        junction = self.junction_distance(labels, zero, zero)
        self._update_lane(work, *self.lane_line(labels, junction))
        offset, slope, line = _lane_in_car_frame(work)
        junction = np.where(line, self.junction_distance(labels, offset, slope), junction)
        begin = (work[:, _M] == 0) & line & (junction <= s.commit_m)  # NaN: no junction
        if begin.any():
            self._begin(work, labels, begin, junction, offset, command)
        manoeuvre = work[:, _M] != 0
        # lane following: pure pursuit of the lane line, the corridor along it
        steer = _steer_towards(np.full(len(work), s.lookahead_m), offset + slope * s.lookahead_m)
        ahead = self._follow_ahead_m
        path_car = np.stack(np.broadcast_arrays(ahead, offset[:, None] + slope[:, None] * ahead),
                            axis=2)
        on_path = np.ones(path_car.shape[:2], dtype=bool)
        turning = np.isin(command, (Command.TURN_LEFT, Command.TURN_RIGHT)) & (
            junction <= s.slow_down_m)
        if manoeuvre.any():
            index = np.flatnonzero(manoeuvre)
            sub = work[index]
            m_steer, m_path, m_on, done = self._follow_manoeuvre(sub)
            sub[done, _M] = 0
            work[index] = sub
            steer[index] = m_steer
            width = max(path_car.shape[1], m_path.shape[1])
            path_car, on_path = _pad(path_car, width), _pad(on_path, width)
            path_car[index], on_path[index] = _pad(m_path, width), _pad(m_on, width)
            turning[index] = np.isin(work[index, _M], (Command.TURN_LEFT, Command.TURN_RIGHT))
        target_kmh = np.where(turning, s.turn_kmh, s.cruise_kmh)
        hazard = self.hazard_ahead(labels, path_car, on_path, speed_ms)
        error = target_kmh - speed_kmh
        throttle = np.clip(0.3 + s.speed_gain * error, 0.0, 1.0)
        brake = np.clip(-0.1 * (error + 2.0), 0.0, 1.0)
        # a hazard in the corridor: a full stop
        actions = np.stack([steer, np.where(hazard | (brake > 0), 0.0, throttle),
                            np.where(hazard, 1.0, brake)], axis=1)
        state[:] = work
        return actions.astype(np.float32)

    def _begin(self, state: np.ndarray, labels: np.ndarray, begin: np.ndarray,
               junction_m: np.ndarray, offset: np.ndarray, command: np.ndarray) -> None:
        """Commit the envs ``begin`` to a manoeuvre through the junction ``junction_m``
        ahead: the command's, or for Follow (one way through) the one that is there."""
        kind = command.astype(np.float64)
        follow = begin & (command == Command.FOLLOW)
        if follow.any():
            found = self.exits(labels[follow], junction_m[follow], offset[follow])
            # straight, right, left: the first way out found, straight if none is
            order = np.array([Command.STRAIGHT, Command.TURN_RIGHT, Command.TURN_LEFT])
            found = found[:, [0, 2, 1]]
            kind[follow] = np.where(found.any(1), order[found.argmax(1)], Command.STRAIGHT)
        fx, fy = _foot(state)
        # the manoeuvre frame: on the lane centre beside the car, along the lane
        state[begin, _M], state[begin, _JUNCTION], state[begin, _STEPS] = (
            kind[begin], junction_m[begin], 0)
        state[begin, _OX], state[begin, _OY] = fx[begin], fy[begin]
        state[begin, _OH] = state[begin, _LANE_H]

    def _follow_manoeuvre(self, state: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Pure pursuit along each manoeuvre's path (``state`` of envs in one; its step
        counts are updated): the steers, the paths ahead in the car frames (envs, points,
        2) with which points are on them, and which manoeuvres are over."""
        s = self.settings
        made = [_manoeuvre(int(k), float(j), s.exit_m) for k, j in state[:, [_M, _JUNCTION]]]
        lengths = np.array([len(p) for p, _ in made])
        ends = np.array([e for _, e in made])
        width = lengths.max()
        path = np.zeros((len(made), width, 2))
        for k, (p, _) in enumerate(made):
            path[k, :len(p)] = p
        own = np.arange(width) < lengths[:, None]
        oc, osn = np.cos(state[:, _OH])[:, None], np.sin(state[:, _OH])[:, None]
        rel_x = state[:, _OX, None] + path[..., 0] * oc - path[..., 1] * osn - state[:, _X, None]
        rel_y = state[:, _OY, None] + path[..., 0] * osn + path[..., 1] * oc - state[:, _Y, None]
        c, sn = np.cos(state[:, _HEADING])[:, None], np.sin(state[:, _HEADING])[:, None]
        car = np.stack([rel_x * c + rel_y * sn, -rel_x * sn + rel_y * c], axis=2)
        nearest = np.where(own, np.hypot(rel_x, rel_y), np.inf).argmin(axis=1)
        state[:, _STEPS] += 1
        done = (nearest >= ends) | (state[:, _STEPS] > s.max_manoeuvre_steps)
        # the path from its point nearest the car on, shifted to start at index 0
        index = np.minimum(nearest[:, None] + np.arange(width), width - 1)
        ahead = np.take_along_axis(car, index[..., None], axis=1)
        on = nearest[:, None] + np.arange(width) < lengths[:, None]
        far = on & (np.linalg.norm(ahead, axis=2) >= s.lookahead_m)
        target = np.where(far.any(axis=1), far.argmax(axis=1), lengths - 1 - nearest)
        point = ahead[np.arange(len(ahead)), target]
        return _steer_towards(point[:, 0], point[:, 1]), ahead, on, done


def _pad(values: np.ndarray, width: int) -> np.ndarray:
    """``values`` (envs, points, ...) with zeros (False) appended up to ``width`` points."""
    extra = width - values.shape[1]
    if extra == 0:
        return values
    return np.concatenate([values, np.zeros((len(values), extra, *values.shape[2:]),
                                            dtype=values.dtype)], axis=1)
