"""The paper's "RL (A3C)" baseline: advantage actor-critic from scratch, from torchrl's parts.

CIRL's Table 1 compares it with A3C (Mnih et al. 2016) trained for 10M steps on the same
observations. Here it is A3C's synchronous form (A2C): a torchrl ``Collector`` drives the
Gaussian policy in a ``ParallelEnv`` of training envs (``workers`` processes of
``envs_per_worker`` towns each); every ``steps_per_batch`` steps of every env the batch's
advantages come from torchrl's ``GAE`` (gamma 0.9, lambda 0.95, standardised per batch) and
one Adam step on torchrl's ``A2CLoss`` (policy gradient + 0.5 x smooth-L1 value loss - 0.01 x
entropy), its gradient clipped, trains the whole network, the image encoder included. No
replay: the batch is dropped after its update.

- **Policy**: the branched network of ``conf/model`` (``BranchedActorNet``, from fresh
  weights) gives the mean of an ``IndependentNormal`` whose std is a learned
  state-independent parameter per action (steer, throttle, brake). The net already bounds
  its output (tanh, sigmoids), so the mean is always a valid action, and ``deterministic``
  exploration acts with the net's own output: the saved net is the evaluated policy.
  The sample is kept unclipped in ``raw_action``, whose exact Gaussian log-probability the
  loss uses, and clipped into the action spec for the env (a ``TruncatedNormal`` would keep
  samples in bounds too, but its deterministic action is its mean, not the net's output).
- **Critic**: a value head per command (gated like the actor's branches) on the same joint
  image + speed features; the encoder is shared with the policy (as A3C shares its torso),
  so each update runs the encoder once for each and the value loss trains it too.
- **Reward**: CIRL's (``CIRLReward`` in ``conf/env/town.yaml``), not the CARLA paper's
  five-term A3C reward, and CIRL's discount 0.9: the rows differ only in the algorithm.
- **Batch norm and dropout** stay in eval mode throughout, as in the DDPG stage: an
  on-policy loss must score the actions with the policy that drew them, and per-batch
  statistics would change it between collection and update.

Before the first update and every ``eval.every_frames`` the deterministic policy is scored
on the DDPG stage's fixed training-town routes (or gym episodes); then ``checkpoints/actor.pt``
is written (``method`` ``rl_a3c``, read by ``recipes/evaluate.py``) and
``checkpoints/last.pt`` (networks, optimiser, schedule, frames, RNG), so a rerun in the run
directory goes on from there, and a rerun with a larger ``a2c.total_frames`` extends it.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn
from torchrl.data import TensorSpec
from torchrl.envs import EnvBase
from torchrl.modules import MLP, IndependentNormal, ProbabilisticActor, TanhModule, ValueOperator

from cirl_trl.envs.commands import NUM_COMMANDS
from cirl_trl.envs.torchrl_env import is_town
from cirl_trl.errors import ConfigError
from cirl_trl.guards import FiniteActions, FiniteGuard
from cirl_trl.models import BranchedActorNet, FeatureEncoder, build_actor, make_actor
from cirl_trl.reinforcement.envs import probe_specs
from cirl_trl.reinforcement.networks import DDPGNetworks, check_continuous
from cirl_trl.reinforcement.stage import (
    Evaluator,
    StagePlan,
    StageProgress,
    linear_to_zero,
    setup_stage,
    train_stage,
)

METHOD = "rl_a3c"
"""The name of this row in the benchmark's tables (the paper's "RL (A3C)")."""
STATE_KIND = "cirl_trl/a2c-state"
"""Kind stamped on the A2C stage's resumable checkpoint (``checkpoints/last.pt``)."""
RAW_ACTION = "raw_action"
"""Where the policy writes its unclipped Gaussian sample, the action the loss scores."""

logger = logging.getLogger(__name__)


class CommandValueHeads(nn.Module):
    """One value MLP per command on the joint features; the command picks the sample's head
    (the critic's analogue of the actor's gated branches)."""

    def __init__(self, feature_dim: int, cells: Sequence[int]) -> None:
        super().__init__()
        self.heads = nn.ModuleList(
            MLP(in_features=feature_dim, out_features=1, num_cells=list(cells),
                activation_class=nn.ReLU) for _ in range(NUM_COMMANDS))

    def forward(self, features: torch.Tensor, command: torch.Tensor) -> torch.Tensor:
        lead = features.shape[:-1]
        flat = features.reshape(-1, features.shape[-1])
        values = torch.cat([head(flat) for head in self.heads], dim=-1)
        picked = values.gather(-1, command.reshape(-1, 1).long())
        return picked.reshape(*lead, 1)


class StateIndependentScale(nn.Module):
    """The policy's std: a learned log-std per action dimension, whatever the observation,
    broadcast to the mean's shape and floored at ``min_std``."""

    def __init__(self, init_std: Sequence[float], min_std: float) -> None:
        super().__init__()
        self.log_std = nn.Parameter(torch.tensor(list(init_std), dtype=torch.float32).log())
        self.min_std = min_std

    def forward(self, loc: torch.Tensor) -> torch.Tensor:
        return self.log_std.exp().clamp_min(self.min_std).expand_as(loc)


class ClipToSpec(nn.Module):
    """Clips an action into the [low, high] box of the env's action spec."""

    def __init__(self, action_spec: TensorSpec) -> None:
        super().__init__()
        self.register_buffer("low", action_spec.space.low.clone().float())
        self.register_buffer("high", action_spec.space.high.clone().float())

    def forward(self, action: torch.Tensor) -> torch.Tensor:
        return torch.clamp(action, self.low, self.high)


@dataclass
class A2CNetworks:
    """What the A2C stage trains.

    Attributes:
        policy: the Gaussian policy, writes ``raw_action`` (the loss's actor).
        value: writes ``state_value`` (the loss's critic).
        clip: ``raw_action`` -> ``action`` in the env's bounds.
        actor: the deterministic policy for scoring (towns: the branched net itself).
        net: the branched network (towns only), saved as ``actor.pt``.
    """

    policy: ProbabilisticActor
    value: TensorDictModuleBase
    clip: TensorDictModule
    actor: TensorDictModuleBase
    net: BranchedActorNet | None = None

    @property
    def std(self) -> torch.Tensor:
        """The policy's std per action dimension now."""
        scale = self.policy.module[0][-1].module  # (loc, scale) -> distribution
        return scale.log_std.detach().exp().clamp_min(scale.min_std)


def _gaussian_policy(loc: TensorDictModuleBase, a2c: Mapping[str, Any]) -> ProbabilisticActor:
    scale = TensorDictModule(StateIndependentScale(a2c["init_std"], a2c["min_std"]),
                             in_keys=["loc"], out_keys=["scale"])
    return ProbabilisticActor(TensorDictSequential(loc, scale), in_keys=["loc", "scale"],
                              out_keys=[RAW_ACTION], distribution_class=IndependentNormal)


def town_a2c_networks(model_config: Mapping[str, Any], a2c: Mapping[str, Any],
                      action_spec: TensorSpec) -> A2CNetworks:
    """The branched policy and the per-command critic on one shared encoder, fresh weights."""
    net = build_actor(model_config).eval()
    encoder = TensorDictModule(FeatureEncoder(net), in_keys=["image", "speed"],
                               out_keys=["features"])
    loc = TensorDictModule(net.branches, in_keys=["features", "command"], out_keys=["loc"])
    policy = _gaussian_policy(TensorDictSequential(encoder, loc), a2c)
    value = TensorDictSequential(encoder, ValueOperator(
        CommandValueHeads(net.feature_dim, a2c["value_cells"]), in_keys=["features", "command"]))
    clip = TensorDictModule(ClipToSpec(action_spec), in_keys=[RAW_ACTION], out_keys=["action"])
    return A2CNetworks(policy, value, clip, make_actor(net), net)


def mlp_a2c_networks(model_config: Mapping[str, Any], a2c: Mapping[str, Any],
                     observation_spec: Any, action_spec: TensorSpec) -> A2CNetworks:
    """An MLP policy (its mean tanh-squashed into the action bounds) and MLP critic, for
    gym envs."""
    if "observation" not in observation_spec:
        raise ValueError(f"model=mlp reads one flat 'observation' entry; this env observes "
                         f"{sorted(map(str, observation_spec.keys()))}")
    obs_dim, act_dim = observation_spec["observation"].shape[-1], action_spec.shape[-1]
    cells = list(model_config.get("num_cells", [256, 256]))
    loc = TensorDictSequential(
        TensorDictModule(MLP(in_features=obs_dim, out_features=act_dim, num_cells=cells,
                             activation_class=nn.Tanh),
                         in_keys=["observation"], out_keys=["loc_param"]),
        TanhModule(in_keys=["loc_param"], out_keys=["loc"], spec=action_spec.clone()))
    policy = _gaussian_policy(loc, a2c)
    value = ValueOperator(MLP(in_features=obs_dim, out_features=1, num_cells=cells,
                              activation_class=nn.Tanh), in_keys=["observation"])
    clip = TensorDictModule(ClipToSpec(action_spec), in_keys=[RAW_ACTION], out_keys=["action"])
    return A2CNetworks(policy, value, clip, TensorDictSequential(policy, clip))


def _networks(cfg: DictConfig, env_cfg: dict, overrides: list[dict], a2c: Mapping[str, Any]
              ) -> A2CNetworks:
    model = OmegaConf.to_container(cfg.model, resolve=True)
    town = is_town(env_cfg)
    if town != ("image_shape" in model):
        raise ValueError("the town env needs a branched model (model=cil_small or cil_paper); "
                         "model=mlp is for env=gymnasium")
    probe: EnvBase = probe_specs(env_cfg, overrides[0])
    check_continuous(probe.action_spec)
    spec = probe.action_spec_unbatched
    if len(a2c["init_std"]) != spec.shape[-1]:
        probe.close()
        raise ConfigError(f"a2c.init_std={a2c['init_std']!r}: give one std per action "
                          f"dimension ({spec.shape[-1]})")
    nets = (town_a2c_networks(model, a2c, spec) if town
            else mlp_a2c_networks(model, a2c, probe.observation_spec, spec))
    probe.close()
    return nets


def _resume_signature(cfg: DictConfig) -> dict[str, Any]:
    """The settings a resumed run must share with the run it continues (not the budget: a
    rerun with a larger ``a2c.total_frames`` extends a run, its learning rate following the
    new budget's schedule)."""
    return {"model": OmegaConf.to_container(cfg.model, resolve=True),
            "env": OmegaConf.to_container(cfg.env, resolve=True)}


def train_a2c(cfg: DictConfig, run_dir: str | Path, progress: bool = True) -> dict[str, Any]:
    """Run the A2C stage composed by ``cfg`` (``conf/train_a2c.yaml``) in ``run_dir``.

    A rerun in the same ``run_dir`` resumes from ``checkpoints/last.pt``. Returns the
    summary also written to ``run_dir/eval.json``.
    """
    run_dir = Path(run_dir)
    setup = setup_stage(cfg, "a2c")
    a2c, env_cfg, overrides, device = setup.settings, setup.env_cfg, setup.overrides, setup.device
    nets = _networks(cfg, env_cfg, overrides, a2c)
    for module in (nets.policy, nets.value, nets.clip):
        module.to(device)
    finite_actions = FiniteActions()
    collecting = TensorDictSequential(nets.policy, nets.clip, finite_actions)
    total = a2c["total_frames"]
    learner = A2CLearner(cfg, nets, math.ceil(total / setup.batch_frames), finite_actions,
                         device)
    # the evaluator reads .actor (acts), .critic (its device) and .encoder (none here)
    scoring = DDPGNetworks(nets.actor, nets.value, None, nets.net)
    plan = StagePlan("a2c", METHOD, STATE_KIND, _resume_signature(cfg), total,
                     evaluate_first=True)
    return train_stage(cfg, setup, run_dir, plan, learner, collecting, [],
                       Evaluator(env_cfg, scoring, a2c), scoring, progress)


class A2CLearner:
    """A2C's share of the loop (a ``BatchLearner``): torchrl's ``A2CLoss`` with its
    advantage estimator, one Adam on every parameter once (the encoder is shared) with its
    learning-rate schedule over ``total_updates``, the gradient clipped, and the non-finite
    guard: one update per collected batch (time last), which is then dropped."""

    def __init__(self, cfg: DictConfig, nets: A2CNetworks, total_updates: int,
                 finite_actions: FiniteActions, device: torch.device) -> None:
        a2c = cfg.a2c
        self.nets, self.finite_actions, self.device = nets, finite_actions, device
        self.max_grad_norm = a2c.max_grad_norm
        self.guard = FiniteGuard(a2c.nonfinite, "a2c update")
        self.loss = instantiate(a2c.loss, actor_network=nets.policy, critic_network=nets.value)
        self.loss.set_keys(action=RAW_ACTION)
        self.advantage = instantiate(a2c.value_estimator, value_network=nets.value)
        self.parameters = list(self.loss.parameters())  # the shared encoder once
        self.optimiser = instantiate(a2c.optimizer)(self.parameters)
        decay = linear_to_zero(total_updates) if a2c.lr_decay == "linear" else (lambda _: 1.0)
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(self.optimiser, decay)

    def collected(self, batch: TensorDictBase, run: StageProgress) -> None:
        self.finite_actions.frames = run.frames

    def learn(self, batch: TensorDictBase, run: StageProgress) -> dict[str, float]:
        batch = batch.to(self.device)
        with torch.no_grad():
            self.advantage(batch)
        losses = self.loss(batch)
        # loss_entropy is there only with a bonus (loss.entropy_coeff > 0)
        terms = {k: v for k, v in losses.items() if k.startswith("loss_")}
        self.optimiser.zero_grad()
        sum(terms.values()).backward()
        norm = nn.utils.clip_grad_norm_(self.parameters, self.max_grad_norm)
        if self.guard.ok(run.updates + 1, {**terms, "gradient": norm}):
            self.optimiser.step()
        self.scheduler.step()
        run.updated(1)
        return {**{f"train/{k}": v.item() for k, v in terms.items()},
                "train/gradient_norm": norm.item(),
                "train/value": batch.get("state_value").mean().item(),
                "train/advantage_abs": batch.get("advantage").abs().mean().item(),
                "train/skipped_updates": self.guard.skipped,
                "train/lr": self.optimiser.param_groups[0]["lr"],
                "train/policy_std": self.nets.std.mean().item()}

    def checkpoint_state(self, checkpoints: Path, frames: int) -> dict[str, Any]:
        return {"loss": self.loss.state_dict(), "optimizer": self.optimiser.state_dict(),
                "scheduler": self.scheduler.state_dict()}

    def checkpoint_written(self, checkpoints: Path, state: Mapping[str, Any]) -> None:
        """Nothing is kept beside the checkpoint."""

    def resume(self, state: Mapping[str, Any], checkpoints: Path) -> None:
        self.loss.load_state_dict(state["loss"])
        self.optimiser.load_state_dict(state["optimizer"])
        self.scheduler.load_state_dict(state["scheduler"])
