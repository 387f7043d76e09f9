"""A tiny deterministic torchrl env with the town env's keys, for transform tests.

It stands in for the town env (not finished yet): same observation, measurement and
action entries, with measurements that are simple functions of the action so that
tests can steer them into every reward case.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from cirl_trl.envs.commands import NUM_COMMANDS

MAX_SPEED_KMH = 50.0
"""Speed at full throttle and no brake; above every cap of the speed reward."""
STEP_S = 0.1
"""Simulated time per step (10 fps, as in the paper)."""


class TinyDrivingEnv(EnvBase):
    """Measurements after an action (steer, throttle, brake):

    - speed = 50 km/h * throttle * (1 - brake);
    - offroad_fraction = max(steer, 0) (steering right drifts onto the sidewalk),
      opposite_lane_fraction = max(-steer, 0);
    - collision_static when brake > 0.5, collision_vehicle when brake > 0.8,
      collision_pedestrian when throttle > 0.9;
    - command = (step index + batch index) % 4, so a short rollout sees every command.

    The env's own reward is route progress in metres, which ``CIRLReward`` replaces.

    Args:
        batch_size: the env's batch shape B.
        measurement_shape: ``(1,)`` or ``()``, the trailing shape of the measurement
            entries, as the info reader of a gym env may produce either.
    """

    def __init__(self, batch_size: Sequence[int] = (), measurement_shape: Sequence[int] = (1,)):
        super().__init__(batch_size=torch.Size(batch_size))
        batch = self.batch_size
        measurement = (*batch, *measurement_shape)
        self.observation_spec = Composite(
            image=Bounded(0, 255, shape=(*batch, 3, 8, 8), dtype=torch.uint8),
            speed=Bounded(0.0, MAX_SPEED_KMH, shape=(*batch, 1), dtype=torch.float32),
            command=Categorical(NUM_COMMANDS, shape=batch, dtype=torch.int64),
            offroad_fraction=Bounded(0.0, 1.0, shape=measurement, dtype=torch.float32),
            opposite_lane_fraction=Bounded(0.0, 1.0, shape=measurement, dtype=torch.float32),
            collision_vehicle=Categorical(2, shape=measurement, dtype=torch.bool),
            collision_pedestrian=Categorical(2, shape=measurement, dtype=torch.bool),
            collision_static=Categorical(2, shape=measurement, dtype=torch.bool),
            shape=batch,
        )
        self.action_spec = Bounded(
            low=torch.tensor([-1.0, 0.0, 0.0]).expand(*batch, 3),
            high=torch.ones(*batch, 3),
            shape=(*batch, 3),
            dtype=torch.float32,
        )
        self.reward_spec = Unbounded(shape=(*batch, 1), dtype=torch.float32)
        self.measurement_shape = tuple(measurement_shape)
        self.step_index = 0

    def _command(self) -> torch.Tensor:
        offsets = torch.arange(self.batch_size.numel()).reshape(self.batch_size)
        return (self.step_index + offsets) % NUM_COMMANDS

    def _observation(self, action: torch.Tensor) -> TensorDict:
        steer, throttle, brake = action.unbind(-1)
        speed = MAX_SPEED_KMH * throttle * (1 - brake)
        measurement = (*self.batch_size, *self.measurement_shape)
        done = torch.zeros((*self.batch_size, 1), dtype=torch.bool)
        return TensorDict(
            {
                "image": torch.full(
                    (*self.batch_size, 3, 8, 8), self.step_index, dtype=torch.uint8
                ),
                "speed": speed.unsqueeze(-1),
                "command": self._command(),
                "offroad_fraction": steer.clamp(min=0).reshape(measurement),
                "opposite_lane_fraction": (-steer).clamp(min=0).reshape(measurement),
                "collision_vehicle": (brake > 0.8).reshape(measurement),
                "collision_pedestrian": (throttle > 0.9).reshape(measurement),
                "collision_static": (brake > 0.5).reshape(measurement),
                "done": done,
                "terminated": done.clone(),
            },
            batch_size=self.batch_size,
        )

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        self.step_index = 0
        # Standing still, straight wheels, no contact.
        return self._observation(torch.zeros((*self.batch_size, 3)))

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self.step_index += 1
        next_tensordict = self._observation(tensordict.get("action"))
        progress_m = next_tensordict.get("speed") / 3.6 * STEP_S
        next_tensordict.set("reward", progress_m)
        return next_tensordict

    def _set_seed(self, seed: int | None) -> None:
        """Deterministic env: nothing to seed."""
