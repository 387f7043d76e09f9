"""CIRL's imitative DDPG stage (Liang et al. 2018, Section 3.2), from torchrl's parts.

A torchrl ``Collector`` drives the exploration policy (actor + the paper's OU noise) in a
``ParallelEnv`` of training envs; each batch goes to a torchrl replay buffer; after
``warmup_frames``, ``updates_per_frame`` updates per collected frame train the critic on
torchrl's ``DDPGLoss`` (one-step TD with target networks, gamma 0.9) and the actor on
-Q(o, pi(o)), each with its own Adam, both learning rates and the exploration rate falling
linearly to zero over ``total_frames``; ``SoftUpdate`` moves the target networks. Every
``eval.every_frames`` the deterministic actor is scored on fixed training-town routes (or
gym episodes) and logged against env frames, and a checkpoint is written: the networks,
the optimisers, the schedules, the noise, the RNG and (``checkpoint_replay``) the replay
buffer, so a run killed at any moment and rerun in its directory goes on from there.
"""

from __future__ import annotations

import copy
import functools
import json
import math
import os
import shutil
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.envs import Compose, EnvBase, Transform, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import DDPGLoss
from torchrl.record import VideoRecorder
from torchrl.record.loggers import Logger
from tqdm import tqdm

from cirl_trl.benchmark.episodes import INFRACTION_KINDS, episode_steps, run_episodes
from cirl_trl.config import ConfigError, check_group, resolve_device
from cirl_trl.envs.torchrl_env import TownBatchEnv, plain_config
from cirl_trl.guards import FiniteActions, FiniteGuard, gradient_norm
from cirl_trl.imitation.checkpoint import describe_transform, read_checkpoint, save_checkpoint
from cirl_trl.loggers import make_logger
from cirl_trl.reinforcement.collectors import make_collector
from cirl_trl.reinforcement.envs import (
    is_town,
    make_parallel_env,
    make_training_env,
    probe_specs,
    town_overrides,
)
from cirl_trl.reinforcement.exploration import ou_exploration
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
from cirl_trl.transforms import REWARD_TERMS

STATE_KIND = "cirl_trl/ddpg-state"
"""Kind stamped on the RL stage's resumable checkpoint (``checkpoints/last.pt``)."""


def budget_frames(rl: Mapping[str, Any]) -> int:
    """The run's env frames: ``total_frames`` x ``frames_factor`` (the more-steps ablation)."""
    return round(rl["total_frames"] * rl["frames_factor"])


def _networks(cfg: DictConfig, env_cfg: dict, overrides: dict) -> tuple[DDPGNetworks, EnvBase]:
    """The networks, and a probe env with the exact training pipeline (for its specs)."""
    model = OmegaConf.to_container(cfg.model, resolve=True)
    if is_town(env_cfg):
        if "image_shape" not in model:
            raise ValueError("the town env needs a branched model (model=cil_small or "
                             "cil_paper); model=mlp is for env=gymnasium")
        il_checkpoint = cfg.il_checkpoint and str(Path(cfg.il_checkpoint).expanduser())
        nets = town_networks(model, cfg.init, cfg.rl.encoder, list(cfg.rl.critic_cells),
                             il_checkpoint)
        probe = probe_specs(env_cfg, overrides, [nets.encoder] if nets.encoder else [])
        check_continuous(probe.action_spec)
        return nets, probe
    if "image_shape" in model:
        raise ValueError("a branched model takes the town env's image, speed and command; "
                         "use model=mlp with env=gymnasium")
    if cfg.init != "scratch":
        raise ValueError(f"init={cfg.init!r}: a gymnasium env has no imitation actor, use "
                         f"init=scratch")
    probe = probe_specs(env_cfg, overrides)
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


def _linear_to_zero(total: int):
    return lambda step: max(0.0, 1.0 - step / max(total, 1))


class _Evaluator:
    """Scores the deterministic actor: towns on fixed routes, gym envs by mean return.

    ``rl``: the stage's settings with ``eval`` and ``workers`` (default ``cfg.rl``; the A2C
    stage passes ``cfg.a2c``)."""

    def __init__(self, cfg: DictConfig, env_cfg: dict, nets: DDPGNetworks,
                 rl: DictConfig | None = None) -> None:
        self.cfg, self.env_cfg, self.nets = cfg, env_cfg, nets
        self.rl = cfg.rl if rl is None else rl
        self.town = is_town(env_cfg)

    def __call__(self, seed: int) -> dict[str, float]:
        ev = self.rl.eval
        # episodes run on the CPU, in worker processes: a copy there of a GPU actor
        on_cpu = next(self.nets.critic.parameters()).device.type == "cpu"
        actor = self.nets.actor if on_cpu else copy.deepcopy(self.nets.actor).cpu()
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            if self.town:
                return self._town(actor, ev, seed)
            return self._gym(actor, ev, seed)

    def video(self, logger: Logger, frames: int, seed: int) -> None:
        """One episode of the first evaluation route, through torchrl's ``VideoRecorder``
        to ``logger`` (``eval/video`` at step ``frames``); towns only."""
        if not self.town:
            return
        ev = self.rl.eval
        on_cpu = next(self.nets.critic.parameters()).device.type == "cpu"
        actor = self.nets.actor if on_cpu else copy.deepcopy(self.nets.actor).cpu()
        config = {**plain_config(self.env_cfg["base_env"]["config"]), "town": "town1",
                  "task": ev.tasks[0], "pose_index": ev.poses[0], "weather": ev.weather,
                  "terminate_on_collision": False}
        recorder = VideoRecorder(logger, tag="eval/video", in_keys=["image"],
                                 skip=ev.video_frame_every)
        env = TransformedEnv(TownBatchEnv(config, num_envs=1), Compose(
            recorder, *eval_transforms(self.env_cfg, self.nets)))
        env.set_seed(seed)
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            steps = episode_steps(env.reset())
            env.rollout(steps, actor, break_when_any_done=True)
        recorder.dump(step=frames)
        env.close()

    def _town(self, actor: TensorDictModuleBase, ev: DictConfig, seed: int
              ) -> dict[str, float]:
        config = {**plain_config(self.env_cfg["base_env"]["config"]), "town": "town1"}
        episodes = [{"task": t, "pose_index": p, "weather": ev.weather}
                    for t in ev.tasks for p in ev.poses]
        transforms = eval_transforms(self.env_cfg, self.nets)
        workers = self.rl.workers
        results = run_episodes(actor, config, episodes, transforms,
                               envs_per_worker=math.ceil(len(episodes) / workers),
                               workers=workers, seed=seed, progress=False)
        metrics = {"eval/success_rate": sum(r["success"] for r in results) / len(results)}
        for task in ev.tasks:
            mine = [r for r, e in zip(results, episodes, strict=True) if e["task"] == task]
            metrics[f"eval/success_rate/{task}"] = sum(r["success"] for r in mine) / len(mine)
        km = sum(r["distance_km"] for r in results)
        metrics["eval/distance_km"] = km
        for kind in INFRACTION_KINDS:
            metrics[f"eval/{kind}_infractions"] = float(sum(r[kind] for r in results))
        return metrics

    def _gym(self, actor: TensorDictModuleBase, ev: DictConfig, seed: int
             ) -> dict[str, float]:
        env = probe_specs(self.env_cfg, {})
        env.set_seed(seed)
        returns = []
        for _ in range(ev.episodes):
            rollout = env.rollout(100_000, actor, break_when_any_done=True)
            returns.append(rollout.get(("next", "reward")).sum().item())
        env.close()
        return {"eval/mean_return": sum(returns) / len(returns)}


def _batch_metrics(batch: TensorDictBase) -> dict[str, float]:
    """Reward terms and episode ends of a collected batch, for the log."""
    metrics = {"train/reward": batch.get(("next", "reward")).mean().item()}
    terms = batch.get(("next", "reward_terms"), None)
    if terms is not None:
        for name in REWARD_TERMS:
            metrics[f"reward/{name}"] = terms.get(name).mean().item()
    done = batch.get(("next", "done")).reshape(-1)
    success = batch.get(("next", "success"), None)
    if success is not None and done.any():
        metrics["train/episode_success"] = success.reshape(-1)[done].float().mean().item()
    return metrics


def _time_metrics(timings: Mapping[str, float], frames: int, updates: int) -> dict[str, float]:
    """Where this run's time went, for the log's ``time/`` group."""
    out = {f"time/{k}": v for k, v in timings.items()}
    if timings["collect_s"]:
        out["time/env_frames_per_s"] = frames / timings["collect_s"]
    if timings["update_s"]:
        out["time/updates_per_s"] = updates / timings["update_s"]
    return out


def train_ddpg(cfg: DictConfig, run_dir: str | Path, progress: bool = True) -> dict[str, Any]:
    """Run the DDPG stage composed by ``cfg`` (``conf/train_rl.yaml``) in ``run_dir``.

    A rerun in the same ``run_dir`` resumes from ``checkpoints/last.pt``. Returns the
    summary also written to ``run_dir/eval.json``.
    """
    run_dir = Path(run_dir)
    rl = OmegaConf.to_container(cfg.rl, resolve=True)
    check_group(rl, "rl", "rl.")
    env_cfg = OmegaConf.to_container(cfg.env, resolve=True)
    overrides = town_overrides(env_cfg, rl["envs_per_worker"], list(cfg.get("weathers") or []),
                               list(cfg.get("tasks") or []))
    torch.manual_seed(rl["seed"])
    # An all-zero reward (a car that never moves) sends the critic's gradients, squared in
    # Adam, below float32's normal range; denormal arithmetic is several times slower on a CPU.
    torch.set_flush_denormal(True)
    device = resolve_device(cfg.get("device", "cpu"))
    nets, probe = _networks(cfg, env_cfg, overrides)
    nets.actor.to(device)  # the learner and the collecting policy; envs stay on the CPU
    nets.critic.to(device)
    total = budget_frames(rl)
    noise = ou_exploration(probe.action_spec_unbatched, total, **rl["exploration"])
    probe.close()
    finite_actions = FiniteActions()
    policy = TensorDictSequential(nets.actor, noise, finite_actions)
    guard = FiniteGuard(rl["nonfinite"], "ddpg update")
    loss = instantiate(cfg.rl.loss, actor_network=nets.actor, value_network=nets.critic)
    updater = instantiate(cfg.rl.target_net_updater, loss_module=loss)()
    actor_opt = instantiate(cfg.rl.actor_optimizer)(
        list(loss.actor_network_params.flatten_keys().values()))
    critic_opt = instantiate(cfg.rl.critic_optimizer)(
        list(loss.value_network_params.flatten_keys().values()))
    # each schedule steps with its optimiser: the actor's only once the critic warm-up is over
    schedulers = []
    for optimiser, start in ((actor_opt, max(rl["warmup_frames"], rl["critic_warmup_frames"])),
                             (critic_opt, rl["warmup_frames"])):
        steps = math.ceil(max(total - start, 1) * rl["updates_per_frame"])
        decay = _linear_to_zero(steps) if rl["lr_decay"] == "linear" else (lambda _: 1.0)
        schedulers.append(torch.optim.lr_scheduler.LambdaLR(optimiser, decay))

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
    frames = updates = 0
    history: list[dict[str, Any]] = []
    if state_path.exists():
        state = read_checkpoint(state_path, STATE_KIND)
        _check_resume(state, _resume_signature(cfg), state_path)
        loss.load_state_dict(state["loss"])
        actor_opt.load_state_dict(state["actor_optimizer"])
        critic_opt.load_state_dict(state["critic_optimizer"])
        for scheduler, saved in zip(schedulers, state["schedulers"], strict=True):
            scheduler.load_state_dict(saved)
        noise.load_state_dict(state["exploration"])
        frames, updates, history = state["frames"], state["updates"], state["history"]
        torch.set_rng_state(state["torch_rng"])
        if state.get("replay"):
            buffer.loads(state_path.parent / state["replay"])
    summary_path = run_dir / "eval.json"
    if frames >= total and summary_path.exists():
        # a finished run: the file keeps the figures of the runs that did the work
        return {**json.loads(summary_path.read_text()), "frames_this_run": 0,
                "updates_this_run": 0}
    logger = make_logger(cfg.get("logger"), run_dir, "ddpg")
    evaluator = _Evaluator(cfg, env_cfg, nets)
    batch_frames = rl["workers"] * rl["steps_per_batch"] * (
        rl["envs_per_worker"] if overrides else 1)
    remaining = total - frames
    started = time.perf_counter()
    timings = {"collect_s": 0.0, "update_s": 0.0, "eval_s": 0.0}
    frames_this_run = updates_this_run = 0
    if remaining > 0:
        extra = [nets.encoder] if nets.encoder else []
        collector = make_collector(
            cfg.get("collector") or {"backend": "local"},
            functools.partial(make_training_env, env_cfg, overrides, extra),
            functools.partial(make_parallel_env, env_cfg, overrides, extra, rl["workers"]),
            policy, batch_frames, math.ceil(remaining / batch_frames) * batch_frames, device,
            rl["seed"] + frames)
        bar = tqdm(total=total, initial=frames, unit="frame", desc=f"ddpg ({cfg.init})",
                   disable=not progress)
        next_eval = (frames // rl["eval"]["every_frames"] + 1) * rl["eval"]["every_frames"]
        owed = 0.0  # updates due but not yet done (updates_per_frame may be fractional)
        tick = time.perf_counter()
        try:
            for batch in collector:
                timings["collect_s"] += time.perf_counter() - tick
                n = batch.numel()
                frames += n
                frames_this_run += n
                noise.step(n)
                finite_actions.frames = frames
                flat = batch.reshape(-1).select(*keys)
                flat.set(DEMO_KEY, torch.zeros(n, dtype=torch.bool))
                buffer.extend(flat)
                tick = time.perf_counter()
                if frames > rl["warmup_frames"]:
                    # updates are due for the frames collected after the warm-up only
                    fresh = frames - max(frames - n, rl["warmup_frames"])
                    owed += fresh * rl["updates_per_frame"]
                    losses = _update(loss, buffer, actor_opt, critic_opt, schedulers, updater,
                                     int(owed), frames - n >= rl["critic_warmup_frames"],
                                     rl["demo_replay"], guard, updates, device)
                    owed -= int(owed)
                    count = int(losses.pop("updates"))
                    updates += count
                    updates_this_run += count
                    for key, value in losses.items():
                        logger.log_scalar(key, value, step=frames)
                timings["update_s"] += time.perf_counter() - tick
                for key, value in _batch_metrics(batch).items():
                    logger.log_scalar(key, value, step=frames)
                logger.log_scalar("train/exploration_rate", noise.eps.item(), step=frames)
                logger.log_scalar("train/actor_lr", actor_opt.param_groups[0]["lr"], step=frames)
                collector.update_policy_weights_()
                bar.update(n)
                if frames >= next_eval or frames >= total:
                    tick = time.perf_counter()
                    metrics = evaluator(rl["seed"])
                    timings["eval_s"] += time.perf_counter() - tick
                    history.append({"frames": frames, "updates": updates, **metrics})
                    for key, value in {**metrics, **_time_metrics(timings, frames_this_run,
                                                                   updates_this_run)}.items():
                        logger.log_scalar(key, value, step=frames)
                    if rl["eval"]["video"]:
                        evaluator.video(logger, frames, rl["seed"])
                    bar.set_postfix({k.split("/")[-1]: round(v, 3) for k, v in metrics.items()
                                     if k in ("eval/success_rate", "eval/mean_return")})
                    next_eval += rl["eval"]["every_frames"]
                    replay = _save_replay(state_path.parent, buffer, frames) if rl[
                        "checkpoint_replay"] else None
                    _save_state(state_path, loss, actor_opt, critic_opt, schedulers, noise,
                                frames, updates, history, cfg, replay)
                    _drop_old_replays(state_path.parent, keep=replay)
                    _save_policy(run_dir, nets, cfg, frames)
                if frames >= total:
                    break
                tick = time.perf_counter()
        finally:
            bar.close()
            collector.shutdown()
    wall_s = time.perf_counter() - started
    final = history[-1] if history else {}
    summary = {
        "method": "cirl" if cfg.init == "il" else "rl_scratch",
        "metric": "success_rate" if is_town(env_cfg) else "mean_return",
        "value": final.get("eval/success_rate", final.get("eval/mean_return")),
        "frames": frames, "updates": updates, "wall_time_s": wall_s,
        "frames_this_run": frames_this_run, "updates_this_run": updates_this_run,
        "env_frames_per_s": frames_this_run / timings["collect_s"] if timings["collect_s"]
        else None,
        "updates_per_s": updates_this_run / timings["update_s"] if timings["update_s"] else None,
        **timings, "history": history,
    }
    summary_path.write_text(json.dumps(summary, indent=2))
    return summary


def _gradient_norm(optimiser: torch.optim.Optimizer) -> torch.Tensor:
    return gradient_norm(p for g in optimiser.param_groups for p in g["params"])


def _update(loss: DDPGLoss, buffer, actor_opt, critic_opt, schedulers, updater, count: int,
            train_actor: bool, demo_replay: Mapping[str, Any], guard: FiniteGuard,
            done: int, device: torch.device) -> dict[str, float]:
    """``count`` DDPG updates (the critic's only, without ``train_actor``); the losses of
    the last one and the count. ``schedulers``: the actor's, then the critic's; ``done``:
    the updates before these, for the guard's messages."""
    out: dict[str, float] = {"updates": count}
    for i in range(count):
        sample = buffer.sample().to(device)
        losses = loss(sample)
        # DDPGLoss detaches the critic inside the actor loss: one backward serves both
        critic_opt.zero_grad()
        actor_opt.zero_grad()
        terms = {"loss_value": losses["loss_value"]}
        if train_actor:
            (losses["loss_value"] + losses["loss_actor"]).backward()
            terms.update(loss_actor=losses["loss_actor"],
                         actor_gradient=_gradient_norm(actor_opt))
        else:
            losses["loss_value"].backward()
        terms["critic_gradient"] = _gradient_norm(critic_opt)
        finite = guard.ok(done + i + 1, terms)
        if finite and train_actor:
            actor_opt.step()
        if train_actor:
            schedulers[0].step()
        if finite:
            critic_opt.step()
            updater.step()
        schedulers[1].step()
        if finite and demo_replay["enabled"]:
            priority = sample.get("td_error").detach().abs().reshape(-1) + (
                demo_replay["priority_eps"]
                + demo_replay["demo_bonus"] * sample.get(DEMO_KEY).float().reshape(-1))
            buffer.update_priority(sample.get("index").cpu(), priority.cpu())
    if count:
        out["train/loss_critic"] = losses["loss_value"].item()
        out["train/loss_actor"] = losses["loss_actor"].item()
        out["train/q"] = losses["pred_value"].mean().item()
        out["train/skipped_updates"] = guard.skipped
        if demo_replay["enabled"]:
            out["train/demo_fraction"] = sample.get(DEMO_KEY).float().mean().item()
    return out


def _resume_signature(cfg: DictConfig) -> dict[str, Any]:
    """The settings a resumed run must share with the run it continues."""
    return {"init": cfg.init, "model": OmegaConf.to_container(cfg.model, resolve=True),
            "encoder": cfg.rl.encoder, "total_frames": budget_frames(cfg.rl),
            "env": OmegaConf.to_container(cfg.env, resolve=True)}


def _first_difference(saved: Any, wanted: Any, key: str) -> tuple[str, Any, Any] | None:
    """The first nested key where two settings differ, with both values."""
    if isinstance(saved, Mapping) and isinstance(wanted, Mapping):
        for k in sorted(set(saved) | set(wanted), key=str):
            found = _first_difference(saved.get(k), wanted.get(k), f"{key}.{k}")
            if found:
                return found
        return None
    return None if saved == wanted else (key, saved, wanted)


def _check_resume(state: Mapping[str, Any], wanted: Mapping[str, Any], path: Path) -> None:
    """A checkpoint's run signature must be ``wanted``: else name the first difference."""
    saved = state["signature"]
    for key in wanted:
        found = _first_difference(saved.get(key), wanted[key], key)
        if found:
            raise ConfigError(f"{path} was written by another run: {found[0]}={found[1]!r} "
                              f"there, {found[2]!r} now; use a new run directory")


def _save_replay(checkpoints: Path, buffer, frames: int) -> str:
    """Dump the replay buffer into ``replay_<frames>/`` (written whole, then renamed); its
    name, for the state checkpoint written after it."""
    name = f"replay_{frames}"
    tmp = checkpoints / f"{name}.tmp"
    checkpoints.mkdir(parents=True, exist_ok=True)
    shutil.rmtree(tmp, ignore_errors=True)
    buffer.dumps(tmp)
    shutil.rmtree(checkpoints / name, ignore_errors=True)
    os.replace(tmp, checkpoints / name)
    return name


def _drop_old_replays(checkpoints: Path, keep: str | None) -> None:
    """Remove the dumps the state checkpoint no longer names (only once it is written, so
    a kill at any moment leaves the dump the last state names)."""
    for old in checkpoints.glob("replay_*"):
        if old.name != keep:
            shutil.rmtree(old, ignore_errors=True)


def _save_state(path: Path, loss: DDPGLoss, actor_opt, critic_opt, schedulers, noise,
                frames: int, updates: int, history: list, cfg: DictConfig,
                replay: str | None) -> None:
    save_checkpoint(path, {
        "replay": replay,
        "loss": loss.state_dict(), "actor_optimizer": actor_opt.state_dict(),
        "critic_optimizer": critic_opt.state_dict(),
        "schedulers": [s.state_dict() for s in schedulers],
        "exploration": noise.state_dict(), "frames": frames, "updates": updates,
        "history": history, "torch_rng": torch.get_rng_state(),
        "signature": _resume_signature(cfg)}, kind=STATE_KIND)


def _save_policy(run_dir: Path, nets: DDPGNetworks, cfg: DictConfig, frames: int,
                 method: str | None = None) -> None:
    """The town actor as an actor checkpoint: ``recipes/evaluate.py policy=...`` scores it
    and labels its results ``method`` (default: ``cirl`` or ``rl_scratch`` by ``cfg.init``)."""
    if nets.net is None:
        return
    preprocess = {k: describe_transform(instantiate(cfg.env.transforms[k]))
                  for k in ("image", "crop") if cfg.env.transforms.get(k) is not None}
    save_checkpoint(run_dir / "checkpoints" / "actor.pt", {
        "model_config": nets.net.config, "state_dict": nets.net.state_dict(),
        "preprocess": preprocess,
        "method": method or ("cirl" if cfg.init == "il" else "rl_scratch"),
        "frames": frames})


def eval_transforms(env_cfg: Mapping[str, Any], nets: DDPGNetworks,
                    names: tuple[str, ...] = ("image", "crop")) -> list[Transform]:
    """The configured transforms ``names`` plus the frozen encoder: the observations the
    networks read, on a scoring env or on stored demonstrations."""
    transforms = [instantiate(env_cfg["transforms"][k]) for k in names
                  if env_cfg["transforms"].get(k) is not None]
    return transforms + ([nets.encoder] if nets.encoder is not None else [])
