"""CIRL's DDPG update, from torchrl's parts: ``DDPGLoss`` (one-step TD with target
networks), an Adam per network with its learning-rate schedule, ``SoftUpdate`` of the
target networks, the non-finite guard and, from an imitation start, the imitation anchor.
One object owns them all, updates from a replay buffer, and saves and loads as one state.
"""

from __future__ import annotations

import contextlib
import copy
import math
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import ReplayBuffer
from torchrl.objectives import SoftUpdate

from cirl_trl.guards import FiniteGuard, gradient_norm
from cirl_trl.reinforcement.networks import DDPGNetworks
from cirl_trl.reinforcement.replay import DEMO_KEY
from cirl_trl.reinforcement.stage import linear_to_zero


class ImitationAnchor:
    """Keeps the actor near the imitation policy it started from: ``weight`` x mean |Q| x
    the squared distance between the actor's action and the imitation actor's on the
    sampled observations, added to DDPG's actor loss -Q (TD3+BC's normalisation, so the
    weight means the same whatever the reward's scale; TD3+BC's alpha 2.5 is weight 0.4).
    ``action_weights`` scale each action's part of the distance (steer, throttle, brake).
    """

    def __init__(self, actor: TensorDictModuleBase, weight: float,
                 action_weights: Sequence[float] = (1.0, 1.0, 1.0)) -> None:
        self.actor = actor
        self.imitation = copy.deepcopy(actor).requires_grad_(False)
        self.weight = weight
        self.action_weights = torch.tensor([float(w) for w in action_weights])

    @contextlib.contextmanager
    def actions_with_gradients(self) -> Iterator[list[torch.Tensor]]:
        """The actions the actor computes with gradients while inside: in ``DDPGLoss``'s
        forward, its actor loss's (the target actor's carry none), so the anchor pulls on
        the very action -Q does and the actor runs once."""
        caught: list[torch.Tensor] = []

        def keep(_module: Any, _inputs: Any, out: TensorDictBase) -> None:
            if out.get("action").requires_grad:
                caught.append(out.get("action"))

        hook = self.actor.register_forward_hook(keep)
        try:
            yield caught
        finally:
            hook.remove()

    def loss(self, sample: TensorDictBase, action: torch.Tensor, q: torch.Tensor
             ) -> torch.Tensor:
        """The anchor's term for the actor's ``action`` on ``sample``; ``q``: the critic's
        values there, whose mean magnitude scales it."""
        with torch.no_grad():  # a copy: the imitation actor writes its "action" there
            target = self.imitation(sample.select(*self.actor.in_keys).copy()).get("action")
        distance = ((action - target) ** 2 * self.action_weights.to(action)).sum(-1).mean()
        return self.weight * q.detach().abs().mean() * distance


class FlatSoftUpdate(SoftUpdate):
    """torchrl's ``SoftUpdate`` (target <- (1 - tau) target + tau source), stepped as one
    ``torch._foreach_lerp_`` over every target tensor of the loss: the same update without
    walking each network's tensordicts at every step (0.23 ms a step against 3.0-3.3 ms on
    one core, BENCHMARKS.md)."""

    def init_(self) -> None:
        super().init_()
        keys = [k if isinstance(k, tuple) else (k,)
                for k in self._sources.keys(include_nested=True, leaves_only=True)]
        # the tensors themselves: optimiser steps and state loads change them in place
        self._flat_sources = [self._sources.get(k).data for k in keys]
        self._flat_targets = [self._targets.get((f"target_{k[0]}", *k[1:])).data for k in keys]

    @torch.no_grad()
    def step(self) -> None:
        for name in self._target_names:  # as SoftUpdate.step: the loss's target params
            getattr(self.loss_module, name)
        torch._foreach_lerp_(self._flat_targets, self._flat_sources, 1.0 - self.eps)


def _gradient_norm(optimiser: torch.optim.Optimizer) -> torch.Tensor:
    return gradient_norm(p for g in optimiser.param_groups for p in g["params"])


class DDPGLearner:
    """The DDPG stage's learner, composed by ``rl_cfg`` (``cfg.rl`` of ``conf/train_rl.yaml``)
    for ``nets``.

    ``total_frames``: the run's budget, over which both learning rates fall (``lr_decay``);
    the actor's schedule starts once the critic warm-up is over. ``imitation_start``: the
    actor starts as the imitation policy (``init=il``), so the anchor (``anchor_weight``)
    holds it near there; it copies the actor now, so build the learner before a resume
    loads trained weights into it.
    """

    def __init__(self, rl_cfg: DictConfig, nets: DDPGNetworks, total_frames: int,
                 device: torch.device, imitation_start: bool) -> None:
        rl = OmegaConf.to_container(rl_cfg, resolve=True)
        self.device = device
        self.demo_replay: Mapping[str, Any] = rl["demo_replay"]
        self.guard = FiniteGuard(rl["nonfinite"], "ddpg update")
        self.loss = instantiate(rl_cfg.loss, actor_network=nets.actor,
                                value_network=nets.critic)
        # a scratch actor has no imitation start to be held near: the RL baseline runs without
        self.anchor = (ImitationAnchor(nets.actor, rl["anchor_weight"],
                                       rl["anchor_action_weights"])
                       if rl["anchor_weight"] > 0 and imitation_start else None)
        self.updater = instantiate(rl_cfg.target_net_updater, loss_module=self.loss)()
        self.actor_opt = instantiate(rl_cfg.actor_optimizer)(
            list(self.loss.actor_network_params.flatten_keys().values()))
        self.critic_opt = instantiate(rl_cfg.critic_optimizer)(
            list(self.loss.value_network_params.flatten_keys().values()))
        self.schedulers = []
        for optimiser, start in ((self.actor_opt, max(rl["warmup_frames"],
                                                      rl["critic_warmup_frames"])),
                                 (self.critic_opt, rl["warmup_frames"])):
            steps = math.ceil(max(total_frames - start, 1) * rl["updates_per_frame"])
            decay = linear_to_zero(steps) if rl["lr_decay"] == "linear" else (lambda _: 1.0)
            self.schedulers.append(torch.optim.lr_scheduler.LambdaLR(optimiser, decay))

    def update(self, buffer: ReplayBuffer, count: int, train_actor: bool, done: int
               ) -> dict[str, float]:
        """``count`` updates on samples of ``buffer`` (the critic's only, without
        ``train_actor``); the losses of the last one and the count. ``done``: the updates
        before these, for the guard's messages."""
        out: dict[str, float] = {"updates": count}
        for i in range(count):
            sample = buffer.sample().to(self.device)
            terms = {}
            if train_actor and self.anchor is not None:
                with self.anchor.actions_with_gradients() as actions:
                    losses = self.loss(sample)
                if len(actions) != 1:
                    raise RuntimeError(f"DDPGLoss ran the actor with gradients {len(actions)} "
                                       f"times in one forward; the anchor expects once")
                terms["loss_anchor"] = self.anchor.loss(sample, actions[0],
                                                        losses["pred_value"])
            elif train_actor:
                losses = self.loss(sample)
            else:  # the critic's loss only: the actor's would be computed for nothing
                loss_value, metadata = self.loss.loss_value(sample)
                losses = {"loss_value": loss_value, **metadata}
            # DDPGLoss detaches the critic inside the actor loss: one backward serves both
            self.critic_opt.zero_grad()
            self.actor_opt.zero_grad()
            terms["loss_value"] = losses["loss_value"]
            if train_actor:
                actor_loss = losses["loss_actor"]
                if "loss_anchor" in terms:
                    actor_loss = actor_loss + terms["loss_anchor"]
                (losses["loss_value"] + actor_loss).backward()
                terms.update(loss_actor=losses["loss_actor"],
                             actor_gradient=_gradient_norm(self.actor_opt))
            else:
                losses["loss_value"].backward()
            terms["critic_gradient"] = _gradient_norm(self.critic_opt)
            finite = self.guard.ok(done + i + 1, terms)
            if finite and train_actor:
                self.actor_opt.step()
            if train_actor:
                self.schedulers[0].step()
            if finite:
                self.critic_opt.step()
                self.updater.step()
            self.schedulers[1].step()
            if finite and self.demo_replay["enabled"]:
                priority = sample.get("td_error").detach().abs().reshape(-1) + (
                    self.demo_replay["priority_eps"]
                    + self.demo_replay["demo_bonus"] * sample.get(DEMO_KEY).float().reshape(-1))
                buffer.update_priority(sample.get("index").cpu(), priority.cpu())
        if count:
            out["train/loss_critic"] = losses["loss_value"].item()
            if "loss_actor" in losses:
                out["train/loss_actor"] = losses["loss_actor"].item()
            out["train/q"] = losses["pred_value"].mean().item()
            if "loss_anchor" in terms:
                out["train/loss_anchor"] = terms["loss_anchor"].item()
            out["train/skipped_updates"] = self.guard.skipped
            if self.demo_replay["enabled"]:
                out["train/demo_fraction"] = sample.get(DEMO_KEY).float().mean().item()
        return out

    def state_dict(self) -> dict[str, Any]:
        return {"loss": self.loss.state_dict(), "actor_optimizer": self.actor_opt.state_dict(),
                "critic_optimizer": self.critic_opt.state_dict(),
                "schedulers": [s.state_dict() for s in self.schedulers]}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.loss.load_state_dict(state["loss"])
        self.actor_opt.load_state_dict(state["actor_optimizer"])
        self.critic_opt.load_state_dict(state["critic_optimizer"])
        for scheduler, saved in zip(self.schedulers, state["schedulers"], strict=True):
            scheduler.load_state_dict(saved)


__all__ = ["DDPGLearner", "FlatSoftUpdate", "ImitationAnchor"]
