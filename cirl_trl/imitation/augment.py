"""Photometric augmentation: random brightness, contrast, colour cast and noise.

The imitation data comes from four training weathers only; CIL's remedy for new weathers
is to vary the pictures' photometry during training, which this does per sample.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch


def photometric_augment(images: torch.Tensor, settings: Mapping[str, float],
                        generator: torch.Generator) -> torch.Tensor:
    """Augmented copies of float images (..., 3, H, W) in [0, 1].

    ``settings``: ``brightness``, ``contrast``, ``colour`` (relative ranges, e.g. 0.2 draws
    factors in [0.8, 1.2]), ``noise_std`` (Gaussian pixel noise) and ``probability`` (of
    augmenting a sample at all).
    """
    lead = images.shape[:-3]
    flat = images.reshape(-1, *images.shape[-3:])
    n = flat.shape[0]

    def factor(spread: float, *shape: int) -> torch.Tensor:
        return 1.0 + spread * (2 * torch.rand(n, *shape, generator=generator) - 1)

    brightness = factor(settings["brightness"], 1, 1, 1)
    contrast = factor(settings["contrast"], 1, 1, 1)
    colour = factor(settings["colour"], 3, 1, 1)
    mean = flat.mean(dim=(-3, -2, -1), keepdim=True)
    # ((x - mean) * contrast + mean) * brightness * colour as one x * gain + offset pass:
    # equal within float rounding, in half the passes over the images
    scale = brightness * colour
    out = torch.addcmul((mean - mean * contrast) * scale, flat, contrast * scale)
    if settings["noise_std"] > 0:
        out.add_(torch.randn(out.shape, generator=generator), alpha=settings["noise_std"])
    chosen = torch.rand(n, 1, 1, 1, generator=generator) < settings["probability"]
    out = torch.where(chosen, out, flat).clamp_(0.0, 1.0)
    return out.reshape(*lead, *out.shape[-3:])
