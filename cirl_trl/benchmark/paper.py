"""The paper's numbers (Liang et al., ECCV 2018), success in percent, for the report.

Table 1's MP, IL and RL rows are CARLA's own baselines (Dosovitskiy et al. 2017); its RL
row is A3C trained for 10M steps, not TownBench's DDPG from scratch at CIRL's budget.
"""

from __future__ import annotations

TASK_TITLES = {"straight": "Straight", "one_turn": "One turn", "navigation": "Navigation",
               "navigation_dynamic": "Nav. dynamic"}


def _rows(**rows: tuple[int, int, int, int]) -> dict[str, dict[str, int]]:
    """``condition=(straight, one_turn, navigation, navigation_dynamic)`` -> nested dict."""
    return {c: dict(zip(TASK_TITLES, v, strict=True)) for c, v in rows.items()}


TABLE1: dict[str, dict[str, dict[str, int]]] = {
    "mp": _rows(training=(98, 82, 80, 77), new_town=(92, 61, 24, 24),
                new_weather=(100, 95, 94, 89), new_town_weather=(50, 50, 47, 44)),
    "il": _rows(training=(95, 89, 86, 83), new_town=(97, 59, 40, 38),
                new_weather=(98, 90, 84, 82), new_town_weather=(80, 48, 44, 42)),
    "rl_a3c": _rows(training=(89, 34, 14, 7), new_town=(74, 12, 3, 2),
                    new_weather=(86, 16, 2, 2), new_town_weather=(68, 20, 6, 4)),
    "cirl": _rows(training=(98, 97, 93, 82), new_town=(100, 71, 53, 41),
                  new_weather=(100, 94, 86, 80), new_town_weather=(98, 82, 68, 62)),
}
"""Table 1: method -> condition -> task -> success %."""

TABLE3: dict[str, dict[str, int]] = {
    "new_town_path2": {"navigation": 50, "navigation_dynamic": 38},
    "new_town_weather2": {"navigation": 58, "navigation_dynamic": 47},
    "new_path": {"navigation": 95, "navigation_dynamic": 87},
    "new_weather2": {"navigation": 87, "navigation_dynamic": 86},
}
"""Table 3, CIRL on the four new settings: condition -> task -> success %."""

TABLE4: dict[str, dict[str, int]] = {
    "weathers_town1": {"CloudyNoon": 92, "MidRainyNoon": 96, "CloudySunset": 96,
                       "WetCloudySunset": 64, "HardRainSunset": 56},
    "weathers_town2": {"CloudyNoon": 95, "MidRainyNoon": 52, "CloudySunset": 85,
                       "WetCloudySunset": 90, "HardRainSunset": 5},
}
"""Table 4, CIRL on Navigation per weather: condition -> weather -> success %."""

ABLATIONS: dict[str, dict[str, int]] = {
    "steer_reward_off": {"training": 91, "new_town": 65, "new_weather": 96,
                         "new_town_weather": 76},
    "demo_replay": {"training": 96, "new_town": 71, "new_weather": 94, "new_town_weather": 82},
    "more_steps": {"training": 95, "new_town": 68, "new_weather": 98, "new_town_weather": 80},
    "none": {"training": 97, "new_town": 71, "new_weather": 94, "new_town_weather": 82},
}
"""Table 5, One turn: ablation -> condition -> success % (``none``: CIRL itself)."""

REWARD_SCALE: dict[str, dict[str, int]] = {
    "none": {"new_town": 71, "new_town_weather": 82},
    "reward_x10": {"new_town": 70, "new_town_weather": 82},
    "reward_div10": {"new_town": 52, "new_town_weather": 68},
    "no_speed_reward": {"new_town": 20, "new_town_weather": 14},
    "no_offroad_collision_reward": {"new_town": 31, "new_town_weather": 28},
}
"""Table 7, One turn in the new town under old and new weather: ablation -> success %."""
