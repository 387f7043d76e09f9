"""CIRL's imitative DDPG stage (Liang et al. 2018, Section 3.2), from torchrl's parts.

A torchrl ``Collector`` drives the exploration policy (actor + the paper's OU noise) in a
``ParallelEnv`` of training envs; each batch goes to a torchrl replay buffer; after
``warmup_frames``, ``updates_per_frame`` updates per collected frame train the critic on
torchrl's ``DDPGLoss`` (one-step TD with target networks, gamma 0.9) and the actor on
-Q(o, pi(o)) (plus, with ``anchor_weight``, a pull towards the imitation actor), each
with its own Adam, both learning rates and the exploration rate falling
linearly to zero over ``total_frames``; ``SoftUpdate`` moves the target networks. Every
``eval.every_frames`` the deterministic actor is scored on fixed training-town routes (or
gym episodes) and logged against env frames, and a checkpoint is written: the networks,
the optimisers, the schedules, the noise, the RNG and (``checkpoint_replay``) the replay
buffer, so a run killed at any moment and rerun in its directory goes on from there.
The loop is the one both RL stages share (``stage.train_stage``); the update is
``learner.DDPGLearner``'s.
"""

from __future__ import annotations

import logging
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.data import ReplayBuffer
from torchrl.envs import EnvBase

from cirl_trl.envs.torchrl_env import is_town
from cirl_trl.files import atomic_path
from cirl_trl.guards import FiniteActions
from cirl_trl.models import CILControl, method_control
from cirl_trl.reinforcement.envs import probe_specs
from cirl_trl.reinforcement.exploration import ou_exploration
from cirl_trl.reinforcement.learner import DDPGLearner
from cirl_trl.reinforcement.networks import (
    DDPGNetworks,
    check_continuous,
    mlp_networks,
    town_networks,
)
from cirl_trl.reinforcement.replay import (
    DEMO_KEY,
    OUTCOME_KEYS,
    DemoKeepingWriter,
    demo_transitions,
)
from cirl_trl.reinforcement.stage import (
    Evaluator,
    PolicyCopy,
    StagePlan,
    StageProgress,
    eval_transforms,
    setup_stage,
    train_stage,
)

STATE_KIND = "cirl_trl/ddpg-state"
"""Kind stamped on the RL stage's resumable checkpoint (``checkpoints/last.pt``)."""

logger = logging.getLogger(__name__)


def budget_frames(rl: Mapping[str, Any]) -> int:
    """The run's env frames: ``total_frames`` x ``frames_factor`` (the more-steps ablation)."""
    return round(rl["total_frames"] * rl["frames_factor"])


def _networks(cfg: DictConfig, env_cfg: dict, overrides: list[dict]
              ) -> tuple[DDPGNetworks, EnvBase]:
    """The networks, and a probe env with the exact training pipeline (for its specs)."""
    model = OmegaConf.to_container(cfg.model, resolve=True)
    if is_town(env_cfg):
        if "image_shape" not in model:
            raise ValueError("the town env needs a branched model (model=cil_small or "
                             "cil_paper); model=mlp is for env=gymnasium")
        il_checkpoint = cfg.il_checkpoint and str(Path(cfg.il_checkpoint).expanduser())
        nets = town_networks(model, cfg.init, cfg.rl.encoder, list(cfg.rl.critic_cells),
                             il_checkpoint)
        probe = probe_specs(env_cfg, overrides[0], [nets.encoder] if nets.encoder else [])
        check_continuous(probe.action_spec)
        return nets, probe
    if "image_shape" in model:
        raise ValueError("a branched model takes the town env's image, speed and command; "
                         "use model=mlp with env=gymnasium")
    if cfg.init != "scratch":
        raise ValueError(f"init={cfg.init!r}: a gymnasium env has no imitation actor, use "
                         f"init=scratch")
    probe = probe_specs(env_cfg, overrides[0])
    check_continuous(probe.action_spec)
    nets = mlp_networks(model, probe.observation_spec, probe.action_spec,
                        list(cfg.rl.critic_cells))
    return nets, probe


def _replay_keys(nets: DDPGNetworks) -> list:
    """The entries a transition needs: the networks' inputs now and next, the action, the
    reward and the done flags."""
    inputs = {k for module in (nets.actor, nets.critic) for k in module.in_keys}
    inputs.discard("action")
    observed = sorted(inputs - {"critic_features"}, key=str)
    return [*observed, "action", *[("next", k) for k in observed],
            *[("next", k) for k in OUTCOME_KEYS]]


def train_ddpg(cfg: DictConfig, run_dir: str | Path, progress: bool = True) -> dict[str, Any]:
    """Run the DDPG stage composed by ``cfg`` (``conf/train_rl.yaml``) in ``run_dir``.

    A rerun in the same ``run_dir`` resumes from ``checkpoints/last.pt``. Returns the
    summary also written to ``run_dir/eval.json``.
    """
    run_dir = Path(run_dir)
    setup = setup_stage(cfg, "rl")
    rl, env_cfg, overrides, device = setup.settings, setup.env_cfg, setup.overrides, setup.device
    method = "cirl" if cfg.init == "il" else "rl_scratch"
    nets, probe = _networks(cfg, env_cfg, overrides)
    nets.actor.to(device)  # the learner and the collecting policy; envs stay on the CPU
    nets.critic.to(device)
    total = budget_frames(rl)
    noise = ou_exploration(probe.action_spec_unbatched, total, **rl["exploration"])
    probe.close()
    finite_actions = FiniteActions()
    # built before a resume loads the trained weights: its anchor holds the imitation actor
    learner = DDPGLearner(cfg.rl, nets, total, device, imitation_start=cfg.init == "il")
    # the agent scoring drives (CIL's rules on the actor's controls) also collects; a
    # scratch actor's speed head is never trained, so it drives bare
    control = method_control(method, rl["control"]) if is_town(env_cfg) else "raw"
    rules = [CILControl()] if control == "cil" else []
    policy_copy = PolicyCopy(nets.actor) if rl["collect_during_updates"] else None
    policy = TensorDictSequential(policy_copy.actor if policy_copy else nets.actor, noise,
                                  *rules, finite_actions)

    keys = _replay_keys(nets)
    demos = None
    writer = None
    if rl["demo_replay"]["enabled"]:
        if not is_town(env_cfg):
            raise ValueError("+ablation=demo_replay loads town demonstrations; it needs the "
                             "town env")
        # the reward too: the data set stores the one its collection computed (the paper's
        # settings), not this stage's (its dead band, weights, scale, terms switched off)
        transforms = eval_transforms(env_cfg, nets,
                                     ("image", "crop", "command_onehot", "reward"))
        demos = demo_transitions(Path(rl["demo_replay"]["data_path"]).expanduser(), transforms,
                                 keys)
        writer = DemoKeepingWriter(len(demos))
    # collecting during updates, the updates draw their samples from a generator of their own:
    # sharing torch's with the exploration noise (drawn in the collector's thread), they would
    # draw in the order the threads' timing gave
    sampling = (torch.Generator().manual_seed(int(torch.randint(2**62, ())))
                if policy_copy else None)
    buffer = instantiate(cfg.rl.replay_buffer, generator=sampling,
                         **({"writer": writer} if writer else {}))
    if demos is not None:
        buffer.extend(demos)
    plan = StagePlan("ddpg", method, STATE_KIND, _resume_signature(cfg), total)
    replay = ReplayLearning(learner, buffer, sampling, noise, finite_actions, keys, rl)
    return train_stage(cfg, setup, run_dir, plan, replay, policy,
                       [nets.encoder] if nets.encoder else [],
                       Evaluator(env_cfg, nets, rl, control), nets, progress, policy_copy)


class ReplayLearning:
    """DDPG's share of the loop (a ``BatchLearner``): the exploration noise stepped on by
    each batch, the batch into the replay buffer, then the updates it makes due
    (``updates_per_frame`` per frame collected after ``warmup_frames``; the actor's too once
    the critic warm-up is over), their samples drawn by ``sampling`` (``None``: torch's
    generator); its checkpoint holds the learner, the noise and ``sampling``'s state and,
    with ``checkpoint_replay``, names the buffer's dump beside it."""

    def __init__(self, learner: DDPGLearner, buffer: ReplayBuffer,
                 sampling: torch.Generator | None,
                 noise: TensorDictModuleBase, finite_actions: FiniteActions, keys: Sequence,
                 rl: Mapping[str, Any]) -> None:
        self.learner, self.buffer, self.sampling, self.noise = learner, buffer, sampling, noise
        self.finite_actions, self.keys, self.rl = finite_actions, keys, rl
        self.owed = 0.0  # updates due but not yet done (updates_per_frame may be fractional)

    def collected(self, batch: TensorDictBase, run: StageProgress) -> None:
        self.noise.step(batch.numel())
        self.finite_actions.frames = run.frames

    def learn(self, batch: TensorDictBase, run: StageProgress) -> dict[str, float]:
        n = batch.numel()
        flat = batch.reshape(-1).select(*self.keys)
        flat.set(DEMO_KEY, torch.zeros(n, dtype=torch.bool))
        self.buffer.extend(flat)
        metrics: dict[str, float] = {}
        warmup = self.rl["warmup_frames"]
        if run.frames > warmup:
            # updates are due for the frames collected after the warm-up only
            self.owed += (run.frames - max(run.frames - n, warmup)) * self.rl["updates_per_frame"]
            metrics = self.learner.update(
                self.buffer, int(self.owed),
                train_actor=run.frames - n >= self.rl["critic_warmup_frames"], done=run.updates)
            self.owed -= int(self.owed)
            run.updated(int(metrics.pop("updates")))
        return {**metrics, "train/exploration_rate": self.noise.eps.item(),
                "train/actor_lr": self.learner.actor_opt.param_groups[0]["lr"]}

    def checkpoint_state(self, checkpoints: Path, frames: int) -> dict[str, Any]:
        replay = (_save_replay(checkpoints, self.buffer, frames)
                  if self.rl["checkpoint_replay"] else None)
        return {"replay": replay, **self.learner.state_dict(),
                "exploration": self.noise.state_dict(),
                "sampling": self.sampling.get_state() if self.sampling is not None else None}

    def checkpoint_written(self, checkpoints: Path, state: Mapping[str, Any]) -> None:
        _drop_old_replays(checkpoints, keep=state["replay"])

    def resume(self, state: Mapping[str, Any], checkpoints: Path) -> None:
        self.learner.load_state_dict(state)
        self.noise.load_state_dict(state["exploration"])
        if state.get("replay"):
            self.buffer.loads(checkpoints / state["replay"])
        if self.sampling is not None:  # a checkpoint of a run without one leaves it as seeded
            if state.get("sampling") is not None:
                self.sampling.set_state(state["sampling"])
            self.buffer.set_rng(self.sampling)  # a dump's load gives the buffer one of its own


def _resume_signature(cfg: DictConfig) -> dict[str, Any]:
    """The settings a resumed run must share with the run it continues."""
    return {"init": cfg.init, "model": OmegaConf.to_container(cfg.model, resolve=True),
            "encoder": cfg.rl.encoder, "total_frames": budget_frames(cfg.rl),
            "env": OmegaConf.to_container(cfg.env, resolve=True)}


def _save_replay(checkpoints: Path, buffer, frames: int) -> str:
    """Dump the replay buffer into ``replay_<frames>/`` (written whole, then renamed); its
    name, for the state checkpoint written after it."""
    name = f"replay_{frames}"
    checkpoints.mkdir(parents=True, exist_ok=True)
    with atomic_path(checkpoints / name) as tmp:
        buffer.dumps(tmp)
    return name


def _drop_old_replays(checkpoints: Path, keep: str | None) -> None:
    """Remove the dumps the state checkpoint no longer names (only once it is written, so
    a kill at any moment leaves the dump the last state names)."""
    for old in checkpoints.glob("replay_*"):
        if old.name != keep:
            shutil.rmtree(old, ignore_errors=True)
