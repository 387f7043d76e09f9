"""TownBench: the CARLA CoRL2017 benchmark rebuilt on highway-env.

Importing this package registers ``cirl_trl/Town-v0`` with gymnasium (idempotently).
"""

from __future__ import annotations

import os

# pygame (under highway-env) greets on import and wants a display; neither is needed here
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import gymnasium as gym

from cirl_trl.envs.commands import COMMAND_NAMES, NUM_COMMANDS, Command
from cirl_trl.envs.tasks import TASK_NAMES
from cirl_trl.envs.towns import TOWN_NAMES
from cirl_trl.envs.weathers import (
    TEST_WEATHERS,
    TEST_WEATHERS2,
    TRAIN_WEATHERS,
    WEATHERS,
)

ENV_ID = "cirl_trl/Town-v0"


def register_envs() -> None:
    """Register ``cirl_trl/Town-v0`` with gymnasium, once."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="cirl_trl.envs.town_env:TownEnv")


register_envs()

__all__ = [
    "COMMAND_NAMES",
    "ENV_ID",
    "NUM_COMMANDS",
    "TASK_NAMES",
    "TEST_WEATHERS",
    "TEST_WEATHERS2",
    "TOWN_NAMES",
    "TRAIN_WEATHERS",
    "WEATHERS",
    "Command",
    "register_envs",
]
