"""CommandOneHot: the one-hot command for the critic, next to the integer branch gate."""

from __future__ import annotations

import pytest
import torch
from _tiny_env import TinyDrivingEnv
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from cirl_trl.envs.commands import NUM_COMMANDS, Command
from cirl_trl.transforms import CommandOneHot


@pytest.mark.parametrize("command", list(Command))
def test_each_command_gets_its_own_one_hot(command: Command) -> None:
    data = CommandOneHot()(TensorDict(command=torch.tensor(int(command))))
    expected = torch.zeros(NUM_COMMANDS)
    expected[int(command)] = 1.0
    assert torch.equal(data["command_onehot"], expected)
    assert data["command_onehot"].dtype == torch.float32
    assert data["command"] == int(command)  # the branch gate still needs the integer


def test_batched_commands_keep_their_batch_shape() -> None:
    commands = torch.tensor([[0, 1, 2], [3, 2, 1]])
    data = CommandOneHot()(TensorDict(command=commands, batch_size=(2, 3)))
    onehot = data["command_onehot"]
    assert onehot.shape == (2, 3, NUM_COMMANDS)
    assert torch.equal(onehot.argmax(-1), commands)
    assert torch.equal(onehot.sum(-1), torch.ones(2, 3))
    assert torch.equal(data["command"], commands)


def test_command_outside_the_four_commands_is_rejected() -> None:
    with pytest.raises(RuntimeError):
        CommandOneHot()(TensorDict(command=torch.tensor([NUM_COMMANDS])))


@pytest.mark.parametrize("batch_size", [(), (2,)])
def test_specs_match_rollout_on_reset_and_step(batch_size: tuple[int, ...]) -> None:
    env = TransformedEnv(TinyDrivingEnv(batch_size), CommandOneHot())
    check_env_specs(env)
    spec = env.observation_spec["command_onehot"]
    assert isinstance(spec, Bounded)
    assert spec.shape == (*batch_size, NUM_COMMANDS)
    assert spec.dtype == torch.float32

    rollout = env.rollout(5)
    for data in (rollout, rollout["next"]):  # reset observation and step observations
        assert torch.equal(data["command_onehot"].argmax(-1), data["command"])
    assert env.reset()["command_onehot"].shape == (*batch_size, NUM_COMMANDS)


def test_keys_are_configurable() -> None:
    env = TransformedEnv(
        TinyDrivingEnv((2,)), CommandOneHot(in_key="command", out_key=("critic", "command"))
    )
    check_env_specs(env)
    data = env.reset()
    assert torch.equal(data["critic", "command"].argmax(-1), data["command"])
