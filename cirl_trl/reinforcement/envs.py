"""The RL stage's environments: the training pipeline in worker processes, and its probes.

A training env is the configured base env (a batch of towns, or a gymnasium env) with the
configured transforms (image, crop, command one-hot, CIRL reward), torchrl's
``InitTracker`` (the OU noise restarts at each episode start) and, with the frozen
encoder, ``FrozenEncoder`` followed by dropping the image, so only features cross from
the workers to the learner. ``ParallelEnv`` runs one such env per worker process.
"""

from __future__ import annotations

import functools
import logging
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

logger = logging.getLogger(__name__)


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


def make_worker_env(env_cfg: Mapping[str, Any], worker_overrides: Sequence[Mapping[str, Any]],
                    extra: Sequence[Transform], index: int) -> TransformedEnv:
    """Collector ``index``'s training env: worker ``index``'s towns (``town_overrides``)."""
    return make_training_env(env_cfg, worker_overrides[index % len(worker_overrides)], extra)


def make_parallel_env(env_cfg: Mapping[str, Any], worker_overrides: Sequence[Mapping[str, Any]],
                      extra: Sequence[Transform]) -> EnvBase:
    """One training env per entry of ``worker_overrides``, each in its own process (one is
    run in this process)."""
    if len(worker_overrides) == 1:
        return make_training_env(env_cfg, worker_overrides[0], extra)
    maker = functools.partial(make_training_env, dict(env_cfg), extra=list(extra))
    return ParallelEnv(len(worker_overrides), maker,
                       create_env_kwargs=[{"base_overrides": dict(o)} for o in worker_overrides])


def town_overrides(env_cfg: Mapping[str, Any], envs_per_worker: int, weathers: Sequence[str],
                   tasks: Sequence[str], workers: int) -> list[dict[str, Any]]:
    """Base-env arguments of each of ``workers`` town workers (gym envs: none).

    The towns of all workers, counted together, take the training conditions (weathers x
    tasks) in turn, every task under one weather before the next weather, so a batch of
    fewer towns than conditions still drives every task; a condition that no town gets is
    named in the log.
    """
    if not is_town(env_cfg):
        return [{} for _ in range(workers)]
    variations = [{"weather": w, "task": t} for w in weathers for t in tasks]
    if not variations:
        raise ValueError(f"weathers={list(weathers)} and tasks={list(tasks)} must both name "
                         f"at least one training condition")
    towns = workers * envs_per_worker
    if towns < len(variations):
        left_out = [f"{v['task']}/{v['weather']}" for v in variations[towns:]]
        logger.warning("%d towns (workers x envs_per_worker) drive %d of the %d training "
                       "conditions; not trained on: %s", towns, towns, len(variations),
                       ", ".join(left_out))
    return [{"num_envs": envs_per_worker,
             "variations": [variations[(w * envs_per_worker + k) % len(variations)]
                            for k in range(envs_per_worker)]}
            for w in range(workers)]


def probe_specs(env_cfg: Mapping[str, Any], base_overrides: Mapping[str, Any],
                extra: Sequence[Transform] = ()) -> EnvBase:
    """A training env in this process, to read its specs (towns: a batch of one)."""
    overrides = {**base_overrides, "num_envs": 1} if base_overrides else {}
    return make_training_env(env_cfg, overrides, extra)

