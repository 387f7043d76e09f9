"""``cirl_trl/Town-v0``: goal-directed urban driving in a TownBench town.

Configured highway-env style::

    gym.make("cirl_trl/Town-v0", config={"town": "town1", "weather": "ClearNoon",
                                         "task": "navigation", "pose_index": 3})

Observation (a ``Dict``): ``image`` (uint8 RGB, H x W x 3, ego-centred and turned with the
car), ``speed`` (km/h, shape (1,)) and ``command`` (see ``commands.Command``: 0 Follow,
1 Straight, 2 TurnLeft, 3 TurnRight); with ``labels: True`` also ``labels`` (uint8 H x W,
the ``SemanticClass`` of every camera pixel). Action ``Box(3)``: steer in [-1, 1] (positive
turns right), throttle in [0, 1], brake in [0, 1], at 10 policy steps per simulated second.

The env's own reward is the route progress of the step [m]; the paper's reward is the
``CIRLReward`` transform, computed from the measurements in ``info``.
"""

from __future__ import annotations

import copy
import functools
import json
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from highway_env.road.road import Road
from highway_env.vehicle.kinematics import Vehicle

from cirl_trl.envs.camera import Camera
from cirl_trl.envs.commands import NUM_COMMANDS, Command
from cirl_trl.envs.forward_camera import ForwardCamera
from cirl_trl.envs.measurements import (
    COLLISION_KINDS,
    CollisionIntensity,
    Footprint,
    Measurements,
    box_circles_overlap,
    boxes_overlap,
)
from cirl_trl.envs.planner import Pose, Route, random_pose
from cirl_trl.envs.pose_pairs import pose_pair
from cirl_trl.envs.raster import SemanticClass, town_raster
from cirl_trl.envs.tasks import DYNAMIC_TRAFFIC, get_task
from cirl_trl.envs.town_schema import CAMERA_KINDS, TownSchema
from cirl_trl.envs.towns import LANE_WIDTH_M, load_town
from cirl_trl.envs.traffic import Traffic, TrafficBatch, ego_state
from cirl_trl.envs.weathers import Weather
from cirl_trl.schema import defaults

MAX_STEER_RAD = 1.0
"""Front wheel angle at full lock [rad]."""
MAX_ACCEL_MS2 = 4.0
MAX_BRAKE_MS2 = 8.0
ROLLING_DECEL_MS2 = 0.25
DRAG_DECEL_PER_MS2 = 0.012
"""Resistance: the car slows by 0.25 + 0.012 v^2 m/s^2 without throttle, so it needs
about 0.3 throttle to hold 25 km/h, as a real car does [1/m]."""
TOP_SPEED_MS = 90 / 3.6
MAX_SPEED_KMH = 200.0
"""Upper bound of the ``speed`` observation [km/h]."""

INFO_KEYS = (
    "speed_kmh", "steer", "throttle", "brake", "offroad_fraction", "opposite_lane_fraction",
    "collision_vehicle", "collision_pedestrian", "collision_static", "distance_to_goal_m",
    "time_left_s", "success", "distance_driven_m",
    *(f"collision_intensity_{kind}" for kind in COLLISION_KINDS),
)
"""The numeric measurements in ``info`` after every reset and step; the
``collision_intensity_*`` are accumulated since the reset [kg m/s] (``CollisionIntensity``)."""


class EgoCar(Vehicle):
    """highway-env's kinematic bicycle car, that cannot reverse.

    Lane tracking is left to the environment, which knows the route and does it with a
    local search instead of highway-env's scan over every lane of the network.
    """

    LENGTH = 4.5
    WIDTH = 2.0
    MIN_SPEED = 0.0
    MAX_SPEED = TOP_SPEED_MS

    def on_state_update(self) -> None:
        self.speed = max(self.speed, 0.0)


def throttle_accel_ms2(throttle: float, speed_ms: float) -> float:
    """Acceleration [m/s^2] the throttle gives at a speed, fading towards the top speed."""
    return throttle * MAX_ACCEL_MS2 * (1.0 - speed_ms / TOP_SPEED_MS)


def resistance_ms2(speed_ms: float) -> float:
    """Deceleration [m/s^2] of rolling resistance and drag; none once stopped."""
    return ROLLING_DECEL_MS2 + DRAG_DECEL_PER_MS2 * speed_ms**2 if speed_ms > 0 else 0.0


@functools.cache
def _full_throttle_run(dt: float, substeps: int) -> tuple[np.ndarray, np.ndarray, float]:
    """A car driven from standstill at full throttle, a row per policy step until its speed
    stops rising: its speed [m/s] and the distance it has covered [m]; and a speed no car
    passes [m/s] (where the throttle's acceleration meets the resistance)."""
    speeds, distances = [0.0], [0.0]
    v = d = 0.0
    while True:
        a = throttle_accel_ms2(1.0, v) - resistance_ms2(v)
        for _ in range(substeps):  # as highway-env's ``Vehicle.step``
            d += v * dt
            v = max(v + a * dt, 0.0)
        if v - speeds[-1] < 1e-9:
            break
        speeds.append(v)
        distances.append(d)
    b = MAX_ACCEL_MS2 / TOP_SPEED_MS
    top = (-b + math.sqrt(b * b + 4 * DRAG_DECEL_PER_MS2 * (MAX_ACCEL_MS2 - ROLLING_DECEL_MS2))
           ) / (2 * DRAG_DECEL_PER_MS2)
    return np.array(speeds), np.array(distances), max(top, v)


def reach_m(speed_ms: float, steps: int, dt: float, substeps: int) -> float:
    """The farthest a car at ``speed_ms`` can drive in ``steps`` policy steps: at full
    throttle, as the car of ``_full_throttle_run`` from where it is as fast (at 10 Hz a
    faster car accelerates less but never falls behind a slower one, so no car goes
    farther)."""
    speeds, distances, top = _full_throttle_run(dt, substeps)
    k = int(np.searchsorted(speeds, speed_ms))  # the first as fast (past the run: at top)
    last = len(speeds) - 1

    def covered(j: int) -> float:  # past the run's end, at a speed no car passes
        return distances[min(j, last)] + max(j - last, 0) * substeps * dt * top

    return covered(k + steps) - covered(k)


def _length(vector: np.ndarray) -> float:
    """``np.linalg.norm`` of a vector, the same float, without its wrapper's cost (a third
    of it: this runs three times a step)."""
    return math.sqrt(vector.dot(vector))


def _pose_key(position: np.ndarray, heading: float) -> bytes:
    """A pose as the bytes of its position and heading: the key of the overlaps memos."""
    return position.tobytes() + np.float64(heading).tobytes()


def _near(objects: np.ndarray, position: np.ndarray, radius_m: float) -> np.ndarray:
    """Which rows of ``objects`` (..., x, y, ...) lie within a square of half-side
    ``radius_m`` around ``position`` (broadcast against them)."""
    return np.abs(objects[..., :2] - position).max(axis=-1) < radius_m


POLICY_HZ = 10
"""Policy steps per second [Hz] (the paper's 10 fps): one action, one camera frame and one
measurement a step. The env's default ``policy_frequency``; the expert's noise, the data
set's hours, the benchmark's episode lengths, the videos and MP's rules count time in it."""


def _merged(defaults: dict, config: Mapping, prefix: str) -> dict:
    """``defaults`` updated by ``config``, nested dicts key by key; unknown keys are an error."""
    unknown = set(config) - set(defaults)
    if unknown:
        what = f"{prefix.rstrip('.')} keys" if prefix else "config keys"
        raise ValueError(f"unknown {what} {sorted(unknown)}; valid: "
                         f"{', '.join(sorted(defaults))}")
    merged = dict(defaults)
    for key, value in config.items():
        if isinstance(defaults[key], dict):
            merged[key] = _merged(defaults[key], value, f"{prefix}{key}.")
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def make_camera(cam: dict) -> Camera | ForwardCamera:
    """The camera that ``config["camera"]`` selects."""
    if cam["kind"] == "top_down":
        return Camera(cam["height_px"], cam["width_px"], cam["m_per_px"],
                      cam["ego_row_fraction"], EgoCar.LENGTH, EgoCar.WIDTH)
    if cam["kind"] == "forward":
        return ForwardCamera(**cam["forward"])
    raise ValueError(f"camera kind={cam['kind']!r}; valid: {', '.join(CAMERA_KINDS)}")


TOP_DOWN_VIEW_KEYS = ("height_px", "width_px", "m_per_px", "ego_row_fraction")


def camera_view(cam: Mapping[str, Any]) -> dict[str, Any]:
    """What a camera config shows a policy: its kind and that kind's settings (the other
    kind's are unused). A checkpoint records it, so it is scored on the camera it learnt."""
    if cam["kind"] == "forward":
        return {"kind": "forward", **cam["forward"]}
    return {"kind": cam["kind"], **{k: cam[k] for k in TOP_DOWN_VIEW_KEYS}}


def _budget_s(path_m: float) -> float:
    """CoRL2017's time budget: the route at 10 km/h, plus 10 s."""
    return path_m / 1000.0 / 10.0 * 3600.0 + 10.0


def route_length_m(config: Mapping[str, Any]) -> float | None:
    """The route length [m] of the episode a ``TownEnv`` with ``config`` drives (its budget
    is set by it), None where its route is drawn at random (no ``pose_index``)."""
    cfg = _merged(TownEnv.default_config(), config, "")
    if cfg["pose_index"] is None:
        return None
    start, goal = pose_pair(cfg["town"], cfg["task"], cfg["pose_index"], cfg["pose_set"])
    return Route(load_town(cfg["town"]), start, goal).length_m


class TownEnv(gym.Env):
    """A TownBench episode: drive from a start pose to a goal pose within the time budget."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": POLICY_HZ}

    def __init__(self, config: dict | None = None, render_mode: str | None = None) -> None:
        self.config = self.default_config()
        self.configure(config or {})
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}; valid: None, 'rgb_array'")
        self.render_mode = render_mode
        cfg = self.config
        self.town = load_town(cfg["town"])
        self.task = get_task(cfg["task"])
        if cfg["pose_index"] is not None:
            # validates the index and the pose set
            pose_pair(cfg["town"], cfg["task"], cfg["pose_index"], cfg["pose_set"])
        self.camera = make_camera(cfg["camera"])
        self.weather = Weather.from_name(cfg["weather"], self.camera.shape)
        # towns with equal views render together (``observe_towns``)
        self._view_key = (cfg["town"], cfg["weather"], json.dumps(cfg["camera"], sort_keys=True))
        freq = cfg["simulation_frequency"], cfg["policy_frequency"]
        if freq[1] <= 0 or freq[0] % freq[1]:
            raise ValueError(f"simulation_frequency={freq[0]} must be a positive multiple of "
                             f"policy_frequency={freq[1]}")
        self.dt = 1.0 / freq[0]
        self.substeps = freq[0] // freq[1]
        self.raster = town_raster(cfg["town"])
        vehicles, pedestrians = (DYNAMIC_TRAFFIC[cfg["town"]] if self.task.dynamic
                                 else (0, 0))
        vehicles = vehicles if cfg["vehicles"] is None else cfg["vehicles"]
        pedestrians = pedestrians if cfg["pedestrians"] is None else cfg["pedestrians"]
        self.traffic = Traffic(self.town, vehicles, pedestrians)
        self.footprint = Footprint(EgoCar.LENGTH, EgoCar.WIDTH)
        self.road = Road(self.town.network, vehicles=[], np_random=None)
        h, w = self.camera.shape
        self.observation_space = spaces.Dict({
            "image": spaces.Box(0, 255, (h, w, 3), np.uint8),
            "speed": spaces.Box(0.0, MAX_SPEED_KMH, (1,), np.float32),
            "command": spaces.Discrete(NUM_COMMANDS),
        })
        if cfg["labels"]:
            self.observation_space["labels"] = spaces.Box(0, len(SemanticClass) - 1, (h, w),
                                                          np.uint8)
        self.action_space = spaces.Box(np.array([-1.0, 0.0, 0.0], np.float32),
                                       np.array([1.0, 1.0, 1.0], np.float32))
        self.ego: EgoCar | None = None
        # the pose last measured (position and heading bytes) and its overlaps of the town;
        # the same for the pose a hit last put the car back to (a pinned car's, every step)
        self._overlaps: tuple[bytes, tuple[float, float, bool]] | None = None
        self._put_back_overlaps: tuple[bytes, tuple[float, float, bool]] | None = None
        self.collision_intensity = CollisionIntensity()

    @classmethod
    def default_config(cls) -> dict:
        """The default configuration, highway-env style: the settings of ``TownSchema`` (their
        units and meaning there) and the ones the benchmark fixes."""
        return {
            **defaults(TownSchema),
            "pose_set": "corl2017",  # corl2017 | path2: the new-path Navigation routes
            "policy_frequency": POLICY_HZ,  # [Hz]
            "simulation_frequency": 10,  # [Hz]
            "command_distance_m": 20.0,  # [m] before an intersection
            "success_distance_m": 2.0,  # [m] from the goal
        }

    def configure(self, config: dict) -> None:
        """Merge ``config`` into the configuration; unknown keys are an error."""
        self.config = _merged(self.config, config, "")

    # -- episode ----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None
              ) -> tuple[dict, dict]:
        super().reset(seed=seed)
        pose_index = (options or {}).get("pose_index", self.config["pose_index"])
        if pose_index is None:
            start, goal = self._random_route()
        else:
            start, goal = pose_pair(self.config["town"], self.task.name, pose_index,
                                    self.config["pose_set"])
        self.route = Route(self.town, start, goal)
        position, heading = self.town.pose_on_lane(start.lane, start.s)
        self.ego = EgoCar(self.road, position.astype(float).copy(), float(heading), 0.0)
        self.road.vehicles = [self.ego]
        self.lane, self.route_index = start.lane, 0
        self.lane_s = start.s
        self.budget_s = _budget_s(self.route.length_m)
        self.time_s = 0.0
        self.frame = 0
        self.distance_to_goal_m = self.route.length_m
        self.traffic.reset(self.np_random, keep_clear=position[None, :])
        self._agents = self.traffic.vehicle_boxes(), self.traffic.pedestrian_dots()
        self.measurements = Measurements()
        self._overlaps = self._put_back_overlaps = None  # a reconfigured env may be elsewhere
        self.collision_intensity.reset()
        self._action = np.zeros(3)
        self._distance_driven = 0.0
        self._success = False
        return self._observe(), self._info()

    def _random_route(self) -> tuple[Pose, Pose]:
        """A random route that satisfies the task (the training mode)."""
        for _ in range(500):
            start, goal = random_pose(self.town, self.np_random), random_pose(self.town,
                                                                              self.np_random)
            if self.task.accepts(Route(self.town, start, goal)):
                return start, goal
        raise RuntimeError(f"no random {self.task.name} route found in {self.town.name}")

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        reward, terminated, truncated = self.advance(action)
        return self._observe(), reward, terminated, truncated, self._info()

    def advance(self, action: np.ndarray) -> tuple[float, bool, bool]:
        """``step`` without the observation: the reward, terminated and truncated.

        A step is three parts: ``move`` (the car and the traffic), ``measure_towns`` (what
        the car overlaps where it moved) and ``settle`` (a hit puts it back; the route, the
        end of the episode). ``TownBatchEnv`` measures and observes its towns together
        (``observe_towns``) between the parts; ``step`` does it for this one alone."""
        self.move(action)
        return self.settle(measure_towns([self])[0])

    def move(self, action: np.ndarray) -> None:
        """The car acts on ``action`` (steer, throttle, brake) for a policy step, and the
        traffic around it moves."""
        move_towns([self], [action])

    def _act(self, action: np.ndarray) -> None:
        """The car takes ``action`` (checked and clipped by ``move_towns``) for the policy
        step that ``move_towns`` drives."""
        steer, throttle, brake = action
        self._action = action
        ego = self.ego
        self._before = ego.position.copy(), ego.heading
        accel = throttle_accel_ms2(throttle, ego.speed) - brake * MAX_BRAKE_MS2 - (
            resistance_ms2(ego.speed))
        ego.act({"steering": steer * MAX_STEER_RAD, "acceleration": accel})

    def settle(self, m: Measurements) -> tuple[float, bool, bool]:
        """The end of a step from what the car overlaps where it moved (``m``): the reward,
        terminated and truncated."""
        ego, before = self.ego, self._before
        displacement_m = ego.position - before[0]
        if m.collided:
            # the car is stopped where it was, as a real car stops at what it hits
            ego.position, ego.heading, ego.speed = before[0], before[1], 0.0
            pose = _pose_key(ego.position, ego.heading)
            if self._put_back_overlaps is None or self._put_back_overlaps[0] != pose:
                self._put_back_overlaps = pose, self.footprint.overlaps(
                    self.raster, ego.position, ego.heading)
            m.offroad_fraction, m.opposite_lane_fraction, _ = self._put_back_overlaps[1]
        self.measurements = m
        self.collision_intensity.update(ego.position, _length(displacement_m),
                                        m.closing_speed_ms)
        self._distance_driven = _length(ego.position - before[0])
        self._track_route()
        previous = self.distance_to_goal_m
        self.distance_to_goal_m = self._route_remaining()
        # the goal's gap beyond the distance that counts as arrived [m]
        gap_m = _length(ego.position - self.route.goal_position) - (
            self.config["success_distance_m"])
        self._success = gap_m <= 0.0
        terminated = self._success or (m.collided and self.config["terminate_on_collision"])
        truncated = not terminated and (self.time_s >= self.budget_s or (
            self.config["end_out_of_reach"] and self._out_of_reach(gap_m)))
        return float(previous - self.distance_to_goal_m), terminated, truncated

    # -- simulation pieces --------------------------------------------------------------------
    def _track_route(self) -> None:
        """Follow the car from lane to lane, and plan again if it left the route."""
        town, ego = self.town, self.ego
        s, lat = town.lanes[self.lane].local_coordinates(ego.position)
        length = town.lane_length[self.lane]
        if not (0.0 <= s <= length and abs(lat) <= LANE_WIDTH_M / 2):
            lane = None
            if s > length:
                for nxt in town.successors[self.lane]:
                    ns, nlat = town.lanes[nxt].local_coordinates(ego.position)
                    if 0.0 <= ns <= town.lane_length[nxt] and abs(nlat) <= LANE_WIDTH_M / 2:
                        lane, s = nxt, ns
                        # on a route, the next route lane wins over a lane beside it
                        if self._on_route_next(nxt):
                            break
            if lane is None:
                lane, s, _ = town.nearest_lane(ego.position, ego.heading)
            self.lane = lane
        self.lane_s = s
        lanes = self.route.lanes
        if lanes[self.route_index] == self.lane:
            return
        if self._on_route_next(self.lane):
            self.route_index += 1
            return
        goal = self.route.goal
        self.route = Route(town, Pose(self.lane, self._clipped_lane_s()), goal)
        self.route_index = 0

    def _out_of_reach(self, gap_m: float) -> bool:
        """Whether the car cannot close ``gap_m`` (to within ``success_distance_m`` of the
        goal) by the last step of its time budget, at full throttle the whole way there."""
        hz = self.config["policy_frequency"]
        # one step more than the budget holds: a float's rounding never cuts a success
        steps_left = math.ceil((self.budget_s - self.time_s) * hz) + 1
        return gap_m > reach_m(self.ego.speed, steps_left, self.dt, self.substeps) + 1e-6

    def _on_route_next(self, lane: int) -> bool:
        k = self.route_index + 1
        return k < len(self.route.lanes) and self.route.lanes[k] == lane

    def _route_remaining(self) -> float:
        return self.route.remaining_m(self.route_index, self._clipped_lane_s())

    # -- outputs ------------------------------------------------------------------------------
    def command(self) -> Command:
        """The planner's command at the car's current place on the route."""
        return self.route.command_at(self.route_index, self._clipped_lane_s(),
                                     self.config["command_distance_m"])

    def _clipped_lane_s(self) -> float:
        return min(max(self.lane_s, 0.0), float(self.town.lane_length[self.lane]))

    def _observe(self) -> dict:
        return observe_towns([self])[0]

    def _info(self) -> dict[str, Any]:
        m, a = self.measurements, self._action
        # numpy scalars: torchrl's info reader wants a dtype on every value
        values = {
            "speed_kmh": self.ego.speed * 3.6,
            "steer": a[0],
            "throttle": a[1],
            "brake": a[2],
            "offroad_fraction": m.offroad_fraction,
            "opposite_lane_fraction": m.opposite_lane_fraction,
            "collision_vehicle": m.collision_vehicle,
            "collision_pedestrian": m.collision_pedestrian,
            "collision_static": m.collision_static,
            "distance_to_goal_m": self.distance_to_goal_m,
            "time_left_s": self.budget_s - self.time_s,
            "success": self._success,
            "distance_driven_m": self._distance_driven,
            **{f"collision_intensity_{kind}": total
               for kind, total in self.collision_intensity.total_kgms.items()},
        }
        return {k: np.bool_(v) if isinstance(v, bool) else np.float32(v)
                for k, v in values.items()}

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        from cirl_trl.envs.overview import render_frame

        return render_frame(self)


def move_towns(towns: Sequence[TownEnv], actions: Sequence[np.ndarray] | np.ndarray) -> None:
    """``TownEnv.move`` of each of ``towns`` with its action (one row of ``actions``, each
    checked and clipped to the action space together): the traffic of towns in one
    ``TrafficBatch`` (a ``TownBatchEnv``'s) moves in one batched step per simulation step,
    as it would town by town."""
    if not towns:
        return
    for town in towns:
        if town.ego is None:
            raise RuntimeError("call reset() before step()")
    given = actions
    actions = np.asarray(actions, dtype=np.float64).reshape(len(towns), -1)
    if actions.shape[1] != 3 or not np.all(np.isfinite(actions)):
        shown = given[0] if len(towns) == 1 else given
        raise ValueError(f"action must be 3 finite numbers (steer, throttle, brake), got "
                         f"{shown!r}")
    space = towns[0].action_space  # every town's: the same bounds
    for town, action in zip(towns, np.clip(actions, space.low, space.high), strict=True):
        town._act(action)
    for substep in range(max(town.substeps for town in towns)):
        groups: dict[tuple[TrafficBatch, float], list[TownEnv]] = {}
        for town in towns:
            if substep < town.substeps:
                town.ego.step(town.dt)
                groups.setdefault((town.traffic.batch, town.dt), []).append(town)
        for (batch, dt), members in groups.items():
            batch.step(dt, [town.traffic.batch_row for town in members],
                       [ego_state(town.ego.position, town.ego.heading, town.ego.speed)
                        for town in members])
    agents: dict[TrafficBatch, tuple[np.ndarray, np.ndarray]] = {}
    for town in towns:
        town.frame += 1
        town.time_s = town.frame / town.config["policy_frequency"]  # no drift from summing
        traffic = town.traffic
        if traffic.batch not in agents:
            agents[traffic.batch] = traffic.batch.agents()
        boxes, dots = agents[traffic.batch]
        town._agents = (boxes[traffic.batch_row, :traffic.n_vehicles],
                        dots[traffic.batch_row, :traffic.n_pedestrians])


def measure_towns(towns: Sequence[TownEnv]) -> list[Measurements]:
    """What the car of each of ``towns`` overlaps where it moved this step (``move``): the
    footprint's lane overlaps under it and what it hits, every test over all the towns at
    once (one footprint gather per town model, one box test over every town's traffic)."""
    n = len(towns)
    positions = np.stack([town.ego.position for town in towns])
    headings = np.array([town.ego.heading for town in towns])
    boxes = np.column_stack([positions, headings, np.full(n, EgoCar.LENGTH),
                             np.full(n, EgoCar.WIDTH)])
    offroad, opposite = np.empty(n), np.empty(n)
    static = np.zeros(n, dtype=bool)
    # a car standing where it stood overlaps the town as it did: only the others are tested
    by_model: dict[str, list[tuple[int, bytes]]] = {}
    for k, town in enumerate(towns):
        pose = _pose_key(positions[k], headings[k])
        if town._overlaps is not None and town._overlaps[0] == pose:
            offroad[k], opposite[k], static[k] = town._overlaps[1]
        else:
            by_model.setdefault(town.config["town"], []).append((k, pose))
    for members in by_model.values():
        m, raster = np.array([k for k, _ in members]), towns[members[0][0]].raster
        offroad[m], opposite[m], static[m] = towns[m[0]].footprint.overlaps_batch(
            raster, positions[m], headings[m])  # in a building: a static collision
        near, prop = np.nonzero(_near(raster.props[None], positions[m, None], 4.0))
        if near.size:
            static[m[near[box_circles_overlap(boxes[m[near]], raster.props[prop])]]] = True
        for k, pose in members:
            towns[k]._overlaps = pose, (offroad[k], opposite[k], static[k])
    vehicle_town, vehicle = _agent_hits(towns, boxes, 0, 6.0, boxes_overlap)
    pedestrian_town, _ = _agent_hits(towns, boxes, 1, 4.0, box_circles_overlap)
    pedestrian = np.zeros(n, dtype=bool)
    pedestrian[pedestrian_town] = True
    # hits are rare: only the towns with one look up theirs
    hit_vehicles = ({k: vehicle[vehicle_town == k] for k in np.unique(vehicle_town)}
                    if vehicle_town.size else {})
    return [_measurements(town, offroad[k], opposite[k], hit_vehicles.get(k, _NO_HITS),
                          bool(pedestrian[k]), bool(static[k]))
            for k, town in enumerate(towns)]


_NO_HITS = np.zeros(0, dtype=np.intp)


def _agent_hits(towns: Sequence[TownEnv], boxes: np.ndarray, which: int, radius_m: float,
                test: Callable[[np.ndarray, np.ndarray], np.ndarray]
                ) -> tuple[np.ndarray, np.ndarray]:
    """The agents (``which``: 0 vehicles, 1 pedestrians, of ``TownEnv._agents``) that each
    town's car (``boxes``) touches, tested within ``radius_m`` of it: their towns, and
    their indices among their town's agents."""
    agents = [town._agents[which] for town in towns]
    sizes = [len(a) for a in agents]
    if not sum(sizes):  # no traffic of this kind (a static task)
        return _NO_HITS, _NO_HITS
    if len(towns) == 1:  # a lone town's car broadcasts over its agents: nothing to gather
        owner, agents, cars = np.zeros(sizes[0], dtype=np.intp), agents[0], boxes[0, :2]
    else:
        owner = np.repeat(np.arange(len(towns)), sizes)
        agents, cars = np.concatenate(agents), boxes[owner, :2]
    near = np.flatnonzero(_near(agents, cars, radius_m))
    if not near.size:  # nothing within reach, the usual case
        return _NO_HITS, _NO_HITS
    hit = near[test(boxes[owner[near]], agents[near])]
    return owner[hit], hit - np.cumsum([0, *sizes])[owner[hit]]


def _measurements(town: TownEnv, offroad: float, opposite: float, hit_vehicles: np.ndarray,
                  pedestrian: bool, static: bool) -> Measurements:
    """One town's ``Measurements``, with the closing speed of each kind it hit."""
    m = Measurements(offroad_fraction=float(offroad), opposite_lane_fraction=float(opposite),
                     collision_vehicle=bool(len(hit_vehicles)), collision_pedestrian=pedestrian,
                     collision_static=static)
    if not m.collided:
        return m
    velocity_ms = (town.ego.position - town._before[0]) * town.config["policy_frequency"]
    speed_ms = float(np.linalg.norm(velocity_ms))
    if m.collision_vehicle:  # the other car's velocity counts: it may drive into the ego
        heading = town._agents[0][hit_vehicles, 2]
        theirs = town.traffic.vehicle_speeds_ms()[hit_vehicles, None] * np.column_stack(
            [np.cos(heading), np.sin(heading)])
        m.closing_speed_ms["vehicle"] = float(np.linalg.norm(velocity_ms - theirs, axis=1).max())
    # pedestrians walk at most 1.6 m/s and never step into a car box: the car's speed
    if m.collision_pedestrian:
        m.closing_speed_ms["pedestrian"] = speed_ms
    if m.collision_static:
        m.closing_speed_ms["static"] = speed_ms
    return m


def observe_towns(towns: Sequence[TownEnv]) -> list[dict]:
    """The observations of ``towns`` at their current step, one dict each.

    Towns of one town model under one weather that look through equal top-down cameras are
    rendered and weathered as one batch: a scoring batch of 25 towns costs a few gathers,
    not 25 times as many numpy calls. The images are exactly those of each town alone.
    """
    groups: dict[tuple, list[int]] = {}
    for k, town in enumerate(towns):
        # a forward camera renders each town on its own
        groups.setdefault(town._view_key if isinstance(town.camera, Camera) else (k,),
                          []).append(k)
    images, labels = [None] * len(towns), [None] * len(towns)
    for members in groups.values():
        first = towns[members[0]]
        frames = np.array([towns[k].frame for k in members])
        # colours and labels are those of the appearance codes: one render serves both
        codes = _render(towns, members, "codes")
        palette, code_class = first.camera.appearance(first.raster)
        weathered = first.weather.colour_codes(codes, frames, palette)
        views = code_class.take(codes) if first.config["labels"] else None
        for i, k in enumerate(members):
            images[k] = weathered[i]
            labels[k] = views[i] if first.config["labels"] else None
    observations = []
    for k, town in enumerate(towns):
        obs = {"image": images[k], "speed": np.array([town.ego.speed * 3.6], dtype=np.float32),
               "command": int(town.command())}
        if town.config["labels"]:  # the classes of exactly the pixels of the image
            obs["labels"] = labels[k]
        observations.append(obs)
    return observations


def _render(towns: Sequence[TownEnv], members: list[int], layer: str) -> np.ndarray:
    """The camera views (k, H, W[, 3]) of ``towns[k]`` for ``k`` in ``members``, of one of
    ``camera.LAYERS``: one batch through a shared top-down camera, else the one town's own
    (forward) camera."""
    first = towns[members[0]]
    if not isinstance(first.camera, Camera):
        return first.camera.render_layer(first.raster, first.ego.position, first.ego.heading,
                                         *first._agents, layer)[None]
    return first.camera.render_batch(
        first.raster, np.stack([towns[k].ego.position for k in members]),
        np.array([towns[k].ego.heading for k in members]),
        [towns[k]._agents[0] for k in members], [towns[k]._agents[1] for k in members],
        layer)
