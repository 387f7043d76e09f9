"""TownBench as a torchrl env: a batch of towns stepped in one process.

``TownBatchEnv`` is a torchrl ``EnvBase`` over ``num_envs`` ``TownEnv`` simulations. It
writes numpy arrays straight into one tensordict per batched step, with the measurements
that gymnasium would put in ``info`` as entries (one float32 or bool per env). It replaces
``GymEnv`` because torchrl's gym wrapper costs about a millisecond per step on its own
(dict and info conversion, spec checks), more than the simulation; spread over a batch,
torchrl's per-step cost becomes small next to the towns' own (see BENCHMARKS.md).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import Compose, EnvBase, Transform, TransformedEnv

from cirl_trl.envs.commands import NUM_COMMANDS
from cirl_trl.envs.raster import SemanticClass
from cirl_trl.envs.tasks import TASK_NAMES
from cirl_trl.envs.town_env import (
    INFO_KEYS,
    MAX_SPEED_KMH,
    TownEnv,
    measure_towns,
    move_towns,
    observe_towns,
)
from cirl_trl.envs.towns import TOWN_NAMES
from cirl_trl.envs.traffic import TrafficBatch

BOOL_INFO_KEYS = ("collision_vehicle", "collision_pedestrian", "collision_static", "success")
_CONDITIONS = {
    "town_id": lambda town: TOWN_NAMES.index(town.config["town"]),
    "weather_id": lambda town: town.weather.id,
    "task_id": lambda town: TASK_NAMES.index(town.task.name),
}
"""The condition entries of a town's observation, as numbers."""


class TownBatchEnv(EnvBase):
    """``num_envs`` TownBench episodes as one torchrl env of batch (num_envs,).

    An env whose episode ended is frozen (same observation, zero reward, still done) until
    it is reset, as torchrl's collectors and rollouts do at once.

    Env ``k`` runs ``{**config, **variations[k % len(variations)]}``, so one batch can mix
    weathers or tasks (the demonstrations cover every training weather).

    Observation entries: ``image`` (uint8, H x W x 3), ``speed`` (km/h, (1,)), ``command``
    (int64), every key of ``town_env.INFO_KEYS``, and the condition of each env:
    ``town_id`` (index in ``TOWN_NAMES``), ``weather_id`` (CARLA's id) and ``task_id``
    (index in ``TASK_NAMES``); with the config's ``labels``, also ``labels`` (uint8, H x W,
    the camera's semantic classes). The reward is the env's route progress [m]; ``CIRLReward``
    replaces it with the paper's.
    """

    def __init__(self, config: Mapping[str, Any] | None = None, num_envs: int = 1,
                 device: str | torch.device = "cpu",
                 variations: Sequence[Mapping[str, Any]] | None = None) -> None:
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r} must be a positive integer")
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self._base_config = plain_config(config or {})
        variations = [plain_config(v) for v in (variations or [{}])]
        self.towns = [TownEnv({**self._base_config, **variations[k % len(variations)]})
                      for k in range(num_envs)]
        self.config = self.towns[0].config
        TrafficBatch([town.traffic for town in self.towns])  # their traffic moves as one
        shapes = {town.camera.shape for town in self.towns}
        if len(shapes) > 1:
            raise ValueError(f"variations must not change the camera size, got {sorted(shapes)}")
        h, w = self.towns[0].camera.shape
        n = num_envs
        self._conditions = {key: np.array([of(t) for t in self.towns])
                            for key, of in _CONDITIONS.items()}
        self.observation_spec = Composite(
            image=Bounded(0, 255, (n, h, w, 3), dtype=torch.uint8, device=device),
            speed=Bounded(0.0, MAX_SPEED_KMH, (n, 1), dtype=torch.float32, device=device),
            command=Categorical(NUM_COMMANDS, (n,), dtype=torch.int64, device=device),
            **{key: Unbounded((n,), device=device,
                              dtype=torch.bool if key in BOOL_INFO_KEYS else torch.float32)
               for key in INFO_KEYS},
            **{key: Unbounded((n,), dtype=torch.int64, device=device)
               for key in self._conditions},
            shape=(n,), device=device,
        )
        if self.config["labels"]:
            self.observation_spec["labels"] = Bounded(0, len(SemanticClass) - 1, (n, h, w),
                                                      dtype=torch.uint8, device=device)
        self.action_spec = Bounded(torch.tensor([-1.0, 0.0, 0.0]).expand(n, 3),
                                   torch.tensor([1.0, 1.0, 1.0]).expand(n, 3), (n, 3),
                                   device=device)
        self.reward_spec = Unbounded((n, 1), device=device)
        self.done_spec = Composite(
            {key: Categorical(2, (n, 1), dtype=torch.bool, device=device)
             for key in ("done", "terminated", "truncated")},
            shape=(n,), device=device,
        )
        self._seeds: list[int | None] = [None] * n
        self._last: list[tuple[dict, dict]] = []
        self._ended = [(False, False)] * n
        """(terminated, truncated) of each env's episode since its last reset."""

    def extra_observations(self, moved: Sequence[int]) -> dict[str, np.ndarray]:
        """More observation entries, computed after every reset and step; none here.
        ``moved``: the towns that were reset or stepped (the others' episodes have ended
        and stand frozen, so their entries may be kept).

        A subclass that adds entries (the expert's action, say) also adds their specs.
        """
        return {}

    def _batch(self, results: list[tuple[dict, dict]], extra: dict[str, np.ndarray]
               ) -> TensorDictBase:
        obs = {
            "image": np.stack([o["image"] for o, _ in results]),
            "speed": np.stack([o["speed"] for o, _ in results]),
            "command": np.array([o["command"] for o, _ in results], dtype=np.int64),
            # copies: torchrl may write into the tensors of a tensordict in place
            **{k: v.copy() for k, v in self._conditions.items()},
        }
        if self.config["labels"]:
            obs["labels"] = np.stack([o["labels"] for o, _ in results])
        for key in INFO_KEYS:
            obs[key] = np.array([i[key] for _, i in results])
        obs.update(extra)
        return TensorDict({k: torch.from_numpy(v) for k, v in obs.items()},
                          batch_size=self.batch_size, device=self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict:
            mask = tensordict.get("_reset").reshape(-1).cpu().numpy()
        if not self._last:
            self._last = [None] * len(self.towns)  # type: ignore[list-item]
        reset = [k for k in range(len(self.towns))
                 if mask is None or mask[k] or self._last[k] is None]
        for k in reset:
            self._last[k] = self.towns[k].reset(seed=self._seeds[k])
            self._seeds[k] = None  # seeded once; later episodes follow its generator
            self._ended[k] = (False, False)
        done = np.zeros((len(self.towns), 1), dtype=bool)
        return self._batch(self._last, {"done": done, "terminated": done, "truncated": done,
                                        **self.extra_observations(reset)})

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.get("action").detach().cpu().numpy()
        rewards = np.zeros((len(self.towns), 1), dtype=np.float32)
        # an ended episode is frozen until its env is reset: a batch of episodes of
        # different lengths costs only the steps that are driven
        driven = [k for k in range(len(self.towns)) if not any(self._ended[k])]
        towns = [self.towns[k] for k in driven]
        # a step in three parts (TownEnv.advance), each over the towns at once
        move_towns(towns, actions[driven])
        for k, town, m in zip(driven, towns, measure_towns(towns), strict=True):
            rewards[k, 0], *ended = town.settle(m)
            self._ended[k] = tuple(ended)
        for k, town, obs in zip(driven, towns, observe_towns(towns), strict=True):
            self._last[k] = (obs, town._info())
        term = np.array([[t] for t, _ in self._ended])
        trunc = np.array([[t] for _, t in self._ended])
        return self._batch(self._last, {"reward": rewards, "terminated": term,
                                        "truncated": trunc, "done": term | trunc,
                                        **self.extra_observations(driven)})

    def _set_seed(self, seed: int | None) -> None:
        """Seed env ``k`` with ``seed + k``; it takes effect at each env's next reset."""
        if seed is not None:
            self.seed_towns([seed + k for k in range(len(self.towns))])

    def seed_towns(self, seeds: Sequence[int | None]) -> None:
        """Seed env ``k`` with ``seeds[k]``; it takes effect at each env's next reset."""
        if len(seeds) != len(self.towns):
            raise ValueError(f"{len(seeds)} seeds for {len(self.towns)} towns")
        self._seeds = list(seeds)

    def replace(self, k: int, variation: Mapping[str, Any], seed: int | None) -> None:
        """Env ``k`` drives ``{**config, **variation}`` from its next reset on, seeded with
        ``seed``: a scoring puts its next episode in a town whose episode has ended, and the
        other towns drive on (their traffic's state carries over into the new batch)."""
        town = TownEnv({**self._base_config, **plain_config(variation)})
        if town.camera.shape != self.towns[k].camera.shape:
            raise ValueError(f"variation {dict(variation)} changes the camera size "
                             f"{self.towns[k].camera.shape} to {town.camera.shape}")
        self.towns[k] = town
        TrafficBatch([t.traffic for t in self.towns])
        for key, of in _CONDITIONS.items():
            self._conditions[key][k] = of(town)
        self._seeds[k] = seed
        if self._last:  # reset at the next reset call, whatever its mask
            self._last[k] = None  # type: ignore[call-overload]


def make_town_env(config: Mapping[str, Any] | None = None, num_envs: int = 1,
                  device: str = "cpu", variations: Sequence[Mapping[str, Any]] | None = None,
                  **config_items: Any) -> TownBatchEnv:
    """A ``TownBatchEnv``; ``config_items`` are config keys given one by one."""
    config = {**plain_config(config or {}), **plain_config(config_items)}
    return TownBatchEnv(config, num_envs, device, variations)


def is_town(env_cfg: Mapping[str, Any] | None) -> bool:
    """Whether an env config (``conf/env/*``; None for a recipe without one) builds
    TownBench towns: the RL stage and the config checks take the town paths on it."""
    base = (env_cfg or {}).get("base_env") or {}
    return str(base.get("_target_", "")).endswith(("make_town_env", "TownBatchEnv"))


def make_env(base_env: EnvBase, transforms: Mapping[str, Transform | None] | None = None
             ) -> TransformedEnv:
    """``base_env`` with ``transforms`` applied in order.

    The transforms come as a name -> transform mapping so a Hydra override can address one
    by name (``env.transforms.reward.scale=10``) or drop it (``~env.transforms.crop``);
    a ``None`` value is left out.
    """
    chosen = [t for t in (transforms or {}).values() if t is not None]
    return TransformedEnv(base_env, Compose(*chosen))


def plain_config(value: Any) -> Any:
    """Hydra hands over OmegaConf containers; the env wants plain dicts and lists."""
    if isinstance(value, Mapping):
        return {k: plain_config(v) for k, v in value.items()}
    if isinstance(value, Sequence) and not isinstance(value, str):
        return [plain_config(v) for v in value]
    return value
