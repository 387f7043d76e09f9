"""Image crop and resize of the camera image, as CIL crops CARLA's frames.

torchrl's ``Crop`` and ``Resize`` call torchvision, whose PyPI builds do not load beside
the CPU torch this project installs; this transform does the same with plain torch.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, Composite
from torchrl.envs.transforms import ObservationTransform


class CropResize(ObservationTransform):
    """Keeps rows ``top:top+height`` and columns ``left:left+width`` of (..., C, H, W) images,
    then, if ``out_height``/``out_width`` are given, resizes them (bilinear, antialiased).

    Place it after ``ToTensorImage``: it expects float channel-first images.
    """

    def __init__(self, top: int, left: int, height: int, width: int,
                 out_height: int | None = None, out_width: int | None = None,
                 in_keys: Sequence[NestedKey] = ("image",)) -> None:
        for name, value in (("top", top), ("left", left)):
            if value < 0:
                raise ValueError(f"crop {name}={value} must be >= 0")
        for name, value in (("height", height), ("width", width), ("out_height", out_height),
                            ("out_width", out_width)):
            if value is not None and value < 1:
                raise ValueError(f"crop {name}={value} must be >= 1")
        if (out_height is None) != (out_width is None):
            raise ValueError("give both out_height and out_width, or neither")
        super().__init__(in_keys=list(in_keys), out_keys=list(in_keys))
        self.top, self.left, self.height, self.width = top, left, height, width
        self.out_size = None if out_height is None else (out_height, out_width)

    def _apply_transform(self, image: torch.Tensor) -> torch.Tensor:
        rows, cols = image.shape[-2:]
        if self.top + self.height > rows or self.left + self.width > cols:
            raise ValueError(
                f"crop rows {self.top}:{self.top + self.height}, columns "
                f"{self.left}:{self.left + self.width} do not fit a {rows} x {cols} image")
        image = image[..., self.top:self.top + self.height, self.left:self.left + self.width]
        if self.out_size is None:
            return image
        batch = image.shape[:-3]
        flat = image.reshape(-1, *image.shape[-3:])
        flat = F.interpolate(flat, size=self.out_size, mode="bilinear", align_corners=False,
                             antialias=True)
        return flat.reshape(*batch, *flat.shape[-3:])

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
               ) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for key in self.in_keys:
            spec = observation_spec[key]
            shape = self._apply_transform(torch.zeros(spec.shape)).shape
            observation_spec[key] = Bounded(0.0, 1.0, shape=shape, dtype=spec.dtype,
                                            device=spec.device)
        return observation_spec
