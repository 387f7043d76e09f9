"""The photometric augmentation on real image batches: what it leaves, what it changes."""

from __future__ import annotations

import pytest
import torch
from _conf import option
from omegaconf import OmegaConf

from cirl_trl.imitation.augment import NOISE_TABLE_DRAWS, PhotometricAugment

SETTINGS = OmegaConf.to_container(option("il/default").augment)


def _crop_view(n: int = 48) -> torch.Tensor:
    """Images as the imitation stage's transforms give them: a crop of channels-last frames."""
    frames = torch.rand(n, 80, 96, 3, generator=torch.Generator().manual_seed(5))
    return frames.permute(0, 3, 1, 2)[:, :, 8:72]


def test_samples_left_out_are_returned_exactly_and_the_others_stay_in_range():
    images = _crop_view()
    out = PhotometricAugment(SETTINGS, torch.Generator().manual_seed(0), 0)(images)
    assert out.shape == images.shape
    changed = (out != images).flatten(1).any(dim=1)
    # probability 0.8: some samples of 48 are left as they are, bit for bit
    assert 0 < int((~changed).sum()) < 48
    assert float(out.min()) >= 0.0 and float(out.max()) <= 1.0
    none = PhotometricAugment({**SETTINGS, "probability": 0.0},
                              torch.Generator().manual_seed(0), 0)(images)
    assert torch.equal(none, images)


def test_the_noise_is_gaussian_of_its_std_and_differs_between_images():
    flat = {**SETTINGS, "brightness": 0.0, "contrast": 0.0, "colour": 0.0, "probability": 1.0}
    noise = PhotometricAugment(flat, torch.Generator().manual_seed(1), 0)(
        torch.full((64, 3, 64, 96), 0.5)) - 0.5
    assert float(noise.std()) == pytest.approx(SETTINGS["noise_std"], rel=0.02)
    assert abs(float(noise.mean())) < 1e-3
    # fourth moment of a Gaussian: 3 std^4 (a uniform noise would give 1.8)
    kurtosis = float((noise ** 4).mean() / noise.var() ** 2)
    assert kurtosis == pytest.approx(3.0, abs=0.1)
    assert not torch.equal(noise[0], noise[1])


def test_a_seed_gives_one_augmentation_and_the_table_survives_a_resume():
    images = _crop_view(8)

    def run(generator_seed: int, table_seed: int) -> torch.Tensor:
        return PhotometricAugment(SETTINGS, torch.Generator().manual_seed(generator_seed),
                                  table_seed)(images)

    assert torch.equal(run(0, 0), run(0, 0))
    assert not torch.equal(run(0, 0), run(0, 1))  # another table: other noise
    assert not torch.equal(run(0, 0), run(1, 0))


def test_an_image_larger_than_the_noise_table_still_gets_its_noise():
    side = 1 + int((NOISE_TABLE_DRAWS / 3) ** 0.5)  # 3 x side x side values > the table's
    flat = {**SETTINGS, "brightness": 0.0, "contrast": 0.0, "colour": 0.0, "probability": 1.0}
    noise = PhotometricAugment(flat, torch.Generator().manual_seed(0), 0)(
        torch.full((2, 3, side, side), 0.5)) - 0.5
    assert float(noise.std()) == pytest.approx(SETTINGS["noise_std"], rel=0.01)
    assert not torch.equal(noise[0], noise[1])
