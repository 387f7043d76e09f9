"""The DDPG stage's update rate beside a plain PyTorch update of the same shapes.

Both read the same kind of transitions (the frozen encoder's features, the command, its
one-hot, the action, the reward and done flags, now and next) from storage of the same
size, and do the same work per update: the target actor and critic on the next frame, the
critic's TD loss, the actor's -Q and the imitation anchor, one backward, two Adam steps,
the learning-rate schedules and the soft update of both target networks. The stage does
it through its own ``DDPGLearner`` (torchrl's ``DDPGLoss``, ``SoftUpdate``, replay buffer
and sampler, the non-finite guard); the plain one with tensors, modules and
``torch.optim`` alone.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable, Mapping

import torch
from tensordict import TensorDict
from torch import nn

from cirl_trl.envs.commands import NUM_COMMANDS
from cirl_trl.models import ACTION_DIM
from cirl_trl.reinforcement.learner import DDPGLearner
from cirl_trl.reinforcement.networks import DDPGNetworks


def random_transitions(feature_dim: int, size: int, seed: int = 0) -> TensorDict:
    """``size`` transitions of the frozen-encoder stage's layout, drawn at random."""
    generator = torch.Generator().manual_seed(seed)

    def frame() -> dict[str, torch.Tensor]:
        command = torch.randint(NUM_COMMANDS, (size, 1), generator=generator)
        return {"features": torch.randn(size, feature_dim, generator=generator),
                "command": command,
                "command_onehot": nn.functional.one_hot(command[:, 0], NUM_COMMANDS).float()}

    done = torch.rand(size, 1, generator=generator) < 0.01
    return TensorDict({
        **frame(), "action": torch.rand(size, ACTION_DIM, generator=generator),
        "next": {**frame(), "reward": torch.randn(size, 1, generator=generator),
                 "done": done, "terminated": done.clone()},
    }, batch_size=[size])


class PlainDDPG:
    """The stage's update on copies of the same networks, in plain PyTorch: ``gamma`` and
    ``tau`` as the stage's loss and soft update, the learning rates and anchor as its
    ``learner``; ``adam``: the options of both Adams (``foreach`` unless given)."""

    def __init__(self, nets: DDPGNetworks, learner: DDPGLearner, transitions: TensorDict,
                 batch_size: int, gamma: float, tau: float,
                 adam: Mapping[str, bool] | None = None) -> None:
        self.actor = copy.deepcopy(nets.actor.module)  # the command branches
        self.critic = copy.deepcopy(nets.critic.module)  # the MLP on (features, one-hot, action)
        self.target_actor = copy.deepcopy(self.actor).requires_grad_(False)
        self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
        anchor = learner.anchor
        self.imitation = copy.deepcopy(self.actor).requires_grad_(False)
        self.anchor_weight = anchor.weight if anchor is not None else 0.0
        self.action_weights = (anchor.action_weights if anchor is not None
                               else torch.ones(ACTION_DIM))
        self.gamma, self.tau = gamma, tau
        lr = (learner.actor_opt.param_groups[0]["lr"], learner.critic_opt.param_groups[0]["lr"])
        adam = {"foreach": True} if adam is None else dict(adam)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=lr[0], **adam)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=lr[1], **adam)
        self.schedulers = [torch.optim.lr_scheduler.LambdaLR(o, lambda _: 1.0)
                           for o in (self.actor_opt, self.critic_opt)]
        self.data = transitions.to_dict()
        self.size = transitions.shape[0]
        self.batch_size = batch_size

    def losses(self, index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The critic's TD loss, the actor's -Q and the anchor's term on the transitions at
        ``index``."""
        now = {k: v[index] for k, v in self.data.items() if k != "next"}
        nxt = {k: v[index] for k, v in self.data["next"].items()}
        with torch.no_grad():
            next_q = self.target_critic(nxt["features"], nxt["command_onehot"],
                                        self.target_actor(nxt["features"], nxt["command"]))
            target = nxt["reward"] + self.gamma * (~nxt["terminated"]).float() * next_q
        q = self.critic(now["features"], now["command_onehot"], now["action"])
        action = self.actor(now["features"], now["command"])
        # the critic's parameters held fixed in the actor's loss, as DDPGLoss holds them
        params = {k: v.detach() for k, v in self.critic.named_parameters()}
        actor_q = torch.func.functional_call(
            self.critic, params, (now["features"], now["command_onehot"], action))
        with torch.no_grad():
            imitation = self.imitation(now["features"], now["command"])
        distance = ((action - imitation) ** 2 * self.action_weights).sum(-1).mean()
        return ((q - target).pow(2).mean(), -actor_q.mean(),
                self.anchor_weight * q.detach().abs().mean() * distance)

    def update(self) -> None:
        critic_loss, actor_loss, anchor = self.losses(torch.randint(self.size,
                                                                    (self.batch_size,)))
        self.actor_opt.zero_grad()
        self.critic_opt.zero_grad()
        (critic_loss + actor_loss + anchor).backward()
        self.actor_opt.step()
        self.critic_opt.step()
        for scheduler in self.schedulers:
            scheduler.step()
        with torch.no_grad():
            for net, target_net in ((self.actor, self.target_actor),
                                    (self.critic, self.target_critic)):
                torch._foreach_lerp_(list(target_net.parameters()), list(net.parameters()),
                                     self.tau)


def updates_per_s(update: Callable[[], object], updates: int, warmup: int = 10) -> float:
    """Updates per second of ``update`` over ``updates`` calls, after ``warmup`` more."""
    for _ in range(warmup):
        update()
    start = time.perf_counter()
    for _ in range(updates):
        update()
    return updates / (time.perf_counter() - start)


__all__ = ["PlainDDPG", "random_transitions", "updates_per_s"]
