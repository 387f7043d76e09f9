"""A route-following autopilot with privileged access to the town env's state.

Lateral control is pure pursuit on the planned route's lane centre line; longitudinal
control is a proportional speed controller towards a target that drops before turns, for
vehicles and pedestrians in the corridor ahead, and when the goal is near, so the car
stops on it.
"""

from __future__ import annotations

import numpy as np

from cirl_trl.envs.town_env import MAX_STEER_RAD, TownEnv

CRUISE_SPEED_KMH = 25.0
TURN_SPEED_KMH = 12.0
COMFORT_DECEL_MS2 = 2.0
SLOW_DOWN_BEFORE_TURN_M = 15.0
STOP_GAP_M = 3.0
"""Bumper gap kept to an obstacle ahead when stopped [m]."""
CORRIDOR_HALF_WIDTH_M = 2.2
"""Half-width of the corridor ahead in which an agent is an obstacle [m]."""


class Autopilot:
    """Drives ``env`` along its route: ``act()`` gives (steer, throttle, brake)."""

    def __init__(self, env: TownEnv, cruise_speed_kmh: float = CRUISE_SPEED_KMH,
                 turn_speed_kmh: float = TURN_SPEED_KMH) -> None:
        self.env = env
        self.cruise_ms = cruise_speed_kmh / 3.6
        self.turn_ms = turn_speed_kmh / 3.6

    def _point_ahead(self, distance_m: float) -> np.ndarray:
        """The route's centre-line point ``distance_m`` ahead of the car's lane position."""
        env, town = self.env, self.env.town
        k, s = env.route_index, max(env.lane_s, 0.0) + distance_m
        while k + 1 < len(env.route.lanes) and s > town.lane_length[env.route.lanes[k]]:
            s -= town.lane_length[env.route.lanes[k]]
            k += 1
        return town.pose_on_lane(env.route.lanes[k], s)[0]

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
        obstacle_m = max(self.obstacle_ahead_m() - STOP_GAP_M, 0.0)
        stop_m = min(goal_m, obstacle_m)
        return float(min(target, np.sqrt(2 * COMFORT_DECEL_MS2 * stop_m)))

    def obstacle_ahead_m(self) -> float:
        """Free distance [m] from the front bumper to the nearest agent in the corridor ahead.

        The corridor follows the route's centre line, so agents in a turn are seen.
        """
        env, ego = self.env, self.env.ego
        agents = np.concatenate([env.traffic.vehicle_boxes()[:, :2],
                                 env.traffic.pedestrian_dots()[:, :2]])
        if not len(agents):
            return np.inf
        reach = 6.0 + 2.0 * ego.speed + ego.speed**2 / (2 * COMFORT_DECEL_MS2)
        near = agents[np.sum((agents - ego.position) ** 2, axis=1) < (reach + 5.0) ** 2]
        if not len(near):
            return np.inf
        path = np.array([self._point_ahead(d) for d in np.arange(0.0, reach + 1.0, 1.0)])
        gaps = np.linalg.norm(near[:, None, :] - path[None, :, :], axis=2)
        hits = gaps.min(axis=1) < CORRIDOR_HALF_WIDTH_M
        if not hits.any():
            return np.inf
        along = gaps[hits].argmin(axis=1).min()
        return max(float(along) - ego.LENGTH / 2, 0.0)

    def act(self) -> np.ndarray:
        """The autopilot's action (steer, throttle, brake) for the current state."""
        ego = self.env.ego
        lookahead = max(4.0, 0.8 * ego.speed + 2.0)
        target = self._point_ahead(lookahead) - ego.position
        alpha = np.arctan2(target[1], target[0]) - ego.heading
        delta = np.arctan2(2.0 * ego.LENGTH * np.sin(alpha), np.hypot(*target))
        steer = float(np.clip(delta / MAX_STEER_RAD, -1.0, 1.0))
        error = self.target_speed_ms() - ego.speed
        throttle = float(np.clip(0.5 * error, 0.0, 1.0))
        brake = float(np.clip(-0.4 * error, 0.0, 1.0)) if error < -0.3 else 0.0
        return np.array([steer, throttle, brake], dtype=np.float32)
