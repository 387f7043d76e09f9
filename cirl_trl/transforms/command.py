"""One-hot encoding of the planner's command, next to the integer command.

The critic of CIRL takes the command as an input feature, so it needs a float one-hot
vector; the actor's gating function selects its branch with the integer command, so
that entry is kept untouched.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, Composite
from torchrl.envs.transforms import Transform

from cirl_trl.envs.commands import NUM_COMMANDS


class CommandOneHot(Transform):
    """Writes ``out_key`` = one-hot(``in_key``) as float32 of shape ``B + (NUM_COMMANDS,)``.

    Args:
        in_key: the integer command (0 Follow, 1 Straight, 2 TurnLeft, 3 TurnRight).
        out_key: where the one-hot command is written.

    The transform runs on every reset and step observation, and offline through
    ``forward`` (e.g. inside a replay buffer). It has no inverse: the integer command
    stays in the tensordict, so nothing has to be mapped back before ``env.step``.
    """

    def __init__(self, in_key: NestedKey = "command", out_key: NestedKey = "command_onehot"):
        super().__init__(in_keys=[in_key], out_keys=[out_key])

    def _apply_transform(self, command: torch.Tensor) -> torch.Tensor:
        # one_hot rejects commands outside 0..NUM_COMMANDS-1 instead of mis-encoding them.
        return torch.nn.functional.one_hot(command.long(), NUM_COMMANDS).to(torch.float32)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        # Transform._reset is a no-op by default: the first observation needs encoding too.
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for in_key, out_key in zip(self.in_keys, self.out_keys, strict=True):
            command_spec = observation_spec[in_key]
            observation_spec[out_key] = Bounded(
                low=0.0,
                high=1.0,
                shape=(*command_spec.shape, NUM_COMMANDS),
                dtype=torch.float32,
                device=command_spec.device,
            )
        return observation_spec
