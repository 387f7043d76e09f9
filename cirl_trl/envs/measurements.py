"""Simulator measurements: lane overlaps and collisions of the ego car.

CARLA reports the fraction of the car over the sidewalk / off-road and over the opposite
lane, and collisions by kind. Here the fractions are taken over a grid of points of the
car's footprint, looked up in the town's class and lane-heading rasters; collisions are
oriented-box and circle tests against the other agents and the props.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cirl_trl.envs.raster import SemanticClass, TownRaster

_OFFROAD = np.zeros(len(SemanticClass), dtype=bool)
_OFFROAD[[SemanticClass.SIDEWALK, SemanticClass.VERGE, SemanticClass.BUILDING,
          SemanticClass.PROP]] = True
_SOLID = np.zeros(len(SemanticClass), dtype=bool)
_SOLID[[SemanticClass.BUILDING]] = True


@dataclass
class Measurements:
    """What the simulator measures of the ego car after a step."""

    offroad_fraction: float = 0.0
    opposite_lane_fraction: float = 0.0
    collision_vehicle: bool = False
    collision_pedestrian: bool = False
    collision_static: bool = False

    @property
    def collided(self) -> bool:
        return self.collision_vehicle or self.collision_pedestrian or self.collision_static


class Footprint:
    """A grid of points over a car of ``length_m`` x ``width_m``, in the car's frame."""

    def __init__(self, length_m: float, width_m: float, along: int = 7, across: int = 3) -> None:
        self.length_m, self.width_m = length_m, width_m
        a = (np.arange(along) + 0.5) / along - 0.5
        c = (np.arange(across) + 0.5) / across - 0.5
        aa, cc = np.meshgrid(a * length_m, c * width_m, indexing="ij")
        self._ahead, self._right = aa.ravel(), cc.ravel()

    def points(self, position: np.ndarray, heading: float) -> np.ndarray:
        """World positions (n, 2) [m] of the footprint points."""
        c, s = np.cos(heading), np.sin(heading)
        return np.stack([position[0] + self._ahead * c - self._right * s,
                         position[1] + self._ahead * s + self._right * c], axis=1)

    def overlaps(self, raster: TownRaster, position: np.ndarray, heading: float
                 ) -> tuple[float, float, bool]:
        """Off-road fraction, opposite-lane fraction and whether the car is in a building."""
        points = self.points(position, heading)
        index = raster.flat_index(points[:, 0], points[:, 1])
        classes = raster.classes.ravel().take(index, mode="clip")
        lane_heading = raster.lane_heading.ravel().take(index, mode="clip")
        # a point is in the opposite lane when the lane under it runs against the car
        opposite = np.cos(lane_heading - heading) < 0.0  # NaN (no lane) compares False
        return (float(_OFFROAD[classes].mean()), float(opposite.mean()),
                bool(_SOLID[classes].any()))


def boxes_overlap(box: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Which of ``others`` (n, 5) overlap ``box`` (5,); boxes are x, y, heading, length, width.

    Separating-axis test on the four box axes, vectorised over ``others``.
    """
    if not len(others):
        return np.zeros(0, dtype=bool)
    d = others[:, :2] - box[:2]
    # unit length (u) and width (v) axes of the box and of each other box, (n, 2) each
    u_a = np.broadcast_to([np.cos(box[2]), np.sin(box[2])], d.shape)
    u_b = np.stack([np.cos(others[:, 2]), np.sin(others[:, 2])], axis=1)
    v_a, v_b = u_a[:, ::-1] * [-1, 1], u_b[:, ::-1] * [-1, 1]
    separated = np.zeros(len(others), dtype=bool)
    for axis in (u_a, v_a, u_b, v_b):
        def proj(v: np.ndarray, axis: np.ndarray = axis) -> np.ndarray:
            return np.abs(np.sum(v * axis, axis=1))

        reach = (box[3] / 2 * proj(u_a) + box[4] / 2 * proj(v_a)
                 + others[:, 3] / 2 * proj(u_b) + others[:, 4] / 2 * proj(v_b))
        separated |= proj(d) > reach
    return ~separated


def box_circles_overlap(box: np.ndarray, circles: np.ndarray) -> np.ndarray:
    """Which circles (n, 3: x, y, radius) overlap ``box`` (x, y, heading, length, width)."""
    if not len(circles):
        return np.zeros(0, dtype=bool)
    d = circles[:, :2] - box[:2]
    c, s = np.cos(box[2]), np.sin(box[2])
    ahead, right = d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c
    # distance from each centre to the nearest point of the box
    ex = np.maximum(np.abs(ahead) - box[3] / 2, 0.0)
    ey = np.maximum(np.abs(right) - box[4] / 2, 0.0)
    return ex**2 + ey**2 <= circles[:, 2] ** 2
