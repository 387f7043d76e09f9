"""The actor and critic of CIRL's DDPG stage, and the MLP pair for gymnasium envs.

Town envs: the actor is the branched imitation network. ``init="il"`` loads the imitation
checkpoint (so before any update the DDPG actor and the imitation actor act alike),
``init="scratch"`` draws fresh weights (the RL baseline). The critic of the paper's figure
takes the observation (image features with the speed, and the command) and the action and
returns Q. With ``encoder="frozen"`` the image and speed encoders stay as initialised and
run inside the env pipeline (``FrozenEncoder``): the actor is the four command branches on
the features and the critic an MLP on features, one-hot command and action. With
``encoder="finetune"`` the actor is the whole network and the critic has its own copy of
the encoder, as in the paper.

Both run in eval mode throughout: DDPG's deterministic policy gradient wants a deterministic
actor, so dropout is off and batch norm keeps the imitation statistics.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn
from torchrl.data import Composite, TensorSpec
from torchrl.modules import MLP, TanhModule, ValueOperator

from cirl_trl.envs.commands import NUM_COMMANDS
from cirl_trl.models import ACTION_DIM, BranchedActorNet, FeatureEncoder, build_actor, make_actor
from cirl_trl.models.checkpoint import load_actor
from cirl_trl.reinforcement.encoder import FrozenEncoder

INITS = ("il", "scratch")
ENCODER_MODES = ("frozen", "finetune")


@dataclass
class DDPGNetworks:
    """What the DDPG stage trains, and what the env pipeline needs to feed it.

    Attributes:
        actor: the deterministic policy, writes ``action``.
        critic: writes ``state_action_value`` from the observation and ``action``.
        encoder: the frozen encoder transform for the env pipeline, or None.
        net: the branched network whose command branches the actor trains (towns only):
            after training it is the whole CIRL policy, savable as an imitation checkpoint.
    """

    actor: TensorDictModuleBase
    critic: TensorDictModuleBase
    encoder: FrozenEncoder | None = None
    net: BranchedActorNet | None = None


def _critic_mlp(in_features: int, cells: Sequence[int]) -> MLP:
    return MLP(in_features=in_features, out_features=1, num_cells=list(cells),
               activation_class=nn.ReLU)


def town_networks(model_config: Mapping[str, Any], init: str, encoder: str,
                  critic_cells: Sequence[int], il_checkpoint: str | Path | None = None
                  ) -> DDPGNetworks:
    """CIRL's actor and critic for the town env (``model=cil_small`` or ``cil_paper``).

    Raises:
        ValueError: an unknown ``init`` or ``encoder``, or ``init="il"`` without a checkpoint.
        CheckpointError: a missing checkpoint or one of another architecture.
    """
    if init not in INITS:
        raise ValueError(f"init={init!r}: choose one of {list(INITS)}")
    if encoder not in ENCODER_MODES:
        raise ValueError(f"rl.encoder={encoder!r}: choose one of {list(ENCODER_MODES)}")
    if init == "il":
        if not il_checkpoint:
            raise ValueError("init=il needs il_checkpoint=PATH (an imitation checkpoint, e.g. "
                             "runs/train_il/<run>/checkpoints/best.pt); init=scratch needs none")
        net, _ = load_actor(il_checkpoint, model_config)
    else:
        net = build_actor(model_config)  # its brake starts released (INITIAL_BRAKE_BIAS)
    net.eval()
    critic_in = net.feature_dim + NUM_COMMANDS + ACTION_DIM
    if encoder == "frozen":
        frozen = FrozenEncoder(net.config, net.state_dict())
        actor = TensorDictModule(net.branches, in_keys=["features", "command"],
                                 out_keys=["action"])
        critic = ValueOperator(_critic_mlp(critic_in, critic_cells),
                               in_keys=["features", "command_onehot", "action"])
        return DDPGNetworks(actor, critic, frozen, net)
    critic_encoder = FeatureEncoder(copy.deepcopy(net))
    critic = TensorDictSequential(
        TensorDictModule(critic_encoder, in_keys=["image", "speed"], out_keys=["critic_features"]),
        ValueOperator(_critic_mlp(critic_in, critic_cells),
                      in_keys=["critic_features", "command_onehot", "action"]))
    return DDPGNetworks(make_actor(net), critic, None, net)


def mlp_networks(model_config: Mapping[str, Any], observation_spec: Composite,
                 action_spec: TensorSpec, critic_cells: Sequence[int]) -> DDPGNetworks:
    """An MLP actor (tanh-squashed into the action bounds) and MLP critic, for gym envs."""
    if "observation" not in observation_spec:
        raise ValueError(f"model=mlp reads one flat 'observation' entry; this env observes "
                         f"{sorted(map(str, observation_spec.keys()))}")
    obs_dim = observation_spec["observation"].shape[-1]
    act_dim = action_spec.shape[-1]
    cells = list(model_config.get("num_cells", [256, 256]))
    actor = TensorDictSequential(
        TensorDictModule(MLP(in_features=obs_dim, out_features=act_dim, num_cells=cells,
                             activation_class=nn.ReLU),
                         in_keys=["observation"], out_keys=["action_param"]),
        TanhModule(in_keys=["action_param"], out_keys=["action"], spec=action_spec.clone()))
    critic = ValueOperator(_critic_mlp(obs_dim + act_dim, critic_cells),
                           in_keys=["observation", "action"])
    return DDPGNetworks(actor, critic)


def check_continuous(action_spec: TensorSpec) -> None:
    """DDPG needs a continuous action space: a float spec, bounded or not."""
    if not action_spec.dtype.is_floating_point or action_spec.domain != "continuous":
        raise ValueError(f"DDPG needs a continuous action space; this env's action spec is "
                         f"{type(action_spec).__name__} of dtype {action_spec.dtype}")

