"""The ego camera: a top-down view centred on the car and turned with its heading.

The car looks up the image (the top-down analogue of CARLA's forward camera) and sits at
``ego_row_fraction`` of the height, so most of the view is ahead. Rendering is a gather
from the town's static raster at precomputed pixel offsets, then the moving objects are
stamped in: it costs tens of microseconds, not a pygame redraw of the town.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cirl_trl.envs.raster import CLASS_COLOURS, SemanticClass, TownRaster

_LABELS = {k: k for k in SemanticClass}  # an agent's appearance code is its class, too
_COLOURS = {k: CLASS_COLOURS[k] for k in SemanticClass}
LAYERS = ("colours", "labels", "codes")
"""What ``Camera.render_batch`` renders: RGB colours, ``SemanticClass`` labels or the
raster's appearance codes (``looks``)."""
MIN_CAMERA_PX = 16
MAX_CAMERA_PX = 512


def check_resolution(height_px: int, width_px: int, prefix: str = "") -> None:
    """Raise ValueError unless both sizes are integers the cameras can render."""
    for name, value in (("height_px", height_px), ("width_px", width_px)):
        if not isinstance(value, int) or not MIN_CAMERA_PX <= value <= MAX_CAMERA_PX:
            raise ValueError(
                f"camera {prefix}{name}={value!r} cannot be rendered; use an integer in "
                f"[{MIN_CAMERA_PX}, {MAX_CAMERA_PX}]")


def to_world(position: np.ndarray, heading: float, ahead_m: np.ndarray,
             right_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World x and y [m] of car-frame points (metres ahead of and right of ``position``)."""
    c, s = np.cos(heading), np.sin(heading)
    # in place on the new arrays: a batch's views are megabytes of temporaries otherwise
    x, y = ahead_m * c, ahead_m * s
    x += position[0]
    x -= right_m * s
    y += position[1]
    y += right_m * c
    return x, y


def packed_to_rgb(packed: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """(*shape, 3) uint8 view of RGB colours packed one per uint32 (``packed_colours``)."""
    return packed.view(np.uint8).reshape((*shape, 4))[..., :3]


class Camera:
    """Renders ``(height_px, width_px)`` views covering ``m_per_px`` metres per pixel."""

    def __init__(self, height_px: int, width_px: int, m_per_px: float,
                 ego_row_fraction: float, car_length_m: float, car_width_m: float) -> None:
        check_resolution(height_px, width_px)
        if not 0.05 <= m_per_px <= 2.0:
            raise ValueError(f"camera m_per_px={m_per_px!r} is outside [0.05, 2.0]")
        if not 0.0 < ego_row_fraction < 1.0:
            raise ValueError(f"camera ego_row_fraction={ego_row_fraction!r} is outside (0, 1)")
        self.shape = (height_px, width_px)
        self.m_per_px = m_per_px
        self.ego_row = ego_row_fraction * height_px
        self.ego_col = width_px / 2
        rows, cols = np.mgrid[0:height_px, 0:width_px] + 0.5
        # pixel centres in the car's frame: metres ahead and metres to the right
        self._ahead2d = (self.ego_row - rows) * m_per_px
        self._right2d = (cols - self.ego_col) * m_per_px
        self._ahead, self._right = self._ahead2d.ravel(), self._right2d.ravel()
        self._ego_mask = (np.abs(self._ahead2d) <= car_length_m / 2) & (
            np.abs(self._right2d) <= car_width_m / 2)
        self.view_radius_m = float(np.hypot(max(self.ego_row, height_px - self.ego_row),
                                            width_px / 2) * m_per_px)

    def world_points(self, position: np.ndarray, heading: float) -> tuple[np.ndarray, np.ndarray]:
        """World x and y [m] of every pixel centre, flattened row-major."""
        return to_world(position, heading, self._ahead, self._right)

    def render(self, raster: TownRaster, position: np.ndarray, heading: float,
               boxes: np.ndarray, dots: np.ndarray, semantic: bool = False) -> np.ndarray:
        """The view from a pose: colours (H, W, 3) uint8, or class labels (H, W) if semantic.

        ``boxes`` are other vehicles (n, 5): x, y, heading, length, width; ``dots`` are
        pedestrians (m, 3): x, y, radius, all in metres and radians.
        """
        return self.render_batch(raster, position[None], np.array([heading]), [boxes], [dots],
                                 "labels" if semantic else "colours")[0]

    def appearance(self, raster: TownRaster) -> tuple[np.ndarray, np.ndarray]:
        """The colour (codes, 3) and the class (codes,) of every appearance code of a view of
        ``raster``: the town's own (``TownLook``)."""
        return raster.look.palette, raster.look.code_class

    def render_batch(self, raster: TownRaster, positions: np.ndarray, headings: np.ndarray,
                     boxes: Sequence[np.ndarray], dots: Sequence[np.ndarray],
                     layer: str = "colours") -> np.ndarray:
        """The views from ``k`` poses in one town (``positions`` (k, 2), ``headings`` (k,),
        each pose's vehicles and pedestrians as for ``render``), stacked: (k, H, W, 3)
        colours, or (k, H, W) labels or appearance codes (``layer``, one of ``LAYERS``).
        One gather and one stamp serve every pose, so a scoring batch's towns cost about as
        much as one town's numpy calls."""
        if layer not in LAYERS:
            raise ValueError(f"camera layer={layer!r}; valid: {', '.join(LAYERS)}")
        index = raster.flat_index(*to_world(positions.T[:, :, None], headings[:, None],
                                            self._ahead, self._right))
        k = len(positions)
        if layer == "colours":
            pixels = packed_to_rgb(raster.packed_colours.take(index, mode="clip"),
                                   (k, *self.shape))
            paint = _COLOURS
        else:
            source = raster.classes if layer == "labels" else raster.codes
            pixels = source.ravel().take(index, mode="clip").reshape(k, *self.shape)
            paint = _LABELS
        self._stamp(pixels, positions, headings, boxes, dots, paint)
        pixels[:, self._ego_mask] = paint[SemanticClass.EGO]  # the car always sees itself
        return pixels

    def _stamp(self, pixels: np.ndarray, positions: np.ndarray, headings: np.ndarray,
               boxes: Sequence[np.ndarray], dots: Sequence[np.ndarray], paint: dict) -> None:
        """Paint vehicles and pedestrians over the pixels (of the view of each pose) whose
        centres they cover.

        Each object tests only the pixel window around it, all objects of a kind in every
        view at once, so the cost grows with the number of visible objects, not with the
        image size or the number of views.
        """
        h, w = self.shape
        for per_view, kind in ((boxes, SemanticClass.VEHICLE), (dots, SemanticClass.PEDESTRIAN)):
            view = np.repeat(np.arange(len(per_view)), [len(o) for o in per_view])
            if not len(view):
                continue
            objects = np.concatenate(per_view)
            heading = headings[view]
            c, s = np.cos(heading), np.sin(heading)
            dx, dy = objects[:, 0] - positions[view, 0], objects[:, 1] - positions[view, 1]
            ahead, right = dx * c + dy * s, -dx * s + dy * c
            if kind == SemanticClass.VEHICLE:
                rel = objects[:, 2] - heading
                half_l, half_w = objects[:, 3] / 2, objects[:, 4] / 2
            else:  # at least one pixel wide, so a pedestrian never falls between pixels
                half_l = np.maximum(objects[:, 2], self.m_per_px / 2)
                rel, half_w = np.zeros(len(objects)), half_l
            reach = int(np.ceil(np.hypot(half_l, half_w).max() / self.m_per_px)) + 1
            centre_row = self.ego_row - ahead / self.m_per_px  # in pixels, fractional
            centre_col = self.ego_col + right / self.m_per_px
            row0, col0 = np.floor(centre_row).astype(int), np.floor(centre_col).astype(int)
            v = np.flatnonzero((row0 + reach >= 0) & (row0 - reach < h)
                               & (col0 + reach >= 0) & (col0 - reach < w))
            if not len(v):
                continue
            offsets = np.arange(-reach, reach + 1)
            rows, cols = row0[v, None] + offsets, col0[v, None] + offsets  # (objects, window)
            # from each object's centre to the pixel centres of its window [m], car frame
            da = ((centre_row[v, None] - rows - 0.5) * self.m_per_px)[:, :, None]
            dr = ((cols + 0.5 - centre_col[v, None]) * self.m_per_px)[:, None, :]
            cr, sr = np.cos(rel[v])[:, None, None], np.sin(rel[v])[:, None, None]
            inside = ((np.abs(da * cr + dr * sr) <= half_l[v, None, None])
                      & (np.abs(dr * cr - da * sr) <= half_w[v, None, None])
                      & ((rows >= 0) & (rows < h))[:, :, None]
                      & ((cols >= 0) & (cols < w))[:, None, :])
            o, i, j = np.nonzero(inside)
            pixels[view[v[o]], rows[o, i], cols[o, j]] = paint[kind]
