"""The forward camera: a pinhole camera on the ego car, looking down the road as CARLA's does.

It draws from the same town model as the top-down camera, in numpy, with everything that
depends only on the camera precomputed once:

- the ground (road, lane markings, sidewalks, verges): every pixel below the horizon has a
  fixed ground point in the car's frame, so a frame rotates those points to the world and
  gathers the town raster there, as the top-down camera does;
- building facades: a 2.5D caster. A fan of horizontal rays, one per column, is marched
  through the raster to the first building cell; each pixel reads the fan ray nearest its
  own bearing (a pitched camera's columns are not vertical in the world) and is wall where
  its own ray is between the ground and the roof (``BUILDING_HEIGHT_M``) there, in the
  town's facade (``looks.Facade``: its colours, storeys and window bays). The pixels
  are sorted once by (fan ray, rise), so a ray's wall and window pixels are runs of that
  order, found by one sorted search of the rises at the band edges;
- vehicles, pedestrians, poles and trees as upright boxes: each pixel in a box's image
  rectangle intersects its ray with the box (three slabs), and keeps it if it is nearer
  than the ground or the wall behind; boxes are drawn far to near, so a nearer one hides a
  farther one;
- the sky above what the rays hit.

Depth is the horizontal distance along a pixel's ray, the same measure for the ground, the
walls and the boxes. Labels are the top-down camera's classes; the sky is labelled
``BUILDING`` (class 0, the town's "nothing to drive on"), as CARLA labels the sky "None".
A view is painted in appearance codes (the town's, the facade's, the boxes' kinds and the
sky's shades, ``appearance``), so one render gives the env its weathered colours and its
labels, each in one gather, as the top-down camera's codes do.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from cirl_trl.envs.camera import LAYERS, check_resolution, packed_to_rgb
from cirl_trl.envs.looks import TownLook
from cirl_trl.envs.raster import (
    CLASS_COLOURS,
    POLE_RADIUS_M,
    PX_PER_M,
    SemanticClass,
    TownRaster,
    pack_rgb,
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
_NEAR_M = 0.05
"""Depth of the near plane for the boxes' image rectangles [m]."""
_FINE_STEP_M = 0.5
_FINE_UNTIL_M = 4.0
_STEP_GROWTH = 1.1
_REFINE = 32
"""Wall rays sample every 0.5 m to 4 m, then 10 % further each (so a sample costs the same
share of a wall's rows at every distance); a second pass samples the step that ends at the
first building sample at 32 points, placing the wall within 1/32 of the step. A building
corner thinner than a step can be missed (beyond 20 m: 2 m)."""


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


def kind_colours(look: TownLook) -> np.ndarray:
    """(kinds, 3) uint8 colours of the boxes' kinds in a town: its trees' crowns take its
    look's."""
    colours = np.array([k.rgb for k in _OBJECT_KINDS], dtype=np.uint8)
    colours[_CROWN] = look.prop
    return colours


def facade_colours(look: TownLook) -> np.ndarray:
    """(3, 3) uint8 colours of a town's facades: a wall facing along y, one facing along x
    (shaded), a window."""
    wall = np.array(look.facade.wall, dtype=float)
    return np.array([wall, wall * 0.8, look.facade.window]).astype(np.uint8)


@dataclass(frozen=True)
class _TownPaint:
    """What the forward camera needs of a town beyond its rasters, drawn once per town."""

    building: np.ndarray
    """The raster's building cells, flat."""
    band_m: np.ndarray
    """Heights of the facade's band edges above the camera [m]: ground, each window row's
    bottom and top, roof; the bands alternate wall, window row, wall, ..."""
    window_span_m: np.ndarray
    """(window rows, 2): where each row's windows start and end along a bay [m]."""
    bay_m: float
    palette: np.ndarray
    """(codes, 3) uint8: the colour of every appearance code of the view: the town's codes,
    then the facade's three (``facade_colours``), the boxes' kinds and the sky's shades."""
    packed_palette: np.ndarray
    """(codes,) uint32: ``palette`` packed, for a colour image in one fast gather."""
    code_class: np.ndarray
    """(codes,) uint8: the ``SemanticClass`` of each of them."""
    facade_codes: np.ndarray
    kind_codes: np.ndarray
    sky_codes: np.ndarray
    """(H * W,) uint8: each pixel's sky shade (the ground's pixels' too, painted over)."""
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
        self._shape_limit = np.array([[height_px], [width_px]])
        # from the image centre to a box's low and high (row, column) bounds
        half = np.array([[height_px / 2], [width_px / 2]])
        self._bound_offset = np.stack([half, half + 1])
        self._pitch = math.radians(pitch_down_deg)
        # each pixel's ray: horizontal unit direction (ahead, right) and rise per metre
        x = (np.arange(width_px) + 0.5 - width_px / 2)[None, :] / self.focal_px
        y = (np.arange(height_px) + 0.5 - height_px / 2)[:, None] / self.focal_px
        cp, sp = math.cos(self._pitch), math.sin(self._pitch)
        ahead, up = np.broadcast_to(cp - y * sp, self.shape), np.broadcast_to(-sp - y * cp,
                                                                              self.shape)
        length = np.hypot(ahead, x)
        ray_ahead, ray_right = (ahead / length).ravel(), (x / length).ravel()
        self._rise = (up / length).ravel()
        # per pixel, for the boxes: its horizontal direction and metres per metre of rise
        # (a level ray's, huge, of the sign that keeps the slab test right)
        per_rise = 1 / np.where(self._rise == 0, 1e-300, self._rise)
        self._rays = np.column_stack([ray_ahead, ray_right, per_rise])  # a pixel a row
        # the rise falls down each column, so the ground is every row from one on
        self._ground_start = int(np.argmax(self._rise[::width_px] < 0)) * width_px
        ground = slice(self._ground_start, None)
        self._ground_m = np.full(self._rise.shape, np.inf)
        self._ground_m[ground] = np.minimum(self.mount_height_m / -self._rise[ground],
                                            self.max_range_m)
        g = self._ground_m[ground]
        # the fan of wall rays, and which of them each pixel reads
        bearing = np.arctan2(ray_right, ray_ahead)
        rays = width_px
        low, high = bearing.min(), bearing.max()
        self._cone_tan = math.tan(max(-low, high))
        pixel_ray = np.rint((bearing - low) / (high - low) * (rays - 1)).astype(np.intp)
        fan = np.linspace(low, high, rays)
        self._fan = np.stack([np.cos(fan), np.sin(fan)])
        self._fan_ids = np.arange(rays)
        fine = np.arange(_FINE_STEP_M, _FINE_UNTIL_M, _FINE_STEP_M)
        count = math.ceil(math.log(self.max_range_m / _FINE_UNTIL_M) / math.log(_STEP_GROWTH))
        coarse = _FINE_UNTIL_M * _STEP_GROWTH ** np.arange(count + 1)
        march = np.minimum(np.concatenate([fine, coarse]), self.max_range_m)
        self._march_m, self._march_before_m = march, np.concatenate([[0.0], march[:-1]])
        self._refine = np.arange(_REFINE + 1) / _REFINE
        # the ground points and the march samples in the car's frame in raster pixels, and
        # 1: one product with the pose's affine map places them all on the raster
        march_car = self._fan[:, :, None] * march
        march_car[0] += CAMERA_AHEAD_M
        ground_car = np.stack([CAMERA_AHEAD_M + g * ray_ahead[ground], g * ray_right[ground]])
        car = np.concatenate([ground_car, march_car.reshape(2, -1)], axis=1)
        # (float32 and int32: half the memory traffic; off by a rounding near cell edges)
        self._points = np.concatenate([PX_PER_M * car, np.ones((1, car.shape[1]))]).astype(
            np.float32)
        self._ground_count = g.size
        # pixels sorted by (fan ray, rise): a ray's wall pixels are one run of that order, cut
        # into wall and window runs at the heights of the window rows' edges
        span = 2.0 * (np.abs(self._rise).max() + 1.0)
        self._ray_key = (self._fan_ids * span)[:, None]
        key = pixel_ray * span + self._rise
        self._wall_order = np.argsort(key, kind="stable")
        self._wall_key = key[self._wall_order]
        # the sky pales towards the horizon, as it does by day
        up = np.clip(self._rise / 0.35, 0.0, 1.0)[:, None] ** 0.8
        sky = (_SKY_HORIZON + up * (_SKY_TOP - _SKY_HORIZON)).astype(np.uint8)
        self._sky_rgb, self._sky_shade = np.unique(sky, axis=0, return_inverse=True)
        self._town: tuple[TownRaster, _TownPaint] | None = None
        self._objects: tuple[tuple, np.ndarray] | None = None
        self._last: tuple[tuple, _Scene] | None = None
        # a car standing still (braking, queueing, waiting at a crossing) sees the same town
        # and props again: only the traffic's boxes are drawn anew
        self._still: tuple[TownRaster, tuple, _TownView] | None = None

    def ground_pixels(self, ahead_m: np.ndarray, right_m: np.ndarray) -> np.ndarray:
        """The flat index of the pixel whose ray meets the ground at each car-frame point
        (metres ahead of and right of the car's centre), or -1 where no pixel does: behind
        the camera, outside the view, or beyond ``max_range_m``. What the pixel shows may
        stand in front of that point (a wall, a car)."""
        ahead = np.asarray(ahead_m, dtype=float) - CAMERA_AHEAD_M
        right = np.asarray(right_m, dtype=float)
        up = -self.mount_height_m
        cp, sp = math.cos(self._pitch), math.sin(self._pitch)
        depth = ahead * cp - up * sp  # along the optical axis
        seen = depth > 1e-6
        depth = np.where(seen, depth, 1.0)
        col = np.floor(right / depth * self.focal_px + self.shape[1] / 2)
        row = np.floor(-(ahead * sp + up * cp) / depth * self.focal_px + self.shape[0] / 2)
        seen &= (row >= 0) & (row < self.shape[0]) & (col >= 0) & (col < self.shape[1])
        seen &= np.hypot(ahead, right) <= self.max_range_m
        return np.where(seen, row * self.shape[1] + col, -1).astype(np.intp)

    # -- the scene --------------------------------------------------------------------------
    def render(self, raster: TownRaster, position: np.ndarray, heading: float,
               boxes: np.ndarray, dots: np.ndarray, semantic: bool = False) -> np.ndarray:
        """The view from a pose: colours (H, W, 3) uint8, or class labels (H, W) if semantic.

        ``boxes`` and ``dots`` as for ``Camera.render``."""
        return self.render_layer(raster, position, heading, boxes, dots,
                                 "labels" if semantic else "colours")

    def render_layer(self, raster: TownRaster, position: np.ndarray, heading: float,
                     boxes: np.ndarray, dots: np.ndarray, layer: str) -> np.ndarray:
        """The view from a pose in one of ``camera.LAYERS``: colours (H, W, 3), or labels or
        appearance codes (H, W), uint8; the codes' colours and classes are ``appearance``'s.

        The geometry of the last pose is kept, so its labels after its colours cost only
        the painting.
        """
        if layer not in LAYERS:
            raise ValueError(f"camera layer={layer!r}; valid: {', '.join(LAYERS)}")
        key = (id(raster), position.tobytes(), float(heading), boxes.tobytes(), dots.tobytes())
        if self._last is None or self._last[0] != key:
            self._last = key, self._scene(raster, position, heading, boxes, dots)
        scene, paint = self._last[1], self._town_paint(raster)
        codes = scene.town_codes.copy()
        codes[scene.object_pix] = paint.kind_codes.take(scene.object_kind)
        if layer == "colours":
            return packed_to_rgb(paint.packed_palette.take(codes), self.shape)
        if layer == "labels":
            codes = paint.code_class.take(codes)
        return codes.reshape(self.shape)

    def appearance(self, raster: TownRaster) -> tuple[np.ndarray, np.ndarray]:
        """The colour (codes, 3) and the class (codes,) of every appearance code of a view of
        ``raster`` (``render_layer``'s ``codes``)."""
        paint = self._town_paint(raster)
        return paint.palette, paint.code_class

    def _scene(self, raster: TownRaster, position: np.ndarray, heading: float,
               boxes: np.ndarray, dots: np.ndarray) -> _Scene:
        c, s = math.cos(heading), math.sin(heading)
        camera = position + CAMERA_AHEAD_M * np.array([c, s])
        pose_key = (position.tobytes(), float(heading))
        objects, near = self._objects_in_view(raster, camera, c, s, boxes, dots)
        if self._still is None or self._still[0] is not raster or self._still[1] != pose_key:
            view = self._town_scene(raster, position, camera, c, s)
            self._still = raster, pose_key, view
            pix, box = self._draw_boxes(objects, view.depth)
            view.drawn = objects, near, pix, box
            return _Scene(view.codes, pix, objects[7].take(box).astype(np.intp))
        view = self._still[2]
        # standing again: the props stand where they stood, so only the traffic is drawn,
        # each pixel of it kept where its box comes after the props' in the far-to-near
        # order (an agent sorts before a prop of equal nearness: it is listed first)
        if view.props is None:
            view.props = self._props_layer(raster, view)
        codes, prop_near = view.props
        agent = objects[7] <= _PEDESTRIAN
        agents = objects[:, agent]
        pix, box = self._draw_boxes(agents, view.depth)
        in_front = near[agent].take(box) < prop_near.take(pix)
        box = box[in_front]
        return _Scene(codes, pix[in_front], agents[7].take(box).astype(np.intp))

    def _town_scene(self, raster: TownRaster, position: np.ndarray, camera: np.ndarray,
                    c: float, s: float) -> _TownView:
        """What a pose sees of the town itself, before the boxes: every pixel's appearance
        code (sky, ground, facades) and depth [m]."""
        paint = self._town_paint(raster)
        col0, row0 = PX_PER_M * (position - raster.origin)
        pose = np.array([[c, -s, col0], [s, c, row0]], dtype=np.float32)
        index = (pose @ self._points).astype(np.int32)
        flat = index[1]
        flat *= raster.classes.shape[1]
        flat += index[0]
        samples = paint.building.take(flat[self._ground_count:], mode="clip").reshape(
            len(self._fan_ids), -1)
        hit, wall_m, facade = self._cast_walls(raster, paint, samples, camera, c, s)
        wall, wall_code, wall_depth = self._wall_pixels(paint, hit, wall_m, facade)
        codes = paint.sky_codes.copy()
        np.take(raster.codes.ravel(), flat[:self._ground_count],
                out=codes[self._ground_start:], mode="clip")
        codes[wall] = wall_code
        depth = self._ground_m.copy()
        depth[wall] = wall_depth
        return _TownView(codes, depth)

    def _props_layer(self, raster: TownRaster, view: _TownView
                     ) -> tuple[np.ndarray, np.ndarray]:
        """The town's codes with the props of the pose's first frame drawn over them, and
        each pixel's nearness (``_objects_in_view``'s) of the last prop drawn on it (inf
        where none is)."""
        objects, near, pix, box = view.drawn
        prop = objects[7].take(box) > _PEDESTRIAN
        pix, box = pix[prop], box[prop]
        codes = view.codes.copy()
        codes[pix] = self._town_paint(raster).kind_codes.take(objects[7].take(box).astype(np.intp))
        prop_near = np.full(view.depth.shape, np.inf)
        prop_near[pix] = near.take(box)  # the last write wins, as for the codes
        return codes, prop_near

    def _town_paint(self, raster: TownRaster) -> _TownPaint:
        """The town's building cells, facades and the view's appearance codes, kept while
        the town stays."""
        if self._town is None or self._town[0] is not raster:
            look = raster.look
            rows = look.facade.window_rows(BUILDING_HEIGHT_M)
            band_m = np.concatenate([[0.0], rows[:, :2].ravel(), [BUILDING_HEIGHT_M]])
            # the view's codes: the town's, then the facade's, the kinds' and the sky's
            facade, kinds = facade_colours(look), kind_colours(look)
            palette = np.concatenate([look.palette, facade, kinds, self._sky_rgb])
            if len(palette) > 256:
                raise ValueError(f"the forward view needs {len(palette)} appearance codes "
                                 "(its sky's shades and the town's); at most 256 fit in uint8")
            first = np.cumsum([len(look.palette), len(facade), len(kinds)]).astype(np.uint8)
            code_class = np.concatenate([
                look.code_class, np.full(len(facade), SemanticClass.BUILDING, np.uint8),
                _KIND_LABELS, np.full(len(self._sky_rgb), SemanticClass.BUILDING, np.uint8)])
            self._town = raster, _TownPaint(
                building=(raster.classes == SemanticClass.BUILDING).ravel(),
                band_m=band_m - self.mount_height_m, window_span_m=rows[:, 2:],
                bay_m=look.facade.bay_m, palette=palette,
                packed_palette=pack_rgb(palette),
                code_class=code_class,
                facade_codes=first[0] + np.arange(len(facade), dtype=np.uint8),
                kind_codes=first[1] + np.arange(len(kinds), dtype=np.uint8),
                sky_codes=(first[2] + self._sky_shade).astype(np.uint8))
        return self._town[1]

    def _cast_walls(self, raster: TownRaster, paint: _TownPaint, samples: np.ndarray,
                    camera: np.ndarray, c: float, s: float) -> tuple[np.ndarray, ...]:
        """Per fan ray, from its march ``samples`` (building or not): whether it meets a
        building cell in range, the distance to the first one [m] and its facade's appearance
        code in each band of the town's ``_TownPaint.band_m``."""
        first = samples.argmax(axis=1)
        hit = samples[self._fan_ids, first]
        near = self._march_before_m[first]
        # the step that ends at the first building sample, at _REFINE points past its start
        distance = near[:, None] + (self._march_m[first] - near)[:, None] * self._refine
        step = PX_PER_M * (np.array([[c, -s], [s, c]]) @ self._fan)  # world, raster px
        start = PX_PER_M * (camera - raster.origin)[:, None]
        col, row = (start[:, :, None].astype(np.float32) + step[:, :, None].astype(np.float32)
                    * distance[:, 1:].astype(np.float32)).astype(np.int32)
        inside = paint.building.take(row * raster.classes.shape[1] + col, mode="clip")
        inside[:, -1] = True  # the march's own building sample, whatever the rounding
        last = inside.argmax(axis=1)[:, None] + [0, 1]
        bracket = distance[self._fan_ids[:, None], last]  # (rays, 2): outside, inside
        ends = start[:, :, None] + step[:, :, None] * bracket  # (2, rays, 2) raster px
        col = ends[0].astype(np.intp)
        facing_x = col[:, 0] != col[:, 1]  # the ray crossed a column edge: an x-facing wall
        far = ends[:, :, 1] / PX_PER_M + raster.origin[:, None]  # world [m]
        along = (np.where(facing_x, far[1], far[0]) % paint.bay_m)[:, None]
        codes = paint.facade_codes
        wall = np.where(facing_x, codes[1], codes[0])[:, None]
        bands = np.repeat(wall, len(paint.band_m) - 1, axis=1)
        window = (along > paint.window_span_m[:, 0]) & (along < paint.window_span_m[:, 1])
        bands[:, 1::2] = np.where(window, codes[2], wall)  # (rays, window rows)
        return hit, bracket[:, 1], bands

    def _wall_pixels(self, paint: _TownPaint, hit: np.ndarray, wall_m: np.ndarray,
                     facade: np.ndarray) -> tuple[np.ndarray, ...]:
        """Flat pixels showing a facade, their codes and depths [m]: those whose fan ray
        meets a wall between the ground and the roof, runs of ``_wall_order``."""
        bounds = self._ray_key + paint.band_m / wall_m[:, None]  # rise at each band edge
        # a wall from h >= 0, a window from h > its bottom to h < its top, the roof h <= top:
        # "> b" is ">= the float after b", so one sorted search finds every edge
        bounds[:, 1::2] = np.nextafter(bounds[:, 1::2], np.inf)
        edges = self._wall_key.searchsorted(bounds.ravel()).reshape(bounds.shape)
        counts = edges[:, 1:] - edges[:, :-1]
        counts *= hit[:, None]
        counts = counts.ravel()
        ends = counts.cumsum()
        run = np.arange(ends[-1]) + (edges[:, :-1].ravel() - ends + counts).repeat(counts)
        code = facade.ravel().repeat(counts)
        distance = wall_m.repeat(len(paint.band_m) - 1).repeat(counts)
        return self._wall_order.take(run), code, distance

    def _objects_in_view(self, raster: TownRaster, camera: np.ndarray, c: float, s: float,
                         boxes: np.ndarray, dots: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
        """Vehicles, pedestrians and props as upright boxes in the camera's frame, far to
        near: fields (ahead, right, heading, length, width, bottom, top, kind) by boxes,
        and how near each comes [m ahead], the key of that order."""
        n, m = len(boxes), len(dots)
        objects = self._object_fields(raster, n, m).copy()
        objects[:5, :n] = boxes.T
        objects[:2, n:n + m] = dots[:, :2].T
        objects[3:5, n:n + m] = 2 * dots[:, 2]
        car = np.array([[c, s], [-s, c]]) @ (objects[:2] - camera[:, None])  # ahead, right
        reach = np.hypot(objects[3], objects[4]) / 2
        near = car[0] - reach
        # behind the camera, or outside a cone that holds the whole field of view
        visible = ((near > -2 * reach) & (near < self.max_range_m)
                   & (np.abs(car[1]) - 2 * reach < np.maximum(car[0], 0) * self._cone_tan))
        order = visible.nonzero()[0]
        near = near.take(order)
        far_first = (-near).argsort(kind="stable")
        order = order.take(far_first)
        objects = objects.take(order, axis=1)
        objects[:2] = car.take(order, axis=1)
        objects[2] -= math.atan2(s, c)
        return objects, near.take(far_first)

    def _object_fields(self, raster: TownRaster, n: int, m: int) -> np.ndarray:
        """``n`` vehicles', ``m`` pedestrians' and the town's props' fields (x, y, heading,
        length, width, bottom, top, kind), the agents' poses and sizes left to fill; kept
        while the town and the counts stay."""
        key = (id(raster), n, m)
        if self._objects is None or self._objects[0] != key:
            x, y, radius = raster.props.T.reshape(3, -1)
            pole = np.isclose(radius, POLE_RADIUS_M)
            one = np.ones_like(x)
            size = np.where(pole, 2 * radius, TRUNK_WIDTH_M)
            trunks = np.stack([x, y, 0 * one, size, size, 0 * one,
                               np.where(pole, POLE_HEIGHT_M, TRUNK_TOP_M),
                               np.where(pole, _POLE, _TRUNK)])
            crowns = np.stack([x, y, 0 * one, 2 * radius, 2 * radius, CROWN_BOTTOM_M * one,
                               CROWN_TOP_M * one, _CROWN * one])[:, ~pole]
            agents = np.zeros((8, n + m))
            agents[6:, :n] = [[VEHICLE_HEIGHT_M], [_VEHICLE]]
            agents[6:, n:] = [[PEDESTRIAN_HEIGHT_M], [_PEDESTRIAN]]
            self._objects = key, np.concatenate([agents, trunks, crowns], axis=1)
        return self._objects[1]

    def _draw_boxes(self, objects: np.ndarray, depth: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Pixels the boxes cover in front of ``depth``, far boxes first, and which box
        (column of ``objects``) covers each."""
        if not objects.shape[1]:
            return np.zeros(0, np.intp), np.zeros(0, np.intp)
        w = self.shape[1]
        ahead, right, psi, length, width, bottom, top = objects[:7]
        cos, sin = np.cos(psi), np.sin(psi)
        r0, r1, c0, c1 = self._image_rectangles(objects, cos, sin)
        cols = c1 - c0
        counts = (r1 - r0) * cols
        first = counts.cumsum() - counts
        ox, oy = -ahead * cos - right * sin, ahead * sin - right * cos  # camera, box frame
        # per box, repeated over its rectangle's pixels: where its pixels start, its width
        # and first pixel, the jump at each row's end, its axes, its slabs' bounds along
        # them from the camera, its heights and its column
        per_box = np.repeat([first, cols, r0 * w + c0 - first, w - cols, cos, sin,
                             -length / 2 - ox, length / 2 - ox, -width / 2 - oy,
                             width / 2 - oy, bottom - self.mount_height_m,
                             top - self.mount_height_m, np.arange(len(ahead))], counts, axis=1)
        first, cols, start, jump, cos, sin = per_box[:6]
        faces, box = per_box[6:12], per_box[12]
        local = np.arange(len(first), dtype=float)
        # the row within the rectangle: a float quotient of integers below 2^20 floors exactly
        pix = (local + start + np.floor((local - first) / cols) * jump).astype(np.intp)
        ray_ahead, ray_right, per_rise = self._rays.take(pix, axis=0).T
        # the ray's distances [m] to each slab's two faces: along, across, up
        with np.errstate(divide="ignore", invalid="ignore"):  # rays along a side: +-inf
            faces[:2] /= ray_ahead * cos + ray_right * sin  # the ray along the box's axes
            faces[2:4] /= ray_right * cos - ray_ahead * sin
        faces[4:] *= per_rise
        near, far = np.minimum(faces[0::2], faces[1::2]), np.maximum(faces[0::2], faces[1::2])
        enter = np.maximum(near[0], near[1])
        np.maximum(enter, 0.0, out=enter)
        leave = np.minimum(far[0], far[1])
        # in the box: in its footprint between its bottom and top; a box stands on the
        # ground (bottom >= 0), so the ray meets it before the ground if at all
        covered = ((np.maximum(enter, near[2]) <= np.minimum(leave, far[2]))
                   & (enter < depth.take(pix)))
        # in order, so a nearer box's pixels are written after (over) a farther one's
        return pix[covered], box[covered].astype(np.intp)

    def _image_rectangles(self, objects: np.ndarray, cos: np.ndarray, sin: np.ndarray
                          ) -> tuple[np.ndarray, ...]:
        """Image rows [r0, r1) and columns [c0, c1) that hold each box's projection, from
        its heading's ``cos`` and ``sin``."""
        ahead, right, _, length, width, bottom, top = objects[:7]
        cl, cw = _CORNER_L * length, _CORNER_W * width  # (8, n): bottom corners, then top
        a = ahead + cl * cos - cw * sin
        up = np.where(_CORNER_TOP, top, bottom) - self.mount_height_m
        cp, sp = math.cos(self._pitch), math.sin(self._pitch)
        z = a * cp - up * sp
        image = np.empty((2, *z.shape))  # the corners' rows and columns, before the division
        np.multiply(right + cl * sin + cw * cos, self.focal_px, out=image[1])
        np.multiply(a * sp + up * cp, -self.focal_px, out=image[0])
        bounds = np.empty((2, 2, len(ahead)))  # low and high, each (rows, columns)
        np.divide(image, np.maximum(z, _NEAR_M), out=image)
        image.min(axis=1, out=bounds[0])
        image.max(axis=1, out=bounds[1])
        if z.min() < _NEAR_M:
            # a box cut by the near plane: its cut edges project between its corners seen
            # at the near plane, so those bound it too
            cut = (z < _NEAR_M).any(axis=0)
            seen = image[:, :, cut] * np.maximum(z[:, cut], _NEAR_M) / _NEAR_M
            bounds[0][:, cut] = np.minimum(bounds[0][:, cut], seen.min(axis=1))
            bounds[1][:, cut] = np.maximum(bounds[1][:, cut], seen.max(axis=1))
        # pixel indices, the high ones one past the last: clipped to the image and then
        # truncated, which floors them (they are >= 0)
        bounds += self._bound_offset
        np.clip(bounds, 0, self._shape_limit, out=bounds)
        (r0, c0), (r1, c1) = bounds.astype(np.intp)
        return r0, r1, c0, c1


_CORNER_L = np.array([-0.5, 0.5, 0.5, -0.5] * 2)[:, None]
_CORNER_W = np.array([-0.5, -0.5, 0.5, 0.5] * 2)[:, None]
_CORNER_TOP = np.repeat([False, True], 4)[:, None]
"""A box's corners: along its length and width in those units, and at its top or bottom."""


@dataclass
class _TownView:
    """What one pose sees of the town: every pixel's appearance code (sky, ground,
    facades) and depth [m]; once the car stands there for a second frame, also the codes
    with the props drawn and each pixel's nearness of the prop drawn there."""

    codes: np.ndarray
    depth: np.ndarray
    drawn: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
    """The first frame's boxes and their nearness (``_objects_in_view``), and what
    ``_draw_boxes`` drew of them."""
    props: tuple[np.ndarray, np.ndarray] | None = None


@dataclass(frozen=True)
class _Scene:
    """What one pose sees, before painting: colours and labels share it."""

    town_codes: np.ndarray
    """(H * W,) uint8: the appearance code of every pixel before the boxes that are
    ``object_pix`` (a standing car's: the props drawn already)."""
    object_pix: np.ndarray
    """Flat pixels showing a box, far boxes first, and each one's kind."""
    object_kind: np.ndarray
