"""The forward camera: a pinhole camera on the ego car, looking down the road as CARLA's does.

It draws from the same town model as the top-down camera, in numpy, with everything that
depends only on the camera precomputed once:

- the ground (road, lane markings, sidewalks, verges): every pixel below the horizon has a
  fixed ground point in the car's frame, so a frame rotates those points to the world and
  gathers the town raster there, as the top-down camera does;
- building facades: a 2.5D caster. A fan of horizontal rays, one per column, is marched
  through the raster to the first building cell; each pixel reads the fan ray nearest its
  own bearing (a pitched camera's columns are not vertical in the world) and is wall where
  its own ray is between the ground and the roof (``BUILDING_HEIGHT_M``) there;
- vehicles, pedestrians, poles and trees as upright boxes: each pixel in a box's image
  rectangle intersects its ray with the box, and keeps it if it is nearer than the ground
  or the wall behind; boxes are drawn far to near, so a nearer one hides a farther one;
- the sky above what the rays hit.

Depth is the horizontal distance along a pixel's ray, the same measure for the ground, the
walls and the boxes. Labels are the top-down camera's classes; the sky is labelled
``BUILDING`` (class 0, the town's "nothing to drive on"), as CARLA labels the sky "None".
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from cirl_trl.envs.camera import check_resolution, packed_to_rgb, to_world
from cirl_trl.envs.raster import (
    CLASS_COLOURS,
    POLE_RADIUS_M,
    PX_PER_M,
    SemanticClass,
    TownRaster,
)

CAMERA_AHEAD_M = 2.0
"""Where the camera sits ahead of the car's centre [m] (CARLA CoRL2017's mount, x = 2.0)."""
BUILDING_HEIGHT_M = 10.0
VEHICLE_HEIGHT_M = 1.5
PEDESTRIAN_HEIGHT_M = 1.8
POLE_HEIGHT_M = 5.0
TRUNK_TOP_M = 2.0
TRUNK_WIDTH_M = 0.4
CROWN_BOTTOM_M = 1.6
CROWN_TOP_M = 5.5
FLOOR_M = 3.2
"""Storey height of the facades' window rows [m]."""
BAY_M = 4.0
"""Width of one window bay along a facade [m]."""
_NEAR_M = 0.05
"""Depth of the near plane for the boxes' image rectangles [m]."""
_FINE_STEP_M = 0.5
_FINE_UNTIL_M = 4.0
_STEP_GROWTH = 1.1
_BISECTIONS = 5
"""Wall rays sample every 0.5 m to 4 m, then 10 % further each (so a sample costs the same
share of a wall's rows at every distance); bisection then places the wall within 1/32 of
the step. A building corner thinner than a step can be missed (beyond 20 m: 2 m)."""


def _packed(rgb: tuple[int, int, int] | np.ndarray) -> np.uint32:
    return np.array([*rgb, 0], dtype=np.uint8).view(np.uint32)[0]


@dataclass(frozen=True)
class _Kind:
    label: SemanticClass
    rgb: tuple[int, int, int]


_OBJECT_KINDS = (
    _Kind(SemanticClass.VEHICLE, tuple(CLASS_COLOURS[SemanticClass.VEHICLE])),
    _Kind(SemanticClass.PEDESTRIAN, tuple(CLASS_COLOURS[SemanticClass.PEDESTRIAN])),
    _Kind(SemanticClass.PROP, (96, 96, 100)),  # pole
    _Kind(SemanticClass.PROP, (92, 66, 44)),  # tree trunk
    _Kind(SemanticClass.PROP, tuple(CLASS_COLOURS[SemanticClass.PROP])),  # tree crown
)
_VEHICLE, _PEDESTRIAN, _POLE, _TRUNK, _CROWN = range(len(_OBJECT_KINDS))
_KIND_LABELS = np.array([k.label for k in _OBJECT_KINDS], dtype=np.uint8)
_KIND_COLOURS = np.array([_packed(k.rgb) for k in _OBJECT_KINDS], dtype=np.uint32)
_FACADE = CLASS_COLOURS[SemanticClass.BUILDING].astype(float)
# facade codes: 0 a wall facing along y, 1 one facing along x (shaded), 2 a window
_FACADE_COLOURS = np.array([_packed(_FACADE.astype(np.uint8)),
                            _packed((_FACADE * 0.8).astype(np.uint8)),
                            _packed((64, 72, 88))], dtype=np.uint32)
_SKY_TOP, _SKY_HORIZON = np.array([112, 156, 214]), np.array([196, 212, 228])


FORWARD_RANGES = {"mount_height_m": (0.5, 5.0), "fov_deg": (0.0, 180.0),
                  "max_range_m": (10.0, 200.0), "pitch_down_deg": (-90.0, 90.0)}
"""Open intervals of the forward camera's settings; the pitch is narrowed further by
``forward_settings_error``."""


def forward_settings_error(settings: Mapping[str, Any]) -> str | None:
    """What is wrong with forward camera settings (``forward.<key>=<value>: ...``), or None.

    Checks each key's range, then that the pitch shows the ground and nothing behind the
    car (which depends on the resolution and the field of view too).
    """
    h, w = settings["height_px"], settings["width_px"]
    try:
        check_resolution(h, w, "forward.")
    except ValueError as err:
        return str(err).removeprefix("camera ")
    for name, (low, high) in FORWARD_RANGES.items():
        value = settings[name]
        if not (isinstance(value, int | float) and not isinstance(value, bool)
                and low < value < high):
            return f"forward.{name}={value!r}: must be a number in ({low:g}, {high:g})"
    lowest_deg = _lowest_row_deg(h, w, settings["fov_deg"])
    pitch = settings["pitch_down_deg"]
    if not -lowest_deg < pitch < 90.0 - lowest_deg:
        return (f"forward.pitch_down_deg={pitch!r}: at fov_deg={settings['fov_deg']!r} and "
                f"{h} x {w} px it must be in ({-lowest_deg:.1f}, {90 - lowest_deg:.1f}), so "
                f"that the lowest row sees the ground and no row looks behind the car")
    return None


def _focal_px(width_px: int, fov_deg: float) -> float:
    return width_px / 2 / math.tan(math.radians(fov_deg) / 2)


def _lowest_row_deg(height_px: int, width_px: int, fov_deg: float) -> float:
    """Angle [deg] of the lowest row's pixel centres below the optical axis."""
    return math.degrees(math.atan((height_px / 2 - 0.5) / _focal_px(width_px, fov_deg)))


class ForwardCamera:
    """Renders ``(height_px, width_px)`` views from ``mount_height_m`` up, ``CAMERA_AHEAD_M``
    ahead of the car's centre, pitched ``pitch_down_deg`` below the horizon, ``fov_deg``
    wide, drawing what lies within ``max_range_m``."""

    def __init__(self, height_px: int, width_px: int, mount_height_m: float,
                 pitch_down_deg: float, fov_deg: float, max_range_m: float) -> None:
        settings = {"height_px": height_px, "width_px": width_px,
                    "mount_height_m": mount_height_m, "pitch_down_deg": pitch_down_deg,
                    "fov_deg": fov_deg, "max_range_m": max_range_m}
        error = forward_settings_error(settings)
        if error:
            raise ValueError(f"camera {error}")
        self.shape = (height_px, width_px)
        self.mount_height_m = float(mount_height_m)
        self.max_range_m = float(max_range_m)
        self.focal_px = _focal_px(width_px, fov_deg)
        self._pitch = math.radians(pitch_down_deg)
        # each pixel's ray: horizontal unit direction (ahead, right) and rise per metre
        x = (np.arange(width_px) + 0.5 - width_px / 2)[None, :] / self.focal_px
        y = (np.arange(height_px) + 0.5 - height_px / 2)[:, None] / self.focal_px
        cp, sp = math.cos(self._pitch), math.sin(self._pitch)
        ahead, up = np.broadcast_to(cp - y * sp, self.shape), np.broadcast_to(-sp - y * cp,
                                                                              self.shape)
        length = np.hypot(ahead, x)
        self._ray_ahead, self._ray_right = (ahead / length).ravel(), (x / length).ravel()
        self._rise = (up / length).ravel()
        self._rays = np.stack([self._ray_ahead, self._ray_right, self._rise])
        ground = self._rise < 0
        self._ground_pix = np.flatnonzero(ground)
        self._ground_m = np.full(self._rise.shape, np.inf)
        self._ground_m[ground] = np.minimum(self.mount_height_m / -self._rise[ground],
                                            self.max_range_m)
        g = self._ground_m[ground]
        self._ground_ahead = CAMERA_AHEAD_M + g * self._ray_ahead[ground]
        self._ground_right = g * self._ray_right[ground]
        # the fan of wall rays, and which of them each pixel reads
        bearing = np.arctan2(self._ray_right, self._ray_ahead)
        rays = width_px
        low, high = bearing.min(), bearing.max()
        self._cone_tan = math.tan(max(-low, high))
        self._pixel_ray = np.rint((bearing - low) / (high - low) * (rays - 1)).astype(np.intp)
        fan = np.linspace(low, high, rays)
        self._fan = np.cos(fan), np.sin(fan)
        fine = np.arange(_FINE_STEP_M, _FINE_UNTIL_M, _FINE_STEP_M)
        count = math.ceil(math.log(self.max_range_m / _FINE_UNTIL_M) / math.log(_STEP_GROWTH))
        coarse = _FINE_UNTIL_M * _STEP_GROWTH ** np.arange(count + 1)
        self._march_m = np.minimum(np.concatenate([fine, coarse]), self.max_range_m)
        # the sky pales towards the horizon, as it does by day
        up = np.clip(self._rise / 0.35, 0.0, 1.0)[:, None] ** 0.8
        sky = (_SKY_HORIZON + up * (_SKY_TOP - _SKY_HORIZON)).astype(np.uint8)
        self._sky = np.concatenate([sky, np.zeros_like(sky[:, :1])], -1).view(
            np.uint32).ravel()
        self._town: tuple[TownRaster, np.ndarray, np.ndarray] | None = None
        self._last: tuple[tuple, _Scene] | None = None

    # -- the scene --------------------------------------------------------------------------
    def render(self, raster: TownRaster, position: np.ndarray, heading: float,
               boxes: np.ndarray, dots: np.ndarray, semantic: bool = False) -> np.ndarray:
        """The view from a pose: colours (H, W, 3) uint8, or class labels (H, W) if semantic.

        ``boxes`` and ``dots`` as for ``Camera.render``. The geometry of the last pose is
        kept, so its labels after its colours cost only the painting.
        """
        key = (id(raster), position.tobytes(), float(heading), boxes.tobytes(), dots.tobytes())
        if self._last is None or self._last[0] != key:
            self._last = key, self._scene(raster, position, heading, boxes, dots)
        scene = self._last[1]
        if semantic:
            out = np.full(self._rise.shape, SemanticClass.BUILDING, dtype=np.uint8)
            out[self._ground_pix] = raster.classes.ravel().take(scene.ground_index,
                                                                mode="clip")
            out[scene.wall] = SemanticClass.BUILDING
            out[scene.object_pix] = _KIND_LABELS[scene.object_kind]
            return out.reshape(self.shape)
        out = self._sky.copy()
        out[self._ground_pix] = raster.packed_colours.take(scene.ground_index, mode="clip")
        out[scene.wall] = _FACADE_COLOURS[scene.facade]
        out[scene.object_pix] = _KIND_COLOURS[scene.object_kind]
        return packed_to_rgb(out, self.shape)

    def _scene(self, raster: TownRaster, position: np.ndarray, heading: float,
               boxes: np.ndarray, dots: np.ndarray) -> _Scene:
        building, props = self._town_objects(raster)
        gx, gy = to_world(position, heading, self._ground_ahead, self._ground_right)
        ground_index = raster.flat_index(gx, gy)
        hit, wall_m, facing_x, along_m = self._cast_walls(raster, building, position, heading)
        # each pixel reads its ray of the fan: wall where the ray is below the roof there
        ray = self._pixel_ray
        distance = wall_m[ray]
        height = self.mount_height_m + self._rise * distance
        wall = (height >= 0) & (height <= BUILDING_HEIGHT_M) & hit[ray]
        depth = np.where(wall, distance, self._ground_m)
        wall_pix = np.flatnonzero(wall)
        h = height[wall_pix]
        along = along_m[ray[wall_pix]]
        window = ((h % FLOOR_M > 1.0) & (h % FLOOR_M < 2.2) & (along % BAY_M > 1.2)
                  & (along % BAY_M < 2.8))
        facade = np.where(window, 2, facing_x[ray[wall_pix]].astype(np.intp))
        objects = self._objects_in_view(position, heading, boxes, dots, props)
        object_pix, object_kind = self._draw_boxes(objects, depth)
        return _Scene(ground_index, wall_pix, facade, object_pix, object_kind)

    def _town_objects(self, raster: TownRaster) -> tuple[np.ndarray, np.ndarray]:
        """The raster's building cells (flat bool) and its props as upright boxes, once per
        town: rows of (x, y, heading, length, width, bottom, top, kind)."""
        if self._town is None or self._town[0] is not raster:
            building = (raster.classes == SemanticClass.BUILDING).ravel()
            x, y, radius = raster.props.T.reshape(3, -1)
            pole = np.isclose(radius, POLE_RADIUS_M)
            zero, one = np.zeros_like(x), np.ones_like(x)
            poles = np.column_stack([x, y, zero, 2 * radius, 2 * radius, zero,
                                     POLE_HEIGHT_M * one, _POLE * one])[pole]
            trunks = np.column_stack([x, y, zero, TRUNK_WIDTH_M * one, TRUNK_WIDTH_M * one,
                                      zero, TRUNK_TOP_M * one, _TRUNK * one])[~pole]
            crowns = np.column_stack([x, y, zero, 2 * radius, 2 * radius,
                                      CROWN_BOTTOM_M * one, CROWN_TOP_M * one,
                                      _CROWN * one])[~pole]
            self._town = raster, building, np.concatenate([poles, trunks, crowns])
        return self._town[1], self._town[2]

    def _cast_walls(self, raster: TownRaster, building: np.ndarray, position: np.ndarray,
                    heading: float) -> tuple[np.ndarray, ...]:
        """Per fan ray: whether it meets a building cell in range, the distance to the
        first one [m], whether that wall faces along x, and the world coordinate along the
        wall [m]."""
        c, s = math.cos(heading), math.sin(heading)
        ox = position[0] + CAMERA_AHEAD_M * c
        oy = position[1] + CAMERA_AHEAD_M * s
        fa, fr = self._fan
        dx, dy = fa * c - fr * s, fa * s + fr * c  # world directions of the fan

        def solid(distance: np.ndarray) -> np.ndarray:
            x, y = ox + dx[..., None] * distance, oy + dy[..., None] * distance
            return building.take(raster.flat_index(x, y), mode="clip")

        samples = solid(self._march_m[None, :])
        first = samples.argmax(axis=1)
        hit = samples[np.arange(len(first)), first]
        far = self._march_m[first]
        near = np.where(first > 0, self._march_m[np.maximum(first - 1, 0)], 0.0)
        for _ in range(_BISECTIONS):
            mid = (near + far) / 2
            inside = solid(mid[:, None])[:, 0]
            far, near = np.where(inside, mid, far), np.where(inside, near, mid)
        col_far = ((ox + dx * far - raster.origin[0]) * PX_PER_M).astype(np.intp)
        col_near = ((ox + dx * near - raster.origin[0]) * PX_PER_M).astype(np.intp)
        facing_x = col_far != col_near  # the ray crossed a column edge: an x-facing wall
        along = np.where(facing_x, oy + dy * far, ox + dx * far)
        return hit, far, facing_x, along

    def _objects_in_view(self, position: np.ndarray, heading: float, boxes: np.ndarray,
                         dots: np.ndarray, props: np.ndarray) -> np.ndarray:
        """Vehicles, pedestrians and props as upright boxes in the camera's frame, far to
        near: rows of (ahead, right, heading, length, width, bottom, top, kind)."""
        n, m = len(boxes), len(dots)
        agents = np.zeros((n + m, 8))
        agents[:n, :5] = boxes
        agents[:n, 6], agents[:n, 7] = VEHICLE_HEIGHT_M, _VEHICLE
        agents[n:, :2], agents[n:, 3], agents[n:, 4] = dots[:, :2], 2 * dots[:, 2], 2 * dots[:, 2]
        agents[n:, 6], agents[n:, 7] = PEDESTRIAN_HEIGHT_M, _PEDESTRIAN
        objects = np.concatenate([agents, props])
        c, s = math.cos(heading), math.sin(heading)
        dx = objects[:, 0] - position[0] - CAMERA_AHEAD_M * c
        dy = objects[:, 1] - position[1] - CAMERA_AHEAD_M * s
        ahead, right = dx * c + dy * s, -dx * s + dy * c
        reach = np.hypot(objects[:, 3], objects[:, 4]) / 2
        near = ahead - reach
        # behind the camera, or outside a cone that holds the whole field of view
        visible = ((ahead + reach > 0) & (near < self.max_range_m)
                   & (np.abs(right) - reach < np.maximum(ahead, 0) * self._cone_tan + reach))
        objects = objects[visible]
        objects[:, 0], objects[:, 1] = ahead[visible], right[visible]
        objects[:, 2] -= heading
        return objects[np.argsort(-near[visible], kind="stable")]

    def _draw_boxes(self, objects: np.ndarray, depth: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Pixels the boxes cover in front of ``depth``, far boxes first, and their kinds."""
        if not len(objects):
            return np.zeros(0, np.intp), np.zeros(0, np.intp)
        w = self.shape[1]
        r0, r1, c0, c1 = self._image_rectangles(objects)
        rows, cols = r1 - r0, c1 - c0
        counts = rows * cols
        obj = np.repeat(np.arange(len(objects)), counts)
        local = np.arange(len(obj)) - np.repeat(np.cumsum(counts) - counts, counts)
        pix = (r0[obj] + local // cols[obj]) * w + c0[obj] + local % cols[obj]
        # per box: its axes, the camera in its frame, its half sizes and heights, and kind
        ahead, right, psi, length, width, bottom, top, kind = objects.T
        cp, sp = np.cos(psi), np.sin(psi)
        box = np.column_stack([cp, sp, -ahead * cp - right * sp, ahead * sp - right * cp,
                               length / 2, width / 2, bottom, top, kind])[obj]
        cp, sp, ox, oy, half_l, half_w, bottom, top, kind = box.T
        ra, rr, rise = self._rays[:, pix]
        da, dr = ra * cp + rr * sp, rr * cp - ra * sp  # the pixel's ray in the box's frame
        with np.errstate(divide="ignore", invalid="ignore"):  # rays along a side: +-inf
            ta1, ta2 = (-half_l - ox) / da, (half_l - ox) / da
            tr1, tr2 = (-half_w - oy) / dr, (half_w - oy) / dr
        enter = np.maximum(np.maximum(np.minimum(ta1, ta2), np.minimum(tr1, tr2)), 0.0)
        leave = np.minimum(np.maximum(ta1, ta2), np.maximum(tr1, tr2))
        z_enter = self.mount_height_m + rise * enter
        z_leave = np.maximum(self.mount_height_m + rise * leave, 0.0)  # the ground stops it
        covered = ((enter <= leave) & (z_enter >= 0)
                   & (np.minimum(z_enter, z_leave) <= top)
                   & (np.maximum(z_enter, z_leave) >= bottom)
                   & (enter < depth[pix]))
        # in order, so a nearer box's pixels are written after (over) a farther one's
        return pix[covered], kind[covered].astype(np.intp)

    def _image_rectangles(self, objects: np.ndarray) -> tuple[np.ndarray, ...]:
        """Image rows [r0, r1) and columns [c0, c1) that hold each box's projection."""
        h, w = self.shape
        ahead, right, psi, length, width, bottom, top = objects[:, :7].T
        corner_l = np.array([-0.5, 0.5, 0.5, -0.5])[:, None] * length
        corner_w = np.array([-0.5, -0.5, 0.5, 0.5])[:, None] * width
        a = ahead + corner_l * np.cos(psi) - corner_w * np.sin(psi)  # (4, n)
        r = right + corner_l * np.sin(psi) + corner_w * np.cos(psi)
        a, r = np.concatenate([a, a]), np.concatenate([r, r])
        up = np.concatenate([np.broadcast_to(bottom, (4, len(ahead))),
                             np.broadcast_to(top, (4, len(ahead)))]) - self.mount_height_m
        cp, sp = math.cos(self._pitch), math.sin(self._pitch)
        z = a * cp - up * sp
        x, y = self.focal_px * r, self.focal_px * (-a * sp - up * cp)
        # a box cut by the near plane: its cut edges project between its corners seen at
        # the near plane, so those bound it too
        cut = (z < _NEAR_M).any(axis=0)
        z = np.where(cut, np.concatenate([np.maximum(z, _NEAR_M), np.full_like(z, _NEAR_M)]),
                     np.concatenate([z, z]))
        col, row = w / 2 + np.concatenate([x, x]) / z, h / 2 + np.concatenate([y, y]) / z
        c0, c1 = np.clip(np.floor(col.min(axis=0)), 0, w), np.clip(col.max(axis=0) + 1, 0, w)
        r0, r1 = np.clip(np.floor(row.min(axis=0)), 0, h), np.clip(row.max(axis=0) + 1, 0, h)
        return r0.astype(np.intp), r1.astype(np.intp), c0.astype(np.intp), c1.astype(np.intp)


@dataclass(frozen=True)
class _Scene:
    """What one pose sees, before painting: colours and labels share it."""

    ground_index: np.ndarray
    """Raster flat index under every ground pixel (``_ground_pix``)."""
    wall: np.ndarray
    """Flat pixels showing a facade, and their facade codes."""
    facade: np.ndarray
    object_pix: np.ndarray
    """Flat pixels showing a box, far boxes first, and each one's kind."""
    object_kind: np.ndarray
