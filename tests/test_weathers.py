"""CARLA weathers as deterministic, distinct re-renderings of the top-down camera image."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from cirl_trl.envs.looks import LOOKS, town_look
from cirl_trl.envs.weathers import (
    NUM_RAIN_FRAMES,
    TEST_WEATHERS,
    TEST_WEATHERS2,
    TRAIN_WEATHERS,
    WEATHER_IDS,
    WEATHER_PARAMS,
    WEATHERS,
    Weather,
)

SHAPE = (96, 96)
ALL_NAMES = tuple(WEATHERS.values())
RAINY = tuple(name for name in ALL_NAMES if "Rain" in name)
DRY = tuple(name for name in ALL_NAMES if "Rain" not in name)

FRAME_CHANGE_CEILING = 8.0
"""Upper bound on the mean abs difference (8-bit levels) between two frames of one weather.
Measured on ``town_image`` over all pairs of the 8 rain frames: at most 6.8 (HardRainSunset;
HardRainNoon 6.5, Mid 3.2-3.4, Soft 1.3-1.4), exactly 0 for the dry weathers."""
WEATHER_MARGIN = 12.0
"""Lower bound on the mean abs difference between any test and any training weather, over
all frame pairs.  Measured: at least 14.1 (HardRainNoon vs CloudySunset / SoftRainSunset),
so 12 is nearly twice the largest frame-to-frame change (6.8) with 2 levels of slack."""


def town_image(height: int, width: int) -> np.ndarray:
    """A top-down town frame: a grey road with dashed white lane marks, light-grey sidewalks,
    green grass either side, and a red and a blue car."""
    image = np.empty((height, width, 3), dtype=np.uint8)
    image[:] = (70, 140, 60)  # grass
    centre, half_road, kerb = width // 2, width // 4, max(2, width // 30)
    image[:, centre - half_road - kerb : centre + half_road + kerb] = (190, 190, 185)
    image[:, centre - half_road : centre + half_road] = (90, 90, 95)
    mark, dash = max(1, width // 48), max(2, height // 16)
    for y in range(0, height, 2 * dash):
        image[y : y + dash, centre - mark : centre + mark] = (235, 235, 235)
    car_w, car_h = max(3, width // 12), max(6, height // 7)
    x = centre + 2 * mark
    image[height // 2 : height // 2 + car_h, x : x + car_w] = (200, 30, 40)
    x = centre - 2 * mark - car_w
    image[height // 5 : height // 5 + car_h, x : x + car_w] = (40, 60, 190)
    return image


def mean_abs_diff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(np.int16) - b.astype(np.int16)).mean())


@pytest.fixture(scope="module")
def image() -> np.ndarray:
    return town_image(*SHAPE)


@pytest.fixture(scope="module")
def weathers() -> dict[str, Weather]:
    return {name: Weather.from_name(name, SHAPE) for name in ALL_NAMES}


def test_ids_and_names_follow_carla_0_8() -> None:
    assert list(WEATHERS) == list(range(1, 15))
    assert WEATHERS[1] == "ClearNoon"
    assert WEATHERS[4] == "WetCloudyNoon"
    assert WEATHERS[6] == "HardRainNoon"
    assert WEATHERS[8] == "ClearSunset"
    assert WEATHERS[14] == "SoftRainSunset"
    assert {WEATHER_IDS[name]: name for name in WEATHER_IDS} == WEATHERS
    assert set(WEATHER_PARAMS) == set(ALL_NAMES)
    splits = (TRAIN_WEATHERS, TEST_WEATHERS, TEST_WEATHERS2)
    assert all(set(split) <= set(ALL_NAMES) for split in splits)
    assert not set(TRAIN_WEATHERS) & (set(TEST_WEATHERS) | set(TEST_WEATHERS2))
    assert [WEATHER_IDS[name] for name in TRAIN_WEATHERS] == [1, 3, 6, 8]
    assert [WEATHER_IDS[name] for name in TEST_WEATHERS] == [4, 14]
    assert [WEATHER_IDS[name] for name in TEST_WEATHERS2] == [2, 5, 9, 13]


@pytest.mark.parametrize("name", ALL_NAMES)
def test_every_weather_changes_the_image_deterministically(
    name: str, image: np.ndarray, weathers: dict[str, Weather]
) -> None:
    weather = weathers[name]
    assert weather.name == name
    assert weather.id == WEATHER_IDS[name]
    original = image.copy()
    out = weather.apply(image, 5)
    assert out.dtype == np.uint8
    assert out.shape == (*SHAPE, 3)
    assert out is not image
    assert np.array_equal(image, original)  # the input is left alone
    assert mean_abs_diff(out, image) > 1.0
    assert np.array_equal(weather.apply(image, 5), out)
    # A fresh instance draws the same textures: no global RNG involved.
    assert np.array_equal(Weather.from_name(name, SHAPE).apply(image, 5), out)


@pytest.mark.parametrize("shape", [(64, 64), (88, 200), (96, 200)])
def test_other_camera_sizes_work(shape: tuple[int, int]) -> None:
    image = town_image(*shape)
    for name in ("ClearSunset", "HardRainNoon"):
        out = Weather.from_name(name, shape).apply(image, 3)
        assert out.shape == (*shape, 3)
        assert mean_abs_diff(out, image) > 1.0


@pytest.mark.parametrize(
    ("test_name", "train_name"),
    list(itertools.product(TEST_WEATHERS + TEST_WEATHERS2, TRAIN_WEATHERS)),
)
def test_test_weathers_look_unlike_training_weathers(
    test_name: str, train_name: str, image: np.ndarray, weathers: dict[str, Weather]
) -> None:
    test_frames = [weathers[test_name].apply(image, k) for k in range(NUM_RAIN_FRAMES)]
    train_frames = [weathers[train_name].apply(image, k) for k in range(NUM_RAIN_FRAMES)]
    closest = min(mean_abs_diff(a, b) for a in test_frames for b in train_frames)
    assert closest > WEATHER_MARGIN


@pytest.mark.parametrize("name", RAINY)
def test_rain_changes_over_frames_and_cycles(
    name: str, image: np.ndarray, weathers: dict[str, Weather]
) -> None:
    weather = weathers[name]
    frames = [weather.apply(image, k) for k in range(NUM_RAIN_FRAMES)]
    for a, b in itertools.combinations(frames, 2):
        assert 0.5 < mean_abs_diff(a, b) < FRAME_CHANGE_CEILING
    assert np.array_equal(weather.apply(image, NUM_RAIN_FRAMES + 2), frames[2])


@pytest.mark.parametrize("name", DRY)
def test_dry_weathers_are_static(
    name: str, image: np.ndarray, weathers: dict[str, Weather]
) -> None:
    weather = weathers[name]
    first = weather.apply(image, 0)
    assert all(np.array_equal(weather.apply(image, k), first) for k in (1, 7, 8, 123, -1))


def test_weathers_look_plausible(image: np.ndarray, weathers: dict[str, Weather]) -> None:
    def out(name: str) -> np.ndarray:
        return weathers[name].apply(image, 0).astype(np.float64)

    def warmth(name: str) -> float:
        rgb = out(name).reshape(-1, 3).mean(axis=0)
        return rgb[0] / rgb[2]

    for noon, sunset in [("ClearNoon", "ClearSunset"), ("CloudyNoon", "CloudySunset")]:
        assert out(sunset).mean() < out(noon).mean()  # a low sun gives less light
        assert warmth(sunset) > warmth(noon) + 0.2  # ... and orange light
    assert out("CloudyNoon").std() < out("ClearNoon").std()  # overcast: lower contrast
    assert out("WetNoon").mean() < out("ClearNoon").mean()  # wet asphalt is darker
    road = (slice(None), slice(SHAPE[1] // 4 + 2, SHAPE[1] // 2 - 2))
    road_wet = weathers["WetNoon"].apply(image, 0)[road].astype(np.float64)
    road_dry = weathers["ClearNoon"].apply(image, 0)[road].astype(np.float64)
    assert road_wet.std() / road_wet.mean() > road_dry.std() / road_dry.mean()

    def flicker(name: str) -> float:
        return mean_abs_diff(weathers[name].apply(image, 0), weathers[name].apply(image, 1))

    for time in ("Noon", "Sunset"):
        soft, mid, hard = (f"{level}{time}" for level in ("SoftRain", "MidRain", "HardRain"))
        mid = "MidRainyNoon" if time == "Noon" else mid  # CARLA's own spelling
        assert flicker(soft) < flicker(mid) < flicker(hard)


def test_unknown_weather_name_lists_the_valid_ones() -> None:
    with pytest.raises(ValueError, match="unknown weather 'Foggy'") as info:
        Weather.from_name("Foggy", SHAPE)
    message = str(info.value)
    assert all(name in message for name in ALL_NAMES)


@pytest.mark.parametrize("bad_shape", [(96, 96, 3), (0, 96), (96.0, 96)])
def test_bad_image_shape_at_construction_is_rejected(bad_shape: tuple) -> None:
    with pytest.raises(ValueError, match="image_shape"):
        Weather.from_name("ClearNoon", bad_shape)


@pytest.mark.parametrize("name", ["ClearNoon", "HardRainSunset"])
def test_image_of_the_wrong_shape_or_dtype_is_rejected(name: str) -> None:
    weather = Weather.from_name(name, SHAPE)
    with pytest.raises(ValueError, match=r"\(96, 96, 3\)"):
        weather.apply(town_image(64, 64), 0)
    with pytest.raises(ValueError, match=r"\(96, 96, 3\)"):
        weather.apply(town_image(96, 200), 0)
    with pytest.raises(ValueError, match="uint8"):
        weather.apply(town_image(*SHAPE).astype(np.float32), 0)


@pytest.mark.parametrize("name", ALL_NAMES)
def test_colouring_codes_weathers_their_palette_colours(name: str) -> None:
    """``colour_codes`` (the top-down camera's one-gather path) gives exactly what
    ``apply_batch`` gives the image in the codes' palette colours, in every frame, for each
    town's palette (of different lengths) through the same weather."""
    weather = Weather.from_name(name, SHAPE)
    for town in LOOKS:
        palette = town_look(town).palette
        codes = np.random.default_rng(0).integers(0, len(palette), (NUM_RAIN_FRAMES + 3,
                                                                    *SHAPE), dtype=np.uint8)
        frames = np.arange(len(codes)) * 5
        assert np.array_equal(weather.colour_codes(codes, frames, palette),
                              weather.apply_batch(palette[codes], frames))
