"""The static picture of a town: a semantic class raster, its appearance codes and colours.

All are drawn once per town name at 0.25 m per pixel: the lane surfaces from the lane
geometry, the sidewalks and verges around them, the lane markings with highway-env's
``LaneGraphics`` and the props (poles, trees). The class raster also drives the
measurements (off-road and opposite-lane overlap, hitting a building or a prop), so what
the camera shows and what the car is penalised for are the same pixels. The town's look
(``looks.TownLook``) then textures the classes into appearance codes and colours them.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pygame
from highway_env.road.graphics import LaneGraphics, WorldSurface

from cirl_trl.envs.looks import CLASS_COLOURS, SemanticClass, TownLook, town_look
from cirl_trl.envs.towns import (
    LANE_WIDTH_M,
    NODE_HALF_SIZE_M,
    SIDEWALK_WIDTH_M,
    VERGE_WIDTH_M,
    Town,
    load_town,
)

PX_PER_M = 4.0


class TownLaneGraphics(LaneGraphics):
    """highway-env's lane markings, 0.5 m wide so a 0.5 m/px camera never misses them."""

    STRIPE_WIDTH = 0.5


POLE_RADIUS_M = 0.25
TREE_RADIUS_M = 1.0


@dataclass(frozen=True)
class TownRaster:
    """The rasters of a town: pixel (row, col) covers world (x, y) = origin + (col, row)/4."""

    classes: np.ndarray
    """(rows, cols) uint8 ``SemanticClass``."""
    colours: np.ndarray
    """(rows, cols, 3) uint8 RGB."""
    lane_heading: np.ndarray
    """(rows, cols) float32 heading [rad] of the road lane under a pixel, NaN elsewhere."""
    origin: np.ndarray
    props: np.ndarray
    """(n, 3) float: x [m], y [m], radius [m] of every pole and tree."""
    packed_colours: np.ndarray
    """(rows * cols,) uint32: ``colours`` with RGB packed in one word, for fast gathers."""
    codes: np.ndarray
    """(rows, cols) uint8 appearance codes (see ``looks``): ``colours`` is their palette's;
    ``classes`` itself in a town without textures."""
    look: TownLook

    def flat_index(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Flat raster indices of world points [m], for ``take(..., mode="clip")``.

        No bounds check: the town is ringed by buildings wider than a car, so a point a
        little off the raster lands (through the clip or the row wrap) on building pixels.
        """
        x, y = x - self.origin[0], y - self.origin[1]  # new arrays, then in place
        x *= PX_PER_M
        y *= PX_PER_M
        row = y.astype(np.intp)
        row *= self.classes.shape[1]
        row += x.astype(np.intp)
        return row


def _dilate(mask: np.ndarray, radius_px: int) -> np.ndarray:
    """Binary dilation by a square of half-side ``radius_px`` (separable max filter)."""
    out = mask.copy()
    for axis in (0, 1):
        src = out.copy()
        for k in range(1, radius_px + 1):
            if axis == 0:
                out[k:] |= src[:-k]
                out[:-k] |= src[k:]
            else:
                out[:, k:] |= src[:, :-k]
                out[:, :-k] |= src[:, k:]
    return out


def _paint_lanes(town: Town, shape: tuple[int, int], origin: np.ndarray,
                 connectors: bool) -> tuple[np.ndarray, np.ndarray]:
    """Mask and heading of the road lanes (or of the connectors) as pixels."""
    mask = np.zeros(shape, dtype=bool)
    heading = np.full(shape, np.nan, dtype=np.float32)
    rows = town.is_connector[town.sample_lane] == connectors
    pts, hdg = town.sample_points[rows], town.sample_headings[rows]
    right = np.stack([-np.sin(hdg), np.cos(hdg)], axis=1)
    # lateral steps finer than a pixel, so curved lanes have no holes
    for lat in np.arange(-LANE_WIDTH_M / 2, LANE_WIDTH_M / 2 + 1e-6, 0.5 / PX_PER_M):
        for ahead in (0.0, 0.5 / PX_PER_M):
            p = pts + lat * right + ahead * np.stack([np.cos(hdg), np.sin(hdg)], axis=1)
            col = ((p[:, 0] - origin[0]) * PX_PER_M).astype(np.intp)
            row = ((p[:, 1] - origin[1]) * PX_PER_M).astype(np.intp)
            mask[row, col] = True
            heading[row, col] = hdg
    return mask, heading


def _props(town: Town) -> np.ndarray:
    """Poles by the kerb and trees on the verge along every road, from the town's seed."""
    rng = np.random.default_rng(town.layout.prop_seed)
    props = []
    for a, b in town.layout.roads:
        pa, pb = town.node_positions[a], town.node_positions[b]
        length = float(np.linalg.norm(pb - pa))
        d = (pb - pa) / length
        normal = np.array([-d[1], d[0]])
        clear = NODE_HALF_SIZE_M + SIDEWALK_WIDTH_M + 2.0
        for side in (-1.0, 1.0):
            s = clear + rng.uniform(0, 10)
            while s < length - clear:
                if rng.random() < 0.4:
                    lateral, radius = LANE_WIDTH_M + 0.6, POLE_RADIUS_M
                else:
                    lateral, radius = LANE_WIDTH_M + SIDEWALK_WIDTH_M + VERGE_WIDTH_M / 2, \
                        TREE_RADIUS_M
                x, y = pa + s * d + side * lateral * normal
                props.append((x, y, radius))
                s += rng.uniform(12.0, 24.0)
    return np.array(props, dtype=float)


def _draw_lane_markings(town: Town, colours: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Lane markings drawn by highway-env's ``LaneGraphics`` on top of ``colours``."""
    rows, cols = colours.shape[:2]
    surface = WorldSurface((cols, rows), 0, pygame.Surface((cols, rows)))
    surface.scaling = PX_PER_M
    surface.origin = origin
    pygame.surfarray.blit_array(surface, colours.transpose(1, 0, 2))
    for lane, connector in zip(town.lanes, town.is_connector, strict=True):
        if not connector:
            TownLaneGraphics.display(lane, surface)
    return pygame.surfarray.array3d(surface).transpose(1, 0, 2).copy()


@functools.cache
def town_raster(name: str) -> TownRaster:
    """The rasters of the town called ``name``, drawn once per process."""
    town = load_town(name)
    origin = town.bounds_min
    cols, rows = np.ceil((town.bounds_max - town.bounds_min) * PX_PER_M).astype(int)
    shape = (int(rows), int(cols))
    road, heading = _paint_lanes(town, shape, origin, connectors=False)
    junction, _ = _paint_lanes(town, shape, origin, connectors=True)
    for node, neighbours in _node_degrees(town).items():
        if neighbours >= 3:  # the square of an intersection is paved, a corner is not
            x, y = town.node_positions[node]
            r0, c0 = ((np.array([y, x]) - origin[::-1] - LANE_WIDTH_M) * PX_PER_M).astype(int)
            side = int(2 * LANE_WIDTH_M * PX_PER_M)
            junction[r0:r0 + side, c0:c0 + side] = True
    junction &= ~road
    heading[~road] = np.nan
    paved = road | junction
    sidewalk = _dilate(paved, int(SIDEWALK_WIDTH_M * PX_PER_M)) & ~paved
    verge = _dilate(paved, int((SIDEWALK_WIDTH_M + VERGE_WIDTH_M) * PX_PER_M)) & ~paved & ~sidewalk
    classes = np.full(shape, SemanticClass.BUILDING, dtype=np.uint8)
    classes[verge] = SemanticClass.VERGE
    classes[sidewalk] = SemanticClass.SIDEWALK
    classes[road] = SemanticClass.ROAD
    classes[junction] = SemanticClass.JUNCTION
    props = _props(town)
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
    for x, y, radius in props:
        c, r, rad = (x - origin[0]) * PX_PER_M, (y - origin[1]) * PX_PER_M, radius * PX_PER_M
        r0, r1 = int(r - rad - 1), int(r + rad + 2)
        c0, c1 = int(c - rad - 1), int(c + rad + 2)
        disk = (yy[r0:r1, c0:c1] + 0.5 - r) ** 2 + (xx[r0:r1, c0:c1] + 0.5 - c) ** 2 <= rad**2
        classes[r0:r1, c0:c1][disk] = SemanticClass.PROP
    # the markings are found in the class colours, so every look has the same classes
    marked = np.all(_draw_lane_markings(town, CLASS_COLOURS[classes], origin)
                    == CLASS_COLOURS[SemanticClass.LANE_MARKING], axis=-1)
    classes[marked] = SemanticClass.LANE_MARKING
    look = town_look(name)
    codes = _appearance_codes(classes, origin, look)
    colours = look.palette[codes]
    return TownRaster(classes, colours, heading, origin, props, pack_rgb(colours).ravel(),
                      codes, look)


def pack_rgb(rgb: np.ndarray) -> np.ndarray:
    """(..., 3) uint8 colours as (...,) uint32 words, one per colour: one-word gathers."""
    rgb = np.asarray(rgb, dtype=np.uint8)
    return np.concatenate([rgb, np.zeros_like(rgb[..., :1])], axis=-1).view(np.uint32)[..., 0]


def _appearance_codes(classes: np.ndarray, origin: np.ndarray, look: TownLook) -> np.ndarray:
    """The look's textures over ``classes``: roofs shaded per building lot with parapets
    between lots, sidewalks in a checkerboard of slabs; ``classes`` itself without any."""
    if not look.textures:
        return classes
    codes = classes.copy()
    # world x and y [m] of the pixel centres, so a texture does not move with the raster
    x = origin[0] + (np.arange(classes.shape[1]) + 0.5) / PX_PER_M
    y = origin[1] + (np.arange(classes.shape[0]) + 0.5) / PX_PER_M
    building = classes == SemanticClass.BUILDING
    lot_x, lot_y = np.floor(x / look.lot_m[0]).astype(int), np.floor(y / look.lot_m[1]).astype(int)
    lot_x -= lot_x.min()
    lot_y -= lot_y.min()
    shades = np.random.default_rng(look.texture_seed).choice(
        np.array(look.roof_codes, dtype=np.uint8), (lot_y[-1] + 1, lot_x[-1] + 1))
    roofs = shades[lot_y[:, None], lot_x[None, :]]
    codes[building] = roofs[building]
    if look.seam_code is not None:
        seam_m = 2 / PX_PER_M  # two pixels: a camera at 0.5 m per pixel sees most of them
        seam = ((x % look.lot_m[0] < seam_m)[None, :] | (y % look.lot_m[1] < seam_m)[:, None])
        codes[building & seam] = look.seam_code
    if look.paving_code is not None:
        slab = (np.floor(y / look.slab_m).astype(int)[:, None]
                + np.floor(x / look.slab_m).astype(int)[None, :]) % 2 == 1
        codes[(classes == SemanticClass.SIDEWALK) & slab] = look.paving_code
    return codes


def _node_degrees(town: Town) -> dict[str, int]:
    degree = dict.fromkeys(town.layout.nodes, 0)
    for a, b in town.layout.roads:
        degree[a] += 1
        degree[b] += 1
    return degree
