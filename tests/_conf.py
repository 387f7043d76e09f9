"""A config group's option as the recipes see it: ``conf/<group>/<option>.yaml`` composed by
Hydra, with the schemas' nodes its defaults list pulls in (the YAML alone lacks them)."""

from __future__ import annotations

from pathlib import Path

import torchrl.trainers.algorithms.configs  # noqa: F401  and torchrl's (logger, loss, ...)
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

import cirl_trl.config  # noqa: F401  stores the schemas' nodes (cirl/<name>)

CONF = Path(__file__).resolve().parents[1] / "conf"


def option(name: str) -> DictConfig:
    """The option ``name`` (``"env/town"``, ``"il/default"``) as its group's node."""
    with initialize_config_dir(str(CONF), version_base="1.3"):
        return compose(name)[name.split("/")[0]]
