"""The imitation encoder inside the env pipeline: the RL stage's frozen-encoder mode.

With ``rl.encoder=frozen`` the image and speed encoders of the imitation network are not
trained by DDPG, so they run once per frame where the frame is made (in the env worker
processes, on every core) and the replay buffer stores their features instead of images:
a 256-float vector per frame instead of a 64 x 96 x 3 image, so buffers stay small and an
update costs only the command branches and the critic head.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from cirl_trl.models import build_actor


class FrozenEncoder(Transform):
    """Writes ``out_key``, the branched network's joint features of image and speed, and
    ``speed_pred_key``, its speed head's prediction.

    Args:
        model_config: the ``BranchedActorNet`` config (``net.config``).
        state_dict: its weights (an imitation checkpoint's, or a fresh init for RL from
            scratch); the command branches are ignored.
        image_key, speed_key: the preprocessed image (C x H x W float) and the speed [km/h].
        out_key: where the (feature_dim,) float32 features go.
        speed_pred_key: where the speed head's (1,) prediction [km/h] goes (what CIL's agent
            rules read, ``models/control.py``).

    The network runs in eval mode (batch norm with its imitation statistics) without
    gradients; the transform is rebuilt from plain tensors, so it pickles into workers.
    """

    def __init__(self, model_config: Mapping[str, Any], state_dict: Mapping[str, torch.Tensor],
                 image_key: NestedKey = "image", speed_key: NestedKey = "speed",
                 out_key: NestedKey = "features",
                 speed_pred_key: NestedKey = "speed_pred") -> None:
        super().__init__(in_keys=[image_key, speed_key], out_keys=[out_key, speed_pred_key])
        self.net = build_actor(model_config)
        self.net.load_state_dict(state_dict)
        self.net.eval().requires_grad_(False)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        image_key, speed_key = self.in_keys
        with torch.no_grad():
            features, speed_pred = self.net.encode(next_tensordict.get(image_key),
                                                   next_tensordict.get(speed_key))
        next_tensordict.set(self.out_keys[0], features)
        next_tensordict.set(self.out_keys[1], speed_pred)
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Encodes stored frames offline (the demonstrations of demo replay)."""
        return self._call(tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
               ) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        speed_spec = observation_spec[self.in_keys[1]]
        for key, size in zip(self.out_keys, (self.net.feature_dim, 1), strict=True):
            observation_spec[key] = Unbounded(shape=(*observation_spec.shape, size),
                                              dtype=torch.float32, device=speed_spec.device)
        return observation_spec
