"""The conditions of CoRL2017's suite: each a town, its weathers and which routes.

CoRL2017's four (the paper's Table 1) and the paper's extra settings: new paths (25 more
Navigation routes per town, its Table 3), New weather2 (Table 3) and the per-weather
Navigation table (Table 4). The benchmark scores them; the perception stage measures its
IoU on them and the config checks name them, so they sit here beside the tasks, pose
pairs and weathers they are made of.
"""

from __future__ import annotations

from dataclasses import dataclass

from cirl_trl.envs.tasks import TASK_NAMES
from cirl_trl.envs.weathers import TEST_WEATHERS, TEST_WEATHERS2, TRAIN_WEATHERS

NAVIGATION_TASKS = ("navigation", "navigation_dynamic")
WEATHER_TABLE_WEATHERS = ("CloudyNoon", "MidRainyNoon", "CloudySunset", "WetCloudySunset",
                          "HardRainSunset")
"""The five weathers of the paper's per-weather table (its Table 4)."""


@dataclass(frozen=True)
class Condition:
    """A column group of the paper's tables: a town, its weathers and which routes."""

    title: str
    town: str
    weathers: tuple[str, ...]
    pose_set: str = "corl2017"
    tasks: tuple[str, ...] = TASK_NAMES


CONDITIONS: dict[str, Condition] = {
    "training": Condition("Training", "town1", TRAIN_WEATHERS),
    "new_town": Condition("New town", "town2", TRAIN_WEATHERS),
    "new_weather": Condition("New weather", "town1", TEST_WEATHERS),
    "new_town_weather": Condition("New town/weather", "town2", TEST_WEATHERS),
}
"""CoRL2017's four conditions (the paper's Table 1)."""

EXTRA_CONDITIONS: dict[str, Condition] = {
    "new_town_path2": Condition("New town/path2", "town2", TRAIN_WEATHERS, "path2",
                                NAVIGATION_TASKS),
    "new_town_weather2": Condition("New town/weather2", "town2", TEST_WEATHERS2),
    "new_path": Condition("New path", "town1", TRAIN_WEATHERS, "path2", NAVIGATION_TASKS),
    "new_weather2": Condition("New weather2", "town1", TEST_WEATHERS2),
    "weathers_town1": Condition("Town 1", "town1", WEATHER_TABLE_WEATHERS),
    "weathers_town2": Condition("New town", "town2", WEATHER_TABLE_WEATHERS),
}
"""The paper's extra settings: Table 3 (new paths, New weather2) and Table 4 (per weather)."""

ALL_CONDITIONS: dict[str, Condition] = {**CONDITIONS, **EXTRA_CONDITIONS}
