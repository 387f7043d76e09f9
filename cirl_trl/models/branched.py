"""The actor of CIRL: the branched conditional imitation network of CIL (Codevilla et al. 2018).

An image encoder (conv layers, then FC layers) and a speed encoder (FC layers) feed a joint
FC layer; four command branches, one per command (0 Follow, 1 Straight, 2 TurnLeft,
3 TurnRight), each predict steer, throttle and brake. The gating function G(c) of the paper
selects the branch of the sample's command, so the imitation loss of a sample trains only
its own branch (and the shared encoders). A speed-prediction head on the image features
alone is the auxiliary output of CIL.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from numbers import Integral, Real
from typing import Any

import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn

from cirl_trl.envs.commands import NUM_COMMANDS

ACTION_DIM = 3
"""steer in [-1, 1] (positive turns right), throttle in [0, 1], brake in [0, 1]."""
INITIAL_BRAKE_BIAS = -3.0
"""Default initial bias of a fresh actor's brake output: sigmoid(-3) = 0.05, near the
demonstrations' mean brake (0.025). At sigmoid(0) = 0.5 a fresh actor brakes 4 m/s^2
against its throttle's 2 m/s^2: the RL baseline's car never moved, and a short imitation
run (CIL weights the brake's loss 0.05) still braked 0.29 after 300 steps and stood."""
INIT_ONLY_KEYS = ("initial_brake_bias",)
"""``BranchedActorNet.config`` entries that set a fresh net's weights, not its architecture:
a checkpoint written without them, or with other values, loads into any config."""


def _is_int(value: Any) -> bool:
    return isinstance(value, Integral) and not isinstance(value, bool)


def _positive_ints(name: str, values: Any, length: int | None = None) -> tuple[int, ...]:
    """``values`` (one int or a sequence of ints) as a tuple of positive ints, or ValueError."""
    items = [values] if _is_int(values) else values
    if isinstance(items, Sequence) and not isinstance(items, str):
        items = list(items)
        if all(_is_int(v) and v > 0 for v in items) and length in (None, len(items)):
            return tuple(int(v) for v in items)
    shape = "positive ints" if length is None else f"{length} positive ints"
    raise ValueError(f"{name} must be {shape}, got {values!r}")


def _dropout(name: str, p: Any) -> float:
    if not isinstance(p, Real) or isinstance(p, bool) or not 0.0 <= p < 1.0:
        raise ValueError(f"{name} must be a probability in [0, 1), got {p!r}")
    return float(p)


def _conv_output_hw(image_shape: tuple[int, int, int],
                    conv: tuple[tuple[int, int, int], ...]) -> tuple[int, int]:
    """(H, W) after the valid-padded conv stack, or ValueError naming the first empty layer."""
    h, w = image_shape[1:]
    for layer, (_, kernel, stride) in enumerate(conv, start=1):
        h, w = (h - kernel) // stride + 1, (w - kernel) // stride + 1
        if h < 1 or w < 1:
            smallest = 1
            for _, k, s in reversed(conv):
                smallest = (smallest - 1) * s + k
            raise ValueError(
                f"image_shape {image_shape} is too small for the conv stack: layer {layer} "
                f"would output {max(h, 0)} x {max(w, 0)}; the smallest input it takes is "
                f"H x W = {smallest} x {smallest}")
    return h, w


def _mlp(in_features: int, widths: Sequence[int], dropout: float,
         out_features: int | None = None) -> nn.Sequential:
    """Linear -> ReLU -> Dropout for each hidden width, then a plain Linear to ``out_features``.

    With no widths and no ``out_features`` it is the identity; the one builder of every FC part.
    """
    layers: list[nn.Module] = []
    for width in widths:
        layers += [nn.Linear(in_features, width), nn.ReLU(inplace=True)]
        if dropout > 0:
            layers.append(nn.Dropout(dropout))
        in_features = width
    if out_features is not None:
        layers.append(nn.Linear(in_features, out_features))
    return nn.Sequential(*layers)


def _flat_per_sample(name: str, value: torch.Tensor, lead: torch.Size) -> torch.Tensor:
    """One value per image, given as ``lead`` or ``lead + (1,)``, flattened to (N,)."""
    if value.shape not in (lead, (*lead, 1)):
        raise ValueError(f"{name} has shape {tuple(value.shape)}; for images of batch shape "
                         f"{tuple(lead)} it must be {tuple(lead)} or {(*lead, 1)}")
    return value.reshape(-1)


class BranchedActorNet(nn.Module):
    """The controllable imitation network F(I, G(c), s) of CIRL, the actor of its DDPG stage.

    Args:
        image_shape: (C, H, W) of the input image.
        conv: one [out_channels, kernel, stride] per conv layer (valid padding, as CIL); each
            conv is followed by batch norm (if ``batch_norm``), ReLU and dropout.
        image_fc: widths of the FC layers on the flattened conv features.
        speed_fc: widths of the FC layers of the speed encoder.
        joint_fc: width(s) of the joint FC layer(s) on the image and speed features.
        branch_fc: hidden widths of each command branch; a 3-output layer (steer, throttle,
            brake) ends each branch.
        speed_head_fc: hidden widths of the speed-prediction head; a 1-output layer ends it.
        conv_dropout: dropout probability after each conv layer (CIL: 0.2).
        fc_dropout: dropout probability after each hidden FC layer (CIL: 0.5).
        batch_norm: batch norm after each conv layer.
        speed_scale_kmh: [km/h] the speed input is divided by it, the speed prediction
            multiplied (CIL: 25 m/s = 90 km/h).
        initial_brake_bias: the bias a fresh branch's brake output starts at, before the
            sigmoid (0 is PyTorch's plain initialisation; see ``INITIAL_BRAKE_BIAS``).

    Attributes:
        feature_dim: size of the joint features returned by ``features``.
        config: the constructor arguments as plain Python values, for ``build_actor``.
    """

    def __init__(self, *, image_shape: Sequence[int], conv: Sequence[Sequence[int]],
                 image_fc: Sequence[int], speed_fc: Sequence[int], joint_fc: int | Sequence[int],
                 branch_fc: Sequence[int], speed_head_fc: Sequence[int],
                 conv_dropout: float = 0.2, fc_dropout: float = 0.5, batch_norm: bool = True,
                 speed_scale_kmh: float = 90.0,
                 initial_brake_bias: float = INITIAL_BRAKE_BIAS) -> None:
        super().__init__()
        self.image_shape = _positive_ints("image_shape", image_shape, length=3)
        if not isinstance(conv, Sequence) or isinstance(conv, str):
            raise ValueError(f"conv must be a list of [out_channels, kernel, stride], got {conv!r}")
        conv_layers = tuple(_positive_ints(f"conv[{i}] ([out_channels, kernel, stride])", c, 3)
                            for i, c in enumerate(conv))
        widths = {name: _positive_ints(name, value)
                  for name, value in (("image_fc", image_fc), ("speed_fc", speed_fc),
                                      ("joint_fc", joint_fc), ("branch_fc", branch_fc),
                                      ("speed_head_fc", speed_head_fc))}
        conv_dropout = _dropout("conv_dropout", conv_dropout)
        fc_dropout = _dropout("fc_dropout", fc_dropout)
        if not isinstance(batch_norm, bool):
            raise ValueError(f"batch_norm must be true or false, got {batch_norm!r}")
        if (not isinstance(speed_scale_kmh, Real) or isinstance(speed_scale_kmh, bool)
                or not math.isfinite(speed_scale_kmh) or speed_scale_kmh <= 0):
            raise ValueError(f"speed_scale_kmh must be a positive number of km/h, "
                             f"got {speed_scale_kmh!r}")
        self.speed_scale_kmh = float(speed_scale_kmh)
        if (not isinstance(initial_brake_bias, Real) or isinstance(initial_brake_bias, bool)
                or not math.isfinite(initial_brake_bias)):
            raise ValueError(f"initial_brake_bias must be a finite number, "
                             f"got {initial_brake_bias!r}")
        self.config: dict[str, Any] = {
            "image_shape": list(self.image_shape), "conv": [list(c) for c in conv_layers],
            **{name: list(w) for name, w in widths.items()}, "conv_dropout": conv_dropout,
            "fc_dropout": fc_dropout, "batch_norm": batch_norm,
            "speed_scale_kmh": self.speed_scale_kmh,
            "initial_brake_bias": float(initial_brake_bias)}

        out_h, out_w = _conv_output_hw(self.image_shape, conv_layers)
        blocks: list[nn.Module] = []
        channels = self.image_shape[0]
        for out_channels, kernel, stride in conv_layers:
            # batch norm has its own shift, so the conv's bias would be redundant
            blocks.append(nn.Conv2d(channels, out_channels, kernel, stride, bias=not batch_norm))
            if batch_norm:
                blocks.append(nn.BatchNorm2d(out_channels))
            blocks.append(nn.ReLU(inplace=True))
            if conv_dropout > 0:
                blocks.append(nn.Dropout(conv_dropout))
            channels = out_channels
        self.image_conv = nn.Sequential(*blocks, nn.Flatten())

        def out_dim(in_features: int, name: str) -> int:
            return widths[name][-1] if widths[name] else in_features

        conv_features = channels * out_h * out_w
        self.image_fc = _mlp(conv_features, widths["image_fc"], fc_dropout)
        image_dim = out_dim(conv_features, "image_fc")
        self.speed_fc = _mlp(1, widths["speed_fc"], fc_dropout)
        joint_in = image_dim + out_dim(1, "speed_fc")
        self.joint_fc = _mlp(joint_in, widths["joint_fc"], fc_dropout)
        self.feature_dim = out_dim(joint_in, "joint_fc")
        self.branches = CommandBranches(
            _mlp(self.feature_dim, widths["branch_fc"], fc_dropout, out_features=ACTION_DIM)
            for _ in range(NUM_COMMANDS))
        with torch.no_grad():
            for branch in self.branches:
                branch[-1].bias[2] = initial_brake_bias
        self.speed_head = _mlp(image_dim, widths["speed_head_fc"], fc_dropout, out_features=1)

    def _trunk(self, image: torch.Tensor, speed: torch.Tensor
               ) -> tuple[torch.Size, torch.Tensor, torch.Tensor]:
        """(leading batch shape, image features, joint features), the last two flat (N, ...)."""
        if image.dim() < 3 or tuple(image.shape[-3:]) != self.image_shape:
            raise ValueError(f"image has shape {tuple(image.shape)}; the net takes "
                             f"(..., {', '.join(map(str, self.image_shape))})")
        lead = image.shape[:-3]
        # centred on 0: without batch norm the first conv would see all-positive pixels
        image_features = self.image_fc(self.image_conv(image.reshape(-1, *self.image_shape) - 0.5))
        speed = _flat_per_sample("speed", speed, lead).to(image.dtype)
        speed_features = self.speed_fc(speed.unsqueeze(-1) / self.speed_scale_kmh)
        joint = self.joint_fc(torch.cat([image_features, speed_features], dim=-1))
        return lead, image_features, joint

    def features(self, image: torch.Tensor, speed: torch.Tensor) -> torch.Tensor:
        """The joint features of image and speed, before the command branches: (..., feature_dim).

        Args:
            image: (..., C, H, W) float in [0, 1].
            speed: (..., 1) or (...) [km/h].
        """
        lead, _, joint = self._trunk(image, speed)
        return joint.reshape(*lead, self.feature_dim)

    def encode(self, image: torch.Tensor, speed: torch.Tensor
               ) -> tuple[torch.Tensor, torch.Tensor]:
        """The joint features (..., feature_dim) and the predicted speed (..., 1) [km/h]."""
        lead, image_features, joint = self._trunk(image, speed)
        return joint.reshape(*lead, self.feature_dim), self._speed(image_features, lead)

    def _speed(self, image_features: torch.Tensor, lead: torch.Size) -> torch.Tensor:
        return (self.speed_head(image_features) * self.speed_scale_kmh).reshape(*lead, 1)

    def forward(self, image: torch.Tensor, speed: torch.Tensor, command: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """The action of the command's branch, and the predicted speed.

        Args:
            image: (..., C, H, W) float in [0, 1].
            speed: (..., 1) or (...) [km/h].
            command: (...) or (..., 1) int64, 0 Follow, 1 Straight, 2 TurnLeft, 3 TurnRight.

        Returns:
            action: (..., 3) steer in [-1, 1], throttle in [0, 1], brake in [0, 1].
            predicted_speed_kmh: (..., 1) [km/h], from the image features only.
        """
        # the branches before the speed head: in training mode their dropout masks are
        # drawn in this order
        lead, image_features, joint = self._trunk(image, speed)
        action = self.branches(joint, _flat_per_sample("command", command, lead))
        return action.reshape(*lead, ACTION_DIM), self._speed(image_features, lead)


class CommandBranches(nn.ModuleList):
    """The four command branches and the gating function G(c) that picks one per sample.

    The actor head of the RL stage on its own: with a frozen encoder, the DDPG actor is
    these branches on the features the env pipeline computed.
    """

    def forward(self, features: torch.Tensor, command: torch.Tensor) -> torch.Tensor:
        """The action of each sample's command branch.

        Args:
            features: (..., feature_dim) joint features of image and speed.
            command: (...) or (..., 1) int64, 0 Follow, 1 Straight, 2 TurnLeft, 3 TurnRight.

        Returns:
            (..., 3) steer in [-1, 1], throttle in [0, 1], brake in [0, 1].
        """
        lead = features.shape[:-1]
        features = features.reshape(-1, features.shape[-1])
        command = _flat_per_sample("command", command, lead).long()
        if command.numel() and not 0 <= int(command.min()) <= int(command.max()) < len(self):
            raise ValueError(f"commands {sorted(set(command.tolist()))}: each must be one of "
                             f"0..{len(self) - 1} (Follow, Straight, TurnLeft, TurnRight)")
        # G: each branch runs on its own command's samples only (a quarter of the work of
        # every branch on every sample), so no other branch gets gradient from a sample
        order = torch.argsort(command, stable=True)
        counts = torch.bincount(command, minlength=len(self)).tolist()
        parts = features.index_select(0, order).split(counts)
        raw = torch.cat([branch(part) for branch, part in zip(self, parts, strict=True)])
        raw = raw.new_empty(raw.shape).index_copy(0, order, raw)  # back in the samples' order
        action = torch.cat([raw[:, :1].tanh(), raw[:, 1:].sigmoid()], dim=-1)
        return action.reshape(*lead, ACTION_DIM)


class FeatureEncoder(nn.Module):
    """The image and speed encoders of a branched network alone: (image, speed) -> features.

    The critic's encoder when the RL stage fine-tunes everything (``rl.encoder=finetune``).
    """

    def __init__(self, net: BranchedActorNet) -> None:
        super().__init__()
        self.net = net
        self.feature_dim = net.feature_dim

    def forward(self, image: torch.Tensor, speed: torch.Tensor) -> torch.Tensor:
        return self.net.features(image, speed)


def make_actor(net: BranchedActorNet,
               in_keys: Sequence[NestedKey] = ("image", "speed", "command"),
               out_keys: Sequence[NestedKey] = ("action", "speed_pred")) -> TensorDictModule:
    """The net as a torchrl actor: reads image, speed and command, writes action and speed.

    Args:
        net: the branched actor network.
        in_keys: the keys of the image, the speed [km/h] and the integer command.
        out_keys: where the action (steer, throttle, brake) and the predicted speed [km/h]
            are written.
    """
    if len(in_keys) != 3 or len(out_keys) != 2:
        raise ValueError(f"in_keys must name (image, speed, command) and out_keys "
                         f"(action, predicted speed), got {list(in_keys)} and {list(out_keys)}")
    return TensorDictModule(net, in_keys=list(in_keys), out_keys=list(out_keys))


def build_actor(model_cfg: Mapping[str, Any]) -> BranchedActorNet:
    """A ``BranchedActorNet`` from a dict or DictConfig of its constructor arguments.

    A hydra ``_target_`` key is ignored, so ``conf/model/*.yaml`` and ``net.config`` both work.
    """
    return BranchedActorNet(**{k: v for k, v in model_cfg.items() if k != "_target_"})
