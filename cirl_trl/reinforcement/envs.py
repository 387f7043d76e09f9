"""The RL stage's environments: the training pipeline in worker processes, and its probes.

A training env is the configured base env (a batch of towns, or a gymnasium env) with the
configured transforms (image, crop, command one-hot, CIRL reward), torchrl's
``InitTracker`` (the OU noise restarts at each episode start) and, with the frozen
encoder, ``FrozenEncoder`` followed by dropping the image, so only features cross from
the workers to the learner. ``ParallelEnv`` runs one such env per worker process.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from typing import Any

from hydra.utils import instantiate
from torchrl.envs import (
    Compose,
    EnvBase,
    ExcludeTransform,
    InitTracker,
    ParallelEnv,
    Transform,
    TransformedEnv,
)

from cirl_trl.envs.torchrl_env import is_town


def make_training_env(env_cfg: Mapping[str, Any], base_overrides: Mapping[str, Any],
                      extra: Sequence[Transform] = ()) -> TransformedEnv:
    """One env of the training pipeline, built from plain config values (so it pickles).

    Args:
        env_cfg: the env config as a plain dict (``base_env`` and ``transforms`` nodes).
        base_overrides: keyword arguments given to the base env's target (towns:
            ``num_envs`` and ``variations``).
        extra: transforms appended after the configured ones: the frozen encoder, after
            which the image is dropped (the features stand for it).
    """
    base = instantiate(env_cfg["base_env"], **base_overrides)
    transforms = [instantiate(t) for t in (env_cfg.get("transforms") or {}).values()
                  if t is not None]
    extra = [t.clone() for t in extra]
    drop = [ExcludeTransform("image")] if extra else []
    return TransformedEnv(base, Compose(*transforms, InitTracker(), *extra, *drop))


def make_parallel_env(env_cfg: Mapping[str, Any], base_overrides: Mapping[str, Any],
                      extra: Sequence[Transform], workers: int) -> EnvBase:
    """``workers`` training envs, each in its own process (one is run in this process)."""
    maker = functools.partial(make_training_env, dict(env_cfg), dict(base_overrides),
                              list(extra))
    return maker() if workers == 1 else ParallelEnv(workers, maker)


def town_overrides(env_cfg: Mapping[str, Any], envs_per_worker: int,
                   weathers: Sequence[str], tasks: Sequence[str]) -> dict[str, Any]:
    """Base-env arguments of a town worker: its batch, cycling over weathers x tasks."""
    if not is_town(env_cfg):
        return {}
    variations = [{"weather": w, "task": t} for t in tasks for w in weathers]
    if not variations:
        raise ValueError(f"weathers={list(weathers)} and tasks={list(tasks)} must both name "
                         f"at least one training condition")
    return {"num_envs": envs_per_worker, "variations": variations}


def probe_specs(env_cfg: Mapping[str, Any], base_overrides: Mapping[str, Any],
                extra: Sequence[Transform] = ()) -> EnvBase:
    """A training env in this process, to read its specs (towns: a batch of one)."""
    overrides = {**base_overrides, "num_envs": 1} if base_overrides else {}
    return make_training_env(env_cfg, overrides, extra)

