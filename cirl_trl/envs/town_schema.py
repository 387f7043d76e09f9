"""The town env's settings, each declared once: its default, its type and what it allows.

``TownEnv.default_config()`` is these defaults (plus the simulation's fixed rates), and the
Hydra node ``cirl/town`` that ``conf/env/town.yaml`` puts at ``env.base_env.config`` is made
from them, so a key is added or changed here alone.
"""

from __future__ import annotations

from dataclasses import dataclass

from cirl_trl.envs.camera import MAX_CAMERA_PX, MIN_CAMERA_PX
from cirl_trl.envs.forward_camera import FORWARD_RANGES
from cirl_trl.envs.pose_pairs import POSES_PER_TASK
from cirl_trl.envs.tasks import TASK_NAMES
from cirl_trl.envs.towns import TOWN_NAMES
from cirl_trl.envs.weathers import WEATHER_IDS
from cirl_trl.schema import COUNT, at_least, between, group, key, one_of, optional, within

CAMERA_KINDS = ("top_down", "forward")
WEATHER_NAMES = tuple(WEATHER_IDS)
POSE = within(0, POSES_PER_TASK - 1)
CAMERA_PX = within(MIN_CAMERA_PX, MAX_CAMERA_PX)


@dataclass
class CameraSizeSchema:
    height_px: int = key(80, at_least(8))  # top_down's size and scale
    width_px: int = key(96, at_least(8))


@dataclass
class ForwardCameraSchema:
    """``camera.forward``: the pinhole camera (``forward_camera.ForwardCamera``); that its
    pitch shows the ground at its resolution and field of view is checked after these."""

    height_px: int = key(88, CAMERA_PX)
    width_px: int = key(200, CAMERA_PX)
    # [m] above the road, 2 m ahead of the car's centre
    mount_height_m: float = key(1.4, between(*FORWARD_RANGES["mount_height_m"]))
    # [deg] below the horizon (CARLA's pitch -15)
    pitch_down_deg: float = key(15.0, between(*FORWARD_RANGES["pitch_down_deg"]))
    fov_deg: float = key(100.0, between(*FORWARD_RANGES["fov_deg"]))  # [deg] horizontal
    max_range_m: float = key(80.0, between(*FORWARD_RANGES["max_range_m"]))  # [m] drawn up to


@dataclass
class CameraSchema(CameraSizeSchema):
    # top_down | forward (set the crop to its size, e.g. 88 x 200)
    kind: str = key("top_down", one_of(CAMERA_KINDS))
    m_per_px: float = key(0.5, within(0.05, 2.0))  # [m/px]: 30 m ahead, 10 m behind, 24 m across
    ego_row_fraction: float = key(0.75, between(0, 1))  # the car's row, from the top
    # kind: forward, a pinhole camera on the car (CARLA's CoRL2017 camera at the CIL crop's size)
    forward: ForwardCameraSchema = group(ForwardCameraSchema)


@dataclass
class TownSchema:
    """``env.base_env.config``: the town env's settings."""

    town: str = key("town1", one_of(TOWN_NAMES))  # town1 (training) | town2 (new town)
    weather: str = key("ClearNoon", one_of(WEATHER_NAMES))  # any of cirl_trl.envs.WEATHERS
    # straight | one_turn | navigation | navigation_dynamic
    task: str = key("navigation", one_of(TASK_NAMES))
    # 0..24: a benchmark pose pair; null: random routes (training)
    pose_index: int | None = key(None, optional(POSE))
    terminate_on_collision: bool = key(True)  # the paper's training; CoRL2017 scoring: false
    # true: an episode also ends (truncated) once the goal is out of reach in its time left
    # (scoring: the success rates of the full budget, in less time)
    end_out_of_reach: bool = key(False)
    # null: the task's traffic (Nav. dynamic: 20 in town1, 15 in town2)
    vehicles: int | None = key(None, optional(COUNT))
    pedestrians: int | None = key(None, optional(COUNT))  # null: the task's (Nav. dynamic: 50)
    labels: bool = key(False)  # true: also observe the camera's semantic labels (H x W uint8)
    camera: CameraSchema = group(CameraSchema)
