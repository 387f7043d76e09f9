"""Simulator measurements: lane overlaps and collisions of the ego car.

CARLA reports the fraction of the car over the sidewalk / off-road and over the opposite
lane, and collisions by kind. Here the fractions are taken over a grid of points of the
car's footprint, looked up in the town's class and lane-heading rasters; collisions are
oriented-box and circle tests against the other agents and the props. CARLA 0.8 also
accumulates a collision intensity per kind, which its benchmark counts collisions from;
``CollisionIntensity`` is TownBench's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cirl_trl.envs.raster import SemanticClass, TownRaster

_OFFROAD = np.zeros(len(SemanticClass), dtype=bool)
_OFFROAD[[SemanticClass.SIDEWALK, SemanticClass.VERGE, SemanticClass.BUILDING,
          SemanticClass.PROP]] = True
_SOLID = np.zeros(len(SemanticClass), dtype=bool)
_SOLID[[SemanticClass.BUILDING]] = True

COLLISION_KINDS = ("vehicle", "pedestrian", "static")
EGO_MASS_KG = 1500.0
"""The ego car's mass, a mid-size car's [kg]: it turns a knock's speed into an impulse."""
CONTACT_MARGIN_M = 0.5
"""A contact ends once the car is farther than the larger of this and the distance the
hitting step moved it from where it was put back [m] (room for a car hit standing still)."""


@dataclass
class Measurements:
    """What the simulator measures of the ego car after a step."""

    offroad_fraction: float = 0.0
    opposite_lane_fraction: float = 0.0
    collision_vehicle: bool = False
    collision_pedestrian: bool = False
    collision_static: bool = False
    closing_speed_ms: dict[str, float] = field(default_factory=dict)
    """The speed the car hit each kind with in the step, by ``COLLISION_KINDS`` [m/s]."""

    @property
    def collided(self) -> bool:
        return self.collision_vehicle or self.collision_pedestrian or self.collision_static


class CollisionIntensity:
    """The ego car's collision intensity per kind, accumulated over an episode [kg m/s].

    CARLA 0.8 measures ``collision_vehicles``, ``collision_pedestrians`` and
    ``collision_other`` as the accumulated normal impulse of the car's hits [kg m/s]; its
    benchmark counts a collision when the total rises by more than a threshold (400, or
    300 for pedestrians). TownBench stops the car dead at whatever it hits and the other
    body does not move, so a knock's impulse is the momentum the car loses: ``EGO_MASS_KG``
    x the closing speed. Any knock above 0.27 m/s (1 km/h; 0.2 m/s for a pedestrian)
    passes CARLA's thresholds, as in CARLA.

    The car is put back where it started the step that hit, and from there a car held on
    the throttle creeps into the same body again every other step (at 0.4 m/s at full
    throttle, 600 kg m/s each): a pinning, which CARLA sees as one contact. So a contact
    with a kind lasts while the car stays within the distance it was put back by (at least
    ``CONTACT_MARGIN_M``) of where it was put back, and only a hit outside a contact adds
    to the total.
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.total_kgms = dict.fromkeys(COLLISION_KINDS, 0.0)
        self._contacts: dict[str, tuple[np.ndarray, float]] = {}
        """Per kind in contact: where the car was put back [m], and how far it may go [m]."""

    def update(self, position: np.ndarray, moved_m: float,
               closing_speed_ms: dict[str, float]) -> None:
        """After a step: the car is at ``position`` [m], the step had moved it ``moved_m``
        before any hit put it back, and it hit each kind of ``closing_speed_ms`` at that
        speed [m/s]."""
        for kind, (where, radius_m) in list(self._contacts.items()):
            if np.linalg.norm(position - where) > radius_m:
                del self._contacts[kind]
        for kind, speed_ms in closing_speed_ms.items():
            if kind not in self._contacts:
                self.total_kgms[kind] += EGO_MASS_KG * speed_ms
                self._contacts[kind] = position.copy(), max(CONTACT_MARGIN_M, moved_m)


class Footprint:
    """A grid of points over a car of ``length_m`` x ``width_m``, in the car's frame."""

    def __init__(self, length_m: float, width_m: float, along: int = 7, across: int = 3) -> None:
        self.length_m, self.width_m = length_m, width_m
        a = (np.arange(along) + 0.5) / along - 0.5
        c = (np.arange(across) + 0.5) / across - 0.5
        aa, cc = np.meshgrid(a * length_m, c * width_m, indexing="ij")
        self._ahead, self._right = aa.ravel(), cc.ravel()

    def points_batch(self, positions: np.ndarray, headings: np.ndarray) -> np.ndarray:
        """World positions (k, n, 2) [m] of the footprint points of ``k`` poses."""
        c, s = np.cos(headings)[:, None], np.sin(headings)[:, None]
        return np.stack([positions[:, :1] + self._ahead * c - self._right * s,
                         positions[:, 1:] + self._ahead * s + self._right * c], axis=2)

    def overlaps(self, raster: TownRaster, position: np.ndarray, heading: float
                 ) -> tuple[float, float, bool]:
        """Off-road fraction, opposite-lane fraction and whether the car is in a building."""
        offroad, opposite, solid = self.overlaps_batch(raster, position[None],
                                                       np.array([heading]))
        return float(offroad[0]), float(opposite[0]), bool(solid[0])

    def overlaps_batch(self, raster: TownRaster, positions: np.ndarray, headings: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``overlaps`` of ``k`` poses in one town, as three (k,) arrays."""
        points = self.points_batch(positions, headings)
        index = raster.flat_index(points[..., 0], points[..., 1])
        classes = raster.classes.ravel().take(index, mode="clip")
        lane_heading = raster.lane_heading.ravel().take(index, mode="clip")
        # a point is in the opposite lane when the lane under it runs against the car
        opposite = np.cos(lane_heading - headings[:, None]) < 0.0  # NaN (no lane): False
        points = classes.shape[1]  # counts over it: a mean's fractions, in fewer numpy calls
        return (_OFFROAD.take(classes).sum(axis=1) / points, opposite.sum(axis=1) / points,
                _SOLID.take(classes).any(axis=1))


def boxes_overlap(box: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Which of ``others`` (n, 5) overlap ``box`` (5,), or each its own box of ``box``
    (n, 5); boxes are x, y, heading, length, width.

    Separating-axis test on the four box axes, vectorised over ``others``.
    """
    if not len(others):
        return np.zeros(0, dtype=bool)
    box = np.broadcast_to(box, others.shape)
    d = others[:, :2] - box[:, :2]
    # unit length (u) and width (v) axes of the box and of each other box, (n, 2) each
    u_a = np.stack([np.cos(box[:, 2]), np.sin(box[:, 2])], axis=1)
    u_b = np.stack([np.cos(others[:, 2]), np.sin(others[:, 2])], axis=1)
    v_a, v_b = u_a[:, ::-1] * [-1, 1], u_b[:, ::-1] * [-1, 1]
    separated = np.zeros(len(others), dtype=bool)
    for axis in (u_a, v_a, u_b, v_b):
        def proj(v: np.ndarray, axis: np.ndarray = axis) -> np.ndarray:
            return np.abs(np.sum(v * axis, axis=1))

        reach = (box[:, 3] / 2 * proj(u_a) + box[:, 4] / 2 * proj(v_a)
                 + others[:, 3] / 2 * proj(u_b) + others[:, 4] / 2 * proj(v_b))
        separated |= proj(d) > reach
    return ~separated


def box_circles_overlap(box: np.ndarray, circles: np.ndarray) -> np.ndarray:
    """Which circles (n, 3: x, y, radius) overlap ``box`` (x, y, heading, length, width),
    or each its own box of ``box`` (n, 5)."""
    if not len(circles):
        return np.zeros(0, dtype=bool)
    box = np.broadcast_to(box, (len(circles), 5))
    d = circles[:, :2] - box[:, :2]
    c, s = np.cos(box[:, 2]), np.sin(box[:, 2])
    ahead, right = d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c
    # distance from each centre to the nearest point of the box
    ex = np.maximum(np.abs(ahead) - box[:, 3] / 2, 0.0)
    ey = np.maximum(np.abs(right) - box[:, 4] / 2, 0.0)
    return ex**2 + ey**2 <= circles[:, 2] ** 2
