"""The forward camera's label maps seen from above, for MP's rules (inverse perspective
mapping).

The rules read a top-down label map (``rules.CameraGeometry``). On the forward camera, each
cell of such a map takes the label of the forward pixel whose ray meets the ground at the
cell's centre, as a camera-based modular pipeline maps its segmentation onto the ground
plane. What stands up (a car, a wall) lands on the ground behind its foot, stretched away
from the camera, as in any such mapping; its near edge stays where it is. Cells that no
pixel sees (beside and behind the car, the near ground under the bonnet) are the rules'
``UNSEEN``: outside the view, never a road edge; so are those only the view's bottom rows
see (``BOTTOM_ROWS_UNREAD``). The map is drawn at ``BIRDS_EYE_M_PER_PX``, finer than the
top-down camera's cells, over the same stretch of ground.
"""

from __future__ import annotations

import numpy as np

from cirl_trl.envs.forward_camera import ForwardCamera
from cirl_trl.modular.rules import UNSEEN, CameraGeometry

BIRDS_EYE_M_PER_PX = 0.25
"""The forward view's ground map's cell [m], half the top-down camera's 0.5 m. The forward
camera resolves the ground across the road to about 0.12 m at 10 m ahead, and the rules see
only the 3.5-12 m of lane in front of it: on 0.5 m cells the lane's direction fitted there
was 0.07 rad off after a turn, and the car left the road steering straight (EXPERIMENTS
E35)."""

BOTTOM_ROWS_UNREAD = 4
"""The forward view's bottom rows, whose ground the map leaves unseen: MP's segmentation
net labels road there as junction (town1 Navigation pose pair 0, twelve steps in: 11
pixels of the bottom 3 rows, all road), which the rules read as a junction 3.8 m ahead
and turn into (EXPERIMENTS E35). They show the ground 3.52-3.64 m ahead of the car's
centre, the map's nearest row of cells."""


def birds_eye_geometry(top_down: CameraGeometry,
                       m_per_px: float = BIRDS_EYE_M_PER_PX) -> CameraGeometry:
    """The ground map of the top-down camera's (``top_down``) stretch of ground, in cells of
    ``m_per_px``."""
    scale = top_down.m_per_px / m_per_px
    return CameraGeometry(round(top_down.height_px * scale), round(top_down.width_px * scale),
                          m_per_px, top_down.ego_row_fraction)


class BirdsEyeView:
    """Maps (n, H, W) label maps of ``camera`` onto the top-down ``geometry``."""

    def __init__(self, camera: ForwardCamera, geometry: CameraGeometry) -> None:
        rows, cols = np.mgrid[0:geometry.height_px, 0:geometry.width_px] + 0.5
        ahead_m = (geometry.ego_row - rows) * geometry.m_per_px
        right_m = (cols - geometry.width_px / 2) * geometry.m_per_px
        self.pixels = camera.ground_pixels(ahead_m.ravel(), right_m.ravel())
        """Per top-down cell, the forward pixel (flat index) that sees it, or -1 (also where
        only the view's bottom rows do)."""
        self.pixels[self.pixels >= (camera.shape[0] - BOTTOM_ROWS_UNREAD) * camera.shape[1]] = -1
        self.seen = self.pixels >= 0
        self.shape = (geometry.height_px, geometry.width_px)
        # unseen cells read one column past the view's pixels, which holds UNSEEN: one gather
        self._index = np.where(self.seen, self.pixels, camera.shape[0] * camera.shape[1])

    def __call__(self, labels: np.ndarray) -> np.ndarray:
        flat = labels.reshape(labels.shape[0], -1)
        flat = np.concatenate([flat, np.full((len(flat), 1), UNSEEN, flat.dtype)], axis=1)
        return flat.take(self._index, axis=1).reshape(labels.shape[0], *self.shape)


__all__ = ["BIRDS_EYE_M_PER_PX", "BOTTOM_ROWS_UNREAD", "BirdsEyeView", "birds_eye_geometry"]
