"""The forward camera's label maps seen from above, for MP's rules (inverse perspective
mapping).

The rules read a top-down label map (``rules.CameraGeometry``). On the forward camera, each
cell of such a map takes the label of the forward pixel whose ray meets the ground at the
cell's centre, as a camera-based modular pipeline maps its segmentation onto the ground
plane. What stands up (a car, a wall) lands on the ground behind its foot, stretched away
from the camera, as in any such mapping; its near edge stays where it is. Cells that no
pixel sees (beside and behind the car, the near ground under the bonnet) are the rules'
``UNSEEN``: outside the view, never a road edge.
"""

from __future__ import annotations

import numpy as np

from cirl_trl.envs.forward_camera import ForwardCamera
from cirl_trl.modular.rules import UNSEEN, CameraGeometry


class BirdsEyeView:
    """Maps (n, H, W) label maps of ``camera`` onto the top-down ``geometry``."""

    def __init__(self, camera: ForwardCamera, geometry: CameraGeometry) -> None:
        rows, cols = np.mgrid[0:geometry.height_px, 0:geometry.width_px] + 0.5
        ahead_m = (geometry.ego_row - rows) * geometry.m_per_px
        right_m = (cols - geometry.width_px / 2) * geometry.m_per_px
        self.pixels = camera.ground_pixels(ahead_m.ravel(), right_m.ravel())
        """Per top-down cell, the forward pixel (flat index) that sees it, or -1."""
        self.seen = self.pixels >= 0
        self.shape = (geometry.height_px, geometry.width_px)

    def __call__(self, labels: np.ndarray) -> np.ndarray:
        flat = labels.reshape(labels.shape[0], -1)
        out = np.full((labels.shape[0], self.seen.size), UNSEEN, dtype=labels.dtype)
        out[:, self.seen] = flat[:, self.pixels[self.seen]]
        return out.reshape(labels.shape[0], *self.shape)


__all__ = ["BirdsEyeView"]
