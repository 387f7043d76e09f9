"""Infractions as CARLA 0.8.4's benchmark metrics module counts them, and the CARLA
Leaderboard's driving score.

CARLA's module (``driving_benchmark/metrics.py``, with the ``metrics_parameters`` of its
experiment suite) reads one measurement per kind every frame: the fraction of the car off
the road, the fraction in the opposite lane, the accumulated collision intensity with
static objects, vehicles, pedestrians. An infraction is counted at a frame where the
measurement has *risen* by more than the kind's threshold since ``frames_skip`` frames
before; then ``frames_recount`` frames pass before the next one of that kind can count.
So a car that stays on the sidewalk, or pinned against a pole, counts once, and a car
that drifts onto the sidewalk slowly (less than the threshold in ``frames_skip`` frames)
not at all. Collisions count only in the dynamic task (Nav. dynamic) of CoRL2017's
tables; in the other tasks they are recorded as 0.

Two details differ from the module, where it reads as unintended: a frame less than
``frames_skip`` after the start compares with the first frame (numpy's negative index
compares it with the episode's last frames there), and the off-road and opposite-lane
counts keep separate recount windows (the module's one loop lets an off-road infraction
skip the opposite-lane checks of its window too).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from cirl_trl.envs.tasks import get_task


@dataclass(frozen=True)
class InfractionRule:
    """How one kind of infraction is counted from its measurement."""

    measurement: str
    """The env measurement (``town_env.INFO_KEYS``) it is counted from."""
    threshold: float
    """A rise of more than this over ``frames_skip`` frames is an infraction."""
    frames_skip: int
    """How many frames back the rise is measured from."""
    frames_recount: int
    """Frames after an infraction in which no other of its kind is counted."""


# CARLA 0.8.4, driving_benchmark/experiment_suites/experiment_suite.py, metrics_parameters
# (intersection_offroad, intersection_otherlane, collision_other, collision_vehicles,
# collision_pedestrians); TownBench's collision intensity is in CARLA's unit, kg m/s
# (envs/measurements.CollisionIntensity)
OFFROAD_RULE = InfractionRule("offroad_fraction", 0.3, 10, 20)
OPPOSITE_LANE_RULE = InfractionRule("opposite_lane_fraction", 0.4, 10, 20)
STATIC_COLLISION_RULE = InfractionRule("collision_intensity_static", 400.0, 10, 20)
VEHICLE_COLLISION_RULE = InfractionRule("collision_intensity_vehicle", 400.0, 10, 30)
PEDESTRIAN_COLLISION_RULE = InfractionRule("collision_intensity_pedestrian", 300.0, 5, 100)

INFRACTION_RULES: dict[str, InfractionRule] = {
    "opposite_lane": OPPOSITE_LANE_RULE,
    "offroad": OFFROAD_RULE,
    "collision_vehicle": VEHICLE_COLLISION_RULE,
    "collision_pedestrian": PEDESTRIAN_COLLISION_RULE,
    "collision_static": STATIC_COLLISION_RULE,
}
"""CoRL2017's infractions, reported as km driven per infraction, by kind."""
INFRACTION_KINDS = tuple(INFRACTION_RULES)
COLLISION_KINDS = ("collision_vehicle", "collision_pedestrian", "collision_static")

LEADERBOARD_PENALTIES = {"collision_pedestrian": 0.50, "collision_vehicle": 0.60,
                         "collision_static": 0.65}
"""The CARLA Leaderboard's penalty factor per infraction that TownBench has. Its others
(red light 0.70, stop sign 0.80) need traffic lights and stop signs, which TownBench's
towns do not have."""


def count_infractions(values: Sequence[float] | np.ndarray, rule: InfractionRule) -> int:
    """The infractions of ``rule``'s kind in one episode's measurement, a value per frame
    from the reset on."""
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 1 or not np.all(np.isfinite(values)):
        raise ValueError(f"{rule.measurement}: want a 1-d sequence of finite values, got "
                         f"shape {values.shape}")
    frames = np.arange(len(values))
    rises = values - values[np.maximum(frames - rule.frames_skip, 0)]
    count, free_from = 0, 0
    for frame in np.flatnonzero(rises > rule.threshold):
        if frame >= free_from:
            count += 1
            free_from = frame + rule.frames_recount + 1
    return count


def corl2017_infractions(counts: Mapping[str, int], task: str) -> dict[str, int]:
    """An episode's ``counts`` as CoRL2017's tables take them: collisions only in the
    dynamic task, 0 in the others."""
    dynamic = get_task(task).dynamic
    return {kind: counts[kind] if dynamic or kind not in COLLISION_KINDS else 0
            for kind in INFRACTION_KINDS}


def route_completion(initial_distance_m: float, final_distance_m: float) -> float:
    """CARLA's ``episodes_completion``, (initial - final distance to the goal) / initial,
    at least 0: an episode that ends farther from the goal than it started (TownBench
    plans again from wherever the car left its route) completed nothing."""
    if not initial_distance_m > 0:
        raise ValueError(f"initial distance to the goal {initial_distance_m} m must be > 0")
    return max((initial_distance_m - final_distance_m) / initial_distance_m, 0.0)


def driving_score(completion: float, counts: Mapping[str, int]) -> float:
    """The CARLA Leaderboard's driving score of an episode: its route completion times each
    infraction's penalty factor, once per infraction (collisions in every task)."""
    penalty = 1.0
    for kind, factor in LEADERBOARD_PENALTIES.items():
        penalty *= factor ** counts[kind]
    return completion * penalty


__all__ = [
    "COLLISION_KINDS",
    "INFRACTION_KINDS",
    "INFRACTION_RULES",
    "LEADERBOARD_PENALTIES",
    "InfractionRule",
    "corl2017_infractions",
    "count_infractions",
    "driving_score",
    "route_completion",
]
