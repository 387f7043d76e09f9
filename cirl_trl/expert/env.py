"""The town env with the privileged autopilot riding along: its action is observed.

Collection needs the expert's action for the state the car is actually in, also while a
perturbation pushes the car off its line (the recorded action is then the expert's
correction). Computing it inside the env, beside the simulation, keeps the privileged
state out of the policy and lets torchrl's multi-process collectors drive the towns.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torchrl.data import Bounded

from cirl_trl.envs.torchrl_env import TownBatchEnv, plain_config
from cirl_trl.expert.autopilot import Autopilot

DRAWS = 5


class ExpertTownEnv(TownBatchEnv):
    """``TownBatchEnv`` with an ``expert_action`` entry (steer, throttle, brake).

    It also observes ``expert_draws``: ``DRAWS`` uniform [0, 1) numbers per env and step,
    which the noise injection uses (three for the steer, two for the stops), so collection
    is reproducible from the env seeds even when the policy runs in several processes.
    They come from a generator of their own, seeded with the env: drawn from the town's,
    they would move its traffic, and the autopilot would be scored on other episodes than
    a learned policy (``TownBatchEnv``) with the same seeds.
    """

    def __init__(self, config: Mapping[str, Any] | None = None, num_envs: int = 1,
                 device: str | torch.device = "cpu",
                 variations: Sequence[Mapping[str, Any]] | None = None,
                 autopilot: Mapping[str, Any] | None = None) -> None:
        super().__init__(config, num_envs, device, variations)
        self._autopilot_config = plain_config(autopilot or {})
        self.autopilots = [Autopilot(town, **self._autopilot_config) for town in self.towns]
        self.observation_spec["expert_action"] = self.action_spec.clone()
        self.observation_spec["expert_draws"] = Bounded(0.0, 1.0, (num_envs, DRAWS), device=device)
        self._draw_rngs = [np.random.default_rng() for _ in self.towns]
        self._expert_actions = np.zeros((num_envs, self.action_spec.shape[-1]), dtype=np.float32)

    def seed_towns(self, seeds: Sequence[int | None]) -> None:
        super().seed_towns(seeds)
        self._draw_rngs = [_draw_rng(seed) for seed in seeds]

    def replace(self, k: int, variation: Mapping[str, Any], seed: int | None) -> None:
        super().replace(k, variation, seed)
        self.autopilots[k] = Autopilot(self.towns[k], **self._autopilot_config)
        self._draw_rngs[k] = _draw_rng(seed)

    def extra_observations(self, moved: Sequence[int]) -> dict[str, np.ndarray]:
        # a frozen town's car stands where its episode ended: its last action is kept
        for k in moved:
            self._expert_actions[k] = self.autopilots[k].act()
        return {
            "expert_action": self._expert_actions.copy(),
            "expert_draws": np.stack([r.random(DRAWS) for r in self._draw_rngs]).astype(
                np.float32),
        }


def _draw_rng(seed: int | None) -> np.random.Generator:
    """A town's generator of the noise draws: seeded with the town, apart from its own."""
    return np.random.default_rng(None if seed is None else (seed, DRAWS))
