"""The documentation sheets ``render_sheets`` writes: both cameras under every weather, the
forward camera beside the top-down one along a drive, and every town's look (its overview
and both cameras' views).

Kept apart from ``overview``, which ``TownEnv.render()`` imports: the weather sheet builds a
``TownEnv``, so here the import runs one way.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from PIL import Image, ImageDraw

from cirl_trl.envs.camera import Camera
from cirl_trl.envs.forward_camera import ForwardCamera
from cirl_trl.envs.overview import OVERVIEW_M_PER_PX
from cirl_trl.envs.raster import CLASS_COLOURS, PX_PER_M, town_raster
from cirl_trl.envs.town_env import TownEnv, make_camera
from cirl_trl.envs.weathers import WEATHERS, Weather


def _labelled(image: np.ndarray, label: str, scale: int) -> Image.Image:
    tile = Image.fromarray(image).resize((image.shape[1] * scale, image.shape[0] * scale),
                                         Image.NEAREST)
    sheet = Image.new("RGB", (tile.width, tile.height + 14), (20, 20, 24))
    sheet.paste(tile, (0, 14))
    ImageDraw.Draw(sheet).text((3, 1), label, fill=(235, 235, 235))
    return sheet


def _grid(tiles: Sequence[Image.Image], columns: int) -> np.ndarray:
    w, h = tiles[0].size
    rows = (len(tiles) + columns - 1) // columns
    sheet = Image.new("RGB", (columns * (w + 4), rows * (h + 4)), (20, 20, 24))
    for k, tile in enumerate(tiles):
        sheet.paste(tile, ((k % columns) * (w + 4), (k // columns) * (h + 4)))
    return np.asarray(sheet)


def _clear_views(config: dict, seed: int, warmup_steps: int
                 ) -> tuple[list[tuple[Camera | ForwardCamera, np.ndarray]], int]:
    """The top-down and the forward camera, each with its view without weather, after
    ``warmup_steps`` steps of a drive in the town ``config`` sets up; and the frame index
    (for the weathers' rain) there."""
    env = TownEnv({**config, "camera": {"kind": "forward"}})
    top_down = make_camera(TownEnv.default_config()["camera"])
    env.reset(seed=seed)
    for _ in range(warmup_steps):  # drive a little, so the view shows a junction or traffic
        env.step(np.array([0.0, 0.4, 0.0]))
    args = (env.raster, env.ego.position, env.ego.heading, env.traffic.vehicle_boxes(),
            env.traffic.pedestrian_dots())
    return [(camera, camera.render(*args)) for camera in (top_down, env.camera)], env.frame


def weather_sheet(config: dict, seed: int, warmup_steps: int, columns: int = 3,
                  scale: int = 2) -> np.ndarray:
    """The same pose under every weather, labelled with the weather's name: the top-down
    camera's view beside the forward camera's."""
    views, frame = _clear_views(config, seed, warmup_steps)
    tiles = []
    for wid, name in WEATHERS.items():
        pair = [_labelled(Weather.from_name(name, camera.shape).apply(clear, frame),
                          f"{wid} {name}" if k == 0 else "forward", scale)
                for k, (camera, clear) in enumerate(views)]
        height = max(t.height for t in pair)
        tiles.append(Image.fromarray(np.concatenate(
            [_pad(np.asarray(t), height) for t in pair], 1)))
    return _grid(tiles, columns)


def forward_sheet(config: dict, seed: int, steps: Sequence[int], scale: int = 2
                  ) -> np.ndarray:
    """At each of ``steps`` steps into a drive: the forward camera's image and labels, and
    the top-down camera's image at the same pose, one row per moment."""
    env = TownEnv({**config, "camera": {"kind": "forward"}, "labels": True})
    top_down = make_camera(TownEnv.default_config()["camera"])
    top_down_weather = Weather.from_name(env.config["weather"], top_down.shape)
    obs, _ = env.reset(seed=seed)
    rows = []
    for step in range(max(steps) + 1):
        if step in steps:
            args = (env.raster, env.ego.position, env.ego.heading, *env._agents)
            tiles = [_labelled(obs["image"], f"forward, step {step}", scale),
                     _labelled(CLASS_COLOURS[obs["labels"]], "forward labels", scale),
                     _labelled(top_down_weather.apply(top_down.render(*args), env.frame),
                               "top-down, same pose", scale)]
            rows.append(np.concatenate([_grid(tiles[:2], 2), _pad(_grid(tiles[2:], 1),
                                                                  tiles[0].height + 4)], 1))
        obs, *_ = env.step(np.array([0.0, 0.4, 0.0]))
    return np.concatenate(rows, 0)


def _pad(image: np.ndarray, height: int) -> np.ndarray:
    """``image`` on the sheet's background, ``height`` rows tall."""
    out = np.full((height, *image.shape[1:]), 20, dtype=np.uint8)
    out[:image.shape[0]] = image
    return out


def town_sheet(names: Sequence[str], config: dict, seed: int, warmup_steps: int,
               scale: int = 2) -> np.ndarray:
    """Every town's look, a column each: its overview at 1 m per pixel over the top-down
    and the forward camera's views (no weather) after ``warmup_steps`` steps of the drive
    ``config`` sets up there (its ``town`` replaced by each name)."""
    step = int(PX_PER_M * OVERVIEW_M_PER_PX)
    columns = []
    for name in names:
        overview = np.asarray(_labelled(town_raster(name).colours[::step, ::step], name, 1))
        views, _ = _clear_views({**config, "town": name}, seed, warmup_steps)
        views = [np.asarray(_labelled(clear, label, scale))
                 for label, (_, clear) in zip(("top-down", "forward"), views, strict=True)]
        height = max(v.shape[0] for v in views)
        cameras = np.concatenate([_pad(views[0], height), _pad(views[1], height)], 1)
        width = max(overview.shape[1], cameras.shape[1])
        columns.append(np.concatenate([_widen(overview, width), _widen(cameras, width)], 0))
    height = max(c.shape[0] for c in columns)
    gap = np.full((height, 6, 3), 20, dtype=np.uint8)
    parts = []
    for column in columns:
        parts += [_pad(column, height), gap]
    return np.concatenate(parts[:-1], 1)


def _widen(image: np.ndarray, width: int) -> np.ndarray:
    """``image`` on the sheet's background, ``width`` columns wide."""
    return _pad(image.transpose(1, 0, 2), width).transpose(1, 0, 2)
