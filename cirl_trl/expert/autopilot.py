"""A route-following autopilot with privileged access to the town env's state.

Lateral control follows the planned route's lane centre line (curvature feedforward with
heading and cross-track feedback); longitudinal
control is a proportional speed controller towards a target that drops before turns, for
vehicles and pedestrians in the corridor ahead, and when the goal is near, so the car
stops on it.
"""

from __future__ import annotations

import numpy as np

from cirl_trl.envs.town_env import MAX_STEER_RAD, TownEnv, resistance_ms2, throttle_accel_ms2
from cirl_trl.envs.towns import NODE_HALF_SIZE_M

CRUISE_SPEED_KMH = 25.0
TURN_SPEED_KMH = 12.0
COMFORT_DECEL_MS2 = 2.0
SLOW_DOWN_BEFORE_TURN_M = 15.0
STOP_GAP_M = 3.0
"""Bumper gap kept to an obstacle ahead when stopped [m]."""
CLEARANCE_M = 1.6
"""A path point closer than this to an agent's outline is blocked: half the car's width
plus a margin [m]."""
PREVIEW_M = 1.0
"""How far ahead the lateral control reads the route's curvature [m]."""
CROSS_TRACK_GAIN = 1.5
"""Stanley gain of the cross-track error [1/s]."""
HEADWAY_S = 1.0
"""Time gap kept to the agent ahead, on top of ``STOP_GAP_M`` [s]."""
PREDICTION_S = 1.5
"""How far ahead in time the agents' motion is extrapolated [s]."""
APPROACH_M = 6.0
"""A moving vehicle this close to an intersection square is about to cross it [m]."""
JUNCTION_CHECK_M = 10.0
"""From this far before an intersection the car checks that nobody is crossing it [m]."""


class Autopilot:
    """Drives ``env`` along its route: ``act()`` gives (steer, throttle, brake)."""

    def __init__(self, env: TownEnv, cruise_speed_kmh: float = CRUISE_SPEED_KMH,
                 turn_speed_kmh: float = TURN_SPEED_KMH) -> None:
        self.env = env
        self.cruise_ms = cruise_speed_kmh / 3.6
        self.turn_ms = turn_speed_kmh / 3.6
        self._previous_dots = np.zeros((0, 2))

    def route_points(self, distances_m: np.ndarray) -> np.ndarray:
        """Points (n, 2) of the route's centre line ``distances_m`` ahead of the car's lane
        position (the last lane is extended at its end)."""
        env, town = self.env, self.env.town
        lanes = np.asarray(env.route.lanes[env.route_index:env.route_index + 8])
        lengths = town.lane_length[lanes]
        ends = np.cumsum(lengths)
        s = max(env.lane_s, 0.0) + np.asarray(distances_m, dtype=float)
        k = np.minimum(np.searchsorted(ends, s, side="right"), len(lanes) - 1)
        return town.pose_on_lane(lanes[k], s - (ends[k] - lengths[k]))[0]

    def _turn_ahead_m(self) -> float:
        """Distance [m] to the start of the next turning lane of the route (inf if none)."""
        env, town = self.env, self.env.town
        lanes = env.route.lanes
        gap = -max(env.lane_s, 0.0)
        for lane in lanes[env.route_index:]:
            if abs(town.lane_turn[lane]) > 0.5:
                return max(gap, 0.0)
            gap += town.lane_length[lane]
        return np.inf

    def target_speed_ms(self) -> float:
        """The speed the autopilot aims for now [m/s]."""
        turn_m = self._turn_ahead_m()
        target = self.cruise_ms
        if turn_m < SLOW_DOWN_BEFORE_TURN_M:
            target = self.turn_ms
        else:  # brake smoothly towards the turn speed
            target = min(target, np.sqrt(self.turn_ms**2 + 2 * COMFORT_DECEL_MS2 * (
                turn_m - SLOW_DOWN_BEFORE_TURN_M)))
        goal_m = max(self.env.distance_to_goal_m - 0.5, 0.0)
        obstacle_m = max(self.obstacle_ahead_m() - STOP_GAP_M
                         - HEADWAY_S * self.env.ego.speed, 0.0)
        stop_m = min(goal_m, obstacle_m)
        if self.junction_busy():  # stop at the end of the lane, before the square
            stop_m = min(stop_m, max(self.env.town.lane_length[self.env.lane]
                                     - self.env.lane_s - 1.0, 0.0))
        return float(min(target, np.sqrt(2 * COMFORT_DECEL_MS2 * stop_m)))

    def obstacle_ahead_m(self) -> float:
        """Free distance [m] from the car's front to the first agent its path runs into.

        The path is the route's centre line, so agents in a turn are seen; an agent blocks
        it where the path passes within ``CLEARANCE_M`` of the agent's outline. Agents count
        where they are and where they will be over the next ``PREDICTION_S`` at their
        current velocity, so a pedestrian stepping off the kerb or a car cutting across an
        intersection is seen in time.
        """
        env, ego = self.env, self.env.ego
        boxes, dots = env.traffic.vehicle_boxes(), env.traffic.pedestrian_dots()
        walked = (dots[:, :2] - self._previous_dots if len(self._previous_dots) == len(dots)
                  else np.zeros((len(dots), 2)))
        self._previous_dots = dots[:, :2].copy()
        speeds = env.traffic.vehicle_speeds_ms()
        driven = np.stack([np.cos(boxes[:, 2]), np.sin(boxes[:, 2])], 1) * speeds[:, None]
        # every agent as an oriented box: x, y, heading, length, width
        agents = np.concatenate([boxes, np.column_stack(
            [dots[:, :2], np.zeros(len(dots)), 2 * dots[:, 2], 2 * dots[:, 2]])])
        velocity = np.concatenate([driven, walked * env.config["policy_frequency"]])
        if not len(agents):
            return np.inf
        reach = 8.0 + 2.0 * ego.speed + ego.speed**2 / (2 * COMFORT_DECEL_MS2)
        near = np.sum((agents[:, :2] - ego.position) ** 2, axis=1) < (reach + 10.0) ** 2
        if not near.any():
            return np.inf
        agents, velocity = agents[near], velocity[near]
        future = [agents] + [np.column_stack([agents[:, :2] + t * velocity, agents[:, 2:]])
                             for t in np.arange(0.5, PREDICTION_S + 1e-9, 0.5)]
        agents = np.concatenate(future)
        path = self.route_points(np.arange(0.0, reach + 1.0, 1.0))
        d = path[None, :, :] - agents[:, None, :2]  # (agents, path points, 2)
        c, s = np.cos(agents[:, 2])[:, None], np.sin(agents[:, 2])[:, None]
        ex = np.maximum(np.abs(d[..., 0] * c + d[..., 1] * s) - agents[:, 3:4] / 2, 0.0)
        ey = np.maximum(np.abs(-d[..., 0] * s + d[..., 1] * c) - agents[:, 4:5] / 2, 0.0)
        blocked = np.hypot(ex, ey) < CLEARANCE_M
        hit = np.flatnonzero(blocked.any(axis=0))
        if not len(hit):
            return np.inf
        # path samples are 1 m apart from the car's centre
        return max(float(hit[0]) - ego.LENGTH / 2, 0.0)

    def junction_busy(self) -> bool:
        """Whether the car is about to enter an intersection another vehicle is crossing.

        Vehicles obey their own junction slots but the car has none, so it waits at the
        stop line while another vehicle is inside the intersection square, about to enter
        it, or on its way to it with the slot of a move that crosses the car's: entering
        before that one, the car would stop in its path and it in the car's, both for ever.
        """
        env, town = self.env, self.env.town
        lanes = env.route.lanes
        k = env.route_index
        if town.is_connector[lanes[k]] or k + 1 >= len(lanes):
            return False
        if town.lane_length[lanes[k]] - env.lane_s > JUNCTION_CHECK_M:
            return False
        node = town.node_positions[town.lane_node[lanes[k + 1]]]
        boxes = env.traffic.vehicle_boxes()
        if not len(boxes):
            return False
        offset = node - boxes[:, :2]
        inside = np.abs(offset).max(axis=1) < NODE_HALF_SIZE_M + 1.0
        # moving vehicles about to enter the square count too
        towards = (offset[:, 0] * np.cos(boxes[:, 2]) + offset[:, 1] * np.sin(boxes[:, 2])) > 0
        moving = env.traffic.vehicle_speeds_ms() > 0.5
        coming = towards & (np.abs(offset).max(axis=1) < NODE_HALF_SIZE_M + APPROACH_M) & moving
        # a stopped slot holder is left out: it may be waiting for the car
        crossing = env.traffic.slot_conflicts(lanes[k + 1]) & moving
        return bool((inside | coming | crossing).any())

    def _curvature_ahead(self, distance_m: float) -> float:
        """Signed curvature [1/m] of the route ``distance_m`` ahead (positive: right turn)."""
        env, town = self.env, self.env.town
        k, s = env.route_index, max(env.lane_s, 0.0) + distance_m
        while k + 1 < len(env.route.lanes) and s > town.lane_length[env.route.lanes[k]]:
            s -= town.lane_length[env.route.lanes[k]]
            k += 1
        lane = env.route.lanes[k]
        return float(town.lane_turn[lane] / town.lane_length[lane])

    def steer(self) -> float:
        """Lateral control: the route's curvature fed forward, plus heading and cross-track
        feedback (Stanley style), so the car holds the lane centre through tight turns."""
        env, ego = self.env, self.env.ego
        lane = env.town.lanes[env.route.lanes[env.route_index]]
        s, lateral = lane.local_coordinates(ego.position)
        curvature = self._curvature_ahead(PREVIEW_M)
        # the bicycle model turns on a radius R when sin(beta) = (L / 2) / R
        beta = np.arcsin(np.clip(curvature * ego.LENGTH / 2, -1.0, 1.0))
        feedforward = np.arctan(2 * np.tan(beta))
        # the car's centre moves at the slip angle beta to its body, so on the lane's arc the
        # body points beta inside the lane heading: that is no heading error (counting it
        # as one cut every turn by about a metre)
        heading_error = (lane.heading_at(max(s, 0.0)) - beta - ego.heading + np.pi) % (
            2 * np.pi) - np.pi
        feedback = heading_error - np.arctan(CROSS_TRACK_GAIN * lateral / (ego.speed + 1.0))
        return float(np.clip((feedforward + feedback) / MAX_STEER_RAD, -1.0, 1.0))

    def act(self) -> np.ndarray:
        """The autopilot's action (steer, throttle, brake) for the current state."""
        ego = self.env.ego
        target = self.target_speed_ms()
        error = target - ego.speed
        # feedforward: the throttle that holds the target speed against the resistance
        hold = resistance_ms2(target) / max(throttle_accel_ms2(1.0, target), 1e-6)
        throttle = float(np.clip(hold + 0.5 * error, 0.0, 1.0)) if target > 0.1 else 0.0
        brake = float(np.clip(-0.5 * error, 0.0, 1.0)) if error < -0.3 else 0.0
        return np.array([self.steer(), throttle, brake], dtype=np.float32)
