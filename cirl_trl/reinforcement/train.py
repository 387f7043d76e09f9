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
"""

from __future__ import annotations

import functools
import logging
import math
import shutil
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import TensorDictSequential
from torchrl.envs import EnvBase
from tqdm import tqdm

from cirl_trl.checkpoints import read_checkpoint, save_checkpoint
from cirl_trl.envs.torchrl_env import is_town
from cirl_trl.files import atomic_path
from cirl_trl.guards import FiniteActions
from cirl_trl.loggers import make_logger
from cirl_trl.models import CILControl, method_control
from cirl_trl.reinforcement.collectors import make_collector
from cirl_trl.reinforcement.envs import make_parallel_env, make_worker_env, probe_specs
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
    StageProgress,
    batch_metrics,
    check_resume,
    eval_transforms,
    finished_summary,
    save_policy,
    setup_stage,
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
    policy = TensorDictSequential(nets.actor, noise, *rules, finite_actions)

    keys = _replay_keys(nets)
    demos = None
    writer = None
    if rl["demo_replay"]["enabled"]:
        if not is_town(env_cfg):
            raise ValueError("+ablation=demo_replay loads town demonstrations; it needs the "
                             "town env")
        transforms = eval_transforms(env_cfg, nets, ("image", "crop", "command_onehot"))
        demos = demo_transitions(Path(rl["demo_replay"]["data_path"]).expanduser(), transforms,
                                 keys)
        writer = DemoKeepingWriter(len(demos))
    buffer = instantiate(cfg.rl.replay_buffer, **({"writer": writer} if writer else {}))
    if demos is not None:
        buffer.extend(demos)

    state_path = run_dir / "checkpoints" / "last.pt"
    logger.info("ddpg for %s (init=%s) in %s: %d frames, workers=%d, device=%s", method,
                cfg.init, run_dir, total, rl["workers"], device)
    run = StageProgress()
    if state_path.exists():
        state = read_checkpoint(state_path, STATE_KIND)
        check_resume(state, _resume_signature(cfg), state_path)
        learner.load_state_dict(state)
        noise.load_state_dict(state["exploration"])
        run.restore(state)
        if state.get("replay"):
            buffer.loads(state_path.parent / state["replay"])
    finished = finished_summary(run_dir, run.frames, total)
    if finished is not None:
        return finished
    metrics_logger = make_logger(cfg.get("logger"), run_dir, "ddpg")
    evaluator = Evaluator(env_cfg, nets, rl, control)
    batch_frames = setup.batch_frames
    remaining = total - run.frames
    if remaining > 0:
        extra = [nets.encoder] if nets.encoder else []
        collector = make_collector(
            cfg.get("collector") or {"backend": "local"},
            functools.partial(make_worker_env, env_cfg, overrides, extra),
            functools.partial(make_parallel_env, env_cfg, overrides, extra),
            policy, batch_frames, math.ceil(remaining / batch_frames) * batch_frames, device,
            rl["seed"] + run.frames)
        bar = tqdm(total=total, initial=run.frames, unit="frame", desc=f"ddpg ({cfg.init})",
                   disable=not progress)
        every = rl["eval"]["every_frames"]
        next_eval = (run.frames // every + 1) * every
        owed = 0.0  # updates due but not yet done (updates_per_frame may be fractional)
        tick = time.perf_counter()
        try:
            for batch in collector:
                run.timings["collect_s"] += time.perf_counter() - tick
                n = batch.numel()
                run.collected(n)
                noise.step(n)
                finite_actions.frames = run.frames
                flat = batch.reshape(-1).select(*keys)
                flat.set(DEMO_KEY, torch.zeros(n, dtype=torch.bool))
                buffer.extend(flat)
                tick = time.perf_counter()
                if run.frames > rl["warmup_frames"]:
                    # updates are due for the frames collected after the warm-up only
                    fresh = run.frames - max(run.frames - n, rl["warmup_frames"])
                    owed += fresh * rl["updates_per_frame"]
                    losses = learner.update(buffer, int(owed),
                                            run.frames - n >= rl["critic_warmup_frames"],
                                            run.updates)
                    owed -= int(owed)
                    run.updated(int(losses.pop("updates")))
                    for key, value in losses.items():
                        metrics_logger.log_scalar(key, value, step=run.frames)
                run.timings["update_s"] += time.perf_counter() - tick
                for key, value in batch_metrics(batch).items():
                    metrics_logger.log_scalar(key, value, step=run.frames)
                metrics_logger.log_scalar("train/exploration_rate", noise.eps.item(),
                                          step=run.frames)
                metrics_logger.log_scalar("train/actor_lr",
                                          learner.actor_opt.param_groups[0]["lr"],
                                          step=run.frames)
                collector.update_policy_weights_()
                bar.update(n)
                if run.frames >= next_eval or run.frames >= total:
                    run.evaluate(evaluator, metrics_logger, rl, bar)
                    next_eval += every
                    replay = _save_replay(state_path.parent, buffer, run.frames) if rl[
                        "checkpoint_replay"] else None
                    _save_state(state_path, learner, noise, run, cfg, replay)
                    _drop_old_replays(state_path.parent, keep=replay)
                    save_policy(run_dir, nets, cfg, run.frames, method)
                    logger.info("checkpoint at %d frames: %s (replay: %s)", run.frames,
                                state_path, replay or "not saved")
                if run.frames >= total:
                    break
                tick = time.perf_counter()
        finally:
            bar.close()
            collector.shutdown()
    return run.write_summary(run_dir, method, is_town(env_cfg))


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


def _save_state(path: Path, learner: DDPGLearner, noise, run: StageProgress, cfg: DictConfig,
                replay: str | None) -> None:
    save_checkpoint(path, {
        "replay": replay, **learner.state_dict(),
        "exploration": noise.state_dict(), **run.state(),
        "signature": _resume_signature(cfg)}, kind=STATE_KIND)
