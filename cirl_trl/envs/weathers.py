"""CARLA 0.8 weathers as deterministic changes to the top-down RGB camera image.

CARLA's weather presets combine four things, and each maps to an image change:

- time of day: Noon leaves the colours neutral; Sunset removes light (``sunset_darkening``)
  and multiplies the channels by an orange tint (red up, blue down), with a warm haze.
- sky: Clear noon gets a small brightness/contrast lift (hard sunlight); Cloudy blocks light
  (``cloud_darkening``), flattens contrast and adds a grey haze, which also washes out
  colours, as an overcast sky does.
- road: Wet is slightly darker with more contrast, like wet asphalt.
- rain (Soft < Mid < Hard): the image gets the wet road and clouds of the rain plus thin
  light streaks and sensor noise, both scaled by the rain intensity.

All per-pixel-independent effects (brightness, contrast, colour cast, sunset, clouds, fog)
fold into one 256-entry lookup table per channel.  Rain streaks and noise differ per
pixel, so each (streak level, noise level) pair gets its own set of three tables, and a
precomputed per-frame texture of table offsets says which set each pixel reads.  Applying
a weather is then one add and one gather on the flattened image, with saturation built
into the tables.  A few textures, drawn once from a generator seeded with the weather id,
are cycled by frame index, so the output depends only on the weather, image shape, image
and frame index.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

RGB = tuple[float, float, float]

WEATHERS: dict[int, str] = {
    1: "ClearNoon",
    2: "CloudyNoon",
    3: "WetNoon",
    4: "WetCloudyNoon",
    5: "MidRainyNoon",
    6: "HardRainNoon",
    7: "SoftRainNoon",
    8: "ClearSunset",
    9: "CloudySunset",
    10: "WetSunset",
    11: "WetCloudySunset",
    12: "MidRainSunset",
    13: "HardRainSunset",
    14: "SoftRainSunset",
}
"""CARLA 0.8 weather ids and their preset names."""
WEATHER_IDS: dict[str, int] = {name: weather_id for weather_id, name in WEATHERS.items()}
"""Weather name -> CARLA 0.8 id."""

TRAIN_WEATHERS = ("ClearNoon", "WetNoon", "HardRainNoon", "ClearSunset")
"""The CoRL2017 training weathers."""
TEST_WEATHERS = ("WetCloudyNoon", "SoftRainSunset")
"""The CoRL2017 "new weather" test weathers."""
TEST_WEATHERS2 = ("CloudyNoon", "MidRainyNoon", "CloudySunset", "HardRainSunset")
"""The CIRL paper's "new weather2" test weathers."""

NUM_RAIN_FRAMES = 8
"""Rain textures per weather, cycled by frame index; enough that the streaks do not look
frozen, few enough to stay small (8 x H x W x 3 x 2 bytes)."""
_STREAK_LEVELS = 5
"""Quantised streak opacities (0 = no streak)."""
_NOISE_LEVELS = 15
"""Quantised noise values, odd so that 0 is one of them."""
_NOISE_CLIP_STD = 2.5
"""Noise is clipped to +-2.5 std before quantising."""
_STREAK_SLANT_RAD = 0.25
"""Mean streak angle from the image's vertical axis (wind), in radians."""
_CHANNEL_STRIDE = 256
_VARIANT_STRIDE = 3 * _CHANNEL_STRIDE
# Table offsets are stored as uint16 to keep the add and gather cheap; the largest index
# (last variant, blue, input 255) must fit.
assert np.iinfo(np.uint16).max >= _STREAK_LEVELS * _NOISE_LEVELS * _VARIANT_STRIDE - 1


@dataclass(frozen=True)
class WeatherParams:
    """Rendering parameters of one weather; colours and levels are fractions of full scale
    (1.0 = 255) unless stated otherwise."""

    brightness: float = 1.0
    """Exposure gain, applied after contrast."""
    contrast: float = 1.0
    """Scale of each channel's deviation from mid-grey (0.5)."""
    color_cast: RGB = (1.0, 1.0, 1.0)
    """Per-channel gain (R, G, B)."""
    cloud_darkening: float = 0.0
    """Fraction of the light blocked by clouds."""
    sunset_darkening: float = 0.0
    """Fraction of the light lost to a low sun."""
    sunset_tint: RGB = (1.0, 1.0, 1.0)
    """Per-channel gain of low sunlight (R, G, B)."""
    fog: float = 0.0
    """Blend weight of a uniform haze of ``fog_color`` over the whole image."""
    fog_color: RGB = (0.5, 0.5, 0.5)
    """Haze colour (R, G, B); rain streaks are a lighter shade of it (same sky light)."""
    rain_density: float = 0.0
    """Rain streaks per 1000 pixels per frame."""
    rain_length: float = 0.0
    """Mean streak length, as a fraction of the image height."""
    rain_intensity: float = 0.0
    """Opacity of a streak's brightest pixel."""
    noise_std: float = 0.0
    """Standard deviation of the sensor noise, in 8-bit levels."""

    @property
    def is_rainy(self) -> bool:
        """Whether the image changes from frame to frame."""
        return self.rain_density > 0.0 or self.noise_std > 0.0


@dataclass(frozen=True)
class _Rain:
    """One rain strength; ``density``, ``length``, ``intensity`` are ``WeatherParams.rain_*``."""

    cloud_darkening: float
    fog: float
    density: float
    length: float
    intensity: float
    noise_std: float


_SOFT_RAIN = _Rain(
    cloud_darkening=0.20, fog=0.12, density=1.0, length=0.06, intensity=0.30, noise_std=1.0
)
_MID_RAIN = _Rain(
    cloud_darkening=0.30, fog=0.20, density=2.5, length=0.09, intensity=0.40, noise_std=2.0
)
_HARD_RAIN = _Rain(
    cloud_darkening=0.50, fog=0.32, density=5.0, length=0.13, intensity=0.50, noise_std=3.0
)
_CLOUDY_CAST: RGB = (0.96, 0.99, 1.04)
"""Overcast light is slightly blue."""


def _compose(
    *, sunset: bool, cloudy: bool = False, wet: bool = False, rain: _Rain | None = None
) -> WeatherParams:
    """Builds a preset from CARLA's components: time of day, clouds, wet road, rain."""
    brightness, contrast, cast = 1.0, 1.0, (1.0, 1.0, 1.0)
    cloud_darkening, fog = 0.0, 0.0
    if not cloudy and rain is None:
        # Hard direct sunlight: a touch brighter and crisper than the raw render.
        brightness, contrast = 1.06, 1.10
    if cloudy:
        cloud_darkening, fog, cast = 0.30, 0.22, _CLOUDY_CAST
        contrast *= 0.70
    if rain is not None:
        wet = True  # rain always comes with a wet road
        cloud_darkening, fog, cast = rain.cloud_darkening, rain.fog, _CLOUDY_CAST
        contrast *= 1.0 - rain.cloud_darkening
    if wet:
        brightness *= 0.88
        contrast *= 1.2
    if sunset:
        sunset_darkening, sunset_tint = 0.22, (1.18, 0.90, 0.66)
        fog_color: RGB = (0.70, 0.52, 0.42)  # warm haze
        fog = max(fog, 0.08)  # a low sun is always seen through some haze
    else:
        sunset_darkening, sunset_tint = 0.0, (1.0, 1.0, 1.0)
        fog_color = (0.62, 0.64, 0.68)  # neutral grey
    # The haze is lit by the same sky as the ground, so clouds darken it too.
    fog_color = (
        fog_color[0] * (1.0 - cloud_darkening),
        fog_color[1] * (1.0 - cloud_darkening),
        fog_color[2] * (1.0 - cloud_darkening),
    )
    return WeatherParams(
        brightness=brightness,
        contrast=contrast,
        color_cast=cast,
        cloud_darkening=cloud_darkening,
        sunset_darkening=sunset_darkening,
        sunset_tint=sunset_tint,
        fog=fog,
        fog_color=fog_color,
        rain_density=0.0 if rain is None else rain.density,
        rain_length=0.0 if rain is None else rain.length,
        rain_intensity=0.0 if rain is None else rain.intensity,
        noise_std=0.0 if rain is None else rain.noise_std,
    )


WEATHER_PARAMS: dict[str, WeatherParams] = {
    "ClearNoon": _compose(sunset=False),
    "CloudyNoon": _compose(sunset=False, cloudy=True),
    "WetNoon": _compose(sunset=False, wet=True),
    "WetCloudyNoon": _compose(sunset=False, cloudy=True, wet=True),
    "MidRainyNoon": _compose(sunset=False, rain=_MID_RAIN),
    "HardRainNoon": _compose(sunset=False, rain=_HARD_RAIN),
    "SoftRainNoon": _compose(sunset=False, rain=_SOFT_RAIN),
    "ClearSunset": _compose(sunset=True),
    "CloudySunset": _compose(sunset=True, cloudy=True),
    "WetSunset": _compose(sunset=True, wet=True),
    "WetCloudySunset": _compose(sunset=True, cloudy=True, wet=True),
    "MidRainSunset": _compose(sunset=True, rain=_MID_RAIN),
    "HardRainSunset": _compose(sunset=True, rain=_HARD_RAIN),
    "SoftRainSunset": _compose(sunset=True, rain=_SOFT_RAIN),
}
"""Rendering parameters of every weather, by name."""


def _noise_values(params: WeatherParams) -> np.ndarray:
    """The quantised noise values (8-bit levels) that the tables encode."""
    if params.noise_std <= 0.0:
        return np.zeros(1)
    span = _NOISE_CLIP_STD * params.noise_std
    return np.linspace(-span, span, _NOISE_LEVELS)


def _streak_opacities(params: WeatherParams) -> np.ndarray:
    """The quantised streak opacities that the tables encode."""
    if params.rain_density <= 0.0:
        return np.zeros(1)
    return params.rain_intensity * np.linspace(0.0, 1.0, _STREAK_LEVELS)


def _build_tables(params: WeatherParams) -> np.ndarray:
    """All lookup tables, flattened as [streak level, noise level, channel, input value]."""
    x = np.arange(256) / 255.0
    gain = (
        params.brightness
        * (1.0 - params.cloud_darkening)
        * (1.0 - params.sunset_darkening)
        * np.asarray(params.color_cast)
        * np.asarray(params.sunset_tint)
    )
    graded = (0.5 + params.contrast * (x - 0.5))[None, :] * gain[:, None]  # (3, 256)
    fog_color = np.asarray(params.fog_color)[:, None]
    graded = (1.0 - params.fog) * graded + params.fog * fog_color

    alpha = _streak_opacities(params)[:, None, None, None]
    streak_color = 0.5 * (1.0 + fog_color)
    streaked = (1.0 - alpha) * graded + alpha * streak_color  # (S, 1, 3, 256)
    noisy = streaked + _noise_values(params)[None, :, None, None] / 255.0  # (S, N, 3, 256)
    return np.rint(np.clip(noisy, 0.0, 1.0) * 255.0).astype(np.uint8).reshape(-1)


def _streak_levels(
    params: WeatherParams, height: int, width: int, rng: np.random.Generator
) -> np.ndarray:
    """One frame of rain: per-pixel streak level in [0, _STREAK_LEVELS), shape (H, W)."""
    opacity = np.zeros((height, width))
    count = rng.poisson(params.rain_density * height * width / 1000.0)
    steps = max(2, round(params.rain_length * height))
    lengths = params.rain_length * height * rng.uniform(0.7, 1.3, count)
    angles = _STREAK_SLANT_RAD + rng.normal(0.0, 0.05, count)
    y0 = rng.uniform(0.0, height, count)
    x0 = rng.uniform(0.0, width, count)
    t = np.linspace(0.0, 1.0, steps)  # 0 at the faint tail, 1 at the bright head
    ys = (y0[:, None] + t * lengths[:, None] * np.cos(angles)[:, None]).astype(int) % height
    xs = (x0[:, None] + t * lengths[:, None] * np.sin(angles)[:, None]).astype(int) % width
    # Wrapping at the borders keeps the streak density uniform over the image.
    np.maximum.at(opacity, (ys, xs), np.broadcast_to(t, ys.shape))
    return np.rint(opacity * (_STREAK_LEVELS - 1)).astype(int)


def _noise_levels(
    params: WeatherParams, height: int, width: int, rng: np.random.Generator
) -> np.ndarray:
    """One frame of sensor noise: per-pixel noise level in [0, _NOISE_LEVELS), shape (H, W).

    The noise is luminance noise, shared by the three channels of a pixel."""
    z = np.clip(rng.standard_normal((height, width)), -_NOISE_CLIP_STD, _NOISE_CLIP_STD)
    return np.rint((z / _NOISE_CLIP_STD + 1.0) * 0.5 * (_NOISE_LEVELS - 1)).astype(int)


class Weather:
    """A CARLA weather, bound to one image shape, that re-renders camera frames."""

    def __init__(
        self, weather_id: int, name: str, params: WeatherParams, image_shape: tuple[int, int]
    ) -> None:
        """Precomputes the tables and textures; use :meth:`from_name` to look up a preset."""
        height, width = image_shape
        self.id = weather_id
        self.name = name
        self.params = params
        self.image_shape = (height, width, 3)
        self._tables = _build_tables(params)
        channels = np.arange(3) * _CHANNEL_STRIDE
        # variants[f]: each pixel's (streak level, noise level) table in rain frame f
        variants = [np.zeros((height, width), dtype=int)]
        if params.is_rainy:
            rng = np.random.default_rng(weather_id)
            noise_levels = len(_noise_values(params))
            variants = []
            for _ in range(NUM_RAIN_FRAMES):
                variant = np.zeros((height, width), dtype=int)
                if params.rain_density > 0.0:
                    variant += _streak_levels(params, height, width, rng) * noise_levels
                if params.noise_std > 0.0:
                    variant += _noise_levels(params, height, width, rng)
                variants.append(variant)
        variants = np.stack(variants).reshape(len(variants), -1)
        self._offsets = (variants[:, :, None] * _VARIANT_STRIDE + channels).reshape(
            len(variants), -1).astype(np.uint16)
        self._variants = variants
        self._palettes: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    @classmethod
    def from_name(cls, name: str, image_shape: tuple[int, int]) -> Weather:
        """The CARLA preset ``name`` (see ``WEATHERS``) for images of ``image_shape`` (H, W)."""
        if name not in WEATHER_IDS:
            raise ValueError(
                f"unknown weather {name!r}; valid weathers: {', '.join(WEATHERS.values())}"
            )
        shape = tuple(image_shape)
        if len(shape) != 2 or not all(isinstance(n, int | np.integer) and n > 0 for n in shape):
            raise ValueError(
                f"image_shape must be (height, width) with positive ints, got {image_shape!r}"
            )
        return cls(WEATHER_IDS[name], name, WEATHER_PARAMS[name], (int(shape[0]), int(shape[1])))

    def apply(self, image: np.ndarray, frame_index: int) -> np.ndarray:
        """A new uint8 (H, W, 3) image: ``image`` seen in this weather at ``frame_index``.

        Rain textures repeat every ``NUM_RAIN_FRAMES`` frames; other weathers ignore
        ``frame_index``."""
        return self.apply_batch(image[None], np.array([frame_index]))[0]

    def apply_batch(self, images: np.ndarray, frame_indices: np.ndarray) -> np.ndarray:
        """``apply`` to a stack of uint8 images (k, H, W, 3), image ``i`` at frame
        ``frame_indices[i]``, in one lookup."""
        if images.shape[1:] != self.image_shape or images.dtype != np.uint8:
            raise ValueError(
                f"weather {self.name} expects uint8 images of shape {self.image_shape}, "
                f"got {images.dtype} {images.shape[1:]}"
            )
        frames = np.asarray(frame_indices) % len(self._offsets)
        index = images.reshape(len(images), -1) + self._offsets[frames]
        return self._tables.take(index).reshape(images.shape)

    def colour_codes(self, codes: np.ndarray, frame_indices: np.ndarray, palette: np.ndarray
                     ) -> np.ndarray:
        """``apply_batch`` to the images that show appearance codes (k, H, W) in their
        ``palette`` (codes, 3) colours (as the top-down camera does): the same uint8
        (k, H, W, 3), in one gather."""
        if codes.shape[1:] != self.image_shape[:2]:
            raise ValueError(f"weather {self.name} expects codes of shape "
                             f"{self.image_shape[:2]}, got {codes.shape[1:]}")
        colours, rows = self._palette_tables(palette)
        if not self.params.is_rainy:  # one table for every pixel: the codes index it
            return colours.take(codes, axis=0)
        index = rows[np.asarray(frame_indices) % len(rows)] + codes.reshape(len(codes), -1)
        return colours.take(index, axis=0).reshape(*codes.shape, 3)

    def _palette_tables(self, palette: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The weathered colour of every code in every variant, (variants * codes, 3), and
        each rain frame's first row per pixel: one gather of 3-byte rows instead of an
        image's colours and then the tables. Kept per palette (one per town)."""
        key = palette.tobytes()
        if key not in self._palettes:
            channels = np.arange(3) * _CHANNEL_STRIDE
            n_variants = len(self._tables) // _VARIANT_STRIDE
            colours = self._tables[np.arange(n_variants)[:, None, None] * _VARIANT_STRIDE
                                   + channels + palette[None]].reshape(-1, 3)
            self._palettes[key] = colours, self._variants * len(palette)
        return self._palettes[key]

    def __repr__(self) -> str:
        return f"Weather({self.name!r}, id={self.id}, image_shape={self.image_shape[:2]})"
