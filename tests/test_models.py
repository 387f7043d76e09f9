"""BranchedActorNet: the command branches of CIRL's actor, their gating, configs and checks."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf
from tensordict import TensorDict
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type

from cirl_trl.envs.commands import NUM_COMMANDS, Command
from cirl_trl.models import BranchedActorNet, build_actor, make_actor

CONF = Path(__file__).resolve().parents[1] / "conf" / "model"
TINY: dict[str, Any] = dict(image_shape=[3, 24, 32], conv=[[8, 3, 2], [16, 3, 2]], image_fc=[32],
                            speed_fc=[16], joint_fc=32, branch_fc=[16], speed_head_fc=[16])


def _tiny_net(**overrides: Any) -> BranchedActorNet:
    return BranchedActorNet(**{**TINY, **overrides})


def _inputs(net: BranchedActorNet, *lead: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Random image in [0, 1], speed in [0, 60) km/h and commands cycling through all four."""
    image = torch.rand(*lead, *net.image_shape)
    speed_kmh = torch.rand(*lead, 1) * 60
    command = (torch.arange(speed_kmh.numel()) % NUM_COMMANDS).reshape(lead)
    return image, speed_kmh, command


def _assert_action_ranges(action: torch.Tensor) -> None:
    assert action[..., 0].abs().le(1).all()  # steer
    assert action[..., 1:].ge(0).all() and action[..., 1:].le(1).all()  # throttle, brake


def _grads(module: nn.Module) -> list[torch.Tensor]:
    return [torch.zeros_like(p) if p.grad is None else p.grad for p in module.parameters()]


def _all_zero(module: nn.Module) -> bool:
    return all(not g.any() for g in _grads(module))


@pytest.mark.parametrize("name", ["cil_small", "cil_paper"])
def test_configs_give_actions_in_range(name: str) -> None:
    net = instantiate(OmegaConf.load(CONF / f"{name}.yaml"))
    assert isinstance(net, BranchedActorNet)
    image, speed_kmh, command = _inputs(net, 4)
    for mode in (net.train, net.eval):
        mode()
        action, predicted_speed_kmh = net(image, speed_kmh, command)
        assert action.shape == (4, 3) and predicted_speed_kmh.shape == (4, 1)
        _assert_action_ranges(action)
    assert net.features(image, speed_kmh).shape == (4, net.feature_dim)


def test_cil_paper_is_the_cil_network() -> None:
    net = instantiate(OmegaConf.load(CONF / "cil_paper.yaml"))
    convs = [m for m in net.image_conv if isinstance(m, nn.Conv2d)]
    assert [(c.out_channels, c.kernel_size[0], c.stride[0]) for c in convs] == [
        (32, 5, 2), (32, 3, 1), (64, 3, 2), (64, 3, 1), (128, 3, 2), (128, 3, 1), (256, 3, 1),
        (256, 3, 1)]
    assert all(c.padding == (0, 0) for c in convs)
    assert sum(isinstance(m, nn.BatchNorm2d) for m in net.image_conv) == 8
    assert {m.p for m in net.image_conv if isinstance(m, nn.Dropout)} == {0.2}
    assert {m.p for m in net.branches.modules() if isinstance(m, nn.Dropout)} == {0.5}
    assert net.feature_dim == 512 and len(net.branches) == NUM_COMMANDS


@pytest.mark.parametrize("command", list(Command))
def test_gating_trains_only_the_commands_branch(command: Command) -> None:
    torch.manual_seed(0)
    net = _tiny_net()
    image, speed_kmh, commands = _inputs(net, 8)  # two samples of each command
    action, _ = net(image, speed_kmh, commands)
    selected = commands == int(command)
    (action[selected] - torch.tensor([0.3, 0.5, 0.0])).square().sum().backward()
    for index, branch in enumerate(net.branches):
        assert _all_zero(branch) != (index == int(command))
    for shared in (net.image_conv, net.image_fc, net.speed_fc, net.joint_fc):
        assert not _all_zero(shared)
    assert _all_zero(net.speed_head)


def test_each_sample_gets_its_own_commands_branch() -> None:
    torch.manual_seed(0)
    net = _tiny_net().eval()
    features = torch.randn(9, net.feature_dim)
    command = torch.tensor([3, 0, 3, 1, 0, 0, 3, 1, 0])  # no TurnLeft: its branch gets no rows
    action = net.branches(features, command)
    for row, c in enumerate(command.tolist()):
        raw = net.branches[c](features[row:row + 1])[0]
        torch.testing.assert_close(action[row], torch.cat([raw[:1].tanh(), raw[1:].sigmoid()]))
    assert net.branches(features[:0], command[:0]).shape == (0, 3)


@pytest.mark.parametrize("bad", [4, -1])
def test_a_command_outside_the_four_raises(bad: int) -> None:
    net = _tiny_net()
    with pytest.raises(ValueError, match=re.escape(f"commands {sorted([0, bad])}: each must "
                                                   "be one of 0..3")):
        net.branches(torch.zeros(2, net.feature_dim), torch.tensor([0, bad]))


def test_speed_head_and_branches_learn_from_their_own_loss() -> None:
    torch.manual_seed(0)
    net = _tiny_net()
    image, speed_kmh, command = _inputs(net, 8)
    action, _ = net(image, speed_kmh, command)
    action.square().sum().backward()
    assert _all_zero(net.speed_head)

    net.zero_grad(set_to_none=True)
    _, predicted_speed_kmh = net(image, speed_kmh, command)
    (predicted_speed_kmh - speed_kmh).square().mean().backward()
    for untouched in (*net.branches, net.joint_fc, net.speed_fc):
        assert _all_zero(untouched)
    assert not _all_zero(net.speed_head) and not _all_zero(net.image_fc)


def test_speed_prediction_is_in_kmh() -> None:
    net = _tiny_net(speed_scale_kmh=40.0).eval()
    last = net.speed_head[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.fill_(0.5)
    _, predicted_speed_kmh = net(*_inputs(net, 3))
    assert torch.allclose(predicted_speed_kmh, torch.full((3, 1), 20.0))


def test_actor_module_reads_and_writes_its_keys() -> None:
    net = _tiny_net().eval()
    image, speed_kmh, command = _inputs(net, 5)
    data = TensorDict(image=image, speed=speed_kmh, command=command, batch_size=[5])
    actor = make_actor(net)
    assert actor.in_keys == ["image", "speed", "command"]
    assert actor.out_keys == ["action", "speed_pred"]
    for exploration in (ExplorationType.DETERMINISTIC, ExplorationType.RANDOM):
        with set_exploration_type(exploration), torch.no_grad():
            out = actor(data.clone())
        assert out["action"].shape == (5, 3) and out["speed_pred"].shape == (5, 1)
        _assert_action_ranges(out["action"])
        assert torch.equal(out["image"], image) and torch.equal(out["command"], command)
    expected, _ = net(image, speed_kmh, command)
    assert torch.equal(out["action"], expected)

    nested = make_actor(net, in_keys=(("obs", "image"), ("obs", "speed"), ("obs", "command")),
                        out_keys=("action", ("aux", "speed_kmh")))
    out = nested(TensorDict(obs=data.clone(), batch_size=[5]))
    assert out["aux", "speed_kmh"].shape == (5, 1) and "speed_pred" not in out
    with pytest.raises(ValueError, match="out_keys"):
        make_actor(net, out_keys=("action",))


def test_leading_time_and_batch_dims() -> None:
    net = _tiny_net().eval()
    image, speed_kmh, command = _inputs(net, 3, 2)  # (T, B, ...)
    action, predicted_speed_kmh = net(image, speed_kmh, command)
    assert action.shape == (3, 2, 3) and predicted_speed_kmh.shape == (3, 2, 1)
    flat_action, _ = net(image.flatten(0, 1), speed_kmh.flatten(0, 1), command.flatten())
    assert torch.allclose(action.flatten(0, 1), flat_action)
    column, _ = net(image, speed_kmh.squeeze(-1), command.unsqueeze(-1))  # (T, B), (T, B, 1)
    assert torch.equal(column, action)
    assert net.features(image, speed_kmh).shape == (3, 2, net.feature_dim)
    one, _ = net(image[0, 0], speed_kmh[0, 0], command[0, 0])  # a single, unbatched sample
    assert torch.allclose(one, action[0, 0])
    data = TensorDict(image=image, speed=speed_kmh, command=command, batch_size=[3, 2])
    assert torch.equal(make_actor(net)(data)["action"], action)


@pytest.mark.parametrize(("overrides", "message"), [
    (dict(image_shape=[3, 20, 20], conv=[[32, 5, 2], [32, 3, 1], [64, 3, 2], [64, 3, 1],
                                         [128, 3, 2], [128, 3, 1], [256, 3, 1], [256, 3, 1]]),
     "image_shape (3, 20, 20) is too small for the conv stack: layer 4 would output 0 x 0; "
     "the smallest input it takes is H x W = 77 x 77"),
    (dict(image_shape=[3, 64]), "image_shape must be 3 positive ints, got [3, 64]"),
    (dict(conv=[[8, 3, 2], [0, 3, 1]]), "conv[1] ([out_channels, kernel, stride]) must be "
                                        "3 positive ints, got [0, 3, 1]"),
    (dict(conv=[[8, 3]]), "got [8, 3]"),
    (dict(image_fc=[32, -1]), "image_fc must be positive ints, got [32, -1]"),
    (dict(joint_fc=0), "joint_fc must be positive ints, got 0"),
    (dict(branch_fc=[16.0]), "branch_fc must be positive ints, got [16.0]"),
    (dict(fc_dropout=1.0), "fc_dropout must be a probability in [0, 1), got 1.0"),
    (dict(conv_dropout=-0.1), "conv_dropout must be a probability in [0, 1), got -0.1"),
    (dict(speed_scale_kmh=0), "speed_scale_kmh must be a positive number of km/h, got 0"),
    (dict(initial_brake_bias=float("nan")), "initial_brake_bias must be a finite number, got nan"),
])
def test_bad_sizes_raise(overrides: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        _tiny_net(**overrides)


def test_inputs_of_the_wrong_shape_raise() -> None:
    net = _tiny_net()
    image, speed_kmh, command = _inputs(net, 4)
    with pytest.raises(ValueError, match=re.escape("(4, 3, 32, 24)")):
        net(image.transpose(-1, -2), speed_kmh, command)
    with pytest.raises(ValueError, match=re.escape("speed has shape (2, 1)")):
        net(image, speed_kmh[:2], command)
    with pytest.raises(ValueError, match=re.escape("command has shape (4, 2)")):
        net(image, speed_kmh, torch.zeros(4, 2, dtype=torch.int64))


def test_build_actor_state_dict_loads_into_a_twin() -> None:
    cfg = OmegaConf.load(CONF / "cil_small.yaml")
    torch.manual_seed(0)
    trained = build_actor(cfg)
    trained(*_inputs(trained, 8))  # a train-mode pass moves the batch norm running stats
    torch.manual_seed(1)
    twin = build_actor(OmegaConf.to_container(cfg))
    inputs = _inputs(trained, 4)
    trained.eval()
    twin.eval()
    assert not torch.equal(trained(*inputs)[0], twin(*inputs)[0])
    twin.load_state_dict(trained.state_dict())
    for got, expected in zip(twin(*inputs), trained(*inputs), strict=True):
        assert torch.equal(got, expected)
    rebuilt = build_actor(trained.config)  # what a checkpoint records
    rebuilt.load_state_dict(trained.state_dict())
    assert rebuilt.config == trained.config


def test_eval_is_deterministic_and_train_is_not() -> None:
    torch.manual_seed(0)
    net = _tiny_net()
    inputs = _inputs(net, 6)
    net.eval()
    assert torch.equal(net(*inputs)[0], net(*inputs)[0])
    net.train()
    assert not torch.equal(net(*inputs)[0], net(*inputs)[0])  # dropout


def test_batch_norm_can_be_switched_off() -> None:
    net = _tiny_net(batch_norm=False, conv_dropout=0.0, fc_dropout=0.0)
    assert not any(isinstance(m, nn.BatchNorm2d) for m in net.modules())
    assert all(m.bias is not None for m in net.modules() if isinstance(m, nn.Conv2d))
    inputs = _inputs(net, 3)
    train_action, _ = net.train()(*inputs)
    eval_action, _ = net.eval()(*inputs)
    assert torch.equal(train_action, eval_action)  # nothing left that depends on the mode


def test_a_fresh_actor_starts_with_its_brake_released():
    # sigmoid(-3) = 0.05 plus what the random last layer adds: the throttle's 0.5 gets the
    # car moving, where a brake at sigmoid(0) = 0.5 held it (4 m/s^2 against 2)
    torch.manual_seed(0)
    net = _tiny_net().eval()
    with torch.no_grad():
        action, _ = net(*_inputs(net, 64))
    assert float(action[..., 2].max()) < 0.15
    assert float(action[..., 1].mean()) > 0.3


def test_the_initial_brake_bias_is_a_setting():
    net = _tiny_net(initial_brake_bias=0.0)
    assert all(float(branch[-1].bias[2]) == 0.0 for branch in net.branches)
    assert net.config["initial_brake_bias"] == 0.0
