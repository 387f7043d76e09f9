"""Frames for people: the camera view beside a bird's-eye overview with the route.

Used by ``TownEnv.render()`` and the episode videos; not on the training path.
"""


from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from PIL import Image, ImageDraw

from cirl_trl.envs.commands import Command
from cirl_trl.envs.raster import CLASS_COLOURS, PX_PER_M, SemanticClass
from cirl_trl.files import atomic_path

if TYPE_CHECKING:
    from cirl_trl.envs.town_env import TownEnv

OVERVIEW_M_PER_PX = 1.0
CAMERA_ZOOM = 3
HEADER_PX = 22
COMMAND_COLOURS = {
    Command.FOLLOW: (230, 230, 230),
    Command.STRAIGHT: (120, 200, 255),
    Command.TURN_LEFT: (255, 180, 60),
    Command.TURN_RIGHT: (120, 255, 120),
}


def _to_px(points: np.ndarray, origin: np.ndarray) -> list[tuple[float, float]]:
    p = (np.asarray(points).reshape(-1, 2) - origin) / OVERVIEW_M_PER_PX
    return [tuple(q) for q in p]


def _box_corners(x: float, y: float, heading: float, length: float, width: float
                 ) -> np.ndarray:
    c, s = np.cos(heading), np.sin(heading)
    local = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * [length / 2, width / 2]
    return np.stack([x + local[:, 0] * c - local[:, 1] * s,
                     y + local[:, 0] * s + local[:, 1] * c], axis=1)


def render_frame(env: TownEnv) -> np.ndarray:
    """One RGB frame (uint8): camera view (with its weather) | overview with the route."""
    ego, town, raster = env.ego, env.town, env.raster
    step = int(PX_PER_M * OVERVIEW_M_PER_PX)
    overview = Image.fromarray(raster.colours[::step, ::step])
    draw = ImageDraw.Draw(overview)
    origin = raster.origin
    route_lanes = env.route.lanes[env.route_index:]
    for lane in route_lanes:
        first = town.sample_offset[lane]
        pts = town.sample_points[first:first + town.sample_count[lane]:8]
        draw.line(_to_px(pts, origin), fill=(60, 160, 255), width=2)
    gx, gy = _to_px(env.route.goal_position, origin)[0]
    draw.ellipse([gx - 4, gy - 4, gx + 4, gy + 4], outline=(255, 40, 200), width=2)
    for box in env.traffic.vehicle_boxes():
        draw.polygon(_to_px(_box_corners(*box), origin),
                     fill=tuple(CLASS_COLOURS[SemanticClass.VEHICLE]))
    for x, y, _ in env.traffic.pedestrian_dots():
        px, py = _to_px(np.array([x, y]), origin)[0]
        draw.rectangle([px - 1, py - 1, px + 1, py + 1],
                       fill=tuple(CLASS_COLOURS[SemanticClass.PEDESTRIAN]))
    corners = _box_corners(*ego.position, ego.heading, ego.LENGTH + 1, ego.WIDTH + 1)
    draw.polygon(_to_px(corners, origin), fill=tuple(CLASS_COLOURS[SemanticClass.EGO]),
                 outline=(255, 255, 255))

    camera = env.weather.apply(
        env.camera.render(raster, ego.position, ego.heading, env.traffic.vehicle_boxes(),
                          env.traffic.pedestrian_dots()), env.frame)
    camera = Image.fromarray(camera).resize(
        (camera.shape[1] * CAMERA_ZOOM, camera.shape[0] * CAMERA_ZOOM), Image.NEAREST)
    width = camera.width + overview.width + 6
    height = max(camera.height, overview.height) + HEADER_PX
    frame = Image.new("RGB", (width, height), (20, 20, 24))
    frame.paste(camera, (0, HEADER_PX))
    frame.paste(overview, (camera.width + 6, HEADER_PX))
    command = env.command()
    text = (f"{env.config['town']}  {env.config['weather']}  {env.task.name}   "
            f"command: {command.name}   {ego.speed * 3.6:5.1f} km/h   "
            f"goal {env.distance_to_goal_m:6.1f} m   time left {env.budget_s - env.time_s:5.1f} s")
    ImageDraw.Draw(frame).text((6, 5), text, fill=COMMAND_COLOURS[command])
    return np.asarray(frame)


GIF_MAX_FRAME_S = 655.35
"""The longest a GIF frame can last (its delay is 16 bits of hundredths of a second)."""


def write_gif(frames: Sequence[np.ndarray], path: str | Path, fps: float) -> Path:
    """Write RGB frames as an animated GIF (atomically: a kill never leaves half a file)."""
    if not frames:
        raise ValueError("no frames to write")
    if not fps * GIF_MAX_FRAME_S >= 1:
        raise ValueError(f"fps={fps}: a GIF frame lasts at most {GIF_MAX_FRAME_S} s, so fps "
                         f"must be >= {1 / GIF_MAX_FRAME_S:.5f}")
    path = Path(path)
    images = [Image.fromarray(f) for f in frames]
    with atomic_path(path) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=int(1000 / fps), loop=0)
    return path
