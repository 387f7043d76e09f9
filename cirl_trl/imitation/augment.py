"""Photometric augmentation: random brightness, contrast, colour cast and noise.

The imitation data comes from four training weathers only; CIL's remedy for new weathers
is to vary the pictures' photometry during training, which this does per sample.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch

NOISE_TABLE_DRAWS = 1 << 22
"""Gaussian draws in the noise table (16 MB); larger images get a table of 8 images' worth."""


class PhotometricAugment:
    """Augmented copies of float images (..., 3, H, W) in [0, 1], called on a batch.

    ``settings``: ``brightness``, ``contrast``, ``colour`` (relative ranges, e.g. 0.2 draws
    factors in [0.8, 1.2]), ``noise_std`` (Gaussian pixel noise) and ``probability`` (of
    augmenting a sample at all); ``generator`` draws every batch's factors.

    The pixel noise is read from a table of Gaussian draws at a random offset per image
    (OpenAI ES's shared noise table): torch draws normals one by one, 17 ms for a batch of
    120 images at 64 x 96, against 2 ms to read them. Each image's noise is i.i.d. Gaussian;
    two images share values only shifted, where their offsets fall within an image's length.
    The table is drawn once from ``table_seed``, so a resumed run reads the same table.
    """

    def __init__(self, settings: Mapping[str, float], generator: torch.Generator,
                 table_seed: int) -> None:
        self.settings = settings
        self.generator = generator
        self.table_seed = table_seed
        self._table: torch.Tensor | None = None

    def _noise_table(self, per_image: int) -> torch.Tensor:
        if self._table is None or len(self._table) < 8 * per_image:
            self._table = torch.randn(max(NOISE_TABLE_DRAWS, 8 * per_image),
                                      generator=torch.Generator().manual_seed(self.table_seed))
        return self._table

    def __call__(self, images: torch.Tensor) -> torch.Tensor:
        settings, generator = self.settings, self.generator
        lead = images.shape[:-3]
        flat = images.reshape(-1, *images.shape[-3:])
        n = flat.shape[0]

        def factor(spread: float, *shape: int) -> torch.Tensor:
            return 1.0 + spread * (2 * torch.rand(n, *shape, generator=generator) - 1)

        brightness = factor(settings["brightness"], 1, 1, 1)
        contrast = factor(settings["contrast"], 1, 1, 1)
        colour = factor(settings["colour"], 3, 1, 1)
        chosen = torch.rand(n, 1, 1, 1, generator=generator) < settings["probability"]
        # a sample left as it is gets gain 1, offset 0 and no noise: itself, exactly
        contrast = torch.where(chosen, contrast, 1.0)
        scale = torch.where(chosen, brightness * colour, 1.0)
        mean = flat.mean(dim=(-3, -2, -1), keepdim=True)
        # ((x - mean) * contrast + mean) * brightness * colour as one x * gain + offset pass
        out = torch.addcmul((mean - mean * contrast) * scale, flat, contrast * scale)
        if settings["noise_std"] > 0:
            per_image = flat.shape[1:].numel()
            table = self._noise_table(per_image)
            start = torch.randint(len(table) - per_image + 1, (n,), generator=generator)
            noise = table.unfold(0, per_image, 1).index_select(0, start)
            # laid out as ``out`` is (a fresh dense tensor), so the sum runs through memory
            # in order
            noise = noise.view(-1).as_strided(out.shape, out.stride())
            out.addcmul_(noise, chosen * settings["noise_std"])
        out.clamp_(0.0, 1.0)
        return out.reshape(*lead, *out.shape[-3:])
